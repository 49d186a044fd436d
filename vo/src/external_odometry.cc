#include "covor/vo/external_odometry.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdio>

#include "covor/fusion/sim3_manifold.h"

namespace covor::vo {

const char* toString(PoseReject r) {
  switch (r) {
    case PoseReject::kNonFinite: return "non_finite";
    case PoseReject::kImpossible: return "impossible";
    case PoseReject::kBadQuaternion: return "bad_quaternion";
    case PoseReject::kOutOfOrder: return "out_of_order";
    case PoseReject::kOtherFrame: return "other_frame";
    case PoseReject::kOffClock: return "off_clock";
    case PoseReject::kOtherHost: return "other_host";
    case PoseReject::kOtherSource: return "other_publisher";
    case PoseReject::kCount: break;
  }
  return "?";
}

const char* toString(Relink r) {
  switch (r) {
    case Relink::kGap: return "gap";
    case Relink::kSpeed: return "speed";
    case Relink::kStep: return "step";
    case Relink::kTurn: return "turn";
    case Relink::kCount: break;
  }
  return "?";
}

fusion::Sim3d opticalInRep103Body() {
  Eigen::Matrix3d R;
  R << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  return fusion::Sim3d(Eigen::Quaterniond(R), Eigen::Vector3d::Zero(), 0.0);
}

ExternalOdometry::ExternalOdometry(fusion::AgentId agent, ExternalOdometryConfig config)
    : agent_(agent), cfg_(std::move(config)) {
  assert(cfg_.sigma_trans_frac > 0 && cfg_.sigma_rot > 0 && cfg_.sigma_log_scale > 0);
  assert(cfg_.relink_sigma_spacings > 0 && cfg_.relink_sigma_rot > 0 && cfg_.relink_sigma_log_scale > 0);
}

bool plausibleSegment(const SegmentState& s) {
  // A NaN or an infinity fails each comparison.
  return std::abs(s.S_L_O.quat().norm() - 1.0) < 1e-6 && s.S_L_O.translation().norm() <= kMaxPosition &&
         std::abs(s.S_L_O.logScale()) <= fusion::kMaxLogScale;
}

void ExternalOdometry::resumeAfter(const fusion::KeyframeMeasurement& last, double spacing,
                                   std::optional<SegmentState> state) {
  // A state of any value (the sidecar is a file): libFuzzer found that one
  // with log s = -inf was continued, and every pose after it had no scale.
  if (state && !plausibleSegment(*state)) state.reset();
  next_id_ = last.id + 1;
  last_kf_ = {last.t, last.S_L_Ck};
  t_last_ = last.t;
  spacing_ = spacing;
  source_.reset();
  resumed_ = true;
  started_ = false;
  resume_state_ = std::move(state);
}

fusion::KeyframeMeasurement ExternalOdometry::keyframeAt(double t, const fusion::Sim3d& S_L_C,
                                                         const fusion::Mat7& info) {
  fusion::KeyframeMeasurement k;
  k.agent = agent_;
  k.id = next_id_++;
  k.t = t;
  k.S_L_Ck = S_L_C;
  k.info_odom = info;
  if (last_kf_) {
    spacing_ = (last_kf_->second.inverse() * S_L_C).translation().norm();
    if (t > last_kf_->first) kf_interval_ = t - last_kf_->first;
  }
  last_kf_ = {t, S_L_C};
  ++stats_.keyframes;
  return k;
}

fusion::Sim3d ExternalOdometry::startSegment(const fusion::Sim3d& S_O_C, double t, ExternalOdometryOutput& out) {
  if (!last_kf_) {  // the very first pose: L is the camera here
    S_L_O_ = S_O_C.inverse();
    started_ = true;
    out.keyframe = keyframeAt(t, fusion::Sim3d(), fusion::Mat7::Identity());
    return fusion::Sim3d();
  }
  // Anchored at the last keyframe: the camera moved meanwhile by an unknown
  // amount, about the last keyframes' speed over the gap.
  const fusion::Sim3d S_L_C = last_kf_->second;
  S_L_O_ = S_L_C * S_O_C.inverse();
  started_ = true;
  const double gap = std::max(0.0, t - last_kf_->first);
  const double spacing = std::max({spacing_, cfg_.keyframes.min_motion, 0.01 * cfg_.keyframes.min_distance});
  // At most a million spacings: after a gap of any length (a journal's last
  // keyframe from long ago) the information stays positive (found by
  // tests/fuzz: a gap of 1e300 s gave 0).
  const double travel = spacing * std::min(gap / std::max(kf_interval_, 1e-3), 1e6);
  const double sigma_t = cfg_.relink_sigma_spacings * std::max(spacing, travel);
  out.keyframe = keyframeAt(t, S_L_C, fusion::makeInformation(sigma_t, cfg_.relink_sigma_rot,
                                                              cfg_.relink_sigma_log_scale));
  return S_L_C;
}

ExternalOdometryOutput ExternalOdometry::process(const PoseReading& r) {
  ExternalOdometryOutput out;
  auto reject = [&](PoseReject why) {
    ++stats_.rejected[static_cast<int>(why)];
    out.rejected = why;
    return out;
  };
  if (!std::isfinite(r.t) || !std::isfinite(r.t_received) || !r.p_O_B.allFinite() || !r.q_O_B_xyzw.allFinite())
    return reject(PoseReject::kNonFinite);
  if (!(r.p_O_B.norm() <= kMaxPosition)) return reject(PoseReject::kImpossible);
  const double qn = r.q_O_B_xyzw.norm();
  if (!(std::abs(qn - 1.0) <= cfg_.quaternion_tolerance)) return reject(PoseReject::kBadQuaternion);
  if (cfg_.max_stamp_offset_s > 0 && !(std::abs(r.t - r.t_received) <= cfg_.max_stamp_offset_s))
    return reject(PoseReject::kOffClock);
  if (r.other_host) return reject(PoseReject::kOtherHost);
  // Another publisher while the one taken goes on; after its silence, a new
  // one is taken (and the gap re-links).
  if (r.source != 0 && source_ && *source_ != 0 && r.source != *source_ && !(r.t - t_last_ > cfg_.max_gap_s))
    return reject(PoseReject::kOtherSource);
  if (!(r.t > t_last_)) return reject(PoseReject::kOutOfOrder);
  if (!frame_id_) {
    frame_id_ = r.frame_id;
    child_frame_id_ = r.child_frame_id;
  } else if (r.frame_id != *frame_id_ || r.child_frame_id != *child_frame_id_) {
    return reject(PoseReject::kOtherFrame);
  }
  const Eigen::Vector4d qv = r.q_O_B_xyzw / qn;
  const Eigen::Quaterniond q_O_B(qv[3], qv[0], qv[1], qv[2]);
  const fusion::Sim3d S_O_C = fusion::Sim3d(q_O_B, r.p_O_B, 0.0) * cfg_.S_B_C;
  ++stats_.poses;
  source_ = r.source;

  std::string why;
  std::optional<Relink> cause;
  bool continued = false;
  if (resumed_ && resume_state_ && r.frame_id == resume_state_->frame_id &&
      r.child_frame_id == resume_state_->child_frame_id) {
    // The VO may have gone on in its frame while the daemon was down.
    const fusion::Sim3d S_L_C = resume_state_->S_L_O * S_O_C;
    const fusion::Sim3d rel = last_kf_->second.inverse() * S_L_C;
    const double gap = std::max(0.0, r.t - last_kf_->first);
    const double spacing = std::max({spacing_, cfg_.keyframes.min_motion, 0.01 * cfg_.keyframes.min_distance});
    const double reach = 3.0 * std::max(spacing, spacing * gap / std::max(kf_interval_, 1e-3));
    if (rel.translation().norm() <= reach && rotationAngle(rel) <= 0.3) {  // continued: on to the keyframe policy
      S_L_O_ = resume_state_->S_L_O;
      started_ = true;
      resumed_ = false;
      stats_.resume_continued = true;
      ++stats_.segments;
      continued = true;
    }
  }
  if (resumed_) {
    why = "resume";
    stats_.resume_continued = false;
  } else if (started_ && !continued) {
    const double dt = r.t - t_last_;
    char text[96] = "";
    const fusion::Sim3d rel = S_O_C_last_.inverse() * S_O_C;
    const double step = rel.translation().norm();
    const double spacing = std::max(spacing_, cfg_.keyframes.min_distance) * std::max(1.0, dt / kf_interval_);
    const double turn = rotationAngle(rel);
    if (dt > cfg_.max_gap_s) {
      cause = Relink::kGap;
      std::snprintf(text, sizeof text, "a gap of %.2f s", dt);
    } else if (cfg_.max_speed > 0 && step > cfg_.max_speed * dt) {
      cause = Relink::kSpeed;
      std::snprintf(text, sizeof text, "a step of %.3g units in %.3f s", step, dt);
    } else if (cfg_.max_step_spacings > 0 && step > cfg_.max_step_spacings * spacing) {
      cause = Relink::kStep;
      std::snprintf(text, sizeof text, "a step of %.3g units (%.0f keyframe spacings) in %.3f s", step,
                    step / spacing, dt);
    } else if (cfg_.max_turn_rate > 0 && turn > cfg_.max_turn_rate * dt) {
      cause = Relink::kTurn;
      std::snprintf(text, sizeof text, "a turn of %.1f deg in %.3f s", turn * 180.0 / M_PI, dt);
    }
    why = text;
  }
  t_last_ = r.t;
  S_O_C_last_ = S_O_C;
  if (!started_ || !why.empty()) {
    if (cause && !resumed_) {
      out.relink = cause;
      out.relink_reason = why;
      ++stats_.relinks;
      ++stats_.relinks_by[static_cast<std::size_t>(*cause)];
    }
    resumed_ = false;
    ++stats_.segments;
    out.S_L_C = startSegment(S_O_C, r.t, out);
    return out;
  }
  out.S_L_C = S_L_O_ * S_O_C;
  assert(last_kf_);
  if (isKeyframe(cfg_.keyframes, last_kf_->second, last_kf_->first, out.S_L_C, r.t)) {
    const double step = (last_kf_->second.inverse() * out.S_L_C).translation().norm();
    const double sigma_t =
        cfg_.sigma_trans_frac * std::max({step, cfg_.keyframes.min_motion, 0.01 * cfg_.keyframes.min_distance});
    out.keyframe = keyframeAt(r.t, out.S_L_C, fusion::makeInformation(sigma_t, cfg_.sigma_rot, cfg_.sigma_log_scale));
  }
  return out;
}

}  // namespace covor::vo
