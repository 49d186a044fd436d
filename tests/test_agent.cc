// Message round trips and covor-agent configuration errors.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>

#include <dds/ddsi/ddsi_serdata.h>
#include <spdlog/logger.h>
#include <spdlog/sinks/null_sink.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <map>
#include <random>
#include <thread>

#include "covor/agent/agent_config.h"
#include "covor/agent/agent_node.h"
#include "covor/agent/scenario.h"
#include "covor/agent/watchdog.h"
#include "covor/fusion/metrics.h"
#include "covor/net/cyclone_config.h"
#include "covor/net/dds.h"
#include "covor/net/pose_output.h"
#include "covor/vo/trajectory_io.h"
#include "covor/config/json_config.h"
#include "covor/fusion/factors.h"
#include "covor/net/messages.h"
#include "dds_write_shim.h"

using namespace covor;

// A robot that cannot hear another's keyframes: this test binary interposes
// Cyclone's dds_write (the executable's definition wins over libddsc's, for
// the covor libraries linked into it). While g_unheard_agent is set, the
// writes of that agent's keyframes from g_unheard_from on, first sends and
// repairs alike, are taken and dropped: the writer is told they went, and its
// statuses, which announce them, still go. The peer asks for them again and
// again, and no answer reaches it: the one-way link of docs/architecture.md.
namespace {
std::atomic<int> g_unheard_agent{0};
std::atomic<std::uint32_t> g_unheard_from{0};
std::atomic<unsigned> g_unheard_dropped{0};
}  // namespace

extern "C" dds_return_t dds_write(dds_entity_t writer, const void* data) {
  if (const int agent = g_unheard_agent.load(); agent != 0 && data && test::writerTopicIs(writer, net::kKeyframeTopic)) {
    const auto* m = static_cast<const covor_msg_KeyframeMsg*>(data);
    if (m->agent == agent && m->id >= g_unheard_from.load()) {
      ++g_unheard_dropped;
      return DDS_RETCODE_OK;
    }
  }
  const auto real = test::realDdsWrite();
  return real ? real(writer, data) : DDS_RETCODE_ERROR;
}

TEST(Watchdog, StallLimitIsHalfTheUnitsPeriod) {
  using std::chrono::microseconds;
  EXPECT_EQ(agent::WatchdogGate::stallLimit(2'000'000), microseconds(1'000'000));
  EXPECT_EQ(agent::WatchdogGate::stallLimit(30'000'000), microseconds(15'000'000));
  EXPECT_EQ(agent::WatchdogGate::stallLimit(0), microseconds(5'000'000));  // no watchdog: for the log
  EXPECT_EQ(agent::WatchdogGate::stallLimit(1), microseconds(1));         // never 0
}

TEST(Watchdog, FedOnlyWhileTheFusionThreadShowsProgressAndEachStallReportedOnce) {
  using namespace std::chrono_literals;
  agent::WatchdogGate gate(1s);
  // Progress: fed every tick, nothing to report.
  for (const auto since : {0ms, 200ms, 999ms}) {
    const auto d = gate.process(since);
    EXPECT_TRUE(d.notify);
    EXPECT_FALSE(d.stall_began);
    EXPECT_FALSE(d.stall_ended);
  }
  // A stall: not fed from the limit on, and reported once, at its start.
  int began = 0;
  for (const auto since : {1000ms, 1200ms, 3400ms, 2000ms}) {
    const auto d = gate.process(since);
    EXPECT_FALSE(d.notify) << since.count();
    EXPECT_FALSE(d.stall_ended);
    began += d.stall_began;
    EXPECT_TRUE(gate.stalled());
  }
  EXPECT_EQ(began, 1);
  EXPECT_EQ(gate.stalls(), 1u);
  // Progress again: fed, and the end reported once with the stall's length.
  auto d = gate.process(10ms);
  EXPECT_TRUE(d.notify);
  EXPECT_TRUE(d.stall_ended);
  EXPECT_EQ(d.stall_length, std::chrono::steady_clock::duration(3400ms));
  EXPECT_FALSE(gate.stalled());
  d = gate.process(20ms);
  EXPECT_TRUE(d.notify);
  EXPECT_FALSE(d.stall_ended);
  // A second, shorter stall: counted, with its own length; the longest kept.
  EXPECT_TRUE(gate.process(1500ms).stall_began);
  d = gate.process(0ms);
  EXPECT_TRUE(d.stall_ended);
  EXPECT_EQ(d.stall_length, std::chrono::steady_clock::duration(1500ms));
  EXPECT_EQ(gate.stalls(), 2u);
  EXPECT_EQ(gate.longestStall(), std::chrono::steady_clock::duration(3400ms));
}

TEST(Messages, KeyframeRoundTrip) {
  fusion::KeyframeMeasurement m;
  m.agent = 3;
  m.id = 1234;
  m.t = 98.765432;
  fusion::Vec7 xi;
  xi << 120.5, -3.25, 800.125, 0.3, -0.2, 1.1, 0.0;
  m.S_L_Ck = fusion::Sim3d::exp(xi);
  // A correlated, positive-definite information matrix.
  fusion::Mat7 A = fusion::Mat7::Identity();
  for (int i = 0; i < 7; ++i)
    for (int j = 0; j < 7; ++j) A(i, j) += 0.1 * std::sin(i + 2 * j);
  const fusion::Mat7 cov = 1e-4 * A * A.transpose();
  m.info_odom = cov.inverse();
  m.features = 321;
  const auto w = net::toMsg(m);
  EXPECT_EQ(w.features, 321);
  const auto back = net::fromMsg(w);
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(back->agent, 3u);
  EXPECT_EQ(back->id, 1234u);
  EXPECT_EQ(back->features, 321);
  EXPECT_NEAR(back->t, m.t, 1e-6);
  EXPECT_LT((back->S_L_Ck.translation() - m.S_L_Ck.translation()).norm(), 1e-3);  // float32 at ~800 m
  EXPECT_LT(back->S_L_Ck.quat().angularDistance(m.S_L_Ck.quat()), 1e-6);
  // Covariance within the correlation quantisation (1/127).
  const fusion::Mat7 cov_back = back->info_odom.inverse();
  for (int i = 0; i < 7; ++i)
    for (int j = 0; j < 7; ++j)
      EXPECT_NEAR(cov_back(i, j), cov(i, j), 0.01 * std::sqrt(cov(i, i) * cov(j, j))) << i << "," << j;
  fusion::Mat7 U;
  EXPECT_TRUE(fusion::sqrtInformation(back->info_odom, &U));
  // Quantisation is idempotent: what an agent inserts for itself equals what peers receive.
  const auto q1 = net::quantise(m), q2 = net::quantise(q1);
  EXPECT_EQ((q1.info_odom - q2.info_odom).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(q1.S_L_Ck.translation(), q2.S_L_Ck.translation());
}

// A restarted agent publishes its journalled keyframes again from their
// decoded form, so the wire form must be a fixed point: what a keyframe
// decodes to must encode to the very message it came from. Rounding the
// renormalised quaternion did not always do so (about 1 % of rotations, more
// near the identity), and each such keyframe was a conflict at every peer
// (the kill-restart drill counted 2 per peer).
TEST(Messages, AKeyframeSentAgainFromItsDecodedFormIsTheSameMessage) {
  const std::uint64_t seed = 11;
  std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  fusion::AgentSetup setup;
  setup.id = 1;
  fusion::SwarmGraph graph(fusion::GraphConfig{}, {setup}, {});
  const int N = 30000;
  int rounded_differently = 0;
  for (int i = 0; i < N; ++i) {
    // Random rotations, and the hard cases: near the identity (a VO's small
    // steps; the largest component just below 1) and near float binade edges.
    const double e = std::pow(10.0, -1.0 - 2.5 * std::abs(n(rng)));
    Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
    if (i % 3 == 1) q = Eigen::Quaterniond(1.0, e * n(rng), e * n(rng), e * n(rng));
    if (i % 3 == 2) q = Eigen::Quaterniond(0.5 + e * n(rng), 0.5 + e * n(rng), -0.5 + e * n(rng), 0.5 + e * n(rng));
    fusion::KeyframeMeasurement m;
    m.agent = 1;
    m.id = static_cast<fusion::KeyframeId>(i);
    m.t = 0.1 * i + 1e-5 * std::abs(n(rng));
    m.S_L_Ck = fusion::Sim3d(q.normalized(), Eigen::Vector3d(40 * n(rng), n(rng), 40 * n(rng)), 0.2 * n(rng));
    fusion::Mat7 cov = fusion::Mat7::Zero();
    for (int k = 0; k < 7; ++k) cov(k, k) = std::pow(10.0, -2.0 - std::min(2.0 * std::abs(n(rng)), 4.0));
    m.info_odom = cov.inverse();
    const covor_msg_KeyframeMsg w1 = net::toMsg(m);
    const auto once = net::fromMsg(w1);
    ASSERT_TRUE(once.has_value());
    const covor_msg_KeyframeMsg w2 = net::toMsg(*once);
    ASSERT_EQ(std::memcmp(&w1, &w2, sizeof w1), 0) << "keyframe " << i << ": the decoded form is another message";
    const auto twice = net::fromMsg(w2);
    ASSERT_TRUE(twice.has_value());
    ASSERT_EQ(once->S_L_Ck.quat().coeffs(), twice->S_L_Ck.quat().coeffs()) << i;
    // Plain rounding of the decoded rotation would have sent other floats.
    const auto& qd = once->S_L_Ck.quat();
    rounded_differently += static_cast<float>(qd.x()) != w1.q[0] || static_cast<float>(qd.y()) != w1.q[1] ||
                           static_cast<float>(qd.z()) != w1.q[2] || static_cast<float>(qd.w()) != w1.q[3];
    // The graph takes it once, and the second copy as a duplicate.
    ASSERT_TRUE(graph.addKeyframe(*once).ok()) << i;
    ASSERT_EQ(graph.addKeyframe(*twice).status, fusion::AddResult::Status::kDuplicate) << i;
  }
  std::printf("%d of %d decoded rotations round to other floats than they came from\n", rounded_differently, N);
  EXPECT_GT(rounded_differently, N / 200);  // the case this guards against is not rare
}

TEST(Messages, RangesRoundTripAndBadKeyframes) {
  const fusion::InterRangeMeasurement r{7, 2, 12.5, 33.25, 0.15};
  const auto w = net::toMsg(r);
  EXPECT_EQ(w.agent_a, 2);  // unordered pair, lower id first
  EXPECT_EQ(w.agent_b, 7);
  const auto b = net::fromMsg(w);
  EXPECT_NEAR(b.Z_a_b, 33.25, 1e-6);
  EXPECT_NEAR(b.sigma, 0.15, 1e-6);
  EXPECT_NEAR(b.t, 12.5, 1e-9);
  auto nlos = net::toMsg(r, 9.0);  // rx - fp = 9 dB: likely NLOS, down-weighted
  EXPECT_NEAR(net::fromMsg(nlos).sigma, 0.45, 1e-6);
  const fusion::AnchorRangeMeasurement a{4, 9, 1.0, 150.5, 0.2};
  const auto ab = net::fromMsg(net::toMsg(a));
  EXPECT_EQ(ab.anchor, 9u);
  EXPECT_NEAR(ab.Z_a_anc, 150.5, 1e-4);
  covor_msg_KeyframeMsg bad{};
  bad.q[3] = 1;
  EXPECT_FALSE(net::fromMsg(bad).has_value()) << "zero standard deviations";
  for (float& s : bad.sd) s = 0.1f;
  bad.q[0] = NAN;
  const auto nanpose = net::fromMsg(bad);
  ASSERT_TRUE(nanpose.has_value());  // left to the graph, which rejects non-finite poses
  EXPECT_FALSE(nanpose->S_L_Ck.quat().coeffs().allFinite());
}

TEST(Messages, SecureSwarmAcceptsOnlySamplesAboutTheirPublisher) {
  // Read from agent 2's partition: only what is about agent 2.
  covor_msg_KeyframeMsg k{};
  k.agent = 2;
  EXPECT_TRUE(net::isAbout(k, 2));
  k.agent = 1;
  EXPECT_FALSE(net::isAbout(k, 2));
  covor_msg_InterRangeMsg r{};
  r.agent_a = 1;
  r.agent_b = 2;
  r.publisher = 2;
  EXPECT_TRUE(net::isAbout(r, 2));
  r.publisher = 1;  // agent 1's range, republished by 2
  EXPECT_FALSE(net::isAbout(r, 2));
  r.agent_a = 3;
  r.agent_b = 4;
  r.publisher = 2;  // a range between two others
  EXPECT_FALSE(net::isAbout(r, 2));
  covor_msg_AnchorRangeMsg a{};
  a.agent = 2;
  a.publisher = 2;
  EXPECT_TRUE(net::isAbout(a, 2));
  a.agent = 3;
  EXPECT_FALSE(net::isAbout(a, 2));
  covor_msg_StatusMsg st{};
  st.agent = 3;
  EXPECT_FALSE(net::isAbout(st, 2));
  covor_msg_RepairRequestMsg rp{};
  rp.requester = 2;
  EXPECT_TRUE(net::isAbout(rp, 2));
  rp.requester = 1;
  EXPECT_FALSE(net::isAbout(rp, 2));
}

// ctest runs the test cases in processes of their own, several at once, and
// they name their scratch files under the temporary directory: each process
// has one of its own (test_main.cc), so that two never write the same file.
TEST(TestMain, EachTestProcessHasATemporaryDirectoryOfItsOwn) {
  const auto tmp = std::filesystem::temp_directory_path();
  EXPECT_EQ(tmp.filename().string().rfind("covor-test-", 0), 0u) << tmp;
  EXPECT_TRUE(std::filesystem::is_directory(tmp));
}

namespace {
std::string writeConfig(const std::string& name, const std::string& text) {
  const auto p = std::filesystem::temp_directory_path() / ("covor_cfg_" + name + ".json");
  std::ofstream(p) << text;
  return p.string();
}
std::string errorPath(const std::string& text) {
  try {
    agent::parseAgentConfig(writeConfig("x", text));
  } catch (const config::ConfigError& e) {
    std::printf("  %s\n", e.what());
    const std::string p = e.path();
    return p.substr(p.find(':') + 1);
  }
  return "(no error)";
}
}  // namespace

namespace {
// Agents of a swarm that runs in this process: a KITTI scenario (by default
// the bundled KITTI-00), agent k writing to out/agent_k, all on one epoch.
struct InProcessSwarm {
  /// Config files named after `name`, outputs in a fresh <tmp>/covor_<name>.
  InProcessSwarm(std::string name_, int domain_)
      : name(std::move(name_)), domain(domain_), out(std::filesystem::temp_directory_path() / ("covor_" + name)) {
    std::filesystem::remove_all(out);
    std::filesystem::create_directories(out);
  }
  std::string name;  ///< config file prefix
  int domain = 0, agents = 2, seed = 1;
  double rate = 40, linger_s = 30;
  std::filesystem::path out;
  std::string gt, times;  ///< empty: data/kitti00
  std::string extra;      ///< more top-level JSON members, e.g. "\"pose_output\": {}, "
  double epoch = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count() + 1.0;

  static std::string root() {
    const char* src = std::getenv("COVOR_SOURCE_DIR");
    return src ? src : ".";
  }
  agent::AgentConfig config(int k, std::optional<double> linger = std::nullopt) const {
    const std::string g = gt.empty() ? root() + "/data/kitti00/00.txt" : gt;
    const std::string t = times.empty() ? root() + "/data/kitti00/times.txt" : times;
    const std::string text = "{\"agent_id\": " + std::to_string(k) + ", \"domain_id\": " + std::to_string(domain) +
                             ", \"rate\": " + std::to_string(rate) + ", \"linger_s\": " +
                             std::to_string(linger.value_or(linger_s)) + ", \"output_dir\": \"" +
                             (out / ("agent_" + std::to_string(k))).string() + "\", " + extra +
                             "\"scenario\": {\"gt\": \"" + g + "\", \"times\": \"" + t + "\", \"agents\": " +
                             std::to_string(agents) + ", \"seed\": " + std::to_string(seed) + "}}";
    auto c = agent::parseAgentConfig(writeConfig(name + std::to_string(k), text));
    c.epoch_unix = epoch;
    return c;
  }
  /// The first `n` frames of KITTI-00 as the scenario (0.1 s each).
  void firstFrames(int n) {
    std::ifstream gi(root() + "/data/kitti00/00.txt"), ti(root() + "/data/kitti00/times.txt");
    std::ofstream go(out / "gt.txt"), to(out / "times.txt");
    std::string line;
    for (int i = 0; i < n && std::getline(gi, line); ++i) go << line << '\n';
    for (int i = 0; i < n && std::getline(ti, line); ++i) to << line << '\n';
    gt = (out / "gt.txt").string();
    times = (out / "times.txt").string();
  }
  /// Agent k's daemon with a quiet logger (no sinks).
  std::unique_ptr<agent::AgentNode> node(int k, std::optional<double> linger = std::nullopt) const {
    return std::make_unique<agent::AgentNode>(config(k, linger), std::make_shared<spdlog::logger>("a" + std::to_string(k)));
  }
};
}  // namespace

TEST(AgentConfig, ErrorsNameTheKeyPath) {
  const char* src = std::getenv("COVOR_SOURCE_DIR");
  const std::string root = src ? src : ".";
  const std::string scen = "\"scenario\": {\"gt\": \"" + root + "/data/kitti00/00.txt\"}";
  EXPECT_EQ(errorPath("{" + scen + "}"), "/agent_id");
  EXPECT_EQ(errorPath("{\"agent_id\": \"one\", " + scen + "}"), "/agent_id");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"domain_id\": 300, " + scen + "}"), "/domain_id");
  EXPECT_EQ(errorPath("{\"agent_id\": 9, " + scen + "}"), "/agent_id");  // not in a swarm of 4
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"scenario\": {\"gt\": \"/nope.txt\"}}"), "/scenario/gt");
  {  // The scenario's files are read with the configuration, as the start reads them.
    const auto dir = std::filesystem::temp_directory_path();
    const std::string gt = root + "/data/kitti00/00.txt", bad = (dir / "covor_cfg_bad_gt.txt").string(),
                      times = (dir / "covor_cfg_times.txt").string();
    std::ofstream(bad) << "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 x 0\n";
    std::ofstream(times) << "0\n0.1\n0.2\n";
    auto scenario = [](const std::string& more) { return "{\"agent_id\": 1, \"scenario\": {" + more + "}}"; };
    EXPECT_EQ(errorPath(scenario("\"gt\": \"" + bad + "\"")), "/scenario/gt");
    EXPECT_EQ(errorPath(scenario("\"gt\": \"" + gt + "\", \"times\": \"" + times + "\"")), "/scenario/times");
    EXPECT_EQ(errorPath(scenario("\"gt\": \"" + gt + "\", \"agents\": 64, \"vo_trajectory\": \"" + gt + "\"")),
              "(no error)");  // 4541 poses: 70 for each of 64 agents
    EXPECT_EQ(errorPath(scenario("\"gt\": \"" + gt + "\", \"vo_trajectory\": \"" + bad + "\"")),
              "/scenario/vo_trajectory");
    EXPECT_EQ(errorPath(scenario("\"gt\": \"" + gt + "\", \"vo_trajectory\": \"/dev/zero\"")),
              "/scenario/vo_trajectory");
    std::ofstream(bad) << "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 1 0 1 0 0 0 0 1 0\n1 0 0 2 0 1 0 0 0 0 1 0\n";
    EXPECT_EQ(errorPath(scenario("\"gt\": \"" + bad + "\", \"agents\": 2")), "/scenario/agents");  // 3 poses
    EXPECT_EQ(errorPath(scenario("\"gt\": \"" + gt + "\", \"vo_trajectory\": \"" + bad + "\"")),
              "/scenario/vo_trajectory");  // 3 poses for 4541
  }
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"rate\": -2, " + scen + "}"), "/rate");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"colour\": 1, " + scen + "}"), "/colour");
  // A configuration fragment for Cyclone: XML, and no comma (Cyclone's list separator).
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"dds_config_extra\": \"Tracing on\", " + scen + "}"), "/dds_config_extra");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"peer_silence_s\": 1.5, " + scen + "}"), "/peer_silence_s");  // <= status_period_s
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"peer_silence_s\": -3, " + scen + "}"), "/peer_silence_s");
  // The wait for the peers: linger_max_s bounds it, so it is not shorter than linger_s.
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"linger_s\": 60, \"linger_max_s\": 30, " + scen + "}"), "/linger_max_s");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"linger_max_s\": -1, " + scen + "}"), "/linger_max_s");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"journal\": {\"keep_missions\": -1}, " + scen + "}"),
            "/journal/keep_missions");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"journal\": {\"keep_missions\": 2.5}, " + scen + "}"),
            "/journal/keep_missions");
  {
    const auto c = agent::parseAgentConfig(writeConfig("x", "{\"agent_id\": 1, \"linger_s\": 900, " + scen + "}"));
    EXPECT_EQ(c.linger_max_s, 900) << "a linger_s beyond the default maximum raises it";
  }
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"radio_kbit_s\": 0.5, " + scen + "}"), "/radio_kbit_s");  // not a radio
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"radio_kbit_s\": -16, " + scen + "}"), "/radio_kbit_s");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"dds_config_extra\": \"  \", " + scen + "}"), "/dds_config_extra");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"dds_config_extra\": \"<CycloneDDS>a,b</CycloneDDS>\", " + scen + "}"),
            "/dds_config_extra");
  EXPECT_EQ(errorPath("{\"agent_id\": 1}"), "/");  // the root: neither "scenario" nor "swarm"
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"ranging\": {\"source\": \"serial\", \"device\": "
                      "\"/dev/ttyACM0\", \"baud\": 12345}}"),
            "/ranging/baud");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"ranging\": {\"source\": \"serial\", \"device\": "
                      "\"/dev/ttyACM0\", \"protocol\": \"nooploop\"}}"),
            "/ranging/protocol");
  {  // A range pipe: a FIFO (made at the start when it is not there), in real time.
    const auto d = std::filesystem::temp_directory_path() / "covor_cfg_pipe";
    std::filesystem::remove_all(d);
    std::filesystem::create_directories(d);
    std::ofstream(d / "file") << "x";
    const auto pipe = [&](const std::string& path) {
      return "{\"agent_id\": 1, " + scen + ", \"ranging\": {\"source\": \"pipe\", \"pipe\": \"" + path + "\"}}";
    };
    EXPECT_EQ(errorPath(pipe((d / "new").string())), "(no error)");
    EXPECT_EQ(errorPath(pipe((d / "file").string())), "/ranging/pipe") << "a regular file";
    EXPECT_EQ(errorPath(pipe((d / "none" / "p").string())), "/ranging/pipe") << "no directory";
    EXPECT_EQ(errorPath("{\"agent_id\": 1, \"rate\": 2, " + scen + ", \"ranging\": {\"source\": \"pipe\", \"pipe\": \"" +
                        (d / "new").string() + "\"}}"),
              "/rate");
    std::filesystem::remove_all(d);
  }
  {  // The weight of a device's likely-NLOS ranges.
    const std::string csv = ", \"ranging\": {\"source\": \"serial\", \"device\": \"/dev/ttyUSB0\", \"nlos\": ";
    const auto c = agent::parseAgentConfig(
        writeConfig("nlos", "{\"agent_id\": 1, " + scen + csv + "{\"power_gap_db\": 10, \"sigma_scale\": 1}}}"));
    EXPECT_EQ(c.nlos.power_gap_db, 10.0);
    EXPECT_EQ(c.nlos.sigma_scale, 1.0);
    EXPECT_EQ(agent::parseAgentConfig(writeConfig("nlos", "{\"agent_id\": 1, " + scen + "}")).nlos.sigma_scale, 3.0);
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + csv + "{\"sigma_scale\": 0.5}}}"), "/ranging/nlos/sigma_scale");
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + csv + "{\"gap\": 3}}}"), "/ranging/nlos/gap");
  }
  {  // A ranging key that the chosen source would not read is refused, with the sources that read it.
    const auto ranging = [&](const std::string& keys) {
      return "{\"agent_id\": 1, " + scen + ", \"ranging\": {" + keys + "}}";
    };
    EXPECT_EQ(errorPath(ranging("\"source\": \"pipe\", \"pipe\": \"/tmp/covor_p\", \"sigma\": 0.1")),
              "/ranging/sigma")
        << "a pipe's rows carry their own sigma";
    EXPECT_EQ(errorPath(ranging("\"source\": \"none\", \"device\": \"/dev/ttyUSB0\"")), "/ranging/device");
    EXPECT_EQ(errorPath(ranging("\"source\": \"simulated\", \"nlos\": {\"sigma_scale\": 1}")), "/ranging/nlos")
        << "the simulator gives no powers";
    EXPECT_EQ(errorPath(ranging("\"source\": \"serial\", \"device\": \"/dev/ttyUSB0\", \"stamp_on_arrival\": true")),
              "/ranging/stamp_on_arrival");
    EXPECT_EQ(errorPath(ranging("\"device\": \"/dev/ttyUSB0\"")), "/ranging/device") << "the default source simulates";
    EXPECT_EQ(errorPath(ranging("\"source\": \"pipe\", \"pipe\": \"/tmp/covor_p\", \"latency_s\": 0.05, \"nlos\": {}")),
              "(no error)");
    EXPECT_EQ(errorPath(ranging("\"source\": \"serail\", \"device\": \"/dev/ttyUSB0\"")), "/ranging/source")
        << "a misspelt source is named as such, not as its keys";
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"odometry\": {\"source\": \"simulated\", \"kitti\": "
                        "\"/data/kitti\"}}"),
              "/odometry/kitti")
        << "an odometry key likewise";
    try {
      agent::parseAgentConfig(writeConfig("other", ranging("\"source\": \"csv\", \"csv\": \"x\", \"baud\": 9600")));
      ADD_FAILURE() << "no error";
    } catch (const config::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("read only with \"source\": \"serial\"; with \"source\": \"csv\" it "
                                            "would have no effect"),
                std::string::npos)
          << e.what();
    }
  }
  {  // A LinkTrack module's UART: 921600 baud unless given.
    const std::string lt = ", \"ranging\": {\"source\": \"serial\", \"device\": \"/dev/ttyUSB0\", \"protocol\": \"linktrack\"";
    EXPECT_EQ(agent::parseAgentConfig(writeConfig("lt", "{\"agent_id\": 1, " + scen + lt + ", \"anchor_ids\": [0, 9]}}"))
                  .serial.anchor_ids,
              (std::vector<std::uint32_t>{0, 9}));
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + lt + ", \"anchor_ids\": [0, 256]}}"), "/ranging/anchor_ids/1");
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + lt + ", \"anchor_ids\": 3}}"), "/ranging/anchor_ids");
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"ranging\": {\"source\": \"serial\", \"device\": "
                        "\"/dev/ttyUSB0\", \"anchor_ids\": [1]}}"),
              "/ranging/anchor_ids")
        << "the DWM1001 names its anchors itself";
    EXPECT_EQ(agent::parseAgentConfig(writeConfig("lt", "{\"agent_id\": 1, " + scen + lt + "}}")).serial.baud, 921600);
    EXPECT_EQ(agent::parseAgentConfig(writeConfig("lt", "{\"agent_id\": 1, " + scen + lt + ", \"baud\": 460800}}"))
                  .serial.baud,
              460800);
  }
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"rate\": 4, " + scen + ", \"ranging\": {\"source\": \"serial\", \"device\": "
                      "\"/dev/ttyACM0\"}}"),
            "/rate");  // a live UWB device runs in real time
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"ranging\": {\"source\": \"serial\", \"device\": "
                      "\"/dev/ttyACM0\", \"latency_s\": -0.1}}"),
            "/ranging/latency_s");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"odometry\": {\"source\": \"camera\"}}"),
            "/odometry/camera");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"odometry\": {\"source\": \"lidar\"}}"),
            "/odometry/source");
  {  // A KITTI folder is read as the start reads it: a times.txt short of the images.
    const auto k = std::filesystem::temp_directory_path() / "covor_cfg_kitti";
    std::filesystem::remove_all(k);
    std::filesystem::create_directories(k / "image_0");
    for (const char* f : {"000000.png", "000001.png"}) std::ofstream(k / "image_0" / f) << "x";
    std::ofstream(k / "calib.txt") << "P0: 7.07e+02 0 6.0e+02 0 0 7.07e+02 1.8e+02 0 0 0 1 0\n";
    const std::string images = ", \"odometry\": {\"source\": \"images\", \"kitti\": \"" + k.string() + "\"}}";
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + images), "(no error)");
    std::ofstream(k / "times.txt") << "0\n";
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + images), "/odometry/kitti");
    // So is a trajectory file: a line that is no pose.
    std::ofstream(k / "vo.tum") << "0 0 0 0 0 0 0 1\n0.1 0 0 x 0 0 0 1\n";
    const std::string traj = ", \"odometry\": {\"source\": \"trajectory\", \"trajectory\": \"" +
                             (k / "vo.tum").string() + "\"}}";
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + traj), "/odometry/trajectory");
    std::ofstream(k / "vo.tum") << "0 0 0 0 0 0 0 1\n0.1 0 0 1 0 0 0 1\n";
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + traj), "(no error)");
    EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen +
                        ", \"odometry\": {\"source\": \"trajectory\", \"trajectory\": \"/dev/zero\"}}"),
              "/odometry/trajectory")
        << "not a regular file: read whole, it would never end";
    std::filesystem::remove_all(k);
  }
  // A live camera: real time, a device, a calibration with its size and a
  // distortion of 4 or 5 numbers.
  const std::string cam = "\"camera\": {\"device\": \"/dev/video0\"}";
  const std::string cal = "\"fx\": 700, \"fy\": 700, \"cx\": 320, \"cy\": 240";
  // The odometry section of a camera with this calibration (and camera) body.
  auto cameraError = [&](const std::string& calibration, const std::string& camera = "", const std::string& top = "") {
    return errorPath("{\"agent_id\": 1, " + top + scen + ", \"odometry\": {\"source\": \"camera\", " +
                     (camera.empty() ? cam : camera) +
                     (calibration.empty() ? "" : ", \"calibration\": {" + calibration + "}") + "}}");
  };
  const std::string sized = cal + ", \"width\": 640, \"height\": 480";
  EXPECT_EQ(cameraError(""), "/odometry/calibration");
  EXPECT_EQ(cameraError(sized, cam, "\"rate\": 5, "), "/rate");
  EXPECT_EQ(cameraError(cal), "/odometry/calibration/width");
  EXPECT_EQ(cameraError(sized + ", \"distortion\": [0.1, 0]"), "/odometry/calibration/distortion");
  EXPECT_EQ(cameraError(sized + ", \"distortion\": [0.1, 0, \"x\", 0]"), "/odometry/calibration/distortion/2");
  EXPECT_EQ(cameraError(sized, "\"camera\": {\"device\": \"0\", \"width\": 1280}"), "/odometry/camera/width");
  EXPECT_EQ(cameraError("\"fx\": -1, \"fy\": 700, \"cx\": 320, \"cy\": 240, \"width\": 640, \"height\": 480"),
            "/odometry/calibration/fx");
  // A distortion that folds the image over (no usable undistorted view).
  EXPECT_EQ(cameraError(sized + ", \"distortion\": [-90, 0, 0, 0]"), "/odometry/calibration/distortion");
  EXPECT_EQ(cameraError(sized + ", \"distortion\": [-0.28, 0.08, 0, 0, 0]"), "(no error)");
  // Another VO's poses on a ROS 2 topic (docs/external_odometry.md).
  auto ros2Error = [&](const std::string& body, const std::string& top = "") {
    return errorPath("{\"agent_id\": 1, " + top + scen + ", \"odometry\": {\"source\": \"ros2\"" +
                     (body.empty() ? "" : ", \"ros2\": {" + body + "}") + "}}");
  };
  const std::string topic = "\"topic\": \"/vins_estimator/odometry\"";
  EXPECT_EQ(ros2Error(""), "/odometry/ros2");
  EXPECT_EQ(ros2Error("\"type\": \"nav_msgs/msg/Odometry\""), "/odometry/ros2/topic");
  EXPECT_EQ(ros2Error("\"topic\": \"vins/odometry\""), "/odometry/ros2/topic");  // not absolute
  EXPECT_EQ(ros2Error("\"topic\": \"/vins/2odom\""), "/odometry/ros2/topic");
  EXPECT_EQ(ros2Error(topic, "\"rate\": 2, "), "/rate");
  EXPECT_EQ(ros2Error(topic + ", \"type\": \"nav_msgs/msg/Path\""), "/odometry/ros2/type");
  EXPECT_EQ(ros2Error(topic + ", \"domain_id\": 233"), "/odometry/ros2/domain_id");
  EXPECT_EQ(ros2Error(topic + ", \"dds_config\": \"<CycloneDDS/>\""), "/odometry/ros2/dds_config");  // swarm's domain
  EXPECT_EQ(ros2Error(topic + ", \"camera_in_child\": \"rep103\""), "/odometry/ros2/camera_in_child");
  EXPECT_EQ(ros2Error(topic + ", \"camera_in_child\": {\"t\": [0, 0, 0], \"q_xyzw\": [0, 0, 0, 2]}"),
            "/odometry/ros2/camera_in_child/q_xyzw");
  EXPECT_EQ(ros2Error(topic + ", \"camera_in_child\": {\"t\": [0, 0, 0], \"q_xyzw\": [0, 0, 0, 1], \"scale\": 2}"),
            "/odometry/ros2/camera_in_child/scale");
  EXPECT_EQ(ros2Error(topic + ", \"stamp\": \"now\""), "/odometry/ros2/stamp");
  EXPECT_EQ(ros2Error(topic + ", \"latency_s\": 0.02"), "/odometry/ros2/latency_s");  // only with arrival stamps
  EXPECT_EQ(ros2Error(topic + ", \"stamp\": \"arrival\", \"latency_s\": 2"), "/odometry/ros2/latency_s");
  EXPECT_EQ(ros2Error(topic + ", \"max_gap_s\": 0"), "/odometry/ros2/max_gap_s");
  EXPECT_EQ(ros2Error(topic + ", \"keyframes\": {\"min_distance\": 0.1, \"min_motion\": 0.5}"),
            "/odometry/ros2/keyframes/min_motion");
  EXPECT_EQ(ros2Error(topic + ", \"keyframes\": {\"every\": 3}"), "/odometry/ros2/keyframes/every");
  EXPECT_EQ(ros2Error(topic + ", \"noise\": {\"sigma_rot\": 0}"), "/odometry/ros2/noise/sigma_rot");
  EXPECT_EQ(ros2Error(topic + ", \"colour\": 1"), "/odometry/ros2/colour");
  EXPECT_EQ(ros2Error(topic + ", \"camera_in_child\": \"optical\", \"stamp\": \"arrival\", \"latency_s\": 0.03"),
            "(no error)");
  // The transform on /tf: from a metric "ros2" odometry only.
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"tf_output\": {}}"), "/tf_output");  // simulated odometry
  EXPECT_EQ(ros2Error(topic, "\"tf_output\": {}, "), "/tf_output");  // the scenario's agents are monocular
  const std::string metric = "\"swarm\": {\"agents\": [{\"id\": 1, \"S_G_L\": {\"t\": [0, 0, 0], \"q_xyzw\": [0, 0, 0, 1]}, "
                             "\"monocular\": false}]}";
  auto tfError = [&](const std::string& tf) {
    return errorPath("{\"agent_id\": 1, " + metric + ", \"odometry\": {\"source\": \"ros2\", \"ros2\": {" + topic +
                     "}}, \"ranging\": {\"source\": \"none\"}, \"tf_output\": {" + tf + "}}");
  };
  EXPECT_EQ(tfError(""), "(no error)");
  {  // A metric VIO's resets are looked for by default (50 m/s), a monocular VO's not.
    const std::string metric_cfg = writeConfig("metric", "{\"agent_id\": 1, " + metric + ", \"odometry\": {\"source\": "
                                               "\"ros2\", \"ros2\": {" + topic + "}}, \"ranging\": {\"source\": \"none\"}}");
    EXPECT_EQ(agent::parseAgentConfig(metric_cfg).ros2.odometry.max_speed, 50.0);
    EXPECT_EQ(agent::parseAgentConfig(metric_cfg).ros2.odometry.sigma_log_scale, 0.003);
    const std::string mono_cfg = writeConfig("mono", "{\"agent_id\": 1, " + scen + ", \"odometry\": {\"source\": "
                                             "\"ros2\", \"ros2\": {" + topic + "}}}");
    EXPECT_EQ(agent::parseAgentConfig(mono_cfg).ros2.odometry.max_speed, 0.0);
    EXPECT_EQ(agent::parseAgentConfig(mono_cfg).ros2.odometry.sigma_log_scale, 0.03);
    // Its jumps and turns are, in the VO's own units: keyframe spacings, degrees per second.
    EXPECT_EQ(agent::parseAgentConfig(mono_cfg).ros2.odometry.max_step_spacings, 10.0);
    EXPECT_NEAR(agent::parseAgentConfig(mono_cfg).ros2.odometry.max_turn_rate, 4.0 * M_PI, 1e-12);
  }
  EXPECT_EQ(ros2Error(topic + ", \"max_step_spacings\": -1"), "/odometry/ros2/max_step_spacings");
  EXPECT_EQ(ros2Error(topic + ", \"publisher_host\": \"\""), "/odometry/ros2/publisher_host");
  EXPECT_EQ(ros2Error(topic + ", \"publisher_host\": 3"), "/odometry/ros2/publisher_host");
  EXPECT_EQ(ros2Error(topic + ", \"max_turn_rate_deg_s\": \"fast\""), "/odometry/ros2/max_turn_rate_deg_s");
  EXPECT_EQ(tfError("\"parent_frame\": \"\""), "/tf_output/parent_frame");
  EXPECT_EQ(tfError("\"period_s\": 0"), "/tf_output/period_s");
  EXPECT_EQ(tfError("\"dds_config\": \"<CycloneDDS/>\""), "/tf_output/dds_config");  // the swarm's domain
  EXPECT_EQ(tfError("\"domain_id\": 3, \"dds_config\": \"<CycloneDDS/>\""), "(no error)");
  EXPECT_EQ(tfError("\"frame\": \"odom\""), "/tf_output/frame");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"odometry\": {\"source\": \"video\", \"video\": \"/nope.avi\", "
                      "\"calibration\": {" + cal + "}}}"),
            "/odometry/video");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"fusion\": {\"solver\": {\"window\": 0}}}"),
            "/fusion/solver/window");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"swarm\": {\"agents\": [{\"id\": 1, \"S_G_L\": {\"t\": [0,0], "
                      "\"q_xyzw\": [0,0,0,1]}}]}}"),
            "/swarm/agents/0/S_G_L/t");
  EXPECT_NE(errorPath("{\"agent_id\": 1, " + scen).find("covor_cfg_x.json"), std::string::npos);  // truncated
  // A number JSON cannot hold is a ConfigError naming the file, not an
  // escaping nlohmann exception (found by tests/fuzz).
  EXPECT_NE(errorPath("{\"agent_id\": 1e400, " + scen + "}").find("covor_cfg_x.json"), std::string::npos);
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"dds_security\": {\"identity_ca\": \"/nope.pem\"}}"),
            "/dds_security/identity_ca");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"dds_security\": {\"cert\": \"x\"}}"),
            "/dds_security/cert");
  // A robot's network.
  auto netError = [&](const std::string& body, const std::string& more = "") {
    return errorPath("{\"agent_id\": 1, " + scen + more + ", \"dds_network\": {" + body + "}}");
  };
  EXPECT_EQ(netError("\"interface\": \"wlan0\", \"peers\": [\"10.0.0.2\", \"rover3.local\", \"fe80::1\"]"),
            "(no error)");
  EXPECT_EQ(netError("\"interface\": \"wlan0\", \"multicast\": true"), "(no error)");
  EXPECT_EQ(netError("\"peers\": [\"10.0.0.2\"]"), "/dds_network/interface");
  EXPECT_EQ(netError("\"interface\": \"wlan0 \", \"peers\": [\"10.0.0.2\"]"), "/dds_network/interface");
  EXPECT_EQ(netError("\"interface\": \"wlan0\""), "/dds_network/peers");
  EXPECT_EQ(netError("\"interface\": \"wlan0\", \"peers\": \"10.0.0.2\""), "/dds_network/peers");
  EXPECT_EQ(netError("\"interface\": \"wlan0\", \"peers\": [\"10.0.0.2\", 7]"), "/dds_network/peers/1");
  EXPECT_EQ(netError("\"interface\": \"wlan0\", \"peers\": [\"10.0.0.2\", \"a\\\"/><x\"]"),
            "/dds_network/peers/1");
  EXPECT_EQ(netError("\"interface\": \"wlan0\", \"multicast\": true, \"max_participants\": 1"),
            "/dds_network/max_participants");
  EXPECT_EQ(netError("\"interface\": \"wlan0\", \"multicast\": true", ", \"dds_config\": \"<CycloneDDS/>\""),
            "/dds_network");
  EXPECT_EQ(netError("\"interface\": \"wlan0\", \"multicast\": true", ", \"dds_multicast\": true"), "/dds_network");
  // A narrow radio announces itself to fewer participant ports, unless told.
  auto maxParticipants = [&](const std::string& body, const std::string& more) {
    return agent::parseAgentConfig(writeConfig("narrow", "{\"agent_id\": 1, " + scen + more +
                                                              ", \"dds_network\": {" + body + "}}"))
        .dds_network->max_participants;
  };
  const std::string wlan = "\"interface\": \"wlan0\", \"peers\": [\"10.0.0.2\"]";
  EXPECT_EQ(maxParticipants(wlan, ""), 20);
  EXPECT_EQ(maxParticipants(wlan, ", \"radio_kbit_s\": 16"), net::kNarrowRadioMaxParticipants);
  EXPECT_EQ(maxParticipants(wlan + ", \"max_participants\": 9", ", \"radio_kbit_s\": 16"), 9);
  // How often a robot announces itself: every 5 s, and at Cyclone's 30 s on
  // a narrow radio, unless told.
  EXPECT_EQ(netError(wlan + ", \"announce_period_s\": 0.5"), "/dds_network/announce_period_s");
  EXPECT_EQ(netError(wlan + ", \"announce_period_s\": 31"), "/dds_network/announce_period_s");
  auto spdp = [&](const std::string& more) {
    const std::string xml =
        agent::ddsXml(agent::parseAgentConfig(writeConfig("announce", "{\"agent_id\": 1, " + scen + more + "}")));
    const auto at = xml.find("<SPDPInterval>");
    return at == std::string::npos ? std::string("(none)") : xml.substr(at + 14, xml.find('<', at + 14) - at - 14);
  };
  const std::string mcast = ", \"dds_network\": {\"interface\": \"wlan0\", \"multicast\": true";
  EXPECT_EQ(spdp(mcast + "}"), "5000 ms");
  EXPECT_EQ(spdp(", \"dds_network\": {" + wlan + "}"), "5000 ms");
  EXPECT_EQ(spdp(", \"dds_network\": {" + wlan + "}, \"radio_kbit_s\": 16"), "30000 ms");
  EXPECT_EQ(spdp(mcast + "}, \"radio_kbit_s\": 16"), "30000 ms");
  EXPECT_EQ(spdp(mcast + ", \"announce_period_s\": 2}, \"radio_kbit_s\": 16"), "2000 ms");
  EXPECT_EQ(spdp(", \"dds_network\": {" + wlan + ", \"announce_period_s\": 10}"), "10000 ms");
  EXPECT_EQ(spdp(", \"dds_multicast\": true"), "5000 ms");  // the loopback default
  EXPECT_EQ(spdp(""), "5000 ms");
  EXPECT_EQ(spdp(", \"dds_multicast\": true, \"radio_kbit_s\": 16"), "30000 ms");
  // What the announcements send: one datagram with multicast, max_participants
  // + 1 to every peer address with unicast; --check says it.
  {
    net::NetworkConfig n;
    n.interface = "wlan0";
    n.multicast = true;
    EXPECT_NEAR(net::announceKbitS(n, 5), 360 * 8 / 5.0 / 1000, 1e-12);
    n.multicast = false;
    n.peers = {"10.0.0.2", "10.0.0.3", "10.0.0.4"};
    EXPECT_NEAR(net::announceKbitS(n, 5), 21 * 3 * 360 * 8 / 5.0 / 1000, 1e-12);  // 36.3 kbit/s
    n.max_participants = 4;
    EXPECT_NEAR(net::announceKbitS(n, 30), 5 * 3 * 360 * 8 / 30.0 / 1000, 1e-12);
    const std::string said = agent::describe(agent::parseAgentConfig(writeConfig(
        "announce", "{\"agent_id\": 1, " + scen + ", \"dds_network\": {\"interface\": \"wlan0\", \"peers\": "
                    "[\"10.0.0.2\", \"10.0.0.3\", \"10.0.0.4\"]}}")));
    EXPECT_NE(said.find("announced every 5 s to 21 ports of each peer (about 36.3 kbit/s"), std::string::npos) << said;
  }
  // DDS's timing: sparse for a narrow radio, or when asked (a large swarm).
  auto sparse = [&](const std::string& more) {
    return agent::parseAgentConfig(writeConfig("timing", "{\"agent_id\": 1, " + scen + more + "}")).sparse_dds_timing;
  };
  EXPECT_FALSE(sparse(""));
  EXPECT_TRUE(sparse(", \"radio_kbit_s\": 16"));
  EXPECT_TRUE(sparse(", \"dds_timing\": \"sparse\""));
  EXPECT_FALSE(sparse(", \"radio_kbit_s\": 16, \"dds_timing\": \"lan\""));
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"dds_timing\": \"fast\", " + scen + "}"), "/dds_timing");
  // The pose output: a ROS 2 topic name, a frame, a domain.
  auto poseError = [&](const std::string& body) {
    return errorPath("{\"agent_id\": 1, " + scen + ", \"pose_output\": {" + body + "}}");
  };
  EXPECT_EQ(poseError(""), "(no error)");
  EXPECT_EQ(poseError("\"topic\": \"covor/pose\""), "/pose_output/topic");
  EXPECT_EQ(poseError("\"topic\": \"/covor/9pose\""), "/pose_output/topic");
  EXPECT_EQ(poseError("\"frame_id\": \"\""), "/pose_output/frame_id");
  EXPECT_EQ(poseError("\"domain_id\": 233"), "/pose_output/domain_id");
  EXPECT_EQ(poseError("\"covariance_period_s\": 0"), "/pose_output/covariance_period_s");
  EXPECT_EQ(poseError("\"rate_hz\": 10"), "/pose_output/rate_hz");
  const std::string pose_xml = writeConfig("pose_xml", "<CycloneDDS/>");
  EXPECT_EQ(poseError("\"dds_config\": \"file://" + pose_xml + "\""), "/pose_output/dds_config");  // swarm's domain
  EXPECT_EQ(poseError("\"domain_id\": 5, \"dds_config\": \"file://" + pose_xml + "\""), "(no error)");
  EXPECT_EQ(poseError("\"domain_id\": 5, \"dds_config\": \"file:///nonexistent/cyclonedds.xml\""),
            "/pose_output/dds_config");
  // In a secure swarm the (unsecured) pose output must be on another domain.
  // The credential files are only checked to exist here.
  const std::string f = "\"" + root + "/README.md\"";
  const std::string sec = "\"dds_security\": {\"identity_ca\": " + f + ", \"identity_certificate\": " + f +
                          ", \"private_key\": " + f + ", \"permissions_ca\": " + f + ", \"governance\": " + f +
                          ", \"permissions\": " + f + "}, ";
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"domain_id\": 7, " + sec + scen + ", \"pose_output\": {}}"),
            "/pose_output/domain_id");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"domain_id\": 7, " + sec + scen + ", \"pose_output\": {\"domain_id\": 0}}"),
            "(no error)");
  // A key handed over as a systemd credential is there only inside its
  // service: it is noted, and the start refuses it when it is not there.
  EXPECT_EQ(agent::credentialUnit("/run/credentials/covor-agent.service/agent.key"), "covor-agent.service");
  EXPECT_EQ(agent::credentialUnit("/run/credentials/covor-agent.service/"), std::nullopt);
  EXPECT_EQ(agent::credentialUnit("/run/credentials/agent.key"), std::nullopt);
  EXPECT_EQ(agent::credentialUnit("/etc/covor/agent.key"), std::nullopt);
  const std::string cred = "\"/run/credentials/covor-agent.service/agent.key\"";
  const std::string sec_cred = "\"dds_security\": {\"identity_ca\": " + f + ", \"identity_certificate\": " + f +
                               ", \"private_key\": " + cred + ", \"permissions_ca\": " + f +
                               ", \"governance\": " + f + ", \"permissions\": " + f + "}, ";
  {
    const auto c = agent::parseAgentConfig(writeConfig("cred", "{\"agent_id\": 1, " + sec_cred + scen + "}"));
    ASSERT_EQ(c.systemd_credentials.size(), 1u);
    EXPECT_EQ(c.systemd_credentials[0].file, "/run/credentials/covor-agent.service/agent.key");
    const auto e = agent::missingCredential(c);
    ASSERT_TRUE(e);
    EXPECT_EQ(e->path().substr(e->path().find(':')), ":/dds_security/private_key");
    // A start outside the service: a configuration error (exit 2), before DDS.
    auto log = std::make_shared<spdlog::logger>("a1", std::make_shared<spdlog::sinks::null_sink_mt>());
    agent::AgentNode node(c, log);
    EXPECT_THROW(node.start(), config::ConfigError);
  }
  // Anywhere else a missing file is an error, as before.
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"dds_security\": {\"identity_ca\": \"/run/credentials/x.pem\"}}"),
            "/dds_security/identity_ca");
  // The shipped samples parse (paths relative to the repository).
  std::filesystem::current_path(root);
  EXPECT_NO_THROW(agent::parseAgentConfig(root + "/config/swarm_sim_agent.json"));
  EXPECT_NO_THROW(agent::parseAgentConfig(root + "/config/rover.json"));
}

// covor-agent --print-config: every setting in effect, defaults included,
// and a file of it parses to the same configuration and prints the same.
TEST(AgentConfig, TheConfigurationInEffectParsesToTheSameSettings) {
  const char* src = std::getenv("COVOR_SOURCE_DIR");
  const std::string root = src ? src : ".";
  const auto dir = std::filesystem::temp_directory_path() / "covor_cfg_effective";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "vo.tum") << "0 0 0 0 0 0 0 1\n0.1 0.1 0 0 0 0 0 1\n";
  const std::string swarm = R"("swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}},
                                      {"id": 2, "S_G_L": {"t": [5, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "l_C_ant": [0, -0.2, 0]}],
                           "anchors": [{"id": 7, "p_G": [0, -5, 20]}]})";
  const std::string odo = R"("odometry": {"source": "trajectory", "trajectory": ")" + (dir / "vo.tum").string() + "\"}";
  std::filesystem::current_path(root);  // the samples' paths are relative to the repository
  const std::vector<std::string> files = {
      root + "/config/swarm_sim_agent.json", root + "/config/rover.json", root + "/config/rover_vio.json",
      writeConfig("eff_pipe", "{\"agent_id\": 1, " + swarm + ", " + odo +
                                  R"(, "ranging": {"source": "pipe", "pipe": "/tmp/covor_eff_pipe", "nlos": {"sigma_scale": 1}}})"),
      writeConfig("eff_lt", "{\"agent_id\": 2, \"dds_network\": {\"interface\": \"lo\", \"peers\": [\"127.0.0.1\"]}, " +
                                swarm + ", " + odo +
                                R"(, "ranging": {"source": "serial", "device": "/dev/ttyUSB0", "protocol": "linktrack",
                                   "anchor_ids": [7]}, "journal": {"path": "/tmp/j.covor"}})")};
  for (const auto& f : files) {
    SCOPED_TRACE(f);
    config::EffectiveConfig e1, e2;
    const auto c1 = agent::parseAgentConfig(f, &e1);
    const auto printed = (dir / "effective.json").string();
    std::ofstream(printed) << e1.json().dump(2);
    const auto c2 = agent::parseAgentConfig(printed, &e2);
    EXPECT_EQ(e1.json(), e2.json());
    EXPECT_EQ(agent::describe(c1), agent::describe(c2));
    EXPECT_EQ(agent::fusionSettings(c1), agent::fusionSettings(c2));
    // Every default is there, and what the file left out stays out.
    const auto& j = e1.json();
    EXPECT_EQ(j.at("fusion").at("solver").at("window"), c1.solver.window);
    EXPECT_EQ(j.at("journal").at("sync_period_s"), c1.journal.sync_period_s);
    EXPECT_EQ(j.at("linger_max_s"), c1.linger_max_s);
    EXPECT_EQ(j.at("pose_output").at("enabled"), c1.pose_output.enabled);
    EXPECT_EQ(j.at("ranging").at("source"), c1.ranging_source);
    EXPECT_FALSE(j.contains("dds_config")) << "no whole Cyclone configuration given";
    EXPECT_EQ(j.contains("dds_participants"), !c1.dds_network.has_value()) << "the loopback default's only";
    if (c1.ranging_source == "serial") {
      EXPECT_EQ(j.at("ranging").at("baud"), c1.serial.baud);
      EXPECT_EQ(j.at("ranging").at("sigma"), c1.serial.decoder.sigma);
    } else {
      EXPECT_FALSE(j.at("ranging").contains("sigma")) << "read only for a serial device";
    }
  }
  config::EffectiveConfig e;
  agent::parseAgentConfig(files[4], &e);
  EXPECT_EQ(e.json().at("ranging").at("anchor_ids"), nlohmann::json::array({7}));
  EXPECT_EQ(e.json().at("ranging").at("baud"), 921600);
  EXPECT_EQ(e.json().at("swarm").at("agents").at(1).at("l_C_ant"), nlohmann::json::array({0.0, -0.2, 0.0}));
  EXPECT_EQ(e.json().at("dds_network").at("peers"), nlohmann::json::array({"127.0.0.1"}));
  EXPECT_EQ(e.json().at("journal").at("path"), "/tmp/j.covor");
  std::filesystem::remove_all(dir);
}

TEST(AgentNode, RefusedCredentialsFailTheStart) {
  // DDS Security with another robot's permissions (its subject does not match
  // the certificate): start() throws before any thread runs, so the daemon
  // exits with code 1 (before, it stopped with 0). Domain 108.
  const char* src = std::getenv("COVOR_SOURCE_DIR");
  const std::string root = src ? src : ".";
  const auto dir = std::filesystem::temp_directory_path() / "covor_certs_test";
  std::filesystem::remove_all(dir);
  ASSERT_EQ(std::system((root + "/scripts/swarm-certs " + dir.string() + " 1 2 > /dev/null").c_str()), 0);
  auto cfgWith = [&](const std::string& permissions, const std::string& crl = "") {
    const std::string d = dir.string() + "/";
    const std::string crl_key = crl.empty() ? "" : ", \"crl\": \"" + d + crl + "\"";
    return agent::parseAgentConfig(writeConfig(
        "sec", "{\"agent_id\": 1, \"domain_id\": 108, \"output_dir\": \"" + d + "out\", \"scenario\": {\"gt\": \"" +
                   root + "/data/kitti00/00.txt\", \"agents\": 2}, \"dds_security\": {\"identity_ca\": \"" + d +
                   "ca.pem\", \"identity_certificate\": \"" + d + "agent_1.pem\", \"private_key\": \"" + d +
                   "agent_1.key\", \"permissions_ca\": \"" + d + "ca.pem\", \"governance\": \"" + d +
                   "governance.p7s\", \"permissions\": \"" + d + permissions + "\"" + crl_key + "}}"));
  };
  // Cyclone's access control parses no governance that names a domain beyond
  // 230: such a secure swarm is a configuration error, with its key.
  {
    try {
      const std::string d = dir.string() + "/";
      agent::parseAgentConfig(writeConfig(
          "sec231", "{\"agent_id\": 1, \"domain_id\": 231, \"output_dir\": \"" + d + "out\", \"scenario\": {\"gt\": \"" +
                        root + "/data/kitti00/00.txt\", \"agents\": 2}, \"dds_security\": {\"identity_ca\": \"" + d +
                        "ca.pem\", \"identity_certificate\": \"" + d + "agent_1.pem\", \"private_key\": \"" + d +
                        "agent_1.key\", \"permissions_ca\": \"" + d + "ca.pem\", \"governance\": \"" + d +
                        "governance.p7s\", \"permissions\": \"" + d + "permissions_1.p7s\"}}"));
      ADD_FAILURE() << "a secure swarm on domain 231 was taken";
    } catch (const config::ConfigError& e) {
      std::printf("  %s\n", e.what());
      EXPECT_NE(std::string(e.what()).find(":/domain_id: 231: DDS Security (Cyclone's governance and permissions) "
                                           "takes domain ids 0 to 230 only"),
                std::string::npos);
    }
  }
  auto log = std::make_shared<spdlog::logger>("a1", std::make_shared<spdlog::sinks::null_sink_mt>());
  {
    agent::AgentNode node(cfgWith("permissions_2.p7s"), log);
    EXPECT_THROW(node.start(), net::DdsError);
  }
  {
    agent::AgentNode node(cfgWith("permissions_1.p7s", "crl.pem"), log);  // its own: accepted
    EXPECT_NO_THROW(node.start());
    node.requestStop();
    node.wait();
    // status.json says until when the credentials are valid: the first to
    // end of scripts/swarm-certs' 10-year certificates and CRL.
    std::ifstream in(dir / "out" / "status.json");
    const auto st = nlohmann::json::parse(in, nullptr, false);
    ASSERT_TRUE(st.contains("security")) << st.dump();
    const double days = st["security"]["days_left"].get<double>();
    EXPECT_GE(days, 3640);
    EXPECT_LE(days, 3653);
    EXPECT_EQ(st["security"]["valid_until"].get<std::string>().size(), 10u);
  }
  // Once the CA revoked robot 1's certificate, a node that has the new CRL
  // refuses it (peers with the CRL refuse its handshake the same way).
  ASSERT_EQ(std::system((root + "/scripts/swarm-certs " + dir.string() + " --revoke 1 > /dev/null").c_str()), 0);
  {
    agent::AgentNode node(cfgWith("permissions_1.p7s", "crl.pem"), log);
    EXPECT_THROW(node.start(), net::DdsError);
  }
}

TEST(AgentNode, ThreeAgentsInOneProcessAgree) {
  // No global state: three daemons share this process (and one DDS domain).
  InProcessSwarm swarm("inproc", 106);
  swarm.agents = 3;
  swarm.seed = 2;
  const auto& out = swarm.out;
  std::vector<std::unique_ptr<agent::AgentNode>> nodes;
  for (int k = 1; k <= 3; ++k) nodes.push_back(swarm.node(k));
  for (auto& n : nodes) n->start();
  // The fusion threads show progress often enough for the systemd watchdog
  // (fed while it is under WatchdogSec / 2 = 5 s), the final solves included.
  std::chrono::steady_clock::duration quiet{};
  for (bool running = true; running;) {
    running = false;
    for (auto& n : nodes) {
      if (n->finished()) continue;
      quiet = std::max(quiet, n->sinceFusionProgress());
      running = true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  for (auto& n : nodes) n->wait();
  for (auto& n : nodes) EXPECT_TRUE(n->finished());
  std::printf("longest time without fusion progress: %.3f s\n", std::chrono::duration<double>(quiet).count());
  EXPECT_LT(quiet, std::chrono::seconds(3));
  double max_diff = 0;
  for (int a = 1; a <= 3; ++a) {
    const auto ref = vo::readTum((out / "agent_1" / ("agent_" + std::to_string(a) + ".tum")).string());
    EXPECT_GT(ref.size(), 100u);
    for (int k = 2; k <= 3; ++k) {
      const auto other = vo::readTum((out / ("agent_" + std::to_string(k)) / ("agent_" + std::to_string(a) + ".tum")).string());
      ASSERT_EQ(other.size(), ref.size());
      for (std::size_t i = 0; i < ref.size(); ++i)
        max_diff = std::max(max_diff, (other[i].S_W_C.translation() - ref[i].S_W_C.translation()).norm());
    }
  }
  std::printf("in-process replicas: max difference %.2e m\n", max_diff);
  EXPECT_LT(max_diff, 0.01);
  // What each fusion thread did, as status.json reports it.
  for (int k = 1; k <= 3; ++k) {
    std::ifstream in(out / ("agent_" + std::to_string(k)) / "status.json");
    const auto st = nlohmann::json::parse(in);
    const auto& f = st.at("fusion");
    std::printf("agent %d: %s\n", k, f.dump().c_str());
    EXPECT_GT(f.at("solves").get<std::uint64_t>(), 10u);
    EXPECT_LE(f.at("solves").get<std::uint64_t>(), f.at("updates").get<std::uint64_t>());
    EXPECT_GT(f.at("fusion_ms").get<double>(), 0.0);
    for (const char* a : {"1", "2", "3"}) EXPECT_TRUE(f.at("scale_observed").at(a).get<bool>()) << a;
    // The process's memory (three agents share it here).
    const auto& mem = st.at("process");
    std::printf("agent %d: process %s\n", k, mem.dump().c_str());
    EXPECT_GT(mem.at("rss_mb").get<double>(), 5.0);
    EXPECT_GE(mem.at("peak_rss_mb").get<double>(), mem.at("rss_mb").get<double>());
    EXPECT_LT(mem.at("peak_rss_mb").get<double>(), 4096.0);
  }
}

namespace covor {
namespace {

// A daemon restarted after its peers have left starts from its journal: it
// ends with the same estimate of every agent as before, bit for bit, although
// no peer is there to send anything again. Without the journal it would hold
// only its own measurements.
TEST(AgentNode, ARestartAfterThePeersLeftLosesNothing) {
  InProcessSwarm swarm("restart", 111);
  swarm.rate = 50;
  swarm.seed = 4;
  const auto& out = swarm.out;
  swarm.firstFrames(1500);  // 150 s of KITTI-00, split between two agents
  auto readAll = [&](int k) {
    std::vector<vo::Trajectory> t;
    for (int a = 1; a <= 2; ++a)
      t.push_back(vo::readTum((out / ("agent_" + std::to_string(k)) / ("agent_" + std::to_string(a) + ".tum")).string()));
    return t;
  };
  auto status = [&](int k) {
    std::ifstream in(out / ("agent_" + std::to_string(k)) / "status.json");
    return nlohmann::json::parse(in);
  };
  {
    std::vector<std::unique_ptr<agent::AgentNode>> nodes;
    for (int k = 1; k <= 2; ++k) nodes.push_back(swarm.node(k, 30));
    for (auto& n : nodes) n->start();
    for (auto& n : nodes) n->wait();
  }
  const auto before = readAll(2);
  const auto first = status(2);
  ASSERT_GT(before[0].size(), 20u);
  ASSERT_GT(before[1].size(), 20u);
  const auto journalled = first.at("journal").at("records_written").get<std::uint64_t>();
  EXPECT_EQ(first.at("journal").at("records_lost").get<std::uint64_t>(), 0u);
  // Agent 2 again, alone: agent 1 has gone for good.
  {
    const auto node = swarm.node(2, 1.0);
    node->start();
    node->wait();
  }
  const auto after = readAll(2);
  const auto second = status(2);
  std::printf("journal: %llu measurements written in the first run, %llu restored\n",
              static_cast<unsigned long long>(journalled),
              static_cast<unsigned long long>(second.at("journal").at("restored").get<std::uint64_t>()));
  EXPECT_EQ(second.at("journal").at("restored").get<std::uint64_t>(), journalled);
  EXPECT_EQ(second.at("counters").at("keyframes"), first.at("counters").at("keyframes"));
  EXPECT_EQ(second.at("counters").at("inter_ranges"), first.at("counters").at("inter_ranges"));
  EXPECT_EQ(second.at("counters").at("anchor_ranges"), first.at("counters").at("anchor_ranges"));
  EXPECT_EQ(second.at("counters").at("rejected"), first.at("counters").at("rejected"));
  // Nothing new went to the journal: its own sources only sent duplicates,
  // and they ended with the counts of the first run.
  EXPECT_EQ(second.at("journal").at("records_written").get<std::uint64_t>(), 0u);
  EXPECT_EQ(second.at("journal").at("statuses_written").get<std::uint64_t>(), 0u);
  // The first run journalled agent 1's done and complete statuses (one
  // record when the first status heard said both) and its own counts when its
  // sources ended (journal format 2).
  EXPECT_EQ(first.at("journal").at("format"), 2);
  EXPECT_GE(first.at("journal").at("statuses_written").get<std::uint64_t>(), 2u);
  EXPECT_EQ(second.at("journal").at("restored_statuses"), first.at("journal").at("statuses_written"));
  // How each run ended (status.json "mission_end"): the first with its peer
  // complete; the second, alone, complete too, as soon as its own sources
  // had ended: the journal says that agent 1 held all of agent 2's data and
  // what agent 1 announced is here. Before 0.2.12 it waited out linger_s and
  // said it was incomplete.
  std::printf("mission end: first run %s, second %s\n", first.at("mission_end").dump().c_str(),
              second.at("mission_end").dump().c_str());
  EXPECT_EQ(first.at("mission_end").at("left"), "complete");
  EXPECT_TRUE(first.at("peers").at("1").at("complete").get<bool>()) << "what agent 2 waited for";
  EXPECT_FALSE(first.at("peers").at("1").at("heard_before_start").get<bool>());
  EXPECT_EQ(second.at("mission_end").at("left"), "complete");
  EXPECT_TRUE(second.at("mission_end").at("own_sources_ended").get<bool>());
  EXPECT_LT(second.at("mission_end").at("waited_s").get<double>(), 0.5);
  EXPECT_TRUE(second.at("peers").at("1").at("heard_before_start").get<bool>());
  EXPECT_TRUE(second.at("peers").at("1").at("complete").get<bool>());
  EXPECT_FALSE(second.at("peers").at("1").at("heard").get<bool>()) << "agent 1 is gone";
  for (int a = 0; a < 2; ++a) {
    ASSERT_EQ(after[a].size(), before[a].size()) << "agent " << a + 1;
    double d = 0;
    for (std::size_t i = 0; i < after[a].size(); ++i)
      d = std::max(d, (after[a][i].S_W_C.translation() - before[a][i].S_W_C.translation()).norm());
    std::printf("agent %d: %zu keyframes, max difference after the restart %.2e m\n", a + 1, after[a].size(), d);
    EXPECT_LT(d, 1e-6) << "agent " << a + 1;
  }
}

// A peer that asks for the same keyframes again and again, because it cannot
// hear them (the dds_write shim at the top), holds nobody: the robot it asks
// leaves once nothing new has happened for linger_s, not at linger_max_s.
// Before 0.2.11 each request it served was progress, and the requests of a
// peer that stays come every 24 s at the longest, within linger_s (30 s).
// Domain 197.
TEST(AgentNode, APeerThatCannotHearItsRepairsHoldsNobody) {
  InProcessSwarm swarm("deaf", 197);
  swarm.rate = 50;
  swarm.seed = 5;
  swarm.extra = "\"linger_max_s\": 100, ";
  const auto& out = swarm.out;
  swarm.firstFrames(1500);  // 150 s of KITTI-00, split between two agents
  constexpr std::uint32_t kUnheardFrom = 60;
  struct Unheard {
    Unheard() {
      g_unheard_dropped = 0;
      g_unheard_from = kUnheardFrom;
      g_unheard_agent = 1;
    }
    ~Unheard() { g_unheard_agent = 0; }
  } unheard;
  // Agent 2 waits up to 100 s (as a live robot that goes on and on would):
  // it is stopped once agent 1 has left.
  std::vector<std::unique_ptr<agent::AgentNode>> nodes;
  nodes.push_back(swarm.node(1));
  nodes.push_back(swarm.node(2, 100.0));
  for (auto& n : nodes) n->start();
  nodes[0]->wait();
  nodes[1]->requestStop();
  nodes[1]->wait();
  g_unheard_agent = 0;
  auto status = [&](int k) {
    std::ifstream in(out / ("agent_" + std::to_string(k)) / "status.json");
    return nlohmann::json::parse(in);
  };
  const auto s1 = status(1), s2 = status(2);
  const auto& rp = s1.at("traffic").at("repair");
  const auto asked = rp.at("samples_in").get<std::uint64_t>();
  const auto asked_new = s1.at("repair_requests_new").get<std::uint64_t>();
  const auto kf1 = s1.at("keyframes").at("1").get<std::size_t>();
  const auto held = vo::readTum((out / "agent_2" / "agent_1.tum").string()).size();
  std::printf("%u writes of agent 1's keyframes dropped; agent 1 had %zu keyframes, agent 2 holds %zu of them\n",
              g_unheard_dropped.load(), kf1, held);
  std::printf("agent 1 was asked for repairs %llu times, %llu of them new\n", static_cast<unsigned long long>(asked),
              static_cast<unsigned long long>(asked_new));
  std::printf("mission end: agent 1 %s\n             agent 2 %s\n", s1.at("mission_end").dump().c_str(),
              s2.at("mission_end").dump().c_str());
  EXPECT_EQ(held, kUnheardFrom) << "agent 2 heard agent 1's keyframes up to the cut, and none after it";
  EXPECT_GT(kf1, kUnheardFrom + 20);
  EXPECT_GT(g_unheard_dropped.load(), kf1 - kUnheardFrom) << "the repairs were sent, and dropped too";
  // At 3, 9 and 21 s of the gap (3 round trips, at least 3 s, then twice,
  // four times that); 2 at least, should the round trip not be measured yet.
  EXPECT_GE(asked, 2u) << "agent 2 asked again and again";
  EXPECT_GE(asked_new, 1u);
  EXPECT_LT(asked_new, asked) << "a repeat of the last request is not new";
  const auto& e1 = s1.at("mission_end");
  EXPECT_EQ(e1.at("left"), "linger_s") << "agent 2's repeated requests did not hold agent 1";
  EXPECT_LT(e1.at("waited_s").get<double>(), 70.0);
  EXPECT_GE(e1.at("idle_s").get<double>(), 30.0);
  EXPECT_EQ(s2.at("mission_end").at("left"), "stopped");
  EXPECT_EQ(s2.at("peers").at("1").at("keyframes").get<std::size_t>(), kf1) << "agent 1's statuses went";
  EXPECT_EQ(s2.at("keyframes").at("1").get<std::size_t>(), kUnheardFrom) << "its keyframes after the cut did not";
}

}  // namespace
}  // namespace covor

// Two participants of this process on `domain` with configuration `xml`
// exchange a sample: Cyclone took the configuration.
void expectASampleExchanged(std::uint32_t domain, const std::string& xml) {
  net::Participant a(domain, xml), b(domain, xml);
  net::Topic ta(a, &geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc, "rt/covor/network_check");
  net::Topic tb(b, &geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc, "rt/covor/network_check");
  const net::Qos qos;
  net::Writer w(a, ta, qos);
  net::Reader r(b, tb, qos);
  net::PoseSample s;
  s.stamp_s = 3.0;
  const std::string frame = "f";
  geometry_msgs_msg_dds__PoseWithCovarianceStamped_ m{};
  net::toRosPose(s, frame, m);
  ASSERT_TRUE(w.write(&m));
  dds_return_t got = 0;
  for (int i = 0; i < 300 && got <= 0; ++i) {
    void* samples[1] = {nullptr};
    dds_sample_info_t info;
    got = dds_take(r.get(), samples, &info, 1, 1);
    if (got > 0) {
      EXPECT_EQ(static_cast<geometry_msgs_msg_dds__PoseWithCovarianceStamped_*>(samples[0])->header.stamp.sec, 3);
      dds_return_loan(r.get(), samples, got);
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  EXPECT_EQ(got, 1);
}

TEST(Dds, ANetworkConfigurationIsOneCycloneTakes) {
  // The generated XML for a robot's network, here the loopback interface
  // with one peer address: Cyclone accepts it, and two participants of this
  // process exchange a sample over it (domain 120); so they do with a narrow
  // radio's timing layered over it (domain 131).
  net::NetworkConfig n;
  n.interface = "lo";
  n.peers = {"127.0.0.1"};
  n.max_participants = 10;
  ASSERT_FALSE(net::checkNetworkConfig(n));
  const std::string xml = net::networkConfig(n);
  EXPECT_NE(xml.find("<NetworkInterface name=\"lo\"/>"), std::string::npos);
  EXPECT_NE(xml.find("<Peer address=\"127.0.0.1\"/>"), std::string::npos);
  EXPECT_NE(xml.find("<MaxAutoParticipantIndex>10</MaxAutoParticipantIndex>"), std::string::npos);
  EXPECT_NE(xml.find("<SPDPInterval>5000 ms</SPDPInterval>"), std::string::npos);
  expectASampleExchanged(120, xml);
  expectASampleExchanged(131, xml + "," + net::narrowRadioConfig());
  // Multicast on an interface: no peer list, no participant index.
  n.multicast = true;
  n.peers.clear();
  n.interface = "wlan0";
  ASSERT_FALSE(net::checkNetworkConfig(n));
  const std::string mc = net::networkConfig(n);
  EXPECT_NE(mc.find("<NetworkInterface name=\"wlan0\" multicast=\"true\"/>"), std::string::npos);
  EXPECT_NE(mc.find("<AllowMulticast>true</AllowMulticast>"), std::string::npos);
  EXPECT_EQ(mc.find("<Peers>"), std::string::npos);
  EXPECT_EQ(mc.find("ParticipantIndex"), std::string::npos);
  EXPECT_NE(mc.find("<SPDPInterval>5000 ms</SPDPInterval>"), std::string::npos);
  // An announce period that the DDS lease (60 s) cannot hold twice, or
  // below a second, is refused.
  for (const double bad : {0.5, 30.5, -1.0, std::nan("")}) {
    n.announce_period_s = bad;
    const auto e = net::checkNetworkConfig(n);
    ASSERT_TRUE(e) << bad;
    EXPECT_EQ(e->field, "announce_period_s");
  }
  n.announce_period_s = 1.5;
  EXPECT_FALSE(net::checkNetworkConfig(n));
  EXPECT_NE(net::networkConfig(n).find("<SPDPInterval>1500 ms</SPDPInterval>"), std::string::npos);
}

TEST(AgentConfig, CycloneConfigurationsAreReadAsCycloneReadsThem) {
  // net/cyclone_config.h: a list split at ',', blanks before an element
  // skipped, '<' for XML, any other a file (file:// optional).
  const auto parts = net::cycloneConfigParts(" <CycloneDDS/>, file:///etc/a.xml,,\t/etc/b.xml ,");
  ASSERT_EQ(parts.size(), 3u);
  EXPECT_TRUE(parts[0].is_xml);
  EXPECT_EQ(parts[0].text, "<CycloneDDS/>");
  EXPECT_FALSE(parts[1].is_xml);
  EXPECT_EQ(parts[1].text, "/etc/a.xml");
  EXPECT_EQ(parts[2].text, "/etc/b.xml ");  // Cyclone keeps what follows the name
  EXPECT_TRUE(net::cycloneConfigParts("").empty());
  // The <Domain> elements, their Id in any case and quoting, comments left out.
  EXPECT_EQ(net::cycloneDomainIds("<CycloneDDS><Domain Id = '7'><General/></Domain><!-- <Domain id=\"3\"> -->"
                                  "<Domain><Tracing/></Domain><DomainX id=\"9\"/></CycloneDDS>"),
            (std::vector<std::string>{"7", "any"}));
  EXPECT_TRUE(net::cycloneDomainApplies("any", 42));
  EXPECT_TRUE(net::cycloneDomainApplies("ANY", 42));
  EXPECT_TRUE(net::cycloneDomainApplies("042", 42));
  EXPECT_FALSE(net::cycloneDomainApplies("7", 42));
  EXPECT_FALSE(net::cycloneDomainApplies("4294967338", 42));
  EXPECT_TRUE(net::cycloneConfigRefusal("config: //CycloneDDS/Domain/General: Bogus: unknown element (line 1)"));
  EXPECT_TRUE(net::cycloneConfigRefusal("can't open configuration file file:///x.xml"));
  EXPECT_FALSE(net::cycloneConfigRefusal("wlan7: does not match an available interface."));
  EXPECT_TRUE(net::cycloneConfigRefusal("/var/log/cyclonedds.log: cannot open for writing"));
  // The trace file: only when tracing is on; the last setting of the
  // <Domain> elements that apply wins; cyclonedds.log by default.
  EXPECT_FALSE(net::cycloneTraceFile({"<CycloneDDS><Domain><Tracing><OutputFile>/x.log</OutputFile></Tracing>"
                                      "</Domain></CycloneDDS>"},
                                     7));
  EXPECT_EQ(net::cycloneTraceFile({"<CycloneDDS><Domain id='any'><Tracing><Verbosity>fine</Verbosity></Tracing>"
                                   "</Domain></CycloneDDS>"},
                                  7),
            "cyclonedds.log");
  EXPECT_EQ(net::cycloneTraceFile({"<CycloneDDS><Domain><Tracing><Category>discovery</Category><OutputFile> /a.log "
                                   "</OutputFile></Tracing></Domain><Domain id='3'><Tracing><OutputFile>/b.log"
                                   "</OutputFile></Tracing></Domain></CycloneDDS>",
                                   "<!-- <CycloneDDS><Domain><Tracing><OutputFile>/c.log</OutputFile></Tracing>"
                                   "</Domain></CycloneDDS> -->"},
                                  7),
            "/a.log");
  EXPECT_EQ(net::cycloneTraceFile({"<CycloneDDS><Domain><Tracing><Verbosity>finest</Verbosity></Tracing></Domain>"
                                   "</CycloneDDS>",
                                   "<CycloneDDS><Domain id=\"7\"><Tracing><OutputFile>/Var/B.log</OutputFile>"
                                   "</Tracing></Domain></CycloneDDS>"},
                                  7),
            "/Var/B.log");
  EXPECT_FALSE(net::cycloneTraceFile({"<CycloneDDS><Domain><Tracing><Verbosity>fine</Verbosity></Tracing></Domain>"
                                      "</CycloneDDS>",
                                      "<CycloneDDS><Domain><Tracing><Verbosity>none</Verbosity></Tracing></Domain>"
                                      "</CycloneDDS>"},
                                     7));

  // At load: each file of a list must be there; one of the <Domain> elements
  // must apply to each domain that is opened with it, or Cyclone would run
  // that domain on its defaults without a word.
  const char* src = std::getenv("COVOR_SOURCE_DIR");
  const std::string root = src ? src : ".";
  const std::string scen = "\"scenario\": {\"gt\": \"" + root + "/data/kitti00/00.txt\"}";
  const std::string any = writeConfig("cyc_any", "<CycloneDDS><Domain id=\"any\"/></CycloneDDS>");
  const std::string seven = writeConfig("cyc_7", "<CycloneDDS><Domain id=\"7\"><General/></Domain></CycloneDDS>");
  auto swarm = [&](const std::string& domain, const std::string& list, const std::string& more = "") {
    return errorPath("{\"agent_id\": 1, \"domain_id\": " + domain + ", \"dds_config\": \"" + list + "\", " + scen +
                     more + "}");
  };
  EXPECT_EQ(swarm("7", "file://" + any + "," + seven), "(no error)");
  EXPECT_EQ(swarm("7", seven), "(no error)");
  EXPECT_EQ(swarm("42", "file://" + seven), "/dds_config");
  EXPECT_EQ(swarm("42", "file://" + seven + ",<CycloneDDS><Domain id='42'/></CycloneDDS>"), "(no error)");
  EXPECT_EQ(swarm("42", "<CycloneDDS/>, file://" + any + ",/nonexistent/b.xml"), "/dds_config");
  EXPECT_EQ(swarm("42", "file://" + root), "/dds_config");  // a directory
  EXPECT_EQ(swarm("42", "<CycloneDDS/>,file://"), "/dds_config");  // no file named
  // An output without a configuration of its own takes the swarm's, on its
  // own domain, where one for the swarm's domain does not apply: not an
  // error (--check says it runs on Cyclone's defaults).
  EXPECT_EQ(swarm("7", seven, ", \"pose_output\": {\"domain_id\": 0}"), "(no error)");
  EXPECT_EQ(swarm("7", seven, ", \"pose_output\": {\"domain_id\": 0, \"dds_config\": \"" + any + "\"}"),
            "(no error)");
  EXPECT_EQ(swarm("7", seven, ", \"pose_output\": {\"domain_id\": 0, \"dds_config\": \"file://" + seven + "\"}"),
            "/pose_output/dds_config");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"domain_id\": 9, \"dds_config_extra\": \"<CycloneDDS><Domain id='7'/>"
                      "</CycloneDDS>\", " + scen + "}"),
            "/dds_config_extra");
  // A configuration with no <Domain> at all configures nothing to ignore.
  EXPECT_EQ(swarm("42", "<CycloneDDS/>"), "(no error)");
}

// ---- The pose output (docs/pose_output.md) ----

TEST(PoseOutput, ASectionEnablesItWithDefaultsFromTheAgent) {
  const char* src = std::getenv("COVOR_SOURCE_DIR");
  const std::string root = src ? src : ".";
  const std::string head = "{\"agent_id\": 3, \"domain_id\": 42, \"scenario\": {\"gt\": \"" + root +
                           "/data/kitti00/00.txt\"}";
  const auto off = agent::parseAgentConfig(writeConfig("pose_off", head + "}")).pose_output;
  EXPECT_FALSE(off.enabled);
  const auto on = agent::parseAgentConfig(writeConfig("pose_on", head + ", \"pose_output\": {}}")).pose_output;
  EXPECT_TRUE(on.enabled);
  EXPECT_EQ(on.domain_id, 42u);
  EXPECT_EQ(on.topic, "/covor/agent_3/pose");
  EXPECT_EQ(on.frame_id, "covor_g");
  EXPECT_EQ(on.covariance_period_s, 1.0);
  const auto set = agent::parseAgentConfig(writeConfig(
      "pose_set", head + ", \"pose_output\": {\"enabled\": false, \"domain_id\": 0, \"topic\": \"/nav/fused\", "
                         "\"frame_id\": \"map_cv\"}}")).pose_output;
  EXPECT_FALSE(set.enabled);
  EXPECT_EQ(set.domain_id, 0u);
  EXPECT_EQ(set.topic, "/nav/fused");
  EXPECT_EQ(set.frame_id, "map_cv");
}

TEST(PoseOutput, RosTopicNamesMapToDdsWithTheRtPrefix) {
  EXPECT_EQ(net::rosTopicToDds("/covor/agent_1/pose"), "rt/covor/agent_1/pose");
  EXPECT_EQ(net::rosTopicToDds("/pose"), "rt/pose");
  for (const char* bad : {"", "/", "covor/pose", "/covor//pose", "/covor/pose/", "/covor/1pose", "/covor/po-se",
                          "/covor/pose ", "/covor/p\xc3\xb6se"})
    EXPECT_EQ(net::rosTopicToDds(bad), "") << bad;
}

TEST(PoseOutput, TheMessageHoldsThePoseStampAndSymmetricCovariance) {
  net::PoseSample s;
  s.stamp_s = 1765950000.9999999996;  // rounds up to the next second
  fusion::Vec7 xi;
  xi << 1.0, -2.0, 3.0, 0.2, -0.1, 0.3, 0.4;
  s.S_G_C = fusion::Sim3d::exp(xi);
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 6; ++c) s.cov(r, c) = r == c ? 1.0 + r : 0.01 * (r + 2 * c);  // not symmetric
  const std::string frame = "covor_g";
  geometry_msgs_msg_dds__PoseWithCovarianceStamped_ m{};
  net::toRosPose(s, frame, m);
  EXPECT_EQ(std::string(m.header.frame_id), "covor_g");
  EXPECT_EQ(m.header.stamp.nanosec, 0u);
  EXPECT_EQ(m.header.stamp.sec, 1765950001);
  s.stamp_s = 12.25;
  net::toRosPose(s, frame, m);
  EXPECT_EQ(m.header.stamp.sec, 12);
  EXPECT_EQ(m.header.stamp.nanosec, 250'000'000u);
  EXPECT_DOUBLE_EQ(m.pose.pose.position.x, s.S_G_C.translation().x());
  EXPECT_DOUBLE_EQ(m.pose.pose.position.z, s.S_G_C.translation().z());
  const Eigen::Quaterniond q(m.pose.pose.orientation.w, m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                             m.pose.pose.orientation.z);
  EXPECT_LT(q.angularDistance(s.S_G_C.quat()), 1e-12);
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 6; ++c) {
      EXPECT_DOUBLE_EQ(m.pose.covariance[6 * r + c], m.pose.covariance[6 * c + r]);
      EXPECT_DOUBLE_EQ(m.pose.covariance[6 * r + c], 0.5 * (s.cov(r, c) + s.cov(c, r)));
    }
}

TEST(PoseOutput, PoseCovarianceIsTheFirstOrderPropagationOfTheSim3Covariance) {
  // Sample S = Exp(d) S0 with d ~ N(0, P) (small), and compare the sample
  // covariance of (position, rotation vector of R R0^T) with poseCovariance.
  const std::uint64_t seed = 7;
  std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  fusion::Vec7 xi;
  xi << 30.0, -2.0, 150.0, 0.1, 1.2, -0.2, 0.3;
  const fusion::Sim3d S0 = fusion::Sim3d::exp(xi);
  fusion::Mat7 A = fusion::Mat7::Identity();
  for (int i = 0; i < 7; ++i)
    for (int j = 0; j < 7; ++j) A(i, j) += 0.2 * std::sin(1.0 + i + 3 * j);
  const fusion::Mat7 P = 1e-6 * A * A.transpose();
  const Eigen::LLT<fusion::Mat7> L(P);
  const int N = 200000;
  Eigen::Matrix<double, 6, 6> C = Eigen::Matrix<double, 6, 6>::Zero();
  for (int k = 0; k < N; ++k) {
    fusion::Vec7 z;
    for (int i = 0; i < 7; ++i) z(i) = n01(rng);
    const fusion::Sim3d S = fusion::Sim3d::exp(L.matrixL() * z) * S0;
    Eigen::Matrix<double, 6, 1> e;
    e.head<3>() = S.translation() - S0.translation();
    const Eigen::AngleAxisd aa(S.rotation() * S0.rotation().transpose());
    e.tail<3>() = aa.angle() * aa.axis();
    C += e * e.transpose() / N;
  }
  const Eigen::Matrix<double, 6, 6> want = fusion::poseCovariance(S0, P);
  const double rel = (C - want).norm() / want.norm();
  std::printf("poseCovariance vs %d samples: relative difference %.4f\n", N, rel);
  EXPECT_LT(rel, 0.02);
  EXPECT_LT((want.topLeftCorner<3, 3>() - fusion::positionCovariance(S0, P)).norm(), 1e-15);
}

namespace {
// Takes every pose published on one DDS topic (its own participant; keep all).
class PoseListener {
 public:
  PoseListener(std::uint32_t domain, const std::string& dds_topic)
      : pp_(domain, net::loopbackConfig()),
        topic_(pp_, &geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc, dds_topic) {
    dds_qos_t* q = dds_create_qos();
    dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
    dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
    dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
    reader_ = net::Entity(dds_create_reader(pp_.get(), topic_.get(), q, nullptr));
    dds_delete_qos(q);
  }
  struct Pose {
    double stamp;
    std::string frame;
    Eigen::Vector3d p;
    Eigen::Quaterniond q;
    Eigen::Matrix<double, 6, 6> cov;
  };
  void poll() {
    void* samples[32] = {nullptr};
    dds_sample_info_t infos[32];
    const dds_return_t n = dds_take(reader_.get(), samples, infos, 32, 32);  // loaned
    for (dds_return_t i = 0; i < n; ++i) {
      if (!infos[i].valid_data) continue;
      const auto* m = static_cast<const geometry_msgs_msg_dds__PoseWithCovarianceStamped_*>(samples[i]);
      Pose p;
      p.stamp = m->header.stamp.sec + 1e-9 * m->header.stamp.nanosec;
      p.frame = m->header.frame_id;
      p.p = {m->pose.pose.position.x, m->pose.pose.position.y, m->pose.pose.position.z};
      p.q = Eigen::Quaterniond(m->pose.pose.orientation.w, m->pose.pose.orientation.x, m->pose.pose.orientation.y,
                               m->pose.pose.orientation.z);
      for (int r = 0; r < 6; ++r)
        for (int c = 0; c < 6; ++c) p.cov(r, c) = m->pose.covariance[6 * r + c];
      poses.push_back(p);
    }
    if (n > 0) dds_return_loan(reader_.get(), samples, n);
  }
  std::vector<Pose> poses;

 private:
  net::Participant pp_;
  net::Topic topic_;
  net::Entity reader_;
};
}  // namespace

TEST(AgentNode, PublishesItsFusedPoseForTheRobotsOwnConsumers) {
  // Two daemons in this process (domain 118), each publishing its fused pose
  // as geometry_msgs/msg/PoseWithCovarianceStamped on its own ROS 2 topic; a
  // listener takes them all and compares them with the ground truth.
  InProcessSwarm swarm("pose", 118);
  swarm.seed = 3;
  swarm.linger_s = 20;
  swarm.extra = "\"pose_output\": {}, ";
  const auto& out = swarm.out;
  const double epoch = swarm.epoch;
  const std::string root = InProcessSwarm::root();
  std::printf("scenario seed 3\n");
  std::vector<std::unique_ptr<PoseListener>> listeners;
  std::vector<std::unique_ptr<agent::AgentNode>> nodes;
  for (int k = 1; k <= 2; ++k)
    listeners.push_back(std::make_unique<PoseListener>(118, "rt/covor/agent_" + std::to_string(k) + "/pose"));
  for (int k = 1; k <= 2; ++k) nodes.push_back(swarm.node(k));
  for (auto& n : nodes) n->start();
  while (!nodes[0]->finished() || !nodes[1]->finished()) {
    for (auto& l : listeners) l->poll();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  for (auto& n : nodes) n->wait();
  for (int i = 0; i < 20; ++i) {  // the final poses
    for (auto& l : listeners) l->poll();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }

  agent::ScenarioConfig sc;
  sc.agents = 2;
  sc.seed = 3;
  sc.anchors = {agent::defaultAnchor()};
  const auto s = agent::buildScenario(vo::readKitti(root + "/data/kitti00/00.txt", root + "/data/kitti00/times.txt"), sc);
  for (int k = 1; k <= 2; ++k) {
    const auto& poses = listeners[static_cast<std::size_t>(k - 1)]->poses;
    std::map<double, Eigen::Vector3d> truth;  // swarm time -> true position
    for (const auto& e : agent::agentKeyframes(s, static_cast<fusion::AgentId>(k)))
      truth[e.kf.t] = e.S_G_C_true.translation();
    ASSERT_GT(poses.size(), 20u) << "agent " << k;
    double se = 0, last_stamp = 0;
    std::size_t matched = 0;
    for (const auto& p : poses) {
      EXPECT_EQ(p.frame, "covor_g");
      EXPECT_GE(p.stamp, last_stamp);
      last_stamp = p.stamp;
      // Stamps are epoch + a keyframe's swarm time (to the nanosecond).
      const auto it = truth.lower_bound(p.stamp - epoch - 1e-6);
      ASSERT_NE(it, truth.end());
      ASSERT_LT(std::abs(it->first - (p.stamp - epoch)), 1e-5);
      se += (p.p - it->second).squaredNorm();
      ++matched;
      EXPECT_LT(std::abs(p.q.norm() - 1.0), 1e-9);
      EXPECT_LT((p.cov - p.cov.transpose()).norm(), 1e-12);
      for (int i = 0; i < 6; ++i) EXPECT_GT(p.cov(i, i), 0.0);
    }
    const double rms = std::sqrt(se / static_cast<double>(matched));
    // The final pose is the final estimate of the last keyframe, as written.
    const auto tum = vo::readTum((out / ("agent_" + std::to_string(k)) / ("agent_" + std::to_string(k) + ".tum")).string());
    ASSERT_FALSE(tum.empty());
    const double final_diff = (poses.back().p - tum.back().S_W_C.translation()).norm();
    const double sigma = std::sqrt(poses.back().cov.topLeftCorner<3, 3>().trace());
    const double final_err = (poses.back().p - truth.rbegin()->second).norm();
    std::printf("agent %d: %zu poses, RMS %.2f m against the ground truth; the final one %.2e m from the "
                "trajectory file, %.2f m from the truth, position sigma %.2f m\n",
                k, poses.size(), rms, final_diff, final_err, sigma);
    // The real-time estimate depends on when the updates ran: 4.2-5.4 m and
    // 7.1-8.6 m in four runs here.
    EXPECT_LT(rms, 15.0);
    EXPECT_LT(final_diff, 1e-3);
    EXPECT_GT(sigma, 0.05);
    EXPECT_LT(sigma, 20.0);
    std::ifstream in(out / ("agent_" + std::to_string(k)) / "status.json");
    const auto st = nlohmann::json::parse(in).at("pose_output");
    EXPECT_EQ(st.at("dds_topic").get<std::string>(), "rt/covor/agent_" + std::to_string(k) + "/pose");
    EXPECT_EQ(st.at("failures").get<std::uint64_t>(), 0u);
    EXPECT_GE(st.at("published").get<std::uint64_t>() + 1, poses.size());  // the final pose may come after it
  }
}

namespace {
/// The serialised form (with its 4-byte encapsulation) of the next sample
/// `r` takes, waiting up to 2 s; empty if none came.
std::vector<unsigned char> takeSerialised(const net::Reader& r) {
  struct ddsi_serdata* sd = nullptr;
  dds_sample_info_t info;
  dds_return_t n = 0;
  for (int i = 0; i < 200 && n <= 0; ++i) {
    n = dds_takecdr(r.get(), &sd, 1, &info, DDS_ANY_STATE);
    if (n <= 0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (n != 1) return {};
  std::vector<unsigned char> bytes(ddsi_serdata_size(sd));
  ddsi_serdata_to_ser(sd, 0, bytes.size(), bytes.data());
  ddsi_serdata_unref(sd);
  return bytes;
}
}  // namespace

TEST(PoseOutput, OnTheWireItIsPlainLittleEndianCdrAsRos2WritesIt) {
  // rmw_cyclonedds writes ROS 2 messages as plain CDR (encapsulation
  // CDR_LE, XCDR1: doubles 8-aligned from the start of the body). The bytes
  // DDS sends for a published pose are compared with that encoding built by
  // hand, so that a ROS 2 subscriber reads the same fields.
  net::Participant pp(119, net::loopbackConfig());
  net::Topic topic(pp, &geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc, "rt/covor/wire_check");
  const net::Qos qos;
  net::Writer w(pp, topic, qos);
  net::Reader r(pp, topic, qos);
  net::PoseSample s;
  s.stamp_s = 1000.5;
  fusion::Vec7 xi;
  xi << 1.5, -2.5, 3.5, 0.1, 0.2, -0.3, 0.0;
  s.S_G_C = fusion::Sim3d::exp(xi);
  for (int i = 0; i < 6; ++i) s.cov(i, i) = 0.25 * (i + 1);
  const std::string frame = "covor_g";
  geometry_msgs_msg_dds__PoseWithCovarianceStamped_ m{};
  net::toRosPose(s, frame, m);
  ASSERT_TRUE(w.write(&m));
  std::vector<unsigned char> got = takeSerialised(r);
  ASSERT_FALSE(got.empty());

  std::vector<unsigned char> want = {0x00, 0x01, 0x00, 0x00};  // CDR_LE, options 0
  const std::size_t body = want.size();
  auto align = [&](std::size_t a) {
    while ((want.size() - body) % a) want.push_back(0);
  };
  auto put = [&](const void* p, std::size_t size) {
    align(size);
    const auto* b = static_cast<const unsigned char*>(p);
    want.insert(want.end(), b, b + size);  // this host is little-endian (x86-64)
  };
  const std::int32_t sec = 1000;
  const std::uint32_t nsec = 500'000'000u, len = static_cast<std::uint32_t>(frame.size() + 1);
  put(&sec, 4);
  put(&nsec, 4);
  put(&len, 4);
  want.insert(want.end(), frame.c_str(), frame.c_str() + len);
  for (double v : {m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z, m.pose.pose.orientation.x,
                   m.pose.pose.orientation.y, m.pose.pose.orientation.z, m.pose.pose.orientation.w})
    put(&v, 8);
  for (double v : m.pose.covariance) put(&v, 8);
  // DDS pads the serialised form to a multiple of 4 bytes.
  ASSERT_GE(got.size(), want.size());
  ASSERT_LT(got.size(), want.size() + 4);
  got.resize(want.size());
  std::printf("serialised pose: %zu bytes (encapsulation %02x %02x)\n", got.size(), got[0], got[1]);
  EXPECT_EQ(got, want);
}

// ---- Clocks (docs/clocks.md) ----

TEST(Messages, EachSwarmMessageHasTheWireSizeDocumented) {
  // The payload sizes in docs/messages.md (and the traffic counts in
  // status.json) against what DDS serialises (domain 123): XCDR1, without
  // the 4-byte encapsulation, padded by DDS to a multiple of 4.
  net::Participant pp(123, net::loopbackConfig());
  const net::Qos qos;
  auto serialised = [&](const dds_topic_descriptor_t* desc, const char* name, const void* sample) {
    net::Topic topic(pp, desc, name);
    net::Writer w(pp, topic, qos);
    net::Reader r(pp, topic, qos);
    EXPECT_TRUE(w.write(sample));
    const auto bytes = takeSerialised(r);
    EXPECT_FALSE(bytes.empty()) << name;
    return bytes.empty() ? std::size_t{0} : bytes.size() - 4;
  };
  auto expectSize = [](std::size_t got, std::size_t documented, const char* name) {
    std::printf("%s: %zu bytes serialised, %zu documented\n", name, got, documented);
    EXPECT_GE(got, documented) << name;
    EXPECT_EQ(got, (documented + 3) / 4 * 4) << name;
  };
  const covor_msg_KeyframeMsg kf{};
  const covor_msg_InterRangeMsg ir{};
  const covor_msg_AnchorRangeMsg ar{};
  const covor_msg_StatusMsg st{};
  // A status with every answer it can hold (its size is statusCdrBytes(n)).
  std::array<covor_msg_StatusEcho, net::kMaxStatusEchoes> answers{};
  covor_msg_StatusMsg st_full{};
  st_full.echoes._maximum = st_full.echoes._length = static_cast<std::uint32_t>(answers.size());
  st_full.echoes._buffer = answers.data();
  covor_msg_StatusMsg st_one = st_full;
  st_one.echoes._length = 1;
  const covor_msg_RepairRequestMsg rp{};
  expectSize(serialised(&covor_msg_KeyframeMsg_desc, "wire_kf", &kf), net::kKeyframeCdrBytes, "KeyframeMsg");
  expectSize(serialised(&covor_msg_InterRangeMsg_desc, "wire_ir", &ir), net::kInterRangeCdrBytes, "InterRangeMsg");
  expectSize(serialised(&covor_msg_AnchorRangeMsg_desc, "wire_ar", &ar), net::kAnchorRangeCdrBytes, "AnchorRangeMsg");
  expectSize(serialised(&covor_msg_StatusMsg_desc, "wire_st", &st), net::statusCdrBytes(0), "StatusMsg");
  expectSize(serialised(&covor_msg_StatusMsg_desc, "wire_st1", &st_one), net::statusCdrBytes(1),
             "StatusMsg, 1 answer");
  expectSize(serialised(&covor_msg_StatusMsg_desc, "wire_st8", &st_full), net::statusCdrBytes(answers.size()),
             "StatusMsg, 8 answers");
  expectSize(serialised(&covor_msg_RepairRequestMsg_desc, "wire_rp", &rp), net::kRepairCdrBytes, "RepairRequestMsg");
  const covor_msg_HelloMsg hl = net::helloMsg(1, COVOR_VERSION);
  expectSize(serialised(&covor_msg_HelloMsg_desc, "wire_hl", &hl), net::kHelloCdrBytes, "HelloMsg");
}

// What robots of one swarm protocol must agree on: each topic's name and its
// type, as DDS matches it (the XTypes type information idlc generates from
// idl/covor.idl: names, fields, their types and order, keys, extensibility).
// A change to any of them makes a new protocol: raise net::kSwarmProtocol
// and add its row here. The hello's topic and type are the same in every
// protocol, since it is how robots of different protocols tell each other so.
TEST(Messages, TheSwarmProtocolPinsEachTopicsNameAndType) {
  auto fnv = [](const dds_topic_descriptor_t& d) {
    std::uint64_t h = 0xcbf29ce484222325ull;
    for (std::uint32_t i = 0; i < d.type_information.sz; ++i) h = (h ^ d.type_information.data[i]) * 0x100000001b3ull;
    return h;
  };
  struct Pinned {
    const char* topic;
    std::uint64_t type;
  };
  // protocol -> keyframes, inter ranges, anchor ranges, status, repair, hello
  const std::map<std::uint16_t, std::array<Pinned, 6>> protocols = {
      {1,
       {{{"covor_keyframes", 0x839f150f908ca28cull},
         {"covor_inter_ranges", 0x0945a716c9cd7505ull},
         {"covor_anchor_ranges", 0x70082d5bd2efccb7ull},
         {"covor_status", 0xf548b8c11e962643ull},
         {"covor_repair", 0x8040031abba7f167ull},
         {"covor_hello", 0xde36ec49c1749172ull}}}},
      // 2: the status answers up to 8 peers (StatusEcho), on a new topic.
      {2,
       {{{"covor_keyframes", 0x839f150f908ca28cull},
         {"covor_inter_ranges", 0x0945a716c9cd7505ull},
         {"covor_anchor_ranges", 0x70082d5bd2efccb7ull},
         {"covor_status2", 0xe7370619f46cc309ull},
         {"covor_repair", 0x8040031abba7f167ull},
         {"covor_hello", 0xde36ec49c1749172ull}}}},
  };
  const std::array<std::pair<const char*, const dds_topic_descriptor_t*>, 6> now = {{
      {net::kKeyframeTopic, &covor_msg_KeyframeMsg_desc},
      {net::kInterRangeTopic, &covor_msg_InterRangeMsg_desc},
      {net::kAnchorRangeTopic, &covor_msg_AnchorRangeMsg_desc},
      {net::kStatusTopic, &covor_msg_StatusMsg_desc},
      {net::kRepairTopic, &covor_msg_RepairRequestMsg_desc},
      {net::kHelloTopic, &covor_msg_HelloMsg_desc},
  }};
  for (const auto& [topic, desc] : now) {
    ASSERT_TRUE(desc->m_flagset & DDS_TOPIC_XTYPES_METADATA) << desc->m_typename << " has no type information";
    std::printf("protocol %u: %s %s type %016llx\n", unsigned{net::kSwarmProtocol}, topic, desc->m_typename,
                static_cast<unsigned long long>(fnv(*desc)));
  }
  const auto it = protocols.find(net::kSwarmProtocol);
  ASSERT_NE(it, protocols.end()) << "swarm protocol " << net::kSwarmProtocol
                                 << " is new: add its row (printed above) to this test";
  for (std::size_t i = 0; i < now.size(); ++i) {
    EXPECT_STREQ(now[i].first, it->second[i].topic)
        << "a topic was renamed: robots of protocol " << net::kSwarmProtocol << " would not find each other. "
        << (i == 5 ? "The hello's topic never changes" : "Raise net::kSwarmProtocol");
    EXPECT_EQ(fnv(*now[i].second), it->second[i].type)
        << now[i].second->m_typename << " changed on the wire. "
        << (i == 5 ? "HelloMsg never changes: it is how robots of different protocols say so"
                   : "Raise net::kSwarmProtocol and add the new protocol's row");
  }
  for (const auto& [p, row] : protocols) {
    EXPECT_STREQ(row[5].topic, "covor_hello") << "protocol " << p;
    EXPECT_EQ(row[5].type, protocols.begin()->second[5].type) << "protocol " << p << "'s hello differs";
  }
  // The QoS that decides whether a reader matches a writer (the requested-
  // offered policies), as every swarm endpoint is made with it (net::Qos).
  struct PinnedQos {
    dds_reliability_kind_t reliability;
    dds_durability_kind_t durability;
    dds_destination_order_kind_t destination_order;
    dds_ownership_kind_t ownership;
    dds_liveliness_kind_t liveliness;
    dds_duration_t deadline;
  };
  const std::map<std::uint16_t, PinnedQos> qos_of = {
      {1, {DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, DDS_DESTINATIONORDER_BY_SOURCE_TIMESTAMP,
           DDS_OWNERSHIP_SHARED, DDS_LIVELINESS_AUTOMATIC, DDS_INFINITY}},
      {2, {DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, DDS_DESTINATIONORDER_BY_SOURCE_TIMESTAMP,
           DDS_OWNERSHIP_SHARED, DDS_LIVELINESS_AUTOMATIC, DDS_INFINITY}},
  };
  const auto q = qos_of.find(net::kSwarmProtocol);
  ASSERT_NE(q, qos_of.end()) << "swarm protocol " << net::kSwarmProtocol << " is new: add its QoS row";
  const net::Qos qos;
  dds_reliability_kind_t rel{};
  dds_durability_kind_t dur{};
  dds_destination_order_kind_t order{};
  dds_ownership_kind_t own = DDS_OWNERSHIP_SHARED;
  dds_liveliness_kind_t live = DDS_LIVELINESS_AUTOMATIC;
  dds_duration_t max_blocking = 0, lease = 0, deadline = DDS_INFINITY;
  ASSERT_TRUE(dds_qget_reliability(qos.get(), &rel, &max_blocking));
  ASSERT_TRUE(dds_qget_durability(qos.get(), &dur));
  ASSERT_TRUE(dds_qget_destination_order(qos.get(), &order));
  dds_qget_ownership(qos.get(), &own);  // unset: the default, shared
  dds_qget_liveliness(qos.get(), &live, &lease);
  dds_qget_deadline(qos.get(), &deadline);
  const char* why = "the swarm's QoS changed what a reader matches: raise net::kSwarmProtocol and add its row";
  EXPECT_EQ(rel, q->second.reliability) << why;
  EXPECT_EQ(dur, q->second.durability) << why;
  EXPECT_EQ(order, q->second.destination_order) << why;
  EXPECT_EQ(own, q->second.ownership) << why;
  EXPECT_EQ(live, q->second.liveliness) << why;
  EXPECT_EQ(deadline, q->second.deadline) << why;
}

TEST(AgentNode, EachAgentMeasuresItsPeersClockOffset) {
  // Two daemons in this process (domain 124) share the host's clock, but
  // agent 2 is given an epoch 0.25 s later: its swarm clock is 0.25 s behind
  // agent 1's, as if its clock were off by that much. Each must find the
  // other's offset from their status exchanges, within the uncertainty it
  // reports, and report it as beyond max_clock_offset_s (0.02 s).
  InProcessSwarm swarm("clock", 124);
  swarm.rate = 1;  // swarm seconds are wall seconds
  swarm.linger_s = 0;
  swarm.extra = "\"status_period_s\": 0.2, \"journal\": {\"enabled\": false}, ";
  const double shift = 0.25;
  std::vector<std::unique_ptr<agent::AgentNode>> nodes;
  for (int k = 1; k <= 2; ++k) {
    auto c = swarm.config(k);
    if (k == 2) c.epoch_unix += shift;
    nodes.push_back(std::make_unique<agent::AgentNode>(c, std::make_shared<spdlog::logger>("a" + std::to_string(k))));
  }
  for (auto& n : nodes) n->start();
  std::this_thread::sleep_for(std::chrono::seconds(5));
  // systemd's STATUS= line (systemctl status) names the peer.
  const std::string line = nodes[0]->statusLine();
  std::printf("agent 1's status line: %s\n", line.c_str());
  // The measured offset as it says it (to the millisecond): within the
  // measurement's few milliseconds of the truth (-0.249 s under load).
  const auto at = line.find("agent 2's clock off by ");
  ASSERT_NE(at, std::string::npos) << line;
  double said = 0;
  ASSERT_EQ(std::sscanf(line.c_str() + at + 23, "%lf s", &said), 1) << line;
  EXPECT_NEAR(said, -shift, 0.005) << line;
  for (auto& n : nodes) n->requestStop();
  for (auto& n : nodes) n->wait();
  for (int k = 1; k <= 2; ++k) {
    std::ifstream in(swarm.out / ("agent_" + std::to_string(k)) / "status.json");
    const auto clocks = nlohmann::json::parse(in).at("clocks");
    const std::string peer = k == 1 ? "2" : "1";
    ASSERT_TRUE(clocks.at("peers").contains(peer)) << clocks.dump();
    const auto& c = clocks.at("peers").at(peer);
    const double truth_ms = (k == 1 ? -shift : shift) * 1e3;
    const double offset = c.at("offset_ms").get<double>(), unc = c.at("uncertainty_ms").get<double>();
    std::printf("agent %d: agent %s's clock %+.2f ms (truth %+.0f ms) +- %.2f ms, %d exchanges\n", k, peer.c_str(),
                offset, truth_ms, unc, c.at("exchanges").get<int>());
    EXPECT_LE(std::abs(offset - truth_ms), unc + 1e-3);
    EXPECT_LT(unc, 50.0);
    EXPECT_GE(c.at("exchanges").get<int>(), 5);
    EXPECT_TRUE(c.at("beyond_limit").get<bool>());
    EXPECT_EQ(clocks.at("rejected_exchanges").get<int>(), 0);
  }
}
