// Message round trips and covor-agent configuration errors.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "covor/agent/agent_config.h"
#include "covor/config/json_config.h"
#include "covor/fusion/factors.h"
#include "covor/net/messages.h"

using namespace covor;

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
  const auto w = net::toMsg(m, 321);
  EXPECT_EQ(w.features, 321);
  const auto back = net::fromMsg(w);
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(back->agent, 3u);
  EXPECT_EQ(back->id, 1234u);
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

TEST(AgentConfig, ErrorsNameTheKeyPath) {
  const char* src = std::getenv("COVOR_SOURCE_DIR");
  const std::string root = src ? src : ".";
  const std::string scen = "\"scenario\": {\"gt\": \"" + root + "/data/kitti00/00.txt\"}";
  EXPECT_EQ(errorPath("{" + scen + "}"), "/agent_id");
  EXPECT_EQ(errorPath("{\"agent_id\": \"one\", " + scen + "}"), "/agent_id");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"domain_id\": 300, " + scen + "}"), "/domain_id");
  EXPECT_EQ(errorPath("{\"agent_id\": 9, " + scen + "}"), "/agent_id");  // not in a swarm of 4
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"scenario\": {\"gt\": \"/nope.txt\"}}"), "/scenario/gt");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"rate\": -2, " + scen + "}"), "/rate");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"colour\": 1, " + scen + "}"), "/colour");
  EXPECT_EQ(errorPath("{\"agent_id\": 1}"), "");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"ranging\": {\"source\": \"serial\", \"device\": "
                      "\"/dev/ttyACM0\", \"baud\": 12345}}"),
            "/ranging/baud");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"odometry\": {\"source\": \"camera\"}}"),
            "/odometry/source");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, " + scen + ", \"fusion\": {\"solver\": {\"window\": 0}}}"),
            "/fusion/solver/window");
  EXPECT_EQ(errorPath("{\"agent_id\": 1, \"swarm\": {\"agents\": [{\"id\": 1, \"S_G_L\": {\"t\": [0,0], "
                      "\"q_xyzw\": [0,0,0,1]}}]}}"),
            "/swarm/agents/0/S_G_L/t");
  EXPECT_NE(errorPath("{\"agent_id\": 1, " + scen).find("covor_cfg_x.json"), std::string::npos);  // truncated
  // The shipped samples parse (paths relative to the repository).
  std::filesystem::current_path(root);
  EXPECT_NO_THROW(agent::parseAgentConfig(root + "/config/swarm_sim_agent.json"));
}
