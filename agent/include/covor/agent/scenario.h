// A swarm scenario built from real ground truth: a trajectory split into K
// equal consecutive segments that run at the same time (the paper's set-up
// on KITTI-00), one fixed anchor, a VO model per agent and the UWB model.
//
// Frames: G is agent 1's local frame = the first pose of the ground truth
// (KITTI's cam0 of frame 0: x right, y down, z forward). Agent k's local
// frame L_k is its own first pose; S_G_Lk is known (as the paper assumes).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "covor/fusion/swarm_graph.h"
#include "covor/fusion/types.h"
#include "covor/ranging/uwb_simulator.h"
#include "covor/vo/simulated_vo.h"
#include "covor/vo/trajectory_io.h"

namespace covor::agent {

struct ScenarioConfig {
  int agents = 4;
  bool monocular = true;
  std::uint64_t seed = 1;
  vo::SimulatedVoConfig vo;
  ranging::UwbModelConfig uwb;
  std::vector<fusion::Anchor> anchors;  ///< default: the paper's anchor, see defaultAnchor()
  /// Camera -> antenna lever arm (camera frame, metres): 0.3 m above the camera.
  Eigen::Vector3d l_C_ant = Eigen::Vector3d(0.0, -0.3, 0.0);
  /// Unit "up" in G (KITTI cam0: -y).
  Eigen::Vector3d up_G = Eigen::Vector3d(0.0, -1.0, 0.0);
  /// Monocular initial scales lambda_0 are drawn log-uniformly from this range.
  double mono_scale_min = 0.5, mono_scale_max = 2.0;
  /// Prior on the first keyframe: pose is known (S_G_Lk), scale is not.
  double prior_sigma_trans = 0.01, prior_sigma_rot = 1e-3;
  double prior_sigma_log_scale_mono = 2.0, prior_sigma_log_scale_stereo = 0.01;
  /// Optional real odometry (one pose per ground-truth frame, KITTI or TUM).
  std::string vo_trajectory;
  /// Its poses when they were read already (the agent's configuration reads
  /// them); null: buildScenario reads vo_trajectory.
  std::shared_ptr<const vo::Trajectory> vo_poses;
  /// Robots whose clocks are off: agent -> its clock minus the true swarm
  /// time [s]. Its keyframes and the ranges it measures carry stamps that far
  /// from when they were taken (docs/clocks.md). None by default.
  std::map<fusion::AgentId, double> clock_offset_s;
};

/// The paper's single anchor at [-50, 150, 10] m (x-y horizontal, z up),
/// i.e. (-50, -10, 150) in KITTI cam0 coordinates.
fusion::Anchor defaultAnchor();

struct AgentTruth {
  fusion::AgentId id = 0;
  vo::Trajectory gt;  ///< swarm time (starts at 0), T_G_C metric
  fusion::Sim3d S_G_L;  ///< rigid
  std::size_t first_frame = 0;  ///< index into the source trajectory
};

/// A long mission from a short ground truth: the trajectory driven `laps`
/// times, every other lap backwards along the same path (so that it stays in
/// reach of the same anchor and never jumps), the times going on at the
/// ground truth's mean frame period. laps >= 1; one lap returns `gt`.
vo::Trajectory backAndForth(const vo::Trajectory& gt, int laps);

/// Splits a ground-truth trajectory into k equal consecutive segments; agent
/// ids are 1..k.
std::vector<AgentTruth> splitTrajectory(const vo::Trajectory& gt, int k);

/// One keyframe or range in swarm-time order.
struct Event {
  enum class Kind { kKeyframe, kInterRange, kAnchorRange } kind = Kind::kKeyframe;
  double t = 0.0;
  fusion::KeyframeMeasurement kf;
  fusion::Sim3d S_G_C_true;  ///< keyframes: truth incl. the VO scale
  ranging::RangeSample range;
};

struct Scenario {
  std::vector<AgentTruth> agents;
  std::vector<fusion::AgentSetup> setups;  ///< for the fusion (scale unknown if monocular)
  std::vector<double> true_initial_scale;  ///< lambda_0 per agent (for the VO-only baseline)
  std::vector<fusion::Anchor> anchors;
  std::vector<Event> events;  ///< sorted by time (keyframes before ranges at equal time)
};

/// Builds the full event list deterministically from the seed.
Scenario buildScenario(const vo::Trajectory& gt, const ScenarioConfig& config);

/// Inserts one event into a graph (anchor ranges only when `anchors`).
/// With `wire_form`, each measurement goes in as the daemons insert it: through
/// the wire encoding (net::quantise), so that the result is theirs bit for bit.
fusion::AddResult feedEvent(fusion::SwarmGraph& graph, const Event& e, bool anchors = true, bool wire_form = false);

/// Only the keyframe events of one agent, for the VO model.
std::vector<Event> agentKeyframes(const Scenario& s, fusion::AgentId a);

/// A VO trajectory of one agent (the odometry source "trajectory") as its
/// keyframes, chosen by `policy`: the agent's local frame is the first pose,
/// swarm time starts at its time, the scale is the trajectory's own (unknown
/// to the fusion). Empty for an empty trajectory.
std::vector<Event> trajectoryKeyframes(const vo::Trajectory& traj, fusion::AgentId agent,
                                       const vo::KeyframePolicy& policy = {});

}  // namespace covor::agent
