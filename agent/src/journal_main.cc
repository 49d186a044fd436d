// covor-journal: what a robot's measurement journal holds (`info`), and the
// swarm's estimate solved again from it offline (`solve`), as the daemon's
// end of mission solves it. Neither changes the journal. docs/journal.md.
#include <nlohmann/json.hpp>
#include <spdlog/fmt/fmt.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cinttypes>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "covor/agent/agent_config.h"
#include "covor/agent/journal.h"
#include "covor/agent/output_files.h"
#include "covor/agent/range_report.h"
#include "covor/agent/replica.h"
#include "covor/agent/scenario.h"
#include "covor/fusion/metrics.h"
#include "covor/vo/trajectory_io.h"

using namespace covor;
namespace fs = std::filesystem;

namespace {

constexpr const char* kUsage =
    "usage: covor-journal info [--json] FILE\n"
    "       covor-journal solve --config AGENT.json [--journal FILE] --out DIR [--final-solve canonical|warm]\n"
    "\n"
    "info   what a journal holds: its header (format, agent, swarm set-up fingerprint,\n"
    "       mission epoch), the measurements by publishing agent, the statuses, and\n"
    "       whether it ends cleanly, with a cut-off last record, or with damage;\n"
    "       --json: the same as one JSON object.\n"
    "solve  the swarm's estimate from the journal's measurements alone, solved as the\n"
    "       daemon's end of mission does (canonical by default), written as\n"
    "       DIR/agent_<k>.tum in G. AGENT.json is the robot's configuration (the\n"
    "       swarm's set-up); a journal of another set-up is refused. The journal\n"
    "       defaults to the configuration's (journal/path, or <output_dir>/journal.covor).\n"
    "       With a simulated scenario, each agent's ATE against its ground truth.\n"
    "       Then the ranges at that estimate, per link (agents, agent and anchor):\n"
    "       the innovations' (measured - predicted) mean, spread and median, the\n"
    "       estimated bias, the gated ones; and each range in DIR/ranges.csv.\n"
    "\n"
    "Neither changes the journal. Exit 0; 1 when info finds damage or a solve\n"
    "cannot write its outputs; 2 for a usage error, a file that is no journal, or\n"
    "a journal of another set-up.\n";

int usage(const std::string& why) {
  std::fprintf(stderr, "covor-journal: %s\n%s", why.c_str(), kUsage);
  return 2;
}

std::string utc(double unix_s) {
  const auto t = static_cast<std::time_t>(unix_s);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%d %H:%M:%S UTC", &tm);
  return b;
}

std::string statusText(const agent::PeerStatus& s) {
  return std::to_string(s.keyframes) + " keyframes, " + std::to_string(s.inter_ranges) + " inter-agent and " +
         std::to_string(s.anchor_ranges) + " anchor ranges" + (s.done ? ", done" : "") +
         (s.complete ? ", holding everything" : "");
}

int info(const std::string& path, bool as_json) {
  const agent::JournalDecode d = agent::readJournal(path);
  if (d.header != agent::JournalDecode::Header::kOk) {
    std::fprintf(stderr, "covor-journal: %s: %s\n", path.c_str(), agent::headerProblem(d.header));
    return 2;
  }
  struct Tally {
    std::size_t keyframes = 0, inter = 0, anchor = 0;
    double t0 = 0, t1 = 0;
    bool any = false;
  };
  std::map<fusion::AgentId, Tally> by;  // by publishing agent
  std::size_t kfs = 0, inter = 0, anchor = 0;
  for (const auto& e : d.entries) {
    Tally& t = by[e.from];
    double time = 0;
    if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&e.value)) {
      ++t.keyframes, ++kfs, time = kf->t;
    } else if (const auto* ir = std::get_if<fusion::InterRangeMeasurement>(&e.value)) {
      ++t.inter, ++inter, time = ir->t;
    } else {
      ++t.anchor, ++anchor, time = std::get<fusion::AnchorRangeMeasurement>(e.value).t;
    }
    if (!t.any || time < t.t0) t.t0 = time;
    if (!t.any || time > t.t1) t.t1 = time;
    t.any = true;
  }
  std::map<fusion::AgentId, agent::PeerStatus> last;  // an agent's last status is its latest
  for (const auto& st : d.statuses) last[st.status.agent] = st.status;
  const std::string end = !d.damage.empty() ? "damaged" : d.torn ? "cut_off" : "clean";
  if (as_json) {
    nlohmann::json j = {{"path", path},
                        {"format", d.version},
                        {"agent", d.agent},
                        {"setup_fingerprint", fmt::format("{:016x}", d.fingerprint)},
                        {"epoch", d.epoch},
                        {"epoch_utc", utc(d.epoch)},
                        {"measurements", d.entries.size()},
                        {"keyframes", kfs},
                        {"inter_ranges", inter},
                        {"anchor_ranges", anchor},
                        {"status_records", d.statuses.size()},
                        {"end", end},
                        {"good_bytes", d.good_bytes},
                        {"damage", d.damage}};
    nlohmann::json from = nlohmann::json::object(), statuses = nlohmann::json::object();
    for (const auto& [a, t] : by)
      from[std::to_string(a)] = {{"keyframes", t.keyframes}, {"inter_ranges", t.inter}, {"anchor_ranges", t.anchor},
                                 {"t_first", t.t0},          {"t_last", t.t1}};
    for (const auto& [a, st] : last)
      statuses[std::to_string(a)] = {{"keyframes", st.keyframes}, {"inter_ranges", st.inter_ranges},
                                     {"anchor_ranges", st.anchor_ranges}, {"done", st.done},
                                     {"complete", st.complete}};
    j["from"] = from;
    j["statuses"] = statuses;
    std::printf("%s\n", j.dump(2).c_str());
    return end == "damaged" ? 1 : 0;
  }
  std::printf("journal %s: format %u, agent %u, swarm set-up fingerprint %016" PRIx64 ", mission epoch %.3f (%s)\n",
              path.c_str(), d.version, d.agent, d.fingerprint, d.epoch, utc(d.epoch).c_str());
  std::printf("measurements: %zu (%zu keyframes, %zu inter-agent ranges, %zu anchor ranges)\n", d.entries.size(), kfs,
              inter, anchor);
  for (const auto& [a, t] : by)
    std::printf("  from agent %u%s: %zu keyframes, %zu inter-agent and %zu anchor ranges, swarm time %.3f to %.3f s\n",
                a, a == d.agent ? " (its own)" : "", t.keyframes, t.inter, t.anchor, t.t0, t.t1);
  if (d.version < 2)
    std::printf("statuses: none (format 1 keeps none)\n");
  else
    std::printf("statuses: %zu records\n", d.statuses.size());
  for (const auto& [a, st] : last) {
    if (a == d.agent)
      std::printf("  its own sources ended with %s\n", statusText(st).c_str());
    else
      std::printf("  agent %u last said: %s\n", a, statusText(st).c_str());
  }
  if (end == "damaged") {
    std::printf("end: damage after byte %zu (%s); a start keeps the file as %s and goes on with what is before\n",
                d.good_bytes, d.damage.c_str(), agent::unusedName(path + ".damaged").c_str());
    return 1;
  }
  std::printf(d.torn ? "end: a cut-off last record after byte %zu (a start drops it)\n" : "end: clean (%zu bytes)\n",
              d.good_bytes);
  return 0;
}

// The ATE (in G, no alignment) of `t` against the scenario's true positions
// of the keyframes at the same times (the wire's microseconds apart at most);
// empty without a truth for every keyframe (odometry of another source).
std::string ateText(const vo::Trajectory& t, const std::map<double, Eigen::Vector3d>& truth) {
  if (t.empty() || truth.empty()) return "";
  std::vector<Eigen::Vector3d> est, gt;
  for (const auto& p : t) {
    const auto it = truth.lower_bound(p.t - 1e-5);
    if (it == truth.end() || it->first > p.t + 1e-5) return "";
    est.push_back(p.S_W_C.translation());
    gt.push_back(it->second);
  }
  return fmt::format(", ATE {:.3f} m against the scenario's ground truth", fusion::ateRmse(est, gt));
}

int solve(const std::string& config_path, std::string journal_path, const std::string& out,
          const std::string& final_solve) {
  agent::AgentConfig cfg = agent::parseAgentConfig(config_path);
  cfg.final_solve = final_solve;
  if (journal_path.empty()) journal_path = agent::journalPath(cfg);
  const agent::JournalDecode d = agent::readJournal(journal_path);
  if (d.header != agent::JournalDecode::Header::kOk) {
    std::fprintf(stderr, "covor-journal: %s: %s\n", journal_path.c_str(), agent::headerProblem(d.header));
    return 2;
  }
  // The swarm's set-up, as the daemon derives it from the configuration.
  const agent::SwarmLayout layout = agent::swarmLayout(cfg);
  const std::vector<fusion::AgentSetup>& setups = layout.setups;
  const std::vector<fusion::Anchor>& anchors = layout.anchors;
  // A simulated scenario also gives each keyframe's true position (by time).
  std::map<fusion::AgentId, std::map<double, Eigen::Vector3d>> truth;
  if (layout.scenario)
    for (const auto& e : layout.scenario->events)
      if (e.kind == agent::Event::Kind::kKeyframe) truth[e.kf.agent][e.kf.t] = e.S_G_C_true.translation();
  if (d.agent != cfg.agent_id) {
    std::fprintf(stderr, "covor-journal: %s is agent %u's journal, and %s is agent %u's configuration: its "
                 "measurements would not fit\n", journal_path.c_str(), d.agent, config_path.c_str(), cfg.agent_id);
    return 2;
  }
  if (d.fingerprint != agent::journalFingerprint(cfg.agent_id, setups, anchors, agent::journalDataTag(cfg))) {
    std::fprintf(stderr,
                 "covor-journal: %s is agent %u's journal of another swarm set-up (agents, anchors, sources or "
                 "scenario) than %s describes: its measurements would not fit\n",
                 journal_path.c_str(), d.agent, config_path.c_str());
    return 2;
  }
  if (!d.damage.empty() || d.torn)
    std::fprintf(stderr, "covor-journal: %s: %s; solving the %zu measurements before it\n", journal_path.c_str(),
                 d.torn ? "a cut-off last record" : d.damage.c_str(), d.entries.size());
  auto log = std::make_shared<spdlog::logger>("a" + std::to_string(cfg.agent_id) + ".fusion",
                                              std::make_shared<spdlog::sinks::stderr_color_sink_mt>());
  log->set_level(spdlog::level::warn);
  agent::Replica rep(cfg, setups, anchors, nullptr, log);
  // The canonical solution depends on the measurements alone: the restart's
  // solve before it would be spent for nothing. A warm one starts from the
  // estimate that the restart's solve gives, as a restarted daemon's does.
  const auto t0 = std::chrono::steady_clock::now();
  if (cfg.final_solve == "canonical")
    rep.load(d.entries, d.statuses);
  else
    rep.restore(d.entries, d.statuses, [] { return std::optional<agent::FusionItem>(); });
  const std::string how = rep.finish(false, "covor-journal solve");
  const double solve_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) {
    std::fprintf(stderr, "covor-journal: cannot create %s: %s\n", out.c_str(), ec.message().c_str());
    return 1;
  }
  const fusion::SwarmGraph& g = rep.graph();
  int failed = 0;
  for (fusion::AgentId a : g.agentIds()) {
    vo::Trajectory t;
    for (const auto& [time, S] : g.trajectory(a)) t.push_back({time, S});
    const std::string file = (fs::path(out) / ("agent_" + std::to_string(a) + ".tum")).string();
    if (const auto e = agent::replaceFile(file, [&t](const std::string& tmp) { vo::writeTum(tmp, t); })) {
      std::fprintf(stderr, "covor-journal: %s\n", e->c_str());
      failed = 1;
    } else {
      std::printf("agent %u: %zu keyframes -> %s%s\n", a, t.size(), file.c_str(), ateText(t, truth[a]).c_str());
    }
  }
  std::printf("solved %zu measurements of agent %u's journal (%zu keyframes, %zu waiting for theirs): %s solution "
              "in %.0f ms\n",
              d.entries.size(), d.agent, g.numActiveTotal(), g.numPending(), how.c_str(), solve_ms);
  // How the ranges sit at that estimate, per link, and each range.
  const auto residuals = fusion::rangeResiduals(g);
  const std::string csv = (fs::path(out) / "ranges.csv").string();
  if (const auto e = agent::replaceFileWith(csv, agent::rangeCsv(residuals))) {
    std::fprintf(stderr, "covor-journal: %s\n", e->c_str());
    failed = 1;
  }
  std::printf("\nranges at this estimate (innovation: measured - predicted, over the ranges not gated) -> %s\n%s",
              csv.c_str(), agent::linkTable(fusion::linkResiduals(residuals)).c_str());
  return failed;
}

}  // namespace

int main(int argc, char** argv) {
  const std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty()) return usage("a command: info or solve");
  if (args[0] == "-h" || args[0] == "--help") {
    std::fputs(kUsage, stdout);
    return 0;
  }
  try {
    if (args[0] == "info") {
      std::vector<std::string> rest(args.begin() + 1, args.end());
      const auto json = std::find(rest.begin(), rest.end(), "--json");
      const bool as_json = json != rest.end();
      if (as_json) rest.erase(json);
      if (rest.size() != 1 || rest[0].rfind("--", 0) == 0) return usage("info takes one journal file (and --json)");
      return info(rest[0], as_json);
    }
    if (args[0] == "solve") {
      std::string config, journal, out, final_solve = "canonical";
      for (std::size_t i = 1; i < args.size(); ++i) {
        const std::string& a = args[i];
        if (a == "-h" || a == "--help") {
          std::fputs(kUsage, stdout);
          return 0;
        }
        if (a != "--config" && a != "--journal" && a != "--out" && a != "--final-solve")
          return usage("unknown option '" + a + "'");
        if (i + 1 >= args.size()) return usage(a + " wants a value");
        const std::string& v = args[++i];
        (a == "--config" ? config : a == "--journal" ? journal : a == "--out" ? out : final_solve) = v;
      }
      if (config.empty()) return usage("solve wants --config AGENT.json");
      if (out.empty()) return usage("solve wants --out DIR");
      if (final_solve != "canonical" && final_solve != "warm")
        return usage("--final-solve is canonical or warm, not '" + final_solve + "'");
      return solve(config, journal, out, final_solve);
    }
    return usage("unknown command '" + args[0] + "'");
  } catch (const agent::JournalError& e) {
    std::fprintf(stderr, "covor-journal: %s\n", e.what());
    return e.kind() == agent::JournalError::Kind::kRefused ? 2 : 1;
  } catch (const config::ConfigError& e) {
    std::fprintf(stderr, "covor-journal: config error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-journal: %s\n", e.what());
    return 1;
  }
}
