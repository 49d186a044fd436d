// Undistortion of a real camera's images into the pinhole images the VO
// expects: a pure stage with precomputed maps.
#pragma once

#include <optional>

#include <opencv2/core.hpp>

#include "covor/vo/camera.h"

namespace covor::vo {

/// An 8-bit grey image of an 8-bit grey, BGR or BGRA frame (grey frames are
/// not copied); nullopt for any other format.
std::optional<cv::Mat> toGray8(const cv::Mat& frame);

class Undistorter {
 public:
  /// Maps for `calib`'s image size. The rectified camera keeps only valid
  /// pixels (no black border, whose edge would draw features): its
  /// intrinsics are camera(). Without distortion, images pass unchanged.
  /// Asserts a calibration that rectifiedCamera() accepts.
  explicit Undistorter(const CameraCalibration& calib);

  /// The pinhole camera of the rectified images.
  const PinholeCamera& camera() const { return rectified_; }
  bool identity() const { return map1_.empty(); }

  /// The rectified image, or nullopt when `raw` is not of the calibrated size
  /// (or empty). 8-bit grey in, 8-bit grey out.
  std::optional<cv::Mat> process(const cv::Mat& raw) const;

  /// Where a raw (distorted) pixel lands in the rectified image.
  cv::Point2d rectifyPoint(const cv::Point2d& raw) const;

 private:
  CameraCalibration calib_;
  PinholeCamera rectified_;
  cv::Mat map1_, map2_;  ///< fixed-point remap tables (empty: identity)
};

}  // namespace covor::vo
