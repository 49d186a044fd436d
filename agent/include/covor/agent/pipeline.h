// What flows between the daemon's stages (agent_node.h): the bounded queues
// carry these values, and each stage's process functions take them.
#pragma once

#include <cstdint>
#include <variant>

#include "covor/fusion/types.h"

namespace covor::agent {

/// A peer's announcement (its status sample): what it has published, and
/// whether its sources are exhausted (done) and it holds every peer's data
/// (complete).
struct PeerStatus {
  fusion::AgentId agent = 0;
  std::uint32_t keyframes = 0, inter_ranges = 0, anchor_ranges = 0;
  bool done = false;
  bool complete = false;

  friend bool operator==(const PeerStatus& a, const PeerStatus& b) {
    return a.agent == b.agent && a.keyframes == b.keyframes && a.inter_ranges == b.inter_ranges &&
           a.anchor_ranges == b.anchor_ranges && a.done == b.done && a.complete == b.complete;
  }
  friend bool operator!=(const PeerStatus& a, const PeerStatus& b) { return !(a == b); }
};

/// What the replica consumes. `own` marks this agent's measurements.
using FusionInput = std::variant<fusion::KeyframeMeasurement, fusion::InterRangeMeasurement,
                                 fusion::AnchorRangeMeasurement, PeerStatus>;
struct FusionItem {
  FusionInput value;
  bool own = false;
  fusion::AgentId from = 0;  ///< publishing agent (for range completeness counts)
};

/// What the network stage publishes.
using NetOutput = std::variant<fusion::KeyframeMeasurement, fusion::InterRangeMeasurement,
                               fusion::AnchorRangeMeasurement>;

/// A request to a peer to publish its keyframes from..to again (a gap).
struct RepairRequest {
  fusion::AgentId target = 0;
  std::uint32_t from = 0, to = 0;
};

}  // namespace covor::agent
