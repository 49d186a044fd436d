// covor-pose-echo: prints the fused poses a covor-agent publishes
// (docs/pose_output.md), one line per pose, for checking a robot's set-up
// without ROS 2.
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

namespace {
using covor::config::parseNumber;

int usage(const char* why) {
  if (why) std::fprintf(stderr, "covor-pose-echo: %s (see --help)\n", why);
  return 2;
}
}  // namespace

int main(int argc, char** argv) {
  double domain = 0, count = 0, timeout = 0;
  std::string topic = "/covor/agent_1/pose", dds_config;
  bool loopback = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const bool has_value = i + 1 < argc;
    if (a == "-h" || a == "--help") {
      std::cout << "usage: covor-pose-echo [--domain N] [--topic /covor/agent_1/pose] [--count N] [--timeout S]\n"
                   "                       [--loopback | --dds-config XML_OR_URI]\n"
                   "Prints each pose: stamp [s], frame, position x y z [m], quaternion x y z w, position sigma [m].\n"
                   "  --count N    exit 0 after N poses\n"
                   "  --timeout S  exit 1 when S seconds pass without a pose (0: wait for ever)\n"
                   "  --loopback   CoVOR's loopback-only configuration (what the simulation uses);\n"
                   "               otherwise Cyclone's own (CYCLONEDDS_URI) unless --dds-config\n";
      return 0;
    }
    if (a == "--loopback") {
      loopback = true;
      continue;
    }
    if (!has_value) return usage(("unknown or incomplete option '" + a + "'").c_str());
    if (a == "--domain" || a == "--count" || a == "--timeout") {
      const auto v = parseNumber(argv[++i]);
      const double hi = a == "--domain" ? 232 : 1e9;
      if (!v || *v < 0 || *v > hi || (a != "--timeout" && *v != std::floor(*v)))
        return usage((a + " wants a number in [0, " + std::to_string(static_cast<long>(hi)) + "], not '" + argv[i] + "'").c_str());
      (a == "--domain" ? domain : a == "--count" ? count : timeout) = *v;
    } else if (a == "--topic") {
      topic = argv[++i];
    } else if (a == "--dds-config") {
      dds_config = argv[++i];
    } else {
      return usage(("unknown or incomplete option '" + a + "'").c_str());
    }
  }
  const std::string dds_topic = covor::net::rosTopicToDds(topic);
  if (dds_topic.empty()) return usage(("'" + topic + "' is not an absolute ROS 2 topic name").c_str());
  int rc = 0;
  try {
    covor::net::Participant pp(static_cast<std::uint32_t>(domain),
                               loopback ? covor::net::loopbackConfig() : dds_config);
    covor::net::Topic t(pp, &geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc, dds_topic);
    dds_qos_t* q = dds_create_qos();
    dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
    dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);  // the current pose at once
    dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 100);
    covor::net::Entity reader(dds_create_reader(pp.get(), t.get(), q, nullptr));
    dds_delete_qos(q);
    if (reader.get() < 0) throw covor::net::DdsError("cannot create reader for " + dds_topic, reader.get());
    auto last_pose = std::chrono::steady_clock::now();
    long seen = 0;
    while (count == 0 || seen < static_cast<long>(count)) {
      void* samples[16] = {nullptr};
      dds_sample_info_t infos[16];
      const dds_return_t n = dds_take(reader.get(), samples, infos, 16, 16);
      for (dds_return_t k = 0; k < n && (count == 0 || seen < static_cast<long>(count)); ++k) {
        if (!infos[k].valid_data) continue;
        const auto* m = static_cast<const geometry_msgs_msg_dds__PoseWithCovarianceStamped_*>(samples[k]);
        const auto& p = m->pose.pose;
        const double* c = m->pose.covariance;
        std::printf("%.6f %s %.3f %.3f %.3f %.6f %.6f %.6f %.6f %.3f\n",
                    m->header.stamp.sec + 1e-9 * m->header.stamp.nanosec, m->header.frame_id, p.position.x,
                    p.position.y, p.position.z, p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w,
                    std::sqrt(std::max(0.0, c[0] + c[7] + c[14])));
        ++seen;
      }
      if (n > 0) {
        last_pose = std::chrono::steady_clock::now();
        dds_return_loan(reader.get(), samples, n);
        std::fflush(stdout);
        continue;
      }
      if (timeout > 0 && std::chrono::steady_clock::now() - last_pose > std::chrono::duration<double>(timeout)) {
        std::fprintf(stderr, "covor-pose-echo: no pose on %s (domain %.0f) for %.1f s (%ld so far)\n",
                     dds_topic.c_str(), domain, timeout, seen);
        rc = 1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-pose-echo: %s\n", e.what());
    rc = 1;
  }
  covor::net::shutdownDds();  // once no entity is left
  return rc;
}
