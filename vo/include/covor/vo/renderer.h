// A small renderer of textured planar scenes along known camera paths, for
// VO tests with exact ground truth (turns, stops, pure rotation, fast motion,
// blank/dark/duplicated frames, motion blur).
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "covor/fusion/sim3.h"
#include "covor/vo/camera.h"

namespace covor::vo {

struct TexturedPlane {
  Eigen::Vector3d n;      ///< unit normal
  double d;               ///< plane: n . p = d
  Eigen::Vector3d u, v;   ///< in-plane axes for the texture
  std::uint32_t seed;     ///< texture seed
};

/// A street-like scene in camera coordinates (x right, y down, z forward):
/// ground at y = +1.6 m, building facades at x = -8 and x = +8, and a far wall.
std::vector<TexturedPlane> makeStreetScene(std::uint32_t seed);

/// Renders the scene seen from pose T_W_C (camera -> world) into a 8-bit image.
cv::Mat renderView(const std::vector<TexturedPlane>& scene, const PinholeCamera& cam,
                   const fusion::Sim3d& T_W_C, int width, int height);

}  // namespace covor::vo
