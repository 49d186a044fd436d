// A live camera: frames stamped on the caller's clock when they are read,
// converted to grey and undistorted, with re-opening after the device goes
// away. No threads: a runner calls grab() in its own loop (the agent's
// camera thread), so a stalled device blocks only that thread.
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "covor/vo/camera.h"
#include "covor/vo/frame_source.h"
#include "covor/vo/undistorter.h"

namespace covor::vo {

/// The device behind a LiveCamera (tests give a scripted one).
class CaptureDevice {
 public:
  virtual ~CaptureDevice() = default;
  virtual bool open() = 0;
  /// Blocks for the next frame; false when the device failed or ended.
  virtual bool read(cv::Mat& frame) = 0;
  virtual void release() = 0;
  /// Why the last open() failed, when the device can tell.
  virtual std::string openError() const { return {}; }
};

/// cv::VideoCapture on `config.device`, asking for its size and rate.
std::unique_ptr<CaptureDevice> openCvCaptureDevice(const LiveCameraConfig& config);

struct LiveCameraStats {
  std::size_t frames = 0;         ///< delivered
  std::size_t opens = 0;          ///< successful opens (re-opens included)
  std::size_t open_failures = 0;  ///< attempts that failed
  std::size_t read_failures = 0;  ///< reads that failed (each closes the device)
  std::size_t rejected_size = 0;  ///< frames not of the calibrated size
  std::size_t rejected_format = 0;  ///< neither 8-bit grey, BGR nor BGRA
  std::size_t rejected_time = 0;  ///< stamp not after the previous one (a clock step)
  bool connected = false;
};

class LiveCamera {
 public:
  using Clock = std::function<double()>;  ///< seconds
  struct Grab {
    std::optional<Frame> frame;  ///< a frame, rectified and stamped
    std::string event;           ///< a state change worth logging (opened, lost, rejecting), else empty
  };

  /// `stamp` gives the frames' times (the mission clock); `steady` paces the
  /// re-opening (default: std::chrono::steady_clock).
  LiveCamera(LiveCameraConfig config, const CameraCalibration& calib, std::unique_ptr<CaptureDevice> device,
             Clock stamp, Clock steady = {});

  /// One step: opens the device when it is closed and its back-off has run
  /// out, else reads one frame. Never throws.
  Grab grab();
  /// Seconds until the next open attempt (0 when connected).
  double untilRetry() const;
  const PinholeCamera& camera() const { return undistort_.camera(); }
  const LiveCameraStats& stats() const { return stats_; }

 private:
  LiveCameraConfig config_;
  CameraCalibration calib_;
  Undistorter undistort_;
  std::unique_ptr<CaptureDevice> device_;
  Clock stamp_, steady_;
  LiveCameraStats stats_;
  double next_open_ = 0.0, backoff_ = 0.0;
  std::optional<double> last_t_;
  std::size_t index_ = 0;
  bool told_size_ = false, told_format_ = false;
};

}  // namespace covor::vo
