// Pinhole camera of rectified images, lens calibration of a real camera, and
// KITTI calibration files.
#pragma once

#include <optional>
#include <string>

namespace covor::vo {

struct PinholeCamera {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double baseline = 0;  ///< stereo baseline [m], 0 if unknown
};

/// Lens distortion in OpenCV's radial-tangential ("plumb bob") order, the
/// order cv::calibrateCamera and ROS camera_info use: k1 k2 p1 p2 k3.
struct Distortion {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;
  bool any() const { return k1 != 0 || k2 != 0 || p1 != 0 || p2 != 0 || k3 != 0; }
};

/// What a real camera needs: intrinsics of the raw image, its distortion and
/// the image size they were calibrated for (0 x 0: unknown, any size taken).
struct CameraCalibration {
  PinholeCamera pinhole;  ///< of the raw (distorted) image
  Distortion distortion;
  int width = 0, height = 0;
};

/// The pinhole camera of the undistorted images (keeping only valid pixels:
/// no border), or nullopt when the lens model is unusable over the image: a
/// radial model that turns back before the farthest image corner (it folds
/// over), or a rectified focal length that is not finite or more than 5 times
/// off the raw one. Without distortion, the raw camera. Needs the size when
/// distorted.
std::optional<PinholeCamera> rectifiedCamera(const CameraCalibration& calib);

struct LiveCameraConfig {
  /// "0" (a device index), "/dev/video0", a file or stream URL that FFMPEG
  /// reads, or a GStreamer pipeline ending in "appsink".
  std::string device = "0";
  int width = 0, height = 0;  ///< capture size to ask for (0: the device's own)
  double fps = 0;             ///< frame rate to ask for (0: the device's own)
  /// Delay from exposure to read [s]; subtracted from the stamps.
  double latency_s = 0.0;
  double reopen_initial_s = 0.5, reopen_max_s = 8.0;
};

/// Reads P0 (and P1 for the baseline) from a KITTI calib.txt, with or
/// without "P0:" labels. Throws std::runtime_error naming file and line.
PinholeCamera readKittiCalib(const std::string& path);

}  // namespace covor::vo
