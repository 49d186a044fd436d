// What a robot's live devices give (`covor-agent --check --probe SECONDS`):
// reads the configured UWB device, camera or odometry topic for a few seconds,
// as the agent would, and says what came: whether they open, how many lines,
// ranges, frames and poses, to which anchors and agents, what was rejected and
// why, and where the configuration and the devices disagree (an anchor id the
// swarm does not know, a frame size that is not the calibration's, poses
// stamped on another clock). It changes nothing.
#pragma once

#include <string>

#include "covor/agent/agent_config.h"

namespace covor::agent {

struct ProbeReport {
  std::string text;        ///< lines for a person, each starting "uwb:", "camera:" or "odometry:"
  bool probed = false;     ///< the device is configured (a serial UWB device, a live camera, a topic)
  bool delivered = false;  ///< it gave at least one sample, frame or usable pose
};

/// Reads `cfg.serial` for `seconds` (a serial UWB device only).
ProbeReport probeUwb(const AgentConfig& cfg, double seconds);

/// Grabs from `cfg.camera` for `seconds` (a live camera only).
ProbeReport probeCamera(const AgentConfig& cfg, double seconds);

/// Reads `cfg.ros2`'s topic for `seconds` ("ros2" odometry only) and keyframes
/// its poses as the agent would.
ProbeReport probeOdometry(const AgentConfig& cfg, double seconds);

}  // namespace covor::agent
