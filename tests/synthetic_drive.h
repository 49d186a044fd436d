// A synthetic ground truth for tests that need a small, quick swarm.
#pragma once

#include <cmath>
#include <cstddef>

#include "covor/vo/trajectory_io.h"

namespace covor::test {

/// 450 m around a 60 m-radius loop with a gentle up-and-down, at 5 m/s and
/// 10 Hz (x right, y down, z forward).
inline vo::Trajectory syntheticDrive(std::size_t n = 900) {
  vo::Trajectory t;
  const double r = 60.0, v = 5.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double ti = 0.1 * static_cast<double>(i);
    const double th = v * ti / r;
    const Eigen::Vector3d p(r * (1.0 - std::cos(th)), 0.5 * std::sin(0.3 * ti), r * std::sin(th));
    // Heading along the tangent (sin th, 0, cos th): turning right, towards
    // x, is a rotation about the down axis y.
    const Eigen::Quaterniond q(Eigen::AngleAxisd(th, Eigen::Vector3d::UnitY()));
    t.push_back({ti, fusion::Sim3d(q, p, 0.0)});
  }
  return t;
}

}  // namespace covor::test
