// Fuzz target: peers' samples into the swarm graph and its solver.
#include <array>
#include <cmath>
#include <map>
#include <variant>
#include <vector>

#include "covor/fusion/range_residuals.h"
#include "covor/fusion/solver.h"
#include "covor/fusion/swarm_graph.h"
#include "fuzz_input.h"
#include "fuzz_targets.h"

namespace covor::fuzz {
namespace {

using fusion::AddResult;
using fusion::Mat7;
using fusion::Sim3d;

bool finiteSim3(const Sim3d& S) {
  return S.quat().coeffs().allFinite() && S.translation().allFinite() &&
         std::isfinite(S.logScale());
}

struct AgentTrack {
  fusion::KeyframeId next = 0;
  double t = 0.0;
  Sim3d S_L_C;
};

using Sample = std::variant<fusion::KeyframeMeasurement, fusion::InterRangeMeasurement,
                            fusion::AnchorRangeMeasurement>;

}  // namespace

void swarmGraph(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  constexpr int kAgents = 3;
  constexpr fusion::AnchorId kAnchor = 7;
  std::vector<fusion::AgentSetup> setups;
  for (int k = 1; k <= kAgents; ++k) {
    fusion::AgentSetup s;
    s.id = static_cast<fusion::AgentId>(k);
    s.S_G_L = Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(10.0 * (k - 1), 0, 0), 0.0);
    s.l_C_ant = Eigen::Vector3d(0, -1, 0);
    s.info_prior = fusion::makeInformation(0.01, 0.001, 1.0);
    setups.push_back(s);
  }
  fusion::Anchor anchor;
  anchor.id = kAnchor;
  anchor.p_G_anc = Eigen::Vector3d(-50, -10, 150);
  fusion::GraphConfig gc;
  gc.max_pending = 64;  // small, to reach the full buffer
  fusion::SwarmGraph graph(gc, setups, {anchor});
  fusion::SolverConfig sc;
  fusion::FusionSolver solver(graph, sc);

  std::map<fusion::AgentId, AgentTrack> track;
  std::vector<Sample> sent;
  std::array<std::uint64_t, static_cast<std::size_t>(fusion::Reject::kCount)> rejected{};
  auto account = [&](const AddResult& r, const Sample& s) {
    if (r.status == AddResult::Status::kRejected) {
      FUZZ_CHECK(r.reason != fusion::Reject::kCount);
      ++rejected[static_cast<std::size_t>(r.reason)];
    } else {
      FUZZ_CHECK(r.reason == fusion::Reject::kCount);
      sent.push_back(s);
    }
  };
  auto agentId = [&]() -> fusion::AgentId {
    const std::uint8_t b = in.u8();
    if (b < 240) return 1u + b % kAgents;
    return b == 255 ? in.u32() : b - 240u;  // unknown ids (0, 4..14) or any
  };
  auto rangeTime = [&](fusion::AgentId a) {
    const double t = track.count(a) ? track[a].t : 0.0;
    return in.pick(t - 3.0 * in.unit() + 0.5);
  };

  // The costly calls are bounded so that an input runs in milliseconds, not a
  // second (libFuzzer needs many runs): at most 40 updates and 5
  // covariances, and the canonical finish (an update per measurement) for a
  // quarter of the inputs, the warm one otherwise.
  const bool canonical_finish = in.u8() % 4 == 0;
  int updates = 0, covariances = 0;
  for (int op = 0; op < 300 && !in.done(); ++op) {
    const std::uint8_t code = in.u8() % 8;
    if (code <= 2) {
      const fusion::AgentId a = agentId();
      AgentTrack& tr = track[a];
      fusion::KeyframeMeasurement m;
      m.agent = a;
      m.id = tr.next;
      const std::uint8_t jump = in.u8();
      if (jump >= 250) m.id = jump == 255 ? in.u32() : tr.next + (jump - 248u);
      m.t = in.pick(tr.t + 0.1 + in.unit());
      const double yaw = 0.1 * (in.unit() - 0.5);
      // Each read a statement of its own: a function's arguments are evaluated
      // in no set order (gcc and clang differ), and an input found by libFuzzer
      // (clang) must mean the same in the suite (gcc).
      const double side = in.pick(0.0);
      const double ahead = 1.0 + 0.2 * in.unit();
      const Sim3d Z(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY())),
                    Eigen::Vector3d(side, 0.0, ahead), 0.0);
      const Sim3d S = tr.S_L_C * Z;
      Eigen::Quaterniond q = S.quat();
      q.w() = in.pick(q.w());
      Eigen::Vector3d p = S.translation();
      p.z() = in.pick(p.z());
      // Built through the coefficient-preserving path, so that a bad
      // quaternion reaches the graph unnormalised.
      m.S_L_Ck = Sim3d::fromParams(std::array<double, 8>{q.x(), q.y(), q.z(), q.w(), p.x(), p.y(),
                                                         p.z(), in.pick(S.logScale())}
                                       .data());
      m.info_odom = fusion::makeInformation(0.02, 0.002, 0.01);
      const std::uint8_t r = in.u8() % 7, c = in.u8() % 7;
      m.info_odom(r, c) = in.pick(m.info_odom(r, c));
      const AddResult res = graph.addKeyframe(m);
      account(res, m);
      if (res.ok() && res.status != AddResult::Status::kDuplicate && m.id == tr.next) {
        tr.next = m.id + 1;
        tr.t = m.t;
        tr.S_L_C = m.S_L_Ck;
      }
    } else if (code == 3) {
      fusion::InterRangeMeasurement m;
      m.agent_a = agentId();
      m.agent_b = agentId();
      m.t = rangeTime(m.agent_a);
      m.Z_a_b = in.pick(5.0 + 40.0 * in.unit());
      m.sigma = in.pick(0.1);
      account(graph.addInterRange(m), m);
    } else if (code == 4) {
      fusion::AnchorRangeMeasurement m;
      m.agent = agentId();
      m.anchor = in.u8() < 240 ? kAnchor : in.u32();
      m.t = rangeTime(m.agent);
      m.Z_a_anc = in.pick(100.0 + 80.0 * in.unit());
      m.sigma = in.pick(0.15);
      account(graph.addAnchorRange(m), m);
    } else if (code == 5 && !sent.empty()) {
      // An exact repeat of an earlier accepted sample: a duplicate.
      const Sample& s = sent[in.u32() % sent.size()];
      const std::uint64_t dups = graph.counters().duplicates;
      AddResult r;
      if (const auto* k = std::get_if<fusion::KeyframeMeasurement>(&s)) r = graph.addKeyframe(*k);
      if (const auto* i = std::get_if<fusion::InterRangeMeasurement>(&s)) r = graph.addInterRange(*i);
      if (const auto* c = std::get_if<fusion::AnchorRangeMeasurement>(&s)) r = graph.addAnchorRange(*c);
      // Unless it was a range that waited for a first keyframe older than
      // itself and was dropped when that came.
      const bool dropped = r.reason == fusion::Reject::kBeforeFirstKeyframe &&
                           !std::holds_alternative<fusion::KeyframeMeasurement>(s);
      FUZZ_CHECK(r.status == AddResult::Status::kDuplicate || dropped);
      FUZZ_CHECK(graph.counters().duplicates == dups + (dropped ? 0 : 1));
      if (dropped) ++rejected[static_cast<std::size_t>(r.reason)];
    } else if (code == 6 && updates < 40) {
      FUZZ_CHECK(graph.pendingConsistent());
      ++updates;
      solver.update();
    } else if (code == 7 && covariances < 5) {
      ++covariances;
      const auto cov = solver.latestCovariance(1u + in.u8() % kAgents);
      if (cov) {
        FUZZ_CHECK(cov->allFinite());
        FUZZ_CHECK((*cov - cov->transpose()).cwiseAbs().maxCoeff() <=
                   1e-6 * (1.0 + cov->cwiseAbs().maxCoeff()));
      }
    }
  }
  FUZZ_CHECK(graph.pendingConsistent());
  // Every rejection is counted once with its reason; ranges dropped from the
  // pending buffer when a first keyframe arrives are counted then.
  for (std::size_t i = 0; i < rejected.size(); ++i) {
    const bool deferred = i == static_cast<std::size_t>(fusion::Reject::kBeforeFirstKeyframe);
    FUZZ_CHECK(deferred ? graph.counters().rejected[i] >= rejected[i]
                        : graph.counters().rejected[i] == rejected[i]);
  }
  solver.finish(canonical_finish ? fusion::FusionSolver::FinishMode::kCanonical
                                 : fusion::FusionSolver::FinishMode::kWarm);
  // Whatever was accepted, the estimate stays finite.
  for (const auto a : graph.agentIds()) {
    for (const auto& [t, S_G_C] : graph.trajectory(a)) {
      FUZZ_CHECK(std::isfinite(t));
      FUZZ_CHECK(finiteSim3(S_G_C));
    }
  }
  // And so do the ranges set against it, one link each (range_residuals.h).
  const auto residuals = fusion::rangeResiduals(graph);
  FUZZ_CHECK(residuals.size() + graph.numPending() <= graph.counters().inter_ranges + graph.counters().anchor_ranges);
  std::size_t in_links = 0;
  for (const auto& r : residuals)
    FUZZ_CHECK(std::isfinite(r.predicted) && r.predicted >= -1e-6 && r.sigma > 0 && std::isfinite(r.normalised()));
  for (const auto& l : fusion::linkResiduals(residuals)) {
    in_links += l.ranges;
    FUZZ_CHECK(l.used + l.gated == l.ranges && std::isfinite(l.mean) && std::isfinite(l.std_dev) &&
               std::isfinite(l.rms_normalised));
  }
  FUZZ_CHECK(in_links == residuals.size());
}

}  // namespace covor::fuzz
