// Whether each peer is heard from. A peer sends a status every
// status_period_s (docs/messages.md), and its measurements as they come, so
// a peer that has sent nothing for silence_s is out of reach: its radio is
// down or out of range, or its daemon has stopped. The robot carries on with
// what it has (its replica and its own measurements); when the peer is heard
// again, reliable delivery and the repairs bring what it sent meanwhile. This
// is what the daemon logs and reports about it (status.json "peers"). Pure:
// no DDS, no clock reading, no threads.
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
  /// calls below (any monotonic clock, in seconds).
  PeerLiveness(const std::vector<fusion::AgentId>& peers, double silence_s, double start_s);

  enum class Change {
    kFirstHeard,  ///< heard for the first time
    kLost,        ///< silent for silence_s
    kBack,        ///< heard again after it was lost
    kLeft,        ///< silent for silence_s after its status said it had finished
    kNeverHeard,  ///< nothing from it silence_s after the start
  };
  struct Event {
    fusion::AgentId peer = 0;
    Change change = Change::kFirstHeard;
    double silent_s = 0;  ///< how long it had been silent (kBack, kLost, kLeft, kNeverHeard)
  };
  struct State {
    std::optional<double> last_heard_s;
    bool lost = false;      ///< silent for silence_s (and reported)
    bool finished = false;  ///< its latest status said done and complete
    std::uint32_t outages = 0;
    double longest_silence_s = 0;  ///< of the outages that ended
  };

  /// Something arrived from `peer` (an id outside the swarm is ignored).
  /// `finished` is given for a status (done and complete, or not); other
  /// samples (a finished peer still serves repairs) leave it as it was.
  std::optional<Event> heard(fusion::AgentId peer, double now_s, std::optional<bool> finished = std::nullopt);
  /// The peers that fell silent since the last call.
  std::vector<Event> check(double now_s);
  const std::map<fusion::AgentId, State>& peers() const { return peers_; }
  double silence_s() const { return silence_s_; }

 private:
  double silence_s_, start_s_;
  std::map<fusion::AgentId, State> peers_;
};

}  // namespace covor::net
