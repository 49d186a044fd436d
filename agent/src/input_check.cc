#include "covor/agent/input_check.h"

#include <filesystem>
#include <set>
#include <stdexcept>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <spdlog/fmt/fmt.h>

#include "covor/agent/scenario.h"
#include "covor/ranging/range_source.h"
#include "covor/vo/frame_source.h"
#include "covor/vo/kitti_folder.h"

namespace covor::agent {
namespace {

double span(const vo::Trajectory& t) { return t.empty() ? 0.0 : t.back().t - t.front().t; }

std::string idList(const std::set<unsigned>& ids) {
  std::string s;
  for (const unsigned id : ids) s += (s.empty() ? "" : ", ") + std::to_string(id);
  return s;
}

// The swarm's set-up (swarmLayout), and a scenario's numbers for this agent.
void checkLayout(const AgentConfig& cfg, InputReport& r) {
  const SwarmLayout layout = swarmLayout(cfg);
  r.setups = layout.setups;
  r.anchors = layout.anchors;
  if (!layout.scenario) return;
  const vo::Trajectory& gt = *layout.truth;
  const Scenario& sc = *layout.scenario;
  std::size_t kfs = 0, inter = 0, anchor = 0;
  for (const auto& e : sc.events) {
    if (e.kind == Event::Kind::kKeyframe) kfs += e.kf.agent == cfg.agent_id;
    if (e.kind == Event::Kind::kInterRange) inter += e.range.agent == cfg.agent_id;
    if (e.kind == Event::Kind::kAnchorRange) anchor += e.range.agent == cfg.agent_id;
  }
  r.text += fmt::format("scenario: ground truth {}: {} poses over {:.1f} s, split among {} agents\n", cfg.gt_path,
                        gt.size(), span(gt), sc.setups.size());
  std::vector<std::string> own;  // what of this agent's the scenario gives
  if (cfg.odometry_source == "simulated")
    own.push_back(fmt::format("{} keyframes ({})", kfs,
                              cfg.scenario.vo_trajectory.empty() ? "simulated VO"
                                                                 : "VO poses " + cfg.scenario.vo_trajectory));
  if (cfg.ranging_source == "simulated")
    own.push_back(fmt::format("{} ranges to peers, {} to anchors", inter, anchor));
  for (std::size_t i = 0; i < own.size(); ++i)
    r.text += (i == 0 ? fmt::format("scenario: agent {}: ", cfg.agent_id) : std::string(", ")) + own[i];
  if (!own.empty()) r.text += "\n";
}

void checkTrajectory(const AgentConfig& cfg, InputReport& r) {
  const std::shared_ptr<const vo::Trajectory> poses = odometryTrajectory(cfg);
  const vo::Trajectory& traj = *poses;
  const auto kfs = trajectoryKeyframes(traj, cfg.agent_id);
  r.text += fmt::format("odometry: trajectory {}: {} poses over {:.1f} s, {} keyframes\n", cfg.trajectory_path,
                        traj.size(), span(traj), kfs.size());
}

void checkImages(const AgentConfig& cfg, InputReport& r) {
  const vo::KittiFolder k = vo::readKittiFolder(cfg.images_kitti, cfg.images_stereo);
  const double t_span =
      k.times.empty() ? 0.1 * static_cast<double>(k.left.size() - 1) : k.times.back() - k.times.front();
  r.text += fmt::format("odometry: KITTI folder {}: {} {} over {:.1f} s ({}), fx {:.1f} px", cfg.images_kitti,
                        k.left.size(), cfg.images_stereo ? "stereo pairs" : "images", t_span,
                        k.times.empty() ? "no times.txt: 0.1 s apart" : "times.txt", k.camera.fx);
  if (cfg.images_stereo) r.text += fmt::format(", baseline {:.3f} m", k.camera.baseline);
  // The first image (and its pair): what the VO meets from the start.
  const cv::Mat first = cv::imread(k.left.front(), cv::IMREAD_UNCHANGED);
  if (first.empty()) {
    r.text += fmt::format("\nodometry:   {} does not decode: a start counts each such frame and goes on\n",
                          k.left.front());
    return;
  }
  r.text += fmt::format(", the first {}x{}\n", first.cols, first.rows);
  if (!(k.camera.cx > 0 && k.camera.cx < first.cols && k.camera.cy > 0 && k.camera.cy < first.rows))
    r.text += fmt::format(
        "odometry:   the principal point ({:.1f}, {:.1f}) is outside the {}x{} image: calib.txt is not this "
        "camera's\n",
        k.camera.cx, k.camera.cy, first.cols, first.rows);
  if (cfg.images_stereo) {
    const cv::Mat right = cv::imread(k.right.front(), cv::IMREAD_UNCHANGED);
    if (right.empty())
      r.text += fmt::format("odometry:   {} does not decode: a start counts each such pair and goes on\n",
                            k.right.front());
    else if (right.size != first.size)
      r.text += fmt::format("odometry:   {} is {}x{}, not the left image's size: the stereo VO cannot match them\n",
                            k.right.front(), right.cols, right.rows);
  }
}

void checkVideo(const AgentConfig& cfg, InputReport& r) {
  auto src = vo::openVideo(cfg.video_path, cfg.calibration);  // throws as a start would
  cv::VideoCapture cap(cfg.video_path);
  const double frames = cap.get(cv::CAP_PROP_FRAME_COUNT), fps = cap.get(cv::CAP_PROP_FPS);
  r.text += fmt::format("odometry: video {}: ", cfg.video_path);
  if (frames > 0 && fps > 0)
    r.text += fmt::format("{:.0f} frames at {:.3g} a second ({:.1f} s)", frames, fps, frames / fps);
  else
    r.text += "the file does not tell its length";
  r.text += fmt::format(", {:.0f}x{:.0f}", cap.get(cv::CAP_PROP_FRAME_WIDTH), cap.get(cv::CAP_PROP_FRAME_HEIGHT));
  if (cfg.calibration.width > 0)
    r.text += fmt::format(", calibrated for {}x{}", cfg.calibration.width, cfg.calibration.height);
  r.text += "\n";
  const auto fr = src->next();
  if (!fr)
    r.text += "odometry:   no frame decodes: a start has no odometry\n";
  else if (!fr->error.empty())
    r.text += "odometry:   " + fr->error + ": a start counts each such frame and takes none of them\n";
}

void checkRangeLog(const AgentConfig& cfg, InputReport& r) {
  std::set<unsigned> agents, anchors;  // of the swarm: the configuration's, or the scenario's
  if (r.setups)
    for (const auto& a : *r.setups) agents.insert(a.id);
  if (r.anchors)
    for (const auto& a : *r.anchors) anchors.insert(a.id);
  const ranging::CsvReplaySource src(cfg.csv_path);
  const auto& d = src.stats().decode;
  const auto& all = src.all();
  std::size_t inter = 0;
  std::set<unsigned> others, unknown_agents, unknown_peers, unknown_anchors;
  for (const auto& s : all) {
    const bool to_agent = s.peer_kind == ranging::RangeSample::PeerKind::kAgent;
    inter += to_agent;
    if (s.agent != cfg.agent_id) (agents.count(s.agent) ? others : unknown_agents).insert(s.agent);
    if (to_agent && !agents.count(s.peer)) unknown_peers.insert(s.peer);
    if (!to_agent && !anchors.count(s.peer)) unknown_anchors.insert(s.peer);
  }
  r.text += fmt::format("ranging: range log {}: {} rows, {} ranges", cfg.csv_path, d.lines, all.size());
  if (!all.empty())
    r.text += fmt::format(" over {:.1f} s ({} to peers, {} to anchors)", all.back().t - all.front().t, inter,
                          all.size() - inter);
  r.text += "\n";
  if (d.rejected() > 0) {
    std::string why;
    for (const auto& [what, n] : {std::pair<const char*, std::uint64_t>{"not a row of the log", d.garbled},
                                  {"no possible range", d.impossible},
                                  {"back in time", d.backwards}})
      if (n) why += fmt::format("{}{} {}", why.empty() ? "" : ", ", n, what);
    r.text += fmt::format("ranging:   a start rejects {} rows: {}\n", d.rejected(), why);
  }
  if (all.empty()) r.text += "ranging:   no range: the fusion has only the odometry\n";
  if (!others.empty())
    r.text += "ranging:   rows measured by agent " + idList(others) + ", not this one: sent as theirs\n";
  if (!r.setups) return;  // the scenario did not build
  auto notInSwarm = [&](const char* what, const std::set<unsigned>& ids) {
    if (!ids.empty())
      r.text += fmt::format("ranging:   {} {} not in the swarm: the fusion rejects {} ranges\n", what, idList(ids),
                            ids.size() == 1 ? "its" : "their");
  };
  notInSwarm(unknown_agents.size() == 1 ? "agent" : "agents", unknown_agents);
  notInSwarm(unknown_peers.size() == 1 ? "peer" : "peers", unknown_peers);
  notInSwarm(unknown_anchors.size() == 1 ? "anchor" : "anchors", unknown_anchors);
}

// Runs one check; an exception is an input a start cannot use.
template <typename F>
void guarded(const char* what, InputReport& r, F&& f) {
  try {
    f();
  } catch (const std::exception& e) {
    r.text += fmt::format("{}: {}: a start fails (exit 1)\n", what, e.what());
    r.start_fails = true;
  }
}

// Whether a live device is there now; --probe reads it.
void checkDevice(const char* section, const std::string& what, const std::string& path, InputReport& r) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  std::string state;
  if (!std::filesystem::exists(st))
    state = "not there now: a start opens it once it appears, and again whenever it goes away";
  else if (std::filesystem::is_character_file(st))
    state = "a device (--probe SECONDS reads it)";
  else
    state = "there, but not a device";
  r.text += fmt::format("{}: {} {}: {}\n", section, what, path, state);
}
}  // namespace

InputReport checkInputs(const AgentConfig& cfg) {
  InputReport r;
  guarded("scenario", r, [&] { checkLayout(cfg, r); });  // throws only for a scenario
  if (cfg.odometry_source == "trajectory") guarded("odometry", r, [&] { checkTrajectory(cfg, r); });
  if (cfg.odometry_source == "images") guarded("odometry", r, [&] { checkImages(cfg, r); });
  if (cfg.odometry_source == "video") guarded("odometry", r, [&] { checkVideo(cfg, r); });
  if (cfg.ranging_source == "csv") guarded("ranging", r, [&] { checkRangeLog(cfg, r); });
  if (cfg.odometry_source == "camera" && cfg.camera.device.rfind("/dev/", 0) == 0)
    checkDevice("odometry", "camera", cfg.camera.device, r);
  if (cfg.ranging_source == "serial") checkDevice("ranging", "UWB device", cfg.serial.device, r);
  if (cfg.ranging_source == "pipe") {
    std::error_code ec;
    r.text += fmt::format("ranging: range pipe {}: {}\n", cfg.pipe.path,
                          std::filesystem::exists(cfg.pipe.path, ec)
                              ? "a named pipe (--probe SECONDS reads what its writer sends)"
                              : "not there now: a start makes it, and reads whatever program writes to it");
  }
  return r;
}

}  // namespace covor::agent
