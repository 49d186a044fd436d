#include "covor/vo/frame_source.h"

#include <filesystem>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "covor/vo/kitti_folder.h"
#include "covor/vo/undistorter.h"
#include "text_rows.h"

namespace covor::vo {
namespace fs = std::filesystem;

namespace {

class ImageListSource final : public FrameSource {
 public:
  ImageListSource(std::vector<std::string> files, std::vector<double> times, PinholeCamera cam,
                  std::vector<std::string> right = {})
      : files_(std::move(files)), right_(std::move(right)), times_(std::move(times)), cam_(cam) {}
  std::optional<Frame> next() override {
    if (i_ >= files_.size()) return std::nullopt;
    Frame fr;
    fr.index = i_;
    fr.t = i_ < times_.size() ? times_[i_] : 0.1 * static_cast<double>(i_);
    fr.gray = cv::imread(files_[i_], cv::IMREAD_GRAYSCALE);
    if (fr.gray.empty()) fr.error = files_[i_] + ": missing or unreadable image";
    if (i_ < right_.size()) {
      fr.right = cv::imread(right_[i_], cv::IMREAD_GRAYSCALE);
      if (fr.right.empty() && fr.error.empty()) fr.error = right_[i_] + ": missing or unreadable right image";
    }
    ++i_;
    return fr;
  }
  const PinholeCamera& camera() const override { return cam_; }
  void setGroundTruth(Trajectory t) { gt_ = std::move(t); }

 private:
  std::vector<std::string> files_, right_;
  std::vector<double> times_;
  PinholeCamera cam_;
  std::size_t i_ = 0;
};

class VideoSource final : public FrameSource {
 public:
  VideoSource(const std::string& path, CameraCalibration calib) {
    if (text::fileType(path) != fs::file_type::regular) throw std::runtime_error(path + ": no such video file");
    if (!cap_.open(path)) throw std::runtime_error(path + ": cannot open video (no backend decodes it)");
    if (calib.width <= 0) {  // the file's own size
      calib.width = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_WIDTH));
      calib.height = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_HEIGHT));
      if (calib.distortion.any() && !(calib.width > 0 && calib.height > 0))
        throw std::runtime_error(path + ": the video does not tell its frame size; give the calibrated size");
    }
    if (!rectifiedCamera(calib))
      throw std::runtime_error(path + ": the calibration's distortion gives no usable undistorted view");
    undistort_.emplace(calib);
  }
  std::optional<Frame> next() override {
    cv::Mat raw;
    if (!cap_.read(raw) || raw.empty()) return std::nullopt;
    Frame fr;
    fr.index = i_++;
    fr.t = cap_.get(cv::CAP_PROP_POS_MSEC) * 1e-3;
    const auto gray = toGray8(raw);
    if (!gray) {
      fr.error = "frame " + std::to_string(fr.index) + ": not an 8-bit grey, BGR or BGRA image";
    } else if (auto rect = undistort_->process(*gray)) {
      fr.gray = std::move(*rect);
    } else {
      fr.error = "frame " + std::to_string(fr.index) + ": " + std::to_string(gray->cols) + "x" +
                 std::to_string(gray->rows) + ", not the calibrated size";
    }
    return fr;
  }
  const PinholeCamera& camera() const override { return undistort_->camera(); }

 private:
  cv::VideoCapture cap_;
  std::optional<Undistorter> undistort_;
  std::size_t i_ = 0;
};

}  // namespace

std::unique_ptr<FrameSource> openKitti(const std::string& dir, bool stereo) {
  KittiFolder k = readKittiFolder(dir, stereo);
  auto src = std::make_unique<ImageListSource>(std::move(k.left), std::move(k.times), k.camera, std::move(k.right));
  if (!k.poses_path.empty()) src->setGroundTruth(readKitti(k.poses_path, k.times_path));
  return src;
}

std::unique_ptr<FrameSource> openTum(const std::string& dir, const PinholeCamera& camera) {
  const std::string list = (fs::path(dir) / "rgb.txt").string();
  if (text::fileType(list) != fs::file_type::regular) throw std::runtime_error(dir + ": no rgb.txt");
  std::vector<std::string> files;
  std::vector<double> times;
  text::forEachLine(list, [&](std::size_t n, const std::string& line) {
    std::istringstream is(line);
    std::string stamp, p, more;
    if (!(is >> stamp >> p) || (is >> more)) throw text::fileError(list, n, "expected 'timestamp filename'");
    text::appendIncreasing(times, text::parseNumber(list, n, stamp, "a time"), list, n);
    files.push_back((fs::path(dir) / p).string());
    return true;
  });
  if (files.empty()) throw std::runtime_error(list + ": no images listed");
  auto src = std::make_unique<ImageListSource>(files, times, camera);
  const fs::path gt = fs::path(dir) / "groundtruth.txt";
  if (text::fileType(gt.string()) != fs::file_type::not_found) src->setGroundTruth(readTum(gt.string()));
  return src;
}

std::unique_ptr<FrameSource> openEuroc(const std::string& dir, const PinholeCamera& camera) {
  const fs::path cam0 = fs::path(dir) / "mav0" / "cam0";
  const std::string list = (cam0 / "data.csv").string();
  if (text::fileType(list) != fs::file_type::regular) throw std::runtime_error(dir + ": no mav0/cam0/data.csv");
  std::vector<std::string> files;
  std::vector<double> times;
  text::forEachLine(list, [&](std::size_t n, const std::string& line) {
    // "timestamp [ns],filename": the stamp a whole number of nanoseconds.
    const auto comma = line.find(',');
    if (comma == std::string::npos) throw text::fileError(list, n, "expected 'timestamp [ns],filename'");
    std::string stamp = line.substr(0, comma), name = line.substr(comma + 1);
    while (!stamp.empty() && stamp.back() == ' ') stamp.pop_back();
    while (!name.empty() && (name.front() == ' ')) name.erase(0, 1);
    while (!name.empty() && (name.back() == ' ')) name.pop_back();
    if (stamp.empty() || stamp.size() > 19 || stamp.find_first_not_of("0123456789") != std::string::npos)
      throw text::fileError(list, n, "not a time in nanoseconds: '" + stamp + "'");
    if (name.empty()) throw text::fileError(list, n, "no file name");
    text::appendIncreasing(times, 1e-9 * static_cast<double>(std::stoull(stamp)), list, n);
    files.push_back((cam0 / "data" / name).string());
    return true;
  });
  if (files.empty()) throw std::runtime_error(list + ": no images listed");
  return std::make_unique<ImageListSource>(files, times, camera);
}

std::unique_ptr<FrameSource> openVideo(const std::string& path, const CameraCalibration& calib) {
  return std::make_unique<VideoSource>(path, calib);
}

}  // namespace covor::vo
