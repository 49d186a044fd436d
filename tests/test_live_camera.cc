// covor-agent on a live camera: a stream of JPEG frames through a FIFO, read
// by OpenCV's FFMPEG back-end as a live source (it blocks for each frame),
// paced at 5 Hz. The test sets OPENCV_FFMPEG_CAPTURE_OPTIONS (unless it is
// set already) so that FFMPEG does not buffer seconds of the stream while
// probing it, as a user of a network or pipe stream would (docs/camera.md).
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cerrno>
#include <algorithm>
#include <cstdlib>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/logger.h>
#include <spdlog/sinks/basic_file_sink.h>

#include "covor/agent/agent_config.h"
#include "covor/agent/agent_node.h"
#include "covor/fusion/metrics.h"
#include "covor/vo/trajectory_io.h"
#include "camera_test_util.h"

using namespace covor;
namespace fs = std::filesystem;

namespace {

double unixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Opens the FIFO for writing once the reader is there (O_NONBLOCK fails with
// ENXIO until then), so that a reader that never comes cannot hang the test.
int openWriter(const std::string& fifo, double timeout_s) {
  const double until = unixNow() + timeout_s;
  while (unixNow() < until) {
    const int fd = ::open(fifo.c_str(), O_WRONLY | O_NONBLOCK);
    if (fd >= 0) {
      ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
      return fd;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return -1;
}

bool writeAll(int fd, const std::vector<std::uint8_t>& b) {
  std::size_t done = 0;
  while (done < b.size()) {
    const ssize_t n = ::write(fd, b.data() + done, b.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += static_cast<std::size_t>(n);
  }
  return true;
}

}  // namespace

TEST(AgentNode, RunsTheBuiltInVoOnALiveDistortedCamera) {
  ::setenv("OPENCV_FFMPEG_CAPTURE_OPTIONS", "probesize;32|analyzeduration;0|fflags;nobuffer", 0);
  const auto kitti = vo::readKittiCalib(test::kitti06Dir() + "/calib.txt");
  const auto lens = test::distortedKittiCamera();  // barrel distortion, a narrower view
  const test::DistortedView view(kitti, lens, cv::Size(lens.width, lens.height));
  std::vector<std::vector<std::uint8_t>> jpegs;
  for (int i = 0; i <= 50; ++i) {
    std::vector<std::uint8_t> buf;
    cv::imencode(".jpg", view(test::kitti06Frame(i)), buf, {cv::IMWRITE_JPEG_QUALITY, 95});
    jpegs.push_back(std::move(buf));
  }

  const auto dir = fs::temp_directory_path() / "covor_live_camera";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string fifo = (dir / "camera.mjpeg").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const double epoch = unixNow();
  const double period = 0.2;  // 5 frames/s
  // The MJPEG parser hands out a frame when the next one starts: one period late.
  const double latency = period;
  char text[2048];
  std::snprintf(text, sizeof text,
                R"({"agent_id": 1, "domain_id": 114, "output_dir": "%s", "rate": 1.0, "output_period_s": 0.5,
  "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "monocular": true}]},
  "odometry": {"source": "camera", "camera": {"device": "%s", "latency_s": %.3f},
               "calibration": {"fx": %.9g, "fy": %.9g, "cx": %.9g, "cy": %.9g, "width": %d, "height": %d,
                               "distortion": [%.9g, %.9g, %.9g, %.9g, %.9g]}},
  "ranging": {"source": "none"}})",
                (dir / "agent_1").string().c_str(), fifo.c_str(), latency, lens.pinhole.fx, lens.pinhole.fy,
                lens.pinhole.cx, lens.pinhole.cy, lens.width, lens.height, lens.distortion.k1, lens.distortion.k2,
                lens.distortion.p1, lens.distortion.p2, lens.distortion.k3);
  const std::string cfg_path = (dir / "agent.json").string();
  std::ofstream(cfg_path) << text;
  auto cfg = agent::parseAgentConfig(cfg_path);
  cfg.epoch_unix = epoch;
  auto log = std::make_shared<spdlog::logger>(
      "a1", std::make_shared<spdlog::sinks::basic_file_sink_mt>((dir / "agent.log").string(), true));
  log->flush_on(spdlog::level::info);
  agent::AgentNode node(cfg, log);
  node.start();

  // The camera: frame i written at mission time w[i]. Halfway it goes away
  // for a second (the stream ends; as a camera unplugged and plugged in
  // again) and the agent re-opens it.
  std::vector<double> w;
  int fd = -1;
  double at = unixNow() + 0.5;
  for (std::size_t i = 0; i < jpegs.size(); ++i) {
    if (i == 0 || i == 25) {
      if (fd >= 0) {
        ::close(fd);
        std::this_thread::sleep_for(std::chrono::seconds(1));
      }
      fd = openWriter(fifo, 20.0);
      ASSERT_GE(fd, 0) << "the agent never (re-)opened the camera";
      at = std::max(at, unixNow() + 0.3);
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(std::max(0.0, at - unixNow())));
    w.push_back(unixNow() - epoch);
    ASSERT_TRUE(writeAll(fd, jpegs[i]));
    at += period;
  }
  std::this_thread::sleep_for(std::chrono::duration<double>(3 * period));
  node.requestStop();
  ::close(fd);  // the reader sees the end of the stream
  node.wait();

  std::ifstream in(dir / "agent_1" / "status.json");
  const auto st = nlohmann::json::parse(in);
  const auto& cam = st.at("camera");
  std::printf("camera status: %s\n", cam.dump().c_str());
  EXPECT_EQ(cam.at("opens").get<int>(), 2);
  EXPECT_EQ(cam.at("read_failures").get<int>(), 1);
  // The last frame of each stream waits for a successor, and a re-opened
  // stream may lose its first to probing.
  EXPECT_GE(cam.at("frames").get<int>(), 46);
  // Frame 24 never came (the first stream's last), so the VO may lose track
  // across the gap; it re-initialises anchored at its last keyframe.
  EXPECT_LE(cam.at("tracking_losses").get<int>(), 1);
  EXPECT_EQ(cam.at("rejected_size").get<int>(), 0);

  // The published keyframes: on the mission clock, and the clip's motion.
  const auto kfs = vo::readTum((dir / "agent_1" / "agent_1.tum").string());
  ASSERT_GE(kfs.size(), 12u);
  const vo::Trajectory gt = vo::readKitti(test::kitti06Dir() + "/poses.txt");
  std::vector<Eigen::Vector3d> e, g;
  double worst_dt = 0;
  std::vector<double> dts;
  for (std::size_t k = 0; k < kfs.size(); ++k) {
    if (k > 0) {
      EXPECT_GT(kfs[k].t, kfs[k - 1].t);
    }
    std::size_t best = 0;
    for (std::size_t i = 1; i < w.size(); ++i)
      if (std::abs(w[i] - kfs[k].t) < std::abs(w[best] - kfs[k].t)) best = i;
    worst_dt = std::max(worst_dt, std::abs(w[best] - kfs[k].t));
    dts.push_back(std::abs(w[best] - kfs[k].t));
    e.push_back(kfs[k].S_W_C.translation());
    g.push_back(gt[best].S_W_C.translation());
  }
  const auto al = fusion::umeyama(e, g, true);
  ASSERT_TRUE(al);
  const double ate = fusion::ateRmse(e, g, *al);
  std::nth_element(dts.begin(), dts.begin() + static_cast<std::ptrdiff_t>(dts.size() / 2), dts.end());
  const double median_dt = dts[dts.size() / 2];
  std::printf("live camera: %zu keyframes, stamps within %.3f s (median %.3f s) of the frames' writes, "
              "ATE %.3f m (Sim(3)-aligned)\n",
              kfs.size(), worst_dt, median_dt, ate);
  // Each keyframe stamped as its own frame. A stamp is taken at the read, so
  // a camera thread starved of CPU (a sanitizer build beside a loaded suite)
  // stamps a frame late by that delay: the median, not every stamp, is bound.
  EXPECT_LT(median_dt, period / 4);
  EXPECT_LT(worst_dt, 2 * period);
  EXPECT_LT(ate, 0.6);              // 1 % of the 60 m drive, across the re-initialisation
}

TEST(AgentNode, AMissingCameraIsRetriedAndStopsCleanly) {
  const auto dir = fs::temp_directory_path() / "covor_missing_camera";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string text = R"({"agent_id": 1, "domain_id": 115, "output_dir": ")" + (dir / "agent_1").string() +
                           R"(", "output_period_s": 0.2,
  "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}}]},
  "odometry": {"source": "camera", "camera": {"device": "/nonexistent/video7"},
               "calibration": {"fx": 500, "fy": 500, "cx": 320, "cy": 240, "width": 640, "height": 480}},
  "ranging": {"source": "none"}})";
  std::ofstream(dir / "agent.json") << text;
  const auto cfg = agent::parseAgentConfig((dir / "agent.json").string());
  auto log = std::make_shared<spdlog::logger>(
      "a1", std::make_shared<spdlog::sinks::basic_file_sink_mt>((dir / "agent.log").string(), true));
  log->flush_on(spdlog::level::info);
  agent::AgentNode node(cfg, log);
  node.start();
  std::this_thread::sleep_for(std::chrono::milliseconds(1800));
  node.requestStop();
  node.wait();
  std::ifstream in(dir / "agent_1" / "status.json");
  const auto cam = nlohmann::json::parse(in).at("camera");
  std::printf("camera status: %s\n", cam.dump().c_str());
  EXPECT_FALSE(cam.at("connected").get<bool>());
  EXPECT_EQ(cam.at("opens").get<int>(), 0);
  // Attempts at 0, 0.5 and 1.5 s (the back-off doubles).
  EXPECT_GE(cam.at("open_failures").get<int>(), 2);
  EXPECT_LE(cam.at("open_failures").get<int>(), 4);
  std::ifstream lf(dir / "agent.log");
  const std::string logtext((std::istreambuf_iterator<char>(lf)), std::istreambuf_iterator<char>());
  EXPECT_NE(logtext.find("camera /nonexistent/video7: cannot open (no such device or file); retrying"), std::string::npos) << logtext;
  // Restarted with the camera under another name (USB cameras re-enumerate
  // across boots): the same mission, so its journal is continued, not refused.
  auto cfg2 = cfg;
  cfg2.camera.device = "/nonexistent/video9";
  agent::AgentNode again(cfg2, log);
  EXPECT_NO_THROW(again.start());
  again.requestStop();
  again.wait();
}
