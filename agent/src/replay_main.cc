// covor-replay: the offline 4-agent reproduction (and any KITTI/TUM ground truth).
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "covor/agent/agent_config.h"
#include "covor/agent/ceres_log.h"
#include "covor/agent/replay.h"
#include "covor/config/cli.h"
#include "covor/config/json_config.h"

extern char** environ;  // posix_spawn's environment

namespace {
// Runs argv[0] with these arguments and waits: its exit code, or -1. No shell,
// so that a path with quotes or spaces stays one argument.
int runProgram(const std::vector<std::string>& argv) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = 0;
  if (posix_spawn(&pid, args[0], nullptr, nullptr, args.data(), environ) != 0) return -1;
  int status = 0;
  while (waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

const char* kUsage = R"(usage: covor-replay [options]
Runs VO only, VO + inter-agent ranges and VO + inter-agent + anchor ranges on
a ground-truth trajectory split among agents, and reports ATE, availability
and timing. Without arguments: the embedded KITTI-00, 4 agents, 1 anchor.

  --gt FILE            ground truth (KITTI poses or TUM); default: embedded KITTI-00
  --times FILE         KITTI times.txt for --gt (default: next to --gt)
  --agents K           number of agents (default 4)
  --laps N             a long mission: the ground truth driven N times, every
                       other lap backwards along the same path (default 1)
  --seed N             random seed (default 1)
  --out DIR            output directory (default out/replay)
  --stereo             stereo VO model (scale ~1, small drift); default monocular
  --vo-trajectory FILE real VO/SLAM trajectory (KITTI or TUM, one pose per gt frame)
  --uwb-rate HZ        ranging epochs per second (default 1)
  --clock-offset K:S   agent K's clock is S seconds off: its keyframes and the
                       ranges it measures are stamped S late (S < 0: early);
                       repeatable (docs/clocks.md)
  --no-anchor          no anchor (the third mode then equals the second)
  --config FILE        JSON with "graph", "solver" and "vo" sections (see config/replay.json)
  --uwb-model FILE     simulate ranges with a model fitted by covor-uwb-fit
                       (e.g. config/uwb_model_lias_mid.json)
  --bound              also report the information bound of the fused estimate:
                       the ATE an efficient estimator has in expectation on these
                       measurements (from the marginal covariances), and NEES
  --no-plot            do not call scripts/plot_replay.py
  --quiet              no progress
  -h, --help           this text
)";

std::string defaultDataDir() {
  namespace fs = std::filesystem;
  for (const char* d : {COVOR_DATA_DIR, COVOR_INSTALLED_DATA_DIR})
    if (fs::exists(fs::path(d) / "kitti00" / "00.txt")) return d;
  return COVOR_DATA_DIR;
}

}  // namespace

int main(int argc, char** argv) {
  auto log = spdlog::stderr_color_mt("replay");
  const covor::agent::CeresLogRoute ceres_log(
      std::make_shared<spdlog::logger>("replay.ceres", log->sinks().begin(), log->sinks().end()));
  using namespace covor;
  std::string gt_path, times_path, out = "out/replay", config_path, uwb_model;
  agent::ScenarioConfig sc;
  bool plot = true, quiet = false, anchor = true, bound = false;
  int laps = 1;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto next = [&]() -> std::string {
        if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
        return argv[++i];
      };
      // A number in [lo, hi]; with `whole`, a whole one (a count, a seed).
      auto num = [&](double lo, double hi, bool whole = false) {
        const std::string v = next();
        const auto x = config::parseNumberIn(v.c_str(), lo, hi, whole);
        if (!x)
          throw std::invalid_argument(fmt::format("{}: expected {} in [{:g}, {:g}], got '{}'", a,
                                                  whole ? "a whole number" : "a number", lo, hi, v));
        return *x;
      };
      if (a == "-h" || a == "--help") {
        std::cout << kUsage;
        return 0;
      } else if (a == "--gt") {
        gt_path = next();
      } else if (a == "--times") {
        times_path = next();
      } else if (a == "--laps") {
        laps = static_cast<int>(num(1, 1000, true));
      } else if (a == "--agents") {
        sc.agents = static_cast<int>(num(1, 64, true));
      } else if (a == "--seed") {
        sc.seed = static_cast<std::uint64_t>(num(0, 1e15, true));
      } else if (a == "--out") {
        out = next();
      } else if (a == "--stereo") {
        sc.monocular = false;
      } else if (a == "--vo-trajectory") {
        sc.vo_trajectory = next();
      } else if (a == "--uwb-rate") {
        sc.uwb.rate_hz = num(0.01, 100);
      } else if (a == "--clock-offset") {
        const std::string v = next();
        const auto colon = v.find(':');
        std::size_t p1 = 0, p2 = 0;
        int k = 0;
        double off_s = 0;
        try {
          k = std::stoi(v.substr(0, colon), &p1);
          off_s = std::stod(v.substr(colon + 1), &p2);
        } catch (...) {
          p1 = 0;
        }
        if (colon == std::string::npos || p1 != colon || p2 != v.size() - colon - 1 || k < 1 || !(std::abs(off_s) <= 1e4))
          throw std::invalid_argument("--clock-offset: expected AGENT:SECONDS, got '" + v + "'");
        sc.clock_offset_s[static_cast<fusion::AgentId>(k)] = off_s;
      } else if (a == "--no-anchor") {
        anchor = false;
      } else if (a == "--config") {
        config_path = next();
      } else if (a == "--uwb-model") {
        uwb_model = next();
      } else if (a == "--bound") {
        bound = true;
      } else if (a == "--no-plot") {
        plot = false;
      } else if (a == "--quiet") {
        quiet = true;
      } else {
        throw std::invalid_argument("unknown option '" + a + "' (see --help)");
      }
    }
    for (const auto& [k, off] : sc.clock_offset_s)
      if (static_cast<int>(k) > sc.agents)
        throw std::invalid_argument("--clock-offset: agent " + std::to_string(k) + " is not in a swarm of " +
                                    std::to_string(sc.agents));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-replay: %s\n", e.what());
    return 2;
  }

  agent::ReplayConfig rc;
  rc.bound = bound;
  try {
    if (!config_path.empty()) {
      const auto j = config::loadJsonFile(config_path);
      const config::Node root(j, config_path + ":");
      root.allowOnly({"graph", "solver", "vo"});
      rc.graph = config::parseGraphConfig(root.child("graph"));
      rc.solver = config::parseSolverConfig(root.child("solver"));
      if (root.has("vo")) sc.vo = agent::parseVoNoise(root.child("vo"), sc.vo);  // docs/vo_model.md
    }
    if (gt_path.empty()) {
      const std::string d = defaultDataDir();
      gt_path = d + "/kitti00/00.txt";
      times_path = d + "/kitti00/times.txt";
    } else if (times_path.empty()) {
      const auto cand = std::filesystem::path(gt_path).parent_path() / "times.txt";
      if (std::filesystem::exists(cand)) times_path = cand.string();
    }
    if (!uwb_model.empty()) {
      sc.uwb = config::parseUwbModel(uwb_model, sc.uwb);
      // The fusion reads the model too: its constant bias is the bias prior.
      rc.graph.bias_prior_mean = sc.uwb.b0;
    }
    if (anchor) sc.anchors = {agent::defaultAnchor()};
    sc.uwb.max_range = rc.graph.max_range;
    log->info("seed {} | ground truth {} | {} agents | {} VO{}", sc.seed, gt_path, sc.agents,
              sc.monocular ? "monocular" : "stereo",
              sc.vo_trajectory.empty() ? " (simulated)" : " from " + sc.vo_trajectory);
    vo::Trajectory gt = vo::readAny(gt_path, times_path);
    if (times_path.empty() && gt.size() > 1 && gt[1].t == 0.1 && gt.back().t == 0.1 * static_cast<double>(gt.size() - 1))
      log->warn("no times.txt next to {} and no --times: its frames are taken as 0.1 s apart "
                "(KITTI runs at about 10.36 Hz)", gt_path);
    if (laps > 1) {
      gt = agent::backAndForth(gt, laps);
      log->info("a long mission: the ground truth driven {} times, every other lap backwards ({} frames)", laps,
                gt.size());
    }
    const agent::Scenario s = agent::buildScenario(gt, sc);
    std::size_t nkf = 0;
    for (const auto& e : s.events) nkf += e.kind == agent::Event::Kind::kKeyframe;
    log->info("{} events, {} keyframes", s.events.size(), nkf);
    agent::ProgressFn progress;
    if (!quiet)
      progress = [](agent::Mode m, double f) {
        std::fprintf(stderr, "\r%-16s %5.1f%%%s", agent::modeName(m), 100.0 * f, f >= 1.0 ? "\n" : "");
      };
    const agent::ReplayResult r = agent::runReplay(s, rc, progress);
    auto report = agent::toJson(r, sc.seed, sc);
    // The run's peak resident memory (Linux: ru_maxrss in KiB), the issue's
    // memory target, so that a change that grows it shows in every report.
    rusage ru{};
    if (getrusage(RUSAGE_SELF, &ru) == 0) report["peak_rss_mb"] = static_cast<double>(ru.ru_maxrss) / 1024.0;
    agent::writeOutputs(out, r, report);
    std::cout << agent::formatTable(r);
    if (report.contains("peak_rss_mb"))
      std::printf("peak resident memory %.1f MB\n", report["peak_rss_mb"].get<double>());
    std::fflush(stdout);
    std::cout << "outputs in " << out << "/ (report.json, <mode>/agent_<k>.tum)\n";
    if (plot) {
      const std::string script = std::string(COVOR_SOURCE_DIR) + "/scripts/plot_replay.py";
      if (std::filesystem::exists(script) && std::filesystem::exists("/usr/bin/python3")) {
        if (runProgram({"/usr/bin/python3", script, out}) != 0)
          log->warn("plotting failed (is python3-matplotlib installed?)");
      } else {
        log->warn("plot script or /usr/bin/python3 not found; no PNG written");
      }
    }
  } catch (const config::ConfigError& e) {
    std::fprintf(stderr, "covor-replay: config error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-replay: %s\n", e.what());
    return 1;
  }
  return 0;
}
