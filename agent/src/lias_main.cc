// covor-lias-fuse: real UWB anchor ranges (LIAS-CUHKSZ planar) fused with
// odometry made from the motion capture plus drift. Reports the position
// RMSE with and without the per-anchor bias state.
#include <cstdio>
#include <iostream>
#include <string>

#include "covor/config/cli.h"
#include "covor/fusion/metrics.h"
#include "covor/fusion/solver.h"
#include "covor/ranging/uwb_fit.h"
#include "covor/vo/simulated_vo.h"

using namespace covor;

namespace {
struct Result {
  double rmse = 0, rmse_xy = 0;
  std::vector<double> biases;
};

Result run(const ranging::LiasRun& d, int tag, bool bias_state, bool use_ranges, std::uint64_t seed,
           double range_rate) {
  // Ground truth of the rigid body (camera frame := body frame) from mocap.
  const Eigen::Matrix3d flip = Eigen::Vector3d(1, -1, -1).asDiagonal();
  const Eigen::Vector3d l_ant = flip * Eigen::Vector3d(d.tags_L[static_cast<std::size_t>(tag)][0],
                                                       d.tags_L[static_cast<std::size_t>(tag)][1],
                                                       d.tags_L[static_cast<std::size_t>(tag)][2]);
  vo::SimulatedVoConfig vc;
  vc.monocular = false;
  vc.sigma_rot = Eigen::Vector3d::Constant(5e-3);
  vc.sigma_trans_frac = 0.03;
  vc.sigma_log_scale_stereo = 1e-2;
  vc.min_sigma_distance = 0.05;
  vc.policy.min_distance = 0.3;
  vc.policy.min_rotation_deg = 10;
  vc.policy.max_interval = 0.5;
  vc.policy.min_motion = 0.02;
  vo::SimulatedVo model(1, vc, seed);
  fusion::AgentSetup setup;
  setup.id = 1;
  setup.l_C_ant = l_ant;
  setup.info_prior = fusion::makeInformation(0.02, 0.01, 0.01);
  std::vector<fusion::Anchor> anchors;
  for (std::size_t a = 0; a < d.anchors.size(); ++a) {
    fusion::Anchor an;
    an.id = static_cast<fusion::AnchorId>(a);
    an.p_G_anc = Eigen::Vector3d(d.anchors[a][0], d.anchors[a][1], d.anchors[a][2]);
    an.cov_p = Eigen::Matrix3d::Identity() * 1e-4;
    anchors.push_back(an);
  }
  fusion::GraphConfig gc;
  gc.estimate_bias = bias_state;
  gc.bias_prior_mean = 0.0;
  gc.bias_prior_sigma = 0.5;
  fusion::SolverConfig sc;
  sc.window = 20;
  bool first = true;
  std::vector<Eigen::Vector3d> gt_p, est_p;
  std::vector<fusion::KeyframeMeasurement> kfs;
  std::vector<fusion::Sim3d> truth;
  for (const auto& m : d.mocap) {
    const Eigen::Quaterniond q(m[4], m[5], m[6], m[7]);
    const fusion::Sim3d T(q.normalized(), Eigen::Vector3d(m[1], m[2], m[3]), 0.0);
    auto kf = model.process({m[0], T});
    if (!kf) continue;
    if (first) {
      setup.S_G_L = T;
      first = false;
    }
    kfs.push_back(kf->meas);
    truth.push_back(kf->S_G_C_true);
  }
  fusion::SwarmGraph g(gc, {setup}, anchors);
  fusion::FusionSolver solver(g, sc);
  std::size_t next_kf = 0;
  const std::size_t step = std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(100.0 / range_rate)));
  for (std::size_t i = 0; i < d.uwb.size(); i += step) {
    const auto& u = d.uwb[i];
    while (next_kf < kfs.size() && kfs[next_kf].t <= u[0]) {
      g.addKeyframe(kfs[next_kf++]);
      solver.update();
    }
    if (!use_ranges) continue;
    for (std::size_t a = 0; a < 8; ++a) {
      const double z = u[1 + 3 * a + static_cast<std::size_t>(tag)];
      if (std::isfinite(z)) g.addAnchorRange({1, static_cast<fusion::AnchorId>(a), u[0], z, 0.1});
    }
  }
  while (next_kf < kfs.size()) {
    g.addKeyframe(kfs[next_kf++]);
    solver.update();
  }
  solver.finish();
  const auto traj = g.trajectory(1);
  Result r;
  double s = 0, sxy = 0;
  for (std::size_t k = 0; k < traj.size(); ++k) {
    const Eigen::Vector3d e = traj[k].second.translation() - truth[k].translation();
    s += e.squaredNorm();
    sxy += e.head<2>().squaredNorm();
  }
  r.rmse = std::sqrt(s / static_cast<double>(traj.size()));
  r.rmse_xy = std::sqrt(sxy / static_cast<double>(traj.size()));
  if (bias_state)
    for (std::uint32_t a = 0; a < 8; ++a) r.biases.push_back(g.bias(1, a, true).value_or(NAN));
  return r;
}
}  // namespace

int main(int argc, char** argv) {
  std::string dir = "../shared/data/uwb_lias_cuhksz_planar", runname = "fast";
  std::uint64_t seed = 1;
  double rate = 10.0;
  for (int i = 1; i < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::printf(
          "usage: covor-lias-fuse [--lias DIR] [--run fast|mid] [--seed N] [--rate HZ]\n"
          "Fuses the real UWB anchor ranges of the LIAS CUHK-SZ planar data set with an\n"
          "odometry made from its motion capture plus drift, each of its tags in turn as\n"
          "the antenna, and reports the position error against the motion capture, with\n"
          "and without a bias state per anchor.\n\n"
          "  --lias DIR  the data set (default ../shared/data/uwb_lias_cuhksz_planar)\n"
          "  --run       the dynamic run: fast or mid (default fast)\n"
          "  --seed N    the odometry noise's seed (default 1)\n"
          "  --rate HZ   ranges taken per second (default 10)\n");
      return 0;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "covor-lias-fuse: %s needs a value (usage: covor-lias-fuse [--lias DIR] [--run fast|mid] "
                           "[--seed N] [--rate HZ]; --help)\n", a.c_str());
      return 2;
    }
    if (a == "--lias") dir = argv[i + 1];
    else if (a == "--run") runname = argv[i + 1];
    else if (a == "--seed" || a == "--rate") {
      const bool is_seed = a == "--seed";
      const auto v = config::parseNumberIn(argv[i + 1], is_seed ? 0 : 0.01, is_seed ? 1e15 : 1000, is_seed);
      if (!v) {
        std::fprintf(stderr, "covor-lias-fuse: %s: expected %s, got '%s'\n", a.c_str(),
                     is_seed ? "a whole number in [0, 1e15]" : "a rate in [0.01, 1000] Hz", argv[i + 1]);
        return 2;
      }
      if (is_seed)
        seed = static_cast<std::uint64_t>(*v);
      else
        rate = *v;
    } else {
      std::fprintf(stderr, "usage: covor-lias-fuse [--lias DIR] [--run fast|mid] [--seed N] [--rate HZ]\n");
      return 2;
    }
  }
  try {
    const auto d = ranging::readLiasRun(dir, runname);
    std::printf("LIAS %s: %zu mocap poses, %zu UWB epochs; seed %llu; ranges at %.0f Hz, tag 0..2 each "
                "as the antenna\n",
                runname.c_str(), d.mocap.size(), d.uwb.size(), static_cast<unsigned long long>(seed), rate);
    std::printf("3-D position RMSE of the keyframes [m] (horizontal in brackets)\n");
    std::printf("tag  odometry only     ranges, no bias state   with bias state    reduction  "
                "estimated anchor biases [m]\n");
    double sum_no = 0, sum_b = 0;
    for (int tag = 0; tag < 3; ++tag) {
      const Result vo_only = run(d, tag, false, false, seed, rate);
      const Result nob = run(d, tag, false, true, seed, rate);
      const Result wb = run(d, tag, true, true, seed, rate);
      sum_no += nob.rmse;
      sum_b += wb.rmse;
      std::printf("%3d  %6.3f (%5.3f)   %6.3f (%5.3f)         %6.3f (%5.3f)    %5.0f%%     ", tag,
                  vo_only.rmse, vo_only.rmse_xy, nob.rmse, nob.rmse_xy, wb.rmse, wb.rmse_xy,
                  100.0 * (1.0 - wb.rmse / nob.rmse));
      for (double b : wb.biases) std::printf(" %.2f", b);
      std::printf("\n");
    }
    std::printf("mean RMSE: no bias state %.3f m, bias state %.3f m (%.0f%% lower)\n", sum_no / 3, sum_b / 3,
                100.0 * (1.0 - sum_b / sum_no));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-lias-fuse: %s\n", e.what());
    return 1;
  }
  return 0;
}
