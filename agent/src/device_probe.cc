#include "covor/agent/device_probe.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <initializer_list>
#include <map>
#include <set>
#include <thread>
#include <vector>

#include <spdlog/fmt/fmt.h>

#include "covor/net/cyclone_config.h"
#include "covor/net/ros_odometry.h"
#include "covor/ranging/pipe_source.h"
#include "covor/ranging/serial_source.h"
#include "covor/vo/external_odometry.h"
#include "covor/vo/live_camera.h"

namespace covor::agent {
namespace {

double unixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}
double steadyNow() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct PeerTally {
  std::size_t n = 0;
  double min = 0, max = 0;
};

// "what n, what n" of the counts that are not 0.
std::string counts(std::initializer_list<std::pair<const char*, std::uint64_t>> items) {
  std::string s;
  for (const auto& [what, n] : items)
    if (n) s += fmt::format("{}{} {}", s.empty() ? "" : ", ", what, n);
  return s;
}

// "2 gaps, 1 step": why the odometry started new segments.
std::string relinkCauses(const vo::ExternalOdometryStats& st) {
  const auto n = [&](vo::Relink k) { return st.relinks_by[static_cast<std::size_t>(k)]; };
  return counts({{"gaps", n(vo::Relink::kGap)},
                 {"too fast", n(vo::Relink::kSpeed)},
                 {"jumps", n(vo::Relink::kStep)},
                 {"turns", n(vo::Relink::kTurn)}});
}

}  // namespace

ProbeReport probeUwb(const AgentConfig& cfg, double seconds) {
  ProbeReport r;
  const bool pipe = cfg.ranging_source == "pipe";
  if (cfg.ranging_source != "serial" && !pipe) return r;
  r.probed = true;
  const std::string name =
      pipe ? fmt::format("uwb: range pipe {}", cfg.pipe.path)
           : fmt::format("uwb: {} ({} protocol, {} baud)", cfg.serial.device, cfg.serial.protocol, cfg.serial.baud);
  if (pipe && !std::filesystem::exists(cfg.pipe.path)) {  // a probe makes nothing
    r.text = name + ": not there: a start makes it (a program can then write to it)\n";
    return r;
  }
  // A pipe's rows carry Unix time, which is what this clock reads.
  std::unique_ptr<ranging::RangeSource> src;
  if (pipe)
    src = std::make_unique<ranging::PipeSource>(cfg.pipe, unixNow, [](double t) { return t; }, nullptr);
  else
    src = std::make_unique<ranging::SerialSource>(cfg.serial, unixNow, nullptr);
  std::vector<ranging::RangeSample> out;
  const double t0 = steadyNow();
  while (steadyNow() - t0 < seconds) src->poll(std::chrono::milliseconds(100), out);
  const double took = steadyNow() - t0;
  const auto& st = src->stats();
  const auto& d = st.decode;
  if (st.reopens == 0) {
    r.text = fmt::format("{}: cannot open: {} ({} attempts in {:.1f} s)\n", name, st.error, st.open_failures, took);
    return r;
  }
  r.delivered = !out.empty();
  const bool frames = !pipe && cfg.serial.protocol == "linktrack";  // a binary protocol: frames, not lines
  const char* unit = frames ? "frames" : pipe ? "rows" : "lines";
  r.text = fmt::format("{}: opened; {} {} in {:.1f} s, {} ranges ({:.1f} a second)\n", name, d.lines, unit, took,
                       out.size(), static_cast<double>(out.size()) / took);
  if (pipe && st.decode.lines == 0)
    r.text += fmt::format("{}: no program wrote to it in {:.1f} s\n", name, took);
  else if (!st.connected && !pipe)
    r.text += fmt::format("{}: lost: {}\n", name, st.error);
  // Per peer, and whether the swarm's configuration knows it.
  std::map<std::pair<int, std::uint32_t>, PeerTally> peers;  // (0 anchor | 1 agent, id)
  for (const auto& s : out) {
    auto& p = peers[{s.peer_kind == ranging::RangeSample::PeerKind::kAgent ? 1 : 0, s.peer}];
    p.min = p.n ? std::min(p.min, s.range) : s.range;
    p.max = p.n ? std::max(p.max, s.range) : s.range;
    ++p.n;
  }
  std::set<std::uint32_t> anchors, agents;
  for (const auto& a : cfg.anchors) anchors.insert(a.id);
  for (const auto& a : cfg.agents) agents.insert(a.id);
  for (const auto& [key, p] : peers) {
    const bool agent = key.first == 1;
    std::string note;
    if (!cfg.use_scenario) {  // a scenario's swarm is built at the start; not checked here
      if (agent && key.second == cfg.agent_id)
        note = ": this robot's own id: the graph would reject them (a range to itself)";
      else if (agent && !agents.count(key.second))
        note = ": not in swarm/agents: the graph would reject them (unknown agent)";
      else if (!agent && !anchors.count(key.second))
        note = ": not in swarm/anchors: the graph would reject them (unknown anchor)";
    }
    // The DWM1001 names its anchors by their 16-bit short address in hex.
    const std::string id = !agent && !pipe && cfg.serial.protocol == "dwm1001"
                               ? fmt::format("{} (short address {:04X})", key.second, key.second)
                               : std::to_string(key.second);
    r.text += fmt::format("uwb:   {} {}: {} ranges, {:.2f}-{:.2f} m{}\n", agent ? "agent" : "anchor", id, p.n, p.min,
                          p.max, note);
  }
  // The power fields, and what the likely-NLOS rule would make of them.
  std::vector<double> gaps;
  std::size_t flagged = 0;
  for (const auto& s : out) {
    if (!std::isfinite(s.rx_power_dbm) || !std::isfinite(s.fp_power_dbm)) continue;
    gaps.push_back(s.rx_power_dbm - s.fp_power_dbm);
    if (s.likelyNlos(cfg.nlos.power_gap_db)) ++flagged;
  }
  if (!gaps.empty()) {
    std::sort(gaps.begin(), gaps.end());
    const double median = gaps[gaps.size() / 2];
    r.text += fmt::format("uwb:   received minus first-path power: {:.1f} dB median, {:.1f} to {:.1f} dB; likely NLOS "
                          "(over {:g} dB): {} of {} ranges{}\n",
                          median, gaps.front(), gaps.back(), cfg.nlos.power_gap_db, flagged, gaps.size(),
                          cfg.nlos.sigma_scale > 1.0 ? fmt::format(", their sigma times {:g}", cfg.nlos.sigma_scale)
                                                     : std::string(", not weighted (sigma_scale 1)"));
    if (2 * flagged > gaps.size() && cfg.nlos.sigma_scale > 1.0)
      r.text += fmt::format("uwb:   most ranges would be weighted as likely NLOS: if the antennas see each other, this "
                            "module reads its powers otherwise; raise ranging/nlos/power_gap_db above {:.1f} dB\n",
                            median);
  }
  const std::string rej = counts({{"garbled", d.garbled},
                                   {"bad checksum", d.bad_checksum},
                                   {"impossible range", d.impossible},
                                   {"device time going back", d.backwards},
                                   {"too long", d.too_long},
                                   {"stamped before an earlier sample", d.clock_back},
                                   {"of another agent", d.foreign},
                                   {"stamped after their arrival", d.future}});
  if (!rej.empty()) r.text += "uwb:   rejected: " + rej + "\n";
  if (frames && d.lines == 0 && d.ignored > 0)
    r.text += "uwb:   bytes, but no frame with ranges: is the module's output protocol NodeFrame2, NodeFrame3 or "
              "TagFrame0 (NAssistant), and "
              "the baud rate right?\n";
  else if (d.lines == 0 && !pipe)
    r.text += fmt::format("uwb:   no {}: is it the right port and baud rate{}?\n", unit,
                          frames ? "" : ", and does init_command start the output");
  else if (!frames && !pipe && out.empty() && d.ignored == d.lines)
    r.text += fmt::format("uwb:   none of the {} lines is of the {} protocol: is \"protocol\" right?\n", d.lines,
                          cfg.serial.protocol);
  if (pipe && st.arrival_lag.n > 0 && !cfg.pipe.stamp_on_arrival) {
    const auto& l = st.arrival_lag;
    r.text += fmt::format("uwb:   arrival minus stamp: {:.3f} s mean, {:.3f} to {:.3f} s\n", l.mean_s(), l.min_s,
                          l.max_s);
    if (l.ahead > 0)
      r.text += fmt::format("uwb:   stamped after they arrived: {} rows, up to {:.3f} s: the writer's clock or its "
                            "stamps are ahead of this host's, and its ranges would be placed that much late\n",
                            l.ahead, -l.min_s);
  }
  if (st.device_offset_s)
    r.text += fmt::format("uwb:   device clock: host time minus device time {:.3f} s; rate error {}\n",
                          *st.device_offset_s,
                          st.device_skew_ppm ? fmt::format("{:+.1f} ppm", *st.device_skew_ppm)
                                             : std::string("not fitted yet (it takes 10-15 s of lines)"));
  return r;
}

ProbeReport probeCamera(const AgentConfig& cfg, double seconds) {
  ProbeReport r;
  if (cfg.odometry_source != "camera") return r;
  r.probed = true;
  vo::LiveCamera cam(cfg.camera, cfg.calibration, vo::openCvCaptureDevice(cfg.camera), unixNow);
  std::vector<std::string> events;
  std::size_t frames = 0;
  double first = 0, last = 0;
  const double t0 = steadyNow();
  while (steadyNow() - t0 < seconds) {
    auto g = cam.grab();
    if (!g.event.empty() && (events.empty() || events.back() != g.event)) events.push_back(g.event);
    if (g.frame) {
      if (frames++ == 0) first = g.frame->t;
      last = g.frame->t;
    } else if (!cam.stats().connected) {
      std::this_thread::sleep_for(std::chrono::duration<double>(std::clamp(cam.untilRetry(), 0.001, 0.05)));
    }
  }
  const auto& st = cam.stats();
  r.delivered = frames > 0;
  for (const auto& e : events)  // "camera <device>: ..."
    r.text += "camera: " + (e.rfind("camera ", 0) == 0 ? e.substr(7) : e) + "\n";
  r.text += fmt::format("camera: {}: {} frames in {:.1f} s", cfg.camera.device, frames, steadyNow() - t0);
  if (frames > 1) r.text += fmt::format(" ({:.1f} a second)", static_cast<double>(frames - 1) / (last - first));
  r.text += fmt::format(", calibration {}x{}\n", cfg.calibration.width, cfg.calibration.height);
  const std::string rej = counts({{"not of the calibrated size", st.rejected_size},
                                   {"of an unknown pixel format", st.rejected_format},
                                   {"stamped before an earlier frame", st.rejected_time},
                                   {"failed reads", st.read_failures}});
  if (!rej.empty()) r.text += "camera:   rejected: " + rej + "\n";
  return r;
}

ProbeReport probeOdometry(const AgentConfig& cfg, double seconds) {
  ProbeReport r;
  if (cfg.odometry_source != "ros2") return r;
  r.probed = true;
  const auto& rc = cfg.ros2;
  std::unique_ptr<net::RosPoseInput> in;
  try {
    // Traced to /dev/null: the probe must not truncate the trace file of
    // the agent that ran before it.
    in = std::make_unique<net::RosPoseInput>(
        rc.domain_id, net::cycloneWithoutTrace(rc.dds_config.empty() ? ddsXml(cfg) : rc.dds_config), rc.topic,
        *net::rosPoseTypeFromName(rc.type));
  } catch (const std::exception& e) {
    r.text = fmt::format("odometry: {}: cannot read the topic: {}\n", rc.topic, e.what());
    return r;
  }
  // Stamps are judged against the host clock: swarm time with epoch 0 is
  // the time since 1970, as the agent's with its epoch.
  vo::ExternalOdometry ext(cfg.agent_id, rc.odometry);
  std::set<std::pair<std::string, std::string>> frames;
  std::vector<double> offsets;  // stamp minus arrival [s]
  std::size_t messages = 0;
  std::uint32_t publishers = 0;
  double first = 0, last = 0, path = 0;
  std::optional<fusion::Sim3d> prev;
  vo::MotionAxes axes;
  // Who sent poses, and where it runs.
  struct Sender {
    net::PublisherHost host;
    std::size_t poses = 0;
    bool other_host = false;
  };
  std::map<std::uint64_t, Sender> senders;
  const net::RequiredHost required_host = requiredPublisherHost(rc);
  const double t0 = steadyNow();
  while (steadyNow() - t0 < seconds) {
    for (const auto& m : in->take(0.1)) {
      const double now = unixNow();
      const auto host = in->hostOf(m.publisher);
      const auto p = ros2Reading(m, rc.stamp_on_arrival ? now - rc.latency_s : m.stamp_s, now, host, required_host);
      auto& sender = senders[m.publisher];
      if (host) sender.host = *host;
      ++sender.poses;
      sender.other_host = sender.other_host || p.other_host;
      if (messages++ == 0) first = now;
      last = now;
      frames.insert({m.frame_id, m.child_frame_id});
      if (std::isfinite(m.stamp_s)) offsets.push_back(m.stamp_s - now);
      const auto out = ext.process(p);
      if (out.rejected) continue;
      if (prev) {
        path += (prev->inverse() * out.S_L_C).translation().norm();
        axes.add(*prev, out.S_L_C);
      }
      prev = out.S_L_C;
    }
    publishers = std::max(publishers, in->publishers());
  }
  const double took = steadyNow() - t0;
  const auto& st = ext.stats();
  r.delivered = st.poses > 0;
  const std::string name = fmt::format("odometry: {} on {} (DDS topic {}, domain {})", rc.type, rc.topic,
                                       in->ddsTopic(), rc.domain_id);
  if (publishers == 0) {
    std::string others;
    for (const auto& t : in->publishedTypes())
      if (t != net::rosPoseTypeName(in->type())) others += (others.empty() ? "" : ", ") + t;
    if (const auto refused = in->refused(); refused.any())
      r.text = fmt::format("{}: no publisher matched in {:.1f} s: DDS refused a publisher of this type on the topic "
                           "for {}\n",
                           name, took, refused.describe());
    else if (!others.empty())
      r.text = fmt::format("{}: no publisher of this type in {:.1f} s, but one of {} on the topic: set "
                           "odometry/ros2/type to that (nav_msgs/msg/Odometry, geometry_msgs/msg/PoseStamped or "
                           "geometry_msgs/msg/PoseWithCovarianceStamped)\n",
                           name, took, others);
    else
      r.text = fmt::format("{}: no publisher in {:.1f} s. Is the VO running, on this domain (ROS_DOMAIN_ID {}), "
                           "publishing this type on this topic (ros2 topic info {})?\n",
                           name, took, rc.domain_id, rc.topic);
    return r;
  }
  r.text = fmt::format("{}: {} publisher{}; {} messages in {:.1f} s", name, publishers, publishers == 1 ? "" : "s",
                       messages, took);
  if (messages > 1 && last > first)
    r.text += fmt::format(" ({:.1f} a second)", static_cast<double>(messages - 1) / (last - first));
  r.text += "\n";
  for (const auto& [handle, sender] : senders) {
    const auto& h = sender.host;
    r.text += fmt::format("odometry:   {} poses from {}{}\n", sender.poses, h.describe(),
                          sender.other_host ? fmt::format(": rejected, publisher_host is '{}' ({}; another robot's VO? "
                                                          "a VO on another computer of this robot needs "
                                                          "odometry/ros2/publisher_host)",
                                                          rc.publisher_host, required_host.describe())
                                            : "");
  }
  if (const auto refused = in->refused(); refused.any())
    r.text += fmt::format("odometry:   and DDS refused a publisher of this type on the topic for {}\n",
                          refused.describe());
  for (const auto& [f, c] : frames)
    r.text += fmt::format("odometry:   frames '{}' -> '{}'\n", f, c);
  if (!offsets.empty()) {
    std::sort(offsets.begin(), offsets.end());
    r.text += fmt::format("odometry:   stamps {:+.3f} to {:+.3f} s from their arrival (median {:+.3f} s){}\n",
                          offsets.front(), offsets.back(), offsets[offsets.size() / 2],
                          rc.stamp_on_arrival ? "; stamped on arrival, as configured" : "");
  }
  r.text += fmt::format("odometry:   {} poses taken, {} keyframes, {:.1f} units of path{}\n", st.poses, st.keyframes,
                        path, st.relinks ? fmt::format(", {} new segments ({})", st.relinks, relinkCauses(st)) : "");
  const auto n = [&](vo::PoseReject k) { return st.rejected[static_cast<std::size_t>(k)]; };
  const std::string rej = counts({{"non-finite", n(vo::PoseReject::kNonFinite)},
                                   {"impossibly far", n(vo::PoseReject::kImpossible)},
                                   {"not a unit quaternion", n(vo::PoseReject::kBadQuaternion)},
                                   {"out of order", n(vo::PoseReject::kOutOfOrder)},
                                   {"of another frame", n(vo::PoseReject::kOtherFrame)},
                                   {"stamped off the host clock", n(vo::PoseReject::kOffClock)},
                                   {"from another host", n(vo::PoseReject::kOtherHost)},
                                   {"from a second publisher", n(vo::PoseReject::kOtherSource)}});
  if (!rej.empty()) r.text += "odometry:   rejected: " + rej + "\n";
  if (n(vo::PoseReject::kOffClock) > 0 && !rc.stamp_on_arrival)
    r.text += fmt::format("odometry:   note: the stamps are not on this host's clock (more than {:g} s off): a "
                          "simulated time (use_sim_time), or another host's unsynchronised clock. Synchronise the "
                          "clocks, or set \"stamp\": \"arrival\"\n",
                          rc.odometry.max_stamp_offset_s);
  if (axes.path() > 0) {
    const Eigen::Vector3d sh = 100.0 * axes.shares();
    r.text += fmt::format("odometry:   the camera's motion along its own axes: x {:.0f} %, y {:.0f} %, z {:.0f} % "
                          "(forward is +z)\n",
                          sh.x(), sh.y(), sh.z());
    if (axes.suspicious(rc.odometry.keyframes.min_distance))  // at least a keyframe spacing of motion
      r.text += "odometry:   note: the camera does not move forward along its z axis. If the robot drove forward, "
                "camera_in_child is not the camera's pose in the child frame (\"optical\" for a REP 103 body)\n";
  }
  if (frames.size() > 1)
    r.text += "odometry:   note: more than one pair of frames on the topic: only the first one's poses are used\n";
  return r;
}

}  // namespace covor::agent
