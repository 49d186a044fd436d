// Fitting the UWB error model to real ranges with ground truth.
//   err = z - d_true = b0 + b_dist d + b_link + b_m(t) + eta (+ outliers)
// Estimates (robust throughout, medians and MADs):
//  * bias against distance (b0 + b_dist d, least squares on inliers),
//  * per-link median bias,
//  * noise sigma (1.4826 MAD of the residual after the per-link bias),
//  * heavy tail: the fraction of residuals beyond `outlier_k` sigma,
//  * multipath: an Ornstein-Uhlenbeck process (time constant tau, stationary
//    sigma_m; random-walk step sigma_rw = sigma_m sqrt(2 / tau)) from the
//    residual autocovariance at two lags, separated from white noise.
#pragma once

#include <array>
#include <map>
#include <string>
#include <vector>

namespace covor::ranging {

struct RangeObservation {
  std::string link;  ///< e.g. "a3-t1" or "r1-r2-4-5"
  double t = 0;      ///< [s]
  double d_true = 0; ///< [m]
  double z = 0;      ///< measured [m]
};

struct LinkStats {
  double median_bias = 0;
  double sigma = 0;
  std::size_t n = 0;
};

struct UwbFit {
  std::size_t n = 0;
  double d_min = 0, d_max = 0;
  double mean_err = 0, median_err = 0, std_err = 0;
  double b0 = 0, b_dist = 0;          ///< linear bias model
  double sigma = 0;                   ///< white noise after per-link bias, robust
  double sigma_pooled = 0;            ///< 1.4826 MAD of the error around the linear model
  double outlier_fraction = 0;        ///< |residual| > outlier_k sigma
  double outlier_k = 4.0;
  double multipath_tau = 0;           ///< [s], 0 when not identifiable
  double multipath_sigma_m = 0;       ///< stationary std [m]
  double multipath_sigma_rw = 0;      ///< [m / sqrt(s)]
  double eta_sigma = 0;               ///< white part of sigma [m]
  std::map<std::string, LinkStats> links;
};

UwbFit fitUwbModel(const std::vector<RangeObservation>& obs, double outlier_k = 4.0);

/// Median bias the fitted linear model predicts for these true distances.
double predictedMedianBias(const UwbFit& f, const std::vector<RangeObservation>& obs);

double median(std::vector<double> v);

// ---- dataset readers (throw std::runtime_error with file and line) ----

/// LIAS-CUHKSZ planar dynamic run ("mid", "fast"): ranges of 8 anchors x 3
/// tags with true ranges from motion capture (tag rule of its SOURCE.md:
/// p_tag = p + R diag(1,-1,-1) t_tag_L). Times in seconds from the run start.
struct LiasRun {
  std::vector<RangeObservation> obs;
  std::vector<std::array<double, 3>> anchors;  ///< G, metres
  std::vector<std::array<double, 3>> tags_L;   ///< rigid-body frame, z up (before the flip)
  /// Motion capture: t, p (3), q (w, x, y, z).
  std::vector<std::array<double, 8>> mocap;
  /// Raw ranges: t, and 24 ranges (NaN when missing), column 3 a + tag.
  std::vector<std::array<double, 25>> uwb;
};
LiasRun readLiasRun(const std::string& dir, const std::string& run);

/// MURP inter-robot windows (1 s means): every i_j / i_j_t pair of every file
/// in a trial folder (e.g. parsed/16).
std::vector<RangeObservation> readMurpTrial(const std::string& dir);

}  // namespace covor::ranging
