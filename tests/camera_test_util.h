// The tests' distorted camera: KITTI-06 frames as a real lens would see them.
#pragma once

#include <cstdio>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "covor/vo/camera.h"
#include "test_data.h"

namespace covor::test {

inline std::string kitti06Dir() { return sharedDataDir() + "/kitti_odometry_06_frames000-050_gray"; }

inline cv::Mat kitti06Frame(int i) {
  char name[32];
  std::snprintf(name, sizeof name, "%06d.png", i);
  return cv::imread(kitti06Dir() + "/image_0/" + name, cv::IMREAD_GRAYSCALE);
}

inline cv::Matx33d intrinsics(const vo::PinholeCamera& c) { return {c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1}; }
inline cv::Vec<double, 5> coefficients(const vo::Distortion& d) { return {d.k1, d.k2, d.p1, d.p2, d.k3}; }

// Raw pixels to undistorted normalised coordinates, iterated to convergence
// (OpenCV's default 5 iterations leave 0.1 px at this lens's corners).
inline std::vector<cv::Point2d> undistortExactly(const std::vector<cv::Point2d>& raw, const vo::CameraCalibration& c) {
  std::vector<cv::Point2d> n;
  cv::undistortPoints(raw, n, intrinsics(c.pinhole), coefficients(c.distortion), cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-12));
  return n;
}

// A strongly distorted lens (barrel, some tangential) with a narrower field
// of view than KITTI's camera, so that every raw pixel sees the KITTI image.
inline vo::CameraCalibration distortedKittiCamera() {
  const vo::PinholeCamera kitti = vo::readKittiCalib(kitti06Dir() + "/calib.txt");
  vo::CameraCalibration c;
  c.pinhole = kitti;
  c.pinhole.fx = kitti.fx * 1.35;
  c.pinhole.fy = kitti.fy * 1.35;
  c.distortion = {-0.30, 0.10, 4e-4, -3e-4, 0.0};
  c.width = 1226;
  c.height = 370;
  return c;
}

// What a camera with calibration `raw` sees of the scene imaged by the
// pinhole camera `src`: each raw pixel samples its undistorted ray.
class DistortedView {
 public:
  DistortedView(const vo::PinholeCamera& src, const vo::CameraCalibration& raw, cv::Size src_size)
      : mx_(raw.height, raw.width, CV_32F), my_(raw.height, raw.width, CV_32F) {
    std::vector<cv::Point2d> px;
    for (int v = 0; v < raw.height; ++v)
      for (int u = 0; u < raw.width; ++u) px.emplace_back(u, v);
    const auto n = undistortExactly(px, raw);
    for (int v = 0; v < raw.height; ++v)
      for (int u = 0; u < raw.width; ++u) {
        const auto& q = n[static_cast<std::size_t>(v * raw.width + u)];
        const double x = src.fx * q.x + src.cx, y = src.fy * q.y + src.cy;
        mx_.at<float>(v, u) = static_cast<float>(x);
        my_.at<float>(v, u) = static_cast<float>(y);
        inside_ = inside_ && x >= 0 && y >= 0 && x <= src_size.width - 1 && y <= src_size.height - 1;
      }
  }
  /// Every raw pixel sees the source image.
  bool inside() const { return inside_; }
  cv::Mat operator()(const cv::Mat& img) const {
    cv::Mat out;
    cv::remap(img, out, mx_, my_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    return out;
  }

 private:
  cv::Mat mx_, my_;
  bool inside_ = true;
};

}  // namespace covor::test
