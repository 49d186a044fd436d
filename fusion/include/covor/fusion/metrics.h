// Trajectory error metrics: ATE (raw, SE(3)-, Sim(3)-aligned, joint), RPE.
#pragma once

#include <optional>
#include <vector>

#include "covor/fusion/sim3.h"

namespace covor::fusion {

struct Alignment {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double s = 1.0;
};

/// Umeyama (1991) least-squares alignment: finds (s, R, t) minimising
/// sum |gt_i - (s R est_i + t)|^2. with_scale = false gives SE(3).
/// nullopt when fewer than 3 points or degenerate.
std::optional<Alignment> umeyama(const std::vector<Eigen::Vector3d>& est,
                                 const std::vector<Eigen::Vector3d>& gt, bool with_scale);

/// RMSE of |gt_i - est_i| without alignment.
double ateRmse(const std::vector<Eigen::Vector3d>& est, const std::vector<Eigen::Vector3d>& gt);
/// RMSE after applying the alignment to est.
double ateRmse(const std::vector<Eigen::Vector3d>& est, const std::vector<Eigen::Vector3d>& gt,
               const Alignment& a);

/// Relative pose error over index steps of `delta`: RMSE of translational error
/// of (est_i^-1 est_{i+d}) vs (gt_i^-1 gt_{i+d}) in metres, using the rigid
/// parts (scale of est is applied to its translations).
double rpeTranslationRmse(const std::vector<Sim3d>& est, const std::vector<Sim3d>& gt,
                          std::size_t delta);

/// The KITTI odometry benchmark's relative error (Geiger et al., CVPR 2012, and its
/// devkit): for every `step`-th start index i and every segment length L in `lengths_m`,
/// j is the first index whose path length along gt from i reaches L, and the error pose
/// E = (est_i^-1 est_j)^-1 (gt_i^-1 gt_j) of the rigid parts (camera centres in metres, as
/// given, so a scale error counts). t_rel = |t(E)| / L and r_rel = angle(E) / L, averaged
/// over all segments. nullopt when no segment fits (trajectory shorter than every L).
struct SegmentErrors {
  double t_rel = 0.0;            ///< metres per metre (x100: the benchmark's %)
  double r_rel_rad_per_m = 0.0;  ///< radians per metre
  std::size_t segments = 0;
};
std::optional<SegmentErrors> kittiSegmentErrors(const std::vector<Sim3d>& est,
                                                const std::vector<Sim3d>& gt,
                                                const std::vector<double>& lengths_m = {100, 200, 300, 400, 500, 600, 700, 800},
                                                std::size_t step = 1);

/// Covariance in G (3x3) of the camera centre t of S_G_C, given the 7x7
/// covariance of S_G_C in the left-perturbation tangent (rho, phi, sigma):
/// Exp(d) S moves t by rho - t^ phi + sigma t to first order.
Eigen::Matrix3d positionCovariance(const Sim3d& S_G_C, const Mat7& cov);

/// Covariance (6x6) of the rigid pose of S_G_C in the order (position in G,
/// rotation about G's axes), what ROS's PoseWithCovariance holds: the
/// position block as positionCovariance, the rotation block phi's, and their
/// cross terms. The scale's own variance goes into the position only.
Eigen::Matrix<double, 6, 6> poseCovariance(const Sim3d& S_G_C, const Mat7& cov);

}  // namespace covor::fusion
