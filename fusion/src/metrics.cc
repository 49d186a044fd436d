#include "covor/fusion/metrics.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

namespace covor::fusion {

std::optional<Alignment> umeyama(const std::vector<Eigen::Vector3d>& est,
                                 const std::vector<Eigen::Vector3d>& gt, bool with_scale) {
  const std::size_t n = std::min(est.size(), gt.size());
  if (n < 3) return std::nullopt;
  Eigen::Vector3d me = Eigen::Vector3d::Zero(), mg = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    me += est[i];
    mg += gt[i];
  }
  me /= static_cast<double>(n);
  mg /= static_cast<double>(n);
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  double var_e = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    cov += (gt[i] - mg) * (est[i] - me).transpose();
    var_e += (est[i] - me).squaredNorm();
  }
  cov /= static_cast<double>(n);
  var_e /= static_cast<double>(n);
  if (var_e < 1e-18) return std::nullopt;
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) S(2, 2) = -1;
  Alignment a;
  a.R = svd.matrixU() * S * svd.matrixV().transpose();
  a.s = with_scale ? (svd.singularValues().asDiagonal() * S).trace() / var_e : 1.0;
  a.t = mg - a.s * a.R * me;
  return a;
}

double ateRmse(const std::vector<Eigen::Vector3d>& est, const std::vector<Eigen::Vector3d>& gt) {
  return ateRmse(est, gt, Alignment{});
}

double ateRmse(const std::vector<Eigen::Vector3d>& est, const std::vector<Eigen::Vector3d>& gt,
               const Alignment& a) {
  const std::size_t n = std::min(est.size(), gt.size());
  if (n == 0) return 0.0;
  double s = 0.0;
  for (std::size_t i = 0; i < n; ++i) s += (gt[i] - (a.s * a.R * est[i] + a.t)).squaredNorm();
  return std::sqrt(s / static_cast<double>(n));
}

double rpeTranslationRmse(const std::vector<Sim3d>& est, const std::vector<Sim3d>& gt,
                          std::size_t delta) {
  const std::size_t n = std::min(est.size(), gt.size());
  if (delta == 0 || n <= delta) return 0.0;
  double s = 0.0;
  std::size_t c = 0;
  for (std::size_t i = 0; i + delta < n; ++i) {
    // Metric relative translation expressed in the first pose's frame.
    const Eigen::Vector3d de =
        est[i].quat().conjugate() * (est[i + delta].translation() - est[i].translation());
    const Eigen::Vector3d dg =
        gt[i].quat().conjugate() * (gt[i + delta].translation() - gt[i].translation());
    s += (de - dg).squaredNorm();
    ++c;
  }
  return std::sqrt(s / static_cast<double>(c));
}

std::optional<SegmentErrors> kittiSegmentErrors(const std::vector<Sim3d>& est,
                                                const std::vector<Sim3d>& gt,
                                                const std::vector<double>& lengths_m,
                                                std::size_t step) {
  const std::size_t n = std::min(est.size(), gt.size());
  if (n < 2 || step == 0) return std::nullopt;
  std::vector<double> dist(n, 0.0);
  for (std::size_t k = 1; k < n; ++k)
    dist[k] = dist[k - 1] + (gt[k].translation() - gt[k - 1].translation()).norm();
  SegmentErrors out;
  double t_sum = 0.0, r_sum = 0.0;
  for (std::size_t i = 0; i < n; i += step) {
    for (double L : lengths_m) {
      if (!(L > 0.0)) continue;
      const auto it = std::lower_bound(dist.begin() + static_cast<std::ptrdiff_t>(i), dist.end(),
                                       dist[i] + L);
      if (it == dist.end()) continue;
      const auto j = static_cast<std::size_t>(it - dist.begin());
      // Relative rigid motions i -> j, in frame i.
      const Eigen::Quaterniond q_e = est[i].quat().conjugate() * est[j].quat();
      const Eigen::Quaterniond q_g = gt[i].quat().conjugate() * gt[j].quat();
      const Eigen::Vector3d t_e =
          est[i].quat().conjugate() * (est[j].translation() - est[i].translation());
      const Eigen::Vector3d t_g =
          gt[i].quat().conjugate() * (gt[j].translation() - gt[i].translation());
      // E = D_e^-1 D_g: rotation q_e^-1 q_g, translation q_e^-1 (t_g - t_e).
      const Eigen::Quaterniond q_E = q_e.conjugate() * q_g;
      const double angle = 2.0 * std::atan2(q_E.vec().norm(), std::abs(q_E.w()));
      t_sum += (t_g - t_e).norm() / L;
      r_sum += angle / L;
      ++out.segments;
    }
  }
  if (out.segments == 0) return std::nullopt;
  out.t_rel = t_sum / static_cast<double>(out.segments);
  out.r_rel_rad_per_m = r_sum / static_cast<double>(out.segments);
  return out;
}

namespace {
// d(position, rotation) / d(rho, phi, sigma) for Exp(d) S_G_C.
Eigen::Matrix<double, 6, 7> poseJacobian(const Sim3d& S_G_C) {
  const Eigen::Vector3d t = S_G_C.translation();
  Eigen::Matrix<double, 6, 7> J = Eigen::Matrix<double, 6, 7>::Zero();
  J.block<3, 3>(0, 0).setIdentity();
  J.block<3, 3>(0, 3) << 0, t.z(), -t.y(), -t.z(), 0, t.x(), t.y(), -t.x(), 0;
  J.block<3, 1>(0, 6) = t;
  J.block<3, 3>(3, 3).setIdentity();
  return J;
}
}  // namespace

Eigen::Matrix3d positionCovariance(const Sim3d& S_G_C, const Mat7& cov) {
  const Eigen::Matrix<double, 3, 7> J = poseJacobian(S_G_C).topRows<3>();
  return J * cov * J.transpose();
}

Eigen::Matrix<double, 6, 6> poseCovariance(const Sim3d& S_G_C, const Mat7& cov) {
  const Eigen::Matrix<double, 6, 7> J = poseJacobian(S_G_C);
  return J * cov * J.transpose();
}

}  // namespace covor::fusion
