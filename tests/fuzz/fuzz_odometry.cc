// Fuzz target: another VO's poses (ROS 2 messages of any value) through the
// conversion (net::fromRos) into the keyframing stage (vo::ExternalOdometry),
// under fuzzed settings and with a resume now and then.
#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <string>

#include "covor/net/ros_odometry.h"
#include "covor/vo/external_odometry.h"
#include "fuzz_input.h"
#include "fuzz_targets.h"

namespace covor::fuzz {

void externalOdometry(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  vo::ExternalOdometryConfig cfg;
  if (in.u8() & 1) cfg.S_B_C = vo::opticalInRep103Body();
  cfg.max_gap_s = 0.01 + 5.0 * in.unit();
  cfg.max_speed = (in.u8() & 1) ? 50.0 * in.unit() : 0.0;
  cfg.max_stamp_offset_s = (in.u8() & 1) ? 2.0 * in.unit() : 0.0;
  cfg.max_step_spacings = (in.u8() & 1) ? 20.0 * in.unit() : 0.0;
  cfg.max_turn_rate = (in.u8() & 1) ? 20.0 * in.unit() : 0.0;
  cfg.keyframes.min_distance = 1e-3 + 5.0 * in.unit();
  cfg.keyframes.min_motion = cfg.keyframes.min_distance * in.unit();
  if (in.u8() % 4 == 0) {  // where a publisher runs, as any DDS may say it (net::publisherHostFrom)
    static constexpr const char* kNames[] = {"__Hostname", "__Pid", "__ProcessName", "dds.sys_info.hostname",
                                             "dds.sys_info.executable_filepath", "fastdds.physical_data.host",
                                             "fastdds.physical_data.process", "other"};
    std::map<std::string, std::string> props;
    for (int k = in.u8() % 5; k > 0; --k) {
      std::string value;
      for (int c = in.u8() % 40; c > 0; --c) value += static_cast<char>(in.u8());
      props[kNames[in.u8() % 8]] = value;
    }
    const net::PublisherHost h = net::publisherHostFrom(props);
    FUZZ_CHECK(h.known() == (!h.host.empty() || !h.machine_id.empty()));
    FUZZ_CHECK(!h.known() || !h.dds.empty());
    FUZZ_CHECK(h.machine_id.empty() || net::isMachineId(h.machine_id));
    FUZZ_CHECK(!h.describe().empty());
    for (const std::string* v : {&h.host, &h.pid, &h.process, &h.machine_id})
      FUZZ_CHECK(v->size() <= 255 && std::all_of(v->begin(), v->end(), [](char c) { return c >= 0x20 && c <= 0x7e; }));
    FUZZ_CHECK(!net::runsOn(h, net::RequiredHost{}).has_value());
    if (h.known()) FUZZ_CHECK(net::runsOn(h, net::RequiredHost{h.host, h.machine_id}) == true);
  }
  vo::ExternalOdometry ext(static_cast<fusion::AgentId>(1 + in.u8() % 4), cfg);
  fusion::KeyframeId next = 0;
  if (in.u8() % 8 == 0) {  // a restart after journalled keyframe `last`
    fusion::KeyframeMeasurement last;
    last.id = in.u32() % 100000;
    last.t = in.pick(10.0 * in.unit());
    // One read a statement: a function's arguments are evaluated in no set
    // order (gcc and clang differ), and an input that libFuzzer (clang) found
    // must mean the same in the suite (gcc).
    const double lx = in.unit(), lz = in.unit();
    last.S_L_Ck = fusion::Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(lx, 0.0, lz), 0.0);
    if (std::isfinite(last.t)) {
      std::optional<vo::SegmentState> kept;
      if (in.u8() & 1) {  // the earlier run's segment, of any value
        const double qw = in.unit(), qx = in.unit(), qz = in.unit() + 1e-3;
        const double tx = in.pick(0.0), ty = in.pick(1.0), tz = in.pick(2.0), log_s = in.pick(0.0);
        kept = vo::SegmentState{"odom", "base_link",
                                fusion::Sim3d(Eigen::Quaterniond(qw, qx, 0.0, qz), Eigen::Vector3d(tx, ty, tz), log_s)};
      }
      ext.resumeAfter(last, 1.0 + in.unit(), kept);
      next = last.id + 1;
    }
  }
  static const char* kFrames[] = {"odom", "base_link", "", "map", "imu"};
  double t = 0.0;
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  std::uint64_t fed = 0;
  std::optional<double> last_kf_t;
  while (!in.done()) {
    nav_msgs_msg_dds__Odometry_ m{};
    t += 0.05 * in.unit();
    const double stamp = in.pick(t);
    const std::uint8_t how = in.u8();
    if (how < 200) {  // a plausible stamp
      m.header.stamp.sec = static_cast<std::int32_t>(std::floor(std::isfinite(stamp) ? std::fmod(stamp, 1e9) : 0.0));
      m.header.stamp.nanosec = static_cast<std::uint32_t>(
          std::isfinite(stamp) ? std::fmod(std::abs(stamp - std::floor(stamp)), 1.0) * 1e9 : 0.0);
    } else {  // raw fields, nanosec beyond 1e9 included
      m.header.stamp.sec = static_cast<std::int32_t>(in.u32());
      m.header.stamp.nanosec = in.u32();
    }
    std::string frame = kFrames[in.u8() % 5], child = kFrames[in.u8() % 5];
    m.header.frame_id = frame.data();
    m.child_frame_id = (in.u8() % 16) ? child.data() : nullptr;
    const double dx = in.unit() - 0.3, dy = 0.1 * (in.unit() - 0.5), dz = in.unit();
    p += Eigen::Vector3d(dx, dy, dz);
    m.pose.pose.position = {in.pick(p.x()), in.pick(p.y()), in.pick(p.z())};
    m.pose.pose.orientation = {in.pick(0.1 * in.unit()), in.pick(0.0), in.pick(0.0), in.pick(1.0)};
    const net::RosPose r = net::fromRos(m);
    vo::PoseReading reading;
    reading.t = r.stamp_s;
    reading.t_received = in.pick(r.stamp_s + 0.01);
    reading.p_O_B = r.p;
    reading.q_O_B_xyzw = r.q_xyzw;
    reading.frame_id = r.frame_id;
    reading.child_frame_id = r.child_frame_id;
    const std::uint8_t who = in.u8();  // mostly one publisher; now and then another, or another host's
    reading.source = who < 200 ? 1u : who < 240 ? 2u : who < 250 ? 0u : std::uint64_t{in.u32()};
    reading.other_host = who == 255;
    const auto out = ext.process(reading);
    FUZZ_CHECK(!reading.other_host || out.rejected);
    ++fed;
    if (out.rejected) {
      FUZZ_CHECK(!out.keyframe);
      continue;
    }
    FUZZ_CHECK(out.S_L_C.translation().allFinite());
    FUZZ_CHECK(std::isfinite(out.S_L_C.logScale()));
    FUZZ_CHECK(std::abs(out.S_L_C.quat().norm() - 1.0) < 1e-6);
    if (out.keyframe) {
      const auto& k = *out.keyframe;
      FUZZ_CHECK(k.id == next);
      ++next;
      FUZZ_CHECK(!last_kf_t || k.t > *last_kf_t);
      last_kf_t = k.t;
      FUZZ_CHECK(k.info_odom.allFinite());
      for (int i = 0; i < 7; ++i) FUZZ_CHECK(k.info_odom(i, i) > 0);
      FUZZ_CHECK((k.info_odom - k.info_odom.transpose()).norm() == 0.0);
    }
  }
  const auto& st = ext.stats();
  FUZZ_CHECK(st.poses + st.rejectedTotal() == fed);
  FUZZ_CHECK(st.keyframes <= st.poses);
}

}  // namespace covor::fuzz
