#include "covor/agent/scenario.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <random>
#include <stdexcept>

#include "covor/net/messages.h"

namespace covor::agent {
namespace {

std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

}  // namespace

fusion::Anchor defaultAnchor() {
  fusion::Anchor a;
  a.id = 0;
  a.p_G_anc = Eigen::Vector3d(-50.0, -10.0, 150.0);
  a.cov_p = Eigen::Matrix3d::Identity() * 0.01 * 0.01;
  return a;
}

vo::Trajectory backAndForth(const vo::Trajectory& gt, int laps) {
  assert(laps >= 1);
  if (laps == 1 || gt.size() < 2) return gt;
  const double period = (gt.back().t - gt.front().t) / static_cast<double>(gt.size() - 1);
  vo::Trajectory out;
  out.reserve(gt.size() + static_cast<std::size_t>(laps - 1) * (gt.size() - 1));
  out.insert(out.end(), gt.begin(), gt.end());
  for (int lap = 1; lap < laps; ++lap) {
    // Each lap starts where the last one ended, so its first pose is not repeated.
    for (std::size_t i = 1; i < gt.size(); ++i) {
      const std::size_t k = lap % 2 == 1 ? gt.size() - 1 - i : i;
      out.push_back({out.back().t + period, gt[k].S_W_C});
    }
  }
  return out;
}

std::vector<AgentTruth> splitTrajectory(const vo::Trajectory& gt, int k) {
  if (k < 1) throw std::invalid_argument("number of agents must be >= 1");
  const std::size_t n = gt.size();
  if (n < 2 * static_cast<std::size_t>(k))
    throw std::invalid_argument("a trajectory of " + std::to_string(n) + " poses is too short for " +
                                std::to_string(k) + " agents (2 poses each)");
  std::vector<AgentTruth> out;
  for (int a = 0; a < k; ++a) {
    const std::size_t b = n * static_cast<std::size_t>(a) / static_cast<std::size_t>(k);
    const std::size_t e = n * static_cast<std::size_t>(a + 1) / static_cast<std::size_t>(k);
    AgentTruth t;
    t.id = static_cast<fusion::AgentId>(a + 1);
    t.first_frame = b;
    t.S_G_L = gt[b].S_W_C;
    for (std::size_t i = b; i < e; ++i) t.gt.push_back({gt[i].t - gt[b].t, gt[i].S_W_C});
    out.push_back(std::move(t));
  }
  return out;
}

Scenario buildScenario(const vo::Trajectory& gt, const ScenarioConfig& config) {
  Scenario s;
  s.agents = splitTrajectory(gt, config.agents);
  s.anchors = config.anchors;

  // Real odometry: the poses the configuration read, or vo_trajectory read here.
  std::shared_ptr<const vo::Trajectory> vo_poses = config.vo_poses;
  if (!vo_poses && !config.vo_trajectory.empty())
    vo_poses = std::make_shared<const vo::Trajectory>(vo::readAny(config.vo_trajectory));
  const vo::Trajectory none;
  const vo::Trajectory& vo_traj = vo_poses ? *vo_poses : none;  // both lvalues: no copy
  if (vo_poses && vo_traj.size() != gt.size())
    throw std::runtime_error(config.vo_trajectory + ": " + std::to_string(vo_traj.size()) +
                             " poses, but the ground truth has " + std::to_string(gt.size()) +
                             " (one VO pose per ground-truth frame is required)");

  std::mt19937_64 scale_rng(splitmix(config.seed ^ 0x5ca1eull));
  std::uniform_real_distribution<double> u(std::log(config.mono_scale_min),
                                           std::log(config.mono_scale_max));
  for (const auto& a : s.agents) {
    vo::SimulatedVoConfig vc = config.vo;
    vc.monocular = config.monocular;
    vc.initial_scale = config.monocular ? std::exp(u(scale_rng)) : 1.0;
    vo::SimulatedVo model(a.id, vc, splitmix(config.seed * 1000003ull + a.id));
    std::vector<Event> kfs;
    for (std::size_t i = 0; i < a.gt.size(); ++i) {
      auto kf = model.process({a.gt[i].t, a.gt[i].S_W_C});
      if (!kf) continue;
      Event e;
      e.kind = Event::Kind::kKeyframe;
      e.t = kf->meas.t;
      e.kf = kf->meas;
      e.S_G_C_true = kf->S_G_C_true;
      if (!vo_traj.empty()) {
        // Real odometry: local frame = the agent's first VO pose; scale unknown.
        const fusion::Sim3d& T0 = vo_traj[a.first_frame].S_W_C;
        e.kf.S_L_Ck = T0.inverse() * vo_traj[a.first_frame + i].S_W_C;
      }
      kfs.push_back(e);
    }
    double lambda0 = vc.initial_scale;
    if (!vo_traj.empty()) {
      // Metres per VO unit over the first keyframes ("scaled with the ground
      // truth at its start"), and the translation information in VO units.
      double d_gt = 0, d_vo = 0;
      for (std::size_t j = 1; j < std::min<std::size_t>(kfs.size(), 20); ++j) {
        d_gt += (kfs[j].S_G_C_true.translation() - kfs[j - 1].S_G_C_true.translation()).norm();
        d_vo += (kfs[j].kf.S_L_Ck.translation() - kfs[j - 1].kf.S_L_Ck.translation()).norm();
      }
      lambda0 = d_vo > 1e-9 ? d_gt / d_vo : 1.0;
      for (std::size_t j = 1; j < kfs.size(); ++j) {
        const double d =
            std::max((kfs[j].S_G_C_true.translation() - kfs[j - 1].S_G_C_true.translation()).norm(),
                     vc.min_sigma_distance);
        kfs[j].kf.info_odom = fusion::makeInformation(
            vc.sigma_trans_frac * d / lambda0, Eigen::Vector3d(vc.sigma_rot * std::sqrt(d)),
            (config.monocular ? vc.sigma_log_scale : vc.sigma_log_scale_stereo) * std::sqrt(d));
      }
      for (auto& e : kfs)
        e.S_G_C_true = fusion::Sim3d(e.S_G_C_true.quat(), e.S_G_C_true.translation(),
                                     std::log(lambda0));
    }
    s.true_initial_scale.push_back(lambda0);
    fusion::AgentSetup setup;
    setup.id = a.id;
    // Monocular: the fusion does not know lambda_0 and starts from 1.
    setup.S_G_L = fusion::Sim3d(a.S_G_L.quat(), a.S_G_L.translation(), 0.0);
    setup.l_C_ant = config.l_C_ant;
    setup.info_prior = fusion::makeInformation(
        config.prior_sigma_trans, config.prior_sigma_rot,
        config.monocular ? config.prior_sigma_log_scale_mono : config.prior_sigma_log_scale_stereo);
    s.setups.push_back(setup);
    s.events.insert(s.events.end(), kfs.begin(), kfs.end());
  }

  // Ranging epochs on the common swarm clock.
  ranging::UwbSimulator uwb(config.uwb, splitmix(config.seed ^ 0x0b1ull));
  double t_end = 0;
  for (const auto& a : s.agents) t_end = std::max(t_end, a.gt.back().t);
  const double dt = 1.0 / config.uwb.rate_hz;
  auto push = [&s](Event::Kind kind, double t, const std::optional<ranging::RangeSample>& r) {
    if (!r) return;
    Event e;
    e.kind = kind;
    e.t = t;
    e.range = *r;
    s.events.push_back(e);
  };
  for (std::size_t n = 1;; ++n) {
    const double t = static_cast<double>(n) * dt;
    if (t > t_end) break;
    std::vector<std::optional<Eigen::Vector3d>> p(s.agents.size());
    for (std::size_t i = 0; i < s.agents.size(); ++i) {
      const auto& g = s.agents[i].gt;
      if (t < g.front().t || t > g.back().t) continue;
      p[i] = vo::interpolate(g, t) * config.l_C_ant;
    }
    for (std::size_t i = 0; i < s.agents.size(); ++i) {
      if (!p[i]) continue;
      for (std::size_t j = i + 1; j < s.agents.size(); ++j) {
        if (!p[j]) continue;
        push(Event::Kind::kInterRange, t,
             uwb.measure(s.agents[i].id, ranging::RangeSample::PeerKind::kAgent, s.agents[j].id,
                         t, *p[i], *p[j], config.up_G));
      }
      for (const auto& anc : s.anchors) {
        push(Event::Kind::kAnchorRange, t,
             uwb.measure(s.agents[i].id, ranging::RangeSample::PeerKind::kAnchor, anc.id, t, *p[i],
                         anc.p_G_anc, config.up_G));
      }
    }
  }
  // Clocks that are off stamp what their robot measures off by as much.
  for (auto& e : s.events) {
    const fusion::AgentId by = e.kind == Event::Kind::kKeyframe ? e.kf.agent : e.range.agent;
    const auto off = config.clock_offset_s.find(by);
    if (off == config.clock_offset_s.end()) continue;
    e.t += off->second;
    if (e.kind == Event::Kind::kKeyframe)
      e.kf.t += off->second;
    else
      e.range.t += off->second;
  }
  std::stable_sort(s.events.begin(), s.events.end(), [](const Event& x, const Event& y) {
    if (x.t != y.t) return x.t < y.t;
    return x.kind == Event::Kind::kKeyframe && y.kind != Event::Kind::kKeyframe;
  });
  return s;
}

fusion::AddResult feedEvent(fusion::SwarmGraph& graph, const Event& e, bool anchors, bool wire_form) {
  switch (e.kind) {
    case Event::Kind::kKeyframe: return graph.addKeyframe(wire_form ? net::quantise(e.kf) : e.kf);
    case Event::Kind::kInterRange: {
      const fusion::InterRangeMeasurement m{e.range.agent, e.range.peer, e.range.t, e.range.range, e.range.sigma};
      return graph.addInterRange(wire_form ? net::quantise(m) : m);
    }
    case Event::Kind::kAnchorRange: {
      if (!anchors) break;
      const fusion::AnchorRangeMeasurement m{e.range.agent, e.range.peer, e.range.t, e.range.range, e.range.sigma};
      return graph.addAnchorRange(wire_form ? net::quantise(m) : m);
    }
  }
  return {};
}

std::vector<Event> agentKeyframes(const Scenario& s, fusion::AgentId a) {
  std::vector<Event> out;
  for (const auto& e : s.events)
    if (e.kind == Event::Kind::kKeyframe && e.kf.agent == a) out.push_back(e);
  return out;
}

std::vector<Event> trajectoryKeyframes(const vo::Trajectory& traj, fusion::AgentId agent,
                                       const vo::KeyframePolicy& policy) {
  std::vector<Event> out;
  if (traj.empty()) return out;
  fusion::KeyframeId id = 0;
  const fusion::Sim3d T0inv = traj.front().S_W_C.inverse();
  for (std::size_t i = 0; i < traj.size(); ++i) {
    if (i > 0 && !vo::isKeyframe(policy, out.back().S_G_C_true, out.back().t + traj.front().t, traj[i].S_W_C,
                                 traj[i].t))
      continue;
    Event e;
    e.t = traj[i].t - traj.front().t;
    e.kf.agent = agent;
    e.kf.id = id++;
    e.kf.t = e.t;
    e.kf.S_L_Ck = T0inv * traj[i].S_W_C;
    e.kf.info_odom = fusion::makeInformation(0.03, 1e-3, 3e-3);
    e.S_G_C_true = traj[i].S_W_C;  // the policy's reference only
    out.push_back(e);
  }
  return out;
}

}  // namespace covor::agent
