#include "covor/vo/undistorter.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace covor::vo {
namespace {

cv::Matx33d intrinsics(const PinholeCamera& c) { return {c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1}; }

cv::Vec<double, 5> coefficients(const Distortion& d) { return {d.k1, d.k2, d.p1, d.p2, d.k3}; }

}  // namespace

std::optional<cv::Mat> toGray8(const cv::Mat& frame) {
  cv::Mat gray;
  if (frame.type() == CV_8UC1) return frame;
  if (frame.type() == CV_8UC3) {
    cv::cvtColor(frame, gray, cv::COLOR_BGR2GRAY);
  } else if (frame.type() == CV_8UC4) {
    cv::cvtColor(frame, gray, cv::COLOR_BGRA2GRAY);
  } else {
    return std::nullopt;
  }
  return gray;
}

std::optional<PinholeCamera> rectifiedCamera(const CameraCalibration& calib) {
  if (!calib.distortion.any()) return calib.pinhole;
  if (!(calib.width > 0 && calib.height > 0)) return std::nullopt;
  // The radial model r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6) must increase
  // until it reaches the farthest image corner: where it turns back first, one
  // raw pixel belongs to two rays (the lens model folds over) and the
  // undistortion is meaningless. Tangential terms are small and left out.
  const auto& d = calib.distortion;
  const auto& K = calib.pinhole;
  double corner = 0;
  for (const double u : {0.0, static_cast<double>(calib.width)})
    for (const double v : {0.0, static_cast<double>(calib.height)})
      corner = std::max(corner, std::hypot((u - K.cx) / K.fx, (v - K.cy) / K.fy));
  auto rd = [&](double r) {
    const double r2 = r * r;
    return r * (1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3)));
  };
  bool reached = false;
  for (double r = 0, prev = 0; r < 10.0 && !reached; r += 1e-3) {
    const double now = rd(r + 1e-3);
    if (!(now > prev)) return std::nullopt;
    prev = now;
    reached = now >= corner;
  }
  if (!reached) return std::nullopt;
  const cv::Size size(calib.width, calib.height);
  // alpha 0: every pixel of the rectified image comes from inside the raw one.
  const cv::Mat newK = cv::getOptimalNewCameraMatrix(intrinsics(calib.pinhole), coefficients(calib.distortion), size,
                                                     0.0, size);
  PinholeCamera r = calib.pinhole;
  r.fx = newK.at<double>(0, 0);
  r.fy = newK.at<double>(1, 1);
  r.cx = newK.at<double>(0, 2);
  r.cy = newK.at<double>(1, 2);
  auto sane = [](double f, double raw) { return std::isfinite(f) && f > 0.2 * raw && f < 5.0 * raw; };
  if (!sane(r.fx, calib.pinhole.fx) || !sane(r.fy, calib.pinhole.fy) || !std::isfinite(r.cx) || !std::isfinite(r.cy))
    return std::nullopt;
  return r;
}

Undistorter::Undistorter(const CameraCalibration& calib) : calib_(calib), rectified_(calib.pinhole) {
  if (!calib.distortion.any()) return;
  const auto r = rectifiedCamera(calib);
  assert(r && "validate the calibration with rectifiedCamera() first");
  if (!r) return;  // release builds: images pass unchanged
  rectified_ = *r;
  cv::initUndistortRectifyMap(intrinsics(calib.pinhole), coefficients(calib.distortion), cv::noArray(),
                              intrinsics(rectified_), cv::Size(calib.width, calib.height), CV_16SC2, map1_, map2_);
}

std::optional<cv::Mat> Undistorter::process(const cv::Mat& raw) const {
  if (raw.empty()) return std::nullopt;
  assert(raw.type() == CV_8UC1);
  if (calib_.width > 0 && (raw.cols != calib_.width || raw.rows != calib_.height)) return std::nullopt;
  if (identity()) return raw;
  cv::Mat out;
  cv::remap(raw, out, map1_, map2_, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return out;
}

cv::Point2d Undistorter::rectifyPoint(const cv::Point2d& raw) const {
  if (identity()) return raw;
  const std::vector<cv::Point2d> in{raw};
  std::vector<cv::Point2d> out;
  // Iterated to convergence: OpenCV's default 5 iterations leave 0.1 px at
  // the corners of a strongly distorted lens.
  cv::undistortPoints(in, out, intrinsics(calib_.pinhole), coefficients(calib_.distortion), cv::noArray(),
                      intrinsics(rectified_),
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-12));
  return out.front();
}

}  // namespace covor::vo
