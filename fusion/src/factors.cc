// The only translation unit that instantiates autodiff (bias prior, manifold Minus).
#include "covor/fusion/factors.h"

#include <algorithm>

#include <ceres/autodiff_cost_function.h>
#include <ceres/autodiff_manifold.h>
#include <ceres/sized_cost_function.h>

#include <Eigen/Cholesky>

#include "covor/fusion/sim3_manifold.h"

namespace covor::fusion {
namespace {

// ad(xi) of sim(3) in the tangent order [rho, phi, sigma]: [xi1, xi2]^ = (ad(xi1) xi2)^.
Mat7 ad(const Vec7& xi) {
  const Eigen::Vector3d rho = xi.head<3>(), phi = xi.segment<3>(3);
  Mat7 A = Mat7::Zero();
  A.block<3, 3>(0, 0) = Sim3d::hat(phi) + xi(6) * Eigen::Matrix3d::Identity();
  A.block<3, 3>(0, 3) = Sim3d::hat(rho);
  A.block<3, 1>(0, 6) = -rho;
  A.block<3, 3>(3, 3) = Sim3d::hat(phi);
  return A;
}

// Inverse left Jacobian, Log(Exp(d) Exp(e)) = e + Jl^-1(e) d + O(|d|^2), by its
// Bernoulli series to the ad^4 term (relative error ~ |ad(e)|^6 / 30240: 3e-5 at
// |e| = 1, far below what LM notices; residuals here are a few sigma of the odometry).
Mat7 leftJacobianInverse(const Vec7& e) {
  const Mat7 A = ad(e);
  const Mat7 A2 = A * A;
  return Mat7::Identity() - 0.5 * A + (1.0 / 12.0) * A2 - (1.0 / 720.0) * (A2 * A2);
}

// L (7x8) with L * PlusJacobian(x) = I: lifts a Jacobian w.r.t. the left-perturbation
// tangent to one w.r.t. the 8 parameters that gives it back after Ceres applies the
// manifold. Rows [rho phi sigma], columns [qx qy qz qw tx ty tz ls].
Eigen::Matrix<double, 7, 8> tangentLift(const double* x) {
  const Eigen::Vector3d qv(x[0], x[1], x[2]);
  const double qw = x[3];
  const Eigen::Vector3d t(x[4], x[5], x[6]);
  const double n2 = qv.squaredNorm() + qw * qw;
  Eigen::Matrix<double, 3, 4> Lq;
  Lq.leftCols<3>() = (2.0 / n2) * (qw * Eigen::Matrix3d::Identity() + Sim3d::hat(qv));
  Lq.col(3) = (-2.0 / n2) * qv;
  Eigen::Matrix<double, 7, 8> L = Eigen::Matrix<double, 7, 8>::Zero();
  L.block<3, 4>(0, 0) = Sim3d::hat(t) * Lq;
  L.block<3, 3>(0, 4) = Eigen::Matrix3d::Identity();
  L.block<3, 1>(0, 7) = -t;
  L.block<3, 4>(3, 0) = Lq;
  L(6, 7) = 1.0;
  return L;
}

using Jac7x8 = Eigen::Map<Eigen::Matrix<double, 7, 8, Eigen::RowMajor>>;

// Prior r = U Log(Z^-1 S). With S <- Exp(d) S: Z^-1 Exp(d) S = Exp(Ad(Z^-1) d) Z^-1 S,
// so dr/dd = U Jl^-1(e) Ad(Z^-1).
class PriorCost final : public ceres::SizedCostFunction<7, 8> {
 public:
  PriorCost(const Sim3d& Z, const Mat7& U) : Z_inv_(Z.inverse()), U_(U), Ad_Z_inv_(Z_inv_.adjoint()) {}
  bool Evaluate(double const* const* p, double* r, double** J) const override {
    const Vec7 e = (Z_inv_ * Sim3d::fromParams(p[0])).log();
    Eigen::Map<Vec7> res(r);
    res = U_ * e;
    if (J && J[0]) {
      Jac7x8 J0(J[0]);
      J0 = U_ * leftJacobianInverse(e) * Ad_Z_inv_ * tangentLift(p[0]);
    }
    return true;
  }

 private:
  Sim3d Z_inv_;
  Mat7 U_, Ad_Z_inv_;
};

// Odometry r = U Log(E), E = Z^-1 S_i^-1 S_j. With S_j <- Exp(d) S_j:
// E' = Exp(Ad(Z^-1 S_i^-1) d) E; with S_i <- Exp(d) S_i: E' = Exp(-Ad(Z^-1 S_i^-1) d) E.
class OdometryCost final : public ceres::SizedCostFunction<7, 8, 8> {
 public:
  OdometryCost(const Sim3d& Z, const Mat7& U) : Z_inv_(Z.inverse()), U_(U) {}
  bool Evaluate(double const* const* p, double* r, double** J) const override {
    const Sim3d A = Z_inv_ * Sim3d::fromParams(p[0]).inverse();
    const Vec7 e = (A * Sim3d::fromParams(p[1])).log();
    Eigen::Map<Vec7> res(r);
    res = U_ * e;
    if (!J || (!J[0] && !J[1])) return true;
    const Mat7 Jt = U_ * leftJacobianInverse(e) * A.adjoint();
    if (J[0]) {
      Jac7x8 J0(J[0]);
      J0 = -Jt * tangentLift(p[0]);
    }
    if (J[1]) {
      Jac7x8 J1(J[1]);
      J1 = Jt * tangentLift(p[1]);
    }
    return true;
  }

 private:
  Sim3d Z_inv_;
  Mat7 U_;
};

// d(R(q) v)/d[qx qy qz qw] for a unit quaternion (the form Eigen's q * v uses).
Eigen::Matrix<double, 3, 4> rotateJacobian(const Eigen::Quaterniond& q, const Eigen::Vector3d& v) {
  const Eigen::Vector3d u = q.vec();
  const double w = q.w();
  Eigen::Matrix<double, 3, 4> J;
  // R v = v + 2 w (u x v) + 2 u x (u x v)
  J.leftCols<3>() = -2.0 * w * Sim3d::hat(v) +
                    2.0 * (u.dot(v) * Eigen::Matrix3d::Identity() + u * v.transpose() -
                           2.0 * v * u.transpose());
  J.col(3) = 2.0 * u.cross(v);
  return J;
}

using Row8 = Eigen::Map<Eigen::Matrix<double, 1, 8>>;
Row8 row8(double* p) { return Row8(p); }

// Antenna position between two keyframes, and its Jacobians w.r.t. both blocks.
struct AntennaEval {
  Eigen::Vector3d p;
  Eigen::Matrix<double, 3, 8> J0, J1;
};
AntennaEval evalAntenna(const double* s0, const double* s1, double alpha, const Eigen::Vector3d& l,
                        bool jacobians) {
  const Eigen::Quaterniond q0(s0[3], s0[0], s0[1], s0[2]);
  const Eigen::Quaterniond q1(s1[3], s1[0], s1[1], s1[2]);
  const Eigen::Vector3d t0(s0[4], s0[5], s0[6]), t1(s1[4], s1[5], s1[6]);
  AntennaEval e;
  e.p = (1.0 - alpha) * (t0 + q0 * l) + alpha * (t1 + q1 * l);
  if (jacobians) {
    e.J0.setZero();
    e.J1.setZero();
    e.J0.leftCols<4>() = (1.0 - alpha) * rotateJacobian(q0, l);
    e.J0.block<3, 3>(0, 4) = (1.0 - alpha) * Eigen::Matrix3d::Identity();
    e.J1.leftCols<4>() = alpha * rotateJacobian(q1, l);
    e.J1.block<3, 3>(0, 4) = alpha * Eigen::Matrix3d::Identity();
  }
  return e;
}

class InterRangeCost final : public ceres::SizedCostFunction<1, 8, 8, 8, 8, 1> {
 public:
  InterRangeCost(double z, double sigma, double alpha_a, double alpha_b, const Eigen::Vector3d& l_a,
                 const Eigen::Vector3d& l_b)
      : z_(z), inv_sigma_(1.0 / sigma), alpha_a_(alpha_a), alpha_b_(alpha_b), l_a_(l_a), l_b_(l_b) {}
  bool Evaluate(double const* const* p, double* r, double** J) const override {
    const bool jac = J != nullptr;
    const AntennaEval a = evalAntenna(p[0], p[1], alpha_a_, l_a_, jac);
    const AntennaEval b = evalAntenna(p[2], p[3], alpha_b_, l_b_, jac);
    const Eigen::Vector3d d = a.p - b.p;
    const double n = std::sqrt(d.squaredNorm() + 1e-12);
    r[0] = (n + p[4][0] - z_) * inv_sigma_;
    if (!jac) return true;
    const Eigen::RowVector3d g = (inv_sigma_ / n) * d.transpose();
    if (J[0]) row8(J[0]) = g * a.J0;
    if (J[1]) row8(J[1]) = g * a.J1;
    if (J[2]) row8(J[2]) = -g * b.J0;
    if (J[3]) row8(J[3]) = -g * b.J1;
    if (J[4]) J[4][0] = inv_sigma_;
    return true;
  }

 private:
  double z_, inv_sigma_, alpha_a_, alpha_b_;
  Eigen::Vector3d l_a_, l_b_;
};

class AnchorRangeCost final : public ceres::SizedCostFunction<1, 8, 8, 1> {
 public:
  AnchorRangeCost(double z, double sigma, double alpha, const Eigen::Vector3d& l,
                  const Eigen::Vector3d& p_anc)
      : z_(z), inv_sigma_(1.0 / sigma), alpha_(alpha), l_(l), p_anc_(p_anc) {}
  bool Evaluate(double const* const* p, double* r, double** J) const override {
    const bool jac = J != nullptr;
    const AntennaEval a = evalAntenna(p[0], p[1], alpha_, l_, jac);
    const Eigen::Vector3d d = a.p - p_anc_;
    const double n = std::sqrt(d.squaredNorm() + 1e-12);
    r[0] = (n + p[2][0] - z_) * inv_sigma_;
    if (!jac) return true;
    const Eigen::RowVector3d g = (inv_sigma_ / n) * d.transpose();
    if (J[0]) row8(J[0]) = g * a.J0;
    if (J[1]) row8(J[1]) = g * a.J1;
    if (J[2]) J[2][0] = inv_sigma_;
    return true;
  }

 private:
  double z_, inv_sigma_, alpha_;
  Eigen::Vector3d l_, p_anc_;
};

struct BiasPriorResidual {
  double mean, inv_sigma;
  template <typename T>
  bool operator()(const T* b, T* r) const {
    r[0] = (b[0] - T(mean)) * T(inv_sigma);
    return true;
  }
};

struct Sim3PlusMinus {
  template <typename T>
  bool Plus(const T* x, const T* delta, T* x_plus_delta) const {
    const Eigen::Map<const Eigen::Matrix<T, 7, 1>> d(delta);
    (Sim3<T>::exp(d) * Sim3<T>::fromParams(x)).toParams(x_plus_delta);
    return true;
  }
  template <typename T>
  bool Minus(const T* y, const T* x, T* y_minus_x) const {
    Eigen::Map<Eigen::Matrix<T, 7, 1>> out(y_minus_x);
    out = (Sim3<T>::fromParams(y) * Sim3<T>::fromParams(x).inverse()).log();
    return true;
  }
};

}  // namespace

bool sqrtInformation(const Mat7& info, Mat7* U) {
  if (!info.allFinite()) return false;
  if ((info - info.transpose()).cwiseAbs().maxCoeff() > 1e-9 * (1.0 + info.cwiseAbs().maxCoeff()))
    return false;
  Eigen::LLT<Mat7> llt(info);
  if (llt.info() != Eigen::Success) return false;
  const Mat7 L = llt.matrixL();
  if (L.diagonal().minCoeff() <= 0.0) return false;
  *U = L.transpose();
  return true;
}

std::unique_ptr<ceres::CostFunction> makePriorFactor(const Sim3d& Z_G_C0, const Mat7& sqrt_info) {
  return std::make_unique<PriorCost>(Z_G_C0, sqrt_info);
}

std::unique_ptr<ceres::CostFunction> makeOdometryFactor(const Sim3d& Z_Ci_Cj,
                                                        const Mat7& sqrt_info) {
  return std::make_unique<OdometryCost>(Z_Ci_Cj, sqrt_info);
}

std::unique_ptr<ceres::CostFunction> makeInterRangeFactor(double Z_a_b, double sigma,
                                                          double alpha_a, double alpha_b,
                                                          const Eigen::Vector3d& l_a,
                                                          const Eigen::Vector3d& l_b) {
  return std::make_unique<InterRangeCost>(Z_a_b, sigma, alpha_a, alpha_b, l_a, l_b);
}

std::unique_ptr<ceres::CostFunction> makeAnchorRangeFactor(double Z_a_anc, double sigma_eff,
                                                           double alpha,
                                                           const Eigen::Vector3d& l_a,
                                                           const Eigen::Vector3d& p_G_anc) {
  return std::make_unique<AnchorRangeCost>(Z_a_anc, sigma_eff, alpha, l_a, p_G_anc);
}

std::unique_ptr<ceres::CostFunction> makeBiasPriorFactor(double mean, double sigma) {
  return std::make_unique<ceres::AutoDiffCostFunction<BiasPriorResidual, 1, 1>>(
      new BiasPriorResidual{mean, 1.0 / sigma});
}

namespace {

// Analytic Plus and PlusJacobian (the solver's hot path); Minus and its
// Jacobian from autodiff, which only tests and covariance use.
class Sim3Manifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 8; }
  int TangentSize() const override { return 7; }

  // Exact for every step that keeps |log s| <= kMaxLogScale. Beyond, the log
  // scale is clamped, so that no state of the solver can reach a scale that
  // underflows to 0 or overflows (NaN residuals, and Ceres CHECK-fails on a
  // non-finite state). Plus must not fail for a large finite step either:
  // Ceres also evaluates Plus(x, -gradient) and ends the solve if it fails.
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    Vec7 d = Eigen::Map<const Vec7>(delta);
    if (!d.allFinite()) return false;
    d(6) = std::clamp(d(6), -2.0 * kMaxLogScale, 2.0 * kMaxLogScale);
    (Sim3d::exp(d) * Sim3d::fromParams(x)).toParams(x_plus_delta);
    x_plus_delta[7] = std::clamp(x_plus_delta[7], -kMaxLogScale, kMaxLogScale);
    return Eigen::Map<const Eigen::Matrix<double, 8, 1>>(x_plus_delta).allFinite();
  }

  // d/d delta of params(Exp(delta) * X) at delta = 0; rows [qx qy qz qw tx ty tz ls],
  // columns [rho phi sigma].
  bool PlusJacobian(const double* x, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 8, 7, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    const Eigen::Vector3d qv(x[0], x[1], x[2]);
    const double qw = x[3];
    const Eigen::Vector3d t(x[4], x[5], x[6]);
    // q' = [phi/2, 1] (x) q: vec' = qw phi/2 + phi/2 x qv, w' = -phi/2 . qv
    J.block<3, 3>(0, 3) = 0.5 * (qw * Eigen::Matrix3d::Identity() - Sim3d::hat(qv));
    J.block<1, 3>(3, 3) = -0.5 * qv.transpose();
    // t' = exp(sigma) Exp(phi) t + W rho, W = I at 0
    J.block<3, 3>(4, 0) = Eigen::Matrix3d::Identity();
    J.block<3, 3>(4, 3) = -Sim3d::hat(t);
    J.block<3, 1>(4, 6) = t;
    J(7, 6) = 1.0;
    return true;
  }

  bool RightMultiplyByPlusJacobian(const double* x, const int num_rows, const double* ambient_matrix,
                                   double* tangent_matrix) const override {
    Eigen::Matrix<double, 8, 7, Eigen::RowMajor> J;
    PlusJacobian(x, J.data());
    using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    const Eigen::Map<const RowMat> A(ambient_matrix, num_rows, 8);
    Eigen::Map<RowMat> T(tangent_matrix, num_rows, 7);
    T.noalias() = A * J;
    return true;
  }

  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    return autodiff_.Minus(y, x, y_minus_x);
  }
  bool MinusJacobian(const double* x, double* jacobian) const override {
    return autodiff_.MinusJacobian(x, jacobian);
  }

 private:
  ceres::AutoDiffManifold<Sim3PlusMinus, 8, 7> autodiff_;
};

}  // namespace

std::unique_ptr<ceres::Manifold> makeSim3Manifold() { return std::make_unique<Sim3Manifold>(); }

}  // namespace covor::fusion
