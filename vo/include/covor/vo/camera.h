// Pinhole camera of rectified images, and KITTI calibration files.
#pragma once

#include <string>

namespace covor::vo {

struct PinholeCamera {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double baseline = 0;  ///< stereo baseline [m], 0 if unknown
};

/// Reads P0 (and P1 for the baseline) from a KITTI calib.txt, with or
/// without "P0:" labels. Throws std::runtime_error naming file and line.
PinholeCamera readKittiCalib(const std::string& path);

}  // namespace covor::vo
