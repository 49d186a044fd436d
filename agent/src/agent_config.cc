#include "covor/agent/agent_config.h"

#include <spdlog/fmt/fmt.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "covor/config/json_config.h"
#include "covor/net/cyclone_config.h"
#include "covor/net/pose_output.h"
#include "covor/net/ros_odometry.h"
#include "covor/vo/kitti_folder.h"
#include "covor/vo/trajectory_io.h"
#include "text_file.h"

namespace covor::agent {

using config::ConfigError;
using config::Node;

namespace {
fusion::Sim3d parsePose(const Node& n) {
  n.allowOnly({"t", "q_xyzw", "scale"});
  const auto t = n.numbers("t", 3);
  const auto q = n.numbers("q_xyzw", 4);
  const Eigen::Quaterniond qq(q[3], q[0], q[1], q[2]);
  if (std::abs(qq.norm() - 1.0) > 1e-3) throw ConfigError(n.pathOf("q_xyzw"), "quaternion must have unit norm");
  const double s = n.number("scale", 1.0, 1e-6, 1e6);
  return fusion::Sim3d(qq.normalized(), Eigen::Vector3d(t[0], t[1], t[2]), std::log(s));
}

void requireFileAt(const std::string& key_path, const std::string& path) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (st.type() == std::filesystem::file_type::not_found) throw ConfigError(key_path, "file not found: " + path);
  // A directory on the way that this user may not search (/root, as a
  // service's dynamic user).
  if (ec) throw ConfigError(key_path, "cannot reach " + path + " (" + ec.message() + ")");
  // Each is read whole (a device or a pipe, such as /dev/zero, could be read for ever).
  if (!std::filesystem::is_regular_file(st)) throw ConfigError(key_path, "not a regular file: " + path);
}

void requireFile(const Node& n, const std::string& key, const std::string& path) {
  requireFileAt(n.pathOf(key), path);
}

// A key of a section with a "source" that the chosen source does not read
// would be ignored without a word: a ranging "sigma" kept from a serial
// device under a pipe (whose rows carry their own), a "device" left when the
// source became a log, a "kitti" folder under a trajectory. Each is refused,
// with the sources that read it. An unknown source is left to its own error.
struct KeyUse {
  const char* key;
  std::vector<std::string> sources;  ///< the sources that read it
};

void rejectKeysForOtherSources(const Node& n, const std::string& source, const std::vector<std::string>& known,
                               const std::vector<KeyUse>& uses) {
  if (std::find(known.begin(), known.end(), source) == known.end()) return;
  for (const auto& u : uses) {
    if (!n.has(u.key) || std::find(u.sources.begin(), u.sources.end(), source) != u.sources.end()) continue;
    std::string which;
    for (std::size_t i = 0; i < u.sources.size(); ++i) {
      which += i == 0 ? "" : i + 1 == u.sources.size() ? " or " : ", ";
      which += "\"" + u.sources[i] + "\"";
    }
    throw ConfigError(n.pathOf(u.key), "is read only with \"source\": " + which + "; with \"source\": \"" + source +
                                           "\" it would have no effect: remove it");
  }
}

void rejectRangingKeysForOtherSources(const Node& r, const std::string& source) {
  rejectKeysForOtherSources(r, source, {"simulated", "csv", "serial", "pipe", "none"},
                            {{"csv", {"csv"}},
                             {"device", {"serial"}},
                             {"baud", {"serial"}},
                             {"protocol", {"serial"}},
                             {"init_command", {"serial"}},
                             {"sigma", {"serial"}},
                             {"anchor_ids", {"serial"}},
                             {"latency_s", {"serial", "pipe"}},
                             {"pipe", {"pipe"}},
                             {"stamp_on_arrival", {"pipe"}},
                             {"nlos", {"csv", "serial", "pipe"}}});  // the simulator gives no powers
}

void rejectOdometryKeysForOtherSources(const Node& o, const std::string& source) {
  rejectKeysForOtherSources(o, source, {"simulated", "trajectory", "images", "video", "camera", "ros2"},
                            {{"trajectory", {"trajectory"}},
                             {"kitti", {"images"}},
                             {"stereo", {"images"}},
                             {"video", {"video"}},
                             {"camera", {"camera"}},
                             {"calibration", {"video", "camera"}},
                             {"ros2", {"ros2"}}});
}

// A Cyclone configuration list (net/cyclone_config.h) that `who` opens DDS
// domain `domain` with: each file of it must be there, and when it has
// <Domain> elements, one must apply to that domain. Otherwise Cyclone fails
// the start (a file it cannot open), or ignores the configuration without a
// word and runs the domain on its defaults (multicast on an interface of its
// choice).
void checkCycloneConfig(const std::string& key_path, const std::string& list, std::uint32_t domain,
                        const std::string& who) {
  std::vector<std::string> texts;
  for (const auto& part : net::cycloneConfigParts(list)) {
    std::string xml = part.text;
    if (!part.is_xml) {
      if (part.text.empty()) throw ConfigError(key_path, "\"file://\" names no file");
      requireFileAt(key_path, part.text);
      std::string why;
      auto text = slurp(part.text, why);
      if (!text) throw ConfigError(key_path, "cannot read " + part.text + " (" + why + ")");
      xml = std::move(*text);
    }
    texts.push_back(std::move(xml));
  }
  const auto ids = net::cycloneDomainIds(texts);
  if (net::cycloneConfigApplies(ids, domain)) return;
  std::string list_ids;
  for (const auto& id : ids) list_ids += (list_ids.empty() ? "" : ", ") + id;
  throw ConfigError(key_path, "its <Domain> elements are for domain " + list_ids + ", none for domain " +
                                  std::to_string(domain) + " (" + who + "): Cyclone would ignore them and run " +
                                  "that domain on its defaults; give <Domain id=\"any\"> or id=\"" +
                                  std::to_string(domain) + "\"");
}

// A real camera's calibration: the raw image's intrinsics, its distortion
// (OpenCV's k1 k2 p1 p2 [k3]) and the size they hold for. A live camera needs
// the size (a wrong one would silently misuse the intrinsics); a video may
// take the file's own.
vo::CameraCalibration parseCalibration(const config::Node& n, bool size_required) {
  n.allowOnly({"fx", "fy", "cx", "cy", "distortion", "width", "height"});
  vo::CameraCalibration c;
  c.pinhole.fx = n.number("fx", 1e-3, 1e6);
  c.pinhole.fy = n.number("fy", 1e-3, 1e6);
  c.pinhole.cx = n.number("cx", -1e5, 1e5);
  c.pinhole.cy = n.number("cy", -1e5, 1e5);
  const bool sized = n.has("width") || n.has("height");
  if (size_required || sized) {
    c.width = n.integer("width", 0, 1, 8192);
    c.height = n.integer("height", 0, 1, 8192);
    if (!n.has("width")) throw config::ConfigError(n.pathOf("width"), "required key is missing");
    if (!n.has("height")) throw config::ConfigError(n.pathOf("height"), "required key is missing");
  }
  if (n.has("distortion")) {
    n.noteAsGiven("distortion");
    const auto& d = n.json().at("distortion");
    if (!d.is_array() || (d.size() != 4 && d.size() != 5))
      throw config::ConfigError(n.pathOf("distortion"), "expected [k1, k2, p1, p2] or [k1, k2, p1, p2, k3]");
    double k[5] = {0, 0, 0, 0, 0};
    for (std::size_t i = 0; i < d.size(); ++i) {
      if (!d[i].is_number() || !std::isfinite(d[i].get<double>()) || std::abs(d[i].get<double>()) > 100)
        throw config::ConfigError(n.pathOf("distortion") + "/" + std::to_string(i), "expected a number in [-100, 100]");
      k[i] = d[i].get<double>();
    }
    c.distortion = {k[0], k[1], k[2], k[3], k[4]};
    if (c.width > 0 && !vo::rectifiedCamera(c))
      throw config::ConfigError(n.pathOf("distortion"),
                                "the lens model folds over inside the image: no usable undistorted view");
  }
  return c;
}

// "odometry": {"source": "ros2", "ros2": {...}} (docs/external_odometry.md).
// The swarm's domain and security are parsed already.
void parseRos2Odometry(const Node& n, AgentConfig& c, bool monocular) {
  n.allowOnly({"topic", "type", "domain_id", "dds_config", "publisher_host", "camera_in_child", "stamp", "latency_s",
               "max_stamp_offset_s", "max_gap_s", "max_speed", "max_step_spacings", "max_turn_rate_deg_s", "keyframes",
               "noise"});
  auto& r = c.ros2;
  if (!n.has("topic")) throw ConfigError(n.pathOf("topic"), "required key is missing");
  r.topic = n.string("topic");
  if (net::rosTopicToDds(r.topic).empty())
    throw ConfigError(n.pathOf("topic"), "'" + r.topic +
                                             "' is not an absolute ROS 2 topic name (/name/name...: letters, digits "
                                             "and '_', no token starting with a digit)");
  r.type = n.string("type", r.type);
  if (!net::rosPoseTypeFromName(r.type))
    throw ConfigError(n.pathOf("type"), "expected \"nav_msgs/msg/Odometry\", \"geometry_msgs/msg/PoseStamped\" or "
                                        "\"geometry_msgs/msg/PoseWithCovarianceStamped\", got \"" + r.type + "\"");
  r.domain_id = static_cast<std::uint32_t>(n.integer("domain_id", static_cast<int>(c.domain_id), 0, 232));
  r.dds_config = n.string("dds_config", "");
  if (!r.dds_config.empty() && r.domain_id == c.domain_id)
    throw ConfigError(n.pathOf("dds_config"), "on the swarm's domain (" + std::to_string(c.domain_id) +
                                                  ") the swarm's DDS configuration holds; give another domain_id");
  if (c.dds_security.enabled() && r.domain_id == c.domain_id)
    throw ConfigError(n.pathOf("domain_id"), "must differ from the secure swarm's domain_id (" +
                                                 std::to_string(c.domain_id) + "): the odometry input is not secured");
  r.publisher_host = n.string("publisher_host", r.publisher_host);
  if (r.publisher_host.empty())
    throw ConfigError(n.pathOf("publisher_host"), "expected \"this\" (this host), \"any\", a host name or a machine id");
  auto& e = r.odometry;
  if (n.has("camera_in_child")) {
    const auto& v = n.json().at("camera_in_child");
    if (v.is_string()) n.noteAsGiven("camera_in_child");  // an object is noted as parsePose reads it
    if (v.is_string() && v.get<std::string>() == "optical")
      e.S_B_C = vo::opticalInRep103Body();
    else if (v.is_string() && v.get<std::string>() == "identity")
      e.S_B_C = fusion::Sim3d();
    else if (v.is_object())
      e.S_B_C = parsePose(n.child("camera_in_child"));
    else
      throw ConfigError(n.pathOf("camera_in_child"),
                        "expected \"optical\" (a REP 103 child frame), \"identity\" or {\"t\": [...], \"q_xyzw\": "
                        "[...]}");
    if (std::abs(e.S_B_C.logScale()) > 0)
      throw ConfigError(n.pathOf("camera_in_child") + "/scale", "the camera's pose in the child frame has no scale");
  }
  const std::string stamp = n.string("stamp", "header");
  if (stamp != "header" && stamp != "arrival")
    throw ConfigError(n.pathOf("stamp"), "expected \"header\" (the message's stamp) or \"arrival\"");
  r.stamp_on_arrival = stamp == "arrival";
  if (n.has("latency_s") && !r.stamp_on_arrival)
    throw ConfigError(n.pathOf("latency_s"), "only with \"stamp\": \"arrival\" (a header's stamp is the pose's own)");
  r.latency_s = r.stamp_on_arrival ? n.number("latency_s", 0.0, 0.0, 1.0) : 0.0;
  e.max_stamp_offset_s = n.number("max_stamp_offset_s", 1.0, 0.0, 1e6);
  e.max_gap_s = n.number("max_gap_s", e.max_gap_s, 0.01, 3600);
  // A metric VO's units are metres: a step faster than 50 m/s (180 km/h) is a
  // reset. A monocular VO's units are unknown, so it is not checked by default.
  e.max_speed = n.number("max_speed", monocular ? 0.0 : 50.0, 0.0, 1e6);
  // Unit-free, so for every VO: a step of 10 keyframe spacings between two
  // poses, or a turn faster than 720 deg/s (two turns a second).
  e.max_step_spacings = n.number("max_step_spacings", 10.0, 0.0, 1e6);
  e.max_turn_rate = n.number("max_turn_rate_deg_s", 720.0, 0.0, 1e6) * M_PI / 180.0;
  {
    const Node k = n.child("keyframes");
    k.allowOnly({"min_distance", "min_rotation_deg", "max_interval_s", "min_motion"});
    e.keyframes.min_distance = k.number("min_distance", e.keyframes.min_distance, 1e-6, 1e6);
    e.keyframes.min_rotation_deg = k.number("min_rotation_deg", e.keyframes.min_rotation_deg, 0.01, 180);
    e.keyframes.max_interval = k.number("max_interval_s", e.keyframes.max_interval, 0.01, 3600);
    e.keyframes.min_motion = k.number("min_motion", e.keyframes.min_motion, 0.0, 1e6);
    if (e.keyframes.min_motion > e.keyframes.min_distance)
      throw ConfigError(k.pathOf("min_motion"), "must not exceed min_distance");
  }
  {
    const Node v = n.child("noise");
    v.allowOnly({"sigma_trans_frac", "sigma_rot", "sigma_log_scale", "relink_sigma_log_scale"});
    e.sigma_trans_frac = v.number("sigma_trans_frac", e.sigma_trans_frac, 1e-6, 10);
    e.sigma_rot = v.number("sigma_rot", e.sigma_rot, 1e-7, 1);
    // A monocular VO's scale drifts; a stereo VO or a VIO is metric.
    e.sigma_log_scale = v.number("sigma_log_scale", monocular ? 0.03 : 0.003, 1e-7, 1);
    e.relink_sigma_log_scale = v.number("relink_sigma_log_scale", monocular ? 0.7 : 0.05, 1e-7, 10);
  }
}

}  // namespace

AgentConfig parseAgentConfig(const std::string& file, config::EffectiveConfig* effective) {
  config::EffectiveConfig own;  // AgentConfig::effective, when the caller keeps none
  if (!effective) effective = &own;
  const auto j = config::loadJsonFile(file);
  if (effective) effective->setRoot(file + ":");
  const Node root(j, file + ":", effective);
  root.allowOnly({"agent_id", "domain_id", "dds_config", "dds_config_extra", "dds_network", "dds_participants", "dds_multicast", "dds_security", "output_dir", "rate", "epoch_unix", "output_period_s",
                  "status_period_s", "peer_silence_s", "flush_period_s", "radio_kbit_s", "dds_timing", "max_clock_offset_s", "final_solve", "linger_s", "linger_max_s", "journal", "pose_output", "tf_output", "scenario", "swarm", "odometry", "ranging", "fusion"});
  AgentConfig c;
  c.agent_id = static_cast<fusion::AgentId>(root.integer("agent_id", -1, 1, 65535));
  if (!root.has("agent_id")) throw ConfigError(root.pathOf("agent_id"), "required key is missing");
  c.domain_id = static_cast<std::uint32_t>(root.integer("domain_id", 0, 0, 232));
  c.dds_config = root.string("dds_config", "");
  c.dds_config_extra = root.string("dds_config_extra", "");
  if (!c.dds_config_extra.empty()) {
    // Cyclone takes a comma-separated list of configurations, each XML or a
    // file:// URI; a fragment is one more element of that list.
    const auto first = c.dds_config_extra.find_first_not_of(" \t\r\n");
    if (first == std::string::npos || c.dds_config_extra.compare(first, 11, "<CycloneDDS") != 0)
      throw ConfigError(root.pathOf("dds_config_extra"),
                        "expected an XML fragment <CycloneDDS><Domain id=\"any\">...</Domain></CycloneDDS>");
    if (c.dds_config_extra.find(',') != std::string::npos)
      throw ConfigError(root.pathOf("dds_config_extra"),
                        "a comma would split it into two configurations (Cyclone's list separator)");
  }
  if (!root.has("dds_network")) {  // the loopback default's
    c.dds_participants = root.integer("dds_participants", c.dds_participants, 2, 120);
    c.dds_multicast = root.boolean("dds_multicast", c.dds_multicast);
  }
  if (root.has("dds_network")) {
    const Node nn = root.child("dds_network");
    nn.allowOnly({"interface", "peers", "multicast", "max_participants", "announce_period_s"});
    if (root.has("dds_config"))
      throw ConfigError(nn.path(), "give either dds_network or dds_config (a whole Cyclone configuration), not both");
    if (root.has("dds_multicast") || root.has("dds_participants"))
      throw ConfigError(nn.path(), "dds_multicast and dds_participants are for the loopback default; use "
                                   "dds_network's multicast and max_participants");
    net::NetworkConfig n;
    n.interface = nn.string("interface");
    n.multicast = nn.boolean("multicast", false);
    n.max_participants = nn.integer("max_participants", n.max_participants, 2, 120);
    if (nn.has("announce_period_s"))
      n.announce_period_s = nn.number("announce_period_s", 1.0, net::kMaxAnnouncePeriodS);
    if (nn.has("peers")) {
      nn.noteAsGiven("peers");
      const auto& arr = nn.json().at("peers");
      if (!arr.is_array()) throw ConfigError(nn.pathOf("peers"), "expected an array of addresses");
      for (std::size_t i = 0; i < arr.size(); ++i) {
        if (!arr[i].is_string())
          throw ConfigError(nn.pathOf("peers") + "/" + std::to_string(i), "expected a string, got " + arr[i].dump());
        n.peers.push_back(arr[i].get<std::string>());
      }
    }
    if (const auto e = net::checkNetworkConfig(n)) throw ConfigError(nn.pathOf(e->field), e->reason);
    c.dds_network = n;
  }
  if (root.has("dds_security")) {
    const Node sec = root.child("dds_security");
    sec.allowOnly({"identity_ca", "identity_certificate", "private_key", "permissions_ca", "governance",
                   "permissions", "crl"});
    // An existing file, as an absolute path (the plugins take file: URIs).
    // A systemd credential exists only inside its service: --check runs
    // outside, so it is noted, and the start checks it (missingCredential).
    auto existingFile = [&](const char* key) {
      const std::string path = sec.string(key);
      const std::string abs = std::filesystem::absolute(path).string();
      if (credentialUnit(abs) && !std::filesystem::exists(abs)) {
        c.systemd_credentials.push_back({sec.pathOf(key), abs});
        return abs;
      }
      requireFile(sec, key, path);
      return abs;
    };
    net::SecurityFiles& f = c.dds_security;
    f.identity_ca = existingFile("identity_ca");
    f.identity_certificate = existingFile("identity_certificate");
    f.private_key = existingFile("private_key");
    f.permissions_ca = existingFile("permissions_ca");
    f.governance = existingFile("governance");
    f.permissions = existingFile("permissions");
    if (sec.has("crl")) f.crl = existingFile("crl");  // optional: the CA's revocations
    // Cyclone's access control cannot parse a governance or permissions
    // document that names a domain id beyond 230 ("Can not parse governance
    // file" at the start, for <max>231</max> as for 232).
    if (c.domain_id > net::kMaxSecureDomainId)
      throw ConfigError(root.pathOf("domain_id"),
                        fmt::format("{}: DDS Security (Cyclone's governance and permissions) takes domain ids 0 to {} "
                                    "only; give a secure swarm one of those",
                                    c.domain_id, net::kMaxSecureDomainId));
  }
  c.output_dir = root.string("output_dir", "out/agent_" + std::to_string(c.agent_id));
  c.rate = root.number("rate", 1.0, 1e-3, 1e4);
  c.epoch_unix = root.number("epoch_unix", 0.0, 0.0, 1e11);
  c.output_period_s = root.number("output_period_s", c.output_period_s, 0.05, 3600);
  c.status_period_s = root.number("status_period_s", c.status_period_s, 0.05, 3600);
  c.peer_silence_s = root.number("peer_silence_s", c.peer_silence_s, 0.1, 86400);
  if (c.peer_silence_s <= c.status_period_s)
    throw ConfigError(root.pathOf("peer_silence_s"),
                      fmt::format("must be more than status_period_s ({} s): a peer is silent between two statuses",
                                  c.status_period_s));
  c.linger_s = root.number("linger_s", c.linger_s, 0, 86400);
  c.linger_max_s = root.number("linger_max_s", std::max(c.linger_max_s, c.linger_s), 0, 86400);
  if (c.linger_max_s < c.linger_s)
    throw ConfigError(root.pathOf("linger_max_s"),
                      fmt::format("must be at least linger_s ({} s): it bounds the wait that linger_s ends when "
                                  "nothing progresses", c.linger_s));
  c.flush_period_s = root.number("flush_period_s", c.flush_period_s, 0.0, 10.0);
  c.radio_kbit_s = root.number("radio_kbit_s", c.radio_kbit_s, 0.0, 1e7);
  if (c.radio_kbit_s > 0 && c.radio_kbit_s < 1)
    throw ConfigError(root.pathOf("radio_kbit_s"),
                      fmt::format("{} kbit/s cannot carry a swarm: give the radio's rate (1 or more), or 0 for no "
                                  "budget", c.radio_kbit_s));
  {
    const std::string timing = root.string("dds_timing", c.radio_kbit_s > 0 ? "sparse" : "lan");
    if (timing != "lan" && timing != "sparse")
      throw ConfigError(root.pathOf("dds_timing"), "expected \"lan\" or \"sparse\", got \"" + timing + "\"");
    c.sparse_dds_timing = timing == "sparse";
  }
  if (c.radio_kbit_s > 0 && c.dds_network && !root.child("dds_network").has("max_participants"))
    c.dds_network->max_participants = net::kNarrowRadioMaxParticipants;
  c.max_clock_offset_s = root.number("max_clock_offset_s", c.max_clock_offset_s, 1e-6, 1e6);
  {
    const Node jn = root.child("journal");
    jn.allowOnly({"enabled", "path", "sync_period_s", "retry_period_s", "max_pending_mb", "keep_missions"});
    c.journal.enabled = jn.boolean("enabled", c.journal.enabled);
    c.journal.path = jn.string("path", "");  // empty: <output_dir>/journal.covor
    if (jn.has("path") && c.journal.path.empty()) throw ConfigError(jn.pathOf("path"), "must not be empty");
    c.journal.sync_period_s = jn.number("sync_period_s", c.journal.sync_period_s, 0.0, 3600);
    c.journal.retry_period_s = jn.number("retry_period_s", c.journal.retry_period_s, 0.0, 3600);
    c.journal.max_pending_mb = jn.number("max_pending_mb", c.journal.max_pending_mb, 0.0, 65536);
    c.journal.keep_missions = jn.integer("keep_missions", c.journal.keep_missions, 0, 100000);
  }
  {
    const Node pn = root.child("pose_output");
    pn.allowOnly({"enabled", "domain_id", "topic", "frame_id", "covariance_period_s", "dds_config"});
    auto& po = c.pose_output;
    po.enabled = pn.boolean("enabled", root.has("pose_output"));  // a section enables it
    po.domain_id = static_cast<std::uint32_t>(pn.integer("domain_id", static_cast<int>(c.domain_id), 0, 232));
    po.topic = pn.string("topic", "/covor/agent_" + std::to_string(c.agent_id) + "/pose");
    if (net::rosTopicToDds(po.topic).empty())
      throw ConfigError(pn.pathOf("topic"), "'" + po.topic +
                                                "' is not an absolute ROS 2 topic name (/name/name...: letters, "
                                                "digits and '_', no token starting with a digit)");
    po.frame_id = pn.string("frame_id", po.frame_id);
    if (po.frame_id.empty()) throw ConfigError(pn.pathOf("frame_id"), "must not be empty");
    po.covariance_period_s = pn.number("covariance_period_s", po.covariance_period_s, 0.01, 3600);
    po.dds_config = pn.string("dds_config", "");
    if (!po.dds_config.empty() && po.domain_id == c.domain_id)
      throw ConfigError(pn.pathOf("dds_config"), "on the swarm's domain (" + std::to_string(c.domain_id) +
                                                     ") the swarm's DDS configuration holds; give another domain_id");
    // Its participant is never secured: it is for the robot's own consumers.
    if (po.enabled && c.dds_security.enabled() && po.domain_id == c.domain_id)
      throw ConfigError(pn.pathOf("domain_id"), "must differ from the secure swarm's domain_id (" +
                                                    std::to_string(c.domain_id) + "): the pose output is not secured");
  }
  c.final_solve = root.string("final_solve", c.final_solve);
  if (c.final_solve != "warm" && c.final_solve != "canonical")
    throw ConfigError(root.pathOf("final_solve"), "expected \"warm\" or \"canonical\"");

  bool own_monocular = true;  // this agent's, from the swarm or the scenario
  if (root.has("scenario") == root.has("swarm"))
    throw ConfigError(root.pathOf(""), "exactly one of \"scenario\" (simulation) or \"swarm\" (explicit) is required");
  if (root.has("scenario")) {
    const Node s = root.child("scenario");
    s.allowOnly({"gt", "times", "agents", "seed", "monocular", "uwb_rate_hz", "anchor", "vo_trajectory",
                 "clock_offset_s"});
    c.use_scenario = true;
    c.gt_path = s.string("gt");
    requireFile(s, "gt", c.gt_path);
    c.times_path = s.string("times", "");
    if (!c.times_path.empty()) requireFile(s, "times", c.times_path);
    c.scenario.agents = s.integer("agents", 4, 1, 64);
    c.scenario.seed = static_cast<std::uint64_t>(s.integer("seed", 1, 0, 2147483647));
    c.scenario.monocular = s.boolean("monocular", true);
    own_monocular = c.scenario.monocular;
    c.scenario.uwb.rate_hz = s.number("uwb_rate_hz", 1.0, 0.01, 100);
    if (s.boolean("anchor", true)) c.scenario.anchors = {defaultAnchor()};
    c.scenario.vo_trajectory = s.string("vo_trajectory", "");
    // A drill: this robot's clock off by this much (its stamps; docs/clocks.md).
    if (s.has("clock_offset_s")) c.scenario.clock_offset_s[c.agent_id] = s.number("clock_offset_s", 0.0, -1e4, 1e4);
    if (static_cast<int>(c.agent_id) > c.scenario.agents)
      throw ConfigError(root.pathOf("agent_id"), "agent " + std::to_string(c.agent_id) + " is not in a swarm of " +
                                                     std::to_string(c.scenario.agents));
    // The ground truth and the VO poses, as the start reads them (the
    // scenario is built from them there): files it cannot split among the
    // agents are a configuration error, not a failed start.
    std::size_t gt_poses = 0;
    try {
      c.scenario_gt = std::make_shared<const vo::Trajectory>(vo::readAny(c.gt_path, c.times_path));
      gt_poses = c.scenario_gt->size();
    } catch (const std::runtime_error& e) {
      const bool times = !c.times_path.empty() && std::string(e.what()).rfind(c.times_path, 0) == 0;
      throw ConfigError(s.pathOf(times ? "times" : "gt"), e.what());
    }
    if (gt_poses < 2 * static_cast<std::size_t>(c.scenario.agents))
      throw ConfigError(s.pathOf("agents"), std::to_string(c.scenario.agents) + " agents need 2 poses each, and " +
                                                c.gt_path + " has " + std::to_string(gt_poses));
    if (!c.scenario.vo_trajectory.empty()) {
      requireFile(s, "vo_trajectory", c.scenario.vo_trajectory);
      std::size_t vo_poses = 0;
      try {
        c.scenario.vo_poses = std::make_shared<const vo::Trajectory>(vo::readAny(c.scenario.vo_trajectory));
        vo_poses = c.scenario.vo_poses->size();
      } catch (const std::runtime_error& e) {
        throw ConfigError(s.pathOf("vo_trajectory"), e.what());
      }
      if (vo_poses != gt_poses)
        throw ConfigError(s.pathOf("vo_trajectory"), std::to_string(vo_poses) + " poses, and the ground truth has " +
                                                         std::to_string(gt_poses) +
                                                         ": one VO pose for each ground-truth pose is needed");
    }
  } else {
    c.use_scenario = false;
    const Node s = root.child("swarm");
    s.allowOnly({"agents", "anchors"});
    if (!s.has("agents") || !s.json().at("agents").is_array() || s.json().at("agents").empty())
      throw ConfigError(s.pathOf("agents"), "expected a non-empty array of agents");
    const auto& arr = s.json().at("agents");
    for (std::size_t i = 0; i < arr.size(); ++i) {
      const Node a(arr[i], s.pathOf("agents") + "/" + std::to_string(i), s.effective());
      a.allowOnly({"id", "S_G_L", "l_C_ant", "monocular"});
      fusion::AgentSetup st;
      st.id = static_cast<fusion::AgentId>(a.integer("id", -1, 1, 65535));
      if (!a.has("id")) throw ConfigError(a.pathOf("id"), "required key is missing");
      for (const auto& other : c.agents)
        if (other.id == st.id) throw ConfigError(a.pathOf("id"), "duplicate agent id " + std::to_string(st.id));
      st.S_G_L = parsePose(a.child("S_G_L"));
      if (a.has("l_C_ant")) {
        const auto l = a.numbers("l_C_ant", 3);
        st.l_C_ant = Eigen::Vector3d(l[0], l[1], l[2]);
      }
      const bool mono = a.boolean("monocular", true);
      st.info_prior = fusion::makeInformation(0.01, 1e-3, mono ? 2.0 : 0.01);
      if (st.id == c.agent_id) own_monocular = mono;
      c.agents.push_back(st);
    }
    if (s.has("anchors")) {
      const auto& an = s.json().at("anchors");
      if (!an.is_array()) throw ConfigError(s.pathOf("anchors"), "expected an array");
      for (std::size_t i = 0; i < an.size(); ++i) {
        const Node a(an[i], s.pathOf("anchors") + "/" + std::to_string(i), s.effective());
        a.allowOnly({"id", "p_G", "sigma"});
        fusion::Anchor anc;
        anc.id = static_cast<fusion::AnchorId>(a.integer("id", 0, 0, 65535));
        const auto p = a.numbers("p_G", 3);
        anc.p_G_anc = Eigen::Vector3d(p[0], p[1], p[2]);
        const double sg = a.number("sigma", 0.01, 0, 100);
        anc.cov_p = Eigen::Matrix3d::Identity() * sg * sg;
        c.anchors.push_back(anc);
      }
    }
    bool found = false;
    for (const auto& a : c.agents) found = found || a.id == c.agent_id;
    if (!found) throw ConfigError(root.pathOf("agent_id"), "agent " + std::to_string(c.agent_id) + " is not in swarm/agents");
  }

  {
    const Node o = root.child("odometry");
    o.allowOnly({"source", "trajectory", "kitti", "stereo", "video", "camera", "calibration", "ros2"});
    c.odometry_source = o.string("source", "simulated");
    rejectOdometryKeysForOtherSources(o, c.odometry_source);
    if (c.odometry_source == "simulated") {
      if (!c.use_scenario) throw ConfigError(o.pathOf("source"), "\"simulated\" odometry needs a \"scenario\"");
    } else if (c.odometry_source == "trajectory") {
      c.trajectory_path = o.string("trajectory");
      requireFile(o, "trajectory", c.trajectory_path);
      try {  // the start takes these poses
        c.trajectory_poses = std::make_shared<const vo::Trajectory>(vo::readAny(c.trajectory_path));
      } catch (const std::runtime_error& e) {
        throw ConfigError(o.pathOf("trajectory"), e.what());
      }
    } else if (c.odometry_source == "images") {
      c.images_kitti = o.string("kitti");
      requireFile(o, "kitti", c.images_kitti + "/calib.txt");
      c.images_stereo = o.boolean("stereo", false);
      // Its calibration and lists, as the start reads them (no image is
      // read): a folder the VO cannot run on is a configuration error.
      try {
        vo::readKittiFolder(c.images_kitti, c.images_stereo);
      } catch (const std::runtime_error& e) {
        throw ConfigError(o.pathOf("kitti"), e.what());
      }
    } else if (c.odometry_source == "video") {
      c.video_path = o.string("video");
      requireFile(o, "video", c.video_path);
      if (!o.has("calibration")) throw ConfigError(o.pathOf("calibration"), "required for a video");
      c.calibration = parseCalibration(o.child("calibration"), false);
    } else if (c.odometry_source == "camera") {
      if (c.rate != 1.0)
        throw ConfigError(root.pathOf("rate"), "a live camera runs in real time: rate must be 1");
      if (!o.has("camera")) throw ConfigError(o.pathOf("camera"), "required: {\"device\": ...}");
      const Node cam = o.child("camera");
      cam.allowOnly({"device", "width", "height", "fps", "latency_s"});
      if (!cam.has("device")) throw ConfigError(cam.pathOf("device"), "required key is missing");
      c.camera.device = cam.string("device");
      if (c.camera.device.empty()) throw ConfigError(cam.pathOf("device"), "must not be empty");
      c.camera.width = cam.integer("width", 0, 0, 8192);
      c.camera.height = cam.integer("height", 0, 0, 8192);
      c.camera.fps = cam.number("fps", 0, 0, 1000);
      c.camera.latency_s = cam.number("latency_s", 0, 0, 1);
      if (!o.has("calibration")) throw ConfigError(o.pathOf("calibration"), "required for a camera");
      c.calibration = parseCalibration(o.child("calibration"), true);
      if (c.camera.width > 0 && c.camera.width != c.calibration.width)
        throw ConfigError(cam.pathOf("width"), "differs from calibration/width");
      if (c.camera.height > 0 && c.camera.height != c.calibration.height)
        throw ConfigError(cam.pathOf("height"), "differs from calibration/height");
    } else if (c.odometry_source == "ros2") {
      if (c.rate != 1.0)
        throw ConfigError(root.pathOf("rate"), "a live odometry topic runs in real time: rate must be 1");
      if (!o.has("ros2")) throw ConfigError(o.pathOf("ros2"), "required: {\"topic\": ...}");
      parseRos2Odometry(o.child("ros2"), c, own_monocular);
    } else {
      throw ConfigError(o.pathOf("source"), "expected \"simulated\", \"trajectory\", \"images\", \"video\", "
                                            "\"camera\" or \"ros2\", got \"" + c.odometry_source + "\"");
    }
  }
  {
    const Node tn = root.child("tf_output");
    tn.allowOnly({"enabled", "domain_id", "parent_frame", "child_frame", "period_s", "dds_config"});
    auto& to = c.tf_output;
    to.enabled = tn.boolean("enabled", root.has("tf_output"));  // a section enables it
    const std::uint32_t default_domain = c.pose_output.enabled ? c.pose_output.domain_id : c.domain_id;
    to.domain_id = static_cast<std::uint32_t>(tn.integer("domain_id", static_cast<int>(default_domain), 0, 232));
    to.parent_frame = tn.string("parent_frame", to.parent_frame);
    if (to.parent_frame.empty()) throw ConfigError(tn.pathOf("parent_frame"), "must not be empty");
    to.child_frame = tn.string("child_frame", "");
    if (tn.has("child_frame") && to.child_frame.empty()) throw ConfigError(tn.pathOf("child_frame"), "must not be empty");
    to.period_s = tn.number("period_s", to.period_s, 0.001, 3600);
    to.dds_config = tn.string("dds_config", "");
    if (!to.dds_config.empty() && to.domain_id == c.domain_id)
      throw ConfigError(tn.pathOf("dds_config"), "on the swarm's domain (" + std::to_string(c.domain_id) +
                                                     ") the swarm's DDS configuration holds; give another domain_id");
    if (to.enabled && c.odometry_source != "ros2")
      throw ConfigError(root.pathOf("tf_output"), "needs \"odometry\": {\"source\": \"ros2\"}: the transform is from that "
                                       "odometry's frame");
    if (to.enabled && own_monocular)
      throw ConfigError(root.pathOf("tf_output"), "needs a metric odometry (\"monocular\": false for this agent): a monocular "
                                       "VO's frame has a scale that a transform cannot carry");
    if (to.enabled && c.dds_security.enabled() && to.domain_id == c.domain_id)
      throw ConfigError(tn.pathOf("domain_id"), "must differ from the secure swarm's domain_id (" +
                                                    std::to_string(c.domain_id) + "): the transform is not secured");
  }
  {
    const Node r = root.child("ranging");
    r.allowOnly({"source", "csv", "device", "baud", "protocol", "init_command", "sigma", "latency_s", "nlos",
                 "anchor_ids", "pipe", "stamp_on_arrival"});
    c.ranging_source = r.string("source", "simulated");
    rejectRangingKeysForOtherSources(r, c.ranging_source);
    if (r.has("anchor_ids") && r.string("protocol", "dwm1001") != "linktrack")
      throw ConfigError(r.pathOf("anchor_ids"), "only for a LinkTrack device (\"source\": \"serial\", \"protocol\": "
                                                "\"linktrack\"): the modules' roles");
    if (c.ranging_source == "csv" || c.ranging_source == "serial" || c.ranging_source == "pipe") {
      const Node n = r.child("nlos");  // the ranges' power fields
      n.allowOnly({"power_gap_db", "sigma_scale"});
      c.nlos.power_gap_db = n.number("power_gap_db", c.nlos.power_gap_db, 0.0, 60.0);
      c.nlos.sigma_scale = n.number("sigma_scale", c.nlos.sigma_scale, 1.0, 100.0);
    }
    if (c.ranging_source == "simulated") {
      if (!c.use_scenario) throw ConfigError(r.pathOf("source"), "\"simulated\" ranging needs a \"scenario\"");
    } else if (c.ranging_source == "csv") {
      c.csv_path = r.string("csv");
      requireFile(r, "csv", c.csv_path);
    } else if (c.ranging_source == "serial") {
      c.serial.device = r.string("device");
      if (c.rate != 1.0)
        throw ConfigError(root.pathOf("rate"), "a live UWB device runs in real time: rate must be 1");
      c.serial.protocol = r.string("protocol", "dwm1001");
      if (c.serial.protocol != "dwm1001" && c.serial.protocol != "covor" && c.serial.protocol != "linktrack")
        throw ConfigError(r.pathOf("protocol"), "expected \"dwm1001\", \"covor\" or \"linktrack\"");
      // A LinkTrack module's UART runs at 921600 baud unless set otherwise (NAssistant).
      c.serial.baud = r.integer("baud", c.serial.protocol == "linktrack" ? 921600 : 115200, 1200, 4000000);
      if (ranging::baudConstant(c.serial.baud) < 0)
        throw ConfigError(r.pathOf("baud"), "unsupported baud rate " + std::to_string(c.serial.baud));
      c.serial.init_command = r.string("init_command", c.serial.protocol == "dwm1001" ? "\r\rlec\r" : "");
      if (r.has("anchor_ids")) {
        r.noteAsGiven("anchor_ids");
        const auto& arr = r.json().at("anchor_ids");
        if (!arr.is_array()) throw ConfigError(r.pathOf("anchor_ids"), "expected an array of module ids");
        for (std::size_t i = 0; i < arr.size(); ++i) {
          if (!arr[i].is_number_integer() || arr[i].get<std::int64_t>() < 0 || arr[i].get<std::int64_t>() > 255)
            throw ConfigError(r.pathOf("anchor_ids") + "/" + std::to_string(i),
                              "expected a module id, a whole number in [0, 255], got " + arr[i].dump());
          c.serial.anchor_ids.push_back(arr[i].get<std::uint32_t>());
        }
      }
      c.serial.latency_s = r.number("latency_s", 0.0, 0.0, 1.0);
      c.serial.decoder.agent = c.agent_id;
      c.serial.decoder.sigma = r.number("sigma", 0.15, 1e-3, 10);
    } else if (c.ranging_source == "pipe") {
      c.pipe.path = r.string("pipe");
      if (c.rate != 1.0) throw ConfigError(root.pathOf("rate"), "a range pipe runs in real time: rate must be 1");
      std::error_code ec;
      const auto st = std::filesystem::status(c.pipe.path, ec);
      if (std::filesystem::exists(st) && st.type() != std::filesystem::file_type::fifo)
        throw ConfigError(r.pathOf("pipe"), c.pipe.path + " is not a named pipe (FIFO): remove it, or name another "
                                            "path (a start makes the pipe)");
      const auto dir = std::filesystem::absolute(c.pipe.path, ec).parent_path();
      if (!std::filesystem::exists(st) && !std::filesystem::is_directory(dir, ec))
        throw ConfigError(r.pathOf("pipe"), "its directory " + dir.string() + " does not exist");
      c.pipe.latency_s = r.number("latency_s", 0.0, 0.0, 1.0);
      c.pipe.stamp_on_arrival = r.boolean("stamp_on_arrival", false);
      c.pipe.agent = c.agent_id;
    } else if (c.ranging_source != "none") {
      throw ConfigError(r.pathOf("source"), "expected \"simulated\", \"csv\", \"serial\", \"pipe\" or \"none\"");
    }
  }
  {
    const Node f = root.child("fusion");
    f.allowOnly({"graph", "solver"});
    c.graph = config::parseGraphConfig(f.child("graph"));
    c.solver = config::parseSolverConfig(f.child("solver"));
  }
  // Each Cyclone configuration on the domain it is written for: the swarm's
  // (dds_config, dds_config_extra), and an output's or input's own. An
  // output without one takes the swarm's on its own domain, where a <Domain>
  // for the swarm's id does not apply; --check says so (dds_check.h).
  checkCycloneConfig(root.pathOf("dds_config"), c.dds_config, c.domain_id, "the swarm's");
  checkCycloneConfig(root.pathOf("dds_config_extra"), c.dds_config_extra, c.domain_id, "the swarm's");
  if (c.pose_output.enabled)
    checkCycloneConfig(root.pathOf("pose_output") + "/dds_config", c.pose_output.dds_config, c.pose_output.domain_id,
                       "the pose output's");
  if (c.tf_output.enabled)
    checkCycloneConfig(root.pathOf("tf_output") + "/dds_config", c.tf_output.dds_config, c.tf_output.domain_id,
                       "the transforms'");
  if (c.odometry_source == "ros2")
    checkCycloneConfig(root.pathOf("odometry") + "/ros2/dds_config", c.ros2.dds_config, c.ros2.domain_id,
                       "the odometry topic's");
  c.effective = std::make_shared<const config::Json>(effective->json());
  return c;
}

vo::SimulatedVoConfig parseVoNoise(const config::Node& v, vo::SimulatedVoConfig c) {
  v.allowOnly({"sigma_rot", "sigma_trans_frac", "sigma_log_scale", "sigma_log_scale_stereo"});
  if (v.has("sigma_rot")) {
    const auto r = v.numbers("sigma_rot", 3);
    for (std::size_t i = 0; i < 3; ++i) {
      if (!(r[i] > 0 && r[i] < 1))
        throw config::ConfigError(v.pathOf("sigma_rot"), "each entry must be in (0, 1) rad/sqrt(m)");
      c.sigma_rot(static_cast<Eigen::Index>(i)) = r[i];
    }
  }
  c.sigma_trans_frac = v.number("sigma_trans_frac", c.sigma_trans_frac, 1e-6, 1);
  c.sigma_log_scale = v.number("sigma_log_scale", c.sigma_log_scale, 1e-7, 1);
  c.sigma_log_scale_stereo = v.number("sigma_log_scale_stereo", c.sigma_log_scale_stereo, 1e-7, 1);
  return c;
}

std::string fusionSettings(const AgentConfig& c) {
  return config::Json{{"graph", config::toJson(c.graph)}, {"solver", config::toJson(c.solver)}}.dump();
}

net::RequiredHost requiredPublisherHost(const AgentConfig::Ros2Odometry& rc, const std::string& machine_id_file) {
  net::RequiredHost r;
  if (rc.publisher_host == "any") return r;
  if (rc.publisher_host != "this") {
    (net::isMachineId(rc.publisher_host) ? r.machine_id : r.name) = rc.publisher_host;
    return r;
  }
  char name[256] = "";
  if (gethostname(name, sizeof name - 1) == 0) r.name = name;  // unknown: nothing to compare with
  std::ifstream in(machine_id_file);
  std::string id;
  if (in >> id && net::isMachineId(id)) r.machine_id = id;
  return r;
}

vo::PoseReading ros2Reading(const net::RosPose& m, double t, double t_received,
                            const std::optional<net::PublisherHost>& host, const net::RequiredHost& required) {
  vo::PoseReading r;
  r.t = t;
  r.t_received = t_received;
  r.p_O_B = m.p;
  r.q_O_B_xyzw = m.q_xyzw;
  r.frame_id = m.frame_id;
  r.child_frame_id = m.child_frame_id;
  r.source = m.publisher;
  r.other_host = host && net::runsOn(*host, required) == false;
  return r;
}

double announcePeriod(const AgentConfig& c) {
  if (!c.dds_config.empty()) return 0.0;
  if (c.dds_network && c.dds_network->announce_period_s > 0.0) return c.dds_network->announce_period_s;
  return c.radio_kbit_s > 0 ? net::kNarrowRadioAnnouncePeriodS : net::kAnnouncePeriodS;
}

std::string ddsXml(const AgentConfig& c) {
  std::string xml;
  if (!c.dds_config.empty()) {
    xml = c.dds_config;
  } else if (c.dds_network) {
    net::NetworkConfig n = *c.dds_network;
    n.announce_period_s = announcePeriod(c);
    xml = net::networkConfig(n);
  } else {
    xml = net::loopbackConfig(c.dds_participants, c.dds_multicast, announcePeriod(c));
  }
  if (c.sparse_dds_timing) xml += "," + net::narrowRadioConfig();
  if (!c.dds_config_extra.empty()) xml += "," + c.dds_config_extra;
  return xml;
}

std::vector<std::string> cycloneTexts(const std::string& list) {
  std::vector<std::string> out;
  for (const auto& part : net::cycloneConfigParts(list)) {
    if (part.is_xml)
      out.push_back(part.text);
    else if (std::string why; auto text = slurp(part.text, why))
      out.push_back(std::move(*text));
  }
  return out;
}

std::optional<TraceTarget> traceTarget(const std::string& trace) {
  if (trace == "stdout" || trace == "stderr") return std::nullopt;
  const std::filesystem::path f(trace);
  const std::string dir = f.has_parent_path() ? f.parent_path().string() : ".";
  if (dir.find('$') != std::string::npos) return std::nullopt;
  std::error_code ec;
  if (trace.find('$') == std::string::npos && std::filesystem::exists(f, ec)) return TraceTarget{trace, false};
  return TraceTarget{dir, true};
}

std::vector<DdsDomain> ddsDomains(const AgentConfig& c) {
  const std::string swarm = ddsXml(c);
  std::vector<DdsDomain> out = {{"/dds_config", "the swarm's", c.domain_id, swarm}};
  auto add = [&](const char* key, const char* who, std::uint32_t domain, const std::string& own) {
    if (own.empty())
      out.push_back({"/dds_config", who, domain, swarm});
    else
      out.push_back({key, who, domain, own});
  };
  if (c.pose_output.enabled)
    add("/pose_output/dds_config", "the pose output's", c.pose_output.domain_id, c.pose_output.dds_config);
  if (c.tf_output.enabled) add("/tf_output/dds_config", "the transforms'", c.tf_output.domain_id, c.tf_output.dds_config);
  if (c.odometry_source == "ros2")
    add("/odometry/ros2/dds_config", "the odometry topic's", c.ros2.domain_id, c.ros2.dds_config);
  return out;
}

namespace {
std::shared_ptr<const vo::Trajectory> keptOrRead(const std::shared_ptr<const vo::Trajectory>& kept,
                                                 const std::string& path, const std::string& times = "") {
  return kept ? kept : std::make_shared<const vo::Trajectory>(vo::readAny(path, times));
}
}  // namespace

std::shared_ptr<const vo::Trajectory> scenarioTruth(const AgentConfig& c) {
  return keptOrRead(c.scenario_gt, c.gt_path, c.times_path);
}

std::shared_ptr<const vo::Trajectory> odometryTrajectory(const AgentConfig& c) {
  return keptOrRead(c.trajectory_poses, c.trajectory_path);
}

SwarmLayout swarmLayout(const AgentConfig& c) {
  SwarmLayout l;
  if (!c.use_scenario) {
    l.setups = c.agents;
    l.anchors = c.anchors;
    return l;
  }
  l.truth = scenarioTruth(c);
  l.scenario = buildScenario(*l.truth, c.scenario);
  l.setups = l.scenario->setups;
  l.anchors = l.scenario->anchors;
  return l;
}

std::optional<std::string> credentialUnit(const std::string& path) {
  static constexpr const char kDir[] = "/run/credentials/";
  if (path.rfind(kDir, 0) != 0) return std::nullopt;
  const std::string rest = path.substr(sizeof kDir - 1);
  const auto slash = rest.find('/');
  if (slash == 0 || slash == std::string::npos || slash + 1 == rest.size()) return std::nullopt;
  return rest.substr(0, slash);
}

const AgentConfig::Credential* absentCredential(const AgentConfig& c) {
  for (const auto& cr : c.systemd_credentials)
    if (!std::filesystem::exists(cr.file)) return &cr;
  return nullptr;
}

std::optional<config::ConfigError> missingCredential(const AgentConfig& c) {
  const auto* cr = absentCredential(c);
  if (!cr) return std::nullopt;
  return config::ConfigError(cr->key, cr->file + " is not there: a systemd credential exists only inside the service "
                                      "that loads it (" + credentialUnit(cr->file).value_or("?") +
                                      ", LoadCredential=NAME:FILE; docs/security.md). Start the agent as that "
                                      "service, or name the file itself");
}

std::string journalPath(const AgentConfig& c) {
  return c.journal.path.empty() ? (std::filesystem::path(c.output_dir) / "journal.covor").string() : c.journal.path;
}

std::string outputLockPath(const AgentConfig& c) {
  return (std::filesystem::path(c.output_dir) / ".covor-agent.lock").string();
}

std::string journalDataTag(const AgentConfig& c) {
  std::string tag = "odometry=" + c.odometry_source + " " + c.trajectory_path + c.images_kitti + c.video_path +
                    (c.images_stereo ? " stereo" : "") + " ranging=" + c.ranging_source + " " + c.csv_path;
  if (c.use_scenario) {
    tag += " scenario=" + c.gt_path + "|" + c.times_path + "|" + std::to_string(c.scenario.agents) + "|" +
           std::to_string(c.scenario.seed) + "|" + std::to_string(c.scenario.uwb.rate_hz) + "|" +
           (c.scenario.monocular ? "mono" : "stereo") + "|" + c.scenario.vo_trajectory;
    if (const auto off = c.scenario.clock_offset_s.find(c.agent_id); off != c.scenario.clock_offset_s.end())
      tag += fmt::format("|clock{:+.9g}", off->second);
  }
  return tag;
}

std::string describe(const AgentConfig& c) {
  std::string s = "agent " + std::to_string(c.agent_id) + " on DDS domain " + std::to_string(c.domain_id) + ", ";
  if (!c.dds_config.empty())
    s += "Cyclone configuration given";
  else if (c.dds_network)
    s += "network " + c.dds_network->interface +
         (c.dds_network->multicast ? " (multicast)"
                                    : " (" + std::to_string(c.dds_network->peers.size()) +
                                          (c.dds_network->peers.size() == 1 ? " peer)" : " peers)"));
  else
    s += std::string("loopback only") + (c.dds_multicast ? " (multicast)" : "");
  if (const double a = announcePeriod(c); a > 0) {
    s += fmt::format(", announced every {:g} s", a);
    if (c.dds_network && !c.dds_network->multicast)
      s += fmt::format(" to {} ports of each peer (about {:.1f} kbit/s, and as much in ICMP replies from ports that "
                       "no participant holds; dds_network.max_participants and announce_period_s lower it)",
                       c.dds_network->max_participants + 1, net::announceKbitS(*c.dds_network, a));
  }
  if (c.sparse_dds_timing) s += ", DDS's sparse timing";
  s += c.dds_security.enabled() ? ", DDS Security\n" : ", open swarm\n";
  if (c.use_scenario)
    s += "swarm: simulated scenario, " + std::to_string(c.scenario.agents) + " agents, seed " +
         std::to_string(c.scenario.seed) + ", ground truth " + c.gt_path + "\n";
  else
    s += "swarm: " + std::to_string(c.agents.size()) + " agents, " + std::to_string(c.anchors.size()) +
         (c.anchors.size() == 1 ? " anchor\n" : " anchors\n");
  s += "odometry: " + c.odometry_source;
  if (c.odometry_source == "camera") s += " " + c.camera.device;
  if (c.odometry_source == "video") s += " " + c.video_path;
  if (c.odometry_source == "images") s += " " + c.images_kitti;
  if (c.odometry_source == "trajectory") s += " " + c.trajectory_path;
  if (c.odometry_source == "ros2")
    s += " " + c.ros2.topic + " (" + c.ros2.type + ", domain " + std::to_string(c.ros2.domain_id) +
         (c.ros2.stamp_on_arrival ? ", stamped on arrival" : "") + ") from a publisher on " +
         (c.ros2.publisher_host == "this" ? "this host, " : "") + requiredPublisherHost(c.ros2).describe();
  s += "; ranging: " + c.ranging_source;
  if (c.ranging_source == "serial")
    s += " " + c.serial.device + " (" + c.serial.protocol + ", " + std::to_string(c.serial.baud) + " baud" +
         (c.serial.latency_s > 0 ? fmt::format(", latency {:g} s", c.serial.latency_s) : std::string()) +
         (c.serial.anchor_ids.empty() ? std::string()
                                      : fmt::format(", modules {} are anchors", fmt::join(c.serial.anchor_ids, ", "))) +
         ")";
  if (c.ranging_source == "csv") s += " " + c.csv_path;
  if (c.ranging_source == "pipe")
    s += " " + c.pipe.path + (c.pipe.stamp_on_arrival ? " (rows stamped on arrival" : " (rows stamped with their Unix time") +
         (c.pipe.latency_s > 0 ? fmt::format(", latency {:g} s)", c.pipe.latency_s) : std::string(")"));
  if (c.ranging_source == "serial" || c.ranging_source == "csv" || c.ranging_source == "pipe")
    s += c.nlos.sigma_scale > 1.0
             ? fmt::format(", a range whose received power exceeds its first path's by over {:g} dB has its sigma "
                           "times {:g}",
                           c.nlos.power_gap_db, c.nlos.sigma_scale)
             : std::string(", the device's powers weight nothing");
  s += "\noutputs: " + c.output_dir + ", journal " +
       (c.journal.enabled ? journalPath(c) : std::string("off"));
  if (c.pose_output.enabled)
    s += ", pose output " + c.pose_output.topic + " on domain " + std::to_string(c.pose_output.domain_id);
  if (c.tf_output.enabled)
    s += ", transform " + c.tf_output.parent_frame + " -> " +
         (c.tf_output.child_frame.empty() ? std::string("(the odometry's frame)") : c.tf_output.child_frame) +
         " on /tf, domain " + std::to_string(c.tf_output.domain_id);
  return s + "\n";
}

}  // namespace covor::agent
