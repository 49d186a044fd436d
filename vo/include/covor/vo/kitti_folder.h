// A KITTI odometry folder's lists and calibration, read without OpenCV (no
// image is decoded), so that a configuration can be checked by a program
// that never reads an image (covor-agent --check, covor-replay).
#pragma once

#include <string>
#include <vector>

#include "covor/vo/camera.h"

namespace covor::vo {

struct KittiFolder {
  PinholeCamera camera;             ///< P0, and the baseline from P1
  std::vector<std::string> left;    ///< image_0/*.png, sorted
  std::vector<std::string> right;   ///< image_1/ of the same names (stereo only)
  std::vector<double> times;        ///< one for each left image; empty: none given
  std::string times_path;           ///< times.txt, when there is one
  std::string poses_path;           ///< poses.txt (ground truth), when there is one
};

/// Reads image_0/ (and image_1/ with `stereo`), calib.txt and times.txt:
/// times.txt holds a time for each image at least (readTimes), stereo needs
/// P1's baseline. Throws std::runtime_error naming the file (and line).
KittiFolder readKittiFolder(const std::string& dir, bool stereo = false);

}  // namespace covor::vo
