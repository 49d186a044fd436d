// The UWB model fit: recovers known parameters from simulated ranges; fits
// the real LIAS data (fit on "mid", validate on "fast"); and the fusion's bias
// state recovers a known bias; the ranges set against the truth are the
// data set's real errors.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "covor/fusion/range_residuals.h"
#include "covor/fusion/solver.h"
#include "covor/ranging/uwb_fit.h"
#include "covor/ranging/uwb_simulator.h"
#include "test_data.h"

using namespace covor;
using namespace covor::ranging;

namespace {
std::string sharedData() { return test::sharedDataDir(); }

// The real LIAS-CUHKSZ planar data (../shared/data): a test without it fails,
// unless COVOR_ALLOW_MISSING_DATA says to skip it.
class LiasData : public ::testing::Test {
 protected:
  void SetUp() override {
    if (std::filesystem::exists(dir + "/anchors.csv")) return;
    if (std::getenv("COVOR_ALLOW_MISSING_DATA")) GTEST_SKIP() << "no LIAS data at " << dir;
    FAIL() << "no LIAS data at " << dir << " (set COVOR_ALLOW_MISSING_DATA=1 to skip)";
  }
  const std::string dir = sharedData() + "/uwb_lias_cuhksz_planar";
};
}  // namespace

TEST(UwbFit, RecoversSimulatedParameters) {
  const std::uint64_t seed = 99;
  std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
  UwbModelConfig m;
  m.b0 = 0.15;
  m.b_dist = 0.01;
  m.b_angle = 0.0;
  m.sigma = 0.05;
  m.multipath_sigma = 0.02;
  m.multipath_tau = 5.0;
  m.dropout = 0.0;
  m.nlos_rate = 0.02;
  UwbSimulator sim(m, seed);
  std::vector<RangeObservation> obs;
  const Eigen::Vector3d up(0, 0, 1);
  for (int link = 0; link < 8; ++link) {
    for (int k = 0; k < 6000; ++k) {  // 60 s at 100 Hz
      const double t = 0.01 * k;
      const Eigen::Vector3d p1(0, 0, 0);
      const Eigen::Vector3d p2(2.0 + link + 1.5 * std::sin(0.2 * t + link), 0.5, 0.0);
      auto s = sim.measure(1, RangeSample::PeerKind::kAnchor, static_cast<std::uint32_t>(link), t, p1, p2, up);
      ASSERT_TRUE(s.has_value());
      obs.push_back({"l" + std::to_string(link), t, (p2 - p1).norm(), s->range});
    }
  }
  const UwbFit f = fitUwbModel(obs);
  std::printf("b0 %.3f b_dist %.4f sigma %.3f white %.3f outliers %.3f tau %.2f sigma_m %.3f\n", f.b0, f.b_dist,
              f.sigma, f.eta_sigma, f.outlier_fraction, f.multipath_tau, f.multipath_sigma_m);
  EXPECT_NEAR(f.b0, m.b0, 0.03);
  EXPECT_NEAR(f.b_dist, m.b_dist, 0.004);
  EXPECT_NEAR(f.eta_sigma, m.sigma, 0.015);
  EXPECT_NEAR(f.outlier_fraction, m.nlos_rate, 0.01);
  const double sigma_m_true = m.multipath_sigma * std::sqrt(m.multipath_tau / 2.0);
  EXPECT_NEAR(f.multipath_sigma_m, sigma_m_true, 0.4 * sigma_m_true);
  EXPECT_NEAR(f.multipath_tau, m.multipath_tau, 0.5 * m.multipath_tau);
}

TEST_F(LiasData, FitOnMidValidatesOnFast) {
  const auto mid = readLiasRun(dir, "mid");
  const auto fast = readLiasRun(dir, "fast");
  const UwbFit f = fitUwbModel(mid.obs);
  const UwbFit v = fitUwbModel(fast.obs);
  const double pred = predictedMedianBias(f, fast.obs);
  std::printf("mid: bias %.3f + %.4f d, sigma %.3f; fast: median %.3f, sigma %.3f; predicted median %.3f\n",
              f.b0, f.b_dist, f.sigma, v.median_err, v.sigma, pred);
  // The numbers SOURCE.md reports for these files.
  EXPECT_NEAR(f.mean_err, 0.179, 0.003);
  EXPECT_NEAR(v.median_err, 0.173, 0.003);
  EXPECT_EQ(f.links.size(), 24u);
  // Targets of the issue.
  EXPECT_LT(std::abs(pred - v.median_err), 0.03);
  EXPECT_NEAR(f.sigma / v.sigma, 1.0, 0.2);
}

TEST(BiasState, RecoversAKnownBias) {
  // One agent driving a line past two anchors; ranges carry +0.25 m / -0.1 m.
  fusion::AgentSetup a;
  a.id = 1;
  a.info_prior = fusion::makeInformation(0.01, 0.001, 0.001);
  fusion::Anchor p, q;
  p.id = 0;
  p.p_G_anc = {5, 0, 10};
  q.id = 1;
  q.p_G_anc = {-5, 1, 20};
  fusion::GraphConfig gc;
  gc.estimate_bias = true;
  gc.bias_prior_sigma = 1.0;
  fusion::SwarmGraph g(gc, {a}, {p, q});
  fusion::FusionSolver solver(g, {});
  for (int k = 0; k < 60; ++k) {
    const double z = 0.5 * k;
    fusion::KeyframeMeasurement m;
    m.agent = 1;
    m.id = static_cast<fusion::KeyframeId>(k);
    m.t = 0.25 * k;
    m.S_L_Ck = fusion::Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0.02 * std::sin(k), 0, z), 0);
    m.info_odom = fusion::makeInformation(0.01, 0.001, 0.001);
    g.addKeyframe(m);
    const Eigen::Vector3d pos = m.S_L_Ck.translation();
    g.addAnchorRange({1, 0, m.t, (pos - p.p_G_anc).norm() + 0.25, 0.05});
    g.addAnchorRange({1, 1, m.t, (pos - q.p_G_anc).norm() - 0.10, 0.05});
    solver.update();
  }
  solver.finish();
  EXPECT_NEAR(*g.bias(1, 0, true), 0.25, 0.03);
  EXPECT_NEAR(*g.bias(1, 1, true), -0.10, 0.03);
}

TEST(UwbFit, MurpInterRobotTrialsMatchTheirSourceStatistics) {
  // Real inter-robot ranges (MURP, 1-s window means, no licence: read from
  // ../shared only). Sample counts, mean and median error as SOURCE.md
  // reports them for all 36 antenna pairs x 6 robot pairs pooled.
  const std::string dir = sharedData() + "/uwb_murp_multirobot_interrobot/parsed";
  if (!std::filesystem::exists(dir + "/16")) {
    if (std::getenv("COVOR_ALLOW_MISSING_DATA")) GTEST_SKIP() << "no MURP data at " << dir;
    FAIL() << "no MURP data at " << dir << " (set COVOR_ALLOW_MISSING_DATA=1 to skip)";
  }
  struct Expected {
    const char* trial;
    std::size_t samples;
    double mean, median, d_min, d_max;
  };
  for (const Expected& e : {Expected{"08", 18792, 0.086, 0.070, 0.62, 6.33},
                            Expected{"16", 45571, 0.044, 0.002, 0.25, 10.27},
                            Expected{"21", 53126, 0.020, -0.018, 1.41, 11.12}}) {
    const auto obs = readMurpTrial(dir + "/" + e.trial);
    const UwbFit f = fitUwbModel(obs);
    std::printf("MURP %s: %zu samples, %.2f-%.2f m, mean %.3f, median %.3f, bias %.3f %+.4f d, sigma %.3f, "
                "outliers %.2f %%\n",
                e.trial, f.n, f.d_min, f.d_max, f.mean_err, f.median_err, f.b0, f.b_dist, f.sigma,
                100.0 * f.outlier_fraction);
    EXPECT_NEAR(static_cast<double>(f.n), static_cast<double>(e.samples), 0.001 * static_cast<double>(e.samples))
        << e.trial;
    EXPECT_NEAR(f.mean_err, e.mean, 0.003) << e.trial;
    EXPECT_NEAR(f.median_err, e.median, 0.003) << e.trial;
    EXPECT_NEAR(f.d_min, e.d_min, 0.01) << e.trial;
    EXPECT_NEAR(f.d_max, e.d_max, 0.01) << e.trial;
    // Window means of a LinkTrack: decimetre noise around the per-link bias.
    EXPECT_GT(f.sigma, 0.03) << e.trial;
    EXPECT_LT(f.sigma, 0.2) << e.trial;
  }
  EXPECT_THROW(readMurpTrial(dir + "/no_such_trial"), std::runtime_error);
}

TEST_F(LiasData, TimesOutOfRangeAreRefusedWithTheirLine) {
  // The LIAS files' clock ("YYYY-MM-DD H:MM:SS.fff"): a field beyond its range
  // (an hour beyond int was undefined behaviour in sscanf) is an error that
  // names the file, the line and the time; a good one is taken.
  const std::string& src = dir;
  const auto work = std::filesystem::temp_directory_path() / "covor_lias_times";
  std::filesystem::remove_all(work);
  std::filesystem::create_directories(work / "dynamic");
  for (const char* f : {"anchors.csv", "tags_local.csv"}) std::filesystem::copy_file(src + "/" + f, work / f);
  const std::string pose = ",0.29,1.86,0.96,0.006,0.9999,0.0116,-0.005\n";
  std::string uwb = "";
  for (int i = 0; i < 24; ++i) uwb += ",4.0";
  auto run = [&](const std::string& mocap_time, const std::string& uwb_time) {
    std::ofstream(work / "dynamic" / "motion_capture_dynamic_exp_t.csv")
        << "time,x,y,z,rotation,,,\n2022-08-15 " << mocap_time << pose << "2022-08-15 9:37:26.0" << pose;
    std::ofstream(work / "dynamic" / "UWB_dynamic_exp_t.csv") << "2022-08-15 " << uwb_time << uwb << "\n";
    try {
      readLiasRun(work.string(), "t");
      return std::string("taken");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
  };
  EXPECT_EQ(run("9:37:25.5", "9:37:25.8"), "taken");
  for (const std::string bad : {"99999999999:00:00", "9:60:00", "9:37:61", "-1:37:25", "9:37", "9:37:2x", "9:37:.5",
                                "1e3:00:00", "9:37:25.5.1"}) {
    const std::string why = run(bad, "9:37:25.8");
    EXPECT_NE(why.find("motion_capture_dynamic_exp_t.csv:2: bad time '2022-08-15 " + bad + "'"), std::string::npos)
        << bad << ": " << why;
  }
  EXPECT_NE(run("9:37:25.5", "25:99:00").find("UWB_dynamic_exp_t.csv:1: bad time"), std::string::npos);
}

// The ranges set against an estimate (fusion/range_residuals.h), on real
// data: with the motion capture as exact odometry, the estimate is the truth,
// so each anchor link's innovations are the real ranging errors that the
// data set's own ground truth gives (the tag rule of its SOURCE.md, applied
// by readLiasRun): the lever arm, the frames and the interpolation between
// keyframes must all be right for the medians to agree.
TEST_F(LiasData, RangeResidualsAreTheErrorsTheMotionCaptureGives) {
  const auto d = readLiasRun(dir, "fast");
  constexpr std::size_t kTag = 1;
  const Eigen::Matrix3d flip = Eigen::Vector3d(1, -1, -1).asDiagonal();
  fusion::AgentSetup setup;
  setup.id = 1;
  setup.l_C_ant = flip * Eigen::Vector3d(d.tags_L[kTag][0], d.tags_L[kTag][1], d.tags_L[kTag][2]);
  std::vector<fusion::Anchor> anchors;
  for (std::size_t a = 0; a < d.anchors.size(); ++a) {
    fusion::Anchor an;
    an.id = static_cast<fusion::AnchorId>(a);
    an.p_G_anc = Eigen::Vector3d(d.anchors[a][0], d.anchors[a][1], d.anchors[a][2]);
    anchors.push_back(an);
  }
  // Keyframes at 24 Hz (every 5th motion-capture pose), each the true pose.
  std::vector<fusion::Sim3d> poses;
  std::vector<double> times;
  for (std::size_t i = 0; i < d.mocap.size(); i += 5) {
    const auto& m = d.mocap[i];
    poses.emplace_back(Eigen::Quaterniond(m[4], m[5], m[6], m[7]).normalized(), Eigen::Vector3d(m[1], m[2], m[3]),
                       0.0);
    times.push_back(m[0]);
  }
  setup.S_G_L = poses.front();
  fusion::SwarmGraph g({}, {setup}, anchors);
  for (std::size_t k = 0; k < poses.size(); ++k) {
    fusion::KeyframeMeasurement kf;
    kf.agent = 1;
    kf.id = static_cast<fusion::KeyframeId>(k);
    kf.t = times[k];
    kf.S_L_Ck = poses.front().inverse() * poses[k];
    kf.info_odom = fusion::makeInformation(1e-3, 1e-4, 1e-4);
    ASSERT_TRUE(g.addKeyframe(kf).ok()) << k;
  }
  // Every 4th range row (25 Hz), the data set's tag 1 column of each anchor.
  std::map<std::size_t, std::vector<double>> truth_err;  // anchor -> z - d_true, the same rows
  std::set<double> rows;
  for (std::size_t i = 0; i < d.uwb.size(); i += 4) {
    const auto& u = d.uwb[i];
    if (u[0] <= times.front() || u[0] >= times.back()) continue;
    rows.insert(u[0]);
    for (std::size_t a = 0; a < 8; ++a) {
      const double z = u[1 + 3 * a + kTag];
      if (std::isfinite(z)) g.addAnchorRange({1, static_cast<fusion::AnchorId>(a), u[0], z, 0.1});
    }
  }
  for (const auto& o : d.obs) {
    const std::string suffix = "-t" + std::to_string(kTag);
    if (o.link.size() < suffix.size() || o.link.compare(o.link.size() - suffix.size(), suffix.size(), suffix) != 0 ||
        rows.count(o.t) == 0)
      continue;
    truth_err[static_cast<std::size_t>(std::stoul(o.link.substr(1)))].push_back(o.z - o.d_true);
  }
  const auto residuals = fusion::rangeResiduals(g);
  const auto links = fusion::linkResiduals(residuals);
  ASSERT_EQ(links.size(), 8u);
  for (const auto& l : links) {
    const auto& e = truth_err.at(l.b);
    std::printf("anchor %u: %zu ranges, innovation median %+.3f m, std %.3f m; motion capture: %zu errors, median %+.3f m\n",
                l.b, l.ranges, l.median, l.std_dev, e.size(), ranging::median(e));
    EXPECT_EQ(l.ranges, e.size()) << "anchor " << l.b;
    EXPECT_NEAR(l.median, ranging::median(e), 0.005) << "anchor " << l.b;
  }
}
