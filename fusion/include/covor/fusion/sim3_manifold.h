// ceres::Manifold for Sim3d in the 8-double layout [qx qy qz qw tx ty tz log_s].
// Left perturbation: x (+) delta = Exp(delta) * x, y (-) x = Log(y * x^-1).
#pragma once

#include <ceres/manifold.h>

#include <memory>

namespace covor::fusion {

/// The manifold keeps every state's |log s| at most this (a scale within
/// [1e-13, 1e13]): Plus clamps beyond it, and is exact within it.
constexpr double kMaxLogScale = 30.0;

std::unique_ptr<ceres::Manifold> makeSim3Manifold();

}  // namespace covor::fusion
