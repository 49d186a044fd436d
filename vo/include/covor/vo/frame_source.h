// Frame sources behind one interface: a KITTI odometry folder, TUM RGB-D and
// EuRoC layouts and a video file (a live camera: live_camera.h). Image sequences are read in
// grayscale with imread (VideoCapture through FFMPEG returns BGR).
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "covor/vo/camera.h"
#include "covor/vo/trajectory_io.h"

namespace covor::vo {

struct Frame {
  std::size_t index = 0;
  double t = 0.0;
  cv::Mat gray;       ///< CV_8UC1; empty when the frame could not be read
  cv::Mat right;      ///< the rectified right image of a stereo pair (empty if none)
  std::string error;  ///< why it is empty
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  /// The next frame, or nullopt at the end of the sequence.
  virtual std::optional<Frame> next() = 0;
  virtual const PinholeCamera& camera() const = 0;
  /// Ground truth of the frames, when the dataset has it (empty otherwise).
  virtual const Trajectory& groundTruth() const { return gt_; }

 protected:
  Trajectory gt_;
};

/// KITTI odometry folder: image_0/*.png, calib.txt, optional times.txt and
/// poses.txt; with `stereo`, image_1/*.png too (the baseline comes from P1).
/// times.txt holds a time for each image at least (readTimes: one a line,
/// increasing); without it, frames are 0.1 s apart. Throws
/// std::runtime_error naming the file (and line) that is wrong.
std::unique_ptr<FrameSource> openKitti(const std::string& dir, bool stereo = false);
/// TUM RGB-D: rgb.txt ("t path" lines, times increasing), camera from
/// `camera` (TUM publishes none in the folder).
std::unique_ptr<FrameSource> openTum(const std::string& dir, const PinholeCamera& camera);
/// EuRoC MAV: mav0/cam0/data.csv ("ns,filename" lines, times increasing)
/// and mav0/cam0/data/*.png. A list line that is not of its form throws,
/// naming the file and line.
std::unique_ptr<FrameSource> openEuroc(const std::string& dir, const PinholeCamera& camera);
/// A video file (frames timed by the file), converted to grey and
/// undistorted with `calib`; frames not of the calibrated size come out empty
/// with the reason. A live camera is a LiveCamera (live_camera.h).
std::unique_ptr<FrameSource> openVideo(const std::string& path, const CameraCalibration& calib);

}  // namespace covor::vo
