// covor-odom-publish: plays a trajectory file (TUM, or KITTI with its times)
// on a ROS 2 odometry topic in real time, as a VO or VIO would publish it, so
// that covor-agent's "ros2" odometry (docs/external_odometry.md) can be tried
// and tested without ROS 2 or a camera.
#include <dds/dds.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <optional>
#include <string>
#include <thread>

#include "covor/config/cli.h"
#include "covor/net/dds.h"
#include "covor/net/pose_output.h"
#include "covor/net/ros_odometry.h"
#include "covor/vo/external_odometry.h"
#include "covor/vo/trajectory_io.h"

namespace {
using covor::config::parseNumber;

int usage(const std::string& why) {
  std::fprintf(stderr, "covor-odom-publish: %s (see --help)\n", why.c_str());
  return 2;
}

double unixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

}  // namespace

int main(int argc, char** argv) {
  std::string trajectory, times, topic = "/vio/odometry", type = "nav_msgs/msg/Odometry", dds_config;
  std::string frame = "odom", child = "base_link";
  double domain = 0, epoch = 0, scale = 1.0, wait_s = 10.0;
  bool loopback = false, rep103 = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::cout
          << "usage: covor-odom-publish --trajectory FILE [--times FILE] [--topic /vio/odometry]\n"
             "                          [--type nav_msgs/msg/Odometry | geometry_msgs/msg/PoseStamped]\n"
             "                          [--domain N] [--loopback | --dds-config XML_OR_URI] [--epoch UNIX_TIME]\n"
             "                          [--scale S] [--rep103] [--frame odom] [--child base_link] [--wait S]\n"
             "Publishes each pose of a camera trajectory (TUM, or KITTI with --times) at epoch + its time\n"
             "from the first, stamped with that wall time, as a VO would.\n"
             "  --scale S   multiply the positions by S (a monocular VO's own units)\n"
             "  --rep103    publish a REP 103 body (x forward, y left, z up) carrying the camera at its\n"
             "              origin: covor-agent's \"camera_in_child\": \"optical\" gives the camera back\n"
             "  --epoch T   wall time of the first pose (default: 1 s after a subscriber matched)\n"
             "  --wait S    wait up to S s for a subscriber before the first pose (default 10; 0: none)\n"
             "  --loopback  CoVOR's loopback-only configuration; otherwise Cyclone's own (CYCLONEDDS_URI)\n";
      return 0;
    }
    if (a == "--loopback") {
      loopback = true;
      continue;
    }
    if (a == "--rep103") {
      rep103 = true;
      continue;
    }
    if (i + 1 >= argc) return usage("unknown or incomplete option '" + a + "'");
    const char* v = argv[++i];
    if (a == "--trajectory") {
      trajectory = v;
    } else if (a == "--times") {
      times = v;
    } else if (a == "--topic") {
      topic = v;
    } else if (a == "--type") {
      type = v;
    } else if (a == "--dds-config") {
      dds_config = v;
    } else if (a == "--frame") {
      frame = v;
    } else if (a == "--child") {
      child = v;
    } else if (a == "--domain" || a == "--epoch" || a == "--scale" || a == "--wait") {
      const auto x = parseNumber(v);
      if (!x || *x < 0 || (a == "--domain" && (*x > 232 || *x != std::floor(*x))) || (a == "--scale" && *x <= 0))
        return usage(a + " wants " + (a == "--domain" ? "an integer in [0, 232]" : "a positive number") + ", not '" +
                     v + "'");
      (a == "--domain" ? domain : a == "--epoch" ? epoch : a == "--scale" ? scale : wait_s) = *x;
    } else {
      return usage("unknown or incomplete option '" + a + "'");
    }
  }
  if (trajectory.empty()) return usage("--trajectory FILE is required");
  const auto kind = covor::net::rosPoseTypeFromName(type);
  if (!kind || *kind == covor::net::RosPoseType::kPoseWithCovarianceStamped)
    return usage("--type: nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped, not '" + type + "'");
  const std::string dds_topic = covor::net::rosTopicToDds(topic);
  if (dds_topic.empty()) return usage("'" + topic + "' is not an absolute ROS 2 topic name");
  covor::vo::Trajectory traj;
  try {
    traj = covor::vo::readAny(trajectory, times);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-odom-publish: %s\n", e.what());
    return 1;
  }
  if (traj.empty()) {
    std::fprintf(stderr, "covor-odom-publish: %s holds no pose\n", trajectory.c_str());
    return 1;
  }
  int rc = 0;
  try {
    covor::net::Participant pp(static_cast<std::uint32_t>(domain), loopback ? covor::net::loopbackConfig() : dds_config);
    const bool odometry = *kind == covor::net::RosPoseType::kOdometry;
    covor::net::Topic t(pp, odometry ? &nav_msgs_msg_dds__Odometry__desc : &geometry_msgs_msg_dds__PoseStamped__desc,
                        dds_topic);
    // rclcpp's default publisher.
    covor::net::Entity writer(dds_create_writer(pp.get(), t.get(), covor::net::Qos::ros(10)->get(), nullptr));
    if (writer.get() < 0) throw covor::net::DdsError("cannot create writer for " + dds_topic, writer.get());
    for (double waited = 0; waited < wait_s; waited += 0.05) {
      dds_publication_matched_status_t st{};
      dds_get_publication_matched_status(writer.get(), &st);
      if (st.current_count > 0) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    if (epoch <= 0) epoch = unixNow() + 1.0;
    const covor::fusion::Sim3d S_C_B = rep103 ? covor::vo::opticalInRep103Body().inverse() : covor::fusion::Sim3d();
    std::size_t published = 0;
    for (const auto& p : traj) {
      const double stamp = epoch + (p.t - traj.front().t);
      std::this_thread::sleep_for(std::chrono::duration<double>(std::max(0.0, stamp - unixNow())));
      const covor::fusion::Sim3d S_O_B = p.S_W_C * S_C_B;
      const Eigen::Vector3d pos = scale * S_O_B.translation();
      const Eigen::Quaterniond& qb = S_O_B.quat();
      const std_msgs_msg_dds__Header_ header{covor::net::toRosTime(stamp), frame.data()};
      const geometry_msgs_msg_dds__Pose_ pose{{pos.x(), pos.y(), pos.z()}, {qb.x(), qb.y(), qb.z(), qb.w()}};
      dds_return_t w = 0;
      if (odometry) {
        nav_msgs_msg_dds__Odometry_ m{};
        m.header = header;
        m.child_frame_id = child.data();
        m.pose.pose = pose;
        w = dds_write(writer.get(), &m);
      } else {
        const geometry_msgs_msg_dds__PoseStamped_ m{header, pose};
        w = dds_write(writer.get(), &m);
      }
      // Out at once, as a ROS 2 publisher sends it: CoVOR's loopback
      // configuration batches writes (WriteBatch), which would hold a small
      // pose back for up to a heartbeat.
      dds_write_flush(writer.get());
      if (w != DDS_RETCODE_OK) {
        std::fprintf(stderr, "covor-odom-publish: write refused: %s\n", dds_strretcode(w));
        rc = 1;
        break;
      }
      ++published;
    }
    std::printf("published %zu of %zu poses of %s on %s (domain %.0f), %.1f s from epoch %.3f\n", published,
                traj.size(), trajectory.c_str(), dds_topic.c_str(), domain, unixNow() - epoch, epoch);
    // Then a moment before the participant goes: a best-effort reader (the
    // agent's) drops data of a writer it has been told is gone, and the
    // writer's end, sent at once, may reach it first (likely why one
    // agent_odometry_topic run missed one pose of each of its two publishers,
    // which ended together).
    std::fflush(stdout);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-odom-publish: %s\n", e.what());
    rc = 1;
  }
  covor::net::shutdownDds();
  return rc;
}
