// The only translation unit that instantiates the autodiff residuals.
#include "covor/fusion/factors.h"

#include <ceres/autodiff_cost_function.h>
#include <ceres/autodiff_manifold.h>

#include <Eigen/Cholesky>

#include "covor/fusion/sim3_manifold.h"

namespace covor::fusion {
namespace {

template <typename T>
Sim3<T> blockToSim3(const T* p) {
  return Sim3<T>::fromParams(p);
}

struct PriorResidual {
  PriorResidual(const Sim3d& Z, const Mat7& U) : Z_inv(Z.inverse()), sqrt_info(U) {}
  template <typename T>
  bool operator()(const T* s, T* r) const {
    const Sim3<T> E = Z_inv.cast<T>() * blockToSim3(s);
    Eigen::Map<Eigen::Matrix<T, 7, 1>> res(r);
    res = sqrt_info.cast<T>() * E.log();
    return true;
  }
  Sim3d Z_inv;
  Mat7 sqrt_info;
};

struct OdometryResidual {
  OdometryResidual(const Sim3d& Z, const Mat7& U) : Z_inv(Z.inverse()), sqrt_info(U) {}
  template <typename T>
  bool operator()(const T* si, const T* sj, T* r) const {
    const Sim3<T> E = Z_inv.cast<T>() * blockToSim3(si).inverse() * blockToSim3(sj);
    Eigen::Map<Eigen::Matrix<T, 7, 1>> res(r);
    res = sqrt_info.cast<T>() * E.log();
    return true;
  }
  Sim3d Z_inv;
  Mat7 sqrt_info;
};

template <typename T>
Eigen::Matrix<T, 3, 1> antenna(const T* s0, const T* s1, double alpha, const Eigen::Vector3d& l) {
  const Sim3<T> S0 = blockToSim3(s0);
  const Sim3<T> S1 = blockToSim3(s1);
  const Eigen::Matrix<T, 3, 1> lt = l.cast<T>();
  const Eigen::Matrix<T, 3, 1> p0 = S0.translation() + S0.quat() * lt;
  const Eigen::Matrix<T, 3, 1> p1 = S1.translation() + S1.quat() * lt;
  return T(1.0 - alpha) * p0 + T(alpha) * p1;
}

// Norm with a finite derivative at zero (coincident antennas).
template <typename T>
T safeNorm(const Eigen::Matrix<T, 3, 1>& v) {
  using std::sqrt;
  return sqrt(v.squaredNorm() + T(1e-12));
}

struct InterRangeResidual {
  double z, inv_sigma, alpha_a, alpha_b;
  Eigen::Vector3d l_a, l_b;
  template <typename T>
  bool operator()(const T* a0, const T* a1, const T* b0, const T* b1, const T* bias,
                  T* r) const {
    const Eigen::Matrix<T, 3, 1> d = antenna(a0, a1, alpha_a, l_a) - antenna(b0, b1, alpha_b, l_b);
    r[0] = (safeNorm(d) + bias[0] - T(z)) * T(inv_sigma);
    return true;
  }
};

struct AnchorRangeResidual {
  double z, inv_sigma, alpha;
  Eigen::Vector3d l_a, p_anc;
  template <typename T>
  bool operator()(const T* s0, const T* s1, const T* bias, T* r) const {
    const Eigen::Matrix<T, 3, 1> d = antenna(s0, s1, alpha, l_a) - p_anc.cast<T>();
    r[0] = (safeNorm(d) + bias[0] - T(z)) * T(inv_sigma);
    return true;
  }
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
  return std::make_unique<ceres::AutoDiffCostFunction<PriorResidual, 7, 8>>(
      new PriorResidual(Z_G_C0, sqrt_info));
}

std::unique_ptr<ceres::CostFunction> makeOdometryFactor(const Sim3d& Z_Ci_Cj,
                                                        const Mat7& sqrt_info) {
  return std::make_unique<ceres::AutoDiffCostFunction<OdometryResidual, 7, 8, 8>>(
      new OdometryResidual(Z_Ci_Cj, sqrt_info));
}

std::unique_ptr<ceres::CostFunction> makeInterRangeFactor(double Z_a_b, double sigma,
                                                          double alpha_a, double alpha_b,
                                                          const Eigen::Vector3d& l_a,
                                                          const Eigen::Vector3d& l_b) {
  return std::make_unique<ceres::AutoDiffCostFunction<InterRangeResidual, 1, 8, 8, 8, 8, 1>>(
      new InterRangeResidual{Z_a_b, 1.0 / sigma, alpha_a, alpha_b, l_a, l_b});
}

std::unique_ptr<ceres::CostFunction> makeAnchorRangeFactor(double Z_a_anc, double sigma_eff,
                                                           double alpha,
                                                           const Eigen::Vector3d& l_a,
                                                           const Eigen::Vector3d& p_G_anc) {
  return std::make_unique<ceres::AutoDiffCostFunction<AnchorRangeResidual, 1, 8, 8, 1>>(
      new AnchorRangeResidual{Z_a_anc, 1.0 / sigma_eff, alpha, l_a, p_G_anc});
}

Eigen::Vector3d interpolatedAntenna(const Sim3d& S_G_C0, const Sim3d& S_G_C1, double alpha,
                                    const Eigen::Vector3d& l_C_ant) {
  const Eigen::Vector3d p0 = S_G_C0.translation() + S_G_C0.quat() * l_C_ant;
  const Eigen::Vector3d p1 = S_G_C1.translation() + S_G_C1.quat() * l_C_ant;
  return (1.0 - alpha) * p0 + alpha * p1;
}

std::unique_ptr<ceres::CostFunction> makeBiasPriorFactor(double mean, double sigma) {
  return std::make_unique<ceres::AutoDiffCostFunction<BiasPriorResidual, 1, 1>>(
      new BiasPriorResidual{mean, 1.0 / sigma});
}

std::unique_ptr<ceres::Manifold> makeSim3Manifold() {
  return std::make_unique<ceres::AutoDiffManifold<Sim3PlusMinus, 8, 7>>();
}

}  // namespace covor::fusion
