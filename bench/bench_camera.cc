// What a real camera costs the VO thread per frame: undistortion (one remap),
// and the whole LiveCamera step (grey conversion, undistortion, stamping) on
// a device that hands out BGR frames from memory.
#include <benchmark/benchmark.h>

#include <opencv2/core.hpp>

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

BENCHMARK_MAIN();
