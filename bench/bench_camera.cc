// What a real camera costs the VO thread per frame: undistortion (one remap),
// and the whole LiveCamera step (grey conversion, undistortion, stamping) on
// a device that hands out BGR frames from memory. And what another VO's pose
// costs the odometry thread (vo::ExternalOdometry, docs/external_odometry.md).
#include <benchmark/benchmark.h>

#include <cmath>

#include <opencv2/core.hpp>

#include "covor/vo/external_odometry.h"
#include "covor/vo/live_camera.h"
#include "covor/vo/undistorter.h"

using namespace covor;

namespace {

vo::CameraCalibration lens(int w, int h) {
  vo::CameraCalibration c;
  c.pinhole = {0.75 * w, 0.75 * w, 0.5 * w, 0.5 * h, 0};
  c.distortion = {-0.30, 0.10, 4e-4, -3e-4, 0.0};
  c.width = w;
  c.height = h;
  return c;
}

cv::Mat texture(int w, int h, int type) {
  cv::Mat m(h, w, type);
  cv::RNG rng(1);  // fixed seed
  rng.fill(m, cv::RNG::UNIFORM, 0, 255);
  return m;
}

void BM_Undistort(benchmark::State& state) {
  const int w = static_cast<int>(state.range(0)), h = static_cast<int>(state.range(1));
  const vo::Undistorter u(lens(w, h));
  const cv::Mat raw = texture(w, h, CV_8UC1);
  for (auto _ : state) benchmark::DoNotOptimize(u.process(raw));
  state.SetLabel(std::to_string(w) + "x" + std::to_string(h));
}
BENCHMARK(BM_Undistort)->Args({1226, 370})->Args({1280, 720})->Args({1920, 1080})->Unit(benchmark::kMillisecond);

struct MemoryDevice final : vo::CaptureDevice {
  cv::Mat frame;
  bool open() override { return true; }
  bool read(cv::Mat& f) override {
    f = frame;
    return true;
  }
  void release() override {}
};

void BM_LiveCameraGrab(benchmark::State& state) {
  const int w = static_cast<int>(state.range(0)), h = static_cast<int>(state.range(1));
  auto dev = std::make_unique<MemoryDevice>();
  dev->frame = texture(w, h, CV_8UC3);
  double t = 0;
  vo::LiveCamera cam(vo::LiveCameraConfig{}, lens(w, h), std::move(dev), [&] { return t += 0.01; });
  cam.grab();  // opens
  for (auto _ : state) benchmark::DoNotOptimize(cam.grab());
  state.SetLabel(std::to_string(w) + "x" + std::to_string(h) + " BGR in");
}
BENCHMARK(BM_LiveCameraGrab)->Args({1226, 370})->Args({1280, 720})->Unit(benchmark::kMillisecond);

}  // namespace

// One pose of a VIO at 200 Hz (a keyframe every 2.5 m at 5 m/s, i.e. one
// pose in 100 becomes one), through the checks, the frame change and the
// keyframe policy.
void BM_ExternalOdometryPose(benchmark::State& state) {
  vo::ExternalOdometryConfig cfg;
  cfg.S_B_C = vo::opticalInRep103Body();
  cfg.max_stamp_offset_s = 1.0;
  cfg.max_speed = 20.0;
  vo::ExternalOdometry ext(1, cfg);
  vo::PoseReading r;
  r.frame_id = "odom";
  r.child_frame_id = "base_link";
  std::size_t i = 0;
  for (auto _ : state) {
    const double t = 0.005 * static_cast<double>(i++);
    r.t = r.t_received = t;
    const double yaw = 0.02 * t;
    r.p_O_B = Eigen::Vector3d(5.0 * t, 0.1 * std::sin(t), 0.0);
    r.q_O_B_xyzw = Eigen::Vector4d(0, 0, std::sin(yaw / 2), std::cos(yaw / 2));
    benchmark::DoNotOptimize(ext.process(r));
  }
  state.counters["keyframes"] = static_cast<double>(ext.stats().keyframes);
}
BENCHMARK(BM_ExternalOdometryPose)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
