#include "covor/net/tf_output.h"

#include <cmath>

#include "covor/net/pose_output.h"

namespace covor::net {

namespace {
dds_entity_t tfWriter(const Participant& pp, const Topic& t) {
  const dds_entity_t w = dds_create_writer(pp.get(), t.get(), Qos::ros(100)->get(), nullptr);
  if (w < 0) throw DdsError("cannot create writer for rt/tf", w);
  return w;
}
}  // namespace

void toRosTransform(const TfSample& s, geometry_msgs_msg_dds__TransformStamped_& msg) {
  msg.header.stamp = toRosTime(s.stamp_s);
  msg.header.frame_id = const_cast<char*>(s.parent.c_str());  // not written through
  msg.child_frame_id = const_cast<char*>(s.child.c_str());
  const Eigen::Vector3d t = s.S_parent_child.translation();
  const Eigen::Quaterniond q = s.S_parent_child.quat();
  msg.transform.translation = {t.x(), t.y(), t.z()};
  msg.transform.rotation = {q.x(), q.y(), q.z(), q.w()};
}

TfOutput::TfOutput(std::uint32_t domain_id, const std::string& xml_config)
    : pp_(domain_id, xml_config),
      topic_(pp_, &tf2_msgs_msg_dds__TFMessage__desc, "rt/tf"),
      writer_(tfWriter(pp_, topic_)) {}

bool TfOutput::publish(const TfSample& s) {
  geometry_msgs_msg_dds__TransformStamped_ ts{};
  toRosTransform(s, ts);
  tf2_msgs_msg_dds__TFMessage_ msg{};
  msg.transforms._maximum = msg.transforms._length = 1;
  msg.transforms._buffer = &ts;
  msg.transforms._release = false;
  if (dds_write(writer_.get(), &msg) != DDS_RETCODE_OK) {
    ++failures_;
    return false;
  }
  dds_write_flush(writer_.get());
  ++published_;
  return true;
}

}  // namespace covor::net
