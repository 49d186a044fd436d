// Measurement and set-up types of the swarm factor graph. Pure data.
#pragma once

#include <cstdint>
#include <string>

#include "covor/fusion/sim3.h"

namespace covor::fusion {

using AgentId = std::uint32_t;
using AnchorId = std::uint32_t;
using KeyframeId = std::uint32_t;

/// One keyframe of one agent, as VO produces it and as peers exchange it.
struct KeyframeMeasurement {
  AgentId agent = 0;
  KeyframeId id = 0;  ///< consecutive per agent, starting at 0
  double t = 0.0;     ///< swarm time [s]
  /// VO pose of camera k in the agent's local frame L (VO units; scale 1).
  Sim3d S_L_Ck;
  /// Information (7x7, tangent order rho, phi, sigma) of the relative motion
  /// from the previous keyframe. Ignored for id 0.
  Mat7 info_odom = Mat7::Identity();
  std::uint16_t features = 0;  ///< tracked features at this keyframe (0 if unknown)
};

/// Range between the antennas of two agents at time t.
struct InterRangeMeasurement {
  AgentId agent_a = 0;
  AgentId agent_b = 0;
  double t = 0.0;
  double Z_a_b = 0.0;  ///< measured range [m]
  double sigma = 0.1;  ///< standard deviation [m]
};

/// Range between one agent's antenna and a fixed anchor at time t.
struct AnchorRangeMeasurement {
  AgentId agent = 0;
  AnchorId anchor = 0;
  double t = 0.0;
  double Z_a_anc = 0.0;  ///< measured range [m]
  double sigma = 0.1;    ///< standard deviation [m]
};

/// A fixed UWB anchor with a known position in G.
struct Anchor {
  AnchorId id = 0;
  Eigen::Vector3d p_G_anc = Eigen::Vector3d::Zero();
  Eigen::Matrix3d cov_p = Eigen::Matrix3d::Identity() * 1e-4;  ///< position covariance [m^2]
};

/// What the graph knows about an agent before any keyframe arrives.
struct AgentSetup {
  AgentId id = 0;
  /// Initial local-frame transform: maps the agent's VO frame L into G. Its
  /// scale is the initial guess of metres per VO unit.
  Sim3d S_G_L;
  /// Camera -> UWB antenna offset in the camera frame, in metres.
  Eigen::Vector3d l_C_ant = Eigen::Vector3d::Zero();
  /// Information of the prior on the first keyframe S_G_C0 = S_G_L * S_L_C0.
  Mat7 info_prior = Mat7::Identity() * 1e6;
};

/// Builds a prior information matrix with separate rotation/translation/scale
/// standard deviations (tangent order rho, phi, sigma).
inline Mat7 makeInformation(double sigma_trans, double sigma_rot, double sigma_log_scale) {
  Vec7 d;
  d << Eigen::Vector3d::Constant(1.0 / (sigma_trans * sigma_trans)),
      Eigen::Vector3d::Constant(1.0 / (sigma_rot * sigma_rot)),
      1.0 / (sigma_log_scale * sigma_log_scale);
  return d.asDiagonal();
}

/// (A + A^T) / 2, exactly symmetric. Written `A = 0.5 * (A + A.transpose())`
/// in place, Eigen reads coefficients it has already overwritten (aliasing),
/// and the result is not symmetric (found by tests/fuzz).
inline Mat7 symmetrised(const Mat7& A) {
  Mat7 S = A + A.transpose();
  return 0.5 * S;
}

/// The same with a standard deviation per rotation axis (of the tangent).
inline Mat7 makeInformation(double sigma_trans, const Eigen::Vector3d& sigma_rot,
                            double sigma_log_scale) {
  Vec7 d;
  d << Eigen::Vector3d::Constant(1.0 / (sigma_trans * sigma_trans)),
      sigma_rot.cwiseProduct(sigma_rot).cwiseInverse(), 1.0 / (sigma_log_scale * sigma_log_scale);
  return d.asDiagonal();
}

}  // namespace covor::fusion
