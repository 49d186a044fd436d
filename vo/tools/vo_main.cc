// covor-vo: monocular VO on a dataset folder, video or camera; writes the
// keyframe trajectory (TUM) and reports ATE against ground truth, frames per
// second and tracking losses.
#include <chrono>
#include <cmath>
#include <map>
#include <optional>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>

#include "covor/config/cli.h"
#include "covor/fusion/metrics.h"
#include "covor/vo/frame_source.h"
#include "covor/vo/live_camera.h"
#include "covor/vo/mono_vo.h"

using namespace covor;

namespace {

std::vector<double> numberList(const std::string& opt, const std::string& v) {
  std::vector<double> out;
  std::size_t i = 0;
  while (i <= v.size()) {
    const std::size_t j = std::min(v.find(',', i), v.size());
    const std::string item = v.substr(i, j - i);
    char* end = nullptr;
    const double x = std::strtod(item.c_str(), &end);
    if (item.empty() || end != item.c_str() + item.size() || !std::isfinite(x)) throw std::runtime_error(opt + ": '" + item + "' is not a number");
    out.push_back(x);
    i = j + 1;
  }
  return out;
}

// A live camera as a frame source for this tool: it ends when the device
// cannot be opened at first, or fails after it ran (a stream that ended).
class CameraFrames final : public vo::FrameSource {
 public:
  CameraFrames(const vo::LiveCameraConfig& c, const vo::CameraCalibration& calib)
      : device_(c.device),
        t0_(std::chrono::steady_clock::now()),
        cam_(c, calib, vo::openCvCaptureDevice(c),
             [this] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }) {}
  std::optional<vo::Frame> next() override {
    for (;;) {
      auto g = cam_.grab();
      if (!g.event.empty()) std::fprintf(stderr, "%s\n", g.event.c_str());
      if (g.frame) return g.frame;
      if (!cam_.stats().connected) {
        if (cam_.stats().opens == 0) throw std::runtime_error("camera " + device_ + ": cannot open");
        return std::nullopt;
      }
    }
  }
  const vo::PinholeCamera& camera() const override { return cam_.camera(); }

 private:
  std::string device_;
  std::chrono::steady_clock::time_point t0_;
  vo::LiveCamera cam_;
};

}  // namespace

int main(int argc, char** argv) {
  std::string kitti, tum, euroc, video, camera_dev, out, gt_path, gt_times, distortion, size;
  bool stereo = false;
  long max_frames = -1;
  vo::PinholeCamera cam;
  const char* usage =
      "usage: covor-vo (--kitti DIR | --tum DIR | --euroc DIR | --video FILE | --camera DEV) --out TRAJ.tum\n"
      "                [--fx F --fy F --cx C --cy C [--distortion k1,k2,p1,p2[,k3]] [--size WxH]]\n"
      "                [--gt POSES [--gt-times TIMES]] [--max-frames N] [--stereo]\n"
      "  DEV: a device index (0), /dev/videoN, a stream URL or a GStreamer pipeline ending in appsink\n"
      "  --gt: ground truth of the frames (KITTI or TUM), for the ATE of a video or camera\n";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "covor-vo: %s needs a value\n%s", a.c_str(), usage);
        std::exit(2);
      }
      return argv[++i];
    };
    // A number in [lo, hi] (whole for a count), or exit 2 naming the option.
    auto number = [&](const std::string& v, double lo, double hi, bool whole = false) {
      const auto x = config::parseNumberIn(v.c_str(), lo, hi, whole);
      if (!x) {
        std::fprintf(stderr, "covor-vo: %s: expected %s in [%g, %g], got '%s'\n", a.c_str(),
                     whole ? "a whole number" : "a number", lo, hi, v.c_str());
        std::exit(2);
      }
      return *x;
    };
    if (a == "--kitti") kitti = next();
    else if (a == "--tum") tum = next();
    else if (a == "--euroc") euroc = next();
    else if (a == "--video") video = next();
    else if (a == "--camera") camera_dev = next();
    else if (a == "--out") out = next();
    else if (a == "--stereo") stereo = true;
    else if (a == "--max-frames") max_frames = static_cast<long>(number(next(), 1, 1e9, true));
    else if (a == "--fx") cam.fx = number(next(), 1e-3, 1e6);
    else if (a == "--fy") cam.fy = number(next(), 1e-3, 1e6);
    else if (a == "--cx") cam.cx = number(next(), -1e5, 1e5);
    else if (a == "--cy") cam.cy = number(next(), -1e5, 1e5);
    else if (a == "--distortion") distortion = next();
    else if (a == "--size") size = next();
    else if (a == "--gt") gt_path = next();
    else if (a == "--gt-times") gt_times = next();
    else if (a == "-h" || a == "--help") { std::cout << usage; return 0; }
    else { std::fprintf(stderr, "covor-vo: unknown option '%s'\n%s", a.c_str(), usage); return 2; }
  }
  if (out.empty()) {
    std::fprintf(stderr, "covor-vo: --out is required\n%s", usage);
    return 2;
  }
  try {
    std::unique_ptr<vo::FrameSource> src;
    const bool need_cam = kitti.empty();
    if (need_cam && !(cam.fx > 0 && cam.fy > 0))
      throw std::runtime_error("--fx/--fy/--cx/--cy are required for this source");
    if (stereo && kitti.empty()) throw std::runtime_error("--stereo needs --kitti (image_0 and image_1)");
    vo::CameraCalibration calib;
    calib.pinhole = cam;
    if (!distortion.empty()) {
      const auto d = numberList("--distortion", distortion);
      if (d.size() != 4 && d.size() != 5) throw std::runtime_error("--distortion: expected k1,k2,p1,p2[,k3]");
      calib.distortion = {d[0], d[1], d[2], d[3], d.size() == 5 ? d[4] : 0.0};
    }
    if (!size.empty()) {
      const auto x = size.find('x');
      const auto w = config::parseNumberIn(size.substr(0, x).c_str(), 1, 8192, true);
      const auto h = x == std::string::npos ? std::nullopt : config::parseNumberIn(size.substr(x + 1).c_str(), 1, 8192, true);
      if (!w || !h) throw std::runtime_error("--size: expected WxH of whole numbers up to 8192, e.g. 1226x370");
      calib.width = static_cast<int>(*w);
      calib.height = static_cast<int>(*h);
    }
    if ((!distortion.empty() || !size.empty()) && (video.empty() && camera_dev.empty()))
      throw std::runtime_error("--distortion and --size are for --video and --camera");
    if (!kitti.empty()) src = vo::openKitti(kitti, stereo);
    else if (!tum.empty()) src = vo::openTum(tum, cam);
    else if (!euroc.empty()) src = vo::openEuroc(euroc, cam);
    else if (!video.empty()) src = vo::openVideo(video, calib);
    else if (!camera_dev.empty()) {
      if (calib.distortion.any() && calib.width <= 0) throw std::runtime_error("--distortion with --camera needs --size");
      if (!vo::rectifiedCamera(calib)) throw std::runtime_error("--distortion: no usable undistorted view");
      vo::LiveCameraConfig lc;
      lc.device = camera_dev;
      lc.width = calib.width;
      lc.height = calib.height;
      src = std::make_unique<CameraFrames>(lc, calib);
    } else throw std::runtime_error("no input given");
    std::printf("camera fx %.2f fy %.2f cx %.2f cy %.2f\n", src->camera().fx, src->camera().fy, src->camera().cx,
                src->camera().cy);
    vo::MonoVoConfig vc;
    vc.stereo = stereo;
    vo::MonoVo vo_(1, src->camera(), vc);
    vo::Trajectory kfs;
    std::vector<std::size_t> kf_frames;
    std::size_t frames = 0, unreadable = 0;
    const auto t0 = std::chrono::steady_clock::now();
    std::map<std::size_t, double> frame_time;
    while (auto f = src->next()) {
      if (max_frames >= 0 && static_cast<long>(frames) >= max_frames) break;
      if (f->gray.empty()) {
        ++unreadable;
        std::fprintf(stderr, "frame %zu: %s\n", f->index, f->error.c_str());
      }
      frame_time[f->index] = f->t;
      const auto r = vo_.process(*f);
      if (r.lost) std::fprintf(stderr, "frame %zu: tracking lost, re-initialising\n", f->index);
      for (const auto& k : r.keyframes) {
        kfs.push_back({k.t, k.S_L_Ck});
        // Keyframe -> frame index by time (for the ground truth).
        std::size_t idx = f->index;
        for (const auto& [i, t] : frame_time)
          if (std::abs(t - k.t) < 1e-9) idx = i;
        kf_frames.push_back(idx);
      }
      ++frames;
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    vo::writeTum(out, kfs);
    std::printf("%zu frames, %zu keyframes, %.1f frames/s, %d tracking losses, %zu unreadable frames; wrote %s\n",
                frames, kfs.size(), static_cast<double>(frames) / secs, vo_.losses(), unreadable, out.c_str());
    const vo::Trajectory gt = gt_path.empty() ? src->groundTruth() : vo::readAny(gt_path, gt_times);
    if (!gt.empty() && kfs.size() >= 3) {
      std::vector<Eigen::Vector3d> e, g;
      for (std::size_t i = 0; i < kfs.size(); ++i) {
        if (kf_frames[i] >= gt.size()) continue;
        e.push_back(kfs[i].S_W_C.translation());
        g.push_back(gt[kf_frames[i]].S_W_C.translation());
      }
      vo::Trajectory gt_used(gt.begin(), gt.begin() + static_cast<std::ptrdiff_t>(std::min(gt.size(), frames)));
      const double len = vo::pathLength(gt_used);
      // Monocular: Sim(3) alignment (the scale is unknown); stereo: SE(3).
      if (auto al = fusion::umeyama(e, g, !stereo)) {
        const double ate = fusion::ateRmse(e, g, *al);
        std::printf("ATE (%s-aligned, %zu keyframes): %.3f m = %.2f%% of the %.1f m path (scale %.3f)\n",
                    stereo ? "SE(3)" : "Sim(3)", e.size(), ate, 100.0 * ate / len, len, al->s);
      }
    }
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "covor-vo: %s\n", ex.what());
    return 1;
  }
  return 0;
}
