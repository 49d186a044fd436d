#include "covor/vo/live_camera.h"

#include <algorithm>
#include <chrono>

#include <unistd.h>

#include <opencv2/videoio.hpp>

namespace covor::vo {
namespace {

class OpenCvCaptureDevice final : public CaptureDevice {
 public:
  explicit OpenCvCaptureDevice(LiveCameraConfig c) : c_(std::move(c)) {}
  bool open() override {
    error_.clear();
    if (!c_.device.empty() && c_.device[0] == '/' && c_.device.find(' ') == std::string::npos) {
      if (::access(c_.device.c_str(), F_OK) != 0) {
        error_ = "no such device or file";
        return false;
      }
      if (::access(c_.device.c_str(), R_OK) != 0) {
        error_ = "permission denied (is the user in the video group?)";
        return false;
      }
    }
    const bool index = !c_.device.empty() && c_.device.find_first_not_of("0123456789") == std::string::npos;
    try {
      // Plain open, then the requests: open() parameters a backend does not
      // know make CAP_ANY skip it, which would lose GStreamer pipelines.
      const bool ok = index ? cap_.open(std::stoi(c_.device)) : cap_.open(c_.device);
      if (!ok || !cap_.isOpened()) {
        error_ = "no video back-end opens it (OPENCV_LOG_LEVEL=INFO shows why)";
        return false;
      }
      if (c_.width > 0) cap_.set(cv::CAP_PROP_FRAME_WIDTH, c_.width);
      if (c_.height > 0) cap_.set(cv::CAP_PROP_FRAME_HEIGHT, c_.height);
      if (c_.fps > 0) cap_.set(cv::CAP_PROP_FPS, c_.fps);
      return true;
    } catch (const std::exception& e) {  // cv::Exception from a backend, std::out_of_range from stoi
      error_ = e.what();
      return false;
    }
  }
  std::string openError() const override { return error_; }
  bool read(cv::Mat& frame) override {
    try {
      return cap_.read(frame);
    } catch (const std::exception&) {
      return false;
    }
  }
  void release() override { cap_.release(); }

 private:
  LiveCameraConfig c_;
  cv::VideoCapture cap_;
  std::string error_;
};

double steadyNow() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string sizeText(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

}  // namespace

std::unique_ptr<CaptureDevice> openCvCaptureDevice(const LiveCameraConfig& config) {
  return std::make_unique<OpenCvCaptureDevice>(config);
}

LiveCamera::LiveCamera(LiveCameraConfig config, const CameraCalibration& calib, std::unique_ptr<CaptureDevice> device,
                       Clock stamp, Clock steady)
    : config_(std::move(config)),
      calib_(calib),
      undistort_(calib),
      device_(std::move(device)),
      stamp_(std::move(stamp)),
      steady_(steady ? std::move(steady) : Clock(steadyNow)),
      backoff_(config_.reopen_initial_s) {}

double LiveCamera::untilRetry() const {
  return stats_.connected ? 0.0 : std::max(0.0, next_open_ - steady_());
}

LiveCamera::Grab LiveCamera::grab() {
  Grab g;
  const std::string name = "camera " + config_.device;
  if (!stats_.connected) {
    const double now = steady_();
    if (now < next_open_) return g;
    if (!device_->open()) {
      ++stats_.open_failures;
      device_->release();
      next_open_ = now + backoff_;
      const std::string why = device_->openError();
      g.event = name + ": cannot open" + (why.empty() ? "" : " (" + why + ")") + "; retrying in " +
                std::to_string(static_cast<int>(backoff_ * 1000)) + " ms";
      backoff_ = std::min(2.0 * backoff_, config_.reopen_max_s);
      return g;
    }
    stats_.connected = true;
    backoff_ = config_.reopen_initial_s;
    g.event = name + (stats_.opens++ == 0 ? ": opened" : ": re-opened");
    return g;
  }
  cv::Mat raw;
  if (!device_->read(raw) || raw.empty()) {
    ++stats_.read_failures;
    device_->release();
    stats_.connected = false;
    next_open_ = steady_() + config_.reopen_initial_s;
    g.event = name + ": no frame (unplugged or ended); re-opening";
    return g;
  }
  const double t = stamp_() - config_.latency_s;
  const auto gray = toGray8(raw);
  if (!gray) {
    ++stats_.rejected_format;
    if (!told_format_) g.event = name + ": frames of an unsupported pixel format are rejected";
    told_format_ = true;
    return g;
  }
  auto rect = undistort_.process(*gray);
  if (!rect) {
    ++stats_.rejected_size;
    if (!told_size_)
      g.event = name + ": delivers " + sizeText(gray->cols, gray->rows) + " frames, calibrated for " +
                sizeText(calib_.width, calib_.height) + "; they are rejected";
    told_size_ = true;
    return g;
  }
  if (last_t_ && !(t > *last_t_)) {
    ++stats_.rejected_time;
    return g;
  }
  last_t_ = t;
  Frame f;
  f.index = index_++;
  f.t = t;
  f.gray = std::move(*rect);
  ++stats_.frames;
  g.frame = std::move(f);
  return g;
}

}  // namespace covor::vo
