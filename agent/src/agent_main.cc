// covor-agent: one robot's daemon. Clean exit (0) on SIGINT/SIGTERM with
// outputs flushed; systemd notification (Type=notify) when run as a service.
#include <signal.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <dds/version.h>
#include <systemd/sd-daemon.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <iostream>
#include <optional>
#include <thread>

#include <opencv2/core/utils/logger.hpp>

#include "covor/agent/agent_node.h"
#include "covor/agent/ceres_log.h"
#include "covor/agent/dds_check.h"
#include "covor/agent/dds_log.h"
#include "covor/agent/device_probe.h"
#include "covor/agent/input_check.h"
#include "covor/agent/journal.h"
#include "covor/agent/output_files.h"
#include "covor/agent/service_check.h"
#include "covor/agent/swarm_link.h"
#include "covor/agent/watchdog.h"
#include "covor/config/cli.h"
#include "covor/config/json_config.h"

namespace {
// A positive finite number, or nullopt (the caller names the option).
std::optional<double> positiveNumber(const char* text) {
  const auto v = covor::config::parseNumber(text);
  if (!v || *v <= 0) return std::nullopt;
  return v;
}

// Opens and deletes one DDS domain, with Cyclone's messages meanwhile.
covor::agent::DdsTrial tryDdsDomain(std::uint32_t domain_id, const std::string& xml) {
  return covor::agent::collectDdsMessages([&] { return covor::net::tryDomain(domain_id, xml) == DDS_RETCODE_OK; });
}

// What a start would meet on this robot's disk (--check): the recorded
// inputs, the output directory, another agent holding it, and the journal;
// for the unit's configuration, what the unit as systemd loads it keeps out
// of reach and how it hands over the credentials. 2 when the start would be
// refused for good (also under the unit: a credential it does not hand over),
// as for a configuration error.
int preflight(const covor::agent::AgentConfig& cfg, const std::string& config_path,
              const covor::agent::InputReport& inputs) {
  namespace agent = covor::agent;
  std::cout << inputs.text;
  agent::ServiceSetup unit;
  unit.unit_path = agent::systemUnitPath();
  unit.installed_unit = COVOR_UNIT_FILE;
  unit.installed_config = COVOR_UNIT_CONFIG;
  const agent::ServiceReport service = agent::serviceReport(cfg, config_path, unit);
  std::cout << service.text;
  for (const auto& cr : cfg.systemd_credentials)
    std::cout << "security: " << cr.key << ": " << cr.file << ": a systemd credential, there only while "
              << agent::credentialUnit(cr.file).value_or("?")
              << " runs (LoadCredential=); a start outside that service is refused\n";
  int rc = inputs.start_fails || service.start_fails ? 2 : 0;
  // Cyclone's own reading of each DDS configuration, unless an agent of
  // these outputs runs (a participant index of its configuration could be
  // the one that agent holds).
  if (const auto holder = agent::lockHolder(agent::outputLockPath(cfg))) {
    std::cout << "dds: not tried: covor-agent pid " << *holder << " runs this configuration\n";
  } else {
    const agent::DdsCheck dds = agent::checkDdsDomains(cfg, tryDdsDomain);
    std::cout << dds.text;
    if (dds.start_fails) rc = 2;
    const agent::DdsCheck sec = agent::checkDdsSecurity(cfg, [](std::uint32_t domain, const auto& files) {
      return agent::collectDdsMessages(
          [&] { return covor::net::trySecureParticipant(domain, files) == DDS_RETCODE_OK; });
    });
    std::cout << sec.text << agent::credentialValidity(cfg, static_cast<std::int64_t>(std::time(nullptr)));
    if (sec.start_fails) rc = 2;
  }
  if (const auto why = agent::unwritableDirProbe(cfg.output_dir)) {
    std::cout << "outputs: " << *why << ": a start fails (exit 2)\n";
    rc = 2;
  } else if (const auto holder = agent::lockHolder(agent::outputLockPath(cfg))) {
    std::cout << "outputs: " << cfg.output_dir << " is in use by covor-agent pid " << *holder
              << ": a start is refused while it runs (exit 1)\n";
  } else {
    std::cout << "outputs: " << cfg.output_dir << ": this user can write there\n";
  }
  if (!cfg.journal.enabled) {
    std::cout << "journal: off (a restart starts from what its peers and sources send again)\n";
    return rc;
  }
  if (!inputs.setups || !inputs.anchors) {  // the scenario did not build (above)
    std::cout << "journal: not checked: the scenario cannot be built\n";
    return 2;
  }
  const auto fp = agent::journalFingerprint(cfg.agent_id, *inputs.setups, *inputs.anchors, agent::journalDataTag(cfg));
  const agent::JournalPreview p = agent::previewJournal(agent::journalPath(cfg), cfg.agent_id, fp, cfg.epoch_unix,
                                                         static_cast<std::size_t>(cfg.journal.keep_missions));
  std::cout << p.text << "\n";
  return p.outcome == agent::JournalPreview::Outcome::kRefused ? 2 : rc;
}
}  // namespace

namespace {
// The agent's loggers: stderr (journald under systemd), with its name. Not
// registered with spdlog, so that nothing reaches them by name.
std::shared_ptr<spdlog::logger> stderrLogger(const std::string& name) {
  auto log = std::make_shared<spdlog::logger>(name, std::make_shared<spdlog::sinks::stderr_color_sink_mt>());
  log->set_pattern("[%H:%M:%S.%e] [%n] [%l] %v");
  return log;
}
}  // namespace

int main(int argc, char** argv) {
  std::string config_path;
  bool check = false, print_config = false;
  double epoch = 0, rate = 0, probe = 0;
  std::string out;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if ((a == "--config" || a == "-c") && i + 1 < argc) {
      config_path = argv[++i];
    } else if ((a == "--epoch" || a == "--rate" || a == "--probe") && i + 1 < argc) {
      const auto v = positiveNumber(argv[++i]);
      if (!v || (a == "--probe" && *v > 600)) {
        std::fprintf(stderr, "covor-agent: %s wants a positive number of %s, not '%s'\n", a.c_str(),
                     a == "--epoch"   ? "seconds"
                     : a == "--rate"  ? "swarm seconds per wall second"
                                      : "seconds up to 600",
                     argv[i]);
        return 2;
      }
      (a == "--epoch" ? epoch : a == "--rate" ? rate : probe) = *v;
      if (a == "--probe") check = true;
    } else if (a == "--out" && i + 1 < argc) {
      out = argv[++i];
    } else if (a == "--check") {
      check = true;
    } else if (a == "--print-config") {
      print_config = true;
    } else if (a == "--version") {
      std::cout << "covor-agent " << COVOR_VERSION << " (Cyclone DDS " << DDS_VERSION << ")\n";
      return 0;
    } else if (a == "-h" || a == "--help") {
      std::cout << "usage: covor-agent --config FILE [--epoch UNIX_TIME] [--rate X] [--out DIR] [--check]\n"
                   "                   [--probe SECONDS] [--print-config] | --version\n"
                   "  --epoch  wall time of swarm time 0 (all agents of a swarm share it; a restarted\n"
                   "           agent catches up from it)\n"
                   "  --rate   swarm time per wall time (overrides the config)\n"
                   "  --check  validate the configuration, say what it sets up, and exit (0: valid, 2: not)\n"
                   "  --probe  --check, then read the live UWB device, camera or odometry topic for SECONDS\n"
                   "           each and say what they give (1: one of them gave nothing); not while an agent\n"
                   "           holds them\n"
                   "  --print-config  print the configuration in effect, every setting with its value,\n"
                   "           defaults included (docs/configuration.md), and exit\n";
      return 0;
    } else {
      std::fprintf(stderr, "covor-agent: unknown or incomplete option '%s' (see --help)\n", a.c_str());
      return 2;
    }
  }
  if (config_path.empty()) {
    std::fprintf(stderr, "covor-agent: --config FILE is required\n");
    return 2;
  }
  covor::agent::AgentConfig cfg;
  covor::config::EffectiveConfig effective;
  try {
    cfg = covor::agent::parseAgentConfig(config_path, print_config ? &effective : nullptr);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-agent: config error: %s\n", e.what());
    return 2;
  }
  if (epoch > 0) cfg.epoch_unix = epoch;
  if (rate > 0) cfg.rate = rate;
  if (cfg.rate != 1.0 &&
      (cfg.odometry_source == "camera" || cfg.odometry_source == "ros2" || cfg.ranging_source == "serial" ||
       cfg.ranging_source == "pipe")) {
    std::fprintf(stderr, "covor-agent: --rate %g: a live %s runs in real time; the rate must be 1\n", cfg.rate,
                 cfg.odometry_source == "camera"   ? "camera"
                 : cfg.odometry_source == "ros2" ? "odometry topic"
                 : cfg.ranging_source == "pipe"  ? "range pipe"
                                                 : "UWB device");
    return 2;
  }
  if (!out.empty()) cfg.output_dir = out;
  if (print_config) {  // with the options' overrides
    covor::config::Json j = effective.json();
    if (epoch > 0) j["epoch_unix"] = epoch;
    if (rate > 0) j["rate"] = rate;
    if (!out.empty()) j["output_dir"] = out;
    std::cout << j.dump(2) << "\n";
    return 0;
  }
  // OpenCV prints every video back-end's failed attempt to open a camera
  // (several lines per retry); the camera thread and --check say what failed
  // themselves. OPENCV_LOG_LEVEL in the environment still chooses otherwise.
  if (!std::getenv("OPENCV_LOG_LEVEL")) cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
  if (check) {
    std::cout << "configuration " << config_path << " is valid\n" << covor::agent::describe(cfg);
    // What the hellos compare: every robot of a swarm must print the same.
    const std::string fusion = covor::agent::fusionSettings(cfg);
    // The inputs once (a scenario is built once): its set-up is the fingerprint's.
    const covor::agent::InputReport inputs = covor::agent::checkInputs(cfg);
    if (!inputs.setups || !inputs.anchors) {  // the scenario's ground truth: the preflight below says why
      std::cout << "swarm set-up fingerprint: from the scenario, which does not build (see below); fusion settings "
                << fmt::format("{:016x}", covor::agent::settingsFingerprint(fusion)) << "\n";
    } else {
      const auto parts = covor::agent::setupParts(*inputs.setups, *inputs.anchors, cfg.rate, fusion);
      std::cout << fmt::format("swarm set-up fingerprint {:016x} (agents {:016x}{}, anchors {:016x}, rate {:g}, "
                               "fusion settings {:016x}): the same on every robot of the swarm, or their replicas "
                               "will not agree\n",
                               covor::agent::swarmFingerprint(parts), parts.agents,
                               cfg.use_scenario ? " from the scenario" : "", parts.anchors, parts.rate, parts.fusion);
    }
    int rc = preflight(cfg, config_path, inputs);
    if (probe > 0 && rc != 2) {
      // The agent that holds this robot's outputs holds its devices too: a
      // second reader would take lines from it.
      if (const auto holder = covor::agent::lockHolder(covor::agent::outputLockPath(cfg))) {
        std::cout << "probe: not run: covor-agent pid " << *holder << " is reading the devices\n";
        return 1;
      }
      // Cyclone's own messages (e.g. a writer's samples it cannot
      // deserialize, one line each) as "aN.dds", repeats held back.
      const covor::agent::DdsLogRoute dds_log(stderrLogger("a" + std::to_string(cfg.agent_id) + ".dds"));
      bool any = false;
      for (const auto& r : {covor::agent::probeUwb(cfg, probe), covor::agent::probeCamera(cfg, probe),
                            covor::agent::probeOdometry(cfg, probe)}) {
        if (!r.probed) continue;
        any = true;
        std::cout << r.text;
        if (!r.delivered) rc = std::max(rc, 1);
      }
      if (!any) std::cout << "probe: no live device configured (a serial UWB device, a range pipe, a camera or an odometry topic)\n";
    }
    return rc;
  }
  auto log = stderrLogger("a" + std::to_string(cfg.agent_id));
  const covor::agent::CeresLogRoute ceres_log(
      std::make_shared<spdlog::logger>(log->name() + ".ceres", log->sinks().begin(), log->sinks().end()));

  // Signals are taken synchronously by this thread (no async handlers).
  // SIGHUP (the terminal or ssh session went away) stops in order, as SIGTERM
  // does; under nohup it stays ignored. A log pipe whose reader is gone
  // (`covor-agent | head`, a killed tee) must not kill the agent: with SIGPIPE
  // ignored, the write fails and the agent goes on.
  std::signal(SIGPIPE, SIG_IGN);
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);

  // After the node (declared later, destroyed first): Cyclone stops before exit.
  struct DdsShutdown {
    ~DdsShutdown() { covor::net::shutdownDds(); }
  } const dds_shutdown;
  // Cyclone's own messages (e.g. the security plugins' reasons) as "aN.dds"
  // (destroyed before the shutdown above), and the samples it could not
  // deserialize counted from them.
  const auto dds_drops = std::make_shared<covor::agent::DdsDrops>();
  const covor::agent::DdsLogRoute dds_log(
      std::make_shared<spdlog::logger>(log->name() + ".dds", log->sinks().begin(), log->sinks().end()), 10.0,
      dds_drops);
  try {
    covor::agent::AgentNode node(cfg, log);
    node.countDdsDrops(dds_drops);
    node.start();
    sd_notify(0, "READY=1");
    log->info("agent {} running on DDS domain {} (rate {}), outputs in {}", cfg.agent_id, cfg.domain_id,
              cfg.rate, cfg.output_dir);
    // The watchdog is fed only while the fusion thread shows progress (loop
    // turns, LM iterations, replayed measurements), within half the unit's
    // WatchdogSec; a hung fusion thread then gets the service restarted, and
    // the journal restores what it held.
    std::uint64_t watchdog_usec = 0;
    const bool watchdog = sd_watchdog_enabled(0, &watchdog_usec) > 0;
    covor::agent::WatchdogGate gate(covor::agent::WatchdogGate::stallLimit(watchdog ? watchdog_usec : 0));
    const timespec tick{0, 200'000'000};
    while (!node.finished()) {
      const int sig = sigtimedwait(&set, nullptr, &tick);
      if (sig == SIGINT || sig == SIGTERM || sig == SIGHUP) {
        log->info("signal {}: stopping", sig);
        sd_notify(0, "STOPPING=1");
        node.requestStop();
        break;
      }
      const auto since = node.sinceFusionProgress();
      const auto d = gate.process(since);
      const double since_s = std::chrono::duration<double>(since).count();
      if (d.notify) sd_notify(0, "WATCHDOG=1");
      if (d.stall_ended)
        log->info("the fusion thread makes progress again, after at least {:.1f} s without (stall {})",
                  std::chrono::duration<double>(d.stall_length).count(), gate.stalls());
      if (d.stall_began)
        log->error("the fusion thread has shown no progress for {:.1f} s{}", since_s,
                   watchdog ? "; the systemd watchdog is no longer notified" : "");
      const std::string status = node.statusLine();
      if (gate.stalled())
        sd_notifyf(0, "STATUS=fusion stalled for %.1f s; %s", since_s, status.c_str());
      else
        sd_notifyf(0, "STATUS=%s", status.c_str());
    }
    node.wait();
    if (const std::string failure = node.threadFailure(); !failure.empty()) {
      log->error("stopped by a fault in thread {}; the journal holds the measurements for the next start", failure);
      return 1;
    }
    if (!node.finalOutputsWritten()) {
      log->error("the final outputs could not be written to {} (see above); the journal holds the measurements "
                 "for the next start",
                 cfg.output_dir);
      return 1;
    }
  } catch (const covor::config::ConfigError& e) {
    log->error("config error: {}", e.what());  // found when the node starts, e.g. a read-only output_dir
    return 2;
  } catch (const covor::agent::JournalError& e) {
    log->error("{}", e.what());
    // A journal that is refused stays refused: like a configuration error,
    // restarting does not mend it (the unit's RestartPreventExitStatus=2).
    return e.kind() == covor::agent::JournalError::Kind::kRefused ? 2 : 1;
  } catch (const std::exception& e) {
    // Cyclone refused a DDS configuration (its reason is logged above): no
    // restart mends that, unlike an interface that is not up yet.
    if (dds_log.configRefused()) {
      log->error("{}: Cyclone refuses the DDS configuration (see above); every start would fail", e.what());
      return 2;
    }
    log->error("{}", e.what());
    return 1;
  }
  log->info("outputs flushed to {}", cfg.output_dir);
  return 0;
}
