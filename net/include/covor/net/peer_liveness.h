// Whether each peer is heard from, and whether it hears us. A peer sends a status every
// status_period_s (docs/messages.md), and its measurements as they come, so
// a peer that has sent nothing for silence_s is out of reach: its radio is
// down or out of range, or its daemon has stopped. The robot carries on with
// what it has (its replica and its own measurements); when the peer is heard
// again, reliable delivery and the repairs bring what it sent meanwhile. This
// is what the daemon logs and reports about it (status.json "peers").
// A peer's statuses also answer ours (the clock exchange, docs/clocks.md): a
// peer whose statuses still arrive, but answer none of ours sent in the
// unanswered_s before them, does not hear us. The link is one-way (its radio reaches
// us, ours not it), and what we send waits until it hears us again. Pure: no
// DDS, no clock reading, no threads.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <vector>

#include "covor/fusion/types.h"

namespace covor::net {

class PeerLiveness {
 public:
  /// `peers`: the swarm's other agents; `start_s`: now, on the clock of the
  /// calls below (any monotonic clock, in seconds). `unanswered_s`: how long
  /// a heard peer may leave our statuses unanswered before it counts as not
  /// hearing us (0: never judged).
  PeerLiveness(const std::vector<fusion::AgentId>& peers, double silence_s, double start_s,
               double unanswered_s = 0.0);

  enum class Change {
    kFirstHeard,  ///< heard for the first time
    kLost,        ///< silent for silence_s
    kBack,        ///< heard again after it was lost
    kLeft,        ///< silent for silence_s after its status said it had finished
    kNeverHeard,  ///< nothing from it silence_s after the start
    kDeaf,        ///< heard, but none of our statuses of the last unanswered_s answered: it does not hear us
    kHearsAgain,  ///< it answered a recent status of ours again
  };
  struct Event {
    fusion::AgentId peer = 0;
    Change change = Change::kFirstHeard;
    /// How long it had been silent (kBack, kLost, kLeft, kNeverHeard), or
    /// since the newest of our statuses that it answered was sent (kDeaf;
    /// never answered: since it was heard again).
    double silent_s = 0;
  };
  struct State {
    std::optional<double> last_heard_s;
    bool lost = false;      ///< silent for silence_s (and reported)
    bool finished = false;  ///< its latest status said done and complete
    std::uint32_t outages = 0;
    double longest_silence_s = 0;  ///< of the outages that ended
    std::optional<double> heard_since_s;     ///< when it was first heard, or heard again after an outage
    std::optional<double> last_status_s;     ///< when its latest status arrived
    std::optional<double> answered_sent_s;   ///< when we sent the newest of our statuses it answered
    bool deaf = false;                       ///< heard, but it does not hear us (and reported)
    std::uint32_t deaf_spells = 0;           ///< how often it stopped hearing us
  };

  /// Something arrived from `peer` (an id outside the swarm is ignored).
  /// `finished` is given for a status (done and complete, or not); other
  /// samples (a finished peer still serves repairs) leave it as it was.
  /// Only statuses answer ours, so only they can show that it does not hear us.
  std::optional<Event> heard(fusion::AgentId peer, double now_s, std::optional<bool> finished = std::nullopt);
  /// `peer`'s status answered one of ours, which we sent at `sent_s` (on
  /// the clock of these calls; a time after `now_s` is ignored): kHearsAgain
  /// when it was not hearing us and that status is of the last unanswered_s.
  std::optional<Event> answered(fusion::AgentId peer, double sent_s, double now_s);
  /// The peers that fell silent, or stopped hearing us, since the last call.
  std::vector<Event> check(double now_s);
  /// Whether a peer may hear us now: heard, not out of reach, and not
  /// judged deaf (a finished peer still listens until it leaves).
  static bool hearsUs(const State& s) { return s.last_heard_s && !s.lost && !s.deaf; }
  /// Whether any peer may hear us now (hearsUs).
  bool anyHearsUs() const;
  const std::map<fusion::AgentId, State>& peers() const { return peers_; }
  double silence_s() const { return silence_s_; }

 private:
  double silence_s_, start_s_, unanswered_s_;
  std::map<fusion::AgentId, State> peers_;
};

}  // namespace covor::net
