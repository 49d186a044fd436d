// The paper's UWB error model (CoVOR-SLAM, Lee et al.):
//   Z = d + b_sys(theta1, theta2, d) + b_m + eta
//   b_sys = b0 + b_dist * d + b_angle * (sin^2 theta1 + sin^2 theta2)
//     theta_i: elevation of the line of sight seen from antenna i (0 = in the
//     antenna's horizontal plane, where a vertical dipole radiates best)
//   b_m: multipath bias, a Gaussian random walk per link (mean-reverting with
//     time constant tau so that it stays bounded over long runs)
//   eta ~ N(0, sigma^2)
// plus dropouts and NLOS outliers (positive excess, uniform in
// [nlos_min, nlos_max]). Links beyond max_range produce nothing.
// Defaults: b0 = 0.18 m, sigma = 0.10 m from the LIAS-CUHKSZ planar data
// (median error +0.17..0.18 m, 1.4826 MAD 0.095..0.098 m; see
// docs/uwb_model.md); max range 200 m as in the paper.
#pragma once

#include <map>
#include <optional>
#include <random>
#include <tuple>

#include <Eigen/Core>

#include "covor/ranging/range_sample.h"

namespace covor::ranging {

struct UwbModelConfig {
  double rate_hz = 1.0;       ///< ranging epochs per second
  double max_range = 200.0;   ///< [m]
  double sigma = 0.10;        ///< eta [m]
  double b0 = 0.18;           ///< [m]
  double b_dist = 0.0;        ///< [m / m]
  /// The distance term saturates here: a fitted slope is not extrapolated
  /// beyond the ranges it was fitted on.
  double b_dist_range = 1e9;  ///< [m]
  double b_angle = 0.10;      ///< [m]
  double multipath_sigma = 0.02;  ///< random-walk step [m / sqrt(s)]
  double multipath_tau = 20.0;    ///< mean reversion [s]
  double dropout = 0.02;
  double nlos_rate = 0.01;
  double nlos_min = 0.5, nlos_max = 3.0;  ///< [m]
  double reported_sigma = 0.15;  ///< sigma put in the samples (noise + unmodelled bias)
};

class UwbSimulator {
 public:
  UwbSimulator(UwbModelConfig config, std::uint64_t seed);
  /// One range between antenna positions p1, p2 (in a z-up or y-down frame;
  /// `up` is the unit vertical). nullopt: out of range or dropped.
  std::optional<RangeSample> measure(std::uint32_t agent, RangeSample::PeerKind kind,
                                     std::uint32_t peer, double t, const Eigen::Vector3d& p1,
                                     const Eigen::Vector3d& p2, const Eigen::Vector3d& up);
  const UwbModelConfig& config() const { return config_; }

 private:
  struct Link {
    double b_m = 0.0;
    double t = 0.0;
    bool init = false;
  };
  UwbModelConfig config_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  std::uniform_real_distribution<double> uniform_{0.0, 1.0};
  std::map<std::tuple<std::uint32_t, int, std::uint32_t>, Link> links_;
};

}  // namespace covor::ranging
