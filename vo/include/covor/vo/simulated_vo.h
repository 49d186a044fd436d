// Visual-odometry model driven by ground truth: keyframe selection plus
// relative-motion noise and a scale-drift random walk. The output is the same
// KeyframeMeasurement the real VO produces.
//
// Let lambda_k be the metres per VO unit at keyframe k (the true scale of
// S_G_Ck). Between keyframes i and j (distance d metres):
//   Z_Ci_Cj = ( R_ij Exp(n_phi), (t_ij + n_t) / lambda_i, scale 1 )
//   log lambda_j = log lambda_i + n_s
// with n_phi ~ N(0, diag(sigma_rot)^2 d) (camera axes: x right, y down,
// z forward), n_t ~ N(0, (sigma_trans_frac d)^2 I), n_s ~ N(0, sigma_log_scale^2 d).
// The information attached to Z is the inverse of that covariance (in VO
// units for the translation).
//
// Defaults: fitted to covor-vo's monocular VO on the real KITTI-06 frames
// 0-50 (../shared/data/kitti_odometry_06_frames000-050_gray; 29 keyframes,
// 2.1 m apart, 60 m), by comparing each keyframe-to-keyframe motion with the
// ground truth: rotation error rms per sqrt(m) about x/y/z 3.9e-4 / 9.3e-4 /
// 6.1e-4 rad (yaw drifts most, pitch least); translation 0.5 % along the
// motion and 0.7 % across it per step; log-scale variogram = white 0.5 % per
// step + random walk 4.1e-3 / sqrt(m). 28 steps give these to about +-15 %
// (the scale walk less well); docs/vo_model.md has the procedure.
#pragma once

#include <optional>
#include <random>

#include "covor/fusion/types.h"

namespace covor::vo {

struct KeyframePolicy {
  double min_distance = 2.5;      ///< [m] new keyframe after this translation
  double min_rotation_deg = 10.0; ///< or this rotation
  double max_interval = 1.0;      ///< [s] or this time, if the camera moved at all
  double min_motion = 0.05;       ///< [m] no keyframe on a standing camera
};

/// The rotation angle of S [rad, 0 to pi].
double rotationAngle(const fusion::Sim3d& S);

/// Decides whether the current frame becomes a keyframe (pure).
bool isKeyframe(const KeyframePolicy& policy, const fusion::Sim3d& T_last_kf,
                double t_last_kf, const fusion::Sim3d& T_cur, double t_cur);

struct SimulatedVoConfig {
  bool monocular = true;
  double initial_scale = 1.0;      ///< lambda_0, metres per VO unit (unknown to the fusion)
  /// Rotation noise per camera axis (x right, y down, z forward) [rad / sqrt(m)].
  Eigen::Vector3d sigma_rot = Eigen::Vector3d(3.9e-4, 9.3e-4, 6.1e-4);
  double sigma_trans_frac = 0.007; ///< translation noise per metre travelled
  double sigma_log_scale = 4.1e-3; ///< scale drift [1 / sqrt(m)] (monocular)
  double sigma_log_scale_stereo = 2e-4;
  double min_sigma_distance = 0.1; ///< [m] floor of d in the noise model
  KeyframePolicy policy;
};

/// One ground-truth frame of one agent.
struct GroundTruthFrame {
  double t = 0.0;
  fusion::Sim3d T_G_C;  ///< metric, rigid
};

struct SimulatedKeyframe {
  fusion::KeyframeMeasurement meas;
  fusion::Sim3d S_G_C_true;  ///< truth incl. lambda_k, for evaluation
};

class SimulatedVo {
 public:
  SimulatedVo(fusion::AgentId agent, SimulatedVoConfig config, std::uint64_t seed);
  /// Feeds one frame; returns a keyframe when the policy selects one.
  std::optional<SimulatedKeyframe> process(const GroundTruthFrame& frame);
  double currentScale() const { return lambda_; }

 private:
  fusion::AgentId agent_;
  SimulatedVoConfig config_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  bool started_ = false;
  fusion::KeyframeId next_id_ = 0;
  fusion::Sim3d T_G_last_;   ///< true pose of the last keyframe
  double t_last_ = 0.0;
  fusion::Sim3d S_L_last_;   ///< VO pose of the last keyframe
  double lambda_ = 1.0;
};

}  // namespace covor::vo
