// The network stage of covor-agent without its thread: this robot's side of
// the swarm's DDS topics (docs/messages.md). It publishes the own
// measurements (each key once), announces the robot's progress in status
// samples that also carry the clock exchange (docs/clocks.md), serves the
// peers' repair requests, and hands what arrives to a sink. The daemon's
// network thread is a loop around publish / flushIfDue / receive.
#pragma once

#include <spdlog/logger.h>

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "covor/agent/agent_config.h"
#include "covor/agent/pipeline.h"
#include "covor/net/clock_sync.h"
#include "covor/net/dds.h"
#include "covor/net/messages.h"
#include "covor/net/peer_liveness.h"
#include "covor/net/radio_budget.h"

namespace covor::agent {

/// What crossed the network and what was measured on it (status.json
/// "traffic", "clocks", "published"): written by the link, read by the
/// status writers of other threads. Thread-safe.
class LinkLedger {
 public:
  struct Snapshot {
    std::map<std::string, net::TopicTraffic> topics;
    /// Messages that cannot describe a measurement, and statuses of an agent
    /// that is not in the swarm's set-up (neither answered nor kept).
    std::uint64_t malformed = 0;
    std::uint64_t foreign = 0;    ///< secure swarm: samples from a peer about another agent's id
    /// Repair requests of this robot that asked for other keyframes than the
    /// requester's previous one: what the linger counts as progress, so that
    /// a peer asking the same again (it cannot hear the answer) holds nobody.
    std::uint64_t repairs_new = 0;
    /// Each peer's clock against ours, from the status exchanges.
    std::map<fusion::AgentId, net::ClockEstimate> clocks;
    std::uint64_t clock_rejected = 0;  ///< exchanges that cannot be, of all peers
    /// Answers to a status that this run did not send (the run before a
    /// restart, or a forgery): neither a clock exchange nor a sign that the
    /// peer hears us.
    std::uint64_t clock_not_ours = 0;
    /// What each peer said it runs (its hello; net::kSwarmProtocol).
    struct Hello {
      std::uint16_t protocol = 0;
      std::string version;
      bool setup_matches = true;  ///< its swarm set-up's fingerprint is ours (or either is unknown)
      std::uint64_t setup = 0;    ///< that fingerprint (swarmFingerprint; 0: none given)
    };
    std::map<fusion::AgentId, Hello> hellos;
    /// Whether each peer is heard from (net/peer_liveness.h).
    struct PeerLink {
      std::optional<double> silent_s;  ///< since its last sample; none: never heard
      bool lost = false;
      bool finished = false;  ///< its latest status said done and complete
      std::uint32_t outages = 0;
      double longest_silence_s = 0;
      bool hears_us = true;              ///< false: heard, but it answers none of our statuses (a one-way link)
      std::uint32_t one_way_spells = 0;  ///< how often it stopped hearing us
    };
    std::map<fusion::AgentId, PeerLink> links;
    /// Distinct own measurements published (what the statuses announce).
    std::uint32_t published_keyframes = 0, published_inter = 0, published_anchor = 0;
    /// Own samples not yet written: refused by DDS, or waiting for the radio
    /// budget (radio_kbit_s; net/radio_budget.h).
    struct Radio {
      double budget_kbit_s = 0;        ///< the radio's rate; 0 = no budget
      std::size_t waiting = 0;         ///< own measurements waiting, oldest first
      std::size_t waiting_repairs = 0; ///< keyframes to send again for a repair
      double oldest_wait_s = 0;        ///< of those waiting now
      double longest_wait_s = 0;       ///< of all that went out
      std::uint64_t waited = 0;        ///< measurements that went out later than they came
    } radio;
  };
  void count(const char* topic, bool out, std::size_t bytes);
  void countWriteFailure(const char* topic);
  void countMalformed();
  void countForeign();
  void countNewRepair();
  void clock(fusion::AgentId peer, const std::optional<net::ClockEstimate>& e, std::size_t newly_rejected);
  void countAnswerNotOurs();
  void published(std::uint32_t keyframes, std::uint32_t inter, std::uint32_t anchor);
  void hello(fusion::AgentId peer, const Snapshot::Hello& h);
  void links(const net::PeerLiveness& l, double now_s);
  void radio(const Snapshot::Radio& r);
  Snapshot snapshot() const;

 private:
  mutable std::mutex m_;
  Snapshot s_;
};

/// The parts of the swarm set-up's fingerprint, each hashed alone, so that
/// robots whose fingerprints differ can tell which part does (status.json
/// "setup_parts", `covor-agent --check`, covor-swarm-report). The hellos
/// carry only the whole.
struct SetupParts {
  std::uint64_t agents = 0;   ///< every agent's id, initial frame, lever arm and prior
  std::uint64_t anchors = 0;  ///< the anchors' ids, positions and position uncertainty
  double rate = 0;            ///< swarm seconds per wall second
  std::uint64_t fusion = 0;   ///< the fusion's settings (settingsFingerprint)
};
SetupParts setupParts(const std::vector<fusion::AgentSetup>& setups, const std::vector<fusion::Anchor>& anchors,
                      double rate, const std::string& fusion_settings);
/// The whole: a hash of the parts.
std::uint64_t swarmFingerprint(const SetupParts& parts);
/// The names of the parts in which `a` and `b` differ ("agents", "anchors",
/// "rate", "fusion settings"), in that order.
std::vector<std::string> differingParts(const SetupParts& a, const SetupParts& b);

/// What every agent of a swarm must share, fingerprinted for the hellos:
/// every agent's initial frame, lever arm and prior, the anchors, the rate
/// and the fusion's settings (`fusion_settings`: fusionSettings(cfg), since
/// replicas that solve with other settings do not agree either). Not the
/// epoch: an agent with another epoch is an agent whose swarm clock is off,
/// which the clock exchange measures (docs/clocks.md).
std::uint64_t swarmFingerprint(const std::vector<fusion::AgentSetup>& setups, const std::vector<fusion::Anchor>& anchors,
                               double rate, const std::string& fusion_settings);
/// The fusion settings' part of it alone, which each agent logs (and
/// `covor-agent --check` prints) next to the whole, so that robots whose
/// fingerprints differ can tell whether their fusion settings do.
std::uint64_t settingsFingerprint(const std::string& fusion_settings);

/// What this robot's statuses announce.
struct Announcement {
  bool done = false;      ///< its sources are exhausted and everything is published
  bool complete = false;  ///< it holds every peer's data
};

class SwarmLink {
 public:
  using Clock = std::chrono::steady_clock;

  /// Creates the topics, writers and readers on `pp` (in a secure swarm one
  /// reader per peer, in the peer's partition). `swarm_now` reads the swarm
  /// clock. `setup` is the fingerprint of the swarm's set-up that every
  /// agent must share (swarmFingerprint; 0: not checked). Throws
  /// net::DdsError when DDS refuses an entity.
  SwarmLink(const net::Participant& pp, const AgentConfig& cfg, const std::vector<fusion::AgentSetup>& setups,
            LinkLedger& ledger, std::function<double()> swarm_now, std::shared_ptr<spdlog::logger> log,
            std::uint64_t setup = 0);
  ~SwarmLink();
  SwarmLink(const SwarmLink&) = delete;
  SwarmLink& operator=(const SwarmLink&) = delete;

  /// Publishes an own measurement; a key already published (a restart's
  /// journal, then its source again) is not sent twice. A write that DDS
  /// refuses is counted and tried again at each flush, in order, so that no
  /// measurement is lost and the announced counts stay counts of what went out.
  /// With a radio budget (radio_kbit_s), one that the budget cannot pay for
  /// yet waits in the same order; keyframes sent again for a repair go first.
  void publish(const NetOutput& o);
  /// Asks a peer to publish some of its keyframes again.
  void requestRepair(const RepairRequest& r);
  /// Batched writes go out every flush_period_s; a status that is due
  /// (status_period_s) is written just before such a flush: it shares the
  /// datagram, and its stamp is a clock reading of its sending.
  void flushIfDue(const Announcement& a, Clock::time_point now = Clock::now());
  /// Waits up to `timeout_s` for samples, then takes what arrived: the
  /// peers' statuses, keyframes and ranges go to `sink` (malformed ones and,
  /// in a secure swarm, those about another id than their publisher's are
  /// counted and dropped); repair requests for this robot are served.
  void receive(double timeout_s, const std::function<void(FusionItem)>& sink);
  /// Leaving: a last status, so that the peers learn at once that this agent
  /// is done and complete (else the last one to complete would leave without
  /// having said so, and its peers would wait out linger_s), flushed and
  /// acknowledged by the readers within `ack_wait_s` (a lossy radio may need
  /// several retransmissions): kLeaveAckWaitEndS at the end of a mission,
  /// kLeaveAckWaitStopS on a stop, which must end within the service's stop
  /// timeout. The wait ends earlier once every peer that hears us has
  /// answered the last status, or an earlier one that said the same (a dead
  /// peer's readers stay matched for the DDS lease and never acknowledge; a
  /// peer that has left answers nothing more), and at once when no peer hears us.
  void leave(const Announcement& a, double ack_wait_s = kLeaveAckWaitStopS);
  static constexpr double kLeaveAckWaitStopS = 5.0;
  /// At 40 % loss each way, 5 s left a peer without the last status in 1 of 8
  /// runs (docs/messages.md, "Discovery").
  static constexpr double kLeaveAckWaitEndS = 15.0;

 private:
  double nowS() const { return std::chrono::duration<double>(Clock::now() - t0_).count(); }
  void heard(fusion::AgentId peer, std::optional<bool> finished = std::nullopt);
  /// Sends own keyframes from..to again: at most kMaxRepair, none that went
  /// out again within the last 2 s (with a radio budget, as it allows).
  void serveRepair(std::uint32_t from, std::uint32_t to);
  void sendRepairs();
  /// Writes what waits, oldest first, as far as DDS and the budget allow.
  void drain();
  /// Whether the radio budget pays for a sample of `cdr_bytes` now (taken).
  bool afford(std::size_t cdr_bytes);
  void reportRadio();
  static constexpr std::size_t kMaxRepair = 256;
  void logLiveness(const net::PeerLiveness::Event& e);
  struct Readers;
  using RangeKey = std::tuple<int, std::uint32_t, std::uint32_t, std::int64_t>;  ///< (kind, ends, t_us)
  /// False when DDS refused the write (counted); true when sent or sent before.
  bool write(const NetOutput& o);
  template <typename Msg>
  bool writeRange(net::Writer& w, const Msg& m, const RangeKey& key, const char* topic, std::size_t bytes,
                  std::uint32_t& published);
  /// A write on `topic` that DDS refused: counted, and logged when it is the
  /// first refusal on the topic since a write on it went out.
  void refused(const char* topic, const net::Writer& w);
  /// A write on `topic` went out: logged when it ends a run of refusals.
  void wrote(const char* topic);
  void sendStatus(const Announcement& a);
  /// The own hello, once (again at the next flush if DDS refused it).
  void sendHello();
  void heardHello(const covor_msg_HelloMsg& m);
  void clockExchange(const covor_msg_StatusMsg& m, std::int64_t rx_us);
  template <typename M>
  bool foreign(const Readers& r, const M& m);
  void flushAll();

  const AgentConfig& cfg_;
  LinkLedger& ledger_;
  std::function<double()> swarm_now_;
  std::shared_ptr<spdlog::logger> log_;
  std::uint16_t me_;
  net::Qos qos_, own_qos_;
  net::Topic t_kf_, t_ir_, t_ar_, t_st_, t_rp_, t_hl_;
  net::Writer w_kf_, w_ir_, w_ar_, w_st_, w_rp_, w_hl_;
  /// Keyframes sent again on a peer's request: a writer of their own, whose
  /// samples are not held up behind a gap in w_kf_'s reliable, in-order stream
  /// (the gap the peer is asking about).
  net::Writer w_kf_repair_;
  std::vector<std::unique_ptr<net::Qos>> peer_qos_;
  std::vector<std::unique_ptr<Readers>> readers_;
  std::unique_ptr<net::WaitSet> ws_;
  // What went out, by key: for repairs, and so that a key goes out once and
  // the announced counts are counts of distinct keys.
  std::map<std::uint32_t, covor_msg_KeyframeMsg> sent_kf_;
  std::set<RangeKey> sent_ranges_;
  std::map<std::uint32_t, Clock::time_point> resent_at_;  ///< keyframes sent again, by id
  std::uint32_t pub_inter_ = 0, pub_anchor_ = 0;
  // The hellos (net::kSwarmProtocol, swarmFingerprint).
  std::uint64_t setup_ = 0;
  bool hello_sent_ = false;
  std::set<fusion::AgentId> protocol_warned_, setup_warned_;
  std::map<std::string, std::uint64_t, std::less<>> refusing_;  ///< refusals since the topic's last write
  struct Waiting {
    NetOutput o;
    double since_s;  ///< nowS() when it was published
  };
  std::deque<Waiting> backlog_;         ///< refused or over budget, oldest first
  std::set<std::uint32_t> repair_due_;  ///< own keyframes to send again
  /// Each requester's latest request (from_id, to_id): a request that repeats it is not new.
  std::map<fusion::AgentId, std::pair<std::uint32_t, std::uint32_t>> last_request_;
  std::optional<net::TokenBucket> budget_;
  std::size_t receivers_ = 1;  ///< copies of a sample on the radio
  double longest_wait_s_ = 0;
  std::uint64_t waited_ = 0;
  bool backlog_warned_ = false;
  Clock::time_point last_status_, last_flush_;
  // Clock offsets: each status answers up to net::kMaxStatusEchoes peers', and the answers to ours
  // give each peer's offset (net/clock_sync.h).
  net::EchoScheduler echoes_;
  /// The stamp of the first of our statuses that said what the latest says
  /// (counts, done, complete): a peer that answered one since has its word.
  std::int64_t same_word_since_t_us_ = 0;
  std::optional<std::tuple<std::uint32_t, std::uint32_t, std::uint32_t, bool, bool>> last_word_;
  net::OwnStatusStamps own_stamps_;                           ///< of our statuses lately: what answers may be to
  std::map<fusion::AgentId, std::int64_t> answered_t_us_;      ///< the newest status of ours each peer answered
  std::map<fusion::AgentId, net::ClockOffsetEstimator> clock_of_;
  std::set<fusion::AgentId> clock_warned_;
  Clock::time_point t0_ = Clock::now();
  std::set<fusion::AgentId> peers_;  ///< the swarm's other agents (its set-up); before liveness_
  net::PeerLiveness liveness_;
};

}  // namespace covor::agent
