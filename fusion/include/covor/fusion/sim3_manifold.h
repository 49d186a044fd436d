// ceres::Manifold for Sim3d in the 8-double layout [qx qy qz qw tx ty tz log_s].
// Left perturbation: x (+) delta = Exp(delta) * x, y (-) x = Log(y * x^-1).
#pragma once

#include <ceres/manifold.h>

#include <memory>

namespace covor::fusion {

std::unique_ptr<ceres::Manifold> makeSim3Manifold();

}  // namespace covor::fusion
