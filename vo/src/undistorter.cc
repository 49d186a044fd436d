#include "covor/vo/undistorter.h"

#include <cassert>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace covor::vo {
namespace {

cv::Matx33d intrinsics(const PinholeCamera& c) { return {c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1}; }

cv::Vec<double, 5> coefficients(const Distortion& d) { return {d.k1, d.k2, d.p1, d.p2, d.k3}; }

}  // namespace

Undistorter::Undistorter(const CameraCalibration& calib) : calib_(calib), rectified_(calib.pinhole) {
  if (!calib.distortion.any()) return;
  assert(calib.width > 0 && calib.height > 0 && "a distorted camera needs its calibrated image size");
  const cv::Size size(calib.width, calib.height);
  const cv::Matx33d K = intrinsics(calib.pinhole);
  const auto D = coefficients(calib.distortion);
  // alpha 0: every pixel of the rectified image comes from inside the raw one.
  const cv::Mat newK = cv::getOptimalNewCameraMatrix(K, D, size, 0.0, size);
  rectified_.fx = newK.at<double>(0, 0);
  rectified_.fy = newK.at<double>(1, 1);
  rectified_.cx = newK.at<double>(0, 2);
  rectified_.cy = newK.at<double>(1, 2);
  cv::initUndistortRectifyMap(K, D, cv::noArray(), newK, size, CV_16SC2, map1_, map2_);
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
