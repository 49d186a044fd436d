// SwarmGraph and FusionSolver: bad input, duplicates, pending buffer,
// insertion-order independence, scale recovery, covariance.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <random>

#include "covor/agent/scenario.h"
#include "covor/fusion/metrics.h"
#include "covor/fusion/range_residuals.h"
#include "covor/fusion/solver.h"
#include "covor/fusion/swarm_graph.h"
#include "synthetic_drive.h"

using namespace covor;
using namespace covor::fusion;

namespace {
constexpr std::uint64_t kSeed = 42;

agent::Scenario smallScenario(bool noisy, int agents = 3) {
  agent::ScenarioConfig sc;
  sc.agents = agents;
  sc.seed = kSeed;
  sc.anchors = {agent::defaultAnchor()};
  sc.anchors[0].p_G_anc = Eigen::Vector3d(60, -10, 0);
  if (!noisy) {
    sc.vo.sigma_rot = Eigen::Vector3d::Constant(1e-5);
    sc.vo.sigma_trans_frac = 1e-4;
    sc.vo.sigma_log_scale = 1e-5;
    sc.uwb.sigma = 1e-3;
    sc.uwb.b0 = sc.uwb.b_angle = sc.uwb.multipath_sigma = 0;
    sc.uwb.nlos_rate = sc.uwb.dropout = 0;
    sc.uwb.reported_sigma = 0.05;
  }
  sc.uwb.rate_hz = 2.0;
  return agent::buildScenario(test::syntheticDrive(), sc);
}

void feed(SwarmGraph& g, const agent::Event& e) { agent::feedEvent(g, e); }

// Feeds every event, with an incremental update after each keyframe.
void replayIncrementally(const agent::Scenario& s, SwarmGraph& g, FusionSolver& solver) {
  for (const auto& e : s.events) {
    feed(g, e);
    if (e.kind == agent::Event::Kind::kKeyframe) solver.update();
  }
}

// Three agents on the synthetic drive with ranges simulated as the fusion
// models them: white, unbiased, sigma as reported, no outliers or dropouts.
agent::Scenario consistentScenario(std::uint64_t seed) {
  agent::ScenarioConfig sc;
  sc.agents = 3;
  sc.seed = seed;
  sc.anchors = {agent::defaultAnchor()};
  sc.anchors[0].p_G_anc = Eigen::Vector3d(60, -10, 0);
  sc.uwb.b0 = sc.uwb.b_dist = sc.uwb.b_angle = sc.uwb.multipath_sigma = 0;
  sc.uwb.nlos_rate = sc.uwb.dropout = 0;
  sc.uwb.sigma = sc.uwb.reported_sigma = 0.1;
  sc.uwb.rate_hz = 1.0;
  return agent::buildScenario(test::syntheticDrive(), sc);
}

std::vector<Sim3d> allEstimates(const SwarmGraph& g) {
  std::vector<Sim3d> out;
  for (AgentId a : g.agentIds())
    for (const auto& [t, S] : g.trajectory(a)) out.push_back(S);
  return out;
}

AgentSetup setup(AgentId id) {
  AgentSetup s;
  s.id = id;
  s.info_prior = makeInformation(0.01, 0.001, 2.0);
  return s;
}

KeyframeMeasurement kf(AgentId a, KeyframeId id, double t, double x) {
  KeyframeMeasurement m;
  m.agent = a;
  m.id = id;
  m.t = t;
  m.S_L_Ck = Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(x, 0, 0), 0.0);
  m.info_odom = makeInformation(0.01, 0.001, 0.01);
  return m;
}
}  // namespace

TEST(SwarmGraph, RejectsBadInputWithReasons) {
  std::printf("seed %llu\n", static_cast<unsigned long long>(kSeed));
  SwarmGraph g({}, {setup(1), setup(2)}, {Anchor{}});
  EXPECT_TRUE(g.addKeyframe(kf(1, 0, 0.0, 0.0)).ok());
  auto r = g.addKeyframe(kf(9, 0, 0.0, 0.0));
  EXPECT_EQ(r.reason, Reject::kUnknownAgent);
  auto bad = kf(1, 1, 1.0, 1.0);
  bad.S_L_Ck = Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(NAN, 0, 0), 0.0);
  EXPECT_EQ(g.addKeyframe(bad).reason, Reject::kNonFinite);
  auto notpd = kf(1, 1, 1.0, 1.0);
  notpd.info_odom(6, 6) = -1;
  EXPECT_EQ(g.addKeyframe(notpd).reason, Reject::kBadCovariance);
  auto inf = kf(1, 1, 1.0, 1.0);
  inf.info_odom(0, 0) = INFINITY;
  EXPECT_EQ(g.addKeyframe(inf).reason, Reject::kNonFinite);
  EXPECT_EQ(g.addKeyframe(kf(1, 1, -1.0, 1.0)).reason, Reject::kOutOfOrder);
  EXPECT_EQ(g.addInterRange({1, 2, 0.5, -3.0, 0.1}).reason, Reject::kBadRange);
  EXPECT_EQ(g.addInterRange({1, 2, 0.5, 1e6, 0.1}).reason, Reject::kBadRange);
  EXPECT_EQ(g.addInterRange({1, 2, 0.5, NAN, 0.1}).reason, Reject::kNonFinite);
  EXPECT_EQ(g.addInterRange({1, 1, 0.5, 3.0, 0.1}).reason, Reject::kSelfRange);
  EXPECT_EQ(g.addInterRange({1, 7, 0.5, 3.0, 0.1}).reason, Reject::kUnknownAgent);
  EXPECT_EQ(g.addInterRange({1, 2, 0.5, 3.0, 0.0}).reason, Reject::kBadSigma);
  EXPECT_EQ(g.addAnchorRange({1, 5, 0.5, 3.0, 0.1}).reason, Reject::kUnknownAnchor);
  EXPECT_EQ(g.addAnchorRange({1, 0, -5.0, 3.0, 0.1}).reason, Reject::kBeforeFirstKeyframe);
  // Finite but absurd (found by tests/fuzz): a log scale of -DBL_MAX made
  // the dead-reckoned estimate NaN and Ceres CHECK-failed (abort); a time of
  // 1e13 s overflows the microsecond key.
  auto tiny = kf(1, 1, 1.0, 1.0);
  tiny.S_L_Ck = Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 1),
                      std::numeric_limits<double>::lowest());
  EXPECT_EQ(g.addKeyframe(tiny).reason, Reject::kOutOfBounds);
  auto far = kf(1, 1, 1.0, 1.0);
  far.S_L_Ck = Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 1e300), 0.0);
  EXPECT_EQ(g.addKeyframe(far).reason, Reject::kOutOfBounds);
  auto sharp = kf(1, 1, 1.0, 1.0);
  sharp.info_odom *= 1e15;
  EXPECT_EQ(g.addKeyframe(sharp).reason, Reject::kOutOfBounds);
  EXPECT_EQ(g.addKeyframe(kf(1, 1, 1e13, 1.0)).reason, Reject::kOutOfBounds);
  EXPECT_EQ(g.addInterRange({1, 2, 1e13, 3.0, 0.1}).reason, Reject::kOutOfBounds);
  EXPECT_EQ(g.addAnchorRange({1, 0, -1e13, 3.0, 0.1}).reason, Reject::kOutOfBounds);
  // Nothing bad entered the graph.
  EXPECT_EQ(g.numActive(1), 1u);
  EXPECT_EQ(g.factors().size(), 1u);
  EXPECT_EQ(g.counters().totalRejected(), 19u);
  // And the graph still works.
  EXPECT_TRUE(g.addKeyframe(kf(1, 1, 1.0, 1.0)).ok());
  EXPECT_EQ(g.numActive(1), 2u);
}

TEST(SwarmGraph, DuplicatesAreIdempotentAndConflictsRejected) {
  SwarmGraph g({}, {setup(1), setup(2)}, {});
  for (int rep = 0; rep < 3; ++rep) {
    g.addKeyframe(kf(1, 0, 0.0, 0.0));
    g.addKeyframe(kf(1, 1, 1.0, 1.0));
    g.addKeyframe(kf(2, 0, 0.0, 5.0));
    g.addKeyframe(kf(2, 1, 1.0, 6.0));
    g.addInterRange({1, 2, 0.5, 5.0, 0.1});
    g.addInterRange({2, 1, 0.5, 5.0, 0.1});  // two-way ranging: the same measurement
  }
  EXPECT_EQ(g.factors().size(), 2u + 2u + 1u);
  EXPECT_EQ(g.counters().duplicates, 1u + 2u * 6u);
  EXPECT_EQ(g.addKeyframe(kf(1, 1, 1.0, 1.5)).reason, Reject::kConflict);
  EXPECT_EQ(g.addInterRange({1, 2, 0.5, 5.5, 0.1}).reason, Reject::kConflict);
  // A quaternion within the accepted tolerance of unit norm is stored
  // normalised; its resend is a duplicate, not a conflict (found by
  // tests/fuzz), and so is the same rotation as -q.
  auto skew = kf(1, 2, 2.0, 2.0);
  skew.S_L_Ck = Sim3d::fromParams(std::array<double, 8>{0, 0.01, 0, 1.0004, 0, 0, 2.0, 0}.data());
  ASSERT_TRUE(g.addKeyframe(skew).ok());
  const auto dups = g.counters().duplicates;
  EXPECT_EQ(g.addKeyframe(skew).status, AddResult::Status::kDuplicate);
  skew.S_L_Ck = Sim3d::fromParams(std::array<double, 8>{0, -0.01, 0, -1.0004, 0, 0, 2.0, 0}.data());
  EXPECT_EQ(g.addKeyframe(skew).status, AddResult::Status::kDuplicate);
  EXPECT_EQ(g.counters().duplicates, dups + 2);
}

TEST(SwarmGraph, CheckSaysWhatAddWouldWithoutChangingAnything) {
  // A random stream of keyframes and ranges, good ones, resends, conflicts,
  // out-of-order and bad values: before each add, check() must give the
  // same verdict (kAccepted standing for "taken": accepted or waiting), and
  // leave the counters and the graph as they were.
  const unsigned seed = 11;
  std::printf("seed %u\n", seed);
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> pick(0, 99), agent(1, 3), id(0, 12);
  SwarmGraph g({}, {setup(1), setup(2), setup(3)}, {Anchor{}});
  std::size_t taken = 0, refused = 0, dups = 0;
  auto same = [&](AddResult c, AddResult a, const char* what) {
    const bool took = a.ok() && a.status != AddResult::Status::kDuplicate;
    if (took) {
      EXPECT_EQ(c.status, AddResult::Status::kAccepted) << what;
      ++taken;
    } else {
      EXPECT_EQ(c.status, a.status) << what;
      EXPECT_EQ(c.reason, a.reason) << what;
      (a.status == AddResult::Status::kDuplicate ? dups : refused)++;
    }
  };
  for (int i = 0; i < 3000; ++i) {
    const std::uint64_t dup_before = g.counters().duplicates, rej_before = g.counters().totalRejected();
    const std::size_t factors_before = g.factors().size(), pending_before = g.numPending();
    const int k = pick(rng);
    const AgentId a = static_cast<AgentId>(agent(rng));
    if (k < 40) {
      const auto n = static_cast<KeyframeId>(id(rng));
      // Mostly the consistent time and position of that id; sometimes another value.
      auto m = kf(a, n, 1.0 * n + (pick(rng) < 10 ? 0.3 : 0.0), 1.0 * n + (pick(rng) < 10 ? 0.5 : 0.0));
      if (pick(rng) < 3) m.info_odom(2, 2) = -1.0;
      const AddResult c = g.check(m);
      EXPECT_EQ(g.counters().duplicates, dup_before);
      EXPECT_EQ(g.counters().totalRejected(), rej_before);
      same(c, g.addKeyframe(m), "keyframe");
    } else if (k < 75) {
      const AgentId b = static_cast<AgentId>(agent(rng));
      const double t = 0.25 * pick(rng) / 4.0 - (pick(rng) < 5 ? 10.0 : 0.0);
      InterRangeMeasurement m{a, b, t, 5.0 + (pick(rng) < 10 ? 0.2 : 0.0), pick(rng) < 3 ? 0.0 : 0.1};
      const AddResult c = g.check(m);
      EXPECT_EQ(g.numPending(), pending_before);
      EXPECT_EQ(g.factors().size(), factors_before);
      same(c, g.addInterRange(m), "inter-agent range");
    } else {
      const double t = 0.25 * pick(rng) / 4.0 - (pick(rng) < 5 ? 10.0 : 0.0);
      AnchorRangeMeasurement m{a, pick(rng) < 3 ? 4u : 0u, t, 20.0 + (pick(rng) < 10 ? 0.2 : 0.0), 0.1};
      const AddResult c = g.check(m);
      EXPECT_EQ(g.numPending(), pending_before);
      same(c, g.addAnchorRange(m), "anchor range");
    }
  }
  std::printf("%zu taken, %zu duplicates, %zu refused\n", taken, dups, refused);
  EXPECT_GT(taken, 100u);
  EXPECT_GT(dups, 100u);
  EXPECT_GT(refused, 100u);
}

TEST(SwarmGraph, EarlyRangesWaitForTheirKeyframes) {
  SwarmGraph g({}, {setup(1), setup(2)}, {Anchor{}});
  // Ranges before the bracketing keyframes exist, and keyframes out of order.
  EXPECT_EQ(g.addInterRange({1, 2, 0.5, 5.0, 0.1}).status, AddResult::Status::kPending);
  EXPECT_EQ(g.addAnchorRange({2, 0, 0.7, 5.0, 0.1}).status, AddResult::Status::kPending);
  g.addKeyframe(kf(1, 1, 1.0, 1.0));  // gap: id 0 missing
  EXPECT_EQ(g.numActive(1), 0u);
  g.addKeyframe(kf(1, 0, 0.0, 0.0));
  EXPECT_EQ(g.numActive(1), 2u);
  g.addKeyframe(kf(2, 0, 0.0, 5.0));
  EXPECT_EQ(g.numPending(), 2u);
  g.addKeyframe(kf(2, 1, 1.0, 6.0));
  EXPECT_EQ(g.numPending(), 0u);
  EXPECT_EQ(g.counters().inter_ranges, 1u);
  EXPECT_EQ(g.counters().anchor_ranges, 1u);
  std::size_t ranges = 0;
  for (const auto& f : g.factors()) ranges += f.is_range;
  EXPECT_EQ(ranges, 2u);

  // A range that waited for an agent's first keyframe and is older than it
  // is rejected when the keyframe comes, as in the other arrival order; it
  // does not wait for ever. Both orders end in the same state.
  auto run = [](bool range_first) {
    auto g2 = std::make_unique<SwarmGraph>(GraphConfig{}, std::vector<AgentSetup>{setup(1), setup(2)},
                                           std::vector<Anchor>{Anchor{}});
    const InterRangeMeasurement early{1, 2, 0.5, 5.0, 0.1};
    const AnchorRangeMeasurement early_anchor{2, 0, 0.5, 5.0, 0.1};
    if (range_first) {
      EXPECT_EQ(g2->addInterRange(early).status, AddResult::Status::kPending);
      EXPECT_EQ(g2->addAnchorRange(early_anchor).status, AddResult::Status::kPending);
    }
    g2->addKeyframe(kf(1, 0, 0.0, 0.0));
    g2->addKeyframe(kf(1, 1, 2.0, 1.0));
    g2->addKeyframe(kf(2, 0, 1.0, 5.0));  // agent 2 starts after the range
    g2->addKeyframe(kf(2, 1, 2.0, 6.0));
    if (!range_first) {
      EXPECT_EQ(g2->addInterRange(early).reason, Reject::kBeforeFirstKeyframe);
      EXPECT_EQ(g2->addAnchorRange(early_anchor).reason, Reject::kBeforeFirstKeyframe);
    }
    EXPECT_EQ(g2->numPending(), 0u) << range_first;
    EXPECT_EQ(g2->counters().inter_ranges + g2->counters().anchor_ranges, 0u) << range_first;
    EXPECT_EQ(g2->counters().rejected[static_cast<std::size_t>(Reject::kBeforeFirstKeyframe)], 2u)
        << range_first;
    EXPECT_TRUE(g2->measurements().inter.empty()) << range_first;
    return g2->factors().size();
  };
  EXPECT_EQ(run(true), run(false));
}

TEST(SwarmGraph, PendingRangesEndTheSameInEveryArrivalOrder) {
  // Ranges that arrive before their keyframes (before one agent's, both
  // agents', or before an agent's first keyframe, then rejected) wait and
  // are resolved when the keyframes come. The state after the whole stream
  // (counters, what still waits, which factors exist) is the same whatever
  // the order. The stream is cut short for agent 3, so that some ranges wait
  // for ever, and agent 1's ranges to agent 3 and to the anchor are also sent
  // in a copy 30 s early as agent 2's, which starts after them: those are
  // rejected, in any order.
  const auto s = smallScenario(true);
  auto events = s.events;
  std::vector<agent::Event> extra;
  for (const auto& e : events) {
    // Copies of agent 1's ranges to agent 3 and to the anchor (distinct keys).
    if (e.kind == agent::Event::Kind::kKeyframe || e.range.agent != 1 || e.range.peer == 2) continue;
    agent::Event early = e;
    early.range.t -= 30.0;
    early.range.agent = 2;
    if (early.range.t < 0) extra.push_back(early);
  }
  events.insert(events.end(), extra.begin(), extra.end());
  // Agent 3's last 50 keyframes never come.
  std::size_t last3 = 0;
  for (std::size_t i = 0; i < events.size(); ++i)
    if (events[i].kind == agent::Event::Kind::kKeyframe && events[i].kf.agent == 3) last3 = i;
  std::size_t dropped = 0;
  for (std::size_t i = last3 + 1; i-- > 0 && dropped < 50;)
    if (events[i].kind == agent::Event::Kind::kKeyframe && events[i].kf.agent == 3) {
      events.erase(events.begin() + static_cast<std::ptrdiff_t>(i));
      ++dropped;
    }
  struct End {
    GraphCounters c;
    std::size_t pending;
    std::vector<FactorKey> keys;
  };
  auto run = [&](const std::vector<agent::Event>& ev) {
    SwarmGraph g({}, s.setups, s.anchors);
    for (const auto& e : ev) {
      feed(g, e);
      EXPECT_TRUE(g.pendingConsistent());
    }
    End end{g.counters(), g.numPending(), {}};
    for (FactorIndex i : g.canonicalOrder()) end.keys.push_back(g.factors()[i].key);
    return end;
  };
  const End ref = run(events);
  EXPECT_GT(ref.pending, 0u);
  EXPECT_GT(ref.c.rejected[static_cast<std::size_t>(Reject::kBeforeFirstKeyframe)], 0u);
  constexpr std::uint64_t kOrderSeed = 11;
  std::printf("seed %llu\n", static_cast<unsigned long long>(kOrderSeed));
  std::mt19937 rng(kOrderSeed);
  for (int trial = 0; trial < 4; ++trial) {
    auto ev = events;
    if (trial == 0) {
      // Every range first, then the keyframes: everything waits.
      std::stable_partition(ev.begin(), ev.end(),
                            [](const agent::Event& e) { return e.kind != agent::Event::Kind::kKeyframe; });
    } else {
      std::shuffle(ev.begin(), ev.end(), rng);
    }
    const End got = run(ev);
    EXPECT_EQ(got.pending, ref.pending) << trial;
    EXPECT_EQ(got.c.inter_ranges, ref.c.inter_ranges) << trial;
    EXPECT_EQ(got.c.anchor_ranges, ref.c.anchor_ranges) << trial;
    for (std::size_t r = 0; r < got.c.rejected.size(); ++r)
      EXPECT_EQ(got.c.rejected[r], ref.c.rejected[r]) << trial << " " << toString(static_cast<Reject>(r));
    EXPECT_TRUE(got.keys == ref.keys) << trial;
  }
}

TEST(SwarmGraph, FarFutureRangesWaitWithoutBlockingTheRest) {
  // A peer floods the buffer with ranges far in the future. They wait (and
  // are counted as pending); the real stream is fused as if they were not
  // there, and a keyframe costs no more (bench_fusion:
  // BM_AddKeyframeWithPendingRanges).
  const auto s = smallScenario(true);
  SwarmGraph clean({}, s.setups, s.anchors), flooded({}, s.setups, s.anchors);
  constexpr std::size_t kFlood = 20'000;
  for (std::size_t i = 0; i < kFlood; ++i) {
    const double t = 1e6 + static_cast<double>(i) * 0.01;
    flooded.addInterRange({1 + static_cast<AgentId>(i % 2), 3, t, 10.0, 0.1});
    flooded.addAnchorRange({1 + static_cast<AgentId>(i % 3), 0, t, 10.0, 0.1});
  }
  EXPECT_EQ(flooded.numPending(), 2 * kFlood);
  for (const auto& e : s.events) {
    feed(clean, e);
    feed(flooded, e);
  }
  EXPECT_EQ(flooded.numPending(), clean.numPending() + 2 * kFlood);
  EXPECT_TRUE(flooded.pendingConsistent());
  ASSERT_EQ(clean.factors().size(), flooded.factors().size());
  for (std::size_t i = 0; i < clean.factors().size(); ++i)
    ASSERT_TRUE(clean.factors()[i].key == flooded.factors()[i].key) << i;
}

TEST(SwarmGraph, BatchIsIndependentOfInsertionOrder) {
  const auto s = smallScenario(true);
  SwarmGraph g1({}, s.setups, s.anchors);
  SwarmGraph g2({}, s.setups, s.anchors);
  for (const auto& e : s.events) feed(g1, e);
  auto shuffled = s.events;
  std::mt19937 rng(kSeed);
  std::shuffle(shuffled.begin(), shuffled.end(), rng);
  for (const auto& e : shuffled) feed(g2, e);
  // Feeding everything twice more changes nothing (idempotent duplicates).
  for (const auto& e : shuffled) feed(g2, e);
  ASSERT_EQ(g1.factors().size(), g2.factors().size());
  FusionSolver s1(g1, {}), s2(g2, {});
  BatchOptions bo;
  bo.max_iterations = 50;
  s1.solveBatch(bo);
  s2.solveBatch(bo);
  const auto e1 = allEstimates(g1), e2 = allEstimates(g2);
  ASSERT_EQ(e1.size(), e2.size());
  double max_diff = 0;
  for (std::size_t i = 0; i < e1.size(); ++i)
    max_diff = std::max(max_diff, (e1[i].matrix() - e2[i].matrix()).cwiseAbs().maxCoeff());
  EXPECT_EQ(max_diff, 0.0) << "replicas must agree bit for bit";
}

TEST(FusionSolver, RecoversMonocularScaleAndPoses) {
  const auto s = smallScenario(false);
  SwarmGraph g({}, s.setups, s.anchors);
  FusionSolver solver(g, {});
  replayIncrementally(s, g, solver);
  const auto fin = solver.finish();
  std::printf("gated %llu, finish iterations %d, ranges %llu + %llu\n",
              static_cast<unsigned long long>(g.counters().gated), fin.iterations,
              static_cast<unsigned long long>(g.counters().inter_ranges),
              static_cast<unsigned long long>(g.counters().anchor_ranges));
  for (const auto& a : s.agents) {
    const auto est = g.trajectory(a.id);
    const auto truth = agent::agentKeyframes(s, a.id);
    ASSERT_EQ(est.size(), truth.size());
    double max_err = 0;
    for (std::size_t i = 0; i < est.size(); ++i)
      max_err = std::max(max_err, (est[i].second.translation() - truth[i].S_G_C_true.translation()).norm());
    const double scale_ratio = est.back().second.scale() / truth.back().S_G_C_true.scale();
    std::printf("agent %u: max position error %.3f m, scale ratio %.4f (initial guess off by %.2fx)\n",
                a.id, max_err, scale_ratio, 1.0 / truth.front().S_G_C_true.scale());
    EXPECT_LT(max_err, 0.1);
    EXPECT_NEAR(scale_ratio, 1.0, 0.002);
  }
}

TEST(FusionSolver, LatestCovarianceIsPositiveDefinite) {
  const auto s = smallScenario(true, 2);
  SwarmGraph g({}, s.setups, s.anchors);
  FusionSolver solver(g, {});
  replayIncrementally(s, g, solver);
  for (const auto& a : s.agents) {
    const auto C = solver.latestCovariance(a.id);
    ASSERT_TRUE(C.has_value());
    EXPECT_TRUE(C->isApprox(C->transpose(), 1e-9));
    Eigen::SelfAdjointEigenSolver<Mat7> es(*C);
    EXPECT_GT(es.eigenvalues().minCoeff(), 0.0);
    // Position uncertainty of a ranged agent is sub-metre.
    EXPECT_LT(std::sqrt(C->block<3, 3>(0, 0).trace()), 5.0);
  }
  EXPECT_FALSE(solver.latestCovariance(99).has_value());
}

TEST(FusionSolver, MarginalCovarianceOfAnOdometryChainGrowsLinearly) {
  // A standing agent (every pose the identity): the left-perturbation
  // covariance of keyframe k is the prior's plus k odometry covariances.
  AgentSetup su = setup(1);
  su.info_prior = makeInformation(1e-3, 1e-4, 1e-3);
  SwarmGraph g({}, {su}, {});
  const int n = 6;
  for (int k = 0; k < n; ++k) ASSERT_TRUE(g.addKeyframe(kf(1, static_cast<KeyframeId>(k), k, 0.0)).ok());
  FusionSolver solver(g, {});
  const auto C = solver.marginalCovariances(g.activeNodes());
  ASSERT_TRUE(C.has_value());
  ASSERT_EQ(C->size(), static_cast<std::size_t>(n));
  const Vec7 prior_var = su.info_prior.diagonal().cwiseInverse();
  const Vec7 odo_var = kf(1, 1, 0, 0).info_odom.diagonal().cwiseInverse();
  for (int k = 0; k < n; ++k) {
    const Vec7 expected = prior_var + k * odo_var;
    for (int i = 0; i < 7; ++i) EXPECT_NEAR((*C)[static_cast<std::size_t>(k)](i, i), expected[i], 1e-6 * expected[i]);
    // At the origin the camera centre's covariance is the translation block.
    const Eigen::Matrix3d P = positionCovariance(Sim3d(), (*C)[static_cast<std::size_t>(k)]);
    EXPECT_NEAR(P.trace(), expected.head<3>().sum(), 1e-6 * expected.head<3>().sum());
  }
  EXPECT_FALSE(solver.marginalCovariances({makeNodeId(1, 99)}).has_value());
  EXPECT_FALSE(solver.marginalCovariances({makeNodeId(7, 0)}).has_value());
  const auto none = solver.marginalCovariances({});
  ASSERT_TRUE(none.has_value());
  EXPECT_TRUE(none->empty());
  // The latest keyframe's covariance is the same as its marginal here (the
  // whole chain is within the covariance window).
  const auto latest = solver.latestCovariance(1);
  ASSERT_TRUE(latest.has_value());
  EXPECT_TRUE(latest->isApprox(C->back(), 1e-6));
}

TEST(Metrics, PositionCovarianceMatchesNumericJacobian) {
  std::mt19937_64 rng(kSeed);
  std::normal_distribution<double> nd;
  const Sim3d S(Eigen::Quaterniond(0.9, 0.1, -0.3, 0.2).normalized(), Eigen::Vector3d(40, -3, 120), 0.4);
  Eigen::Matrix<double, 7, 7> A;
  for (int i = 0; i < 49; ++i) A(i / 7, i % 7) = nd(rng);
  const Mat7 cov = A * A.transpose() * 1e-4;
  Eigen::Matrix<double, 3, 7> J;
  const double h = 1e-6;
  for (int i = 0; i < 7; ++i) {
    const Vec7 d = Vec7::Unit(i) * h;
    J.col(i) = ((Sim3d::exp(d) * S).translation() - (Sim3d::exp(-d) * S).translation()) / (2 * h);
  }
  const Eigen::Matrix3d expected = J * cov * J.transpose();
  EXPECT_TRUE(positionCovariance(S, cov).isApprox(expected, 1e-6));
}

TEST(FusionSolver, CovarianceIsConsistentWithTheErrors) {
  // With ranges simulated as the fusion models them (white, sigma as
  // reported), the normalised squared position error e' P^-1 e of the final
  // estimate averages 3 (its dimension) over keyframes and seeds, and the
  // error is of the size that the marginal covariances predict.
  double nees = 0, sq = 0, var = 0;
  std::size_t count = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const auto s = consistentScenario(seed);
    SwarmGraph g({}, s.setups, s.anchors);
    FusionSolver solver(g, {});
    replayIncrementally(s, g, solver);
    solver.finish();
    const auto nodes = g.activeNodes();
    const auto C = solver.marginalCovariances(nodes);
    ASSERT_TRUE(C.has_value());
    std::map<NodeId, Eigen::Vector3d> truth;
    for (const auto& e : s.events)
      if (e.kind == agent::Event::Kind::kKeyframe)
        truth[makeNodeId(e.kf.agent, e.kf.id)] = e.S_G_C_true.translation();
    for (std::size_t i = 0; i < nodes.size(); ++i) {
      const Sim3d S = *g.estimate(nodeAgent(nodes[i]), nodeKeyframe(nodes[i]));
      const Eigen::Matrix3d P = positionCovariance(S, (*C)[i]);
      const Eigen::Vector3d e = S.translation() - truth.at(nodes[i]);
      nees += e.dot(P.ldlt().solve(e));
      sq += e.squaredNorm();
      var += P.trace();
      ++count;
    }
  }
  const double n = static_cast<double>(count);
  std::printf("seeds 1-6, %zu keyframes: mean NEES %.2f (3 expected), RMSE %.3f m, predicted %.3f m\n",
              count, nees / n, std::sqrt(sq / n), std::sqrt(var / n));
  EXPECT_GT(nees / n, 1.0);
  EXPECT_LT(nees / n, 9.0);
  EXPECT_GT(std::sqrt(sq / n), 0.5 * std::sqrt(var / n));
  EXPECT_LT(std::sqrt(sq / n), 2.0 * std::sqrt(var / n));
}

TEST(FusionSolver, LatestCovarianceIsConsistentWithTheRealTimeError) {
  // What a robot reports about its live pose: the error of each agent's
  // newest keyframe right after its update, normalised by latestCovariance,
  // stays near 3 over keyframes and seeds (consistent ranges as above).
  // Holding everything but the 8-keyframe incremental window constant would
  // claim centimetres where the error is decimetres (NEES in the hundreds).
  auto meanNees = [](int covariance_keyframes) {
    double nees = 0;
    std::size_t count = 0;
    for (std::uint64_t seed = 1; seed <= 4; ++seed) {
      const auto s = consistentScenario(seed);
      SwarmGraph g({}, s.setups, s.anchors);
      SolverConfig cfg;
      cfg.covariance_keyframes = covariance_keyframes;
      FusionSolver solver(g, cfg);
      for (const auto& e : s.events) {
        feed(g, e);
        if (e.kind != agent::Event::Kind::kKeyframe) continue;
        solver.update();
        if (e.kf.id % 10 != 9) continue;
        const auto C = solver.latestCovariance(e.kf.agent);
        EXPECT_TRUE(C.has_value());
        if (!C) continue;
        const Sim3d S = *g.estimate(e.kf.agent, e.kf.id);
        const Eigen::Matrix3d P = positionCovariance(S, *C);
        const Eigen::Vector3d err = S.translation() - e.S_G_C_true.translation();
        nees += err.dot(P.ldlt().solve(err));
        ++count;
      }
    }
    return nees / static_cast<double>(count);
  };
  const double nees = meanNees(SolverConfig{}.covariance_keyframes);
  const double nees_window8 = meanNees(3 * 8);  // 8 per agent
  std::printf("seeds 1-4: mean NEES of the live pose %.2f (3 expected); with an 8-keyframe window %.1f\n",
              nees, nees_window8);
  // Above 3: the real-time estimate is a few windowed LM steps, not the exact
  // MAP of what has arrived, so it is a little worse than its covariance says.
  EXPECT_GT(nees, 1.0);
  EXPECT_LT(nees, 12.0);
  EXPECT_GT(nees_window8, 3.0 * nees);
}

TEST(Metrics, KittiSegmentErrorsKnownAnswers) {
  // A straight 1 km drive, a pose every metre.
  std::vector<Sim3d> gt, scaled, turning;
  const double k = 1e-4;  // rad of extra yaw per metre
  for (int i = 0; i <= 1000; ++i) {
    const double z = static_cast<double>(i);
    gt.emplace_back(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, z), 0.0);
    // 3 % too long everywhere: every segment is 3 % off, rotation exact.
    scaled.emplace_back(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 1.03 * z), 0.0);
    // Heading drifts at k rad/m with the positions exact: angle(E) = k L.
    turning.emplace_back(Eigen::Quaterniond(Eigen::AngleAxisd(k * z, Eigen::Vector3d::UnitY())),
                         Eigen::Vector3d(0, 0, z), 0.0);
  }
  const auto e = kittiSegmentErrors(scaled, gt);
  ASSERT_TRUE(e.has_value());
  EXPECT_NEAR(e->t_rel, 0.03, 1e-9);
  EXPECT_NEAR(e->r_rel_rad_per_m, 0.0, 1e-12);
  // Starts 0..900 for 100 m, ..., 0..200 for 800 m: sum over L of (1001 - L).
  EXPECT_EQ(e->segments, 8u * 1001u - 3600u);
  const auto r = kittiSegmentErrors(turning, gt);
  ASSERT_TRUE(r.has_value());
  EXPECT_NEAR(r->r_rel_rad_per_m, k, 1e-9);
  // Positions agree, but the translation is compared in each start frame.
  EXPECT_GT(r->t_rel, 0.0);
  EXPECT_FALSE(kittiSegmentErrors(gt, gt, {2000.0}).has_value());
  const auto same = kittiSegmentErrors(gt, gt, {100.0}, 10);
  ASSERT_TRUE(same.has_value());
  EXPECT_EQ(same->segments, 91u);
  EXPECT_NEAR(same->t_rel, 0.0, 1e-12);
}

TEST(SwarmGraph, AStormOfBadSamplesChangesNothing) {
  // Every real measurement of a 3-agent run, each followed by corrupted
  // copies of it (the kinds a broken radio, a corrupt file or a rogue peer
  // produce) and by exact duplicates. Every bad copy is rejected with its
  // reason and counted; the estimate, incremental and final, is bit for bit
  // the one of the clean stream.
  constexpr std::uint64_t kStormSeed = 7;
  std::printf("seed %llu\n", static_cast<unsigned long long>(kStormSeed));
  std::mt19937_64 rng(kStormSeed);
  const auto s = smallScenario(true);
  SwarmGraph clean({}, s.setups, s.anchors), storm({}, s.setups, s.anchors);
  FusionSolver solve_clean(clean, {}), solve_storm(storm, {});
  std::array<std::uint64_t, static_cast<std::size_t>(Reject::kCount)> expected{};
  std::uint64_t dups = 0;
  auto expectReject = [&](const AddResult& r, Reject why, const char* what) {
    EXPECT_EQ(r.status, AddResult::Status::kRejected) << what;
    EXPECT_EQ(r.reason, why) << what << ": " << toString(r.reason);
    ++expected[static_cast<std::size_t>(why)];
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (const auto& e : s.events) {
    feed(clean, e);
    const AddResult first = agent::feedEvent(storm, e);
    if (e.kind == agent::Event::Kind::kKeyframe) {
      KeyframeMeasurement m = e.kf;
      const auto pick = rng() % 6;
      if (pick == 0) {
        m.S_L_Ck = Sim3d(m.S_L_Ck.quat(), Eigen::Vector3d(nan, 0, 0), 0.0);
        expectReject(storm.addKeyframe(m), Reject::kNonFinite, "NaN position");
      } else if (pick == 1) {
        m.info_odom(rng() % 7, rng() % 7) = inf;
        expectReject(storm.addKeyframe(m), Reject::kNonFinite, "Inf information");
      } else if (pick == 2 && m.id > 0) {
        m.info_odom(6, 6) = -m.info_odom(6, 6);
        expectReject(storm.addKeyframe(m), Reject::kBadCovariance, "information not PD");
      } else if (pick == 3) {
        m.agent = 1000 + static_cast<AgentId>(rng() % 100);
        expectReject(storm.addKeyframe(m), Reject::kUnknownAgent, "unknown agent");
      } else if (pick == 4) {
        m.S_L_Ck = Sim3d(m.S_L_Ck.quat(), m.S_L_Ck.translation() + Eigen::Vector3d(0.5, 0, 0),
                         std::log(m.S_L_Ck.scale()));
        expectReject(storm.addKeyframe(m), Reject::kConflict, "same keyframe, other pose");
      } else {
        EXPECT_EQ(storm.addKeyframe(m).status, AddResult::Status::kDuplicate);
        ++dups;
      }
      solve_clean.update();
      solve_storm.update();
      continue;
    }
    const bool anchor = e.kind == agent::Event::Kind::kAnchorRange;
    auto add = [&](std::uint32_t peer, double t, double z, double sigma) {
      return anchor ? storm.addAnchorRange({e.range.agent, peer, t, z, sigma})
                    : storm.addInterRange({e.range.agent, peer, t, z, sigma});
    };
    const auto& r = e.range;
    switch (rng() % 7) {
      case 0: expectReject(add(r.peer, r.t, nan, r.sigma), Reject::kNonFinite, "NaN range"); break;
      case 1: expectReject(add(r.peer, r.t, -r.range, r.sigma), Reject::kBadRange, "negative range"); break;
      case 2: expectReject(add(r.peer, r.t, 1e4, r.sigma), Reject::kBadRange, "beyond max range"); break;
      case 3: expectReject(add(r.peer, r.t, r.range, 0.0), Reject::kBadSigma, "zero sigma"); break;
      case 4:
        expectReject(add(500 + r.peer, r.t, r.range, r.sigma),
                     anchor ? Reject::kUnknownAnchor : Reject::kUnknownAgent, "unknown peer");
        break;
      case 5:
        if (first.status == AddResult::Status::kRejected) break;  // nothing to conflict with
        expectReject(add(r.peer, r.t, r.range + 0.7, r.sigma), Reject::kConflict, "same range, other value");
        break;
      default:
        if (first.status == AddResult::Status::kRejected) break;
        EXPECT_EQ(add(r.peer, r.t, r.range, r.sigma).status, AddResult::Status::kDuplicate);
        ++dups;
    }
  }
  // What the clean stream itself had rejected (e.g. ranges beyond max range).
  for (std::size_t i = 0; i < expected.size(); ++i)
    EXPECT_EQ(storm.counters().rejected[i], expected[i] + clean.counters().rejected[i])
        << toString(static_cast<Reject>(i));
  EXPECT_EQ(storm.counters().duplicates, clean.counters().duplicates + dups);
  std::printf("%llu bad samples rejected, %llu duplicates absorbed\n",
              static_cast<unsigned long long>(storm.counters().totalRejected() - clean.counters().totalRejected()),
              static_cast<unsigned long long>(dups));
  ASSERT_EQ(clean.factors().size(), storm.factors().size());
  const auto live_c = allEstimates(clean), live_s = allEstimates(storm);
  ASSERT_EQ(live_c.size(), live_s.size());
  for (std::size_t i = 0; i < live_c.size(); ++i)
    ASSERT_EQ((live_c[i].matrix() - live_s[i].matrix()).cwiseAbs().maxCoeff(), 0.0) << "keyframe " << i;
  solve_clean.finish();
  solve_storm.finish();
  const auto fin_c = allEstimates(clean), fin_s = allEstimates(storm);
  for (std::size_t i = 0; i < fin_c.size(); ++i)
    ASSERT_EQ((fin_c[i].matrix() - fin_s[i].matrix()).cwiseAbs().maxCoeff(), 0.0) << "keyframe " << i;
}

// The ranges at the estimate (fusion/range_residuals.h): the dead-reckoned
// estimate of exact odometry is the truth, so each predicted range is the
// distance of the antennas, worked out by hand here.
TEST(RangeResiduals, PredictedRangesAreTheAntennasDistancesAtTheEstimate) {
  AgentSetup s1 = setup(1), s2 = setup(2);
  s1.l_C_ant = Eigen::Vector3d(0, -0.5, 0);  // 0.5 m above the camera (y down)
  s2.S_G_L = Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 10), 0.0);
  Anchor anc;
  anc.id = 4;
  anc.p_G_anc = Eigen::Vector3d(3, 0, 4);
  anc.cov_p = Eigen::Matrix3d::Identity() * 0.01;
  SwarmGraph g({}, {s1, s2}, {anc});
  for (AgentId a : {1u, 2u}) {
    ASSERT_TRUE(g.addKeyframe(kf(a, 0, 0.0, 0.0)).ok());
    ASSERT_TRUE(g.addKeyframe(kf(a, 1, 1.0, 2.0)).ok());
  }
  ASSERT_EQ(g.addInterRange({2, 1, 0.5, 10.3, 0.1}).status, AddResult::Status::kAccepted);
  ASSERT_EQ(g.addAnchorRange({2, 4, 0.25, 6.4, 0.1}).status, AddResult::Status::kAccepted);
  ASSERT_EQ(g.addAnchorRange({1, 4, 3.0, 6.0, 0.1}).status, AddResult::Status::kPending);  // not fused: not listed
  const auto r = rangeResiduals(g);
  ASSERT_EQ(r.size(), 2u);
  // At t = 0.5 agent 1's antenna is at (1, -0.5, 0), agent 2's at (1, 0, 10).
  EXPECT_EQ(r[0].kind, FactorKind::kInterRange);
  EXPECT_EQ(r[0].a, 1u);
  EXPECT_EQ(r[0].b, 2u);
  EXPECT_DOUBLE_EQ(r[0].t, 0.5);
  EXPECT_NEAR(r[0].predicted, std::sqrt(0.25 + 100.0), 1e-9);
  EXPECT_NEAR(r[0].innovation(), 10.3 - std::sqrt(100.25), 1e-9);
  EXPECT_NEAR(r[0].normalised(), (10.3 - std::sqrt(100.25)) / 0.1, 1e-7);
  EXPECT_EQ(r[0].bias, 0.0);
  // At t = 0.25 agent 2 is at (0.5, 0, 10): 6.5 m from the anchor; the sigma
  // takes the anchor's position variance (0.01 m^2 on each axis).
  EXPECT_EQ(r[1].kind, FactorKind::kAnchorRange);
  EXPECT_EQ(r[1].a, 2u);
  EXPECT_EQ(r[1].b, 4u);
  EXPECT_NEAR(r[1].predicted, 6.5, 1e-9);
  EXPECT_NEAR(r[1].sigma, std::sqrt(0.02), 1e-12);
  EXPECT_NEAR(r[1].normalised(), -0.1 / std::sqrt(0.02), 1e-7);
  const auto links = linkResiduals(r);
  ASSERT_EQ(links.size(), 2u);
  EXPECT_EQ(links[0].ranges, 1u);
  EXPECT_EQ(links[0].used, 1u);
  EXPECT_NEAR(links[0].mean, r[0].innovation(), 1e-12);
  EXPECT_NEAR(links[0].median, r[0].innovation(), 1e-12);
  EXPECT_EQ(links[0].std_dev, 0.0);
  EXPECT_NEAR(links[1].rms_normalised, std::abs(r[1].normalised()), 1e-12);
}

// On a simulated swarm whose UWB has a constant bias of 0.30 m and white
// noise of 0.05 m, the solved links say so: innovations of mean 0.30 m, an
// estimated bias of 0.30 m, and normalised residuals of RMS about 1.
TEST(RangeResiduals, ASimulatedBiasIsWhatTheLinksShowAfterTheSolve) {
  agent::ScenarioConfig sc;
  sc.agents = 3;
  sc.seed = kSeed;
  sc.anchors = {agent::defaultAnchor()};
  sc.anchors[0].p_G_anc = Eigen::Vector3d(60, -10, 0);
  sc.uwb.b0 = 0.30;
  sc.uwb.b_dist = sc.uwb.b_angle = sc.uwb.multipath_sigma = 0;
  sc.uwb.nlos_rate = sc.uwb.dropout = 0;
  sc.uwb.sigma = sc.uwb.reported_sigma = 0.05;
  sc.uwb.rate_hz = 2.0;
  const auto s = agent::buildScenario(test::syntheticDrive(), sc);
  std::printf("seed %llu\n", static_cast<unsigned long long>(kSeed));
  GraphConfig gc;
  gc.estimate_bias = true;
  SwarmGraph g(gc, s.setups, s.anchors);
  FusionSolver solver(g, {});
  replayIncrementally(s, g, solver);
  solver.finish();
  const auto r = rangeResiduals(g);
  EXPECT_EQ(r.size(), g.counters().inter_ranges + g.counters().anchor_ranges - g.numPending());
  std::size_t checked = 0;
  for (const auto& l : linkResiduals(r)) {
    std::printf("link %u-%u%s: %zu ranges, %zu gated, innovation mean %+.3f m, std %.3f m, median %+.3f m; bias "
                "%+.3f m; RMS normalised %.2f\n",
                l.a, l.b, l.kind == FactorKind::kAnchorRange ? " (anchor)" : "", l.ranges, l.gated, l.mean, l.std_dev,
                l.median, l.bias, l.rms_normalised);
    if (l.used < 20) continue;
    EXPECT_NEAR(l.mean, 0.30, 0.05) << l.a << "-" << l.b;
    EXPECT_NEAR(l.bias, 0.30, 0.05) << l.a << "-" << l.b;
    EXPECT_LT(l.std_dev, 0.10) << l.a << "-" << l.b;
    EXPECT_GT(l.rms_normalised, 0.5);
    EXPECT_LT(l.rms_normalised, 2.0);
    ++checked;
  }
  EXPECT_GE(checked, 3u);
}
