// End to end on real KITTI-00 ground truth (shortened), plus trajectory I/O
// and configuration errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <fstream>
#include <cmath>
#include <map>
#include <random>
#include <string>

#include <unistd.h>

#include "covor/agent/agent_config.h"
#include "covor/agent/replay.h"
#include "covor/config/json_config.h"
#include "covor/vo/trajectory_io.h"
#include "test_data.h"

using namespace covor;

namespace {
std::string sourceDir() { return test::sourceDir(); }
std::string sharedDir() { return test::sharedDataDir(); }
vo::Trajectory kitti00() {
  return vo::readKitti(sourceDir() + "/data/kitti00/00.txt", sourceDir() + "/data/kitti00/times.txt");
}
// Each keyframe's position error as estimated right after the first update
// that saw it (what the robot knew in real time).
class RealtimeError {
 public:
  explicit RealtimeError(const agent::Scenario& s) {
    for (const auto& e : s.events)
      if (e.kind == agent::Event::Kind::kKeyframe)
        truth_[e.kf.agent].push_back(e.S_G_C_true.translation());
  }
  void record(const fusion::SwarmGraph& g) {
    for (auto& [a, truth] : truth_) {
      const auto tr = g.trajectory(a);
      auto& err = errors_[a];
      for (std::size_t k = err.size(); k < tr.size() && k < truth.size(); ++k)
        err.push_back((tr[k].second.translation() - truth[k]).norm());
    }
  }
  /// The errors of g's estimate as it is now.
  static RealtimeError of(const agent::Scenario& s, const fusion::SwarmGraph& g) {
    RealtimeError r(s);
    r.record(g);
    return r;
  }
  double error(fusion::AgentId a, std::size_t k) const { return errors_.at(a).at(k); }
  double rms() const {
    double se = 0;
    std::size_t n = 0;
    for (const auto& [a, err] : errors_)
      for (double e : err) {
        se += e * e;
        ++n;
      }
    return n ? std::sqrt(se / static_cast<double>(n)) : 0.0;
  }

 private:
  std::map<fusion::AgentId, std::vector<Eigen::Vector3d>> truth_;
  std::map<fusion::AgentId, std::vector<double>> errors_;
};

std::string tmpFile(const std::string& name, const std::string& content) {
  const auto p = std::filesystem::temp_directory_path() / ("covor_test_" + name);
  std::ofstream(p) << content;
  return p.string();
}
}  // namespace

TEST(TrajectoryIo, ReadsKittiWithAndWithoutLabelsAndRoundTripsTum) {
  const auto gt = kitti00();
  ASSERT_EQ(gt.size(), 4541u);
  EXPECT_NEAR(gt.back().t, 470.5816, 1e-3);
  EXPECT_NEAR(vo::pathLength(gt), 3724.0, 5.0);  // SOURCE.md: ~3724 m
  const auto labelled = tmpFile("labelled.txt",
                                "P0: 1 0 0 1 0 1 0 2 0 0 1 3\nP1: 1 0 0 4 0 1 0 5 0 0 1 6\n");
  const auto t = vo::readKitti(labelled);
  ASSERT_EQ(t.size(), 2u);
  EXPECT_NEAR(t[1].S_W_C.translation().z(), 6.0, 1e-12);
  // TUM write/read round trip.
  vo::Trajectory part(gt.begin(), gt.begin() + 50);
  const auto out = (std::filesystem::temp_directory_path() / "covor_test_rt.tum").string();
  vo::writeTum(out, part);
  const auto back = vo::readAny(out);
  ASSERT_EQ(back.size(), part.size());
  for (std::size_t i = 0; i < part.size(); ++i) {
    EXPECT_NEAR(back[i].t, part[i].t, 1e-6);
    EXPECT_LT((back[i].S_W_C.translation() - part[i].S_W_C.translation()).norm(), 1e-5);
    EXPECT_LT(back[i].S_W_C.quat().angularDistance(part[i].S_W_C.quat()), 1e-6);
  }
}

TEST(TrajectoryIo, BadFilesGiveClearErrors) {
  auto expectError = [](const std::string& path, const std::string& needle) {
    try {
      vo::readAny(path);
      ADD_FAILURE() << "no error for " << path;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expectError("/nonexistent/poses.txt", "cannot open");
  // A directory read as nothing ("empty trajectory file"), a device as one
  // endless line.
  expectError(std::filesystem::temp_directory_path().string(), ": a directory, not a file");
  expectError("/dev/zero", "/dev/zero: a device, not a file");
  expectError(tmpFile("short.txt", "1 2 3\n"), "neither TUM");
  expectError(tmpFile("nan.txt", "1 0 0 1 0 1 0 2 0 0 1 x\n"), ":1: not a number");
  expectError(tmpFile("rot.txt", "2 0 0 1 0 1 0 2 0 0 1 3\n"), "not a rotation");
  expectError(tmpFile("tum.txt", "1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n"), ":2: times must increase");
  expectError(tmpFile("empty.txt", "# nothing\n"), "empty");
  EXPECT_THROW(vo::readKitti(sourceDir() + "/data/kitti00/00.txt", tmpFile("times.txt", "0\n0.1\n")),
               std::runtime_error);
}

// config/replay.json documents every key with its default: parsing it must
// give exactly the default-constructed configs, so the file cannot drift.
TEST(Config, ReplayJsonHoldsTheDefaults) {
  const std::string path = sourceDir() + "/config/replay.json";
  const auto j = config::loadJsonFile(path);
  const config::Node root(j, path + ":");
  const fusion::GraphConfig g = config::parseGraphConfig(root.child("graph")), g0;
  EXPECT_EQ(g.max_range, g0.max_range);
  EXPECT_EQ(g.min_sigma, g0.min_sigma);
  EXPECT_EQ(g.max_sigma, g0.max_sigma);
  EXPECT_EQ(g.estimate_bias, g0.estimate_bias);
  EXPECT_EQ(g.bias_prior_mean, g0.bias_prior_mean);
  EXPECT_EQ(g.bias_prior_sigma, g0.bias_prior_sigma);
  EXPECT_EQ(g.max_pending, g0.max_pending);
  EXPECT_EQ(g.max_id_gap, g0.max_id_gap);
  EXPECT_EQ(g.max_abs_time, g0.max_abs_time);
  EXPECT_EQ(g.max_abs_position, g0.max_abs_position);
  EXPECT_EQ(g.max_abs_log_scale, g0.max_abs_log_scale);
  EXPECT_EQ(g.max_information, g0.max_information);
  // Every key the parsers accept is listed, so the file documents them all.
  auto keysOf = [&](const char* section) {
    std::vector<std::string> keys;
    for (const auto& [k, _] : j.at(section).items()) keys.push_back(k);
    std::sort(keys.begin(), keys.end());
    return keys;
  };
  auto sorted = [](std::vector<std::string> v) {
    std::sort(v.begin(), v.end());
    return v;
  };
  EXPECT_EQ(keysOf("graph"), sorted(config::graphConfigKeys()));
  EXPECT_EQ(keysOf("solver"), sorted(config::solverConfigKeys()));
  const fusion::SolverConfig s = config::parseSolverConfig(root.child("solver")), s0;
  EXPECT_EQ(s.loss, s0.loss);
  EXPECT_EQ(s.loss_scale, s0.loss_scale);
  EXPECT_EQ(s.gating, s0.gating);
  EXPECT_EQ(s.gate_chi2, s0.gate_chi2);
  EXPECT_EQ(s.window, s0.window);
  EXPECT_EQ(s.check_chi2, s0.check_chi2);
  EXPECT_EQ(s.max_keyframes_between_solves, s0.max_keyframes_between_solves);
  EXPECT_EQ(s.full_solve_every, s0.full_solve_every);
  EXPECT_EQ(s.max_iterations, s0.max_iterations);
  EXPECT_EQ(s.lm_initial_radius, s0.lm_initial_radius);
  EXPECT_EQ(s.function_tolerance, s0.function_tolerance);
  EXPECT_EQ(s.batch_max_iterations, s0.batch_max_iterations);
  EXPECT_EQ(s.init_min_ranges, s0.init_min_ranges);
  EXPECT_EQ(s.reinit_chi2, s0.reinit_chi2);
  EXPECT_EQ(s.reinit_min_ranges, s0.reinit_min_ranges);
  EXPECT_EQ(s.reinit_cooldown, s0.reinit_cooldown);
  EXPECT_EQ(s.reinit_peer_keyframes, s0.reinit_peer_keyframes);
  EXPECT_EQ(s.max_bridge, s0.max_bridge);
  EXPECT_EQ(s.propagate_chi2, s0.propagate_chi2);
  EXPECT_EQ(s.max_extensions, s0.max_extensions);
  EXPECT_EQ(s.covariance_keyframes, s0.covariance_keyframes);
  EXPECT_EQ(s.finish_fallback_gated, s0.finish_fallback_gated);
  EXPECT_EQ(s.recover_gated, s0.recover_gated);
  EXPECT_EQ(s.recover_cooldown, s0.recover_cooldown);
  EXPECT_EQ(s.recover_ranges, s0.recover_ranges);
  EXPECT_EQ(s.recover_keyframes, s0.recover_keyframes);
  EXPECT_EQ(s.recover_iterations, s0.recover_iterations);
  EXPECT_EQ(s.whole_graph_max_keyframes, s0.whole_graph_max_keyframes);
  const vo::SimulatedVoConfig v0;
  const vo::SimulatedVoConfig v = agent::parseVoNoise(root.child("vo"), vo::SimulatedVoConfig{});
  EXPECT_EQ(v.sigma_rot, v0.sigma_rot);
  EXPECT_EQ(v.sigma_trans_frac, v0.sigma_trans_frac);
  EXPECT_EQ(v.sigma_log_scale, v0.sigma_log_scale);
  EXPECT_EQ(v.sigma_log_scale_stereo, v0.sigma_log_scale_stereo);
}

// toJson is what the swarm fingerprints, so that replicas solving with other
// settings say so: it must hold every key the parser reads, with the value it
// read. Each key in turn is changed in the JSON; the change must come back out
// of toJson, and only that one.
TEST(Config, TheSettingsInEffectHoldEveryKeyWithTheValueRead) {
  auto changed = [](const config::Json& v) -> config::Json {
    if (v.is_boolean()) return !v.get<bool>();
    if (v.is_string()) return v.get<std::string>() == "huber" ? "cauchy" : "huber";
    if (v.is_number_integer()) return v.get<long long>() + 1;
    const double x = v.get<double>();
    return x == 0.0 ? 0.5 : x * 0.75;
  };
  auto check = [&](const char* section, const std::vector<std::string>& keys, auto parse) {
    const config::Json d = parse(config::Json::object());
    std::vector<std::string> got;
    for (const auto& [k, _] : d.items()) got.push_back(k);
    std::vector<std::string> want = keys;
    std::sort(want.begin(), want.end());
    EXPECT_EQ(got, want) << section << ": toJson holds other keys than the parser reads";
    EXPECT_EQ(parse(d), d) << section << ": the defaults do not read back the same";
    for (const auto& k : keys) {
      config::Json j = d;
      j[k] = changed(d.at(k));
      const config::Json back = parse(j);
      EXPECT_EQ(back, j) << section << "/" << k << " set to " << j[k].dump() << " is not what toJson gives";
      EXPECT_NE(back.dump(), d.dump()) << section << "/" << k << " changes nothing in the fingerprinted settings";
    }
  };
  check("graph", config::graphConfigKeys(),
        [](const config::Json& j) { return config::toJson(config::parseGraphConfig(config::Node(j, "graph"))); });
  check("solver", config::solverConfigKeys(),
        [](const config::Json& j) { return config::toJson(config::parseSolverConfig(config::Node(j, "solver"))); });
}

TEST(Config, ErrorsNameTheKeyPath) {
  auto expectError = [](const std::string& text, const std::string& path) {
    const auto j = config::Json::parse(text);
    const config::Node root(j, "cfg");
    try {
      config::parseSolverConfig(root.child("solver"));
      config::parseGraphConfig(root.child("graph"));
      ADD_FAILURE() << "no error for " << text;
    } catch (const config::ConfigError& e) {
      EXPECT_EQ(e.path(), path) << e.what();
    }
  };
  expectError(R"({"solver": {"window": -3}})", "cfg/solver/window");
  expectError(R"({"solver": {"widnow": 3}})", "cfg/solver/widnow");
  expectError(R"({"solver": {"loss": "tukey"}})", "cfg/solver/loss");
  expectError(R"({"graph": {"max_range": "far"}})", "cfg/graph/max_range");
  expectError(R"({"graph": {"estimate_bias": 1}})", "cfg/graph/estimate_bias");
  expectError(R"({"solver": {"reinit_chi2": 0}})", "cfg/solver/reinit_chi2");
  expectError(R"({"solver": {"lm_initial_radius": -1}})", "cfg/solver/lm_initial_radius");
  expectError(R"({"solver": {"function_tolerance": 0.9}})", "cfg/solver/function_tolerance");
  expectError(R"({"solver": {"recover_gated": 2}})", "cfg/solver/recover_gated");
  expectError(R"({"graph": {"max_id_gap": 0}})", "cfg/graph/max_id_gap");
  // A min_sigma above max_sigma's default (50 m): found by fuzzing --print-config.
  expectError(R"({"graph": {"min_sigma": 200}})", "cfg/graph/min_sigma");
  expectError(R"({"graph": {"min_sigma": 2, "max_sigma": 1}})", "cfg/graph/max_sigma");
  EXPECT_THROW(config::loadJsonFile(tmpFile("bad.json", "{\"a\": ")), config::ConfigError);
}

TEST(Config, VoNoiseSection) {
  const auto j = config::Json::parse(
      R"({"vo": {"sigma_rot": [1e-4, 2e-4, 3e-4], "sigma_log_scale": 5e-3}})");
  const config::Node root(j, "cfg");
  const auto c = agent::parseVoNoise(root.child("vo"), {});
  EXPECT_DOUBLE_EQ(c.sigma_rot.y(), 2e-4);
  EXPECT_DOUBLE_EQ(c.sigma_log_scale, 5e-3);
  EXPECT_DOUBLE_EQ(c.sigma_trans_frac, vo::SimulatedVoConfig{}.sigma_trans_frac);
  auto expectError = [](const std::string& text, const std::string& path) {
    const auto jj = config::Json::parse(text);
    try {
      agent::parseVoNoise(config::Node(jj, "cfg").child("vo"), {});
      ADD_FAILURE() << "no error for " << text;
    } catch (const config::ConfigError& e) {
      EXPECT_EQ(e.path(), path) << e.what();
    }
  };
  expectError(R"({"vo": {"sigma_rot": [1e-4, 2e-4]}})", "cfg/vo/sigma_rot");
  expectError(R"({"vo": {"sigma_rot": [1e-4, -2e-4, 1e-4]}})", "cfg/vo/sigma_rot");
  expectError(R"({"vo": {"sigma_log_scale": 2}})", "cfg/vo/sigma_log_scale");
  expectError(R"({"vo": {"sigma_rott": [1, 1, 1]}})", "cfg/vo/sigma_rott");
}

TEST(Replay, FusionBeatsVoAndRecoversScaleOnShortKitti00) {
  // First 1600 frames of KITTI-00 (about 1.3 km), 3 agents, the paper's anchor.
  auto gt = kitti00();
  gt.resize(1600);
  agent::ScenarioConfig sc;
  sc.agents = 3;
  sc.seed = 3;
  std::printf("seed %llu\n", static_cast<unsigned long long>(sc.seed));
  sc.anchors = {agent::defaultAnchor()};
  const auto s = agent::buildScenario(gt, sc);
  agent::ReplayConfig rc;
  rc.bound = true;
  const auto r = agent::runReplay(s, rc, nullptr);
  std::printf("%s", agent::formatTable(r).c_str());
  const auto report = agent::toJson(r, sc.seed, sc);
  double vo_sum = 0, fused_sum = 0;
  for (const auto& a : r.agents) {
    vo_sum += a.ate.at("vo");
    fused_sum += a.ate.at("vo_inter_anchor");
    // Monocular scale recovered from ranges (the fusion started from 1).
    EXPECT_LT(a.final_scale_error, 0.05) << "agent " << a.id;
    // Incremental ends where the canonical batch does.
    EXPECT_NEAR(a.ate.at("vo_inter_anchor"), a.ate_batch.at("vo_inter_anchor"),
                0.2 * a.ate_batch.at("vo_inter_anchor") + 0.1);
    EXPECT_LT(a.ate.at("vo_inter_anchor"), 3.0) << "agent " << a.id;
    // The information bound: finite, and of the size of the actual error
    // (one noise draw: within a factor of 3 either way).
    const double bound = a.ate_bound.at("vo_inter_anchor");
    EXPECT_GT(bound, a.ate.at("vo_inter_anchor") / 3.0) << "agent " << a.id;
    EXPECT_LT(bound, a.ate.at("vo_inter_anchor") * 3.0) << "agent " << a.id;
    EXPECT_GT(a.ate_bound.at("vo_inter"), bound) << "agent " << a.id;  // the anchor adds information
    // KITTI relative error: the fusion removes the monocular scale drift, so the
    // translation error per metre drops; rotation drift is only partly observable.
    EXPECT_LT(a.kitti_t_pct.at("vo_inter_anchor"), a.kitti_t_pct.at("vo")) << "agent " << a.id;
    EXPECT_GT(a.kitti_r_deg_100m.at("vo"), 0.0) << "agent " << a.id;
  }
  // The output directory: report, trajectories per mode, and with the bound
  // one line of position sigmas per keyframe.
  const auto out = std::filesystem::temp_directory_path() / ("covor_replay_test_" + std::to_string(::getpid()));
  agent::writeOutputs(out.string(), r, report);
  for (const auto& a : r.agents) {
    const auto base = "agent_" + std::to_string(a.id);
    for (const char* mode : {"gt", "vo", "vo_inter", "vo_inter_anchor", "vo_inter_anchor_realtime"})
      EXPECT_EQ(vo::readTum((out / mode / (base + ".tum")).string()).size(), a.keyframes) << mode;
    std::ifstream f(out / "vo_inter_anchor_sigma" / (base + ".txt"));
    std::size_t lines = 0;
    for (std::string line; std::getline(f, line);) lines += !line.empty() && line[0] != '#';
    EXPECT_EQ(lines, a.keyframes);
  }
  EXPECT_TRUE(std::filesystem::exists(out / "report.json"));
  std::filesystem::remove_all(out);
  ASSERT_TRUE(report["agents"][0].contains("ate_bound_m"));
  EXPECT_GT(report["agents"][0]["ate_bound_m"]["vo_inter_anchor"].get<double>(), 0.0);
  EXPECT_GT(report["agents"][0]["kitti_relative_error"]["t_pct"]["vo"].get<double>(), 0.0);
  EXPECT_LT(fused_sum, 0.7 * vo_sum);
  // The ranges per link at the fused estimate: every fused range in one link,
  // 3 agent pairs and 3 anchor links, and a spread of the innovations of about
  // the simulated noise (sigma 0.10 m; the multipath random walk adds a little).
  const auto& links = report["range_residuals"]["vo_inter_anchor"];
  ASSERT_EQ(links.size(), 6u) << links.dump();
  std::uint64_t in_links = 0;
  for (const auto& l : links) {
    in_links += l["ranges"].get<std::uint64_t>();
    std::printf("%s: %s ranges, %s gated, innovation mean %+.3f m, std %.3f m, RMS normalised %.2f\n",
                l["link"].get<std::string>().c_str(), l["ranges"].dump().c_str(), l["gated"].dump().c_str(),
                l["mean_m"].get<double>(), l["std_m"].get<double>(), l["rms_normalised"].get<double>());
    if (l["ranges"].get<std::size_t>() - l["gated"].get<std::size_t>() < 20) continue;
    EXPECT_GT(l["std_m"].get<double>(), 0.06) << l["link"];
    EXPECT_LT(l["std_m"].get<double>(), 0.25) << l["link"];
  }
  // All the graph took but those that still wait for a keyframe after their
  // time (a few at the end of each agent's segment).
  const auto& c = report["counters"]["vo_inter_anchor"];
  const auto taken = c["inter_ranges"].get<std::uint64_t>() + c["anchor_ranges"].get<std::uint64_t>();
  EXPECT_LE(in_links, taken);
  EXPECT_GE(in_links + 10, taken);
}

TEST(Replay, WrongScaleRealTrajectoryComesOutMetric) {
  // A "real" odometry file: ground truth with drift noise and a scale of 3.7.
  auto gt = kitti00();
  gt.resize(1200);
  vo::Trajectory fake;
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0, 1);
  fusion::Sim3d S;
  for (std::size_t i = 0; i < gt.size(); ++i) {
    if (i > 0) {
      fusion::Sim3d rel = gt[i - 1].S_W_C.inverse() * gt[i].S_W_C;
      fusion::Vec7 xi = fusion::Vec7::Zero();
      xi.segment<3>(3) = Eigen::Vector3d(n(rng), n(rng), n(rng)) * 2e-4;
      const Eigen::Vector3d t = (rel.translation() + Eigen::Vector3d(n(rng), n(rng), n(rng)) * 0.01) / 3.7;
      S = S * fusion::Sim3d(rel.quat() * fusion::Sim3d::exp(xi).quat(), t, 0.0);
    }
    fake.push_back({gt[i].t, S});
  }
  const auto path = (std::filesystem::temp_directory_path() / "covor_test_fake_vo.txt").string();
  vo::writeKitti(path, fake);
  agent::ScenarioConfig sc;
  sc.agents = 2;
  sc.seed = 5;
  sc.vo_trajectory = path;
  sc.anchors = {agent::defaultAnchor()};
  const auto r = agent::runReplay(agent::buildScenario(gt, sc), {}, nullptr);
  std::printf("%s", agent::formatTable(r).c_str());
  for (const auto& mr : r.modes) {
    if (mr.mode != agent::Mode::kVoInterAnchor) continue;
    for (const auto& [a, traj] : mr.incremental)
      EXPECT_NEAR(traj.back().S_W_C.scale(), 3.7, 0.1) << "agent " << a;
  }
  for (const auto& a : r.agents) EXPECT_LT(a.ate.at("vo_inter_anchor"), 3.0) << "agent " << a.id;
}

namespace {
// The default replay's scenario: whole KITTI-00, 4 agents, the paper's anchor.
agent::Scenario defaultScenario(std::uint64_t seed) {
  agent::ScenarioConfig sc;
  sc.seed = seed;
  std::printf("seed %llu\n", static_cast<unsigned long long>(sc.seed));
  sc.anchors = {agent::defaultAnchor()};
  return agent::buildScenario(kitti00(), sc);
}
}  // namespace

TEST(Replay, ReacquisitionAfterAStretchOutOfRange) {
  // The whole KITTI-00, 4 agents: agents leave the anchor's and each other's
  // range and come back tens of metres off. Without re-acquisition the gate
  // reads their ranges as outliers and the real-time estimate stays off; with
  // it, the error of each keyframe as known at its time is close to the final.
  // The recovery guard is off in both: its re-solve of the recent keyframes
  // would otherwise do part of the re-acquisitions' work (agent 4 without
  // re-acquisition: 17.8 m with the guard off; 7.5 m with it on, measured
  // with function_tolerance 1e-6).
  const auto s = defaultScenario(1);
  agent::ReplayConfig with, without;
  with.run_batch = without.run_batch = false;
  with.solver.recover_gated = without.solver.recover_gated = 0.0;
  without.solver.reinit_chi2 = 1e12;
  const auto r1 = agent::runReplay(s, with, nullptr);
  const auto r0 = agent::runReplay(s, without, nullptr);
  double worst1 = 0, worst0 = 0;
  for (std::size_t i = 0; i < r1.agents.size(); ++i) {
    const double rt1 = r1.agents[i].ate_realtime.at("vo_inter_anchor");
    const double rt0 = r0.agents[i].ate_realtime.at("vo_inter_anchor");
    std::printf("agent %u: real-time ATE %.2f m with re-acquisition, %.2f m without\n",
                r1.agents[i].id, rt1, rt0);
    worst1 = std::max(worst1, rt1);
    worst0 = std::max(worst0, rt0);
  }
  EXPECT_LT(worst1, 10.0);
  EXPECT_LT(worst1, 0.5 * worst0);
}

TEST(Replay, BatchWithBiasStatesEndsWhereTheIncrementalDoes) {
  // Per-link bias states: the canonical batch starts from dead reckoning with
  // unknown monocular scales; its plain initialising pass must not let the
  // biases settle the misfit in a wrong minimum.
  const auto s = defaultScenario(1);
  agent::ReplayConfig rc;
  rc.graph.estimate_bias = true;
  rc.graph.bias_prior_mean = ranging::UwbModelConfig{}.b0;
  rc.graph.bias_prior_sigma = 0.1;
  const auto r = agent::runReplay(s, rc, nullptr);
  std::printf("%s", agent::formatTable(r).c_str());
  for (const auto& a : r.agents) {
    EXPECT_NEAR(a.ate_batch.at("vo_inter_anchor"), a.ate.at("vo_inter_anchor"),
                0.02 * a.ate.at("vo_inter_anchor"))
        << "agent " << a.id;
    EXPECT_LT(a.ate.at("vo_inter_anchor"), 0.5 * a.ate.at("vo")) << "agent " << a.id;
  }
}

TEST(Replay, DefaultRunFusedIsAtMostHalfOfVoAndEqualsTheBatch) {
  // The default replay (what ./scripts/demo's offline counterpart prints):
  // every agent's fused ATE at most half its VO-only ATE, and the incremental
  // end result within 2 % of the canonical batch from dead reckoning.
  const auto s = defaultScenario(1);
  const auto r = agent::runReplay(s, {}, nullptr);
  std::printf("%s", agent::formatTable(r).c_str());
  for (const auto& a : r.agents) {
    const double fused = a.ate.at("vo_inter_anchor");
    EXPECT_LE(fused, 0.5 * a.ate.at("vo")) << "agent " << a.id;
    EXPECT_LT(fused, a.ate.at("vo_inter")) << "agent " << a.id;
    EXPECT_NEAR(a.ate_batch.at("vo_inter_anchor"), fused, 0.02 * fused) << "agent " << a.id;
    EXPECT_LT(a.final_scale_error, 0.1) << "agent " << a.id;
  }
}

TEST(Replay, WorkPerUpdateDoesNotGrowWithTheGraph) {
  // The default 4-agent KITTI-00 run, counted in work rather than time (so the
  // test is deterministic): the keyframes freed by the windowed solves and the
  // LM iterations per keyframe stay as they were in the first quarter of the
  // run while the graph grows fourfold, and no windowed solve frees more than
  // its bound (window or bridge per agent).
  const auto s = defaultScenario(1);
  fusion::SwarmGraph g({}, s.setups, s.anchors);
  const fusion::SolverConfig sc;
  fusion::FusionSolver solver(g, sc);
  std::size_t nkf = 0;
  for (const auto& e : s.events) nkf += e.kind == agent::Event::Kind::kKeyframe;
  std::array<double, 4> freed{}, iterations{};
  std::array<std::size_t, 4> keyframes{};
  std::size_t k = 0, max_window = 0;
  for (const auto& e : s.events) {
    agent::feedEvent(g, e);
    if (e.kind != agent::Event::Kind::kKeyframe) continue;
    const auto st = solver.update();
    const std::size_t q = std::min<std::size_t>(3, 4 * k++ / nkf);
    ++keyframes[q];
    if (!st.solved || st.full) continue;
    freed[q] += static_cast<double>(st.window_keyframes);
    iterations[q] += st.iterations;
    max_window = std::max(max_window, st.window_keyframes);
  }
  for (std::size_t q = 0; q < 4; ++q) {
    freed[q] /= static_cast<double>(keyframes[q]);
    iterations[q] /= static_cast<double>(keyframes[q]);
    std::printf("quarter %zu (graph up to %zu keyframes): %.2f keyframes freed and %.3f LM iterations per keyframe\n",
                q + 1, (q + 1) * nkf / 4, freed[q], iterations[q]);
  }
  std::printf("largest windowed solve: %zu keyframes\n", max_window);
  const double first = std::max(freed[0], freed[1]);
  EXPECT_LT(freed[3], 2.0 * first);
  EXPECT_LT(iterations[3], 2.0 * std::max(iterations[0], iterations[1]));
  EXPECT_LE(max_window, s.setups.size() * static_cast<std::size_t>(sc.max_bridge + sc.window));
}

// Feeds a scenario as a daemon's fusion thread might see it: a quarter of the
// samples up to max_delay events late, updates after up to max_batch events
// (a daemon at 40x real time receives a peer's 0.3 s flush as one burst of
// about 50 events). The schedule's seed picks both. Returns the real-time
// errors; the caller finishes.
RealtimeError feedWithSchedule(const agent::Scenario& s, fusion::SwarmGraph& g,
                               fusion::FusionSolver& solver, int sched) {
  std::mt19937_64 rng(static_cast<std::uint64_t>(sched));
  const std::size_t max_delay = std::array<std::size_t, 3>{40, 120, 300}[static_cast<std::size_t>(sched % 3)];
  const std::size_t max_batch = std::array<std::size_t, 4>{12, 60, 120, 240}[static_cast<std::size_t>(sched % 4)];
  std::vector<std::pair<std::size_t, const agent::Event*>> delayed;  // (deliver at, event)
  std::size_t next_update = 1;
  RealtimeError realtime(s);
  for (std::size_t i = 0; i < s.events.size(); ++i) {
    const auto& e = s.events[i];
    if (rng() % 4 == 0)
      delayed.push_back({i + 1 + rng() % max_delay, &e});  // a late sample
    else
      agent::feedEvent(g, e);
    for (auto it = delayed.begin(); it != delayed.end();)
      if (it->first <= i) {
        agent::feedEvent(g, *it->second);
        it = delayed.erase(it);
      } else {
        ++it;
      }
    if (i + 1 >= next_update) {
      solver.update();
      realtime.record(g);
      next_update = i + 1 + 1 + rng() % max_batch;
    }
  }
  for (const auto& d : delayed) agent::feedEvent(g, *d.second);
  solver.update();
  realtime.record(g);
  return realtime;
}

// Largest position difference between two graphs' estimates of the same keyframes.
double maxDifference(const agent::Scenario& s, const fusion::SwarmGraph& x, const fusion::SwarmGraph& y) {
  double diff = 0;
  for (const auto& a : s.agents) {
    const auto tx = x.trajectory(a.id), ty = y.trajectory(a.id);
    EXPECT_EQ(tx.size(), ty.size());
    for (std::size_t k = 0; k < std::min(tx.size(), ty.size()); ++k)
      diff = std::max(diff, (tx[k].second.translation() - ty[k].second.translation()).norm());
  }
  return diff;
}

TEST(Replay, FinalEstimateIsIndependentOfTheUpdateSchedule) {
  // What each daemon's fusion thread sees differs: samples arrive late and
  // reordered, and updates run on whatever has been queued. Whatever the
  // schedule, the end result must be the same (the replicas of a swarm must
  // agree): bit for bit the canonical solution with the default finish(), and
  // the batch's optimum to 1 cm with the warm one. 3 agents on KITTI-00 (the
  // in-process daemon test's scenario); the schedules' seeds are 1..12.
  agent::ScenarioConfig sc;
  sc.agents = 3;
  sc.seed = 2;
  sc.anchors = {agent::defaultAnchor()};
  const auto s = agent::buildScenario(kitti00(), sc);
  fusion::SwarmGraph ref({}, s.setups, s.anchors), ref_canonical({}, s.setups, s.anchors);
  for (const auto& e : s.events) {
    agent::feedEvent(ref, e);
    agent::feedEvent(ref_canonical, e);
  }
  fusion::FusionSolver(ref, {}).solveBatch({});
  fusion::FusionSolver(ref_canonical, {}).solveCanonical();
  const int schedules = 12;
  double worst = 0, worst_realtime = 0;
  int fallbacks = 0;
  for (int sched = 1; sched <= schedules; ++sched) {
    fusion::SwarmGraph g({}, s.setups, s.anchors);
    fusion::FusionSolver solver(g, {});
    const RealtimeError realtime = feedWithSchedule(s, g, solver, sched);
    // Schedule 4 left two monocular scales collapsed (27 % of the ranges gated
    // after the warm final solve, 268 m off) before the warm finish fell back
    // to the canonical solution in that case.
    const auto fin = solver.finish(fusion::FusionSolver::FinishMode::kWarm);
    fallbacks += fin.canonical_fallback ? 1 : 0;
    const double diff = maxDifference(s, g, ref);
    solver.finish();
    const double canonical_diff = maxDifference(s, g, ref_canonical);
    std::printf("schedule %d: warm finish %.2e m from the batch, default finish %.1e m from the "
                "canonical solution; real-time RMS %.2f m\n",
                sched, diff, canonical_diff, realtime.rms());
    EXPECT_EQ(canonical_diff, 0.0);
    worst = std::max(worst, diff);
    worst_realtime = std::max(worst_realtime, realtime.rms());
  }
  std::printf("%d of %d schedules needed the canonical fallback\n", fallbacks, schedules);
  EXPECT_LT(worst, 0.01);
  // What a robot navigates on. Schedule 4 gave 31.8 m (435 m at worst) while
  // ranges of an uninitialised agent could drag its peers, 16.1 m after that
  // fix; with the recovery guard over the latest ranges the twelve schedules
  // give 6.99-11.19 m (14.6 m at worst with the guard over all ranges).
  EXPECT_LT(worst_realtime, 13.0);
}

TEST(Replay, ReplicasAgreeBitForBitOnKitti02) {
  // KITTI-02 (real ground truth from ../shared, frames 0.1 s apart), 4 agents,
  // seed 1. The batch from dead reckoning starts every monocular scale at
  // once and settles in a wrong basin (16-66 m); the warm finish after other
  // delivery orders ended 3 m from the in-order result in 7 of 8 schedules.
  // The canonical solution replays the measurements in time order: 5-19 m,
  // and the same bit for bit whatever the delivery order.
  const std::string poses = sharedDir() + "/kitti_odometry_gt_poses/poses/02.txt";
  if (!std::filesystem::exists(poses)) {
    if (std::getenv("COVOR_ALLOW_MISSING_DATA")) GTEST_SKIP() << "no " << poses;
    FAIL() << "no " << poses << " (set COVOR_ALLOW_MISSING_DATA=1 to skip)";
  }
  agent::ScenarioConfig sc;
  sc.agents = 4;
  sc.seed = 1;
  sc.anchors = {agent::defaultAnchor()};
  std::printf("scenario seed %llu\n", static_cast<unsigned long long>(sc.seed));
  const auto s = agent::buildScenario(vo::readKitti(poses), sc);
  fusion::SwarmGraph canonical({}, s.setups, s.anchors), batch({}, s.setups, s.anchors);
  for (const auto& e : s.events) {
    agent::feedEvent(canonical, e);
    agent::feedEvent(batch, e);
  }
  fusion::FusionSolver(canonical, {}).solveCanonical();
  fusion::FusionSolver(batch, {}).solveBatch({});
  const RealtimeError err_canonical = RealtimeError::of(s, canonical);
  const RealtimeError err_batch = RealtimeError::of(s, batch);
  std::printf("RMS error over all keyframes: canonical %.2f m, batch from dead reckoning %.2f m\n",
              err_canonical.rms(), err_batch.rms());
  EXPECT_LT(err_canonical.rms(), 0.5 * err_batch.rms());
  for (int sched : {1, 2, 8}) {
    fusion::SwarmGraph g({}, s.setups, s.anchors);
    fusion::FusionSolver solver(g, {});
    feedWithSchedule(s, g, solver, sched);
    solver.finish();
    const double diff = maxDifference(s, g, canonical);
    std::printf("schedule %d: %.1e m from the canonical solution\n", sched, diff);
    EXPECT_EQ(diff, 0.0);
  }
}

// The 3-agent KITTI-00 scenario of the in-process daemon test (seed 2), fed in
// order with an update after every sample; each keyframe's real-time error.
agent::Scenario threeAgents() {
  agent::ScenarioConfig sc;
  sc.agents = 3;
  sc.seed = 2;
  sc.anchors = {agent::defaultAnchor()};
  std::printf("scenario seed %llu\n", static_cast<unsigned long long>(sc.seed));
  return agent::buildScenario(kitti00(), sc);
}
RealtimeError runInOrder(const agent::Scenario& s, const fusion::SolverConfig& cfg,
                         const std::function<void(const fusion::UpdateStats&, const fusion::SwarmGraph&)>&
                             on_update = {}) {
  fusion::SwarmGraph g({}, s.setups, s.anchors);
  fusion::FusionSolver solver(g, cfg);
  RealtimeError realtime(s);
  for (const auto& e : s.events) {
    agent::feedEvent(g, e);
    const fusion::UpdateStats st = solver.update();
    if (on_update) on_update(st, g);
    realtime.record(g);
  }
  return realtime;
}

TEST(Replay, RangesOfAnUninitialisedAgentDoNotDragItsPeers) {
  // Agent 3's monocular scale is still unknown (fewer than init_min_ranges
  // ranges) when its first range to agent 1 arrives, 64 keyframes and 48 m of
  // scale error after its start. A bounded window that held agent 3's older
  // keyframes let that one range pull agent 1 10.9 m off; the recovery guard
  // is off here so that it cannot hide this.
  fusion::SolverConfig cfg;
  cfg.recover_gated = 0.0;
  const RealtimeError realtime = runInOrder(threeAgents(), cfg);
  // Agent 1 from its initialisation (keyframe 20) to a quarter of its run.
  double worst = 0;
  for (std::size_t k = 20; k < 110; ++k) worst = std::max(worst, realtime.error(1, k));
  std::printf("agent 1, keyframes 20-109: worst real-time error %.2f m\n", worst);
  EXPECT_LT(worst, 3.0);
}

TEST(Replay, FreeingPeersOnReacquisitionHelpsAgentsThatDriftTogether) {
  // Late in the run agents 1 and 3 range mostly to each other and drift
  // together; each re-acquisition with the peer held pins the drifted agent
  // to the old error. reinit_peer_keyframes frees the peer's recent
  // keyframes as well. The recovery guard is off here, since its bounded
  // re-solve of the recent keyframes does much the same (next test): with it
  // on, 11.85 m held and 11.48 m with 200 free (function_tolerance 1e-6);
  // off, 15.97 and 11.46 m.
  const auto s = threeAgents();
  auto realtimeRms = [&](int peer_keyframes) {
    fusion::SolverConfig cfg;
    cfg.reinit_peer_keyframes = peer_keyframes;
    cfg.recover_gated = 0.0;
    const double rms = runInOrder(s, cfg).rms();
    std::printf("reinit_peer_keyframes %d, no recovery guard: real-time RMS %.2f m\n", peer_keyframes, rms);
    return rms;
  };
  const double held = realtimeRms(0), freed = realtimeRms(200);
  EXPECT_LT(freed, 12.5);  // 11.46 m, against 15.97 m held
  EXPECT_LT(freed, held - 2.0);
}

TEST(Replay, RecoveryLooksAtRecentRangesAndStaysBounded) {
  // Agents 1 and 3 drift together late in the run (see above) and more and
  // more of their ranges are gated. Counted over all ranges (the guard before)
  // that shows late, and the remedy was the canonical solution, whose work
  // grows with the graph. Over the latest recover_ranges ranges it shows
  // sooner, and the bounded re-solve of the recent keyframes brings the
  // estimate back.
  const auto s = threeAgents();
  struct Outcome {
    double rms = 0;
    int local = 0, canonical = 0;
    std::size_t most_freed = 0;
  };
  auto run = [&](const fusion::SolverConfig& cfg, const char* name) {
    Outcome o;
    o.rms = runInOrder(s, cfg, [&](const fusion::UpdateStats& st, const fusion::SwarmGraph&) {
              if (st.local_recovery) {
                ++o.local;
                o.most_freed = std::max(o.most_freed, st.window_keyframes);
              }
              o.canonical += st.canonical_fallback ? 1 : 0;
            }).rms();
    std::printf("%s: real-time RMS %.2f m, %d bounded and %d canonical re-solves, at most %zu "
                "keyframes free\n", name, o.rms, o.local, o.canonical, o.most_freed);
    return o;
  };
  const fusion::SolverConfig defaults;
  fusion::SolverConfig over_all = defaults, off = defaults;
  over_all.recover_gated = 0.1;  // the guard before: a tenth of all ranges, canonical remedy
  over_all.recover_ranges = 0;
  over_all.recover_keyframes = 0;
  off.recover_gated = 0.0;
  const Outcome now = run(defaults, "latest 150 ranges, bounded re-solve");
  const Outcome before = run(over_all, "all ranges, canonical re-solve");
  const Outcome none = run(off, "no recovery");
  EXPECT_GE(now.local, 1);
  EXPECT_EQ(now.canonical, 0);
  EXPECT_LE(now.most_freed, static_cast<std::size_t>(defaults.recover_keyframes));
  EXPECT_GE(before.canonical, 1);
  // 11.81 m, against 14.53 m with the guard before and 15.97 m without one.
  EXPECT_LT(now.rms, 12.5);
  EXPECT_LT(now.rms, before.rms - 2.0);
  EXPECT_LT(now.rms, none.rms - 3.0);
}

TEST(Scenario, BackAndForthDrivesTheSamePathWithoutJumps) {
  const auto gt = kitti00();
  const auto three = agent::backAndForth(gt, 3);
  ASSERT_EQ(three.size(), 3 * gt.size() - 2);
  EXPECT_EQ(agent::backAndForth(gt, 1).size(), gt.size());
  // Lap 2 runs backwards and ends at the start, lap 3 ends where lap 1 did.
  const std::size_t n = gt.size();
  EXPECT_EQ((three[2 * n - 2].S_W_C.translation() - gt.front().S_W_C.translation()).norm(), 0.0);
  EXPECT_EQ((three.back().S_W_C.translation() - gt.back().S_W_C.translation()).norm(), 0.0);
  double worst_step = 0, shortest_dt = 1e9;
  for (std::size_t i = 1; i < three.size(); ++i) {
    worst_step = std::max(worst_step, (three[i].S_W_C.translation() - three[i - 1].S_W_C.translation()).norm());
    shortest_dt = std::min(shortest_dt, three[i].t - three[i - 1].t);
  }
  double worst_gt_step = 0;
  for (std::size_t i = 1; i < n; ++i)
    worst_gt_step = std::max(worst_gt_step, (gt[i].S_W_C.translation() - gt[i - 1].S_W_C.translation()).norm());
  EXPECT_EQ(worst_step, worst_gt_step);  // no jump at the turns
  EXPECT_GT(shortest_dt, 0.05);          // times go on at about the frame period
}

TEST(Replay, LongMissionsKeepTheRunTimeWorkBounded) {
  // Beyond whole_graph_max_keyframes no run-time update solves the whole
  // graph: an agent's initialisation frees the recent part, and the recovery
  // guard re-solves the last whole_graph_max_keyframes keyframes instead of
  // the canonical solution. A small limit makes the 3-agent run (947
  // keyframes) a long mission; with none (0) the same run solves the whole
  // graph late, so this test can fail.
  const auto s = threeAgents();
  struct Outcome {
    double rms = 0;
    int whole_beyond = 0, bounded = 0;
    std::size_t most_freed_beyond = 0;
  };
  auto run = [&](int limit) {
    fusion::SolverConfig cfg;
    cfg.whole_graph_max_keyframes = limit;
    Outcome o;
    const std::size_t beyond = 200;
    o.rms = runInOrder(s, cfg, [&](const fusion::UpdateStats& st, const fusion::SwarmGraph& g) {
              if (!st.solved || g.numActiveTotal() <= beyond) return;
              o.whole_beyond += st.full || st.canonical_fallback ? 1 : 0;
              o.bounded += st.bounded_instead_of_whole ? 1 : 0;
              o.most_freed_beyond = std::max(o.most_freed_beyond, st.window_keyframes);
            }).rms();
    std::printf("whole_graph_max_keyframes %d: real-time RMS %.2f m; beyond 200 keyframes %d whole-graph "
                "solves, %d bounded instead, at most %zu keyframes free\n",
                limit, o.rms, o.whole_beyond, o.bounded, o.most_freed_beyond);
    return o;
  };
  const Outcome limited = run(200), unlimited = run(0);
  EXPECT_EQ(limited.whole_beyond, 0);
  EXPECT_GE(limited.bounded, 1);
  const fusion::SolverConfig defaults;
  EXPECT_LE(limited.most_freed_beyond, static_cast<std::size_t>(defaults.recover_keyframes + 200));
  EXPECT_GE(unlimited.whole_beyond, 1);
  EXPECT_EQ(unlimited.bounded, 0);
  // The real-time estimate stays as good: 11.81 m either way.
  EXPECT_LT(limited.rms, unlimited.rms + 1.0);

  // The canonical finish keeps the recovery guard beyond the limit (its
  // remedy is bounded there): still a function of the measurements only, bit
  // for bit whatever the delivery schedule, and as accurate.
  fusion::SolverConfig cfg;
  cfg.whole_graph_max_keyframes = 200;
  auto finalRms = [&](const fusion::SwarmGraph& g) { return RealtimeError::of(s, g).rms(); };
  fusion::SwarmGraph in_order({}, s.setups, s.anchors), unlimited_final({}, s.setups, s.anchors);
  for (const auto& e : s.events) {
    agent::feedEvent(in_order, e);
    agent::feedEvent(unlimited_final, e);
  }
  fusion::FusionSolver(in_order, cfg).solveCanonical();
  fusion::FusionSolver(unlimited_final, {}).solveCanonical();
  std::printf("canonical solution: RMS %.2f m with the limit, %.2f m without\n", finalRms(in_order),
              finalRms(unlimited_final));
  EXPECT_LT(finalRms(in_order), finalRms(unlimited_final) + 0.5);
  for (int sched : {3, 4}) {
    fusion::SwarmGraph g({}, s.setups, s.anchors);
    fusion::FusionSolver solver(g, cfg);
    feedWithSchedule(s, g, solver, sched);
    solver.finish();
    const double diff = maxDifference(s, g, in_order);
    std::printf("schedule %d: %.1e m from the canonical solution\n", sched, diff);
    EXPECT_EQ(diff, 0.0);
  }
}

TEST(Replay, ARestartBeyondTheLimitReplaysInOrderWithoutTheWholeGraphFinish) {
  // What a daemon's restart does beyond whole_graph_max_keyframes: the
  // in-order run of the canonical solution without its whole-graph finish.
  // Still a function of the measurements only (here inserted forwards and
  // backwards), cheaper than the canonical solution, and a live estimate as
  // good as the in-order live path's.
  const auto s = threeAgents();
  fusion::SolverConfig cfg;
  cfg.whole_graph_max_keyframes = 200;
  fusion::SwarmGraph forwards({}, s.setups, s.anchors), backwards({}, s.setups, s.anchors),
      canonical({}, s.setups, s.anchors);
  for (const auto& e : s.events) {
    agent::feedEvent(forwards, e);
    agent::feedEvent(canonical, e);
  }
  for (auto it = s.events.rbegin(); it != s.events.rend(); ++it) agent::feedEvent(backwards, *it);
  fusion::FusionSolver fw(forwards, cfg), bw(backwards, cfg), cn(canonical, cfg);
  ASSERT_FALSE(fw.wholeGraphAffordable());
  const auto st_fw = fw.replayInOrder(), st_bw = bw.replayInOrder(), st_cn = cn.solveCanonical();
  EXPECT_TRUE(st_fw.solved);
  EXPECT_FALSE(st_fw.full);
  EXPECT_EQ(st_bw.iterations, st_fw.iterations);
  EXPECT_TRUE(st_cn.full);
  const double diff = maxDifference(s, forwards, backwards);
  auto rms = [&](const fusion::SwarmGraph& g) { return RealtimeError::of(s, g).rms(); };
  // The live path in time order, as the guard sees it at the end.
  const double live = runInOrder(s, cfg).rms();
  std::printf("replayInOrder: %d LM iterations (solveCanonical %d); forwards vs backwards %.1e m; RMS of "
              "every keyframe %.2f m (canonical %.2f m; real-time RMS of the in-order live path %.2f m)\n",
              st_fw.iterations, st_cn.iterations, diff, rms(forwards), rms(canonical), live);
  EXPECT_EQ(diff, 0.0);
  EXPECT_LT(st_fw.iterations, st_cn.iterations);
  EXPECT_LT(rms(forwards), live);
  EXPECT_GT(forwards.counters().inter_ranges + forwards.counters().anchor_ranges, 0u);
}

TEST(Replay, LongSolvesReportProgress) {
  // The daemon feeds the systemd watchdog only while the fusion shows
  // progress; the canonical solution, which replays every measurement
  // (seconds to a minute on long missions), reports each one and every LM
  // iteration.
  const auto s = threeAgents();
  fusion::SwarmGraph g({}, s.setups, s.anchors);
  for (const auto& e : s.events) agent::feedEvent(g, e);
  fusion::FusionSolver solver(g, {});
  std::size_t ticks = 0;
  solver.setProgressCallback([&] { ++ticks; });
  const auto st = solver.solveCanonical();
  std::printf("solveCanonical: %zu progress reports, %d LM iterations, %zu events\n", ticks, st.iterations,
              s.events.size());
  EXPECT_GE(ticks, s.events.size() + static_cast<std::size_t>(st.iterations) / 2);
}

TEST(Replay, RealTimeErrorOnceTheScaleIsObserved) {
  // Before a monocular agent has had init_min_ranges ranges its position is
  // dead reckoning at the prior scale; the replay reports the real-time error
  // from then on separately (what a robot can navigate on, and what the
  // daemon's status.json flags as scale_observed). In the 3-agent scenario
  // agent 3 meets its first peers 80 keyframes after its start.
  agent::ReplayConfig cfg;
  cfg.run_batch = false;
  const auto r = agent::runReplay(threeAgents(), cfg, nullptr);
  for (const auto& a : r.agents) {
    const double all = a.ate_realtime.at("vo_inter_anchor");
    const double observed = a.ate_realtime_initialised.at("vo_inter_anchor");
    const std::size_t before = a.keyframes_before_initialised.at("vo_inter_anchor");
    std::printf("agent %u: real-time ATE %.2f m, %.2f m once its scale was observed (%zu keyframes before)\n",
                a.id, all, observed, before);
    EXPECT_GT(before, 0u);
    EXPECT_LT(before, a.keyframes / 4);
  }
  const auto& a3 = r.agents.at(2);
  EXPECT_GT(a3.ate_realtime.at("vo_inter_anchor"), 10.0);  // 14.67 m
  EXPECT_LT(a3.ate_realtime_initialised.at("vo_inter_anchor"), 6.0);  // 4.69 m
}
