// Cost functions of the swarm graph. All factors are weighted by their square-
// root information; robust losses are applied by the solver, not here.
//
// Parameter blocks are Sim3d in the 8-double layout of Sim3::toParams, with
// the manifold of sim3_manifold.h; bias blocks are one double [m].
//
// Residuals (see docs/notation.md):
//   prior     r = L^T Log(Z_G_C0^-1 * S_G_C0)                           (7)
//   odometry  r = L^T Log(Z_Ci_Cj^-1 * S_G_Ci^-1 * S_G_Cj)              (7)
//   range     r = (|p_G_ant_a(t) - p_G_ant_b(t)| + b - Z_a_b) / sigma   (1)
//   anchor    r = (|p_G_ant(t) - p_G_anc| + b - Z_a_anc) / sigma_eff    (1)
// p_G_ant(t) = (1 - alpha) p_G_ant(S_0) + alpha p_G_ant(S_1) with the two
// keyframes that bracket t, and p_G_ant(S) = t_G_C + R_G_C l_C_ant (the lever
// arm is metric, so it is rotated but not scaled).
#pragma once

#include <ceres/cost_function.h>

#include <memory>

#include "covor/fusion/sim3.h"

namespace covor::fusion {

/// Upper-triangular square root U of a symmetric positive-definite matrix
/// (U^T U = info). Returns false when info is not positive definite.
bool sqrtInformation(const Mat7& info, Mat7* U);

std::unique_ptr<ceres::CostFunction> makePriorFactor(const Sim3d& Z_G_C0, const Mat7& sqrt_info);
std::unique_ptr<ceres::CostFunction> makeOdometryFactor(const Sim3d& Z_Ci_Cj,
                                                        const Mat7& sqrt_info);

/// Blocks: S_a0, S_a1, S_b0, S_b1, bias.
std::unique_ptr<ceres::CostFunction> makeInterRangeFactor(double Z_a_b, double sigma,
                                                          double alpha_a, double alpha_b,
                                                          const Eigen::Vector3d& l_a,
                                                          const Eigen::Vector3d& l_b);
/// Blocks: S_0, S_1, bias. sigma_eff already includes the anchor's position
/// uncertainty along the line of sight.
std::unique_ptr<ceres::CostFunction> makeAnchorRangeFactor(double Z_a_anc, double sigma_eff,
                                                           double alpha,
                                                           const Eigen::Vector3d& l_a,
                                                           const Eigen::Vector3d& p_G_anc);

}  // namespace covor::fusion

namespace covor::fusion {
/// Gaussian prior on a scalar bias block: r = (b - mean) / sigma.
std::unique_ptr<ceres::CostFunction> makeBiasPriorFactor(double mean, double sigma);
}  // namespace covor::fusion
