// Another VO or VIO's poses as covor-agent's odometry: the pure keyframing
// stage (vo::ExternalOdometry) against a known trajectory, its rejections,
// segments and resume; and the ROS 2 topic input (net::RosPoseInput) over
// DDS (domain 180); covor-agent on such a topic (domains 181 and 182) and
// its probe (183); the bytes ROS 2 writes (184); a restart (185); the
// transform on /tf (187, 188).
#include <dds/dds.h>
#include <dds/ddsi/ddsi_serdata.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <spdlog/fmt/fmt.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <thread>

#include "covor/agent/agent_config.h"
#include "covor/agent/agent_node.h"
#include "covor/agent/device_probe.h"
#include "covor/agent/odometry_segment.h"
#include "covor/net/dds.h"
#include "covor/net/messages.h"
#include "covor/net/pose_output.h"
#include "covor/net/ros_odometry.h"
#include "covor/vo/external_odometry.h"
#include "file_logger.h"
#include "synthetic_drive.h"

using namespace covor;
using fusion::Sim3d;

namespace {

constexpr int kDomain = 180;

// The VIO's world frame O: z up, 30 degrees off G's heading, elsewhere.
Sim3d bodyStartInO() {
  return Sim3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.52, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(3, -2, 0.5),
               0.0);
}

// The pose readings of a REP 103 body (base_link) whose camera follows
// `drive` (camera poses in G), in O, scaled by `scale` about O's origin.
std::vector<vo::PoseReading> readingsOf(const vo::Trajectory& drive, double scale, double t0 = 0.0) {
  const Sim3d S_B_C = vo::opticalInRep103Body();
  const Sim3d S_O_G = bodyStartInO() * S_B_C * drive.front().S_W_C.inverse();
  std::vector<vo::PoseReading> out;
  for (const auto& p : drive) {
    const Sim3d S_O_B = S_O_G * p.S_W_C * S_B_C.inverse();
    vo::PoseReading r;
    r.t = t0 + p.t;
    r.t_received = r.t + 0.01;
    r.p_O_B = scale * S_O_B.translation();
    const Eigen::Quaterniond q = S_O_B.quat();
    r.q_O_B_xyzw = Eigen::Vector4d(q.x(), q.y(), q.z(), q.w());
    r.frame_id = "odom";
    r.child_frame_id = "base_link";
    out.push_back(r);
  }
  return out;
}

vo::ExternalOdometryConfig opticalConfig() {
  vo::ExternalOdometryConfig c;
  c.S_B_C = vo::opticalInRep103Body();
  c.max_stamp_offset_s = 1.0;
  // The agent's defaults: the drives below turn and stop, and none is a jump.
  c.max_step_spacings = 10.0;
  c.max_turn_rate = 4.0 * M_PI;
  return c;
}

double translationSigma(const fusion::Mat7& info) { return 1.0 / std::sqrt(info(0, 0)); }

}  // namespace

TEST(ExternalOdometry, TheOpticalRotationTakesARep103BodyToTheCamerasAxes) {
  const Sim3d S_B_C = vo::opticalInRep103Body();
  // The camera's forward z is the body's forward x, its right x the body's
  // -y (y is left), its down y the body's -z (z is up).
  EXPECT_LT((S_B_C * Eigen::Vector3d(0, 0, 1) - Eigen::Vector3d(1, 0, 0)).norm(), 1e-12);
  EXPECT_LT((S_B_C * Eigen::Vector3d(1, 0, 0) - Eigen::Vector3d(0, -1, 0)).norm(), 1e-12);
  EXPECT_LT((S_B_C * Eigen::Vector3d(0, 1, 0) - Eigen::Vector3d(0, 0, -1)).norm(), 1e-12);
  const Eigen::Quaterniond q = S_B_C.quat();
  const double sign = q.w() < 0 ? -1.0 : 1.0;  // docs: (x, y, z, w) = (-0.5, 0.5, -0.5, 0.5)
  EXPECT_NEAR(sign * q.x(), -0.5, 1e-12);
  EXPECT_NEAR(sign * q.y(), 0.5, 1e-12);
  EXPECT_NEAR(sign * q.z(), -0.5, 1e-12);
  EXPECT_NEAR(sign * q.w(), 0.5, 1e-12);
}

TEST(ExternalOdometry, KeyframesAreTheCamerasPosesInItsStartFrameAtTheVosScale) {
  const vo::Trajectory drive = test::syntheticDrive(400);  // 200 m at 5 m/s, 10 Hz
  const double scale = 0.5;
  const auto readings = readingsOf(drive, scale);
  vo::ExternalOdometry ext(3, opticalConfig());
  std::vector<fusion::KeyframeMeasurement> kfs;
  std::vector<std::size_t> at;
  for (std::size_t i = 0; i < readings.size(); ++i) {
    const auto out = ext.process(readings[i]);
    ASSERT_FALSE(out.rejected) << i;
    EXPECT_FALSE(out.relink);
    // Every pose, keyframe or not, is the camera in L.
    const Sim3d truth = drive.front().S_W_C.inverse() * drive[i].S_W_C;
    EXPECT_LT((out.S_L_C.translation() - scale * truth.translation()).norm(), 1e-9) << i;
    EXPECT_LT(out.S_L_C.quat().angularDistance(truth.quat()), 1e-9) << i;
    if (out.keyframe) {
      kfs.push_back(*out.keyframe);
      at.push_back(i);
    }
  }
  // The policy's keyframes, in VO units: every 2.5 units = 5 m at 5 m/s, i.e. each second.
  ASSERT_GE(kfs.size(), 38u);
  EXPECT_EQ(at.front(), 0u);
  for (std::size_t k = 0; k < kfs.size(); ++k) {
    EXPECT_EQ(kfs[k].agent, 3u);
    EXPECT_EQ(kfs[k].id, k);
    EXPECT_DOUBLE_EQ(kfs[k].t, readings[at[k]].t);
    if (k == 0) continue;
    EXPECT_TRUE(vo::isKeyframe(vo::KeyframePolicy{}, kfs[k - 1].S_L_Ck, kfs[k - 1].t, kfs[k].S_L_Ck, kfs[k].t));
    const double step = (kfs[k - 1].S_L_Ck.inverse() * kfs[k].S_L_Ck).translation().norm();
    EXPECT_NEAR(translationSigma(kfs[k].info_odom), 0.03 * step, 1e-9);
    EXPECT_NEAR(1.0 / std::sqrt(kfs[k].info_odom(3, 3)), 1e-3, 1e-12);
    EXPECT_NEAR(1.0 / std::sqrt(kfs[k].info_odom(6, 6)), 0.03, 1e-12);
  }
  EXPECT_EQ(ext.stats().poses, readings.size());
  EXPECT_EQ(ext.stats().keyframes, kfs.size());
  EXPECT_EQ(ext.stats().rejectedTotal(), 0u);

  // The camera goes forward along its z; the body taken as the camera would
  // go along x, and the check says so.
  for (bool optical : {true, false}) {
    auto cfg = opticalConfig();
    if (!optical) cfg.S_B_C = Sim3d();
    vo::ExternalOdometry e(3, cfg);
    vo::MotionAxes axes;
    std::optional<Sim3d> prev;
    for (const auto& r : readings) {
      const auto out = e.process(r);
      if (prev) axes.add(*prev, out.S_L_C);
      prev = out.S_L_C;
    }
    std::printf("camera_in_child %s: motion shares x %.2f y %.2f z %.2f over %.1f units\n",
                optical ? "optical" : "identity", axes.shares().x(), axes.shares().y(), axes.shares().z(), axes.path());
    EXPECT_GT(axes.path(), 99.0);
    EXPECT_EQ(axes.forward(25.0), optical);
    EXPECT_EQ(axes.suspicious(25.0), !optical);
    EXPECT_FALSE(axes.suspicious(1e6)) << "not before the path";
  }
}

TEST(ExternalOdometry, RejectsAndCountsWhatItCannotUseAndIsUnmovedByIt) {
  const vo::Trajectory drive = test::syntheticDrive(200);
  auto readings = readingsOf(drive, 1.0);
  for (auto& r : readings) r.source = 7;  // one publisher
  vo::ExternalOdometry clean(1, opticalConfig()), fed(1, opticalConfig());
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  std::array<std::uint64_t, static_cast<int>(vo::PoseReject::kCount)> expected{};
  auto bad = [&](vo::PoseReading r, vo::PoseReject why) {
    const auto out = fed.process(r);
    ASSERT_TRUE(out.rejected);
    EXPECT_EQ(*out.rejected, why) << vo::toString(why);
    EXPECT_FALSE(out.keyframe);
    ++expected[static_cast<std::size_t>(why)];
  };
  for (std::size_t i = 0; i < readings.size(); ++i) {
    const auto a = clean.process(readings[i]);
    const auto b = fed.process(readings[i]);
    ASSERT_FALSE(b.rejected) << i;
    ASSERT_EQ(a.keyframe.has_value(), b.keyframe.has_value()) << i;
    if (a.keyframe) {
      EXPECT_EQ(a.keyframe->id, b.keyframe->id);
      EXPECT_EQ(a.keyframe->S_L_Ck.translation(), b.keyframe->S_L_Ck.translation());
      EXPECT_EQ(a.keyframe->info_odom, b.keyframe->info_odom);
    }
    if (i % 20 != 5) continue;
    vo::PoseReading r = readings[i];
    r.t += 0.05;  // between this pose and the next
    r.t_received = r.t;
    auto v = r;
    v.p_O_B.y() = nan;
    bad(v, vo::PoseReject::kNonFinite);
    v = r;
    v.t = inf;
    bad(v, vo::PoseReject::kNonFinite);
    v = r;
    v.t_received = nan;
    bad(v, vo::PoseReject::kNonFinite);
    v = r;
    v.p_O_B.z() = -2e7;
    bad(v, vo::PoseReject::kImpossible);
    v = r;
    v.q_O_B_xyzw = Eigen::Vector4d::Zero();
    bad(v, vo::PoseReject::kBadQuaternion);
    v = r;
    v.q_O_B_xyzw *= 1.5;
    bad(v, vo::PoseReject::kBadQuaternion);
    bad(readings[i], vo::PoseReject::kOutOfOrder);  // the same again
    v = readings[i - 1];
    bad(v, vo::PoseReject::kOutOfOrder);
    v = r;
    v.child_frame_id = "imu_link";
    bad(v, vo::PoseReject::kOtherFrame);
    v = r;
    v.frame_id = "map";
    bad(v, vo::PoseReject::kOtherFrame);
    v = r;
    v.t_received = r.t + 3.0;  // a simulated clock, or another host's
    bad(v, vo::PoseReject::kOffClock);
    v = r;
    v.other_host = true;  // another robot's VO on the domain
    bad(v, vo::PoseReject::kOtherHost);
    v = r;
    v.source = 8;  // a second publisher on the topic
    bad(v, vo::PoseReject::kOtherSource);
  }
  EXPECT_EQ(fed.stats().rejected, expected);
  EXPECT_EQ(fed.stats().rejectedTotal(), 130u);
  EXPECT_EQ(fed.stats().poses, clean.stats().poses);
  EXPECT_EQ(fed.stats().keyframes, clean.stats().keyframes);
  // A quaternion a little off unit norm (rounded on the way) is normalised, not rejected.
  vo::PoseReading r = readings.back();
  r.t += 0.1;
  r.t_received = r.t;
  r.q_O_B_xyzw *= 1.004;
  EXPECT_FALSE(fed.process(r).rejected);
}

TEST(ExternalOdometry, TakesOnePublisherOfATopicThatTwoShare) {
  // Two robots' VOs on one topic, with the same frame names: robot 1's
  // (publisher 1) and robot 2's (publisher 2, another path), 50 ms apart.
  const vo::Trajectory drive = test::syntheticDrive(300);
  auto mine = readingsOf(drive, 1.0);
  for (auto& r : mine) r.source = 1;
  std::vector<vo::PoseReading> theirs;  // 5 s further along the path
  for (std::size_t i = 0; i < mine.size(); ++i) {
    theirs.push_back(mine[(i + 50) % mine.size()]);
    theirs.back().source = 2;
    theirs.back().t = mine[i].t + 0.05;
    theirs.back().t_received = mine[i].t_received + 0.05;
  }
  vo::ExternalOdometry alone(1, opticalConfig()), shared(1, opticalConfig());
  std::size_t keyframes = 0;
  for (std::size_t i = 0; i < 200; ++i) {  // robot 1's VO stops at 20 s
    const auto a = alone.process(mine[i]);
    const auto b = shared.process(mine[i]);
    ASSERT_FALSE(b.rejected) << i;
    ASSERT_EQ(a.keyframe.has_value(), b.keyframe.has_value()) << i;
    if (b.keyframe) {
      ++keyframes;
      EXPECT_EQ(a.keyframe->S_L_Ck.translation(), b.keyframe->S_L_Ck.translation());
    }
    const auto c = shared.process(theirs[i]);
    ASSERT_TRUE(c.rejected) << i;
    EXPECT_EQ(*c.rejected, vo::PoseReject::kOtherSource);
  }
  EXPECT_EQ(shared.stats().rejected[static_cast<std::size_t>(vo::PoseReject::kOtherSource)], 200u);
  EXPECT_EQ(shared.stats().keyframes, keyframes);
  // Robot 1's VO is silent: after max_gap_s (1 s) the other publisher is
  // taken, as a VO that restarted would be, with a re-link (the ranges
  // would then show whose it is).
  std::size_t rejected_after = 0, taken_after = 0;
  for (std::size_t i = 200; i < 300; ++i) {
    const auto c = shared.process(theirs[i]);
    if (c.rejected) {
      ++rejected_after;
      EXPECT_LE(theirs[i].t, mine[199].t + 1.0) << i;
    } else {
      ++taken_after;
      if (taken_after == 1) {
        EXPECT_TRUE(c.relink);
        EXPECT_EQ(c.relink, vo::Relink::kGap);
      }
    }
  }
  EXPECT_EQ(rejected_after, 9u);  // 20.05 ... 20.85 s, within 1 s of the last taken (19.9 s)
  EXPECT_EQ(taken_after, 91u);
}

TEST(ExternalOdometry, AVoThatRestartsStartsANewSegmentReLinkedToTheLastKeyframe) {
  const vo::Trajectory drive = test::syntheticDrive(400);
  vo::Trajectory first(drive.begin(), drive.begin() + 150), second(drive.begin() + 180, drive.end());
  // The VO is silent for 3 s, then starts again from its own origin at the
  // camera's new pose, with another scale.
  auto readings = readingsOf(first, 0.5);
  const auto again = readingsOf(second, 0.8, 0.0);  // second's own start is O's origin again
  readings.insert(readings.end(), again.begin(), again.end());
  vo::ExternalOdometry ext(1, opticalConfig());
  std::optional<fusion::KeyframeMeasurement> before, relink, after;
  int relinks = 0;
  for (const auto& r : readings) {
    const auto out = ext.process(r);
    ASSERT_FALSE(out.rejected);
    if (out.relink) {
      ++relinks;
      EXPECT_NE(out.relink_reason.find("gap"), std::string::npos) << out.relink_reason;
      EXPECT_EQ(out.relink, vo::Relink::kGap);
      ASSERT_TRUE(out.keyframe) << "the re-link is a keyframe";
      relink = out.keyframe;
      // Anchored where the last keyframe was, at identity.
      EXPECT_LT((out.S_L_C.translation() - before->S_L_Ck.translation()).norm(), 1e-12);
      continue;
    }
    if (out.keyframe && !relink) before = out.keyframe;
    if (out.keyframe && relink && !after) after = out.keyframe;
  }
  EXPECT_EQ(relinks, 1);
  EXPECT_EQ(ext.stats().relinks, 1u);
  ASSERT_TRUE(before && relink && after);
  EXPECT_EQ(relink->id, before->id + 1);
  EXPECT_EQ(after->id, relink->id + 1);
  // The re-link says little: the camera moved about 3.3 s x 5 m/s = 8 VO units.
  const double spacing = 2.5;  // the last keyframe spacing [VO units], the policy's min_distance
  EXPECT_GE(translationSigma(relink->info_odom), 2.0 * spacing * 3.0);
  EXPECT_NEAR(1.0 / std::sqrt(relink->info_odom(3, 3)), 0.05, 1e-12);
  EXPECT_NEAR(1.0 / std::sqrt(relink->info_odom(6, 6)), 0.7, 1e-12);
  // After it, the relative motions are the new segment's own, at its scale.
  const Sim3d rel = relink->S_L_Ck.inverse() * after->S_L_Ck;
  const std::size_t j = static_cast<std::size_t>(std::lround((after->t - 18.0) * 10.0));
  const Sim3d truth = drive[180].S_W_C.inverse() * drive[180 + j].S_W_C;
  EXPECT_LT((rel.translation() - 0.8 * truth.translation()).norm(), 1e-9);

  // A jump without a gap, 40 units in 0.1 s (16 keyframe spacings of 2.5):
  // max_speed (50 units/s) sees it, and so does max_step_spacings (10), which
  // needs no units and so watches a monocular VO too.
  auto jumpy = readingsOf(first, 1.0);
  for (std::size_t i = 100; i < jumpy.size(); ++i) jumpy[i].p_O_B += Eigen::Vector3d(40, 0, 0);
  struct Case { double max_speed, max_step_spacings; };
  for (const Case c : {Case{0, 0}, Case{50, 0}, Case{0, 10}, Case{0, 20}}) {
    auto cfg = opticalConfig();
    cfg.max_speed = c.max_speed;
    cfg.max_step_spacings = c.max_step_spacings;
    vo::ExternalOdometry e(1, cfg);
    std::string reason;
    for (const auto& r : jumpy) {
      const auto out = e.process(r);
      if (out.relink) reason = out.relink_reason;
    }
    const bool seen = c.max_speed > 0 || c.max_step_spacings == 10;
    EXPECT_EQ(e.stats().relinks, seen ? 1u : 0u) << c.max_speed << " " << c.max_step_spacings;
    const auto by = [&](vo::Relink k) { return e.stats().relinks_by[static_cast<std::size_t>(k)]; };
    EXPECT_EQ(by(vo::Relink::kSpeed), c.max_speed > 0 ? 1u : 0u);  // looked at first
    EXPECT_EQ(by(vo::Relink::kStep), c.max_speed == 0 && seen ? 1u : 0u);
    if (c.max_step_spacings == 10) {
      // The jump and the drive's own 0.5 units.
      EXPECT_EQ(reason, "a step of 40.5 units (16 keyframe spacings) in 0.100 s");
    }
  }
  // A VO that starts again where it is, with its heading reset: 90 degrees in
  // 0.1 s. Faster than max_turn_rate (720 deg/s, 72 degrees in 0.1 s).
  auto turned = readingsOf(first, 1.0);
  const Eigen::Quaterniond yaw(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()));
  for (std::size_t i = 100; i < turned.size(); ++i) {
    const Eigen::Vector4d& v = turned[i].q_O_B_xyzw;
    const Eigen::Quaterniond q = yaw * Eigen::Quaterniond(v[3], v[0], v[1], v[2]);
    turned[i].q_O_B_xyzw = Eigen::Vector4d(q.x(), q.y(), q.z(), q.w());
  }
  for (const double rate : {0.0, 4.0 * M_PI, 6.0 * M_PI}) {
    auto cfg = opticalConfig();
    cfg.max_turn_rate = rate;
    vo::ExternalOdometry e(1, cfg);
    std::string reason;
    for (const auto& r : turned) {
      const auto out = e.process(r);
      if (out.relink) reason = out.relink_reason;
    }
    EXPECT_EQ(e.stats().relinks, rate == 4.0 * M_PI ? 1u : 0u) << rate;
    EXPECT_EQ(e.stats().relinks_by[static_cast<std::size_t>(vo::Relink::kTurn)], e.stats().relinks);
    if (rate == 4.0 * M_PI) {
      ASSERT_EQ(reason.substr(0, 10), "a turn of ") << reason;
      EXPECT_NEAR(std::stod(reason.substr(10)), 90.0, 2.0) << reason;  // and the drive's own turn
    }
  }
}

TEST(ExternalOdometry, ARestartResumesAfterTheJournalsLastKeyframe) {
  const vo::Trajectory drive = test::syntheticDrive(100);
  const auto readings = readingsOf(drive, 1.0, 30.0);  // stamps 30-40 s
  fusion::KeyframeMeasurement last;
  last.agent = 1;
  last.id = 41;
  last.t = 30.25;
  last.S_L_Ck = Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(1, 2, 3), 0.0);
  vo::ExternalOdometry ext(1, opticalConfig());
  ext.resumeAfter(last, 2.0);
  std::vector<fusion::KeyframeMeasurement> kfs;
  for (const auto& r : readings) {
    const auto out = ext.process(r);
    EXPECT_EQ(out.rejected.has_value(), r.t <= 30.25) << r.t;
    EXPECT_FALSE(out.relink) << "a resume is not a VO restart";
    if (out.keyframe) kfs.push_back(*out.keyframe);
  }
  ASSERT_GE(kfs.size(), 5u);
  EXPECT_EQ(kfs[0].id, 42u);
  EXPECT_DOUBLE_EQ(kfs[0].t, 30.3);
  EXPECT_EQ(kfs[0].S_L_Ck.translation(), last.S_L_Ck.translation());
  EXPECT_GE(translationSigma(kfs[0].info_odom), 4.0);  // 2 spacings of 2 at least
  EXPECT_EQ(kfs[1].id, 43u);
  EXPECT_EQ(ext.stats().rejected[static_cast<int>(vo::PoseReject::kOutOfOrder)], 3u);  // 30.0, 30.1, 30.2
  EXPECT_EQ(ext.stats().relinks, 0u);
  EXPECT_EQ(ext.stats().resume_continued, false) << "no segment kept: re-linked";
}

TEST(ExternalOdometry, AReLinkAfterAGapOfAnyLengthKeepsPositiveInformation) {
  // A journal whose last keyframe is from long ago, or stamped absurdly
  // early: the re-link keyframe's translation is as weak as a million
  // spacings at the most, never free (information 0, which the graph refuses
  // as not positive definite). Found by libFuzzer (tests/fuzz).
  const vo::Trajectory drive = test::syntheticDrive(20);
  for (const double t_last : {29.0, 30.0 - 86400.0, -1e300}) {
    fusion::KeyframeMeasurement last;
    last.agent = 1;
    last.id = 7;
    last.t = t_last;
    vo::ExternalOdometry ext(1, opticalConfig());
    ext.resumeAfter(last, 2.0);
    std::optional<fusion::KeyframeMeasurement> first;
    for (const auto& r : readingsOf(drive, 1.0, 30.0))
      if (auto out = ext.process(r); out.keyframe && !first) first = out.keyframe;
    ASSERT_TRUE(first) << t_last;
    const double sigma = translationSigma(first->info_odom);
    EXPECT_TRUE(std::isfinite(sigma)) << t_last;
    EXPECT_GE(sigma, 4.0) << t_last;
    EXPECT_LE(sigma, 2.0 * 2.0 * 1e6 * (1 + 1e-9)) << t_last;  // 2 sigmas of a million spacings of 2
    EXPECT_GT(first->info_odom.diagonal().minCoeff(), 0.0) << t_last;
  }
}

TEST(ExternalOdometry, ARestartContinuesTheSegmentWhenTheVoWentOnInItsFrame) {
  const vo::Trajectory drive = test::syntheticDrive(300);
  const auto readings = readingsOf(drive, 0.5);
  // One run throughout, for reference.
  vo::ExternalOdometry whole(1, opticalConfig());
  std::vector<Sim3d> S_L_C;
  for (const auto& r : readings) S_L_C.push_back(whole.process(r).S_L_C);
  // A first run to 10 s; the daemon is down for 2 s while the VO goes on.
  vo::ExternalOdometry first(1, opticalConfig());
  std::optional<fusion::KeyframeMeasurement> last;
  double spacing = 0;
  for (std::size_t i = 0; i <= 100; ++i)
    if (const auto out = first.process(readings[i]); out.keyframe) {
      if (last) spacing = (last->S_L_Ck.inverse() * out.keyframe->S_L_Ck).translation().norm();
      last = out.keyframe;
    }
  ASSERT_TRUE(last && first.segmentState());
  const vo::SegmentState kept = *first.segmentState();
  EXPECT_EQ(kept.frame_id, "odom");
  EXPECT_EQ(kept.child_frame_id, "base_link");
  vo::ExternalOdometry again(1, opticalConfig());
  again.resumeAfter(*last, spacing, kept);
  std::optional<fusion::KeyframeMeasurement> next;
  for (std::size_t i = 120; i < readings.size(); ++i) {
    const auto out = again.process(readings[i]);
    ASSERT_FALSE(out.rejected);
    EXPECT_FALSE(out.relink);
    // The same poses in L as the uninterrupted run.
    EXPECT_LT((out.S_L_C.translation() - S_L_C[i].translation()).norm(), 1e-9) << i;
    if (out.keyframe && !next) next = out.keyframe;
  }
  EXPECT_EQ(again.stats().resume_continued, true);
  EXPECT_EQ(again.stats().relinks, 0u);
  ASSERT_TRUE(next);
  EXPECT_EQ(next->id, last->id + 1);
  const double step = (last->S_L_Ck.inverse() * next->S_L_Ck).translation().norm();
  EXPECT_NEAR(translationSigma(next->info_odom), 0.03 * step, 1e-9) << "an exact relative motion, not a re-link";

  // A VO that restarted meanwhile (a new origin) does not continue the kept frame.
  const vo::Trajectory later(drive.begin() + 120, drive.end());
  auto restarted = readingsOf(later, 0.5);
  vo::ExternalOdometry third(1, opticalConfig());
  third.resumeAfter(*last, spacing, kept);
  const auto out = third.process(restarted.front());
  EXPECT_EQ(third.stats().resume_continued, false);
  ASSERT_TRUE(out.keyframe);
  EXPECT_GE(translationSigma(out.keyframe->info_odom), 2.0 * spacing) << "the weak re-link";
  // Nor does one of other frames.
  vo::ExternalOdometry fourth(1, opticalConfig());
  vo::SegmentState other = kept;
  other.child_frame_id = "imu";
  fourth.resumeAfter(*last, spacing, other);
  fourth.process(readings[120]);
  EXPECT_EQ(fourth.stats().resume_continued, false);
  // Nor one that is no plausible pose (the sidecar is a file): the first pose
  // re-links, and every pose has a scale. libFuzzer found log s = -inf at the
  // last keyframe's position continued, and every pose after it at scale 0.
  const double inf = std::numeric_limits<double>::infinity();
  const Eigen::Vector3d at_last = last->S_L_Ck.translation();
  for (const Sim3d& bad : {Sim3d(kept.S_L_O.quat(), at_last, -inf), Sim3d(kept.S_L_O.quat(), at_last, 31.0),
                           Sim3d(kept.S_L_O.quat(), Eigen::Vector3d(1e8, 0, 0), 0.0),
                           Sim3d(kept.S_L_O.quat(), Eigen::Vector3d(std::nan(""), 0, 0), 0.0)}) {
    vo::SegmentState corrupt = kept;
    corrupt.S_L_O = bad;
    EXPECT_FALSE(vo::plausibleSegment(corrupt));
    vo::ExternalOdometry fifth(1, opticalConfig());
    fifth.resumeAfter(*last, spacing, corrupt);
    for (std::size_t i = 120; i < 140; ++i) {
      const auto o = fifth.process(readings[i]);
      ASSERT_FALSE(o.rejected);
      EXPECT_TRUE(std::isfinite(o.S_L_C.logScale()) && o.S_L_C.translation().allFinite()) << i;
    }
    EXPECT_EQ(fifth.stats().resume_continued, false) << bad.logScale();
  }
  EXPECT_TRUE(vo::plausibleSegment(kept));
}

TEST(OdometrySegment, AFileRoundTripsAndOneOfNoPlausiblePoseIsRefusedWithItsReason) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "covor_segment_file";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "odometry_segment.json").string();
  const auto write = [&](const std::string& content) { std::ofstream(path) << content; };
  const double epoch = 1766000000.25;
  const vo::SegmentState kept{"odom", "base_link",
                              Sim3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY())),
                                    Eigen::Vector3d(1.5, -0.2, 40.0), std::log(0.5))};
  std::string why;
  EXPECT_FALSE(agent::readSegment(path, epoch, why));
  EXPECT_EQ(why, "none kept");
  write(agent::segmentJson(kept, epoch));
  const auto back = agent::readSegment(path, epoch, why);
  ASSERT_TRUE(back) << why;
  EXPECT_EQ(back->frame_id, "odom");
  EXPECT_EQ(back->child_frame_id, "base_link");
  EXPECT_LT((back->S_L_O.translation() - kept.S_L_O.translation()).norm(), 1e-12);
  EXPECT_NEAR(back->S_L_O.logScale(), std::log(0.5), 1e-12);
  EXPECT_LT(back->S_L_O.quat().angularDistance(kept.S_L_O.quat()), 1e-12);
  EXPECT_FALSE(agent::readSegment(path, epoch + 1.0, why));
  EXPECT_EQ(why, "of another mission");
  // A file of no plausible pose: finite, but a scale of 0 in double precision,
  // or an origin 1e8 units away. The restart then re-links.
  for (const Sim3d& bad : {Sim3d(kept.S_L_O.quat(), kept.S_L_O.translation(), -1000.0),
                           Sim3d(kept.S_L_O.quat(), Eigen::Vector3d(1e8, 0, 0), 0.0)}) {
    write(agent::segmentJson({"odom", "base_link", bad}, epoch));
    EXPECT_FALSE(agent::readSegment(path, epoch, why));
    EXPECT_EQ(why.rfind("unreadable: S_L_O: not a plausible pose (a unit quaternion, |log_s| at most 30, t within "
                        "1e+07)", 0),
              0u)
        << why;
  }
  for (const std::string& broken :
       {std::string("{"), std::string("{\"epoch_unix\": 1766000000.25}"),
        std::string("{\"epoch_unix\": 1766000000.25, \"frame_id\": \"odom\", \"child_frame_id\": \"b\", "
                    "\"S_L_O\": {\"t\": [0, 0], \"q_xyzw\": [0, 0, 0, 1], \"log_s\": 0}}")}) {
    write(broken);
    EXPECT_FALSE(agent::readSegment(path, epoch, why)) << broken;
    EXPECT_EQ(why.rfind("unreadable: ", 0), 0u) << why;
  }
  std::filesystem::remove_all(dir);
}

TEST(RosPoseInput, ConvertsRos2MessagesAsTheyAre) {
  nav_msgs_msg_dds__Odometry_ m{};
  m.header.stamp.sec = 1765000000;
  m.header.stamp.nanosec = 250000000;
  char odom[] = "odom", base[] = "base_link";
  m.header.frame_id = odom;
  m.child_frame_id = base;
  m.pose.pose.position = {1.5, -2.0, 0.25};
  m.pose.pose.orientation = {0.0, 0.0, 0.6, 0.8};
  auto p = net::fromRos(m);
  EXPECT_DOUBLE_EQ(p.stamp_s, 1765000000.25);
  EXPECT_EQ(p.frame_id, "odom");
  EXPECT_EQ(p.child_frame_id, "base_link");
  EXPECT_EQ(p.p, Eigen::Vector3d(1.5, -2.0, 0.25));
  EXPECT_EQ(p.q_xyzw, Eigen::Vector4d(0.0, 0.0, 0.6, 0.8));
  m.header.stamp.nanosec = 1000000000;  // not a builtin_interfaces/Time
  EXPECT_TRUE(std::isnan(net::fromRos(m).stamp_s));
  m.header.frame_id = nullptr;  // as an empty string
  m.child_frame_id = nullptr;
  p = net::fromRos(m);
  EXPECT_EQ(p.frame_id, "");
  EXPECT_EQ(p.child_frame_id, "");
  geometry_msgs_msg_dds__PoseStamped_ ps{};
  ps.header.stamp.sec = -2;  // before 1970: a time all the same
  ps.header.stamp.nanosec = 500000000;
  ps.header.frame_id = odom;
  ps.pose.position = {3.0, 2.0, 1.0};
  ps.pose.orientation = {1.0, 0.0, 0.0, 0.0};
  p = net::fromRos(ps);
  EXPECT_DOUBLE_EQ(p.stamp_s, -1.5);
  EXPECT_EQ(p.frame_id, "odom");
  EXPECT_EQ(p.child_frame_id, "") << "a PoseStamped names no child frame";
  EXPECT_EQ(p.p, Eigen::Vector3d(3.0, 2.0, 1.0));
  EXPECT_EQ(p.q_xyzw, Eigen::Vector4d(1.0, 0.0, 0.0, 0.0));
  geometry_msgs_msg_dds__PoseWithCovarianceStamped_ pc{};
  pc.header.frame_id = base;
  pc.pose.pose.position = {-1.0, 0.0, 4.0};
  pc.pose.pose.orientation = {0.0, 1.0, 0.0, 0.0};
  p = net::fromRos(pc);
  EXPECT_EQ(p.frame_id, "base_link");
  EXPECT_EQ(p.p, Eigen::Vector3d(-1.0, 0.0, 4.0));
  EXPECT_EQ(p.q_xyzw, Eigen::Vector4d(0.0, 1.0, 0.0, 0.0));
  EXPECT_EQ(net::rosTypeFromDds("geometry_msgs::msg::dds_::PoseStamped_"), "geometry_msgs/msg/PoseStamped");
  EXPECT_EQ(net::rosTypeFromDds("covor_msg::KeyframeMsg"), "covor_msg::KeyframeMsg");
  EXPECT_EQ(net::rosTypeFromDds("a::msg::dds_::_"), "a::msg::dds_::_");
  EXPECT_EQ(net::rosPoseTypeFromName("nav_msgs/Odometry"), net::RosPoseType::kOdometry);
  EXPECT_EQ(net::rosPoseTypeFromName("geometry_msgs/msg/PoseStamped"), net::RosPoseType::kPoseStamped);
  EXPECT_EQ(net::rosPoseTypeFromName("geometry_msgs/PoseWithCovarianceStamped"),
            net::RosPoseType::kPoseWithCovarianceStamped);
  EXPECT_FALSE(net::rosPoseTypeFromName("nav_msgs/msg/Path"));
}

TEST(RosPoseInput, TakesWhatReliableAndBestEffortPublishersSend) {
  std::printf("DDS domain %d\n", kDomain);
  const std::string xml = net::loopbackConfig(20, false);
  net::RosPoseInput in(kDomain, xml, "/vio/odometry", net::RosPoseType::kOdometry);
  EXPECT_EQ(in.ddsTopic(), "rt/vio/odometry");
  net::Participant pp(kDomain, xml);
  net::Topic topic(pp, &nav_msgs_msg_dds__Odometry__desc, "rt/vio/odometry");
  // rclcpp's default publisher (reliable, volatile, keep last 10) and the
  // sensor-data profile (best effort).
  std::vector<dds_entity_t> writers;
  for (bool reliable : {true, false}) {
    writers.push_back(dds_create_writer(pp.get(), topic.get(), net::Qos::ros(10, reliable)->get(), nullptr));
    ASSERT_GT(writers.back(), 0);
  }
  for (int i = 0; i < 100 && in.publishers() < 2; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ASSERT_EQ(in.publishers(), 2u) << "the reader matches both";
  // Discovery settles on both sides: wait until a writer sees the reader too.
  for (dds_entity_t w : writers)
    for (int i = 0; i < 100; ++i) {
      dds_publication_matched_status_t st{};
      dds_get_publication_matched_status(w, &st);
      if (st.current_count > 0) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  char odom[] = "odom", base[] = "base_link";
  for (int i = 0; i < 20; ++i) {
    nav_msgs_msg_dds__Odometry_ m{};
    m.header.stamp.sec = 100 + i;
    m.header.stamp.nanosec = 5;
    m.header.frame_id = odom;
    m.child_frame_id = base;
    m.pose.pose.position = {static_cast<double>(i), 0.5, -0.5};
    m.pose.pose.orientation = {0, 0, 0, 1};
    ASSERT_EQ(dds_write(writers[static_cast<std::size_t>(i % 2)], &m), DDS_RETCODE_OK);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::vector<net::RosPose> got;
  for (int i = 0; i < 50 && got.size() < 20; ++i) {
    const auto more = in.take(0.1);
    got.insert(got.end(), more.begin(), more.end());
  }
  ASSERT_EQ(got.size(), 20u);
  char host[256] = "";
  ASSERT_EQ(gethostname(host, sizeof host - 1), 0);
  for (int i = 0; i < 20; ++i) {
    const auto& p = got[static_cast<std::size_t>(i)];
    EXPECT_DOUBLE_EQ(p.stamp_s, 100 + i + 5e-9);
    EXPECT_EQ(p.p.x(), i);
    EXPECT_EQ(p.frame_id, "odom");
    EXPECT_EQ(p.child_frame_id, "base_link");
    // Each pose names its writer, and where that runs.
    EXPECT_NE(p.publisher, 0u);
    EXPECT_EQ(p.publisher == got[0].publisher, i % 2 == 0) << i;
    const auto where = in.hostOf(p.publisher);
    ASSERT_TRUE(where) << i;
    EXPECT_EQ(where->host, host);
    EXPECT_EQ(where->pid, std::to_string(getpid()));
  }
  EXPECT_TRUE(in.take(0.05).empty());
  for (dds_entity_t w : writers) dds_delete(w);
  // A topic name that is not ROS 2's.
  EXPECT_THROW(net::RosPoseInput(kDomain, xml, "vio/odometry", net::RosPoseType::kOdometry), std::invalid_argument);
}

TEST(RosPoseInput, ReadsWhereAPublisherRunsAsEachDdsSaysIt) {
  // The participant properties that Cyclone DDS, RTI Connext and Fast DDS
  // (with its statistics module, as in ROS 2) announce; only Cyclone's can be
  // produced here, so the others are given as a participant carries them.
  using Props = std::map<std::string, std::string>;
  const auto cyclone =
      net::publisherHostFrom(Props{{"__Hostname", "rover1"}, {"__Pid", "812"}, {"__ProcessName", "vio_node"}});
  EXPECT_EQ(cyclone.host, "rover1");
  EXPECT_EQ(cyclone.pid, "812");
  EXPECT_EQ(cyclone.process, "vio_node");
  EXPECT_EQ(cyclone.dds, "Cyclone DDS");
  EXPECT_EQ(cyclone.describe(), "host 'rover1' (pid 812, vio_node; Cyclone DDS)");
  const auto rti = net::publisherHostFrom(Props{{"dds.sys_info.hostname", "rover2"},
                                                {"dds.sys_info.process_id", "4242"},
                                                {"dds.sys_info.executable_filepath", "/opt/ros/lib/orb/orb_node"},
                                                {"dds.sys_info.username", "ros"}});
  EXPECT_EQ(rti.host, "rover2");
  EXPECT_EQ(rti.pid, "4242");
  EXPECT_EQ(rti.process, "orb_node");
  EXPECT_EQ(rti.dds, "RTI Connext");
  // Fast DDS 2: "<host>:<domain>"; Fast DDS 3: the machine id.
  const auto fast2 = net::publisherHostFrom(
      Props{{"fastdds.physical_data.host", "rover3:7"}, {"fastdds.physical_data.process", "99"}});
  EXPECT_EQ(fast2.host, "rover3");
  EXPECT_EQ(fast2.pid, "99");
  EXPECT_TRUE(fast2.machine_id.empty());
  EXPECT_EQ(fast2.describe(), "host 'rover3' (pid 99; Fast DDS)");
  const auto fast3 = net::publisherHostFrom(Props{{"fastdds.physical_data.host", "0123456789ABCDEF0123456789abcdef"}});
  EXPECT_TRUE(fast3.host.empty());
  EXPECT_EQ(fast3.machine_id, "0123456789abcdef0123456789abcdef");
  EXPECT_TRUE(fast3.known());
  // What goes to the log is printable and bounded.
  const auto forged = net::publisherHostFrom(Props{{"__Hostname", "evil\nhost\x1b[31m" + std::string(300, 'x')}});
  EXPECT_EQ(forged.host.size(), 255u);
  EXPECT_EQ(forged.host.substr(0, 14), "evil?host?[31m");
  EXPECT_EQ(net::publisherHostFrom(Props{{"dds.sys_info.hostname", "r"},
                                         {"dds.sys_info.executable_filepath", "/" + std::string(300, 'd') + "/vo"}})
                .process,
            "vo");  // the file name, however long its path
  // A colon that is not a domain's stays part of the name.
  EXPECT_EQ(net::publisherHostFrom(Props{{"fastdds.physical_data.host", "fe80::1:x"}}).host, "fe80::1:x");
  // Nothing said, or empty values: not known.
  for (const Props& p : {Props{}, Props{{"__Hostname", ""}}, Props{{"fastdds.physical_data.user", "ros"}}}) {
    const auto none = net::publisherHostFrom(p);
    EXPECT_FALSE(none.known());
    EXPECT_NE(none.describe().find("does not say where it runs"), std::string::npos);
  }

  // Compared with the host required: names without regard to case, a machine
  // id with a machine id, and nothing else.
  const net::RequiredHost here{"Rover3", "0123456789abcdef0123456789abcdef"};
  EXPECT_EQ(net::runsOn(fast2, here), true);
  EXPECT_EQ(net::runsOn(fast3, here), true);
  EXPECT_EQ(net::runsOn(rti, here), false);
  EXPECT_EQ(net::runsOn(cyclone, here), false);
  EXPECT_EQ(net::runsOn(fast3, net::RequiredHost{"rover3", ""}), std::nullopt);
  EXPECT_EQ(net::runsOn(fast3, net::RequiredHost{"", "ffffffffffffffffffffffffffffffff"}), false);
  EXPECT_EQ(net::runsOn(net::PublisherHost{}, here), std::nullopt);
  EXPECT_EQ(net::runsOn(rti, net::RequiredHost{}), std::nullopt);

  // publisher_host: "this" is this host's name and machine id; a value of 32
  // hex digits a machine id, any other a host name; "any" nothing.
  const auto dir = std::filesystem::temp_directory_path() / fmt::format("covor-machine-id-{}", getpid());
  std::filesystem::create_directories(dir);
  { std::ofstream(dir / "machine-id") << "00112233445566778899aabbccddeeff\n"; }
  { std::ofstream(dir / "bad") << "not a machine id\n"; }
  agent::AgentConfig::Ros2Odometry rc;
  char name[256] = "";
  ASSERT_EQ(gethostname(name, sizeof name - 1), 0);
  rc.publisher_host = "this";
  auto req = agent::requiredPublisherHost(rc, (dir / "machine-id").string());
  EXPECT_EQ(req.name, name);
  EXPECT_EQ(req.machine_id, "00112233445566778899aabbccddeeff");
  req = agent::requiredPublisherHost(rc, (dir / "bad").string());
  EXPECT_EQ(req.name, name);
  EXPECT_TRUE(req.machine_id.empty());
  EXPECT_TRUE(agent::requiredPublisherHost(rc, (dir / "missing").string()).machine_id.empty());
  rc.publisher_host = "any";
  EXPECT_TRUE(agent::requiredPublisherHost(rc).any());
  rc.publisher_host = "vio-computer";
  req = agent::requiredPublisherHost(rc);
  EXPECT_EQ(req.name, "vio-computer");
  EXPECT_TRUE(req.machine_id.empty());
  rc.publisher_host = "00112233445566778899AABBCCDDEEFF";
  req = agent::requiredPublisherHost(rc);
  EXPECT_TRUE(req.name.empty());
  EXPECT_EQ(req.machine_id, "00112233445566778899AABBCCDDEEFF");
  EXPECT_EQ(net::runsOn(fast3, req), false);
  std::filesystem::remove_all(dir);

  // What the fusion is given: rejected only when the host is known to differ.
  net::RosPose m;
  m.publisher = 7;
  const auto reading = [&](const std::optional<net::PublisherHost>& h, const net::RequiredHost& r) {
    return agent::ros2Reading(m, 1.0, 1.0, h, r);
  };
  EXPECT_FALSE(reading(fast2, here).other_host);
  EXPECT_TRUE(reading(rti, here).other_host);
  EXPECT_FALSE(reading(rti, net::RequiredHost{}).other_host);           // "any"
  EXPECT_FALSE(reading(std::nullopt, here).other_host);                 // not discovered yet
  EXPECT_FALSE(reading(net::PublisherHost{}, here).other_host);         // says nothing
  EXPECT_FALSE(reading(fast3, net::RequiredHost{"rover3", ""}).other_host);  // nothing to compare
  EXPECT_EQ(reading(rti, here).source, 7u);
}

TEST(RosPoseInput, MatchesByTypeNameAndRefusesAnotherDataRepresentation) {
  // ROS 2's types carry no XTypes type information, as in rmw_cyclonedds:
  // a writer of another DDS then matches by the type's name (with type
  // information, Cyclone would first have to resolve and assign that DDS's
  // own type ids; tests/foreign_dds_test.sh). CoVOR's own messages keep theirs.
  EXPECT_EQ(nav_msgs_msg_dds__Odometry__desc.m_flagset & DDS_TOPIC_XTYPES_METADATA, 0u);
  EXPECT_EQ(geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc.m_flagset & DDS_TOPIC_XTYPES_METADATA, 0u);
  EXPECT_EQ(tf2_msgs_msg_dds__TFMessage__desc.m_flagset & DDS_TOPIC_XTYPES_METADATA, 0u);
  EXPECT_NE(covor_msg_KeyframeMsg_desc.m_flagset & DDS_TOPIC_XTYPES_METADATA, 0u);
  // A writer of XCDR2 is refused, and named for it; one of XCDR1, what ROS 2
  // writes, matches. Domain 191.
  constexpr int kDomain191 = 191;
  std::printf("DDS domain %d\n", kDomain191);
  const std::string xml = net::loopbackConfig(20, false);
  net::RosPoseInput in(kDomain191, xml, "/vio/odometry", net::RosPoseType::kOdometry);
  EXPECT_FALSE(in.refused().any());
  net::Participant pp(kDomain191, xml);
  net::Topic topic(pp, &nav_msgs_msg_dds__Odometry__desc, "rt/vio/odometry");
  dds_qos_t* q = dds_create_qos();
  ASSERT_GE(dds_copy_qos(q, net::Qos::ros(10)->get()), 0);  // ROS 2's profile, in XCDR2
  const dds_data_representation_id_t v2 = DDS_DATA_REPRESENTATION_XCDR2;
  dds_qset_data_representation(q, 1, &v2);
  const dds_entity_t w2 = dds_create_writer(pp.get(), topic.get(), q, nullptr);
  dds_delete_qos(q);
  ASSERT_GT(w2, 0);
  for (int i = 0; i < 100 && !in.refused().any(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const auto refused = in.refused();
  ASSERT_TRUE(refused.any()) << "DDS refuses the XCDR2 writer";
  EXPECT_EQ(refused.policy, DDS_DATA_REPRESENTATION_QOS_POLICY_ID);
  EXPECT_NE(refused.describe().find("it writes XCDR2"), std::string::npos) << refused.describe();
  EXPECT_EQ(in.publishers(), 0u);
  const dds_entity_t w1 = dds_create_writer(pp.get(), topic.get(), net::Qos::ros(10)->get(), nullptr);
  ASSERT_GT(w1, 0);
  for (int i = 0; i < 100 && in.publishers() < 1; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(in.publishers(), 1u) << "the XCDR1 writer matches";
  // The pose output writes XCDR1 too: a reader that takes only that, as
  // rmw_fastrtps's do, matches it.
  net::PoseOutput out(kDomain191, xml, "/covor/agent_1/pose", "map");
  net::Topic pose_topic(pp, &geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc, "rt/covor/agent_1/pose");
  const dds_entity_t rd = dds_create_reader(pp.get(), pose_topic.get(), net::Qos::ros(10)->get(), nullptr);
  ASSERT_GT(rd, 0);
  dds_subscription_matched_status_t ms{};
  for (int i = 0; i < 100 && ms.current_count < 1; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    dds_get_subscription_matched_status(rd, &ms);
  }
  EXPECT_EQ(ms.current_count, 1u) << "an XCDR1-only reader matches the pose output";
  // Every policy has a name a user can act on.
  const net::RefusedPublisher exclusive{1, DDS_OWNERSHIP_QOS_POLICY_ID}, unknown{1, 999};
  EXPECT_NE(exclusive.describe().find("ownership"), std::string::npos);
  EXPECT_NE(unknown.describe().find("policy 999"), std::string::npos);
}

TEST(RosPoseInput, ReadsTheBytesThatRos2Writes) {
  // rmw_cyclonedds writes ROS 2 messages as plain CDR (encapsulation CDR_LE,
  // XCDR1: each primitive aligned to its size from the start of the body).
  // A nav_msgs/msg/Odometry built that way by hand is written as raw bytes
  // (dds_writecdr) and read by the input (domain 184).
  constexpr int kWireDomain = 184;
  std::printf("DDS domain %d\n", kWireDomain);
  const std::string xml = net::loopbackConfig(20, false);
  net::Participant pp(kWireDomain, xml);
  net::Topic topic(pp, &nav_msgs_msg_dds__Odometry__desc, "rt/vio/wire");
  const net::Qos qos;
  net::Writer w(pp, topic, qos);
  net::Reader own(pp, topic, qos);
  // The topic's serialiser, from a sample written the ordinary way.
  {
    nav_msgs_msg_dds__Odometry_ m{};
    char empty[] = "";
    m.header.frame_id = empty;
    m.child_frame_id = empty;
    ASSERT_TRUE(w.write(&m));
  }
  struct ddsi_serdata* taken = nullptr;
  dds_sample_info_t info;
  for (int i = 0; i < 200 && dds_takecdr(own.get(), &taken, 1, &info, DDS_ANY_STATE) <= 0; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_NE(taken, nullptr);

  std::vector<unsigned char> b = {0x00, 0x01, 0x00, 0x00};  // CDR_LE, options 0
  auto put = [&](const void* p, std::size_t size) {
    while ((b.size() - 4) % size) b.push_back(0);
    const auto* c = static_cast<const unsigned char*>(p);
    b.insert(b.end(), c, c + size);  // this host is little-endian (x86-64)
  };
  auto putString = [&](const std::string& str) {
    const auto len = static_cast<std::uint32_t>(str.size() + 1);
    put(&len, 4);
    b.insert(b.end(), str.c_str(), str.c_str() + len);
  };
  const std::int32_t sec = 1765000123;
  const std::uint32_t nsec = 456000000u;
  put(&sec, 4);
  put(&nsec, 4);
  putString("odom");
  putString("base_link");
  const double pose[7] = {1.25, -2.5, 0.75, 0.0, 0.0, 0.6, 0.8};
  for (double v : pose) put(&v, 8);
  for (int i = 0; i < 36; ++i) {
    const double v = i % 7 == 0 ? 0.01 : 0.0;
    put(&v, 8);
  }
  for (int i = 0; i < 6 + 36; ++i) {  // the twist and its covariance
    const double v = 0.5 * i;
    put(&v, 8);
  }
  while (b.size() % 4) b.push_back(0);
  ddsrt_iovec_t iov;
  iov.iov_base = b.data();
  iov.iov_len = b.size();
  struct ddsi_serdata* raw = ddsi_serdata_from_ser_iov(taken->type, SDK_DATA, 1, &iov, b.size());
  ddsi_serdata_unref(taken);
  ASSERT_NE(raw, nullptr) << "Cyclone refused the bytes";

  net::RosPoseInput in(kWireDomain, xml, "/vio/wire", net::RosPoseType::kOdometry);
  for (int i = 0; i < 100 && in.publishers() < 1; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  for (int i = 0; i < 100; ++i) {
    dds_publication_matched_status_t st{};
    dds_get_publication_matched_status(w.get(), &st);
    if (st.current_count > 1) break;  // the test's own reader and the input
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_EQ(dds_writecdr(w.get(), raw), DDS_RETCODE_OK);
  std::vector<net::RosPose> got;
  for (int i = 0; i < 50 && got.empty(); ++i) got = in.take(0.1);
  ASSERT_EQ(got.size(), 1u);
  EXPECT_DOUBLE_EQ(got[0].stamp_s, 1765000123.456);
  EXPECT_EQ(got[0].frame_id, "odom");
  EXPECT_EQ(got[0].child_frame_id, "base_link");
  EXPECT_EQ(got[0].p, Eigen::Vector3d(1.25, -2.5, 0.75));
  EXPECT_EQ(got[0].q_xyzw, Eigen::Vector4d(0.0, 0.0, 0.6, 0.8));
  std::printf("%zu bytes of CDR read back\n", b.size());
}

namespace {

constexpr int kAgentDomain = 181;

double unixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The robot's camera at mission time t [s], in G: a gentle S-curve at 4 m/s,
// heading along the path.
Sim3d cameraInG(double t) {
  const Eigen::Vector3d p(8.0 * std::sin(0.1 * t), 0.0, 4.0 * t);
  // Turning right (towards x) is a rotation about the down axis y.
  const double heading = std::atan2(0.8 * std::cos(0.1 * t), 4.0);  // dx/dt over dz/dt
  return Sim3d(Eigen::Quaterniond(Eigen::AngleAxisd(heading, Eigen::Vector3d::UnitY())), p, 0.0);
}

// A VIO's nav_msgs/msg/Odometry publisher, with rclcpp's default QoS
// (reliable, volatile, keep last 10).
class OdometryPublisher {
 public:
  explicit OdometryPublisher(int domain, const std::string& dds_topic = "rt/vio/odometry")
      : pp_(static_cast<std::uint32_t>(domain), net::loopbackConfig(20, false)),
        topic_(pp_, &nav_msgs_msg_dds__Odometry__desc, dds_topic),
        w_(dds_create_writer(pp_.get(), topic_.get(), net::Qos::ros(10)->get(), nullptr)) {}
  ~OdometryPublisher() {
    if (w_ > 0) dds_delete(w_);
  }
  bool ok() const { return w_ > 0; }
  /// The body at `stamp` [s since 1970]; false when DDS refused the write.
  bool publish(double stamp, const Eigen::Vector3d& p, const Eigen::Quaterniond& q, std::string frame = "odom",
               std::string child = "base_link") {
    nav_msgs_msg_dds__Odometry_ m{};
    m.header.stamp = net::toRosTime(stamp);
    m.header.frame_id = frame.data();
    m.child_frame_id = child.data();
    m.pose.pose.position = {p.x(), p.y(), p.z()};
    m.pose.pose.orientation = {q.x(), q.y(), q.z(), q.w()};
    return dds_write(w_, &m) == DDS_RETCODE_OK;
  }

 private:
  net::Participant pp_;
  net::Topic topic_;
  dds_entity_t w_ = 0;
};

// One robot on the S-curve, its odometry from "/vio/odometry" (a REP 103
// body, "camera_in_child": "optical"), ranging to two anchors from a CSV log
// of `mission_s` (noise 0.05 m, seeded `seed`, printed).
struct OneRobot {
  std::filesystem::path dir;
  agent::AgentConfig cfg;
  std::shared_ptr<spdlog::logger> log;
};
OneRobot oneRobot(const std::string& name, int domain, unsigned seed, double mission_s, bool monocular,
                  const std::string& ros2_extra, const std::string& root_extra) {
  namespace fs = std::filesystem;
  OneRobot r;
  r.dir = fs::temp_directory_path() / name;
  fs::remove_all(r.dir);
  fs::create_directories(r.dir);
  const Eigen::Vector3d anchors[2] = {{-20.0, -10.0, 50.0}, {25.0, -5.0, 80.0}};
  {
    std::ofstream csv(r.dir / "ranges.csv");
    std::mt19937 rng(seed);
    std::printf("seed %u\n", seed);
    std::normal_distribution<double> noise(0.0, 0.05);
    for (int i = 0; i <= static_cast<int>(mission_s * 10); ++i)
      for (int a = 0; a < 2; ++a) {
        const double t = 0.1 * i + 0.05 * a;
        csv << fmt::format("{:.3f},1,anchor,{},{:.4f},0.1\n", t, 7 + a,
                           (anchors[a] - cameraInG(t).translation()).norm() + noise(rng));
      }
  }
  const Eigen::Quaterniond q0 = cameraInG(0).quat();
  std::ofstream(r.dir / "agent.json") << fmt::format(
      R"({{"agent_id": 1, "domain_id": {}, "output_dir": "{}", "rate": 1.0, "output_period_s": 0.5, {}
  "swarm": {{"agents": [{{"id": 1, "S_G_L": {{"t": [0, 0, 0], "q_xyzw": [0, {:.17g}, 0, {:.17g}]}}, "monocular": {}}}],
            "anchors": [{{"id": 7, "p_G": [{}, {}, {}]}}, {{"id": 8, "p_G": [{}, {}, {}]}}]}},
  "odometry": {{"source": "ros2", "ros2": {{"topic": "/vio/odometry", "camera_in_child": "optical"{}}}}},
  "ranging": {{"source": "csv", "csv": "{}"}}}})",
      domain, (r.dir / "agent_1").string(), root_extra.empty() ? "" : root_extra + ",", q0.y(), q0.w(),
      monocular ? "true" : "false", anchors[0].x(), anchors[0].y(), anchors[0].z(), anchors[1].x(), anchors[1].y(),
      anchors[1].z(), ros2_extra.empty() ? "" : ", " + ros2_extra, (r.dir / "ranges.csv").string());
  r.cfg = agent::parseAgentConfig((r.dir / "agent.json").string());
  r.cfg.epoch_unix = unixNow() + 1.0;
  r.log = test::fileLogger("a1", (r.dir / "agent.log").string());
  return r;
}

}  // namespace

// covor-agent fuses another VIO's nav_msgs/msg/Odometry from a ROS 2 topic:
// a monocular VO at 0.5 of the true scale in a REP 103 odometry frame,
// 20 poses a second, that restarts in mid-mission (3 s silent, then a new
// origin and another scale), with a few bad messages; ranges to two anchors
// from a CSV log. The fused trajectory must be metric across the restart.
TEST(AgentNode, FusesAnotherVosOdometryFromARos2Topic) {
  std::printf("DDS domain %d\n", kAgentDomain);
  const double mission_s = 24.0, restart_at = 12.0, silent_s = 3.0;
  auto [dir, cfg, log] = oneRobot("covor_ros2_odometry", kAgentDomain, 181, mission_s, true,
                                  R"("keyframes": {"min_distance": 1.0})",
                                  fmt::format(R"("status_period_s": 0.5, "pose_output": {{"domain_id": {}}})",
                                              kAgentDomain + 1));
  const double epoch = cfg.epoch_unix;
  agent::AgentNode node(cfg, log);
  node.start();

  OdometryPublisher vio(kAgentDomain);
  ASSERT_TRUE(vio.ok());
  const Sim3d S_B_C = vo::opticalInRep103Body();
  const double scales[2] = {0.5, 0.35};
  // Each segment's odometry frame O: the body's start in it.
  const Sim3d S_O_B0[2] = {bodyStartInO(), Sim3d()};
  const double seg_start[2] = {0.0, restart_at + silent_s};
  bool said_no_poses = false;
  int sent = 0;
  for (int i = 0; i <= static_cast<int>(mission_s * 20); ++i) {
    const double t = 0.05 * i;
    std::this_thread::sleep_for(std::chrono::duration<double>(std::max(0.0, epoch + t - unixNow())));
    if (t > restart_at && t < restart_at + silent_s) {
      said_no_poses = said_no_poses || node.statusLine().find("no odometry poses") != std::string::npos;
      continue;
    }
    const int s = t < restart_at + 0.01 ? 0 : 1;
    // The body in this segment's O, at its scale about O's origin.
    const Sim3d S_G_B = cameraInG(t) * S_B_C.inverse();
    const Sim3d S_O_G = S_O_B0[s] * (cameraInG(seg_start[s]) * S_B_C.inverse()).inverse();
    const Sim3d S_O_B = S_O_G * S_G_B;
    const double stamp = epoch + t;
    const Eigen::Vector3d p = scales[s] * S_O_B.translation();
    ASSERT_TRUE(vio.publish(stamp, p, S_O_B.quat()));
    ++sent;
    if (i == 100) {  // the same pose again, one with NaN, one of another frame
      ASSERT_TRUE(vio.publish(stamp, p, S_O_B.quat()));
      ASSERT_TRUE(vio.publish(stamp + 0.01, Eigen::Vector3d(std::numeric_limits<double>::quiet_NaN(), 0, 0),
                              S_O_B.quat()));
      ASSERT_TRUE(vio.publish(stamp + 0.01, p, S_O_B.quat(), "odom", "imu"));
    }
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const std::string line = node.statusLine();
  node.requestStop();
  node.wait();

  std::ifstream in(dir / "agent_1" / "status.json");
  const auto st = nlohmann::json::parse(in);
  const auto& o = st.at("odometry");
  std::printf("odometry status: %s\nSTATUS: %s\n", o.dump().c_str(), line.c_str());
  EXPECT_TRUE(said_no_poses) << "the STATUS line never said the poses stopped";
  EXPECT_EQ(line.find("odometry"), std::string::npos) << line;
  EXPECT_EQ(o.at("dds_topic"), "rt/vio/odometry");
  // Poses sent before the reader matched (discovery) may be missing.
  EXPECT_LE(o.at("messages").get<int>(), sent + 3);
  EXPECT_GE(o.at("messages").get<int>(), sent - 20);
  EXPECT_EQ(o.at("rejected").at("out_of_order").get<int>(), 1);
  EXPECT_EQ(o.at("rejected").at("non_finite").get<int>(), 1);
  EXPECT_EQ(o.at("rejected").at("other_frame").get<int>(), 1);
  EXPECT_EQ(o.at("rejected").at("off_clock").get<int>(), 0);
  EXPECT_EQ(o.at("relinks").get<int>(), 1);
  EXPECT_EQ(o.at("relink_causes"), nlohmann::json({{"gap", 1}, {"speed", 0}, {"step", 0}, {"turn", 0}}));
  EXPECT_GT(st.at("pose_output").at("published").get<int>(), 100) << "the live pose at the odometry's rate";
  const auto& c = st.at("counters");
  EXPECT_TRUE(c.at("rejected").empty()) << c.dump();

  const auto est = vo::readTum((dir / "agent_1" / "agent_1.tum").string());
  ASSERT_EQ(est.size(), o.at("keyframes").get<std::size_t>());
  ASSERT_GE(est.size(), 30u);  // a keyframe per VO unit: 0.5 s, then 0.7 s after the restart
  double se = 0, se_after = 0, se_vo = 0;
  int n_after = 0;
  for (const auto& p : est) {
    const Eigen::Vector3d truth = cameraInG(p.t).translation();
    const double e2 = (p.S_W_C.translation() - truth).squaredNorm();
    se += e2;
    if (p.t > restart_at) {
      se_after += e2;
      ++n_after;
    }
    se_vo += ((scales[0] - 1.0) * truth).squaredNorm();
  }
  const double ate = std::sqrt(se / static_cast<double>(est.size()));
  const double ate_after = std::sqrt(se_after / std::max(1, n_after));
  const double ate_vo = std::sqrt(se_vo / static_cast<double>(est.size()));
  std::printf("%zu keyframes: fused ATE %.3f m (%.3f m after the restart), the VO's first scale alone %.1f m\n",
              est.size(), ate, ate_after, ate_vo);
  EXPECT_LT(ate, 0.5);
  EXPECT_LT(ate_after, 0.5);
  // The orientation too: the camera's axes, not the body's.
  const auto& last = est.back();
  EXPECT_LT(last.S_W_C.quat().angularDistance(cameraInG(last.t).quat()), 0.05);
}

// covor-agent --check --probe on an odometry topic: what it gives, and poses
// stamped on another clock (a VO on use_sim_time) named as such (domain 183).
TEST(DeviceProbe, ReadsAnOdometryTopicAndNamesStampsOnAnotherClock) {
  constexpr int kProbeDomain = 183;
  std::printf("DDS domain %d\n", kProbeDomain);
  namespace fs = std::filesystem;
  const auto dir = fs::temp_directory_path() / "covor_ros2_probe";
  fs::remove_all(dir);
  fs::create_directories(dir);
  auto configWith = [&](const std::string& ros2, const std::string& camera = "optical") {
    std::ofstream(dir / "agent.json")
        << R"({"agent_id": 1, "domain_id": )" << kProbeDomain << R"(, "output_dir": ")" << (dir / "out").string()
        << R"(", "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}}]},
        "odometry": {"source": "ros2", "ros2": {"topic": "/vio/odometry", "camera_in_child": ")"
        << camera << "\"" << ros2 << "}}, \"ranging\": {\"source\": \"none\"}}";
    return agent::parseAgentConfig((dir / "agent.json").string());
  };
  // First, while this process has not created the domain (a later
  // configuration would find it in force): a configuration that traces. The
  // probe leaves the trace file of the agent that ran before it as it is
  // (Cyclone truncates it on opening).
  {
    std::ofstream(dir / "trace.log") << "the agent's trace\n";
    std::ofstream(dir / "traced.json")
        << R"({"agent_id": 1, "domain_id": )" << kProbeDomain << R"(, "output_dir": ")" << (dir / "out").string()
        << R"(", "dds_config_extra": "<CycloneDDS><Domain id='any'><Tracing><Verbosity>config</Verbosity><OutputFile>)"
        << (dir / "trace.log").string() << R"(</OutputFile></Tracing></Domain></CycloneDDS>",
        "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}}]},
        "odometry": {"source": "ros2", "ros2": {"topic": "/vio/odometry"}}, "ranging": {"source": "none"}})";
    const auto r = agent::probeOdometry(agent::parseAgentConfig((dir / "traced.json").string()), 0.5);
    EXPECT_NE(r.text.find("no publisher in"), std::string::npos) << r.text;
    std::ifstream trace(dir / "trace.log");
    std::string first;
    std::getline(trace, first);
    EXPECT_EQ(first, "the agent's trace");
  }
  // Nobody publishes.
  {
    const auto r = agent::probeOdometry(configWith(""), 1.0);
    std::printf("%s", r.text.c_str());
    EXPECT_TRUE(r.probed);
    EXPECT_FALSE(r.delivered);
    EXPECT_NE(r.text.find("no publisher in"), std::string::npos) << r.text;
  }
  // A VO that publishes another type on the topic: DDS never matches it, and the probe says what it is.
  {
    net::Participant other(kProbeDomain, net::loopbackConfig(20, false));
    net::Topic topic(other, &geometry_msgs_msg_dds__PoseStamped__desc, "rt/vio/odometry");
    net::Entity w(dds_create_writer(other.get(), topic.get(), nullptr, nullptr));
    ASSERT_GT(w.get(), 0);
    const auto r = agent::probeOdometry(configWith(""), 1.5);
    std::printf("%s", r.text.c_str());
    EXPECT_FALSE(r.delivered);
    EXPECT_NE(r.text.find("but one of geometry_msgs/msg/PoseStamped on the topic"), std::string::npos) << r.text;
  }
  // Stamps 5 s off; the same stamped on arrival; and a REP 103 body taken as the camera.
  for (const std::string stamp : {"header", "arrival", "identity"}) {
    const auto cfg = configWith(stamp == "header" ? "" : R"(, "stamp": "arrival")",
                                stamp == "identity" ? "identity" : "optical");
    OdometryPublisher vio(kProbeDomain);
    ASSERT_TRUE(vio.ok());
    std::atomic<bool> done{false};
    std::thread pub([&] {
      // 20 poses a second at 2 m/s, stamped 5 s behind the host clock.
      for (int i = 0; !done.load(); ++i) {
        const double t = 0.05 * i;
        vio.publish(unixNow() - 5.0, Eigen::Vector3d(2.0 * t, 0, 0), Eigen::Quaterniond::Identity());
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
    });
    const auto r = agent::probeOdometry(cfg, 3.0);
    done = true;
    pub.join();
    std::printf("%s", r.text.c_str());
    EXPECT_TRUE(r.probed);
    EXPECT_NE(r.text.find("1 publisher;"), std::string::npos) << r.text;
    EXPECT_NE(r.text.find("frames 'odom' -> 'base_link'"), std::string::npos) << r.text;
    EXPECT_NE(r.text.find("from their arrival (median -5.0"), std::string::npos) << r.text;
    {  // who published, and where it runs (this process, here)
      char host[256] = "";
      ASSERT_EQ(gethostname(host, sizeof host - 1), 0);
      EXPECT_NE(r.text.find(fmt::format("poses from host '{}' (pid {}, ", host, getpid())), std::string::npos) << r.text;
    }
    if (stamp == "header") {
      EXPECT_FALSE(r.delivered) << "every pose is off the clock";
      EXPECT_EQ(r.text.find("motion along its own axes"), std::string::npos) << "no pose taken, no motion";
      EXPECT_NE(r.text.find("stamped off the host clock"), std::string::npos) << r.text;
      EXPECT_NE(r.text.find("set \"stamp\": \"arrival\""), std::string::npos) << r.text;
    } else if (stamp == "identity") {
      EXPECT_TRUE(r.delivered);
      EXPECT_NE(r.text.find("x 100 %, y 0 %, z 0 %"), std::string::npos) << r.text;
      EXPECT_NE(r.text.find("the camera does not move forward along its z axis"), std::string::npos) << r.text;
    } else {
      EXPECT_TRUE(r.delivered);
      EXPECT_EQ(r.text.find("rejected"), std::string::npos) << r.text;
      // About 2.5 s of poses at 2 m/s: 5 units of path, a keyframe every 2.5 or every second.
      EXPECT_NE(r.text.find(" keyframes, "), std::string::npos) << r.text;
      // The body moves along its x (REP 103 forward), the optical camera along z.
      EXPECT_NE(r.text.find("x 0 %, y 0 %, z 100 %"), std::string::npos) << r.text;
      EXPECT_EQ(r.text.find("does not move forward"), std::string::npos) << r.text;
    }
  }
}

namespace {
// A restarted covor-agent (a crash, Restart=on-failure) while the VIO goes on
// publishing: it restores its journal and resumes the topic after its last
// journalled keyframe, with ids that go on. With `segment_kept` the segment
// file is left as the first run wrote it, and the segment continues; else it
// is overwritten, while the agent is down, with a finite pose of no plausible
// scale (log s = -1000: a scale of 0 in double precision), and the first pose
// must re-link, with the reason in the log, and the fused path go on.
void restartWhileTheVioGoesOn(int domain, bool segment_kept) {
  std::printf("DDS domain %d\n", domain);
  const double mission_s = 18.0, stop_at = 8.0, start_again = 9.0;
  auto [dir, cfg, log] = oneRobot(segment_kept ? "covor_ros2_restart" : "covor_ros2_restart_implausible", domain,
                                  static_cast<unsigned>(domain), mission_s, true,
                                  R"("keyframes": {"min_distance": 1.0})", "");
  const std::string segment_file = (dir / "agent_1" / "odometry_segment.json").string();
  const double epoch = cfg.epoch_unix;

  OdometryPublisher vio(domain);
  ASSERT_TRUE(vio.ok());
  const Sim3d S_B_C = vo::opticalInRep103Body();
  const Sim3d S_O_G = bodyStartInO() * (cameraInG(0) * S_B_C.inverse()).inverse();
  const double scale = 0.5;
  auto node = std::make_unique<agent::AgentNode>(cfg, log);
  node->start();
  std::size_t first_run_keyframes = 0;
  bool restarted = false;
  for (int i = 0; i <= static_cast<int>(mission_s * 20); ++i) {
    const double t = 0.05 * i;
    std::this_thread::sleep_for(std::chrono::duration<double>(std::max(0.0, epoch + t - unixNow())));
    if (!restarted && node && t >= stop_at) {  // stopped, as by SIGTERM; the VIO goes on
      node->requestStop();
      node->wait();
      node.reset();
      first_run_keyframes = vo::readTum((dir / "agent_1" / "agent_1.tum").string()).size();
      std::string why;
      const auto kept = agent::readSegment(segment_file, epoch, why);
      ASSERT_TRUE(kept) << "the first run kept its segment: " << why;
      if (!segment_kept) {
        // As libFuzzer's find: a scale of 0 that puts every VO pose at the
        // origin, here where the last keyframe was (in L, in the VO's units),
        // so that the first pose after the restart is where the camera can
        // have got to, and only plausibleSegment stops a segment that would
        // stand still.
        const double t_last = vo::readTum((dir / "agent_1" / "agent_1.tum").string()).back().t;
        const Eigen::Vector3d p_L_last = kept->S_L_O * (scale * (S_O_G * cameraInG(t_last)).translation());
        const vo::SegmentState bad{kept->frame_id, kept->child_frame_id,
                                   Sim3d(kept->S_L_O.quat(), p_L_last, -1000.0)};
        std::ofstream(segment_file) << agent::segmentJson(bad, epoch);
      }
    }
    if (!node && t >= start_again) {
      node = std::make_unique<agent::AgentNode>(cfg, log);
      node->start();
      restarted = true;
    }
    const Sim3d S_O_B = S_O_G * cameraInG(t) * S_B_C.inverse();
    ASSERT_TRUE(vio.publish(epoch + t, scale * S_O_B.translation(), S_O_B.quat()));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  node->requestStop();
  node->wait();

  std::ifstream in(dir / "agent_1" / "status.json");
  const auto st = nlohmann::json::parse(in);
  const auto& o = st.at("odometry");
  std::printf("journal: %s\nodometry: %s\n", st.at("journal").dump().c_str(), o.dump().c_str());
  EXPECT_GE(st.at("journal").at("restored").get<std::size_t>(), first_run_keyframes);
  EXPECT_EQ(o.at("relinks").get<int>(), 0) << "a resume is not the VO's restart";
  if (segment_kept) {
    EXPECT_EQ(o.at("resume"), "continued") << "the VO went on in its frame";
  } else {
    EXPECT_EQ(o.at("resume"), "re-linked") << "a kept segment of no plausible scale is not continued";
    log->flush();
    std::ifstream lf(dir / "agent.log");
    const std::string text((std::istreambuf_iterator<char>(lf)), std::istreambuf_iterator<char>());
    EXPECT_NE(text.find("its segment unreadable: S_L_O: not a plausible pose"), std::string::npos) << text;
    EXPECT_NE(text.find("re-linked to keyframe"), std::string::npos) << text;
    // The re-linked segment is kept in its place, a plausible one.
    std::string why;
    const auto now_kept = agent::readSegment(segment_file, epoch, why);
    ASSERT_TRUE(now_kept) << why;
    EXPECT_TRUE(vo::plausibleSegment(*now_kept));
  }
  EXPECT_LE(o.at("rejected").at("out_of_order").get<int>(), 2) << "poses the journal already holds";
  const auto est = vo::readTum((dir / "agent_1" / "agent_1.tum").string());
  EXPECT_EQ(est.size(), first_run_keyframes + o.at("keyframes").get<std::size_t>())
      << "the second run's keyframes go on after the first's";
  ASSERT_GE(first_run_keyframes, 10u);
  double se = 0, se_after = 0;
  int n_after = 0;
  for (const auto& p : est) {
    const double e2 = (p.S_W_C.translation() - cameraInG(p.t).translation()).squaredNorm();
    se += e2;
    if (p.t > stop_at) {
      se_after += e2;
      ++n_after;
    }
  }
  const double ate = std::sqrt(se / static_cast<double>(est.size()));
  const double ate_after = std::sqrt(se_after / std::max(1, n_after));
  std::printf("%zu keyframes (%zu before the restart): fused ATE %.3f m, %.3f m after the restart\n", est.size(),
              first_run_keyframes, ate, ate_after);
  ASSERT_GE(n_after, 10);
  EXPECT_LT(ate, 0.5);
  EXPECT_LT(ate_after, 0.5);
}
}  // namespace

TEST(AgentNode, ARestartResumesTheOdometryTopicAfterTheJournal) { restartWhileTheVioGoesOn(185, true); }

TEST(AgentNode, ARestartReLinksWhenTheKeptSegmentIsNoPlausiblePose) { restartWhileTheVioGoesOn(196, false); }

// A metric VIO whose heading drifts: the agent publishes the transform from
// the VIO's frame into G on /tf (map -> odom), so that the VIO's own pose
// composed with the last transform is where the robot is (domains 187, 188).
TEST(AgentNode, PublishesTheTransformThatCorrectsAMetricVio) {
  constexpr int kSwarmDomain = 187, kTfDomain = 188;
  std::printf("DDS domains %d, %d\n", kSwarmDomain, kTfDomain);
  const double mission_s = 24.0, drift_rad_s = 0.002;  // 2.75 degrees of heading over the mission
  auto [dir, cfg, log] = oneRobot("covor_ros2_tf", kSwarmDomain, 187, mission_s, false,
                                  R"("noise": {"sigma_rot": 0.003})",
                                  fmt::format(R"("tf_output": {{"domain_id": {}, "period_s": 0.1}})", kTfDomain));
  const double epoch = cfg.epoch_unix;
  agent::AgentNode node(cfg, log);
  node.start();

  // What a ROS 2 node listening to /tf gets.
  net::Participant tf_pp(kTfDomain, net::loopbackConfig(20, false));
  net::Topic tf_topic(tf_pp, &tf2_msgs_msg_dds__TFMessage__desc, "rt/tf");
  net::Entity tf_reader(dds_create_reader(tf_pp.get(), tf_topic.get(), net::Qos::ros(100)->get(), nullptr));
  ASSERT_GT(tf_reader.get(), 0);
  struct Tf {
    double stamp;
    std::string parent, child;
    Sim3d S;
  };
  std::vector<Tf> tfs;
  auto takeTfs = [&] {
    void* samples[32] = {nullptr};
    dds_sample_info_t infos[32];
    const dds_return_t n = dds_take(tf_reader.get(), samples, infos, 32, 32);
    for (dds_return_t k = 0; k < n; ++k) {
      if (!infos[k].valid_data) continue;
      const auto* m = static_cast<const tf2_msgs_msg_dds__TFMessage_*>(samples[k]);
      for (std::uint32_t i = 0; i < m->transforms._length; ++i) {
        const auto& ts = m->transforms._buffer[i];
        const auto& r = ts.transform.rotation;
        tfs.push_back({ts.header.stamp.sec + 1e-9 * ts.header.stamp.nanosec, ts.header.frame_id, ts.child_frame_id,
                       Sim3d(Eigen::Quaterniond(r.w, r.x, r.y, r.z),
                             Eigen::Vector3d(ts.transform.translation.x, ts.transform.translation.y,
                                             ts.transform.translation.z),
                             0.0)});
      }
    }
    if (n > 0) dds_return_loan(tf_reader.get(), samples, n);
  };

  OdometryPublisher vio(kSwarmDomain);
  ASSERT_TRUE(vio.ok());
  const Sim3d S_B_C = vo::opticalInRep103Body();
  const Sim3d S_O_G = bodyStartInO() * (cameraInG(0) * S_B_C.inverse()).inverse();
  // The VIO's heading drifts about O's z axis through the start.
  auto vioBody = [&](double t) {
    const Sim3d S_O_B = S_O_G * cameraInG(t) * S_B_C.inverse();
    const Eigen::Vector3d c = bodyStartInO().translation();
    const Eigen::Quaterniond d(Eigen::AngleAxisd(drift_rad_s * t, Eigen::Vector3d::UnitZ()));
    return Sim3d(d, c - (d * c), 0.0) * S_O_B;
  };
  double last_t = 0;
  for (int i = 0; i <= static_cast<int>(mission_s * 20); ++i) {
    const double t = 0.05 * i;
    std::this_thread::sleep_for(std::chrono::duration<double>(std::max(0.0, epoch + t - unixNow())));
    const Sim3d S_O_B = vioBody(t);
    ASSERT_TRUE(vio.publish(epoch + t, S_O_B.translation(), S_O_B.quat()));
    last_t = t;
    takeTfs();
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  takeTfs();
  node.requestStop();
  node.wait();

  std::ifstream in(dir / "agent_1" / "status.json");
  const auto st = nlohmann::json::parse(in);
  std::printf("tf_output: %s\n", st.at("tf_output").dump().c_str());
  ASSERT_GE(tfs.size(), 100u) << "about 10 a second";
  EXPECT_EQ(st.at("tf_output").at("published").get<std::size_t>(), tfs.size());
  EXPECT_EQ(tfs.back().parent, "covor_g");
  EXPECT_EQ(tfs.back().child, "odom") << "the odometry messages' frame_id";
  for (std::size_t k = 1; k < tfs.size(); ++k) EXPECT_GT(tfs[k].stamp, tfs[k - 1].stamp);
  // Where the navigation stack puts the robot: the last transform times the
  // VIO's own pose, against the truth; and the VIO alone from its start.
  const Sim3d S_O_C = vioBody(last_t) * S_B_C;
  const Eigen::Vector3d truth = cameraInG(last_t).translation();
  const double err_tf = ((tfs.back().S * S_O_C).translation() - truth).norm();
  const double err_vio = ((S_O_G.inverse() * S_O_C).translation() - truth).norm();
  const double err_rot = (tfs.back().S * S_O_C).quat().angularDistance(cameraInG(last_t).quat());
  std::printf("%zu transforms; at %.1f s the VIO with the transform is %.3f m and %.2f deg off, the VIO alone %.2f m\n",
              tfs.size(), last_t, err_tf, err_rot * 180 / M_PI, err_vio);
  EXPECT_GT(err_vio, 2.0) << "the drift the transform must correct";
  // 0.353 m and 0.65 degrees here; the live pose is continued from the last
  // keyframe the fusion solved, so a slow machine adds a little.
  EXPECT_LT(err_tf, 0.8);
  EXPECT_LT(err_rot, 0.02);
}
