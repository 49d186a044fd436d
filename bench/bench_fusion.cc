// Fusion cost per keyframe against the number of agents and the graph size.
// Run: build/bench/bench_fusion   (prints a table of per-update cost by graph
// size quartile after the Google Benchmark output).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <map>
#include <memory>
#include <vector>

#include "covor/agent/scenario.h"
#include "covor/fusion/solver.h"

using namespace covor;

namespace {
vo::Trajectory kitti00() {
  return vo::readKitti(COVOR_DATA_DIR "/kitti00/00.txt", COVOR_DATA_DIR "/kitti00/times.txt");
}

struct Run {
  double total_ms = 0;
  std::size_t keyframes = 0, solves = 0;
  std::vector<double> quartile_ms_per_kf;  ///< DataFusion per keyframe in each quarter of the run
  std::vector<std::size_t> quartile_graph;  ///< graph size (keyframes) at the end of each quarter
  /// DataFusion time [ms] and count by kind of update (kindOf), over the run.
  std::vector<double> kind_ms = std::vector<double>(5, 0.0);
  std::vector<std::size_t> kind_n = std::vector<std::size_t>(5, 0);
};

// The kind of an update, for the breakdown: 0 windowed, 1 triggered full,
// 2 re-acquisition or initialisation, 3 local recovery, 4 bounded in place
// of a whole-graph solve (whole_graph_max_keyframes).
constexpr const char* kKindNames[5] = {"window", "full", "reacquire", "recovery", "bounded"};
std::size_t kindOf(const fusion::UpdateStats& st) {
  if (st.bounded_instead_of_whole) return 4;
  if (st.local_recovery) return 3;
  if (st.reacquired > 0) return 2;
  if (st.full) return 1;
  return 0;
}

Run runOnce(const vo::Trajectory& gt, int agents, const fusion::SolverConfig& solver_config = {},
            double* max_update_ms = nullptr) {
  agent::ScenarioConfig sc;
  sc.agents = agents;
  sc.seed = 1;
  sc.anchors = {agent::defaultAnchor()};
  const auto s = agent::buildScenario(gt, sc);
  fusion::SwarmGraph g({}, s.setups, s.anchors);
  fusion::FusionSolver solver(g, solver_config);
  std::size_t nkf = 0;
  for (const auto& e : s.events) nkf += e.kind == agent::Event::Kind::kKeyframe;
  Run r;
  r.quartile_ms_per_kf.assign(4, 0.0);
  r.quartile_graph.assign(4, 0);
  std::vector<std::size_t> q_kf(4, 0);
  for (const auto& e : s.events) {
    agent::feedEvent(g, e);
    if (e.kind != agent::Event::Kind::kKeyframe) continue;
    const auto st = solver.update();
    const std::size_t q = std::min<std::size_t>(3, 4 * r.keyframes / nkf);
    ++r.keyframes;
    ++q_kf[q];
    r.quartile_graph[q] = g.numActiveTotal();
    if (st.solved) {
      if (max_update_ms) *max_update_ms = std::max(*max_update_ms, st.fusion_ms);
      r.total_ms += st.fusion_ms;
      r.quartile_ms_per_kf[q] += st.fusion_ms;
      ++r.solves;
      r.kind_ms[kindOf(st)] += st.fusion_ms;
      ++r.kind_n[kindOf(st)];
    }
  }
  for (int q = 0; q < 4; ++q)
    if (q_kf[static_cast<std::size_t>(q)])
      r.quartile_ms_per_kf[static_cast<std::size_t>(q)] /= static_cast<double>(q_kf[static_cast<std::size_t>(q)]);
  return r;
}

// Arguments: agents, runs. The machine's timing varies by up to 1.5x from
// one run to the next, so the 4-agent case (the target) is run several times
// and its median and minimum are reported; the table shows the median run,
// stored in `medians` (owned by main).
void BM_DataFusionPerKeyframe(benchmark::State& state, const vo::Trajectory& gt,
                              std::map<int, Run>& medians) {
  const int agents = static_cast<int>(state.range(0));
  const auto runs = static_cast<std::size_t>(state.range(1));
  std::vector<Run> all;
  for (auto _ : state)
    for (std::size_t i = 0; i < runs; ++i) all.push_back(runOnce(gt, agents));
  std::sort(all.begin(), all.end(), [](const Run& x, const Run& y) { return x.total_ms < y.total_ms; });
  const Run& median = all[all.size() / 2];
  const auto per_kf = [](const Run& r) { return r.total_ms / static_cast<double>(r.keyframes); };
  state.counters["keyframes"] = static_cast<double>(median.keyframes);
  state.counters["solves"] = static_cast<double>(median.solves);
  state.counters["ms_per_kf"] = per_kf(median);
  state.counters["ms_per_kf_min"] = per_kf(all.front());
  state.counters["ms_per_kf_max"] = per_kf(all.back());
  medians[agents] = median;
}

// A long mission: KITTI-00 driven back and forth `laps` times by 4 agents
// (agent::backAndForth; 10 laps: 13,284 keyframes). Arguments: laps, and
// whole_graph_max_keyframes (-1: the default). The cost per keyframe by
// quarter goes to the table; max_update_ms is the longest single update.
void BM_LongMission(benchmark::State& state, const vo::Trajectory& gt, std::map<std::pair<int, int>, Run>& runs) {
  const int laps = static_cast<int>(state.range(0));
  fusion::SolverConfig cfg;
  if (state.range(1) >= 0) cfg.whole_graph_max_keyframes = static_cast<int>(state.range(1));
  const vo::Trajectory long_gt = agent::backAndForth(gt, laps);
  Run r;
  double max_update_ms = 0;
  for (auto _ : state) r = runOnce(long_gt, 4, cfg, &max_update_ms);
  state.counters["keyframes"] = static_cast<double>(r.keyframes);
  state.counters["ms_per_kf"] = r.total_ms / static_cast<double>(r.keyframes);
  state.counters["max_update_ms"] = max_update_ms;
  runs[{laps, cfg.whole_graph_max_keyframes}] = r;
}

// The covariances at the end of the default 4-agent run (1332 keyframes):
// latestCovariance of agent 1 (what the daemon reports every output period)
// and every keyframe's marginal covariance (covor-replay --bound).
struct EndOfRun {
  agent::Scenario s;
  std::unique_ptr<fusion::SwarmGraph> g;
  std::unique_ptr<fusion::FusionSolver> solver;
};
EndOfRun endOfDefaultRun(const vo::Trajectory& gt) {
  agent::ScenarioConfig sc;
  sc.agents = 4;
  sc.seed = 1;
  sc.anchors = {agent::defaultAnchor()};
  EndOfRun r;
  r.s = agent::buildScenario(gt, sc);
  r.g = std::make_unique<fusion::SwarmGraph>(fusion::GraphConfig{}, r.s.setups, r.s.anchors);
  r.solver = std::make_unique<fusion::FusionSolver>(*r.g, fusion::SolverConfig{});
  for (const auto& e : r.s.events) {
    agent::feedEvent(*r.g, e);
    if (e.kind == agent::Event::Kind::kKeyframe) r.solver->update();
  }
  r.solver->finish();
  return r;
}

void BM_LatestCovariance(benchmark::State& state, const vo::Trajectory& gt) {
  EndOfRun r = endOfDefaultRun(gt);
  for (auto _ : state) benchmark::DoNotOptimize(r.solver->latestCovariance(1));
}

void BM_MarginalCovariancesAll(benchmark::State& state, const vo::Trajectory& gt) {
  EndOfRun r = endOfDefaultRun(gt);
  const auto nodes = r.g->activeNodes();
  for (auto _ : state) benchmark::DoNotOptimize(r.solver->marginalCovariances(nodes));
}

// Inserting keyframes while `pending` ranges wait far in the future (what a
// rogue or confused peer can leave in the buffer): the graph's own cost per
// keyframe, without solves. Ranges wait on agents 1 and 2; keyframes go to
// all four agents in turn.
void BM_AddKeyframeWithPendingRanges(benchmark::State& state) {
  const auto pending = static_cast<std::size_t>(state.range(0));
  std::vector<fusion::AgentSetup> setups;
  for (fusion::AgentId a = 1; a <= 4; ++a) {
    fusion::AgentSetup s;
    s.id = a;
    s.info_prior = fusion::makeInformation(0.01, 0.001, 2.0);
    setups.push_back(s);
  }
  fusion::SwarmGraph g({}, setups, {fusion::Anchor{}});
  for (std::size_t i = 0; i < pending; ++i)
    g.addInterRange({1, 2, 1e6 + static_cast<double>(i) * 1e-3, 10.0, 0.1});
  std::vector<fusion::KeyframeId> next(5, 0);
  fusion::AgentId a = 1;
  for (auto _ : state) {
    fusion::KeyframeMeasurement m;
    m.agent = a;
    m.id = next[a]++;
    m.t = static_cast<double>(m.id);
    m.S_L_Ck = fusion::Sim3d(Eigen::Quaterniond::Identity(),
                             Eigen::Vector3d(static_cast<double>(m.id), 0, 0), 0.0);
    m.info_odom = fusion::makeInformation(0.01, 0.001, 0.01);
    benchmark::DoNotOptimize(g.addKeyframe(m));
    a = a % 4 + 1;
  }
  state.counters["pending"] = static_cast<double>(g.numPending());
}
BENCHMARK(BM_AddKeyframeWithPendingRanges)->Arg(0)->Arg(10'000)->Arg(100'000)->Unit(benchmark::kMicrosecond);

void BM_Sim3ExpLog(benchmark::State& state) {
  fusion::Vec7 xi;
  xi << 0.3, -0.2, 0.1, 0.2, 0.1, -0.3, 0.05;
  for (auto _ : state) {
    auto S = fusion::Sim3d::exp(xi);
    benchmark::DoNotOptimize(xi = S.log());
  }
}
BENCHMARK(BM_Sim3ExpLog);
}  // namespace

int main(int argc, char** argv) {
  // What the benchmarks share lives here, not in globals.
  const vo::Trajectory gt = kitti00();
  std::map<int, Run> medians;
  benchmark::RegisterBenchmark("BM_DataFusionPerKeyframe",
                               [&](benchmark::State& st) { BM_DataFusionPerKeyframe(st, gt, medians); })
      ->Args({4, 7})
      ->Args({8, 1})
      ->Args({16, 1})
      ->Iterations(1)
      ->Unit(benchmark::kMillisecond);
  // Long missions take a while (10 laps: 3-10 s of fusion each, plus the
  // scenario); --benchmark_filter=-BM_LongMission leaves them out.
  std::map<std::pair<int, int>, Run> long_runs;
  benchmark::RegisterBenchmark("BM_LongMission",
                               [&](benchmark::State& st) { BM_LongMission(st, gt, long_runs); })
      ->Args({3, -1})
      ->Args({10, -1})
      ->Args({10, 0})
      ->Iterations(1)
      ->Unit(benchmark::kMillisecond);
  benchmark::RegisterBenchmark("BM_LatestCovariance",
                               [&](benchmark::State& st) { BM_LatestCovariance(st, gt); })
      ->Unit(benchmark::kMillisecond);
  benchmark::RegisterBenchmark("BM_MarginalCovariancesAll",
                               [&](benchmark::State& st) { BM_MarginalCovariancesAll(st, gt); })
      ->Iterations(2)
      ->Unit(benchmark::kMillisecond);
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  if (!medians.empty()) {
    std::printf("\nDataFusion cost per keyframe [ms] by quarter of the run (graph size at its end):\n");
    std::printf("agents  keyframes   Q1            Q2            Q3            Q4\n");
    for (const auto& [a, r] : medians) {
      std::printf("%6d %10zu", a, r.keyframes);
      for (int q = 0; q < 4; ++q)
        std::printf("   %.3f (%5zu)", r.quartile_ms_per_kf[static_cast<std::size_t>(q)],
                    r.quartile_graph[static_cast<std::size_t>(q)]);
      std::printf("\n");
    }
  }
  if (!long_runs.empty()) {
    std::printf("\nLong missions, 4 agents: DataFusion cost per keyframe [ms] by quarter (graph size at its end):\n");
    std::printf("laps  limit  keyframes   Q1            Q2            Q3            Q4\n");
    for (const auto& [key, r] : long_runs) {
      std::printf("%4d %6d %10zu", key.first, key.second, r.keyframes);
      for (int q = 0; q < 4; ++q)
        std::printf("   %.3f (%5zu)", r.quartile_ms_per_kf[static_cast<std::size_t>(q)],
                    r.quartile_graph[static_cast<std::size_t>(q)]);
      std::printf("\n");
    }
    std::printf("\nLong missions: DataFusion time [ms per keyframe of the run] (number of updates) by kind:\n");
    std::printf("laps  limit");
    for (const char* n : kKindNames) std::printf(" %18s", n);
    std::printf("\n");
    for (const auto& [key, r] : long_runs) {
      std::printf("%4d %6d", key.first, key.second);
      for (std::size_t k = 0; k < 5; ++k)
        std::printf("   %7.3f (%6zu)", r.kind_ms[k] / static_cast<double>(r.keyframes), r.kind_n[k]);
      std::printf("\n");
    }
  }
  benchmark::Shutdown();
  return 0;
}
