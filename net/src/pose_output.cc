#include "covor/net/pose_output.h"

#include <cctype>
#include <cmath>
#include <stdexcept>

namespace covor::net {

std::string rosTopicToDds(const std::string& t) {
  if (t.size() < 2 || t.front() != '/' || t.back() == '/') return {};
  bool token_start = true;
  for (std::size_t i = 1; i < t.size(); ++i) {
    const char c = t[i];
    if (c == '/') {
      if (token_start) return {};  // "//"
      token_start = true;
      continue;
    }
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_')) return {};
    if (token_start && std::isdigit(static_cast<unsigned char>(c))) return {};
    token_start = false;
  }
  return "rt" + t;
}

builtin_interfaces_msg_dds__Time_ toRosTime(double stamp_s) {
  double sec = std::floor(stamp_s);
  double nsec = std::round((stamp_s - sec) * 1e9);
  if (nsec >= 1e9) {
    sec += 1.0;
    nsec -= 1e9;
  }
  builtin_interfaces_msg_dds__Time_ t{};
  t.sec = static_cast<std::int32_t>(sec);
  t.nanosec = static_cast<std::uint32_t>(nsec);
  return t;
}

void toRosPose(const PoseSample& s, const std::string& frame_id, geometry_msgs_msg_dds__PoseWithCovarianceStamped_& msg) {
  msg.header.stamp = toRosTime(s.stamp_s);
  msg.header.frame_id = const_cast<char*>(frame_id.c_str());  // not written through
  const Eigen::Vector3d p = s.S_G_C.translation();
  const Eigen::Quaterniond q = s.S_G_C.quat();
  msg.pose.pose.position = {p.x(), p.y(), p.z()};
  msg.pose.pose.orientation = {q.x(), q.y(), q.z(), q.w()};
  const Eigen::Matrix<double, 6, 6> c = 0.5 * (s.cov + s.cov.transpose());
  for (int r = 0; r < 6; ++r)
    for (int k = 0; k < 6; ++k) msg.pose.covariance[6 * r + k] = c(r, k);
}

namespace {
std::string ddsTopicOrThrow(const std::string& ros_topic) {
  const std::string t = rosTopicToDds(ros_topic);
  if (t.empty()) throw std::invalid_argument("not an absolute ROS 2 topic name: '" + ros_topic + "'");
  return t;
}
}  // namespace

PoseOutput::PoseOutput(std::uint32_t domain_id, const std::string& xml_config, const std::string& ros_topic,
                       std::string frame_id)
    : pp_(domain_id, xml_config),
      topic_(pp_, &geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc, ddsTopicOrThrow(ros_topic)),
      writer_(pp_, topic_, qos_),
      frame_id_(std::move(frame_id)) {}

bool PoseOutput::publish(const PoseSample& s) {
  geometry_msgs_msg_dds__PoseWithCovarianceStamped_ msg{};
  toRosPose(s, frame_id_, msg);
  if (!writer_.write(&msg)) return false;
  // Out at once: the CoVOR configurations batch writes (WriteBatch), which
  // would hold a pose back until the next heartbeat, and a newer one replaces
  // it meanwhile in the writer's history of one.
  writer_.flush();
  ++published_;
  return true;
}

}  // namespace covor::net
