#include "covor/vo/simulated_vo.h"

#include <algorithm>
#include <cmath>

namespace covor::vo {

double rotationAngle(const fusion::Sim3d& S) { return 2.0 * std::acos(std::min(1.0, std::abs(S.quat().w()))); }

bool isKeyframe(const KeyframePolicy& policy, const fusion::Sim3d& T_last_kf, double t_last_kf,
                const fusion::Sim3d& T_cur, double t_cur) {
  const fusion::Sim3d rel = T_last_kf.inverse() * T_cur;
  const double d = rel.translation().norm();
  const double angle = rotationAngle(rel);
  if (d >= policy.min_distance) return true;
  if (angle >= policy.min_rotation_deg * M_PI / 180.0) return true;
  return t_cur - t_last_kf >= policy.max_interval && d >= policy.min_motion;
}

SimulatedVo::SimulatedVo(fusion::AgentId agent, SimulatedVoConfig config, std::uint64_t seed)
    : agent_(agent), config_(config), rng_(seed), lambda_(config.monocular ? config.initial_scale : 1.0) {}

std::optional<SimulatedKeyframe> SimulatedVo::process(const GroundTruthFrame& frame) {
  using fusion::Sim3d;
  if (!started_) {
    started_ = true;
    T_G_last_ = frame.T_G_C;
    t_last_ = frame.t;
    S_L_last_ = Sim3d();  // the local frame L is the first keyframe
    SimulatedKeyframe kf;
    kf.meas.agent = agent_;
    kf.meas.id = next_id_++;
    kf.meas.t = frame.t;
    kf.meas.S_L_Ck = S_L_last_;
    kf.S_G_C_true = Sim3d(frame.T_G_C.quat(), frame.T_G_C.translation(), std::log(lambda_));
    return kf;
  }
  if (!(frame.t > t_last_)) return std::nullopt;
  if (!isKeyframe(config_.policy, T_G_last_, t_last_, frame.T_G_C, frame.t)) return std::nullopt;

  const Sim3d T_rel = T_G_last_.inverse() * frame.T_G_C;  // metric
  const double d = std::max(T_rel.translation().norm(), config_.min_sigma_distance);
  const Eigen::Vector3d s_rot = config_.sigma_rot * std::sqrt(d);
  const double s_tr = config_.sigma_trans_frac * d;
  const double s_ls =
      (config_.monocular ? config_.sigma_log_scale : config_.sigma_log_scale_stereo) * std::sqrt(d);
  Eigen::Vector3d n_phi, n_t;
  for (int i = 0; i < 3; ++i) n_phi(i) = s_rot(i) * normal_(rng_);
  for (int i = 0; i < 3; ++i) n_t(i) = s_tr * normal_(rng_);
  const double n_s = s_ls * normal_(rng_);

  fusion::Vec7 xi_rot = fusion::Vec7::Zero();
  xi_rot.segment<3>(3) = n_phi;
  const Eigen::Quaterniond q_meas = T_rel.quat() * Sim3d::exp(xi_rot).quat();
  const double lambda_i = lambda_;
  const Sim3d Z(q_meas, (T_rel.translation() + n_t) / lambda_i, 0.0);
  lambda_ *= std::exp(n_s);

  SimulatedKeyframe kf;
  kf.meas.agent = agent_;
  kf.meas.id = next_id_++;
  kf.meas.t = frame.t;
  S_L_last_ = S_L_last_ * Z;
  kf.meas.S_L_Ck = S_L_last_;
  // Information in the tangent of Log(Z^-1 S_i^-1 S_j): translation in VO units.
  kf.meas.info_odom = fusion::makeInformation(s_tr / lambda_i, s_rot, s_ls);
  kf.S_G_C_true = Sim3d(frame.T_G_C.quat(), frame.T_G_C.translation(), std::log(lambda_));
  T_G_last_ = frame.T_G_C;
  t_last_ = frame.t;
  return kf;
}

}  // namespace covor::vo
