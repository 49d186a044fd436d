#include "covor/net/ros_odometry.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "covor/net/pose_output.h"

namespace covor::net {

std::optional<RosPoseType> rosPoseTypeFromName(const std::string& name) {
  for (RosPoseType t : {RosPoseType::kOdometry, RosPoseType::kPoseStamped, RosPoseType::kPoseWithCovarianceStamped}) {
    std::string full = rosPoseTypeName(t);
    if (name == full) return t;
    const auto msg = full.find("/msg/");
    if (name == full.substr(0, msg) + "/" + full.substr(msg + 5)) return t;
  }
  return std::nullopt;
}

const char* rosPoseTypeName(RosPoseType type) {
  switch (type) {
    case RosPoseType::kOdometry: return "nav_msgs/msg/Odometry";
    case RosPoseType::kPoseStamped: return "geometry_msgs/msg/PoseStamped";
    case RosPoseType::kPoseWithCovarianceStamped: return "geometry_msgs/msg/PoseWithCovarianceStamped";
  }
  return "?";
}

std::string rosTypeFromDds(const std::string& t) {
  const std::string mid = "::msg::dds_::";
  const auto at = t.find(mid);
  if (at == std::string::npos || t.size() < at + mid.size() + 2 || t.back() != '_') return t;
  return t.substr(0, at) + "/msg/" + t.substr(at + mid.size(), t.size() - at - mid.size() - 1);
}

namespace {

void fromHeader(const std_msgs_msg_dds__Header_& h, RosPose& out) {
  // builtin_interfaces/Time: nanosec in [0, 1e9).
  out.stamp_s = h.stamp.nanosec < 1000000000u ? static_cast<double>(h.stamp.sec) + 1e-9 * h.stamp.nanosec
                                              : std::numeric_limits<double>::quiet_NaN();
  out.frame_id = h.frame_id ? h.frame_id : "";
}

void fromPose(const geometry_msgs_msg_dds__Pose_& p, RosPose& out) {
  out.p = Eigen::Vector3d(p.position.x, p.position.y, p.position.z);
  out.q_xyzw = Eigen::Vector4d(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w);
}

std::string ddsTopicOrThrow(const std::string& ros_topic) {
  const std::string t = rosTopicToDds(ros_topic);
  if (t.empty()) throw std::invalid_argument("not an absolute ROS 2 topic name: '" + ros_topic + "'");
  return t;
}

const dds_topic_descriptor_t* descriptor(RosPoseType type) {
  switch (type) {
    case RosPoseType::kOdometry: return &nav_msgs_msg_dds__Odometry__desc;
    case RosPoseType::kPoseStamped: return &geometry_msgs_msg_dds__PoseStamped__desc;
    case RosPoseType::kPoseWithCovarianceStamped: return &geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc;
  }
  return nullptr;
}

template <typename Msg>
void takeAll(Reader& r, std::vector<RosPose>& out) {
  for (;;) {
    auto loan = r.loan<Msg>(64);
    for (std::size_t i = 0; i < loan.samples().size(); ++i) {
      out.push_back(fromRos(*loan.samples()[i]));
      out.back().publisher = loan.infos()[i].publication_handle;
    }
    if (loan.samples().size() < 64) return;
  }
}

// Takes every sample that a built-in topic's reader holds, calling f on each valid one.
template <typename T, typename F>
void takeBuiltin(dds_entity_t reader, F&& f) {
  if (reader <= 0) return;
  for (;;) {
    void* samples[16] = {nullptr};
    dds_sample_info_t infos[16];
    const dds_return_t n = dds_take(reader, samples, infos, 16, 16);
    if (n <= 0) return;
    for (dds_return_t i = 0; i < n; ++i)
      if (infos[i].valid_data) f(*static_cast<const T*>(samples[i]));
    dds_return_loan(reader, samples, n);
    if (n < 16) return;
  }
}

std::string guidKey(const dds_guid_t& g) { return std::string(reinterpret_cast<const char*>(g.v), sizeof g.v); }

std::string property(const dds_qos_t* qos, const char* name) {
  char* v = nullptr;
  if (!qos || !dds_qget_prop(qos, name, &v) || !v) return "";
  std::string s = v;
  dds_free(v);
  return s;
}

}  // namespace

RosPose fromRos(const nav_msgs_msg_dds__Odometry_& m) {
  RosPose out;
  fromHeader(m.header, out);
  fromPose(m.pose.pose, out);
  out.child_frame_id = m.child_frame_id ? m.child_frame_id : "";
  return out;
}

RosPose fromRos(const geometry_msgs_msg_dds__PoseStamped_& m) {
  RosPose out;
  fromHeader(m.header, out);
  fromPose(m.pose, out);
  return out;
}

RosPose fromRos(const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m) {
  RosPose out;
  fromHeader(m.header, out);
  fromPose(m.pose.pose, out);
  return out;
}

RosPoseInput::RosPoseInput(std::uint32_t domain_id, const std::string& xml_config, const std::string& ros_topic,
                           RosPoseType type)
    : type_(type),
      pp_(domain_id, xml_config),
      topic_(pp_, descriptor(type), ddsTopicOrThrow(ros_topic)),
      qos_(Qos::streamReader(100)),
      reader_(pp_, topic_, *qos_),
      ws_(pp_),
      publications_(dds_create_reader(pp_.get(), DDS_BUILTIN_TOPIC_DCPSPUBLICATION, nullptr, nullptr)),
      participants_(dds_create_reader(pp_.get(), DDS_BUILTIN_TOPIC_DCPSPARTICIPANT, nullptr, nullptr)) {
  ws_.attach(reader_);
}

std::set<std::string> RosPoseInput::publishedTypes() {
  takeBuiltin<dds_builtintopic_endpoint_t>(publications_.get(), [&](const dds_builtintopic_endpoint_t& e) {
    if (e.topic_name && e.type_name && topic_.name() == e.topic_name)
      published_types_.insert(rosTypeFromDds(e.type_name));
  });
  return published_types_;
}

namespace {

// The participant properties that say where it runs (PublisherHost).
constexpr const char* kHostProperties[] = {
    "__Hostname", "__Pid", "__ProcessName",                                                  // Cyclone DDS
    "dds.sys_info.hostname", "dds.sys_info.process_id", "dds.sys_info.executable_filepath",  // RTI Connext
    "fastdds.physical_data.host", "fastdds.physical_data.process",                           // Fast DDS
};

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

}  // namespace

bool isMachineId(const std::string& s) {
  return s.size() == 32 &&
         std::all_of(s.begin(), s.end(), [](char c) { return std::isxdigit(static_cast<unsigned char>(c)) != 0; });
}

PublisherHost publisherHostFrom(const std::map<std::string, std::string>& properties) {
  // What another participant says goes to logs and the probe: printable
  // ASCII only, at most 255 characters.
  const auto clean = [](std::string v) {
    v.resize(std::min<std::size_t>(v.size(), 255));
    for (char& c : v)
      if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7e) c = '?';
    return v;
  };
  const auto raw = [&](const char* name) {
    const auto it = properties.find(name);
    return it == properties.end() ? std::string() : it->second;
  };
  const auto get = [&](const char* name) { return clean(raw(name)); };
  PublisherHost h;
  if (const std::string host = get("__Hostname"); !host.empty()) {
    h = {host, get("__Pid"), get("__ProcessName"), "", "Cyclone DDS"};
  } else if (const std::string rti = get("dds.sys_info.hostname"); !rti.empty()) {
    std::string path = raw("dds.sys_info.executable_filepath");  // its file name, however long the path
    if (const auto slash = path.find_last_of("/\\"); slash != std::string::npos) path = path.substr(slash + 1);
    h = {rti, get("dds.sys_info.process_id"), clean(path), "", "RTI Connext"};
  } else if (std::string fast = get("fastdds.physical_data.host"); !fast.empty()) {
    // Fast DDS 2: "<host name>:<domain>"; Fast DDS 3: the machine id where
    // the host has one, else the same.
    if (isMachineId(fast)) {
      h.machine_id = lower(fast);
    } else {
      const auto colon = fast.find_last_of(':');
      if (colon != std::string::npos && colon + 1 < fast.size() &&
          std::all_of(fast.begin() + static_cast<std::ptrdiff_t>(colon) + 1, fast.end(),
                      [](char c) { return std::isdigit(static_cast<unsigned char>(c)) != 0; }))
        fast.resize(colon);
      h.host = fast;
    }
    h.pid = get("fastdds.physical_data.process");
    h.dds = "Fast DDS";
  }
  return h;
}

std::string PublisherHost::describe() const {
  if (!known()) return "a publisher that does not say where it runs (a DDS other than Cyclone DDS, RTI Connext or "
                       "Fast DDS with its statistics module)";
  std::string s = !host.empty() ? "host '" + host + "'" : "machine id " + machine_id;
  std::string detail;
  if (!pid.empty()) detail = "pid " + pid;
  if (!process.empty()) detail += (detail.empty() ? "" : ", ") + process;
  detail += (detail.empty() ? "" : "; ") + dds;
  return s + " (" + detail + ")";
}

std::string RequiredHost::describe() const {
  if (any()) return "any host";
  if (machine_id.empty()) return "'" + name + "'";
  if (name.empty()) return "machine id " + machine_id;
  return "'" + name + "' (machine id " + machine_id + ")";
}

std::optional<bool> runsOn(const PublisherHost& h, const RequiredHost& r) {
  if (!h.host.empty() && !r.name.empty()) return lower(h.host) == lower(r.name);
  if (!h.machine_id.empty() && !r.machine_id.empty()) return lower(h.machine_id) == lower(r.machine_id);
  return std::nullopt;
}

std::optional<PublisherHost> RosPoseInput::hostOf(std::uint64_t publisher) {
  if (const auto it = hosts_.find(publisher); it != hosts_.end()) return it->second;
  dds_builtintopic_endpoint_t* e = dds_get_matched_publication_data(reader_.get(), publisher);
  if (!e) return std::nullopt;
  const std::string participant = guidKey(e->participant_key);
  dds_builtintopic_free_endpoint(e);
  auto found = participant_hosts_.find(participant);
  if (found == participant_hosts_.end()) {  // what DDS discovered since
    takeBuiltin<dds_builtintopic_participant_t>(participants_.get(), [&](const dds_builtintopic_participant_t& p) {
      std::map<std::string, std::string> props;
      for (const char* name : kHostProperties)
        if (std::string v = property(p.qos, name); !v.empty()) props.emplace(name, std::move(v));
      participant_hosts_[guidKey(p.key)] = publisherHostFrom(props);
    });
    found = participant_hosts_.find(participant);
  }
  if (found == participant_hosts_.end()) return std::nullopt;
  hosts_[publisher] = found->second;
  return found->second;
}

std::vector<RosPose> RosPoseInput::take(double timeout_s) {
  std::vector<RosPose> out;
  ws_.wait(timeout_s);
  switch (type_) {
    case RosPoseType::kOdometry: takeAll<nav_msgs_msg_dds__Odometry_>(reader_, out); break;
    case RosPoseType::kPoseStamped: takeAll<geometry_msgs_msg_dds__PoseStamped_>(reader_, out); break;
    case RosPoseType::kPoseWithCovarianceStamped:
      takeAll<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>(reader_, out);
      break;
  }
  return out;
}

std::uint32_t RosPoseInput::publishers() const {
  dds_subscription_matched_status_t st{};
  if (dds_get_subscription_matched_status(reader_.get(), &st) < 0) return 0;
  return st.current_count;
}

RefusedPublisher RosPoseInput::refused() const {
  dds_requested_incompatible_qos_status_t st{};
  if (dds_get_requested_incompatible_qos_status(reader_.get(), &st) < 0) return {};
  return {st.total_count, static_cast<int>(st.last_policy_id)};
}

std::string RefusedPublisher::describe() const {
  switch (policy) {
    case DDS_DATA_REPRESENTATION_QOS_POLICY_ID:
      return "its data representation: it writes XCDR2, and ROS 2 and covor-agent read XCDR1 (plain CDR). ROS 2 "
             "nodes write XCDR1 on every DDS; a program of its own has to set it (in Fast DDS, "
             "DataRepresentationQosPolicy XCDR_DATA_REPRESENTATION)";
    case DDS_TYPE_CONSISTENCY_ENFORCEMENT_QOS_POLICY_ID:
      return "its type: its XTypes type information does not fit this one";
    case DDS_RELIABILITY_QOS_POLICY_ID: return "its reliability";
    case DDS_DURABILITY_QOS_POLICY_ID: return "its durability";
    case DDS_PRESENTATION_QOS_POLICY_ID: return "its presentation";
    case DDS_DEADLINE_QOS_POLICY_ID: return "its deadline";
    case DDS_LATENCYBUDGET_QOS_POLICY_ID: return "its latency budget";
    case DDS_OWNERSHIP_QOS_POLICY_ID: return "its ownership (exclusive; ROS 2 uses shared)";
    case DDS_LIVELINESS_QOS_POLICY_ID: return "its liveliness";
    case DDS_DESTINATIONORDER_QOS_POLICY_ID: return "its destination order";
    default: return "an incompatible QoS (policy " + std::to_string(policy) + ")";
  }
}

std::uint64_t RosPoseInput::lost() const {
  dds_sample_lost_status_t st{};
  if (dds_get_sample_lost_status(reader_.get(), &st) < 0) return 0;
  return st.total_count;
}

}  // namespace covor::net
