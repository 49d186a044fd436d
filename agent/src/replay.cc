#include "covor/agent/replay.h"

#include <ceres/version.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "covor/agent/range_report.h"
#include "covor/fusion/metrics.h"
#include "covor/fusion/swarm_graph.h"

namespace covor::agent {
namespace {

using fusion::AgentId;

std::vector<Eigen::Vector3d> positions(const vo::Trajectory& t) {
  std::vector<Eigen::Vector3d> p;
  p.reserve(t.size());
  for (const auto& s : t) p.push_back(s.S_W_C.translation());
  return p;
}

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const auto i = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size()))) - 1;
  return v[std::min(i, v.size() - 1)];
}

vo::Trajectory toTrajectory(const std::vector<std::pair<double, fusion::Sim3d>>& t) {
  vo::Trajectory out;
  for (const auto& [time, S] : t) out.push_back({time, S});
  return out;
}

}  // namespace

const char* modeName(Mode m) {
  switch (m) {
    case Mode::kVo: return "vo";
    case Mode::kVoInter: return "vo_inter";
    case Mode::kVoInterAnchor: return "vo_inter_anchor";
  }
  return "?";
}

ModeResult runMode(const Scenario& s, const ReplayConfig& config, Mode mode,
                   const ProgressFn& progress) {
  ModeResult res;
  res.mode = mode;
  if (mode == Mode::kVo) {
    // VO only, scaled with the ground truth at its start (as the paper did).
    for (std::size_t i = 0; i < s.agents.size(); ++i) {
      const AgentId a = s.agents[i].id;
      const fusion::Sim3d S_G_L(s.agents[i].S_G_L.quat(), s.agents[i].S_G_L.translation(),
                                std::log(s.true_initial_scale[i]));
      for (const auto& e : s.events)
        if (e.kind == Event::Kind::kKeyframe && e.kf.agent == a)
          res.incremental[a].push_back({e.t, S_G_L * e.kf.S_L_Ck});
    }
    return res;
  }
  fusion::SwarmGraph graph(config.graph, s.setups,
                           mode == Mode::kVoInterAnchor ? s.anchors : std::vector<fusion::Anchor>{});
  fusion::FusionSolver solver(graph, config.solver);
  std::vector<double> solve_ms, check_ms, update_ms;
  double check_sum = 0, fusion_sum = 0, window_sum = 0;
  std::size_t next_report = 0;
  for (std::size_t i = 0; i < s.events.size(); ++i) {
    const Event& e = s.events[i];
    feedEvent(graph, e, mode == Mode::kVoInterAnchor, config.wire_form);
    if (e.kind == Event::Kind::kKeyframe) {
      const fusion::UpdateStats st = solver.update();
      if (auto S = graph.estimate(e.kf.agent, e.kf.id)) {
        res.realtime[e.kf.agent].push_back({e.t, *S});
        res.realtime_initialised[e.kf.agent].push_back(solver.initialised(e.kf.agent));
        if (config.bound && e.kf.id % 10 == 9) {
          if (const auto C = solver.latestCovariance(e.kf.agent)) {
            const Eigen::Matrix3d P = fusion::positionCovariance(*S, *C);
            const Eigen::Vector3d err = S->translation() - e.S_G_C_true.translation();
            res.live_cov[e.kf.agent].push_back({err.squaredNorm(), P.trace(), err.dot(P.ldlt().solve(err))});
          }
        }
      }
      ++res.timing.updates;
      ++res.timing.keyframes;
      check_sum += st.check_ms;
      check_ms.push_back(st.check_ms);
      update_ms.push_back(st.check_ms + (st.solved ? st.fusion_ms : 0.0));
      if (st.solved) {
        fusion_sum += st.fusion_ms;
        solve_ms.push_back(st.fusion_ms);
        res.timing.iterations += static_cast<std::size_t>(st.iterations);
        res.timing.bounded_instead_of_whole += st.bounded_instead_of_whole ? 1 : 0;
        if (st.canonical_fallback || st.local_recovery) {
          ++res.timing.recoveries;
          res.timing.recoveries_ms += st.fusion_ms;
        }
        if (st.full) {
          ++res.timing.full_solves;
          res.timing.full_solves_ms += st.fusion_ms;
        } else {
          window_sum += static_cast<double>(st.window_keyframes);
        }
      }
    }
    if (progress && i >= next_report) {
      progress(mode, static_cast<double>(i) / static_cast<double>(s.events.size()));
      next_report = i + s.events.size() / 20 + 1;
    }
  }
  for (AgentId a : graph.agentIds()) res.online[a] = toTrajectory(graph.trajectory(a));
  res.timing.finish_ms = solver.finish().fusion_ms;
  for (AgentId a : graph.agentIds()) res.incremental[a] = toTrajectory(graph.trajectory(a));
  res.links = fusion::linkResiduals(fusion::rangeResiduals(graph));
  if (config.bound) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto nodes = graph.activeNodes();
    if (const auto C = solver.marginalCovariances(nodes)) {
      for (std::size_t i = 0; i < nodes.size(); ++i) {
        const AgentId a = fusion::nodeAgent(nodes[i]);
        const auto S = graph.estimate(a, fusion::nodeKeyframe(nodes[i]));
        res.position_cov[a].push_back(fusion::positionCovariance(*S, (*C)[i]));
      }
    }
    res.timing.bound_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  }
  res.timing.solves = solve_ms.size();
  if (res.timing.solves > res.timing.full_solves)
    res.timing.window_keyframes_mean =
        window_sum / static_cast<double>(res.timing.solves - res.timing.full_solves);
  res.timing.check_fusion_mean_ms =
      res.timing.updates ? check_sum / static_cast<double>(res.timing.updates) : 0;
  res.timing.fusion_per_keyframe_mean_ms =
      res.timing.keyframes ? fusion_sum / static_cast<double>(res.timing.keyframes) : 0;
  res.timing.fusion_update_p99_ms = percentile(solve_ms, 0.99);
  res.timing.check_fusion_p99_ms = percentile(check_ms, 0.99);
  res.timing.fusion_per_keyframe_p99_ms = percentile(update_ms, 0.99);
  res.timing.fusion_update_max_ms = solve_ms.empty() ? 0 : *std::max_element(solve_ms.begin(), solve_ms.end());
  if (config.run_batch) {
    fusion::BatchOptions bo;
    bo.from_dead_reckoning = true;  // canonical: independent of the incremental path
    bo.max_iterations = config.solver.batch_max_iterations;
    const auto t0 = std::chrono::steady_clock::now();
    solver.solveBatch(bo);
    res.timing.batch_total_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    for (AgentId a : graph.agentIds()) res.batch[a] = toTrajectory(graph.trajectory(a));
  }
  res.counters = graph.counters();
  if (progress) progress(mode, 1.0);
  return res;
}

ReplayResult runReplay(const Scenario& s, const ReplayConfig& config, const ProgressFn& progress) {
  ReplayResult r;
  for (const auto& a : s.agents)
    for (const auto& e : s.events)
      if (e.kind == Event::Kind::kKeyframe && e.kf.agent == a.id)
        r.gt[a.id].push_back({e.t, e.S_G_C_true});
  for (Mode m : {Mode::kVo, Mode::kVoInter, Mode::kVoInterAnchor})
    r.modes.push_back(runMode(s, config, m, progress));

  // Availability from the ground-truth geometry on the ranging clock.
  const double max_range = config.graph.max_range;
  for (std::size_t i = 0; i < s.agents.size(); ++i) {
    const auto& ag = s.agents[i];
    AgentMetrics am;
    am.id = ag.id;
    am.keyframes = r.gt[ag.id].size();
    am.path_m = vo::pathLength(ag.gt);
    std::size_t epochs = 0, anchor = 0;
    std::vector<std::size_t> peers(s.agents.size(), 0);
    for (double t = 0; t <= ag.gt.back().t; t += 1.0) {
      ++epochs;
      const Eigen::Vector3d p = vo::interpolate(ag.gt, t).translation();
      for (const auto& anc : s.anchors)
        if ((anc.p_G_anc - p).norm() <= max_range) {
          ++anchor;
          break;
        }
      std::size_t n = 0;
      for (const auto& other : s.agents) {
        if (other.id == ag.id || t > other.gt.back().t) continue;
        if ((vo::interpolate(other.gt, t).translation() - p).norm() <= max_range) ++n;
      }
      for (std::size_t k = 1; k <= n && k < peers.size(); ++k) ++peers[k];
    }
    am.availability_anchor = s.anchors.empty() ? 0.0 : static_cast<double>(anchor) / static_cast<double>(epochs);
    for (std::size_t k = 1; k < peers.size(); ++k)
      am.availability_peers.push_back(static_cast<double>(peers[k]) / static_cast<double>(epochs));

    const auto gt_p = positions(r.gt[ag.id]);
    std::vector<fusion::Sim3d> gt_s;
    for (const auto& p : r.gt[ag.id]) gt_s.push_back(p.S_W_C);
    for (const auto& mr : r.modes) {
      const std::string name = modeName(mr.mode);
      const auto& est = mr.incremental.at(ag.id);
      const auto est_p = positions(est);
      am.ate[name] = fusion::ateRmse(est_p, gt_p);
      if (auto al = fusion::umeyama(est_p, gt_p, false)) am.ate_se3[name] = fusion::ateRmse(est_p, gt_p, *al);
      if (auto al = fusion::umeyama(est_p, gt_p, true)) am.ate_sim3[name] = fusion::ateRmse(est_p, gt_p, *al);
      std::vector<fusion::Sim3d> est_s;
      for (const auto& p : est) est_s.push_back(p.S_W_C);
      am.rpe[name] = fusion::rpeTranslationRmse(est_s, gt_s, 10);
      if (const auto seg = fusion::kittiSegmentErrors(est_s, gt_s)) {
        am.kitti_t_pct[name] = 100.0 * seg->t_rel;
        am.kitti_r_deg_100m[name] = seg->r_rel_rad_per_m * 100.0 * 180.0 / M_PI;
      }
      if (mr.batch.count(ag.id)) am.ate_batch[name] = fusion::ateRmse(positions(mr.batch.at(ag.id)), gt_p);
      if (mr.online.count(ag.id)) am.ate_online[name] = fusion::ateRmse(positions(mr.online.at(ag.id)), gt_p);
      if (mr.realtime.count(ag.id) && mr.realtime.at(ag.id).size() == gt_p.size()) {
        const auto rt_p = positions(mr.realtime.at(ag.id));
        am.ate_realtime[name] = fusion::ateRmse(rt_p, gt_p);
        const auto& init = mr.realtime_initialised.at(ag.id);
        std::vector<Eigen::Vector3d> est_i, gt_i;
        for (std::size_t k = 0; k < rt_p.size(); ++k)
          if (init[k]) {
            est_i.push_back(rt_p[k]);
            gt_i.push_back(gt_p[k]);
          }
        am.keyframes_before_initialised[name] = rt_p.size() - est_i.size();
        if (!est_i.empty()) am.ate_realtime_initialised[name] = fusion::ateRmse(est_i, gt_i);
      }
      if (mr.mode != Mode::kVo && est_p.size() == gt_p.size() && !est_p.empty()) {
        Eigen::Vector3d sq = Eigen::Vector3d::Zero();
        for (std::size_t k = 0; k < est_p.size(); ++k) sq += (est_p[k] - gt_p[k]).cwiseAbs2();
        am.ate_axes[name] = (sq / static_cast<double>(est_p.size())).cwiseSqrt();
      }
      if (auto pc = mr.position_cov.find(ag.id);
          pc != mr.position_cov.end() && pc->second.size() == gt_p.size() && !gt_p.empty()) {
        Eigen::Vector3d var = Eigen::Vector3d::Zero();
        double nees = 0;
        for (std::size_t k = 0; k < gt_p.size(); ++k) {
          const Eigen::Matrix3d& P = pc->second[k];
          var += P.diagonal();
          const Eigen::Vector3d e = est_p[k] - gt_p[k];
          nees += e.dot(P.ldlt().solve(e));
        }
        const double n = static_cast<double>(gt_p.size());
        am.ate_bound[name] = std::sqrt(var.sum() / n);
        am.ate_bound_axes[name] = (var / n).cwiseSqrt();
        am.position_nees[name] = nees / n;
      }
      if (auto lc = mr.live_cov.find(ag.id); lc != mr.live_cov.end() && !lc->second.empty()) {
        double e2 = 0, tr = 0, nees = 0;
        for (const auto& x : lc->second) {
          e2 += x.err2;
          tr += x.trace;
          nees += x.nees;
        }
        const double n = static_cast<double>(lc->second.size());
        am.live_rms_error[name] = std::sqrt(e2 / n);
        am.live_rms_sigma[name] = std::sqrt(tr / n);
        am.live_nees[name] = nees / n;
      }
      if (mr.mode == Mode::kVoInterAnchor && !est.empty())
        am.final_scale_error = std::abs(est.back().S_W_C.scale() / gt_s.back().scale() - 1.0);
    }
    r.agents.push_back(am);
  }
  for (const auto& mr : r.modes) {
    std::vector<Eigen::Vector3d> all_e, all_g;
    for (const auto& [a, est] : mr.incremental) {
      const auto e = positions(est), g = positions(r.gt.at(a));
      all_e.insert(all_e.end(), e.begin(), e.end());
      all_g.insert(all_g.end(), g.begin(), g.end());
    }
    if (auto al = fusion::umeyama(all_e, all_g, false))
      r.joint_ate_se3[modeName(mr.mode)] = fusion::ateRmse(all_e, all_g, *al);
  }
  return r;
}

nlohmann::json toJson(const ReplayResult& r, std::uint64_t seed, const ScenarioConfig& sc) {
  using nlohmann::json;
  json j;
  j["seed"] = seed;
  j["versions"] = {{"covor", COVOR_VERSION},
                   {"ceres", CERES_VERSION_STRING},
                   {"eigen", std::to_string(EIGEN_WORLD_VERSION) + "." +
                                 std::to_string(EIGEN_MAJOR_VERSION) + "." +
                                 std::to_string(EIGEN_MINOR_VERSION)}};
  j["scenario"] = {{"agents", sc.agents},
                   {"monocular", sc.monocular},
                   {"uwb_rate_hz", sc.uwb.rate_hz},
                   {"vo_trajectory", sc.vo_trajectory}};
  json agents = json::array();
  for (const auto& a : r.agents) {
    json ja;
    ja["id"] = a.id;
    ja["keyframes"] = a.keyframes;
    ja["path_m"] = a.path_m;
    ja["ate_m"] = a.ate;
    ja["ate_batch_m"] = a.ate_batch;
    ja["ate_online_m"] = a.ate_online;
    ja["ate_realtime_m"] = a.ate_realtime;
    ja["ate_realtime_initialised_m"] = a.ate_realtime_initialised;
    ja["keyframes_before_initialised"] = a.keyframes_before_initialised;
    ja["ate_se3_m"] = a.ate_se3;
    ja["ate_sim3_m"] = a.ate_sim3;
    ja["rpe10_m"] = a.rpe;
    ja["kitti_relative_error"] = {{"t_pct", a.kitti_t_pct}, {"r_deg_per_100m", a.kitti_r_deg_100m}};
    ja["final_scale_error"] = a.final_scale_error;
    auto vec = [](const std::map<std::string, Eigen::Vector3d>& m) {
      json o = json::object();
      for (const auto& [k, v] : m) o[k] = {v.x(), v.y(), v.z()};
      return o;
    };
    ja["ate_axes_m"] = vec(a.ate_axes);
    if (!a.ate_bound.empty()) {
      ja["ate_bound_m"] = a.ate_bound;
      ja["ate_bound_axes_m"] = vec(a.ate_bound_axes);
      ja["position_nees"] = a.position_nees;
      ja["live_covariance"] = {{"rms_error_m", a.live_rms_error},
                               {"rms_sigma_m", a.live_rms_sigma},
                               {"nees", a.live_nees}};
    }
    ja["availability"] = {{"anchor", a.availability_anchor}, {"peers_at_least", a.availability_peers}};
    agents.push_back(ja);
  }
  j["agents"] = agents;
  j["joint_ate_se3_m"] = r.joint_ate_se3;
  for (const auto& mr : r.modes) {
    if (mr.mode != Mode::kVoInterAnchor) continue;
    j["timing_ms"] = {{"check_fusion_mean", mr.timing.check_fusion_mean_ms},
                      {"fusion_per_keyframe_mean", mr.timing.fusion_per_keyframe_mean_ms},
                      {"check_fusion_p99", mr.timing.check_fusion_p99_ms},
                      {"fusion_per_keyframe_p99", mr.timing.fusion_per_keyframe_p99_ms},
                      {"fusion_update_p99", mr.timing.fusion_update_p99_ms},
                      {"fusion_update_max", mr.timing.fusion_update_max_ms},
                      {"batch_total", mr.timing.batch_total_ms},
                      {"finish", mr.timing.finish_ms},
                      {"bound", mr.timing.bound_ms},
                      {"solves", mr.timing.solves},
                      {"full_solves", mr.timing.full_solves},
                      {"full_solves_total", mr.timing.full_solves_ms},
                      {"lm_iterations", mr.timing.iterations},
                      {"recoveries", mr.timing.recoveries},
                      {"recoveries_total", mr.timing.recoveries_ms},
                      {"bounded_instead_of_whole", mr.timing.bounded_instead_of_whole},
                      {"window_keyframes_mean", mr.timing.window_keyframes_mean},
                      {"keyframes", mr.timing.keyframes}};
  }
  json counters;
  for (const auto& mr : r.modes) {
    if (mr.mode == Mode::kVo) continue;
    const auto& c = mr.counters;
    json rej = json::object();
    for (std::size_t i = 0; i < c.rejected.size(); ++i)
      if (c.rejected[i]) rej[fusion::toString(static_cast<fusion::Reject>(i))] = c.rejected[i];
    counters[modeName(mr.mode)] = {{"keyframes", c.keyframes},     {"inter_ranges", c.inter_ranges},
                                   {"anchor_ranges", c.anchor_ranges}, {"duplicates", c.duplicates},
                                   {"gated", c.gated},             {"rejected", rej}};
  }
  j["counters"] = counters;
  // How the ranges sit at each fused mode's final estimate, per link.
  json links;
  for (const auto& mr : r.modes)
    if (mr.mode != Mode::kVo) links[modeName(mr.mode)] = linkJson(mr.links);
  j["range_residuals"] = links;
  return j;
}

void writeOutputs(const std::string& dir, const ReplayResult& r, const nlohmann::json& report) {
  namespace fs = std::filesystem;
  fs::create_directories(dir);
  auto writeSet = [&](const std::string& sub, const std::map<AgentId, vo::Trajectory>& trajs) {
    fs::create_directories(fs::path(dir) / sub);
    for (const auto& [a, t] : trajs)
      vo::writeTum((fs::path(dir) / sub / ("agent_" + std::to_string(a) + ".tum")).string(), t);
  };
  writeSet("gt", r.gt);
  for (const auto& mr : r.modes) {
    writeSet(modeName(mr.mode), mr.incremental);
    if (!mr.batch.empty()) writeSet(std::string(modeName(mr.mode)) + "_batch", mr.batch);
    if (!mr.online.empty()) writeSet(std::string(modeName(mr.mode)) + "_online", mr.online);
    if (!mr.realtime.empty()) writeSet(std::string(modeName(mr.mode)) + "_realtime", mr.realtime);
    if (!mr.position_cov.empty()) {
      // Per keyframe: time and the standard deviations of the position in G
      // (x, y, z) of the marginal covariance (--bound).
      const fs::path sub = fs::path(dir) / (std::string(modeName(mr.mode)) + "_sigma");
      fs::create_directories(sub);
      for (const auto& [a, covs] : mr.position_cov) {
        const auto& traj = mr.incremental.at(a);
        const fs::path file = sub / ("agent_" + std::to_string(a) + ".txt");
        std::ofstream f(file);
        if (!f) throw std::runtime_error(file.string() + ": cannot write");
        f << "# t sigma_x sigma_y sigma_z [m], position in G\n" << std::setprecision(9);
        for (std::size_t k = 0; k < covs.size() && k < traj.size(); ++k)
          f << traj[k].t << ' ' << std::sqrt(covs[k](0, 0)) << ' ' << std::sqrt(covs[k](1, 1)) << ' '
            << std::sqrt(covs[k](2, 2)) << '\n';
      }
    }
  }
  std::ofstream f(fs::path(dir) / "report.json");
  if (!f) throw std::runtime_error(dir + "/report.json: cannot write");
  f << report.dump(2) << '\n';
}

std::string formatTable(const ReplayResult& r) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(2);
  os << "agent  keyframes  path[m]  anchor%  ATE vo[m]  ATE +inter[m]  ATE +inter+anchor[m]  "
        "(online)  (real-time)  batch[m]  scale err";
  if (!r.agents.empty() && !r.agents.front().ate_bound.empty()) os << "  bound[m]   NEES";
  os << '\n';
  for (const auto& a : r.agents) {
    auto get = [&](const std::map<std::string, double>& m, const char* k) {
      auto it = m.find(k);
      return it == m.end() ? NAN : it->second;
    };
    os << std::setw(5) << a.id << std::setw(11) << a.keyframes << std::setw(9) << a.path_m
       << std::setw(9) << 100.0 * a.availability_anchor << std::setw(11) << get(a.ate, "vo")
       << std::setw(15) << get(a.ate, "vo_inter") << std::setw(22) << get(a.ate, "vo_inter_anchor")
       << std::setw(10) << get(a.ate_online, "vo_inter_anchor") << std::setw(13)
       << get(a.ate_realtime, "vo_inter_anchor") << std::setw(10) << get(a.ate_batch, "vo_inter_anchor") << std::setw(10) << std::setprecision(4)
       << a.final_scale_error << std::setprecision(2);
    if (!a.ate_bound.empty())
      os << std::setw(9) << get(a.ate_bound, "vo_inter_anchor") << std::setw(7)
         << get(a.position_nees, "vo_inter_anchor");
    os << '\n';
  }
  for (const auto& a : r.agents) {
    const auto it = a.ate_realtime_initialised.find("vo_inter_anchor");
    if (it == a.ate_realtime_initialised.end()) continue;
    os << "agent " << a.id << " real-time ATE once its scale was observed: " << it->second << " m ("
       << a.keyframes_before_initialised.at("vo_inter_anchor") << " keyframes before)\n";
  }
  for (const auto& a : r.agents) {
    const auto t = a.kitti_t_pct.find("vo"), rr = a.kitti_r_deg_100m.find("vo");
    if (t == a.kitti_t_pct.end() || rr == a.kitti_r_deg_100m.end()) continue;
    const auto tf = a.kitti_t_pct.find("vo_inter_anchor");
    os << "agent " << a.id << " KITTI relative error (100-800 m segments): VO " << t->second << " %, "
       << rr->second << " deg/100 m";
    if (tf != a.kitti_t_pct.end())
      os << "; fused " << tf->second << " %, " << a.kitti_r_deg_100m.at("vo_inter_anchor") << " deg/100 m";
    os << '\n';
  }
  for (const auto& a : r.agents) {
    const auto it = a.live_nees.find("vo_inter_anchor");
    if (it == a.live_nees.end()) continue;
    os << "agent " << a.id << " real-time: error " << a.live_rms_error.at("vo_inter_anchor")
       << " m RMS, latestCovariance sigma " << a.live_rms_sigma.at("vo_inter_anchor")
       << " m RMS, NEES " << it->second << '\n';
  }
  for (const auto& mr : r.modes) {
    if (mr.mode != Mode::kVoInterAnchor) continue;
    os << std::setprecision(4) << "timing [ms]: CheckFusion mean " << mr.timing.check_fusion_mean_ms
       << " (p99 " << mr.timing.check_fusion_p99_ms << "), DataFusion per keyframe (amortised) "
       << mr.timing.fusion_per_keyframe_mean_ms << " (p99 " << mr.timing.fusion_per_keyframe_p99_ms
       << "), per solve p99 " << mr.timing.fusion_update_p99_ms << " (" << mr.timing.solves
       << " solves, " << mr.timing.full_solves << " of them full (" << mr.timing.full_solves_ms
       << " ms), / " << mr.timing.keyframes
       << " keyframes; " << mr.timing.iterations << " LM iterations; "
       << mr.timing.recoveries << " recoveries (" << mr.timing.recoveries_ms << " ms); "
       << mr.timing.bounded_instead_of_whole << " whole-graph solves bounded; mean window "
       << mr.timing.window_keyframes_mean << " keyframes), end-of-stream solve "
       << mr.timing.finish_ms << ", full batch " << mr.timing.batch_total_ms
       << '\n';
  }
  return os.str();
}

}  // namespace covor::agent
