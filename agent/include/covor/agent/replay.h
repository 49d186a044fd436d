// Offline replay: the whole pipeline in one process, deterministic from the
// scenario's seed. Used by covor-replay and the tests.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "covor/agent/scenario.h"
#include "covor/fusion/range_residuals.h"
#include "covor/fusion/solver.h"

namespace covor::agent {

enum class Mode { kVo, kVoInter, kVoInterAnchor };
const char* modeName(Mode m);

struct ReplayConfig {
  fusion::GraphConfig graph;
  fusion::SolverConfig solver;
  bool run_batch = true;  ///< also solve the full batch at the end (reference)
  /// Feed the measurements in their wire form, as the daemons insert them
  /// (net::quantise): the final estimate is then a swarm's bit for bit.
  bool wire_form = false;
  /// Also compute the information bound of the final estimate (marginal
  /// covariance of every keyframe; a few seconds for KITTI-00).
  bool bound = false;
};

struct Timing {
  double check_fusion_mean_ms = 0;
  double check_fusion_p99_ms = 0;
  double fusion_per_keyframe_p99_ms = 0;  ///< CheckFusion + DataFusion of one keyframe's update
  double fusion_per_keyframe_mean_ms = 0;  ///< sum of DataFusion time / keyframes
  double fusion_update_p99_ms = 0;         ///< over the updates that solved
  double fusion_update_max_ms = 0;
  double batch_total_ms = 0;   ///< the batch from dead reckoning (reference)
  double finish_ms = 0;        ///< the end-of-stream full solve
  double full_solves_ms = 0;   ///< part of the DataFusion total spent in full (whole-graph) solves
  double bound_ms = 0;         ///< marginal covariances for the information bound
  std::size_t updates = 0, solves = 0, keyframes = 0, full_solves = 0;
  std::size_t iterations = 0;          ///< LM iterations over all solves
  std::size_t recoveries = 0;          ///< updates that ran the recover_gated remedy
  double recoveries_ms = 0;            ///< part of the DataFusion total spent in those updates
  double window_keyframes_mean = 0;    ///< free keyframes per windowed solve
  /// Updates whose whole-graph solve was bounded (SolverConfig::whole_graph_max_keyframes).
  std::size_t bounded_instead_of_whole = 0;
};

struct ModeResult {
  Mode mode = Mode::kVo;
  std::map<fusion::AgentId, vo::Trajectory> incremental;  ///< final incremental estimate (after finish)
  std::map<fusion::AgentId, vo::Trajectory> online;       ///< incremental estimate before finish
  /// Each keyframe's estimate right after the update that followed its
  /// arrival: what the robot knew in real time (no later smoothing).
  std::map<fusion::AgentId, vo::Trajectory> realtime;
  /// Per realtime sample: the agent's scale was observed (FusionSolver::initialised).
  std::map<fusion::AgentId, std::vector<bool>> realtime_initialised;
  std::map<fusion::AgentId, vo::Trajectory> batch;        ///< full-batch reference
  /// The ranges per link at the final incremental estimate (fusion/range_residuals.h).
  std::vector<fusion::LinkResiduals> links;
  /// Per keyframe of the final estimate: position covariance in G [m^2]
  /// (ReplayConfig::bound; empty when not computed or not computable).
  std::map<fusion::AgentId, std::vector<Eigen::Matrix3d>> position_cov;
  /// With ReplayConfig::bound, every 10th keyframe of each agent: its error
  /// and latestCovariance right after its update (what the robot reports).
  struct LiveCovarianceSample {
    double err2 = 0, trace = 0, nees = 0;
  };
  std::map<fusion::AgentId, std::vector<LiveCovarianceSample>> live_cov;
  Timing timing;
  fusion::GraphCounters counters;
};

struct AgentMetrics {
  fusion::AgentId id = 0;
  std::size_t keyframes = 0;
  double path_m = 0;
  std::map<std::string, double> ate;        ///< raw, no alignment, per mode
  std::map<std::string, double> ate_batch;  ///< full batch, per fused mode
  std::map<std::string, double> ate_online;  ///< incremental, before the end-of-stream solve
  std::map<std::string, double> ate_realtime;  ///< each keyframe as estimated when it was the latest
  /// The same over the keyframes estimated once the agent's scale was observed
  /// (what a robot can navigate on), and how many keyframes came before that.
  std::map<std::string, double> ate_realtime_initialised;
  std::map<std::string, std::size_t> keyframes_before_initialised;
  std::map<std::string, double> ate_se3, ate_sim3, rpe;
  /// The KITTI benchmark's relative errors over 100..800 m segments, per mode:
  /// translation in %, rotation in degrees per 100 m (fusion::kittiSegmentErrors).
  std::map<std::string, double> kitti_t_pct, kitti_r_deg_100m;
  /// Final estimate's error per axis of G (RMSE of x, y, z), per fused mode.
  std::map<std::string, Eigen::Vector3d> ate_axes;
  /// Information bound: sqrt(mean trace of the position covariances), i.e. the
  /// ATE that an efficient estimator has in expectation on these measurements;
  /// and per axis. Per fused mode, only with ReplayConfig::bound.
  std::map<std::string, double> ate_bound;
  std::map<std::string, Eigen::Vector3d> ate_bound_axes;
  /// Mean normalised squared position error e' P^-1 e (3 for a consistent estimate).
  std::map<std::string, double> position_nees;
  /// The same for the real-time estimate and FusionSolver::latestCovariance:
  /// RMS of the error and of the reported sigma (sqrt trace), and mean NEES.
  std::map<std::string, double> live_rms_error, live_rms_sigma, live_nees;
  double final_scale_error = 0;  ///< |s_est / s_true - 1| at the last keyframe (anchor mode)
  double availability_anchor = 0;
  std::vector<double> availability_peers;  ///< fraction of time with >= 1, 2, .. peers
};

struct ReplayResult {
  std::vector<ModeResult> modes;
  std::vector<AgentMetrics> agents;
  std::map<std::string, double> joint_ate_se3;  ///< one alignment for all agents, per mode
  std::map<fusion::AgentId, vo::Trajectory> gt;  ///< keyframe ground truth in G
};

using ProgressFn = std::function<void(Mode, double fraction)>;

/// Runs the three modes (VO only; + inter-agent; + inter-agent + anchor).
ReplayResult runReplay(const Scenario& s, const ReplayConfig& config, const ProgressFn& progress);

/// Runs one fused mode (also used by benchmarks).
ModeResult runMode(const Scenario& s, const ReplayConfig& config, Mode mode,
                   const ProgressFn& progress);

/// report.json content.
nlohmann::json toJson(const ReplayResult& r, std::uint64_t seed, const ScenarioConfig& sc);

/// Writes DIR/report.json and DIR/<mode>/agent_<k>.tum (gt, vo, vo_inter, vo_inter_anchor).
void writeOutputs(const std::string& dir, const ReplayResult& r, const nlohmann::json& report);

/// A human-readable table.
std::string formatTable(const ReplayResult& r);

}  // namespace covor::agent
