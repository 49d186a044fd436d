// This robot's replica of the swarm's factor graph: the fusion stage of
// covor-agent without its thread. The daemon's fusion thread feeds it what
// the queues bring and calls it each cycle; tests call it directly.
//
// It holds the graph and its incremental solver, journals what the graph
// takes, keeps the peers' announcements, and decides from them which
// keyframes to ask for again (gaps) and when it holds all of the swarm's data.
#pragma once

#include <spdlog/logger.h>

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "covor/agent/agent_config.h"
#include "covor/agent/journal.h"
#include "covor/agent/pipeline.h"
#include "covor/fusion/solver.h"
#include "covor/fusion/swarm_graph.h"

namespace covor::agent {

/// What the replica's updates did (status.json "fusion").
struct FusionTally {
  std::uint64_t updates = 0, solves = 0, full_solves = 0, reacquired = 0;
  std::uint64_t local_recoveries = 0, canonical_recoveries = 0;
  std::uint64_t bounded_instead_of_whole = 0;  ///< SolverConfig::whole_graph_max_keyframes
  double fusion_ms = 0.0;
};

/// A measurement as the graph and the journal hold it: own ones through the
/// wire quantisation, so that every replica holds the same numbers; nullopt
/// for a peer's status.
std::optional<JournalValue> wireForm(const FusionItem& item);

class Replica {
 public:
  using Clock = std::chrono::steady_clock;

  /// `journal` may be null (no journal); it and `cfg` must outlive the
  /// replica. `beat` is called at every sign of progress, also from inside
  /// long solves (the daemon's watchdog).
  Replica(const AgentConfig& cfg, const std::vector<fusion::AgentSetup>& setups,
          const std::vector<fusion::Anchor>& anchors, JournalWriter* journal, std::shared_ptr<spdlog::logger> log,
          std::function<void()> beat = [] {});
  Replica(const Replica&) = delete;
  Replica& operator=(const Replica&) = delete;

  /// Takes one item. What the graph takes (accepted, or waiting for its
  /// keyframes) is journalled unless `journalled` (it is in the journal
  /// already); duplicates and rejections are not. True for a keyframe.
  bool apply(const FusionItem& item, bool journalled = false);

  /// One incremental update of the solver (CheckFusion, and DataFusion when
  /// worth it); the journal is written first, since a solve may take long.
  fusion::UpdateStats fuse(Clock::time_point now = Clock::now());

  /// A restart: solves what the journal held, as the canonical solution or,
  /// beyond whole_graph_max_keyframes, replayed in time order. That solve
  /// holds the graph for as long as it takes, so what arrives meanwhile
  /// (`arrival` returns it, nullopt when there is nothing) is taken as the
  /// solve reports progress, and what the graph would take is journalled at
  /// once: a kill during the solve loses none of it. It goes into the graph
  /// after the solve.
  struct Restored {
    std::string solve = "none";  ///< "canonical" or "in_order"
    double ms = 0.0;
    std::size_t arrivals = 0;  ///< samples that arrived during the solve
  };
  /// The journal's peer statuses (`statuses`, in file order) are taken
  /// first: what each done peer last announced before this start, so that a
  /// restart after the swarm has left knows what it holds (heardBeforeStart).
  Restored restore(const std::vector<JournalEntry>& entries, const std::vector<JournalStatus>& statuses,
                   const std::function<std::optional<FusionItem>()>& arrival);
  /// What restore takes in, without its solve: for a tool whose finish()
  /// solves the whole graph anyway (covor-journal solve, canonically).
  void load(const std::vector<JournalEntry>& entries, const std::vector<JournalStatus>& statuses);

  /// Keyframes that a peer announced and that are not connected here, while
  /// none has connected for more than `after`: one request per peer for the
  /// missing ones before the first held (at most `max_keyframes`), asked
  /// again while nothing connects after 2, 4, then 8 times that first wait.
  /// A gap that is shrinking is in flight (a slow or congested radio), not
  /// lost: asking for it again would only add to the queue it waits in. Nor
  /// is one younger than three of the peer's recent round trips (linkDelay):
  /// a congested radio's queue holds samples for seconds. Until a round trip
  /// to the peer is measured, `after` is tripled (at the start, discovery and
  /// the history may take that long on a narrow radio).
  std::vector<RepairRequest> gaps(Clock::time_point now, Clock::duration after = std::chrono::seconds(3),
                                  std::uint32_t max_keyframes = 64);

  /// The longest recent round trip to `peer` (its clock exchanges,
  /// net::ClockEstimate::longest_round_trip_s). That is in swarm time, like
  /// every stamp, and the waits of gaps() are on the wall clock: at `rate`
  /// r a round trip of 1 s on the wall is r s of swarm time.
  void linkDelay(fusion::AgentId peer, double swarm_round_trip_s) {
    round_trip_s_[peer] = swarm_round_trip_s / cfg_.rate;
  }

  /// This agent's own sources have ended (the daemon says so once, when
  /// what they measured is all here): the own counts are journalled, since a
  /// peer's `complete` covers only what it had of ours (JournalStatus).
  void ownSourcesEnded();

  /// Every peer has said it is done, and everything it announced is here.
  /// A status from before this start (the journal's) counts: a done peer's
  /// counts are final.
  bool holdsEverything() const;
  /// Every peer has said that it holds everything (its `complete`). A
  /// `complete` from before this start counts only once the own sources have
  /// ended with the own counts it was said of: a restart whose sources
  /// produced more must hear it again.
  bool peersComplete() const;
  /// Whether what we know of `peer` is its status from before this start
  /// (the journal's), not yet heard again.
  bool heardBeforeStart(fusion::AgentId peer) const { return heard_before_.count(peer) > 0; }
  /// What holds the end of the mission back, a line per peer that does:
  /// "agent 2: not heard from since this start", "agent 3: not done yet",
  /// "agent 3: 4 announced keyframes and 2 ranges not here", "agent 5: has
  /// not said it holds everything". Empty when nothing does.
  std::vector<std::string> waitingFor() const;
  /// A count that grows as the swarm gets closer to complete, from here: a
  /// peer's measurement that the graph took (not a duplicate, not rejected),
  /// a peer's first status, and a peer newly saying done or complete. The
  /// end of the mission waits while it grows (agent/linger.h).
  std::uint64_t progress() const { return progress_; }

  /// End of the mission: the final solve ("canonical" by default, or "warm"),
  /// or none when `stopped` by a signal beyond whole_graph_max_keyframes
  /// (it must end within the service's stop timeout). Returns how it was
  /// solved: "canonical", "warm" or "skipped". `why` says in the log why the
  /// mission ended ("every peer complete", "stopped", ...).
  std::string finish(bool stopped, const std::string& why);

  /// Writes the journal's buffer, and syncs it when `force_sync` or
  /// sync_period_s has passed. A failure is logged once; the fusion goes on.
  void flushJournal(bool force_sync, Clock::time_point now = Clock::now());

  const fusion::SwarmGraph& graph() const { return graph_; }
  fusion::FusionSolver& solver() { return solver_; }
  const fusion::FusionSolver& solver() const { return solver_; }
  const std::map<fusion::AgentId, PeerStatus>& peers() const { return peers_; }
  const FusionTally& tally() const { return tally_; }

 private:
  void keep(const fusion::AddResult& r, const JournalValue& v, fusion::AgentId from, bool journalled);
  /// What a peer announced that is not here: keyframes, ranges.
  std::pair<std::size_t, std::size_t> notHere(fusion::AgentId peer, const PeerStatus& announced) const;
  /// This agent's own keyframes and distinct ranges here, as a status.
  PeerStatus ownCounts() const;
  /// A done agent's status, journalled when it says something new.
  void journalStatus(const PeerStatus& st);
  /// A peer's `complete` from before this start still covers the own data:
  /// the own sources have ended again with what they had then.
  bool stillComplete(const PeerStatus& before) const;

  const AgentConfig& cfg_;
  std::vector<fusion::AgentSetup> setups_;
  JournalWriter* journal_;
  std::shared_ptr<spdlog::logger> log_;
  std::function<void()> beat_;
  fusion::SwarmGraph graph_;
  fusion::FusionSolver solver_;
  std::map<fusion::AgentId, PeerStatus> peers_;
  std::map<fusion::AgentId, PeerStatus> heard_before_;  ///< the journal's, until the peer is heard again
  std::map<fusion::AgentId, PeerStatus> journalled_;    ///< the last status journalled of each agent
  std::optional<PeerStatus> own_before_;  ///< the own counts when the own sources last ended before this start
  bool own_done_ = false;
  /// Distinct ranges received from each publisher (against its announced counts).
  std::map<fusion::AgentId, std::set<std::tuple<int, std::uint32_t, std::uint32_t, std::int64_t>>> ranges_from_;
  struct Gap {
    Clock::time_point since;  ///< of the last progress or request
    std::size_t have = 0;     ///< keyframes connected then
    unsigned asked = 0;       ///< requests since the last progress
  };
  std::map<fusion::AgentId, Gap> gap_;
  std::map<fusion::AgentId, double> round_trip_s_;  ///< wall seconds
  Clock::time_point last_sync_;
  FusionTally tally_;
  std::uint64_t progress_ = 0;
  std::uint64_t conflicts_ = 0;  ///< measurements that came again with another value (logged 1, 10, 100, ... times)
};

}  // namespace covor::agent
