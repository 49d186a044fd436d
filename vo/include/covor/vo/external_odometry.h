// Keyframes from another VO or VIO's pose stream (a ROS 2 odometry topic:
// ORB-SLAM3, VINS-Fusion, OpenVINS, RTAB-Map, ...), pure: the agent's odometry
// thread hands it each pose its transport took, and it gives the keyframe
// measurements that the built-in VO would (docs/external_odometry.md).
//
// Frames: O is the external odometry's frame (its `frame_id`), B the frame it
// tracks (`child_frame_id`), C the camera frame that CoVOR's keyframes are
// of (x right, y down, z forward; docs/notation.md), and L this agent's local
// frame: C at its first keyframe. S_B_C is fixed (configuration); for a
// REP 103 body frame (x forward, y left, z up) it is the optical rotation.
//
// Segments: a silence longer than `max_gap_s`, a step faster than
// `max_speed`, a step longer than `max_step_spacings` keyframe spacings or a
// turn faster than `max_turn_rate` means that the external odometry lost
// track or restarted, and
// its new poses need not continue its old frame (nor, for a monocular VO, its
// scale). The first pose after either starts a new segment anchored at the
// last keyframe, and its keyframe's relative motion is a weak re-link
// (identity with relink_* covariance), as the built-in VO does after a
// tracking loss. A restarted daemon resumes after its last journalled
// keyframe (resumeAfter): it continues the earlier run's segment when the VO
// went on in that frame, and re-links the same way otherwise.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>

#include "covor/fusion/sim3.h"
#include "covor/fusion/types.h"
#include "covor/vo/simulated_vo.h"

namespace covor::vo {

/// One pose of the external odometry, as its transport gave it.
struct PoseReading {
  double t = 0.0;           ///< swarm time [s] of the pose (its stamp)
  double t_received = 0.0;  ///< swarm time [s] when it was taken from the transport
  Eigen::Vector3d p_O_B = Eigen::Vector3d::Zero();     ///< B's origin in O
  Eigen::Vector4d q_O_B_xyzw = Eigen::Vector4d(0, 0, 0, 1);  ///< as received, not normalised
  std::string frame_id;        ///< O's name ("" if the message has none)
  std::string child_frame_id;  ///< B's name ("" if the message has none)
  /// The publisher that sent it (0: unknown). While the one taken goes on
  /// (within max_gap_s), another's poses are rejected: two VOs on one topic,
  /// e.g. another robot's.
  std::uint64_t source = 0;
  /// The transport found its publisher on a host that the configuration
  /// excludes (another robot's VO on a shared DDS domain).
  bool other_host = false;
};

struct ExternalOdometryConfig {
  /// Keyframe thresholds, in the external odometry's units (metres for a
  /// VIO; a monocular VO's own units otherwise).
  KeyframePolicy keyframes;
  /// The camera in the child frame (rotation and offset; the scale is 1).
  fusion::Sim3d S_B_C;
  /// Relative-motion noise per keyframe: translation as a fraction of the
  /// step (at least of keyframes.min_motion, and of 1 % of
  /// keyframes.min_distance), rotation [rad], log scale.
  double sigma_trans_frac = 0.03;
  double sigma_rot = 1e-3;
  double sigma_log_scale = 0.03;
  /// A longer silence [s] starts a new segment.
  double max_gap_s = 1.0;
  /// A step faster than this [units/s] starts a new segment (0: never).
  double max_speed = 0.0;
  /// A step between two consecutive poses longer than this many keyframe
  /// spacings starts a new segment (0: never). The spacing is the last
  /// keyframe spacing, at least keyframes.min_distance, times the time since
  /// the last pose in keyframe intervals when that is more than one. It is in
  /// the VO's own units, so it also watches a monocular VO, whose speed in
  /// units per second is unknown.
  double max_step_spacings = 0.0;
  /// A step that turns the camera faster than this [rad/s] starts a new
  /// segment (0: never); unit-free as well.
  double max_turn_rate = 0.0;
  /// A pose stamped further than this [s] from when it was received is
  /// rejected: its stamps are on another clock (a simulated time, another
  /// host's unsynchronised clock). 0: not checked.
  double max_stamp_offset_s = 0.0;
  /// A quaternion whose norm is further than this from 1 is rejected; others
  /// are normalised.
  double quaternion_tolerance = 0.01;
  /// The re-link's covariance: translation in keyframe spacings (at least the
  /// distance that the last spacing's speed covers over the gap), rotation
  /// [rad] and log scale.
  double relink_sigma_spacings = 2.0;
  double relink_sigma_rot = 0.05;
  double relink_sigma_log_scale = 0.7;
};

/// Positions beyond this [units] are not a VO's (10,000 km in metres).
constexpr double kMaxPosition = 1e7;

/// Why a pose was not used.
enum class PoseReject : int {
  kNonFinite = 0,  ///< NaN or infinity in the time, position or orientation
  kImpossible,     ///< a position further than kMaxPosition from the origin
  kBadQuaternion,  ///< its norm is not 1 (within quaternion_tolerance)
  kOutOfOrder,     ///< not later than the last pose taken (duplicates too)
  kOtherFrame,     ///< frame_id or child_frame_id differs from the first pose's
  kOffClock,       ///< stamped further than max_stamp_offset_s from its arrival
  kOtherHost,      ///< its publisher runs on a host that the configuration excludes
  kOtherSource,    ///< another publisher than the one taken, while that one goes on
  kCount
};
const char* toString(PoseReject r);

/// Why a new segment started (the VO lost track or restarted).
enum class Relink : int {
  kGap = 0,  ///< a silence longer than max_gap_s
  kSpeed,    ///< a step faster than max_speed
  kStep,     ///< a step longer than max_step_spacings keyframe spacings
  kTurn,     ///< a turn faster than max_turn_rate
  kCount
};
const char* toString(Relink r);

struct ExternalOdometryOutput {
  std::optional<PoseReject> rejected;
  /// A new keyframe of this agent (the first pose, a re-link, or the policy).
  std::optional<fusion::KeyframeMeasurement> keyframe;
  /// Set when this pose started a new segment: why (`relink_reason` in words).
  std::optional<Relink> relink;
  std::string relink_reason;
  fusion::Sim3d S_L_C;  ///< the camera in L at this pose (when not rejected)
};

/// A segment's frame, which a restarted daemon needs to continue it when the
/// VO went on running meanwhile (docs/external_odometry.md, "A restart").
struct SegmentState {
  std::string frame_id, child_frame_id;
  fusion::Sim3d S_L_O;  ///< the odometry's frame O in L
};

/// Whether a kept segment can be continued: a finite pose with a unit
/// quaternion, |log s| at most fusion::kMaxLogScale and its origin within
/// kMaxPosition. ExternalOdometry::resumeAfter drops any other (the first
/// pose then re-links).
bool plausibleSegment(const SegmentState& s);

struct ExternalOdometryStats {
  std::uint64_t poses = 0;      ///< taken
  std::uint64_t keyframes = 0;
  std::uint64_t relinks = 0;    ///< new segments after a gap or a jump (not the resume)
  std::array<std::uint64_t, static_cast<int>(Relink::kCount)> relinks_by{};  ///< and why
  std::uint64_t segments = 0;   ///< segments started or continued (the first, re-links, the resume)
  /// After resumeAfter: whether the first pose continued the earlier segment
  /// (the VO went on in the same frame) rather than re-linking weakly.
  std::optional<bool> resume_continued;
  std::array<std::uint64_t, static_cast<int>(PoseReject::kCount)> rejected{};
  std::uint64_t rejectedTotal() const {
    std::uint64_t n = 0;
    for (auto r : rejected) n += r;
    return n;
  }
};

class ExternalOdometry {
 public:
  ExternalOdometry(fusion::AgentId agent, ExternalOdometryConfig config);
  ExternalOdometryOutput process(const PoseReading& r);
  /// Continues an earlier run (a restarted daemon): keyframe ids go on after
  /// `last`, and poses up to its time are out of order. With the earlier
  /// run's segment (`state`), a first pose of the same frames that puts the
  /// camera where it can have got to since `last` (within three times the
  /// larger of the last keyframe spacing `spacing` [L units] and what that
  /// spacing's speed covers in the time since, and 0.3 rad) continues the
  /// segment: the VO went on in its frame, and its relative motions stay
  /// exact. Otherwise (or when `state` is not plausibleSegment) the first
  /// pose is a re-link anchored at `last`.
  void resumeAfter(const fusion::KeyframeMeasurement& last, double spacing,
                   std::optional<SegmentState> state = std::nullopt);
  const ExternalOdometryStats& stats() const { return stats_; }
  /// The current segment's odometry frame O in L (S_L_C = S_L_O * S_O_B * S_B_C),
  /// once a pose was taken since the start or the resume.
  std::optional<fusion::Sim3d> segmentFrame() const {
    return started_ ? std::optional<fusion::Sim3d>(S_L_O_) : std::nullopt;
  }
  /// The current segment, for a restart (segmentFrame() with the frame names).
  std::optional<SegmentState> segmentState() const {
    if (!started_ || !frame_id_) return std::nullopt;
    return SegmentState{*frame_id_, *child_frame_id_, S_L_O_};
  }

 private:
  fusion::Sim3d startSegment(const fusion::Sim3d& S_O_C, double t, ExternalOdometryOutput& out);
  fusion::KeyframeMeasurement keyframeAt(double t, const fusion::Sim3d& S_L_C, const fusion::Mat7& info);

  fusion::AgentId agent_;
  ExternalOdometryConfig cfg_;
  ExternalOdometryStats stats_;
  std::optional<std::string> frame_id_, child_frame_id_;
  fusion::KeyframeId next_id_ = 0;
  bool started_ = false;   ///< a segment is running
  bool resumed_ = false;   ///< resumeAfter: the next pose continues or re-links to last_kf_
  std::optional<SegmentState> resume_state_;  ///< the earlier run's segment
  double t_last_ = -1e300;  ///< the last pose taken
  std::optional<std::uint64_t> source_;  ///< and its publisher (when known)
  fusion::Sim3d S_O_C_last_;  ///< and its pose in O
  fusion::Sim3d S_L_O_;    ///< the current segment's frame in L
  std::optional<std::pair<double, fusion::Sim3d>> last_kf_;  ///< (t, S_L_Ck)
  double spacing_ = 0.0;       ///< [L units] the last keyframe spacing
  double kf_interval_ = 1.0;   ///< [s] and its interval
};

/// Which way the camera moves, in its own axes: a check of camera_in_child.
/// A ground robot's camera moves forward, along its +z; a camera frame that
/// moves along x or y, or backwards, means that the configured camera pose
/// in the child frame is not the real one (a REP 103 body taken as the
/// camera: it moves along x).
class MotionAxes {
 public:
  /// The step between two consecutive poses taken (in L).
  void add(const fusion::Sim3d& S_L_Cprev, const fusion::Sim3d& S_L_Ccur) {
    const Eigen::Vector3d d = (S_L_Cprev.inverse() * S_L_Ccur).translation();
    if (!d.allFinite()) return;
    sum_ += d;
    abs_ += d.cwiseAbs();
  }
  /// The path so far [units].
  double path() const { return abs_.sum(); }
  /// Each axis's share of the path (x, y, z), 0 before any motion.
  Eigen::Vector3d shares() const { return abs_.sum() > 0 ? Eigen::Vector3d(abs_ / abs_.sum()) : Eigen::Vector3d::Zero(); }
  /// True when the camera has moved for `min_path` and most of it (more than
  /// half) went forward along +z.
  bool forward(double min_path) const { return path() >= min_path && sum_.z() > 0.5 * path(); }
  /// True when it has moved for `min_path` and does not go forward.
  bool suspicious(double min_path) const { return path() >= min_path && !forward(min_path); }

 private:
  Eigen::Vector3d sum_ = Eigen::Vector3d::Zero(), abs_ = Eigen::Vector3d::Zero();
};

/// S_B_C for a child frame by REP 103 (x forward, y left, z up) with the
/// camera at its origin looking forward: the optical rotation, quaternion
/// (x, y, z, w) = (-0.5, 0.5, -0.5, 0.5).
fusion::Sim3d opticalInRep103Body();

}  // namespace covor::vo
