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
#include <thread>

#include "covor/agent/journal.h"
#include "covor/fusion/metrics.h"
#include "covor/fusion/solver.h"
#include "covor/net/clock_sync.h"
#include "covor/net/dds.h"
#include "covor/net/messages.h"
#include "covor/net/pose_output.h"
#include "covor/ranging/range_source.h"
#include "covor/ranging/serial_source.h"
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

struct RepairRequest {
  fusion::AgentId target = 0;
  std::uint32_t from = 0, to = 0;
};

struct Traffic {
  std::map<std::string, net::TopicTraffic> topics;
  std::uint64_t malformed = 0;  ///< messages that cannot describe a measurement
  std::uint64_t foreign = 0;    ///< secure swarm: samples from a peer about another agent's id
  /// Each peer's clock against ours (docs/clocks.md), from the status exchanges.
  std::map<fusion::AgentId, net::ClockEstimate> clocks;
  std::uint64_t clock_rejected = 0;  ///< exchanges that cannot be, of all peers
};

/// What the fusion thread's updates did (status.json "fusion").
struct FusionTally {
  std::uint64_t updates = 0, solves = 0, full_solves = 0, reacquired = 0;
  std::uint64_t local_recoveries = 0, canonical_recoveries = 0;
  std::uint64_t bounded_instead_of_whole = 0;  ///< SolverConfig::whole_graph_max_keyframes
  double fusion_ms = 0.0;
};

}  // namespace

struct AgentNode::Impl {
  AgentConfig cfg;
  std::shared_ptr<spdlog::logger> log;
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
  std::atomic<std::uint32_t> pub_kf{0}, pub_inter{0}, pub_anchor{0};

  mutable std::mutex status_mutex;
  nlohmann::json status;  ///< last status snapshot
  Traffic traffic;        ///< guarded by status_mutex
  FusionTally tally;      ///< fusion thread only

  std::thread odo_thread, rng_thread, net_thread, fusion_thread, cam_thread;
  std::unique_ptr<net::Participant> pp;  ///< opened by start(), before the threads
  std::unique_ptr<vo::FrameSource> frames;  ///< "images" and "video" odometry
  // "camera" odometry: the camera thread grabs, the VO takes the newest frame.
  std::unique_ptr<vo::LiveCamera> live_cam;
  BoundedQueue<vo::Frame> frame_q{2};
  mutable std::mutex cam_mutex;
  vo::LiveCameraStats cam_stats;  ///< guarded by cam_mutex (a copy of the camera thread's)
  std::atomic<int> vo_losses{0};
  bool builtInVo() const { return frames || live_cam; }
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
  std::thread pose_thread;
  void poseLoop();
  std::atomic<bool>* finished = nullptr;
  // The measurement journal: opened by start(); restored entries are applied
  // by the fusion thread before anything new (and own ones published again).
  std::unique_ptr<JournalWriter> journal;  ///< fusion thread after start()
  JournalLoad journal_load;
  std::size_t journal_restored = 0;  ///< measurements the journal held at the start
  std::string final_solve;  ///< how the last estimate was solved (status.json "final_solve")
  /// How a restart solved what the journal held: "canonical", or "in_order"
  /// beyond whole_graph_max_keyframes (status.json journal.restore_solve), and in how long.
  std::string restore_solve = "none";
  double restore_ms = 0.0;
  std::size_t restore_arrivals = 0;  ///< samples that arrived during that solve (journalled at once)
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
  void cameraLoop();
  void rangingLoop();
  void netLoop();
  void fusionLoop();
  /// status.json, and the trajectories when `trajectories` (always when final).
  void writeOutputs(const fusion::SwarmGraph& g, fusion::FusionSolver* solver, bool final,
                    const std::map<fusion::AgentId, PeerStatus>& peers, bool trajectories = true);
  /// How often the trajectories are rewritten: output_period_s, and beyond
  /// whole_graph_max_keyframes keyframes in proportion to the graph, so that
  /// the bytes written per second do not grow with the mission.
  double trajectoryPeriod(const fusion::SwarmGraph& g) const;
  void pushRange(const ranging::RangeSample& s);
};

void AgentNode::Impl::setUp() {
  epoch = cfg.epoch_unix > 0 ? cfg.epoch_unix : unixNow();
  if (cfg.use_scenario) {
    const vo::Trajectory gt = vo::readAny(cfg.gt_path, cfg.times_path);
    const Scenario s = buildScenario(gt, cfg.scenario);
    setups = s.setups;
    anchors = s.anchors;
    for (const auto& e : s.events) {
      if (e.kind == Event::Kind::kKeyframe && e.kf.agent == cfg.agent_id) own_keyframes.push_back(e);
      if (e.kind != Event::Kind::kKeyframe && e.range.agent == cfg.agent_id) own_ranges.push_back(e);
    }
    log->info("scenario: {} agents, seed {}, {} own keyframes, {} own ranges", setups.size(), cfg.scenario.seed,
              own_keyframes.size(), own_ranges.size());
  } else {
    setups = cfg.agents;
    anchors = cfg.anchors;
  }
  if (cfg.odometry_source == "trajectory") {
    // A VO trajectory of this agent (poses in its local frame), keyframes by the policy.
    own_keyframes.clear();
    const vo::Trajectory traj = vo::readAny(cfg.trajectory_path);
    vo::KeyframePolicy policy;
    fusion::KeyframeId id = 0;
    const fusion::Sim3d T0inv = traj.front().S_W_C.inverse();
    for (std::size_t i = 0; i < traj.size(); ++i) {
      if (i > 0 && !vo::isKeyframe(policy, own_keyframes.back().S_G_C_true, own_keyframes.back().t,
                                   traj[i].S_W_C, traj[i].t))
        continue;
      Event e;
      e.t = traj[i].t - traj.front().t;
      e.kf.agent = cfg.agent_id;
      e.kf.id = id++;
      e.kf.t = e.t;
      e.kf.S_L_Ck = T0inv * traj[i].S_W_C;
      e.kf.info_odom = fusion::makeInformation(0.03, 1e-3, 3e-3);
      e.S_G_C_true = traj[i].S_W_C;  // policy reference only
      own_keyframes.push_back(e);
    }
  }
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

void AgentNode::Impl::odometryLoop() {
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
    fusion::Sim3d S_G_L;
    for (const auto& s : setups)
      if (s.id == cfg.agent_id) S_G_L = s.S_G_L;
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
      std::optional<std::pair<fusion::KeyframeId, fusion::Sim3d>> fused;
      {
        std::lock_guard<std::mutex> lk(fused_mutex);
        fused = fused_own;
      }
      if (fused && own_poses.count(fused->first)) {
        const fusion::Sim3d S_L_Ck_fused = S_G_L.inverse() * fused->second;
        vo_.applyCorrection(S_L_Ck_fused * own_poses.at(fused->first).inverse());
      }
      const fusion::Sim3d S_G_C = S_G_L * out.S_F_C;
      std::optional<fusion::Mat7> cov;
      {
        std::lock_guard<std::mutex> lk(fused_mutex);
        live_S_G_C = S_G_C;
        cov = own_cov;
      }
      // The live pose at every frame, with the covariance of the latest fused keyframe.
      if (pose_out && cov && fused) pose_q.pushLatest({epoch + f->t, S_G_C, fusion::poseCovariance(S_G_C, *cov)});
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
  ranging::RangeSample s = s0;
  if (s.likelyNlos()) s.sigma *= 3.0;  // NLOS-aware weighting from the device's quality fields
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
    }
  }
  rng_done = true;
}

void AgentNode::Impl::openJournal() {
  if (!cfg.journal.enabled) return;
  // What determines the measurements: a journal of another set-up is refused.
  // A live camera's device name is not part of it (USB cameras re-enumerate:
  // /dev/video0 after one boot is /dev/video2 after the next).
  std::string tag = "odometry=" + cfg.odometry_source + " " + cfg.trajectory_path + cfg.images_kitti +
                    cfg.video_path + (cfg.images_stereo ? " stereo" : "") + " ranging=" + cfg.ranging_source + " " + cfg.csv_path;
  if (cfg.use_scenario) {
    tag += " scenario=" + cfg.gt_path + "|" + cfg.times_path + "|" + std::to_string(cfg.scenario.agents) + "|" +
           std::to_string(cfg.scenario.seed) + "|" + std::to_string(cfg.scenario.uwb.rate_hz) + "|" +
           (cfg.scenario.monocular ? "mono" : "stereo") + "|" + cfg.scenario.vo_trajectory;
    if (const auto off = cfg.scenario.clock_offset_s.find(cfg.agent_id); off != cfg.scenario.clock_offset_s.end())
      tag += fmt::format("|clock{:+.9g}", off->second);
  }
  const std::string path = cfg.journal.path.empty()
                               ? (std::filesystem::path(cfg.output_dir) / "journal.covor").string()
                               : cfg.journal.path;
  const std::uint64_t fp = journalFingerprint(cfg.agent_id, setups, anchors, tag);
  const auto header = readJournalHeader(path);
  const MissionPlan plan = planMission(header, cfg.epoch_unix, epoch);
  if (plan.set_aside && header->agent == cfg.agent_id && header->fingerprint == fp) {
    const std::string aside = fmt::format("{}.epoch-{:.3f}", path, header->epoch);
    std::error_code ec;
    std::filesystem::rename(path, aside, ec);
    if (ec) throw JournalError("journal: cannot set " + path + " aside: " + ec.message());
    log->info("journal: a new mission (epoch {:.3f}); the previous one's journal kept as {}", plan.epoch, aside);
  }
  const bool adopted = !(plan.epoch == epoch);
  epoch = plan.epoch;
  journal = std::make_unique<JournalWriter>(path, cfg.agent_id, fp, epoch, &journal_load);
  if (adopted) log->info("journal: continuing the mission of epoch {:.3f} (no epoch given)", epoch);
  const auto& L = journal_load;
  journal_restored = L.entries.size();
  if (L.created) {
    log->info("journal: new, {}", path);
  } else {
    log->info("journal: {} measurements restored from {}", L.entries.size(), path);
  }
  if (L.torn_bytes) log->warn("journal: a cut-off last record ({} bytes) dropped", L.torn_bytes);
  if (L.damaged_bytes)
    log->error("journal: {}; {} bytes after it dropped, the file kept as {}.damaged", L.damage, L.damaged_bytes, path);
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
  const std::string xml = !cfg.dds_config.empty() ? cfg.dds_config
                          : cfg.dds_network       ? net::networkConfig(*cfg.dds_network)
                                                  : net::loopbackConfig(cfg.dds_participants, cfg.dds_multicast);
  if (cfg.dds_network)
    log->info("DDS on {} ({})", cfg.dds_network->interface,
              cfg.dds_network->multicast ? "multicast" : std::to_string(cfg.dds_network->peers.size()) + " peer addresses");
  else if (cfg.dds_config.empty() && !cfg.use_scenario)
    log->warn("DDS on the loopback interface only (no dds_network or dds_config): robots on other hosts will "
              "not be found");
  pp = std::make_unique<net::Participant>(cfg.domain_id, xml, cfg.dds_security);
  if (cfg.dds_security.enabled()) log->info("DDS Security: authenticated, access-controlled, encrypted");
  if (cfg.pose_output.enabled) {
    pose_out = std::make_unique<net::PoseOutput>(cfg.pose_output.domain_id,
                                                 cfg.pose_output.dds_config.empty() ? xml : cfg.pose_output.dds_config,
                                                 cfg.pose_output.topic, cfg.pose_output.frame_id);
    log->info("pose output: {} (DDS topic {}, domain {}, frame '{}')", cfg.pose_output.topic, pose_out->ddsTopic(),
              cfg.pose_output.domain_id, cfg.pose_output.frame_id);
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

namespace {
// One reader per topic, for the samples of one peer (owner: a secure swarm,
// where each agent publishes in its own partition) or of anyone (owner 0).
struct PeerReaders {
  PeerReaders(const net::Participant& pp, const std::array<const net::Topic*, 5>& t, const net::Qos& q,
              std::uint16_t owner_id)
      : owner(owner_id), kf(pp, *t[0], q), ir(pp, *t[1], q), ar(pp, *t[2], q), st(pp, *t[3], q), rp(pp, *t[4], q) {}
  std::uint16_t owner;
  net::Reader kf, ir, ar, st, rp;
};
}  // namespace

void AgentNode::Impl::netLoop() {
  const bool secure = cfg.dds_security.enabled();
  const auto me = static_cast<std::uint16_t>(cfg.agent_id);
  const net::Qos qos;
  const net::Qos own_qos(net::agentPartition(me));
  net::Topic t_kf(*pp, &covor_msg_KeyframeMsg_desc, "covor_keyframes");
  net::Topic t_ir(*pp, &covor_msg_InterRangeMsg_desc, "covor_inter_ranges");
  net::Topic t_ar(*pp, &covor_msg_AnchorRangeMsg_desc, "covor_anchor_ranges");
  net::Topic t_st(*pp, &covor_msg_StatusMsg_desc, "covor_status");
  net::Topic t_rp(*pp, &covor_msg_RepairRequestMsg_desc, "covor_repair");
  const net::Qos& wq = secure ? own_qos : qos;
  net::Writer w_kf(*pp, t_kf, wq), w_ir(*pp, t_ir, wq), w_ar(*pp, t_ar, wq), w_st(*pp, t_st, wq),
      w_rp(*pp, t_rp, wq);
  // Open swarm: one reader per topic, for everyone. Secure swarm: one per peer
  // in that peer's partition, and a sample must be about its publisher (a
  // credentialed robot cannot publish for another's id).
  const std::array<const net::Topic*, 5> topics{&t_kf, &t_ir, &t_ar, &t_st, &t_rp};
  std::vector<std::unique_ptr<net::Qos>> peer_qos;
  std::vector<std::unique_ptr<PeerReaders>> readers;
  if (secure) {
    for (const auto& s : setups) {
      if (s.id == cfg.agent_id) continue;
      peer_qos.push_back(std::make_unique<net::Qos>(net::agentPartition(s.id)));
      readers.push_back(std::make_unique<PeerReaders>(*pp, topics, *peer_qos.back(), static_cast<std::uint16_t>(s.id)));
    }
  } else {
    readers.push_back(std::make_unique<PeerReaders>(*pp, topics, qos, 0));
  }
  net::WaitSet ws(*pp);
  for (const auto& r : readers)
    for (const auto* x : {&r->kf, &r->ir, &r->ar, &r->st, &r->rp}) ws.attach(*x);
  // What went out, by key: for repairs, and so that a key goes out once (a
  // restart publishes the journal's own measurements, then its sources may
  // produce them again) and the announced counts are counts of distinct keys.
  std::map<std::uint32_t, covor_msg_KeyframeMsg> sent_kf;
  std::set<std::tuple<int, std::uint32_t, std::uint32_t, std::int64_t>> sent_ranges;
  // A sample from a peer's partition about another agent's id: refused, counted.
  auto foreign = [&](const PeerReaders& r, const auto& m) {
    if (r.owner == 0 || net::isAbout(m, r.owner)) return false;
    std::lock_guard<std::mutex> lk(status_mutex);
    ++traffic.foreign;
    return true;
  };
  auto count = [&](const char* topic, bool out, std::size_t bytes) {
    std::lock_guard<std::mutex> lk(status_mutex);
    auto& t = traffic.topics[topic];
    if (out) {
      ++t.samples_out;
      t.bytes_out += bytes;
    } else {
      ++t.samples_in;
      t.bytes_in += bytes;
    }
  };
  auto last_status = Clock::now() - 1h;
  auto last_flush = Clock::now();
  // Clock offsets: each status answers one peer's, and our statuses'
  // answers give each peer's offset (net/clock_sync.h).
  net::EchoScheduler echoes;
  std::map<fusion::AgentId, net::ClockOffsetEstimator> clock_of;
  std::set<fusion::AgentId> clock_warned;
  auto clockExchange = [&](const covor_msg_StatusMsg& m, std::int64_t rx_us) {
    echoes.received(m.agent, m.t_us, rx_us);
    if (m.echo_agent != me) return;
    auto& est = clock_of[m.agent];
    const std::size_t rejected_before = est.rejected();
    const auto e = est.process({m.echo_t_us, m.echo_rx_us, m.t_us, rx_us});
    {
      std::lock_guard<std::mutex> lk(status_mutex);
      traffic.clock_rejected += est.rejected() - rejected_before;
      if (e) traffic.clocks[m.agent] = *e;
    }
    if (!e) return;
    if (e->beyond(cfg.max_clock_offset_s) && clock_warned.insert(m.agent).second)
      log->warn("agent {}: its swarm clock is {:+.3f} s from ours (within {:.3f} s), beyond max_clock_offset_s "
                "{} s: its measurements are that far off in time; synchronise the clocks (chrony, PTP) and "
                "check that every agent has the same epoch_unix and rate",
                m.agent, e->offset_s, e->uncertainty_s, cfg.max_clock_offset_s);
    else if (std::abs(e->offset_s) <= cfg.max_clock_offset_s && clock_warned.erase(m.agent))
      log->info("agent {}: its swarm clock is back within {} s of ours ({:+.3f} s)", m.agent,
                cfg.max_clock_offset_s, e->offset_s);
  };
  auto sendStatus = [&] {
    last_status = Clock::now();
    covor_msg_StatusMsg s{};
    s.agent = me;
    s.keyframes = pub_kf.load();
    s.inter_ranges = pub_inter.load();
    s.anchor_ranges = pub_anchor.load();
    s.done = odo_done.load() && rng_done.load() && net_q.size() == 0;
    s.complete = self_complete.load();
    if (const auto e = echoes.next()) {
      s.echo_agent = e->peer;
      s.echo_t_us = e->t1_us;
      s.echo_rx_us = e->t2_us;
    }
    s.t_us = net::toMicros(swarmNow());
    if (w_st.write(&s)) count("status", true, net::kStatusCdrBytes);
  };
  while (!stop.load()) {
    // Outgoing measurements.
    while (auto o = net_q.pop(0ms)) {
      if (auto* kf = std::get_if<fusion::KeyframeMeasurement>(&*o)) {
        const auto m = net::toMsg(*kf);
        if (sent_kf.count(m.id)) continue;
        if (w_kf.write(&m)) {
          sent_kf[m.id] = m;
          count("keyframes", true, net::kKeyframeCdrBytes);
          pub_kf = static_cast<std::uint32_t>(sent_kf.size());
        }
      } else if (auto* ir = std::get_if<fusion::InterRangeMeasurement>(&*o)) {
        auto m = net::toMsg(*ir);
        m.publisher = me;
        const auto key = std::make_tuple(0, std::min<std::uint32_t>(m.agent_a, m.agent_b),
                                         std::max<std::uint32_t>(m.agent_a, m.agent_b), m.t_us);
        if (sent_ranges.count(key)) continue;
        if (w_ir.write(&m)) {
          sent_ranges.insert(key);
          count("inter_ranges", true, net::kInterRangeCdrBytes);
          ++pub_inter;
        }
      } else if (auto* ar = std::get_if<fusion::AnchorRangeMeasurement>(&*o)) {
        auto m = net::toMsg(*ar);
        m.publisher = me;
        const auto key = std::make_tuple(1, std::uint32_t{m.agent}, std::uint32_t{m.anchor}, m.t_us);
        if (sent_ranges.count(key)) continue;
        if (w_ar.write(&m)) {
          sent_ranges.insert(key);
          count("anchor_ranges", true, net::kAnchorRangeCdrBytes);
          ++pub_anchor;
        }
      }
    }
    while (auto rq = repair_q.pop(0ms)) {
      covor_msg_RepairRequestMsg m{};
      m.requester = me;
      m.target = static_cast<std::uint16_t>(rq->target);
      m.from_id = rq->from;
      m.to_id = rq->to;
      if (w_rp.write(&m)) count("repair", true, net::kRepairCdrBytes);
    }
    // Batched writes go out a few times a second: more samples per datagram.
    // A status that is due is written just before such a flush: it shares
    // the datagram, and its stamp is a clock reading of its sending, as the
    // clock exchange needs (docs/clocks.md).
    if (Clock::now() - last_flush >= std::chrono::duration<double>(cfg.flush_period_s)) {
      if (Clock::now() - last_status >= std::chrono::duration<double>(cfg.status_period_s)) sendStatus();
      last_flush = Clock::now();
      for (auto* w : {&w_st, &w_kf, &w_ir, &w_ar, &w_rp}) w->flush();
    }
    ws.wait(0.1);
    for (auto& rd : readers) {
      PeerReaders& r = *rd;
      // Statuses first, stamped just after they are taken: the stamp is
      // then never before their arrival, as the clock exchange needs.
      const auto statuses = r.st.take<covor_msg_StatusMsg>();
      const std::int64_t rx_us = net::toMicros(swarmNow());
      for (const auto& m : statuses) {
        if (foreign(r, m)) continue;
        if (m.agent == me) continue;
        count("status", false, net::kStatusCdrBytes);
        clockExchange(m, rx_us);
        fusion_q.push(
            {PeerStatus{m.agent, m.keyframes, m.inter_ranges, m.anchor_ranges, m.done, m.complete}, false, m.agent});
      }
      for (const auto& m : r.kf.take<covor_msg_KeyframeMsg>()) {
        if (foreign(r, m)) continue;
        if (m.agent == me) continue;  // our own, delivered locally (open swarm)
        count("keyframes", false, net::kKeyframeCdrBytes);
        if (auto kf = net::fromMsg(m)) {
          fusion_q.push({*kf, false, m.agent});
        } else {
          std::lock_guard<std::mutex> lk(status_mutex);
          ++traffic.malformed;
        }
      }
      for (const auto& m : r.ir.take<covor_msg_InterRangeMsg>()) {
        if (foreign(r, m)) continue;
        if (m.publisher == me) continue;
        count("inter_ranges", false, net::kInterRangeCdrBytes);
        fusion_q.push({net::fromMsg(m), false, m.publisher});
      }
      for (const auto& m : r.ar.take<covor_msg_AnchorRangeMsg>()) {
        if (foreign(r, m)) continue;
        if (m.publisher == me) continue;
        count("anchor_ranges", false, net::kAnchorRangeCdrBytes);
        fusion_q.push({net::fromMsg(m), false, m.publisher});
      }
      for (const auto& m : r.rp.take<covor_msg_RepairRequestMsg>()) {
        if (foreign(r, m)) continue;
        if (m.target != me) continue;
        count("repair", false, net::kRepairCdrBytes);
        for (auto it = sent_kf.lower_bound(m.from_id); it != sent_kf.end() && it->first <= m.to_id; ++it)
          if (w_kf.write(&it->second)) count("keyframes", true, net::kKeyframeCdrBytes);
        w_kf.flush();
      }
    }
  }
  // Leaving: a last status, so that the peers learn at once that this agent
  // is done and complete. The last agent to complete would otherwise leave
  // without having said so, and its peers would wait out linger_s for it.
  // Sent, and acknowledged by the readers within 1 s.
  sendStatus();
  for (auto* w : {&w_st, &w_kf, &w_ir, &w_ar, &w_rp}) w->flush();
  dds_wait_for_acks(w_st.get(), DDS_SECS(1));
}

double AgentNode::Impl::trajectoryPeriod(const fusion::SwarmGraph& g) const {
  const int cap = cfg.solver.whole_graph_max_keyframes;
  if (cap <= 0) return cfg.output_period_s;
  return cfg.output_period_s * std::max(1.0, static_cast<double>(g.numActiveTotal()) / cap);
}

void AgentNode::Impl::writeOutputs(const fusion::SwarmGraph& g, fusion::FusionSolver* solver, bool final,
                                   const std::map<fusion::AgentId, PeerStatus>& peers, bool trajectories) {
  namespace fs = std::filesystem;
  fs::create_directories(cfg.output_dir);
  if (trajectories || final) {
    for (fusion::AgentId a : g.agentIds()) {
      vo::Trajectory t;
      for (const auto& [time, S] : g.trajectory(a)) t.push_back({time, S});
      const auto path = fs::path(cfg.output_dir) / ("agent_" + std::to_string(a) + ".tum");
      const auto tmp = path.string() + ".tmp";
      vo::writeTum(tmp, t);
      fs::rename(tmp, path);  // readers never see a half-written file
    }
  }
  nlohmann::json j;
  j["agent"] = cfg.agent_id;
  j["final"] = final;
  j["trajectories_period_s"] = trajectoryPeriod(g);
  if (final) j["final_solve"] = final_solve;  // "canonical", "warm" or "skipped"
  j["swarm_time"] = swarmNow();
  nlohmann::json kfs, rej;
  for (fusion::AgentId a : g.agentIds()) kfs[std::to_string(a)] = g.numActive(a);
  j["keyframes"] = kfs;
  const auto& c = g.counters();
  for (std::size_t i = 0; i < c.rejected.size(); ++i)
    if (c.rejected[i]) rej[fusion::toString(static_cast<fusion::Reject>(i))] = c.rejected[i];
  j["counters"] = {{"keyframes", c.keyframes}, {"inter_ranges", c.inter_ranges}, {"anchor_ranges", c.anchor_ranges},
                   {"duplicates", c.duplicates}, {"gated", c.gated},          {"pending", g.numPending()},
                   {"rejected", rej}};
  nlohmann::json pj;
  for (const auto& [a, p] : peers)
    pj[std::to_string(a)] = {{"keyframes", p.keyframes}, {"inter_ranges", p.inter_ranges},
                             {"anchor_ranges", p.anchor_ranges}, {"done", p.done}};
  j["peers"] = pj;
  j["published"] = {{"keyframes", pub_kf.load()}, {"inter_ranges", pub_inter.load()}, {"anchor_ranges", pub_anchor.load()}};
  nlohmann::json scale_observed;
  if (solver)
    for (fusion::AgentId a : g.agentIds()) scale_observed[std::to_string(a)] = solver->initialised(a);
  j["fusion"] = {{"scale_observed", scale_observed},
                 {"updates", tally.updates},
                 {"solves", tally.solves},
                 {"full_solves", tally.full_solves},
                 {"reacquired_agents", tally.reacquired},
                 {"local_recoveries", tally.local_recoveries},
                 {"canonical_recoveries", tally.canonical_recoveries},
                 {"bounded_instead_of_whole", tally.bounded_instead_of_whole},
                 {"fusion_ms", tally.fusion_ms}};
  if (journal)
    j["journal"] = {{"path", journal->path()},
                    {"records_written", journal->recordsWritten()},
                    {"records_lost", journal->recordsLost()},
                    {"bytes", journal->bytes()},
                    {"restored", journal_restored},
                    {"restore_solve", restore_solve},
                    {"restore_ms", restore_ms},
                    {"restore_arrivals", restore_arrivals},
                    {"torn_bytes", journal_load.torn_bytes},
                    {"damaged_bytes", journal_load.damaged_bytes},
                    {"error", journal->error()}};
  if (pose_out)
    j["pose_output"] = {{"topic", cfg.pose_output.topic},        {"dds_topic", pose_out->ddsTopic()},
                        {"domain_id", cfg.pose_output.domain_id}, {"published", pose_published.load()},
                        {"failures", pose_failures.load()},       {"superseded", pose_q.evicted()}};
  if (live_cam) {
    std::lock_guard<std::mutex> lk(cam_mutex);
    const auto& cs = cam_stats;
    j["camera"] = {{"device", cfg.camera.device},     {"connected", cs.connected},
                   {"frames", cs.frames},              {"dropped", frame_q.evicted()},
                   {"opens", cs.opens},                {"open_failures", cs.open_failures},
                   {"read_failures", cs.read_failures}, {"rejected_size", cs.rejected_size},
                   {"rejected_format", cs.rejected_format}, {"rejected_time", cs.rejected_time},
                   {"tracking_losses", vo_losses.load()}};
  } else if (frames) {
    j["vo"] = {{"tracking_losses", vo_losses.load()}};
  }
  j["queues"] = {{"fusion", fusion_q.size()}, {"net", net_q.size()}, {"dropped", fusion_q.dropped() + net_q.dropped()}};
  {
    std::lock_guard<std::mutex> lk(status_mutex);
    nlohmann::json tj;
    for (const auto& [name, t] : traffic.topics)
      tj[name] = {{"samples_out", t.samples_out}, {"bytes_out", t.bytes_out}, {"samples_in", t.samples_in},
                  {"bytes_in", t.bytes_in}};
    j["traffic"] = tj;
    j["malformed_messages"] = traffic.malformed;
    j["foreign_id_samples"] = traffic.foreign;
    nlohmann::json cj = nlohmann::json::object();
    for (const auto& [a, e] : traffic.clocks)
      cj[std::to_string(a)] = {{"offset_ms", e.offset_s * 1e3},
                               {"uncertainty_ms", e.uncertainty_s * 1e3},
                               {"round_trip_ms", e.round_trip_s * 1e3},
                               {"exchanges", e.exchanges},
                               {"beyond_limit", e.beyond(cfg.max_clock_offset_s)}};
    j["clocks"] = {{"max_offset_ms", cfg.max_clock_offset_s * 1e3}, {"peers", cj},
                   {"rejected_exchanges", traffic.clock_rejected}};
    status = j;
  }
  {
    std::lock_guard<std::mutex> lk(fused_mutex);
    if (live_S_G_C) {
      const auto& p = live_S_G_C->translation();
      j["live_pose_G"] = {p.x(), p.y(), p.z()};
    }
  }
  if (solver) {
    if (auto cov = solver->latestCovariance(cfg.agent_id)) {
      // diagonal() is a strided view: copy it (its data() walks the first column).
      const fusion::Vec7 diag = cov->diagonal();
      j["latest_covariance_diag"] = std::vector<double>(diag.data(), diag.data() + diag.size());
      if (const auto k = g.latest(cfg.agent_id))
        if (const auto S = g.estimate(cfg.agent_id, *k))
          j["latest_position_sigma_m"] = std::sqrt(fusion::positionCovariance(*S, *cov).trace());
    }
  }
  const auto path = fs::path(cfg.output_dir) / "status.json";
  {
    std::ofstream f(path.string() + ".tmp");
    f << j.dump(2) << '\n';
  }
  fs::rename(path.string() + ".tmp", path);
}

namespace {
/// A measurement as the graph and the journal hold it (own ones through the
/// wire quantisation); nullopt for a peer's status.
std::optional<JournalValue> wireForm(const FusionItem& item) {
  if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&item.value))
    return item.own ? net::quantise(*kf) : *kf;
  if (const auto* ir = std::get_if<fusion::InterRangeMeasurement>(&item.value))
    return item.own ? net::quantise(*ir) : *ir;
  if (const auto* ar = std::get_if<fusion::AnchorRangeMeasurement>(&item.value))
    return item.own ? net::quantise(*ar) : *ar;
  return std::nullopt;
}
}  // namespace

void AgentNode::Impl::fusionLoop() {
  fusion::SwarmGraph graph(cfg.graph, setups, anchors);
  fusion::FusionSolver solver(graph, cfg.solver);
  fusionBeat();
  solver.setProgressCallback([this] { fusionBeat(); });
  std::map<fusion::AgentId, PeerStatus> peers;
  std::map<fusion::AgentId, std::set<std::tuple<int, std::uint32_t, std::uint32_t, std::int64_t>>> ranges_from;
  std::map<fusion::AgentId, Clock::time_point> gap_since;
  // What the graph takes (accepted, or waiting for its keyframes) goes to
  // the journal; duplicates and rejections do not.
  auto keep = [&](const fusion::AddResult& r, const JournalValue& v, fusion::AgentId from, bool journalled) {
    if (journal && !journalled && r.ok() && r.status != fusion::AddResult::Status::kDuplicate) journal->append({v, from});
  };
  // Inserts one item (own measurements through the wire quantisation, so
  // that every replica holds the same numbers); true for a keyframe.
  // (journalled: it is in the journal already, restored from it or taken during the restore's solve.)
  auto apply = [&](const FusionItem& item, bool journalled = false) {
    if (auto* st = std::get_if<PeerStatus>(&item.value)) {
      if (graph.hasAgent(st->agent)) peers[st->agent] = *st;
      return false;
    }
    const JournalValue v = *wireForm(item);
    if (auto* kf = std::get_if<fusion::KeyframeMeasurement>(&v)) {
      keep(graph.addKeyframe(*kf), v, item.from, journalled);
      return true;
    }
    if (auto* ir = std::get_if<fusion::InterRangeMeasurement>(&v)) {
      keep(graph.addInterRange(*ir), v, item.from, journalled);
      ranges_from[item.from].insert({0, std::min(ir->agent_a, ir->agent_b), std::max(ir->agent_a, ir->agent_b),
                                     net::toMicros(ir->t)});
    } else if (auto* ar = std::get_if<fusion::AnchorRangeMeasurement>(&v)) {
      keep(graph.addAnchorRange(*ar), v, item.from, journalled);
      ranges_from[item.from].insert({1, ar->agent, ar->anchor, net::toMicros(ar->t)});
    }
    return false;
  };
  auto last_sync = Clock::now();
  // The journal gets what the graph took before each update and at the end
  // of each cycle (a kill loses at most the measurements taken since the
  // last update began), the disk at most every sync_period_s.
  auto journalFlush = [&](bool force_sync) {
    if (!journal) return;
    const bool sync = force_sync || Clock::now() - last_sync >= std::chrono::duration<double>(cfg.journal.sync_period_s);
    const bool was_ok = journal->error().empty();
    journal->flush(sync);
    if (sync) last_sync = Clock::now();
    if (was_ok && !journal->error().empty())
      log->error("journal: {}; it stops here, the fusion goes on in memory", journal->error());
  };
  // The pose output after each cycle that solved or brought an own keyframe:
  // the own latest keyframe's fused pose (with the built-in VO the odometry thread publishes its live
  // pose at every frame instead), with that keyframe's covariance, which is
  // recomputed at most every covariance_period_s (latestCovariance: about
  // 20 ms on KITTI-00).
  bool solved_since_pose = false;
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
      const auto c = solver.latestCovariance(cfg.agent_id);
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
    if (!cov || (builtInVo() && !final_pose)) return;
    const auto S = graph.estimate(cfg.agent_id, *last);
    const double t = graph.node(fusion::makeNodeId(cfg.agent_id, *last))->meas.t;
    pose_q.pushLatest({epoch + t, *S, fusion::poseCovariance(*S, *cov)});
  };
  // One update; what it did is counted, and the rare remedies are logged.
  auto fuse = [&] {
    journalFlush(false);  // before a solve that may take long (a recovery on a long mission)
    const fusion::UpdateStats st = solver.update();
    ++tally.updates;
    if (!st.solved) return;
    ++tally.solves;
    solved_since_pose = true;
    tally.full_solves += st.full ? 1 : 0;
    tally.reacquired += st.reacquired;
    tally.fusion_ms += st.fusion_ms;
    if (st.bounded_instead_of_whole) {
      if (tally.bounded_instead_of_whole == 0)
        log->info("the graph holds more than {} keyframes: initialisations and recoveries now solve the "
                  "recent keyframes only; the whole graph is left to the end of the mission",
                  cfg.solver.whole_graph_max_keyframes);
      ++tally.bounded_instead_of_whole;
    }
    if (st.reacquired)
      log->info("{} agent(s) re-acquired: their history re-solved after drifting out of range", st.reacquired);
    if (st.local_recovery || st.canonical_fallback) {
      tally.local_recoveries += st.local_recovery ? 1 : 0;
      tally.canonical_recoveries += st.canonical_fallback ? 1 : 0;
      log->warn("too many recent ranges gated: {} in {:.1f} ms ({} of all ranges gated now)",
                st.canonical_fallback ? "re-solved the canonical solution" : "re-solved the recent keyframes",
                st.fusion_ms, graph.counters().gated);
    }
  };
  // A restart: what the journal holds first, solved as the canonical
  // solution of it, or beyond whole_graph_max_keyframes replayed in time
  // order (openJournal queued our own for publishing again).
  if (!journal_load.entries.empty()) {
    for (const auto& e : journal_load.entries) {
      fusionBeat();
      apply(FusionItem{std::visit([](const auto& v) { return FusionInput(v); }, e.value), false, e.from}, true);
    }
    // That solve holds the graph for as long as it takes (10-16 s on a long
    // mission). What arrives meanwhile is taken from the queue as the solve
    // reports progress, and what the graph would take is journalled at once,
    // so that a kill during the solve loses none of it; it goes into the
    // graph after the solve.
    std::vector<std::pair<FusionItem, bool>> arrived;  // (item, journalled)
    auto last_intake_flush = Clock::now();
    solver.setProgressCallback([&] {
      fusionBeat();
      while (auto item = fusion_q.pop(0ms)) {
        bool journalled = false;
        if (const auto v = journal ? wireForm(*item) : std::nullopt) {
          const fusion::AddResult r = std::visit([&](const auto& m) { return graph.check(m); }, *v);
          if (r.ok() && r.status != fusion::AddResult::Status::kDuplicate) {
            journal->append({*v, item->from});
            journalled = true;
          }
        }
        arrived.emplace_back(std::move(*item), journalled);
      }
      if (Clock::now() - last_intake_flush >= 50ms) {
        last_intake_flush = Clock::now();
        journalFlush(false);
      }
    });
    // Beyond whole_graph_max_keyframes the whole-graph finish is left to
    // the end of the mission, as during the run: the in-order run alone
    // gives the live estimate, in time linear in the mission.
    const bool whole = solver.wholeGraphAffordable();
    const fusion::UpdateStats st = whole ? solver.solveCanonical() : solver.replayInOrder();
    solver.setProgressCallback([this] { fusionBeat(); });
    for (const auto& [item, journalled] : arrived) apply(item, journalled);
    restore_arrivals = arrived.size();
    restore_solve = whole ? "canonical" : "in_order";
    restore_ms = st.fusion_ms;
    log->info("journal: graph restored, {} keyframes, {} ranges, {} waiting; {} in {:.0f} ms; {} samples arrived "
              "meanwhile",
              graph.numActiveTotal(), graph.counters().inter_ranges + graph.counters().anchor_ranges,
              graph.numPending(), whole ? "canonical solution" : "replayed in time order (no whole-graph solve)",
              st.fusion_ms, arrived.size());
    journal_load.entries.clear();
    journal_load.entries.shrink_to_fit();
  }
  auto last_output = Clock::now(), last_trajectories = Clock::now();
  std::optional<Clock::time_point> own_done_at;
  Clock::time_point complete_at;
  bool complete = false;
  while (!stop.load()) {
    fusionBeat();
    bool new_keyframe = false;
    for (int burst = 0; burst < 256; ++burst) {
      auto item = fusion_q.pop(burst == 0 ? 50ms : 0ms);
      if (!item) break;
      new_keyframe = apply(*item) || new_keyframe;
      if (new_keyframe && burst % 8 == 7) {
        fuse();
        new_keyframe = false;
      }
    }
    if (new_keyframe) fuse();
    journalFlush(false);
    if (builtInVo()) {
      if (auto last = graph.latest(cfg.agent_id)) {
        std::lock_guard<std::mutex> lk(fused_mutex);
        fused_own = std::make_pair(*last, *graph.estimate(cfg.agent_id, *last));
      }
    }
    poseOutput();

    // Gaps: a peer announced more keyframes than we have connected.
    for (const auto& [a, p] : peers) {
      const std::size_t have = graph.numActive(a);
      if (p.keyframes > have) {
        auto it = gap_since.emplace(a, Clock::now()).first;
        if (Clock::now() - it->second > 3s) {
          repair_q.push({a, static_cast<std::uint32_t>(have), p.keyframes - 1}, 0ms);
          it->second = Clock::now();
          log->warn("agent {}: {} keyframes announced, {} connected; repair requested", a, p.keyframes, have);
        }
      } else {
        gap_since.erase(a);
      }
    }
    // Completion: own sources exhausted and every peer's announced data here.
    const bool own_done = odo_done.load() && rng_done.load() && fusion_q.size() == 0;
    if (own_done && !own_done_at) own_done_at = Clock::now();
    if (own_done) {
      bool all = true;
      for (const auto& s : setups) {
        if (s.id == cfg.agent_id) continue;
        auto it = peers.find(s.id);
        if (it == peers.end() || !it->second.done || graph.numActive(s.id) < it->second.keyframes ||
            ranges_from[s.id].size() < it->second.inter_ranges + it->second.anchor_ranges) {
          all = false;
          break;
        }
      }
      if (all && !complete) {
        complete = true;
        self_complete = true;
        complete_at = Clock::now();
        log->info("holding every peer's data");
      }
      // Leave once every peer holds everything too (they may still need our
      // data, e.g. after a restart), or after the linger time.
      bool peers_complete = true;
      for (const auto& s : setups)
        if (s.id != cfg.agent_id && !(peers.count(s.id) && peers.at(s.id).complete)) peers_complete = false;
      if (complete && peers_complete) break;
      if (Clock::now() - *own_done_at > std::chrono::duration<double>(cfg.linger_s)) {
        log->warn("peers incomplete after {} s; finishing with what arrived", cfg.linger_s);
        break;
      }
    }
    if (Clock::now() - last_output > std::chrono::duration<double>(cfg.output_period_s)) {
      last_output = Clock::now();
      const bool trajectories =
          last_output - last_trajectories >= std::chrono::duration<double>(trajectoryPeriod(graph));
      if (trajectories) last_trajectories = last_output;
      writeOutputs(graph, &solver, false, peers, trajectories);
    }
  }
  // Drain what is still queued, then a full solve: "canonical" (the
  // default) ends every replica with the same measurements bit for bit at
  // the same estimate, whatever order they arrived in; "warm" is cheaper and
  // ends at the optimum nearest the incremental estimate.
  while (auto item = fusion_q.pop(0ms)) apply(*item);
  journalFlush(true);
  // A stop by signal (systemctl stop, Ctrl-C) must end within the service's
  // stop timeout: beyond whole_graph_max_keyframes the final whole-graph
  // solve, whose work grows with the mission, is left out and the live
  // estimate is written (the journal holds every measurement, and the next
  // start solves them).
  if (stop.load() && !solver.wholeGraphAffordable()) {
    final_solve = "skipped";
    log->warn("stopped with {} keyframes (more than whole_graph_max_keyframes {}): no final solve, the live "
              "estimate is written{}",
              graph.numActiveTotal(), cfg.solver.whole_graph_max_keyframes,
              journal ? "; the journal holds every measurement for the next start" : "");
  } else {
    const fusion::UpdateStats st = solver.finish(cfg.final_solve == "warm"
                                                     ? fusion::FusionSolver::FinishMode::kWarm
                                                     : fusion::FusionSolver::FinishMode::kCanonical);
    final_solve = st.canonical_fallback || cfg.final_solve != "warm" ? "canonical" : "warm";
    log->info("final solve over {} keyframes in {:.1f} ms ({}{})", st.window_keyframes, st.fusion_ms,
              complete ? "all peers complete" : "stopped",
              st.canonical_fallback ? "; the warm solve left too many ranges gated: canonical solve" : "");
  }
  // The final estimate of the own latest keyframe, with its covariance.
  solved_since_pose = true;
  next_cov_at.reset();
  poseOutput(true);
  fusion_done = true;
  writeOutputs(graph, &solver, true, peers);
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

void AgentNode::start() {
  impl_->setUp();
  impl_->openJournal();  // a journal of another set-up, or an unusable file, throws here
  impl_->openDds();  // a refused configuration or credentials throw here, before any thread runs
  // Named "a<id>-<role>" (top -H, gdb, /proc/<pid>/task/*/comm; at most 15 characters).
  const auto run = [this](const char* role, void (Impl::*loop)()) {
    std::string name = "a" + std::to_string(impl_->cfg.agent_id) + "-" + role;
    name.resize(std::min<std::size_t>(name.size(), 15));
    return std::thread([this, loop, name] {
      pthread_setname_np(pthread_self(), name.c_str());
      (impl_.get()->*loop)();
    });
  };
  impl_->fusion_thread = run("fusion", &Impl::fusionLoop);
  impl_->net_thread = run("net", &Impl::netLoop);
  impl_->odo_thread = run("odometry", &Impl::odometryLoop);
  impl_->rng_thread = run("ranging", &Impl::rangingLoop);
  if (impl_->live_cam) impl_->cam_thread = run("camera", &Impl::cameraLoop);
  if (impl_->pose_out) impl_->pose_thread = run("pose", &Impl::poseLoop);
}

void AgentNode::requestStop() {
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
  for (const auto& [a, e] : impl_->traffic.clocks)
    if (e.beyond(impl_->cfg.max_clock_offset_s)) s += fmt::format("; agent {}'s clock off by {:+.3f} s", a, e.offset_s);
  return s;
}

}  // namespace covor::agent
