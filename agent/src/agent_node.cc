#include "covor/agent/agent_node.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <pthread.h>
#include <set>
#include <stdexcept>
#include <thread>
#include <utility>

#include "covor/agent/credential_dates.h"
#include "covor/agent/journal.h"
#include "covor/agent/linger.h"
#include "covor/agent/odometry_segment.h"
#include "covor/agent/output_files.h"
#include "covor/agent/range_report.h"
#include "covor/agent/replica.h"
#include "covor/agent/status_json.h"
#include "covor/agent/swarm_link.h"
#include "covor/agent/thread_guard.h"
#include "covor/config/json_config.h"
#include "covor/fusion/metrics.h"
#include "covor/fusion/solver.h"
#include "covor/net/dds.h"
#include "covor/net/pose_output.h"
#include "covor/net/ros_odometry.h"
#include "covor/net/tf_output.h"
#include "covor/ranging/range_source.h"
#include "covor/ranging/serial_source.h"
#include "covor/vo/external_odometry.h"
#include "covor/vo/frame_source.h"
#include "covor/vo/live_camera.h"
#include "covor/vo/mono_vo.h"
#include "covor/vo/trajectory_io.h"

namespace covor::agent {
namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

double unixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The process's resident memory and its peak so far [MB] (/proc/self/status
// VmRSS, VmHWM), for status.json: what a long mission's graph costs. Null
// where there is no /proc.
nlohmann::json processMemory() {
  std::ifstream in("/proc/self/status");
  nlohmann::json j = {{"rss_mb", nullptr}, {"peak_rss_mb", nullptr}};
  for (std::string line; std::getline(in, line);) {
    const char* key = line.rfind("VmRSS:", 0) == 0 ? "rss_mb" : line.rfind("VmHWM:", 0) == 0 ? "peak_rss_mb" : nullptr;
    if (!key) continue;
    try {
      j[key] = std::stod(line.substr(6)) / 1024.0;  // kB
    } catch (const std::exception&) {
    }
  }
  return j;
}

}  // namespace

struct AgentNode::Impl {
  AgentConfig cfg;
  std::shared_ptr<spdlog::logger> log;
  std::shared_ptr<const DdsDrops> dds_drops;  ///< set before start(); may be null
  /// The output directory's and the journal's (declared first: released last,
  /// after the journal and the outputs are closed).
  std::vector<std::unique_ptr<InstanceLock>> locks;
  double epoch = 0.0;

  std::vector<fusion::AgentSetup> setups;
  std::vector<fusion::Anchor> anchors;
  std::vector<Event> own_keyframes, own_ranges;
  std::unique_ptr<ranging::RangeSource> range_source;

  BoundedQueue<FusionItem> fusion_q{1u << 18};
  BoundedQueue<NetOutput> net_q{1u << 18};
  BoundedQueue<RepairRequest> repair_q{1024};
  std::atomic<bool> stop{false}, odo_done{false}, rng_done{false}, self_complete{false};
  /// steady_clock time (ns since its epoch) of the fusion thread's last progress; 0 before it starts.
  std::atomic<std::int64_t> fusion_beat_ns{0};
  void fusionBeat() {
    fusion_beat_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
  }
  LinkLedger link_ledger;  ///< what crossed the network (the network thread writes it)

  mutable std::mutex status_mutex;
  nlohmann::json status;  ///< last status snapshot

  std::thread odo_thread, rng_thread, net_thread, fusion_thread, cam_thread;
  std::unique_ptr<net::Participant> pp;  ///< opened by start(), before the threads
  /// The swarm's topics, opened by start() (a refusal throws there, not in a
  /// thread); then the network thread's alone.
  std::unique_ptr<SwarmLink> swarm_link;
  std::uint64_t setup_fingerprint = 0;  ///< swarmFingerprint, which the hellos carry
  SetupParts setup_parts;               ///< what it is made of
  std::unique_ptr<vo::FrameSource> frames;  ///< "images" and "video" odometry
  // "camera" odometry: the camera thread grabs, the VO takes the newest frame.
  std::unique_ptr<vo::LiveCamera> live_cam;
  BoundedQueue<vo::Frame> frame_q{2};
  mutable std::mutex cam_mutex;
  vo::LiveCameraStats cam_stats;  ///< guarded by cam_mutex (a copy of the camera thread's)
  mutable std::mutex uwb_mutex;
  ranging::SourceStats uwb_stats;  ///< guarded by uwb_mutex (a copy of the ranging thread's)
  std::atomic<std::uint64_t> likely_nlos{0};  ///< own ranges weighted down by their powers (ranging/nlos)
  std::atomic<int> vo_losses{0};
  bool builtInVo() const { return frames || live_cam; }
  // "ros2" odometry: another VO's poses on a ROS 2 topic (docs/external_odometry.md).
  std::unique_ptr<net::RosPoseInput> ros_odo;  ///< opened by start(); then the odometry thread's
  mutable std::mutex odo_mutex;
  RosOdometryStats odo_stats;  ///< guarded by odo_mutex (a copy of the odometry thread's)
  /// The odometry frame's transform into G on /tf: opened by start(), then
  /// the odometry thread's, which publishes it.
  std::unique_ptr<net::TfOutput> tf_out;
  std::atomic<std::uint64_t> tf_published{0}, tf_failures{0};
  /// The live pose is published by the odometry thread at every frame or pose.
  bool livePose() const { return builtInVo() || ros_odo != nullptr; }
  /// This agent's S_G_L.
  fusion::Sim3d ownS_G_L() const {
    for (const auto& s : setups)
      if (s.id == cfg.agent_id) return s.S_G_L;
    return fusion::Sim3d();
  }
  /// The fusion's estimate of the own latest keyframe (id, S_G_Ck), once it has one.
  std::optional<std::pair<fusion::KeyframeId, fusion::Sim3d>> fusedOwn() {
    std::lock_guard<std::mutex> lk(fused_mutex);
    return fused_own;
  }
  /// The odometry thread's live pose at swarm time t: kept for the status,
  /// and published with the latest fused keyframe's covariance once there is one.
  void liveOwnPose(double t, const fusion::Sim3d& S_G_C, bool fused) {
    std::optional<fusion::Mat7> cov;
    {
      std::lock_guard<std::mutex> lk(fused_mutex);
      live_S_G_C = S_G_C;
      cov = own_cov;
    }
    if (pose_out && cov && fused) pose_q.pushLatest({epoch + t, S_G_C, fusion::poseCovariance(S_G_C, *cov)});
  }
  // Fused pose of the agent's own latest keyframe, for the VO's map update.
  std::mutex fused_mutex;
  std::optional<std::pair<fusion::KeyframeId, fusion::Sim3d>> fused_own;  ///< (id, S_G_Ck)
  std::optional<fusion::Sim3d> live_S_G_C;  ///< VO live pose in G after the correction
  std::optional<fusion::Mat7> own_cov;      ///< latest covariance of the own latest keyframe (pose output)
  // The pose output (docs/pose_output.md): the fusion thread (or, with the
  // built-in VO, the odometry thread at every frame) queues, the pose thread publishes.
  std::unique_ptr<net::PoseOutput> pose_out;  ///< opened by start(), before the threads
  BoundedQueue<net::PoseSample> pose_q{16};
  std::atomic<std::uint64_t> pose_published{0}, pose_failures{0};
  std::atomic<bool> fusion_done{false};  ///< the fusion thread queued its last pose
  std::atomic<bool> mission_over{false};  ///< it ended with the mission, not by a stop
  std::atomic<bool> stop_requested{false};  ///< requestStop (a signal, a failed thread, the destructor)
  std::thread pose_thread;
  void poseLoop();
  std::atomic<bool>* finished = nullptr;
  // The measurement journal: opened by start(); restored entries are applied
  // by the fusion thread before anything new (and own ones published again).
  std::unique_ptr<JournalWriter> journal;  ///< fusion thread after start()
  JournalLoad journal_load;
  std::size_t journal_restored = 0;  ///< measurements the journal held at the start
  std::size_t journal_restored_statuses = 0;  ///< and done peers' statuses
  std::string final_solve;  ///< how the last estimate was solved (status.json "final_solve")
  /// A secure swarm's credential that ends first, and when [s since the
  /// epoch] (credential_dates.h): read at the start, for status.json
  /// "security" (written before the threads run, only read after).
  std::optional<std::pair<std::string, std::int64_t>> credentials_end;
  /// The end of the mission (status.json "mission_end"; fusion thread).
  struct MissionEnd {
    bool own_sources_ended = false;
    double waited_s = 0, idle_s = 0;  ///< since they ended; since the swarm last progressed (agent/linger.h)
    std::string left;  ///< "complete", "linger_s", "linger_max_s" or "stopped"; empty while running
    std::vector<std::string> waiting_for;  ///< Replica::waitingFor when a linger ended it
  } mission_end;
  OutputHealth output_health;         ///< fusion thread
  std::string thread_failure;         ///< the first thread that ended by an exception (status_mutex)
  std::atomic<bool> final_outputs_written{false};
  /// How a restart solved what the journal held (status.json journal.restore_*).
  Replica::Restored restored;
  std::optional<fusion::KeyframeMeasurement> resume_kf;  ///< own last journalled keyframe
  double resume_spacing = 1.0;                            ///< [L units] before it
  std::map<fusion::KeyframeId, fusion::Sim3d> restored_own_poses;  ///< S_L_Ck (for the VO's corrections)

  double swarmNow() const { return (unixNow() - epoch) * cfg.rate; }

  // Sleeps until swarm time t (or a stop); false when stopped.
  bool waitUntil(double t) {
    while (!stop.load()) {
      const double dt = (t - swarmNow()) / cfg.rate;
      if (dt <= 0) return true;
      std::this_thread::sleep_for(std::chrono::duration<double>(std::min(dt, 0.05)));
    }
    return false;
  }

  void setUp();
  void openJournal();
  void openDds();
  void odometryLoop();
  void externalOdometryLoop();
  void cameraLoop();
  void rangingLoop();
  void netLoop();
  void fusionLoop();
  /// status.json, and the trajectories when `trajectories` (always when final).
  void writeOutputs(Replica& rep, bool final, bool trajectories = true);
  /// How often the trajectories are rewritten: output_period_s, and beyond
  /// whole_graph_max_keyframes keyframes in proportion to the graph, so that
  /// the bytes written per second do not grow with the mission.
  double trajectoryPeriod(const fusion::SwarmGraph& g) const;
  void pushRange(const ranging::RangeSample& s);
  /// <output_dir>/config.json: the settings in effect, with the epoch, rate
  /// and output directory this run takes (docs/configuration.md).
  void writeEffectiveConfig() const;
};

void AgentNode::Impl::writeEffectiveConfig() const {
  if (!cfg.effective) return;  // a configuration built in code
  nlohmann::json j = *cfg.effective;
  j["epoch_unix"] = epoch;  // as given, or the start's, or the journal's mission's
  j["rate"] = cfg.rate;
  j["output_dir"] = cfg.output_dir;
  const std::string path = (std::filesystem::path(cfg.output_dir) / "config.json").string();
  if (const auto err = replaceFileWith(path, j.dump(2) + "\n"))
    log->warn("cannot write {}: {}; the run goes on without it", path, *err);
}

void AgentNode::Impl::setUp() {
  epoch = cfg.epoch_unix > 0 ? cfg.epoch_unix : unixNow();
  SwarmLayout layout = swarmLayout(cfg);
  setups = std::move(layout.setups);
  anchors = std::move(layout.anchors);
  if (layout.scenario) {
    for (const auto& e : layout.scenario->events) {
      if (e.kind == Event::Kind::kKeyframe && e.kf.agent == cfg.agent_id) own_keyframes.push_back(e);
      if (e.kind != Event::Kind::kKeyframe && e.range.agent == cfg.agent_id) own_ranges.push_back(e);
    }
    log->info("scenario: {} agents, seed {}, {} own keyframes, {} own ranges", setups.size(), cfg.scenario.seed,
              own_keyframes.size(), own_ranges.size());
  }
  if (cfg.odometry_source == "trajectory")  // a VO trajectory of this agent, keyframes by the policy
    own_keyframes = trajectoryKeyframes(*odometryTrajectory(cfg), cfg.agent_id);
  if (cfg.odometry_source == "images") frames = vo::openKitti(cfg.images_kitti, cfg.images_stereo);
  if (cfg.odometry_source == "video") frames = vo::openVideo(cfg.video_path, cfg.calibration);
  if (cfg.odometry_source == "camera")  // opened by the camera thread, and re-opened when it goes away
    live_cam = std::make_unique<vo::LiveCamera>(cfg.camera, cfg.calibration, vo::openCvCaptureDevice(cfg.camera),
                                                [this] { return swarmNow(); });
  if (cfg.ranging_source == "simulated") {
    std::vector<ranging::RangeSample> sim;
    for (const auto& e : own_ranges) sim.push_back(e.range);
    range_source = std::make_unique<ranging::ReplaySource>(std::move(sim));
  } else if (cfg.ranging_source == "csv") {
    range_source = std::make_unique<ranging::CsvReplaySource>(cfg.csv_path);
  } else if (cfg.ranging_source == "serial") {
    range_source = std::make_unique<ranging::SerialSource>(
        cfg.serial, [this] { return swarmNow(); }, log);
  } else if (cfg.ranging_source == "pipe") {  // another program's rows, stamped with Unix time
    range_source = std::make_unique<ranging::PipeSource>(
        cfg.pipe, [this] { return swarmNow(); }, [this](double unix_t) { return (unix_t - epoch) * cfg.rate; }, log);
  }
}

void AgentNode::Impl::cameraLoop() {
  // Grabs as fast as the camera delivers; a VO slower than the camera takes
  // the newest frame (the others are counted as dropped).
  while (!stop.load()) {
    auto g = live_cam->grab();
    if (!g.event.empty()) {
      if (g.frame || live_cam->stats().connected)
        log->info("{}", g.event);
      else
        log->warn("{}", g.event);
    }
    {
      std::lock_guard<std::mutex> lk(cam_mutex);
      cam_stats = live_cam->stats();
    }
    if (g.frame) {
      frame_q.pushLatest(std::move(*g.frame));
    } else if (!live_cam->stats().connected) {
      std::this_thread::sleep_for(std::chrono::duration<double>(std::clamp(live_cam->untilRetry(), 0.001, 0.05)));
    }
  }
}

namespace {
// The odometry's current segment (agent/odometry_segment.h).
std::string segmentPath(const AgentConfig& c) {
  return (std::filesystem::path(c.output_dir) / "odometry_segment.json").string();
}
}  // namespace

void AgentNode::Impl::externalOdometryLoop() {
  vo::ExternalOdometry ext(cfg.agent_id, cfg.ros2.odometry);
  std::map<fusion::KeyframeId, fusion::Sim3d> own_poses = std::move(restored_own_poses);  // S_L_Ck as published
  if (resume_kf) {
    std::string why;
    auto state = readSegment(segmentPath(cfg), epoch, why);
    ext.resumeAfter(*resume_kf, resume_spacing, state);
    log->info("odometry resumes after keyframe {} (t = {:.2f} s){}", resume_kf->id, resume_kf->t,
              state ? fmt::format(", its segment of '{}' -> '{}' kept", state->frame_id, state->child_frame_id)
                    : "; its segment " + why + ": the first pose re-links");
  }
  std::uint64_t segments_written = 0;
  bool warned_segment_write = false;
  bool said_resume = false;
  const fusion::Sim3d S_G_L = ownS_G_L();
  std::uint64_t messages = 0;
  std::optional<double> last_pose_t;
  std::uint32_t publishers = 0;
  const double started = swarmNow();
  bool warned_no_publisher = false, warned_silent = false;
  std::uint32_t refused_publishers = 0;  // matches DDS refused, as last logged
  // Rejections are logged at the first of each reason, then at most every 10 s with a count.
  std::array<std::uint64_t, static_cast<int>(vo::PoseReject::kCount)> logged{};
  double next_reject_log = -1e300, next_tf_t = -1e300;
  // camera_in_child checked by the motion: once, after 10 keyframe distances.
  vo::MotionAxes axes;
  std::optional<fusion::Sim3d> prev_S_L_C;
  bool axes_checked = false;
  // Where each publisher runs, said once for each (another robot's VO on a
  // shared domain is rejected: publisher_host).
  const net::RequiredHost required_host = requiredPublisherHost(cfg.ros2);
  std::set<std::uint64_t> told_publishers;
  while (!stop.load()) {
    const auto poses = ros_odo->take(0.1);
    const double now = swarmNow();
    for (const auto& m : poses) {
      ++messages;
      const auto host = ros_odo->hostOf(m.publisher);
      const auto r = ros2Reading(m, cfg.ros2.stamp_on_arrival ? now - cfg.ros2.latency_s : (m.stamp_s - epoch) * cfg.rate,
                                 now, host, required_host);
      if (host && told_publishers.insert(m.publisher).second) {
        const std::string where = host->known() ? "a publisher on " + host->describe() : host->describe();
        if (r.other_host)
          log->warn("odometry: {} on {}: its poses are rejected, publisher_host is '{}' ({}). Another robot's VO on "
                    "this domain? Give each robot its own topic or domain; a VO on another computer of this robot (or "
                    "in a container with a host name of its own) needs odometry/ros2/publisher_host set to that "
                    "host (or \"any\")",
                    where, cfg.ros2.topic, cfg.ros2.publisher_host, required_host.describe());
        else
          log->info("odometry: {} on {}{}", where, cfg.ros2.topic,
                    host->known() && !required_host.any() && !net::runsOn(*host, required_host)
                        ? fmt::format(": taken, since it cannot be compared with {}", required_host.describe())
                        : std::string());
      }
      const auto out = ext.process(r);
      if (out.rejected) {
        const int k = static_cast<int>(*out.rejected);
        const auto& rejected = ext.stats().rejected;
        if (logged[static_cast<std::size_t>(k)] == 0 || now >= next_reject_log) {
          log->warn("odometry: pose rejected ({}): stamp {:.3f} s{}, frames '{}' -> '{}'; {} rejected so far",
                    vo::toString(*out.rejected), r.t,
                    std::isfinite(r.t) ? fmt::format(" ({:+.3f} s from its arrival)", r.t - now) : std::string(),
                    r.frame_id, r.child_frame_id, ext.stats().rejectedTotal());
          next_reject_log = now + 10.0;
          logged = rejected;
        }
        continue;
      }
      last_pose_t = now;
      if (ext.stats().segments != segments_written) {
        segments_written = ext.stats().segments;
        if (const auto st = ext.segmentState()) {
          const auto err = replaceFileWith(segmentPath(cfg), segmentJson(*st, epoch));
          if (err && !warned_segment_write) log->warn("odometry: cannot keep its segment: {}", *err);
          warned_segment_write = warned_segment_write || err.has_value();
        }
      }
      if (!said_resume && ext.stats().resume_continued) {
        said_resume = true;
        if (*ext.stats().resume_continued)
          log->info("odometry: the VO went on in its frame: continued after keyframe {}", resume_kf->id);
        else
          log->info("odometry: the VO's frame did not continue (or none was kept): re-linked to keyframe {}",
                    resume_kf->id);
      }
      if (!axes_checked) {
        if (prev_S_L_C && !out.relink) axes.add(*prev_S_L_C, out.S_L_C);
        prev_S_L_C = out.S_L_C;
        const double min_path = 10.0 * cfg.ros2.odometry.keyframes.min_distance;
        if (axes.path() >= min_path) {
          axes_checked = true;
          const Eigen::Vector3d sh = 100.0 * axes.shares();
          if (axes.suspicious(min_path))
            log->warn("odometry: the camera moved {:.1f} units along its own axes x {:.0f} %, y {:.0f} %, z {:.0f} %, "
                      "not forward along z: if the robot drove forward, odometry/ros2/camera_in_child is not the "
                      "camera's pose in the child frame (\"optical\" for a REP 103 body)",
                      axes.path(), sh.x(), sh.y(), sh.z());
        }
      }
      if (warned_silent) {
        log->info("odometry: poses again on {}", cfg.ros2.topic);
        warned_silent = false;
      }
      if (out.relink)
        log->warn("odometry: {} on {}; a new segment, re-linked to keyframe {}", out.relink_reason, cfg.ros2.topic,
                  out.keyframe ? out.keyframe->id - 1 : 0);
      if (out.keyframe) {
        own_poses[out.keyframe->id] = out.keyframe->S_L_Ck;
        fusion_q.push({*out.keyframe, true, cfg.agent_id});
        net_q.push(*out.keyframe);
      }
      // The live pose, continued from the fused estimate of the last keyframe
      // that the fusion has solved (the local map update).
      const auto fused = fusedOwn();
      // L into G as the fusion puts the keyframe it solved last (S_G_L before it has).
      const bool corrected = fused && own_poses.count(fused->first);
      const fusion::Sim3d S_G_Lf = corrected ? fused->second * own_poses.at(fused->first).inverse() : S_G_L;
      liveOwnPose(r.t, S_G_Lf * out.S_L_C, fused.has_value());
      // map -> odom: the odometry frame in G, by the same correction.
      const auto S_L_O = ext.segmentFrame();
      if (tf_out && corrected && S_L_O && r.t >= next_tf_t) {
        next_tf_t = r.t + cfg.tf_output.period_s;
        net::TfSample tf;
        tf.stamp_s = epoch + r.t;
        tf.parent = cfg.tf_output.parent_frame;
        tf.child = cfg.tf_output.child_frame.empty() ? m.frame_id : cfg.tf_output.child_frame;
        tf.S_parent_child = S_G_Lf * *S_L_O;
        if (tf_out->publish(tf))
          ++tf_published;
        else
          ++tf_failures;
      }
    }
    const std::uint32_t pubs = ros_odo->publishers();
    if (pubs != publishers)
      log->info("odometry: {} publisher{} of {} on {}", pubs, pubs == 1 ? "" : "s", cfg.ros2.type, cfg.ros2.topic);
    publishers = pubs;
    // A VO that never appeared (one that left is said above, and by STATUS=).
    if (pubs > 0) warned_no_publisher = true;
    // A publisher of this type that DDS refused (a QoS this reader cannot
    // take) never delivers: said when it first happens, whenever that is.
    if (const auto refused = ros_odo->refused(); refused.times > refused_publishers) {
      if (refused_publishers == 0)
        log->warn("odometry: DDS refused a publisher of {} on {} (DDS topic {}, domain {}) for {}", cfg.ros2.type,
                  cfg.ros2.topic, ros_odo->ddsTopic(), cfg.ros2.domain_id, refused.describe());
      refused_publishers = refused.times;
      warned_no_publisher = true;
    }
    if (pubs == 0 && !warned_no_publisher && now - started > 5.0) {
      std::string others;
      for (const auto& t : ros_odo->publishedTypes())
        if (t != net::rosPoseTypeName(ros_odo->type())) others += (others.empty() ? "" : ", ") + t;
      log->warn("odometry: no publisher of {} on {} (DDS topic {}, domain {}) after 5 s{}", cfg.ros2.type,
                cfg.ros2.topic, ros_odo->ddsTopic(), cfg.ros2.domain_id,
                others.empty() ? std::string()
                               : "; it has a publisher of " + others + ": set odometry/ros2/type to that");
      warned_no_publisher = true;
    }
    const double silent_after = std::max(2.0, cfg.ros2.odometry.max_gap_s);
    if (last_pose_t && !warned_silent && now - *last_pose_t > silent_after) {
      log->warn("odometry: no pose on {} for {:.1f} s", cfg.ros2.topic, now - *last_pose_t);
      warned_silent = true;
    }
    std::lock_guard<std::mutex> lk(odo_mutex);
    odo_stats.ext = ext.stats();
    odo_stats.messages = messages;
    odo_stats.publishers = publishers;
    odo_stats.refused_publishers = refused_publishers;
    odo_stats.lost = ros_odo->lost();
    odo_stats.last_pose_t = last_pose_t;
  }
  odo_done = true;
}

void AgentNode::Impl::odometryLoop() {
  if (ros_odo) {
    externalOdometryLoop();
    return;
  }
  if (builtInVo()) {
    // The built-in VO: on an image folder or a video, paced by the frame
    // times; on a live camera, on frames stamped by the mission clock.
    vo::MonoVoConfig vc;
    vc.stereo = cfg.images_stereo;
    vo::MonoVo vo_(cfg.agent_id, live_cam ? live_cam->camera() : frames->camera(), vc);
    auto nextFrame = [&]() -> std::optional<vo::Frame> {
      if (!live_cam) return frames->next();
      while (!stop.load())
        if (auto f = frame_q.pop(100ms)) return f;
      return std::nullopt;
    };
    std::map<fusion::KeyframeId, fusion::Sim3d> own_poses = std::move(restored_own_poses);  // S_L_Ck as published
    // A restart: the VO goes on after the journal's last own keyframe, from
    // the first frame after it.
    if (resume_kf) {
      vo_.resumeAfter(*resume_kf, resume_spacing);
      log->info("VO resumes after keyframe {} (t = {:.2f} s)", resume_kf->id, resume_kf->t);
    }
    const fusion::Sim3d S_G_L = ownS_G_L();
    std::optional<double> t0;
    while (!stop.load()) {
      auto f = nextFrame();
      if (!f) break;
      if (!live_cam) {  // a recording's own times, from 0
        if (!t0) t0 = f->t;
        f->t -= *t0;
      }
      if (resume_kf && f->t <= resume_kf->t) continue;
      if (!waitUntil(f->t)) break;
      if (!f->error.empty()) log->warn("frame {}: {}", f->index, f->error);
      const auto out = vo_.process(*f);
      if (out.lost) {
        log->warn("frame {}: tracking lost, re-initialising", f->index);
        ++vo_losses;
      }
      for (const auto& k : out.keyframes) {
        own_poses[k.id] = k.S_L_Ck;
        fusion_q.push({k, true, cfg.agent_id});
        net_q.push(k);
      }
      // Local map update from the fusion: correct the VO's frame so that its
      // live pose continues from the fused keyframe pose.
      const auto fused = fusedOwn();
      if (fused && own_poses.count(fused->first)) {
        const fusion::Sim3d S_L_Ck_fused = S_G_L.inverse() * fused->second;
        vo_.applyCorrection(S_L_Ck_fused * own_poses.at(fused->first).inverse());
      }
      // The live pose at every frame, with the covariance of the latest fused keyframe.
      liveOwnPose(f->t, S_G_L * out.S_F_C, fused.has_value());
    }
    odo_done = true;
    return;
  }
  for (const auto& e : own_keyframes) {
    if (!waitUntil(e.t)) break;
    fusion_q.push({e.kf, true, cfg.agent_id});
    net_q.push(e.kf);
  }
  odo_done = true;
}

void AgentNode::Impl::pushRange(const ranging::RangeSample& s0) {
  bool nlos = false;
  const ranging::RangeSample s = cfg.nlos.apply(s0, &nlos);  // the device's quality fields
  if (nlos) ++likely_nlos;
  if (s.peer_kind == ranging::RangeSample::PeerKind::kAgent) {
    const fusion::InterRangeMeasurement m{s.agent, s.peer, s.t, s.range, s.sigma};
    fusion_q.push({m, true, cfg.agent_id});
    net_q.push(m);
  } else {
    const fusion::AnchorRangeMeasurement m{s.agent, s.peer, s.t, s.range, s.sigma};
    fusion_q.push({m, true, cfg.agent_id});
    net_q.push(m);
  }
}

void AgentNode::Impl::rangingLoop() {
  auto publishStats = [this] {
    std::lock_guard<std::mutex> lk(uwb_mutex);
    uwb_stats = range_source->stats();
  };
  if (range_source) publishStats();
  if (auto* replay = dynamic_cast<ranging::ReplaySource*>(range_source.get())) {
    // Simulated or logged ranges, released on the swarm clock.
    std::vector<ranging::RangeSample> out;
    while (!stop.load() && !replay->finished()) {
      out.clear();
      replay->pollUntil(swarmNow(), out);
      for (const auto& s : out) pushRange(s);
      std::this_thread::sleep_for(20ms);
    }
  } else if (range_source) {
    std::vector<ranging::RangeSample> out;
    while (!stop.load()) {  // a live device never ends
      out.clear();
      range_source->poll(100ms, out);
      for (const auto& s : out) pushRange(s);
      publishStats();
    }
  }
  rng_done = true;
}

void AgentNode::Impl::openJournal() {
  if (!cfg.journal.enabled) return;
  // What determines the measurements: a journal of another set-up is refused.
  const std::string path = journalPath(cfg);
  const std::uint64_t fp = journalFingerprint(cfg.agent_id, setups, anchors, journalDataTag(cfg));
  const auto header = readJournalHeader(path);
  const MissionPlan plan = planMission(header, cfg.epoch_unix, epoch);
  if (plan.set_aside && header->agent == cfg.agent_id && header->fingerprint == fp) {
    const std::string aside = setAsideName(path, header->epoch);
    std::error_code ec;
    std::filesystem::rename(path, aside, ec);
    if (ec) throw JournalError("journal: cannot set " + path + " aside: " + ec.message());
    log->info("journal: a new mission (epoch {:.3f}); the previous one's journal kept as {}", plan.epoch, aside);
    for (const auto& r : pruneSetAsideJournals(path, static_cast<std::size_t>(cfg.journal.keep_missions), aside)) {
      if (r.error.empty())
        log->info("journal: removed {}, the journal of the mission of epoch {:.3f} (journal/keep_missions {})",
                  r.file, r.epoch, cfg.journal.keep_missions);
      else  // an old file in the way is no reason to give up this mission
        log->warn("journal: cannot remove {}, the journal of the mission of epoch {:.3f} (journal/keep_missions "
                  "{}): {}; it stays",
                  r.file, r.epoch, cfg.journal.keep_missions, r.error);
    }
  }
  const bool adopted = !(plan.epoch == epoch);
  epoch = plan.epoch;
  JournalLimits limits;
  limits.retry_period_s = cfg.journal.retry_period_s;
  limits.max_pending_bytes = static_cast<std::size_t>(cfg.journal.max_pending_mb * 1048576.0);
  journal = std::make_unique<JournalWriter>(path, cfg.agent_id, fp, epoch, &journal_load, limits);
  if (adopted) log->info("journal: continuing the mission of epoch {:.3f} (no epoch given)", epoch);
  const auto& L = journal_load;
  journal_restored = L.entries.size();
  journal_restored_statuses = L.statuses.size();
  if (L.created) {
    log->info("journal: new, {}", path);
    if (!journal->error().empty())
      log->error("journal: {}; its header and records are held in memory until the disk takes them, trying again "
                 "every {} s; the fusion goes on",
                 journal->error(), cfg.journal.retry_period_s);
  } else {
    log->info("journal: {} measurements restored from {}{}{}", L.entries.size(), path,
              L.statuses.empty() ? std::string()
                                 : fmt::format(", with {} status{}", L.statuses.size(), L.statuses.size() == 1 ? "" : "es"),
              L.version < kJournalVersion ? fmt::format(" (format {}, which keeps no status)", L.version) : "");
  }
  if (L.torn_bytes) log->warn("journal: a cut-off last record ({} bytes) dropped", L.torn_bytes);
  if (L.damaged_bytes)
    log->error("journal: {}; {} bytes after it dropped, the file kept as {}", L.damage, L.damaged_bytes,
               L.damaged_copy);
  for (const auto& f : L.damaged_removed)
    log->warn("journal: removed {}, an older damaged journal's copy (the {} newest are kept)", f, kKeptDamagedCopies);
  // Our own measurements go out again, first (before any source runs), since
  // peers may have missed them; the network thread sends each key once.
  for (const auto& e : L.entries)
    if (e.from == cfg.agent_id) net_q.push(e.value);
  for (const auto& e : L.entries)
    if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&e.value))
      if (kf->agent == cfg.agent_id) {
        restored_own_poses[kf->id] = kf->S_L_Ck;
        if (!resume_kf || kf->id > resume_kf->id) resume_kf = *kf;
      }
  if (resume_kf && resume_kf->id > 0) {
    auto it = restored_own_poses.find(resume_kf->id - 1);
    if (it != restored_own_poses.end())
      resume_spacing = (it->second.inverse() * resume_kf->S_L_Ck).translation().norm();
  }
}

void AgentNode::Impl::openDds() {
  // A systemd credential that is not there: a start outside its service.
  if (auto e = missingCredential(cfg)) throw std::move(*e);
  // Cyclone merges a comma-separated list of configurations, later ones
  // winning: a narrow radio's timing, then the user's fragment.
  const std::string xml = ddsXml(cfg);
  if (cfg.sparse_dds_timing) {
    log->info("DDS's sparse timing{}: heartbeats every 4 s, NACKs after 1 s, repeated acknowledgements held 2 s",
              cfg.radio_kbit_s > 0 ? fmt::format(" for a narrow radio ({} kbit/s)", cfg.radio_kbit_s) : "");
  }
  if (!cfg.dds_config_extra.empty()) log->info("DDS configuration extended by dds_config_extra");
  if (cfg.dds_network)
    log->info("DDS on {} ({}, announced every {:g} s)", cfg.dds_network->interface,
              cfg.dds_network->multicast
                  ? std::string("multicast")
                  : fmt::format("{} peer addresses, participant indices 0-{}", cfg.dds_network->peers.size(),
                                cfg.dds_network->max_participants),
              announcePeriod(cfg));
  else if (cfg.dds_config.empty() && !cfg.use_scenario)
    log->warn("DDS on the loopback interface only (no dds_network or dds_config): robots on other hosts will "
              "not be found");
  // With unicast discovery each DDS program on this host with this
  // configuration holds one participant index on each domain (Cyclone logs
  // "Failed to find a free participant index" when none is left): a failure
  // to open says what to do. `own_xml`: opened with this configuration.
  const bool unicast = cfg.dds_network && !cfg.dds_network->multicast;
  const auto open = [&](auto make, std::uint32_t domain, bool own_xml) {
    try {
      return make();
    } catch (const net::DdsError& e) {
      if (!unicast || !own_xml) throw;
      throw std::runtime_error(fmt::format("{} (if the participant indices 0-{} are all taken on this host, raise "
                                           "dds_network.max_participants on every robot, or stop another DDS "
                                           "program on domain {})",
                                           e.what(), cfg.dds_network->max_participants, domain));
    }
  };
  pp = open([&] { return std::make_unique<net::Participant>(cfg.domain_id, xml, cfg.dds_security); }, cfg.domain_id,
            true);
  if (cfg.dds_security.enabled()) {
    log->info("DDS Security: authenticated, access-controlled, encrypted");
    // Once a credential ends, this robot's handshakes and starts fail: say
    // when, and warn within kCredentialWarnDays.
    const auto validities = credentialValidities(cfg.dds_security);
    if (const auto* first = firstToEnd(validities)) {
      const std::int64_t end = *first->second.not_after;
      credentials_end = std::make_pair(first->first, end);
      const double days = (static_cast<double>(end) - unixNow()) / 86400.0;
      if (days < kCredentialWarnDays)
        log->warn("DDS Security: {} ends on {}, in {:.1f} days: renew it before then; once it ends, this robot's "
                  "handshakes and starts fail",
                  first->first, utcDate(end), days);
      else
        log->info("DDS Security: the credentials are valid until {} ({}, in {:.0f} days)", utcDate(end), first->first,
                  std::floor(days));
    }
  }
  // What the hellos compare; its parts are logged so that two robots whose
  // fingerprints differ can be compared by their logs.
  setup_parts = setupParts(setups, anchors, cfg.rate, fusionSettings(cfg));
  setup_fingerprint = swarmFingerprint(setup_parts);
  log->info("swarm set-up fingerprint {:016x}: {} agents {:016x}, {} anchors {:016x}, rate {:g}, fusion settings "
            "{:016x}",
            setup_fingerprint, setups.size(), setup_parts.agents, anchors.size(), setup_parts.anchors, cfg.rate,
            setup_parts.fusion);
  swarm_link = std::make_unique<SwarmLink>(*pp, cfg, setups, link_ledger, [this] { return swarmNow(); }, log,
                                           setup_fingerprint);
  if (cfg.pose_output.enabled) {
    pose_out = open(
        [&] {
          return std::make_unique<net::PoseOutput>(cfg.pose_output.domain_id,
                                                   cfg.pose_output.dds_config.empty() ? xml : cfg.pose_output.dds_config,
                                                   cfg.pose_output.topic, cfg.pose_output.frame_id);
        },
        cfg.pose_output.domain_id, cfg.pose_output.dds_config.empty());
    log->info("pose output: {} (DDS topic {}, domain {}, frame '{}')", cfg.pose_output.topic, pose_out->ddsTopic(),
              cfg.pose_output.domain_id, cfg.pose_output.frame_id);
  }
  if (cfg.tf_output.enabled) {
    tf_out = open(
        [&] {
          return std::make_unique<net::TfOutput>(cfg.tf_output.domain_id,
                                                 cfg.tf_output.dds_config.empty() ? xml : cfg.tf_output.dds_config);
        },
        cfg.tf_output.domain_id, cfg.tf_output.dds_config.empty());
    log->info("transform output: {} -> {} on /tf (DDS topic rt/tf, domain {})", cfg.tf_output.parent_frame,
              cfg.tf_output.child_frame.empty() ? std::string("the odometry's frame") : cfg.tf_output.child_frame,
              cfg.tf_output.domain_id);
  }
  if (cfg.odometry_source == "ros2") {
    ros_odo = open(
        [&] {
          return std::make_unique<net::RosPoseInput>(cfg.ros2.domain_id,
                                                     cfg.ros2.dds_config.empty() ? xml : cfg.ros2.dds_config,
                                                     cfg.ros2.topic, *net::rosPoseTypeFromName(cfg.ros2.type));
        },
        cfg.ros2.domain_id, cfg.ros2.dds_config.empty());
    log->info("odometry: {} on {} (DDS topic {}, domain {}), stamped {}", cfg.ros2.type, cfg.ros2.topic,
              ros_odo->ddsTopic(), cfg.ros2.domain_id,
              cfg.ros2.stamp_on_arrival ? fmt::format("on arrival less {:g} s", cfg.ros2.latency_s)
                                        : std::string("by the header"));
  }
}

void AgentNode::Impl::poseLoop() {
  // Until the fusion thread is done and the queue drained: the final pose still goes out.
  for (;;) {
    auto p = pose_q.pop(100ms);
    if (!p) {
      if (fusion_done.load() && pose_q.size() == 0) return;
      continue;
    }
    if (pose_out->publish(*p))
      ++pose_published;
    else
      ++pose_failures;
  }
}

void AgentNode::Impl::netLoop() {
  SwarmLink& link = *swarm_link;
  const auto announcement = [this] {
    return Announcement{odo_done.load() && rng_done.load() && net_q.size() == 0, self_complete.load()};
  };
  const auto toFusion = [this](FusionItem item) { fusion_q.push(std::move(item)); };
  while (!stop.load()) {
    while (auto o = net_q.pop(0ms)) link.publish(*o);
    while (auto rq = repair_q.pop(0ms)) link.requestRepair(*rq);
    link.flushIfDue(announcement());
    link.receive(0.1, toFusion);
  }
  link.leave(announcement(), mission_over.load() && !stop_requested.load() ? SwarmLink::kLeaveAckWaitEndS
                                                                           : SwarmLink::kLeaveAckWaitStopS);
}

double AgentNode::Impl::trajectoryPeriod(const fusion::SwarmGraph& g) const {
  const int cap = cfg.solver.whole_graph_max_keyframes;
  if (cap <= 0) return cfg.output_period_s;
  return cfg.output_period_s * std::max(1.0, static_cast<double>(g.numActiveTotal()) / cap);
}

void AgentNode::Impl::writeOutputs(Replica& rep, bool final, bool trajectories) {
  namespace fs = std::filesystem;
  const fusion::SwarmGraph& g = rep.graph();
  fusion::FusionSolver& solver = rep.solver();
  const FusionTally& tally = rep.tally();
  const LinkLedger::Snapshot traffic = link_ledger.snapshot();
  // A full disk must not stop the fusion: a file that cannot be written keeps
  // its previous version, and the next output period tries again.
  std::optional<std::string> failure;
  const auto note = [&failure](std::optional<std::string> e) {
    if (e && !failure) failure = std::move(e);
  };
  if (trajectories || final) {
    for (fusion::AgentId a : g.agentIds()) {
      vo::Trajectory t;
      for (const auto& [time, S] : g.trajectory(a)) t.push_back({time, S});
      const auto path = fs::path(cfg.output_dir) / ("agent_" + std::to_string(a) + ".tum");
      note(replaceFile(path.string(), [&t](const std::string& tmp) { vo::writeTum(tmp, t); }));
    }
  }
  nlohmann::json j;
  j["agent"] = cfg.agent_id;
  j["version"] = COVOR_VERSION;
  j["swarm_protocol"] = net::kSwarmProtocol;
  j["setup_fingerprint"] = fmt::format("{:016x}", setup_fingerprint);
  j["setup_parts"] = {{"agents", fmt::format("{:016x}", setup_parts.agents)},
                      {"anchors", fmt::format("{:016x}", setup_parts.anchors)},
                      {"rate", setup_parts.rate},
                      {"fusion_settings", fmt::format("{:016x}", setup_parts.fusion)}};
  j["final"] = final;
  j["trajectories_period_s"] = trajectoryPeriod(g);
  if (final) {
    j["final_solve"] = final_solve;  // "canonical", "warm" or "skipped"
    // How the ranges sit at the final estimate, per link, and each range
    // (docs/uwb_model.md, "The ranges of a solved mission").
    const auto residuals = fusion::rangeResiduals(g);
    j["range_residuals"] = linkJson(fusion::linkResiduals(residuals));
    note(replaceFileWith((fs::path(cfg.output_dir) / "ranges.csv").string(), rangeCsv(residuals)));
  }
  j["mission_end"] = {{"own_sources_ended", mission_end.own_sources_ended},
                      {"waited_s", mission_end.waited_s},
                      {"idle_s", mission_end.idle_s},
                      {"left", mission_end.left},
                      {"waiting_for", mission_end.waiting_for}};
  j["swarm_time"] = swarmNow();
  j["process"] = processMemory();
  if (credentials_end)
    j["security"] = {{"ends_first", credentials_end->first},
                     {"valid_until", utcDate(credentials_end->second)},
                     {"valid_until_unix", credentials_end->second},
                     {"days_left", std::floor((static_cast<double>(credentials_end->second) - unixNow()) / 86400.0)}};
  j["keyframes"] = keyframesJson(g);
  j["counters"] = countersJson(g);
  j["peers"] = peersJson(rep, traffic);
  j["published"] = {{"keyframes", traffic.published_keyframes},
                    {"inter_ranges", traffic.published_inter},
                    {"anchor_ranges", traffic.published_anchor}};
  j["fusion"] = fusionJson(solver, tally, g);
  if (journal) j["journal"] = journalJson(*journal, journal_load, {journal_restored, journal_restored_statuses, restored});
  if (pose_out)
    j["pose_output"] = {{"topic", cfg.pose_output.topic},        {"dds_topic", pose_out->ddsTopic()},
                        {"domain_id", cfg.pose_output.domain_id}, {"published", pose_published.load()},
                        {"failures", pose_failures.load()},       {"superseded", pose_q.evicted()}};
  if (live_cam) {
    std::lock_guard<std::mutex> lk(cam_mutex);
    j["camera"] = cameraJson(cfg, cam_stats, frame_q.evicted(), vo_losses.load());
  } else if (frames) {
    j["vo"] = {{"tracking_losses", vo_losses.load()}};
  }
  if (tf_out)
    j["tf_output"] = {{"parent_frame", cfg.tf_output.parent_frame},
                      {"child_frame", cfg.tf_output.child_frame},
                      {"domain_id", cfg.tf_output.domain_id},
                      {"published", tf_published.load()},
                      {"failures", tf_failures.load()}};
  if (ros_odo) {
    std::lock_guard<std::mutex> lk(odo_mutex);
    j["odometry"] = rosOdometryJson(cfg, odo_stats, ros_odo->ddsTopic(), swarmNow());
  }
  if (range_source) {
    std::lock_guard<std::mutex> lk(uwb_mutex);
    j["uwb"] = uwbJson(cfg, uwb_stats, likely_nlos.load());
  }
  j["queues"] = {{"fusion", fusion_q.size()}, {"net", net_q.size()}, {"dropped", fusion_q.dropped() + net_q.dropped()}};
  j.update(trafficJson(traffic));
  nlohmann::json dj = nlohmann::json::object();
  if (dds_drops)
    for (const auto& [topic, n] : dds_drops->counts()) dj[topic] = n;
  j["dds_undeserialized"] = dj;
  j["clocks"] = clocksJson(traffic, cfg.max_clock_offset_s);
  {
    std::lock_guard<std::mutex> lk(status_mutex);
    status = j;
  }
  {
    std::lock_guard<std::mutex> lk(fused_mutex);
    if (live_S_G_C) {
      const auto& p = live_S_G_C->translation();
      j["live_pose_G"] = {p.x(), p.y(), p.z()};
    }
  }
  {
    if (auto cov = solver.latestCovariance(cfg.agent_id)) {
      // diagonal() is a strided view: copy it (its data() walks the first column).
      const fusion::Vec7 diag = cov->diagonal();
      j["latest_covariance_diag"] = std::vector<double>(diag.data(), diag.data() + diag.size());
      if (const auto k = g.latest(cfg.agent_id))
        if (const auto S = g.estimate(cfg.agent_id, *k))
          j["latest_position_sigma_m"] = std::sqrt(fusion::positionCovariance(*S, *cov).trace());
    }
  }
  j["outputs"] = {{"write_failures", output_health.failures() + (failure ? 1 : 0)},
                  {"error", failure ? *failure : std::string()}};
  note(replaceFileWith((fs::path(cfg.output_dir) / "status.json").string(), j.dump(2) + "\n"));
  switch (output_health.process(failure)) {
    case OutputHealth::Change::kFailing:
      log->error("outputs: {}; the fusion goes on, and every output period tries again", output_health.error());
      break;
    case OutputHealth::Change::kRecovered:
      log->info("outputs: written again ({} failed rounds in all)", output_health.failures());
      break;
    case OutputHealth::Change::kNone:
      break;
  }
  if (final) final_outputs_written = !failure;
  std::lock_guard<std::mutex> lk(status_mutex);
  status["outputs"] = {{"write_failures", output_health.failures()}, {"error", output_health.error()}};
}

void AgentNode::Impl::fusionLoop() {
  Replica rep(cfg, setups, anchors, journal.get(), log, [this] { fusionBeat(); });
  const fusion::SwarmGraph& graph = rep.graph();
  // The pose output after each cycle that solved or brought an own keyframe:
  // the own latest keyframe's fused pose (with the built-in VO the odometry thread publishes its live
  // pose at every frame instead), with that keyframe's covariance, which is
  // recomputed at most every covariance_period_s (latestCovariance: about
  // 20 ms on KITTI-00).
  bool solved_since_pose = false;
  // With DDS's sparse timing a lost sample waits up to a heartbeat and a NACK
  // delay for DDS to send it again: the repairs wait twice that.
  const auto repair_after = cfg.sparse_dds_timing ? std::chrono::duration_cast<Clock::duration>(
                                                        std::chrono::duration<double>(2 * net::kSparseRecoveryS))
                                                  : Clock::duration(std::chrono::seconds(3));
  std::optional<fusion::KeyframeId> last_pose_kf;
  std::optional<Clock::time_point> next_cov_at;  ///< when the covariance may be recomputed next
  auto poseOutput = [&](bool final_pose = false) {
    if (!pose_out) return;
    const auto last = graph.latest(cfg.agent_id);
    // After a solve, or a new own keyframe (dead-reckoned from the last solve).
    if (!last || (!solved_since_pose && last == last_pose_kf)) return;
    solved_since_pose = false;
    last_pose_kf = last;
    if (!next_cov_at || Clock::now() >= *next_cov_at) {
      // The next attempt after covariance_period_s, or after a failed one
      // (e.g. before the scale is observed) sooner: at most every 0.2 s.
      const auto c = rep.solver().latestCovariance(cfg.agent_id);
      next_cov_at = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
                                       c ? cfg.pose_output.covariance_period_s
                                         : std::min(0.2, cfg.pose_output.covariance_period_s)));
      if (c) {
        std::lock_guard<std::mutex> lk(fused_mutex);
        own_cov = *c;
      }
    }
    std::optional<fusion::Mat7> cov;
    {
      std::lock_guard<std::mutex> lk(fused_mutex);
      cov = own_cov;
    }
    if (!cov || (livePose() && !final_pose)) return;
    const auto S = graph.estimate(cfg.agent_id, *last);
    const double t = graph.node(fusion::makeNodeId(cfg.agent_id, *last))->meas.t;
    pose_q.pushLatest({epoch + t, *S, fusion::poseCovariance(*S, *cov)});
  };
  auto fuse = [&] {
    if (rep.fuse().solved) solved_since_pose = true;
  };
  // A restart: what the journal holds first (openJournal queued our own for
  // publishing again); what arrives during its solve is journalled at once.
  if (!journal_load.entries.empty() || !journal_load.statuses.empty()) {
    restored = rep.restore(journal_load.entries, journal_load.statuses, [this] { return fusion_q.pop(0ms); });
    journal_load.entries.clear();
    journal_load.entries.shrink_to_fit();
    journal_load.statuses.clear();
  }
  auto last_output = Clock::now(), last_trajectories = Clock::now(), last_delays = Clock::now();
  Linger linger(cfg.linger_s, cfg.linger_max_s);
  std::uint64_t repairs_new = 0;  // new repair requests of this robot (the link's ledger)
  bool complete = false;
  while (!stop.load()) {
    fusionBeat();
    bool new_keyframe = false;
    for (int burst = 0; burst < 256; ++burst) {
      auto item = fusion_q.pop(burst == 0 ? 50ms : 0ms);
      if (!item) break;
      new_keyframe = rep.apply(*item) || new_keyframe;
      if (new_keyframe && burst % 8 == 7) {
        fuse();
        new_keyframe = false;
      }
    }
    if (new_keyframe) fuse();
    rep.flushJournal(false);
    if (livePose()) {
      if (auto last = graph.latest(cfg.agent_id)) {
        std::lock_guard<std::mutex> lk(fused_mutex);
        fused_own = std::make_pair(*last, *graph.estimate(cfg.agent_id, *last));
      }
    }
    poseOutput();
    // Gaps: a peer announced more keyframes than we have connected (given
    // the time its link takes, from the clock exchanges).
    if (Clock::now() - last_delays > 1s) {
      last_delays = Clock::now();
      const auto link = link_ledger.snapshot();
      for (const auto& [peer, e] : link.clocks) rep.linkDelay(peer, e.longest_round_trip_s);
      repairs_new = link.repairs_new;
    }
    for (const auto& rq : rep.gaps(Clock::now(), repair_after)) repair_q.push(rq, 0ms);
    // Completion: own sources exhausted and every peer's announced data here.
    const bool own_done = odo_done.load() && rng_done.load() && fusion_q.size() == 0;
    if (own_done) {
      const auto now = Clock::now();
      // The wait for the peers, fed what progressed (agent/linger.h).
      const Linger::Verdict v = linger.check(now, rep.progress() + repairs_new);
      if (!mission_end.own_sources_ended) {
        mission_end.own_sources_ended = true;
        rep.ownSourcesEnded();
        log->info("own sources ended; waiting for the peers while they progress (linger_s {} s without progress, "
                  "linger_max_s {} s at most)", cfg.linger_s, cfg.linger_max_s);
      }
      mission_end.waited_s = linger.waitedS(now);
      mission_end.idle_s = linger.idleS(now);
      if (!complete && rep.holdsEverything()) {
        complete = true;
        self_complete = true;
        log->info("holding every peer's data");
      }
      // Leave once every peer holds everything too (they may still need our
      // data, e.g. after a restart), or when the linger ends.
      if (complete && rep.peersComplete()) {
        std::size_t before = 0;
        for (const auto& [a, p] : rep.peers()) before += rep.heardBeforeStart(a) ? 1 : 0;
        log->info("every peer complete, {:.1f} s after the own sources ended{}", linger.waitedS(now),
                  before == 0 ? std::string()
                              : fmt::format(" ({} of them as they said before this start, in the journal)", before));
        mission_end.left = "complete";
        break;
      }
      if (v != Linger::Verdict::kStay) {
        const bool idle = v == Linger::Verdict::kIdle;
        mission_end.waiting_for = rep.waitingFor();
        std::string waiting;
        for (const auto& w : mission_end.waiting_for) waiting += (waiting.empty() ? "" : "; ") + w;
        log->warn("{}{}; finishing with what arrived, {:.0f} s after the own sources ended{}",
                  complete ? "peers incomplete" : "incomplete (peers' data missing here)",
                  idle ? fmt::format(": nothing progressed for linger_s ({} s)", cfg.linger_s)
                       : fmt::format(" after linger_max_s ({} s), although the swarm still progressed (last {:.1f} s ago)",
                                     cfg.linger_max_s, linger.idleS(now)),
                  linger.waitedS(now), waiting.empty() ? "" : " (waiting for " + waiting + ")");
        mission_end.left = idle ? "linger_s" : "linger_max_s";
        break;
      }
    }
    if (Clock::now() - last_output > std::chrono::duration<double>(cfg.output_period_s)) {
      last_output = Clock::now();
      const bool trajectories =
          last_output - last_trajectories >= std::chrono::duration<double>(trajectoryPeriod(graph));
      if (trajectories) last_trajectories = last_output;
      writeOutputs(rep, false, trajectories);
    }
  }
  // Drain what is still queued, then the final solve: "canonical" (the
  // default) ends every replica with the same measurements bit for bit at
  // the same estimate, whatever order they arrived in; "warm" is cheaper and
  // ends at the optimum nearest the incremental estimate. A stop by signal
  // beyond whole_graph_max_keyframes skips it (Replica::finish).
  while (auto item = fusion_q.pop(0ms)) rep.apply(*item);
  if (mission_end.left.empty()) mission_end.left = "stopped";
  const std::string why = mission_end.left == "complete" ? std::string("every peer complete")
                          : mission_end.left == "stopped"
                              ? std::string("stopped")
                              : (complete ? "this replica complete, peers incomplete after "
                                          : "this replica incomplete after ") +
                                    mission_end.left;
  final_solve = rep.finish(stop.load(), why);
  // The final estimate of the own latest keyframe, with its covariance.
  solved_since_pose = true;
  next_cov_at.reset();
  poseOutput(true);
  fusion_done = true;
  writeOutputs(rep, true);
  mission_over = mission_end.left != "stopped";  // before stop: the network thread reads it when it ends
  stop = true;
  if (finished) *finished = true;
}

AgentNode::AgentNode(AgentConfig config, std::shared_ptr<spdlog::logger> log) : impl_(std::make_unique<Impl>()) {
  impl_->cfg = std::move(config);
  impl_->log = std::move(log);
  impl_->finished = &finished_;
}

AgentNode::~AgentNode() {
  requestStop();
  wait();
}

void AgentNode::countDdsDrops(std::shared_ptr<const DdsDrops> drops) { impl_->dds_drops = std::move(drops); }

void AgentNode::start() {
  // A directory that cannot take the daemon's files for good (read-only, no
  // permission) is a set-up error, which no restart mends.
  const AgentConfig& cfg = impl_->cfg;
  // One agent per output directory and journal.
  if (const auto why = unwritableDir(cfg.output_dir)) throw config::ConfigError("/output_dir (or --out)", *why);
  impl_->locks.push_back(std::make_unique<InstanceLock>(outputLockPath(cfg)));
  if (cfg.journal.enabled && !cfg.journal.path.empty()) {  // a journal outside the output directory
    if (const auto why = unwritableDir(std::filesystem::path(cfg.journal.path).parent_path().string()))
      throw config::ConfigError("/journal/path", *why);
    impl_->locks.push_back(std::make_unique<InstanceLock>(cfg.journal.path + ".lock"));
  }
  impl_->setUp();
  impl_->openJournal();  // a journal of another set-up, or an unusable file, throws here
  impl_->writeEffectiveConfig();
  impl_->openDds();  // a refused configuration or credentials throw here, before any thread runs
  // Named "a<id>-<role>" (top -H, gdb, /proc/<pid>/task/*/comm; at most 15 characters).
  const auto run = [this](const char* role, void (Impl::*loop)()) {
    std::string name = "a" + std::to_string(impl_->cfg.agent_id) + "-" + role;
    name.resize(std::min<std::size_t>(name.size(), 15));
    return std::thread([this, loop, name] {
      pthread_setname_np(pthread_self(), name.c_str());
      runGuarded([this, loop] { (impl_.get()->*loop)(); }, [this, &name](const std::string& what) {
        impl_->log->critical("thread {} failed: {}; stopping", name, what);
        {
          std::lock_guard<std::mutex> lk(impl_->status_mutex);
          if (impl_->thread_failure.empty()) impl_->thread_failure = name + ": " + what;
        }
        requestStop();
        finished_ = true;  // the main loop then waits for the others to end
      });
    });
  };
  impl_->fusion_thread = run("fusion", &Impl::fusionLoop);
  impl_->net_thread = run("net", &Impl::netLoop);
  impl_->odo_thread = run("odometry", &Impl::odometryLoop);
  impl_->rng_thread = run("ranging", &Impl::rangingLoop);
  if (impl_->live_cam) impl_->cam_thread = run("camera", &Impl::cameraLoop);
  if (impl_->pose_out) impl_->pose_thread = run("pose", &Impl::poseLoop);
}

bool AgentNode::finalOutputsWritten() const { return impl_->final_outputs_written.load(); }

std::string AgentNode::threadFailure() const {
  std::lock_guard<std::mutex> lk(impl_->status_mutex);
  return impl_->thread_failure;
}

void AgentNode::requestStop() {
  impl_->stop_requested = true;
  impl_->stop = true;
  impl_->fusion_q.close();
  impl_->net_q.close();
  impl_->frame_q.close();
}

void AgentNode::wait() {
  for (auto* t : {&impl_->cam_thread, &impl_->odo_thread, &impl_->rng_thread, &impl_->fusion_thread,
                  &impl_->net_thread, &impl_->pose_thread})
    if (t->joinable()) t->join();
}

std::chrono::steady_clock::duration AgentNode::sinceFusionProgress() const {
  const std::int64_t beat = impl_->fusion_beat_ns.load();
  if (beat == 0) return std::chrono::steady_clock::duration::zero();
  return Clock::now().time_since_epoch() - std::chrono::nanoseconds(beat);
}

std::string AgentNode::statusLine() const {
  std::lock_guard<std::mutex> lk(impl_->status_mutex);
  if (impl_->status.is_null()) return "starting";
  std::string s = "agent " + std::to_string(impl_->cfg.agent_id) + ", keyframes";
  for (auto it = impl_->status["keyframes"].begin(); it != impl_->status["keyframes"].end(); ++it)
    s += " " + it.key() + ":" + std::to_string(it.value().get<std::size_t>());
  // What an operator must act on: a peer whose clock is certainly too far off.
  const LinkLedger::Snapshot link = impl_->link_ledger.snapshot();
  for (const auto& [a, e] : link.clocks)
    if (e.beyond(impl_->cfg.max_clock_offset_s)) s += fmt::format("; agent {}'s clock off by {:+.3f} s", a, e.offset_s);
  // A peer that speaks another swarm protocol, or whose replica cannot agree.
  for (const auto& [a, h] : link.hellos)
    if (h.protocol != net::kSwarmProtocol)
      s += fmt::format("; agent {} runs CoVOR {} (swarm protocol {}, this one {})", a, h.version, h.protocol,
                       net::kSwarmProtocol);
    else if (!h.setup_matches)
      s += fmt::format("; agent {} has another swarm set-up", a);
  // A disk that refuses the journal or the outputs.
  const auto& st = impl_->status;
  if (st.contains("journal") && !st["journal"]["error"].get<std::string>().empty())
    s += st["journal"]["stopped"].get<bool>() ? "; journal stopped (disk)" : "; journal disk failing";
  if (st.contains("outputs") && !st["outputs"]["error"].get<std::string>().empty()) s += "; outputs disk failing";
  // A sensor that is not there.
  if (st.contains("camera") && !st["camera"]["connected"].get<bool>()) s += "; camera not connected";
  if (st.contains("odometry")) {
    const auto& o = st["odometry"];
    if (o["publishers"].get<std::uint32_t>() == 0)
      s += o["refused_publishers"].get<std::uint32_t>() > 0 ? "; odometry publisher refused (its QoS)"
                                                            : "; no odometry publisher";
    else if (o["last_pose_age_s"].is_null() ||
             o["last_pose_age_s"].get<double>() > std::max(2.0, impl_->cfg.ros2.odometry.max_gap_s))
      s += "; no odometry poses";
  }
  if (st.contains("uwb") && st["uwb"].contains("connected") && !st["uwb"]["connected"].get<bool>())
    s += impl_->cfg.ranging_source == "pipe" ? "; no writer on the range pipe" : "; UWB device not connected";
  // And a peer out of reach (not one that finished and left).
  for (const auto& [a, l] : link.links)
    if (l.lost && !l.finished)
      s += l.silent_s ? fmt::format("; agent {} out of reach for {:.0f} s", a, *l.silent_s)
                      : fmt::format("; agent {} never heard", a);
    else if (!l.lost && !l.hears_us)
      s += fmt::format("; agent {} does not hear us", a);
  return s;
}

}  // namespace covor::agent
