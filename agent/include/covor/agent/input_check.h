// What a robot's recorded inputs hold (`covor-agent --check`): the scenario's
// ground truth, a VO trajectory, a KITTI image folder, a video file and a
// range log, read as a start would read them, and said in numbers: how many
// poses, keyframes, images, frames and ranges over how long, what a start
// would reject and why. Of a live device (a camera's /dev path, the UWB
// device) it says whether it is there; reading it is `--probe`'s
// (device_probe.h). It changes nothing.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "covor/agent/agent_config.h"
#include "covor/fusion/types.h"

namespace covor::agent {

struct InputReport {
  std::string text;         ///< lines for a person, each starting "scenario:", "odometry:" or "ranging:"
  bool start_fails = false;  ///< an input a start cannot use at all (it would exit)
  /// The swarm a scenario sets up (its agents and anchors), once built; the
  /// configuration's own "swarm" otherwise.
  std::optional<std::vector<fusion::AgentSetup>> setups;
  std::optional<std::vector<fusion::Anchor>> anchors;
};

/// Reads the configuration's recorded inputs. Images are not decoded beyond
/// the first (and its stereo pair), a video beyond its first frame.
InputReport checkInputs(const AgentConfig& cfg);

}  // namespace covor::agent
