// Real cameras: undistortion, the live camera's stamping and re-opening, the
// VO on a distorted video, and covor-agent on a live camera stream.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <map>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <spdlog/logger.h>

#include "covor/agent/agent_config.h"
#include "covor/agent/agent_node.h"
#include "covor/agent/bounded_queue.h"
#include "covor/fusion/metrics.h"
#include "covor/vo/frame_source.h"
#include "covor/vo/live_camera.h"
#include "covor/vo/mono_vo.h"
#include "covor/vo/undistorter.h"
#include "camera_test_util.h"

using namespace covor;
namespace fs = std::filesystem;

namespace {

using test::distortedKittiCamera;
using test::kitti06Dir;
using test::kitti06Frame;

// The scene of `img` (pinhole `src`) as the pinhole camera `dst` sees it.
cv::Mat pinholeView(const cv::Mat& img, const vo::PinholeCamera& src, const vo::PinholeCamera& dst, cv::Size size) {
  cv::Mat mx(size, CV_32F), my(size, CV_32F);
  for (int v = 0; v < size.height; ++v)
    for (int u = 0; u < size.width; ++u) {
      mx.at<float>(v, u) = static_cast<float>(src.fx * (u - dst.cx) / dst.fx + src.cx);
      my.at<float>(v, u) = static_cast<float>(src.fy * (v - dst.cy) / dst.fy + src.cy);
    }
  cv::Mat out;
  cv::remap(img, out, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return out;
}

// Sim(3)-aligned ATE of keyframes against the clip's ground truth, keyframes
// mapped to frames by `frame_of`.
double alignedAte(const vo::Trajectory& kfs, const std::vector<std::size_t>& frame_of, double* scale = nullptr) {
  const vo::Trajectory gt = vo::readKitti(kitti06Dir() + "/poses.txt");
  std::vector<Eigen::Vector3d> e, g;
  for (std::size_t i = 0; i < kfs.size(); ++i) {
    if (frame_of[i] >= gt.size()) continue;
    e.push_back(kfs[i].S_W_C.translation());
    g.push_back(gt[frame_of[i]].S_W_C.translation());
  }
  const auto al = fusion::umeyama(e, g, true);
  if (!al) return 1e9;
  if (scale) *scale = al->s;
  return fusion::ateRmse(e, g, *al);
}

}  // namespace

TEST(Undistorter, RawPixelsLandOnThePinholeProjection) {
  const auto calib = distortedKittiCamera();
  const vo::Undistorter u(calib);
  ASSERT_FALSE(u.identity());
  const auto& r = u.camera();
  std::printf("rectified camera: fx %.1f fy %.1f cx %.1f cy %.1f\n", r.fx, r.fy, r.cx, r.cy);
  // Points in front of the camera, projected through the lens model.
  std::vector<cv::Point3d> P;
  for (double x = -0.8; x <= 0.8; x += 0.2)
    for (double y = -0.2; y <= 0.2; y += 0.1) P.emplace_back(x * 10, y * 10, 10);
  std::vector<cv::Point2d> raw;
  cv::projectPoints(P, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), test::intrinsics(calib.pinhole),
                    test::coefficients(calib.distortion), raw);
  double worst = 0, moved = 0;
  for (std::size_t i = 0; i < P.size(); ++i) {
    const cv::Point2d want(r.fx * P[i].x / P[i].z + r.cx, r.fy * P[i].y / P[i].z + r.cy);
    const cv::Point2d got = u.rectifyPoint(raw[i]);
    worst = std::max(worst, cv::norm(got - want));
    moved = std::max(moved, cv::norm(raw[i] - cv::Point2d(calib.pinhole.fx * P[i].x / P[i].z + calib.pinhole.cx,
                                                          calib.pinhole.fy * P[i].y / P[i].z + calib.pinhole.cy)));
  }
  std::printf("worst reprojection %.4f px (the lens moves points by up to %.1f px)\n", worst, moved);
  EXPECT_GT(moved, 20.0);  // the test's lens is far from a pinhole
  EXPECT_LT(worst, 0.01);
}

TEST(Undistorter, RectifiesADistortedViewOfARealImage) {
  const auto kitti = vo::readKittiCalib(kitti06Dir() + "/calib.txt");
  const cv::Mat img = kitti06Frame(0);
  ASSERT_FALSE(img.empty());
  const auto calib = distortedKittiCamera();
  const test::DistortedView view(kitti, calib, img.size());
  ASSERT_TRUE(view.inside()) << "the test lens must see only the KITTI image";
  const cv::Mat raw = view(img);
  const vo::Undistorter u(calib);
  const auto rect = u.process(raw);
  ASSERT_TRUE(rect);
  ASSERT_EQ(rect->size(), raw.size());
  const cv::Mat want = pinholeView(img, kitti, u.camera(), raw.size());
  // Inner region (the outermost pixels mix in the border of the resampling).
  const cv::Rect inner(8, 8, raw.cols - 16, raw.rows - 16);
  cv::Mat diff;
  cv::absdiff((*rect)(inner), want(inner), diff);
  const double mad = cv::mean(diff)[0];
  cv::absdiff(raw(inner), want(inner), diff);
  const double mad_raw = cv::mean(diff)[0];
  std::printf("mean |rectified - pinhole view| %.2f grey levels (raw image: %.2f)\n", mad, mad_raw);
  EXPECT_LT(mad, 2.0);
  EXPECT_GT(mad_raw, 10.0);
}

TEST(Undistorter, PassesAnUndistortedCameraAndRefusesAnotherSize) {
  vo::CameraCalibration c;
  c.pinhole = {500, 500, 320, 240, 0};
  c.width = 640;
  c.height = 480;
  const vo::Undistorter u(c);
  EXPECT_TRUE(u.identity());
  EXPECT_DOUBLE_EQ(u.camera().fx, 500);
  const cv::Mat img(480, 640, CV_8UC1, cv::Scalar(7));
  ASSERT_TRUE(u.process(img));
  EXPECT_EQ(cv::countNonZero(*u.process(img) != img), 0);
  EXPECT_FALSE(u.process(cv::Mat(240, 320, CV_8UC1, cv::Scalar(0))));
  EXPECT_FALSE(u.process(cv::Mat()));
}

TEST(Undistorter, ALensModelThatFoldsOverIsRefused) {
  auto c = distortedKittiCamera();
  ASSERT_TRUE(vo::rectifiedCamera(c));
  c.distortion.k1 = -3.0;  // r_d turns back at r = 0.33, before the image corner (0.68)
  EXPECT_FALSE(vo::rectifiedCamera(c));
  c.distortion.k1 = -0.30;
  c.width = 0;  // distortion without the image size
  EXPECT_FALSE(vo::rectifiedCamera(c));
  c.distortion = {};
  const auto raw = vo::rectifiedCamera(c);  // no distortion: the raw camera
  ASSERT_TRUE(raw);
  EXPECT_EQ(raw->fx, c.pinhole.fx);
}

namespace {

// A scripted device: each step of the script is an open result or a frame.
struct ScriptedDevice final : vo::CaptureDevice {
  struct Step {
    bool ok = true;
    cv::Mat frame;  ///< for reads
  };
  std::deque<bool> opens;
  std::deque<Step> reads;
  int open_calls = 0, releases = 0;
  bool open() override {
    ++open_calls;
    if (opens.empty()) return true;
    const bool r = opens.front();
    opens.pop_front();
    return r;
  }
  bool read(cv::Mat& f) override {
    if (reads.empty()) return false;
    auto s = reads.front();
    reads.pop_front();
    f = s.frame;
    return s.ok;
  }
  void release() override { ++releases; }
};

}  // namespace

TEST(LiveCamera, ReopensWithBackOffAndStampsOnTheGivenClock) {
  auto dev = std::make_unique<ScriptedDevice>();
  auto* d = dev.get();
  d->opens = {false, false, true, true};
  const cv::Mat bgr(4, 6, CV_8UC3, cv::Scalar(10, 20, 30));
  d->reads.push_back({true, bgr});
  d->reads.push_back({true, bgr});                              // same stamp as before: rejected
  d->reads.push_back({true, cv::Mat(3, 6, CV_8UC3)});           // another size
  d->reads.push_back({true, cv::Mat(4, 6, CV_16UC1)});          // unsupported format
  d->reads.push_back({false, {}});                              // unplugged
  d->reads.push_back({true, cv::Mat(4, 6, CV_8UC1, cv::Scalar(99))});
  double mission = 100.0, steady = 0.0;
  vo::LiveCameraConfig cfg;
  cfg.device = "scripted";
  cfg.latency_s = 0.02;
  vo::CameraCalibration cal;
  cal.pinhole = {5, 5, 3, 2, 0};
  cal.width = 6;
  cal.height = 4;
  vo::LiveCamera cam(cfg, cal, std::move(dev), [&] { return mission; }, [&] { return steady; });

  auto g = cam.grab();  // open fails: retry in 0.5 s
  EXPECT_FALSE(g.frame);
  EXPECT_NE(g.event.find("cannot open"), std::string::npos) << g.event;
  EXPECT_NEAR(cam.untilRetry(), 0.5, 1e-12);
  steady = 0.3;
  g = cam.grab();  // still backing off: no attempt
  EXPECT_EQ(d->open_calls, 1);
  steady = 0.5;
  g = cam.grab();  // fails again: the back-off doubles
  EXPECT_NEAR(cam.untilRetry(), 1.0, 1e-12);
  steady = 1.5;
  g = cam.grab();
  EXPECT_TRUE(cam.stats().connected);
  EXPECT_NE(g.event.find("opened"), std::string::npos);
  EXPECT_EQ(cam.stats().open_failures, 2u);

  g = cam.grab();  // a colour frame, stamped on the mission clock minus the latency
  ASSERT_TRUE(g.frame);
  EXPECT_DOUBLE_EQ(g.frame->t, 100.0 - 0.02);
  EXPECT_EQ(g.frame->gray.type(), CV_8UC1);
  EXPECT_EQ(g.frame->gray.at<std::uint8_t>(0, 0), 22);  // 0.114*10 + 0.587*20 + 0.299*30
  EXPECT_FALSE(cam.grab().frame);                       // the clock did not move
  EXPECT_EQ(cam.stats().rejected_time, 1u);
  mission = 100.1;
  g = cam.grab();
  EXPECT_FALSE(g.frame);
  EXPECT_NE(g.event.find("calibrated for 6x4"), std::string::npos) << g.event;
  g = cam.grab();
  EXPECT_FALSE(g.frame);
  EXPECT_EQ(cam.stats().rejected_format, 1u);
  g = cam.grab();  // unplugged: closed, re-opened after 0.5 s
  EXPECT_FALSE(cam.stats().connected);
  EXPECT_EQ(cam.stats().read_failures, 1u);
  EXPECT_GE(d->releases, 1);
  g = cam.grab();
  EXPECT_FALSE(cam.stats().connected);  // back-off
  steady = 2.1;
  g = cam.grab();
  EXPECT_TRUE(cam.stats().connected);
  EXPECT_NE(g.event.find("re-opened"), std::string::npos);
  mission = 100.2;
  g = cam.grab();
  ASSERT_TRUE(g.frame);
  EXPECT_EQ(g.frame->index, 1u);  // indices go on across the re-opening
  EXPECT_EQ(g.frame->gray.at<std::uint8_t>(1, 1), 99);
  EXPECT_EQ(cam.stats().frames, 2u);
  EXPECT_EQ(cam.stats().opens, 2u);
}

TEST(BoundedQueue, PushLatestKeepsTheNewest) {
  agent::BoundedQueue<int> q(2);
  for (int i = 0; i < 5; ++i) q.pushLatest(i);
  EXPECT_EQ(q.evicted(), 3u);
  EXPECT_EQ(*q.pop(std::chrono::milliseconds(0)), 3);
  EXPECT_EQ(*q.pop(std::chrono::milliseconds(0)), 4);
  EXPECT_FALSE(q.pop(std::chrono::milliseconds(0)));
  q.close();
  q.pushLatest(9);
  EXPECT_FALSE(q.pop(std::chrono::milliseconds(0)));
}

namespace {

// KITTI-06 frames 0-50 as the test lens sees them, as an MJPEG video file
// of the running test's own (ctest runs tests side by side).
std::string writeDistortedVideo() {
  const auto path = fs::temp_directory_path() /
                    ("covor_distorted_kitti06_" +
                     std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + ".avi");
  const auto kitti = vo::readKittiCalib(kitti06Dir() + "/calib.txt");
  const auto calib = distortedKittiCamera();
  const cv::Size size(calib.width, calib.height);
  cv::VideoWriter w(path.string(), cv::CAP_FFMPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, size, false);
  if (!w.isOpened()) return "";
  const test::DistortedView view(kitti, calib, size);
  for (int i = 0; i <= 50; ++i) w.write(view(kitti06Frame(i)));
  return path.string();
}

struct VoRun {
  vo::Trajectory kfs;
  std::vector<std::size_t> frames;
  int losses = 0;
};

VoRun runVo(vo::FrameSource& src) {
  VoRun r;
  vo::MonoVo v(1, src.camera(), vo::MonoVoConfig{});
  std::map<double, std::size_t> frame_at;
  while (auto f = src.next()) {
    frame_at[f->t] = f->index;
    const auto out = v.process(*f);
    for (const auto& k : out.keyframes) {
      r.kfs.push_back({k.t, k.S_L_Ck});
      r.frames.push_back(frame_at.at(k.t));
    }
  }
  r.losses = v.losses();
  return r;
}

}  // namespace

TEST(VideoVo, ADistortedVideoIsAccurateOnlyWhenRectified) {
  const std::string video = writeDistortedVideo();
  ASSERT_FALSE(video.empty()) << "no MJPEG writer";
  const auto calib = distortedKittiCamera();
  auto src = vo::openVideo(video, calib);
  const VoRun good = runVo(*src);
  double scale = 0;
  const double ate = alignedAte(good.kfs, good.frames, &scale);
  // The same video as if the lens were a pinhole.
  vo::CameraCalibration as_pinhole = calib;
  as_pinhole.distortion = {};
  auto src2 = vo::openVideo(video, as_pinhole);
  const VoRun bad = runVo(*src2);
  const double ate_bad = alignedAte(bad.kfs, bad.frames);
  std::printf("distorted KITTI-06 video: %zu keyframes, ATE %.3f m rectified (scale %.3f), %.3f m as a pinhole; "
              "%d / %d tracking losses\n",
              good.kfs.size(), ate, scale, ate_bad, good.losses, bad.losses);
  EXPECT_GE(good.kfs.size(), 15u);
  EXPECT_EQ(good.losses, 0);
  EXPECT_LT(ate, 0.6);  // 1 % of the 60 m drive, the VO's target on the undistorted clip
  EXPECT_GT(ate_bad, 1.5 * ate);
}

TEST(VideoVo, AVideoOfAnotherSizeGivesEmptyFramesWithTheReason) {
  const std::string video = writeDistortedVideo();
  ASSERT_FALSE(video.empty());
  auto calib = distortedKittiCamera();
  calib.width = 640;
  calib.height = 480;
  auto src = vo::openVideo(video, calib);
  auto f = src->next();
  ASSERT_TRUE(f);
  EXPECT_TRUE(f->gray.empty());
  EXPECT_NE(f->error.find("not the calibrated size"), std::string::npos) << f->error;
  EXPECT_THROW(vo::openVideo("/nonexistent.avi", calib), std::runtime_error);
}

TEST(AgentNode, RunsTheBuiltInVoOnADistortedVideoFile) {
  // covor-agent with "odometry": {"source": "video"}: the file's own times
  // (from 0), paced at twice real time, undistorted with the calibration.
  const std::string video = writeDistortedVideo();
  ASSERT_FALSE(video.empty());
  const auto lens = distortedKittiCamera();
  const auto dir = fs::temp_directory_path() / "covor_video_agent";
  fs::remove_all(dir);
  fs::create_directories(dir);
  char text[2048];
  std::snprintf(text, sizeof text,
                R"({"agent_id": 1, "domain_id": 116, "output_dir": "%s", "rate": 2.0, "linger_s": 1,
  "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "monocular": true}]},
  "odometry": {"source": "video", "video": "%s",
               "calibration": {"fx": %.9g, "fy": %.9g, "cx": %.9g, "cy": %.9g,
                               "distortion": [%.9g, %.9g, %.9g, %.9g, %.9g]}},
  "ranging": {"source": "none"}})",
                (dir / "agent_1").string().c_str(), video.c_str(), lens.pinhole.fx, lens.pinhole.fy, lens.pinhole.cx,
                lens.pinhole.cy, lens.distortion.k1, lens.distortion.k2, lens.distortion.p1, lens.distortion.p2,
                lens.distortion.k3);
  std::ofstream(dir / "agent.json") << text;
  const auto cfg = agent::parseAgentConfig((dir / "agent.json").string());
  EXPECT_EQ(cfg.calibration.width, 0);  // a video may leave its size to the file
  auto log = std::make_shared<spdlog::logger>("a1");  // no sinks: quiet
  agent::AgentNode node(cfg, log);
  node.start();
  node.wait();  // the video ends, the agent finishes on its own
  EXPECT_TRUE(node.finished());
  const auto kfs = vo::readTum((dir / "agent_1" / "agent_1.tum").string());
  ASSERT_GE(kfs.size(), 15u);
  // The file's times are 0.1 s apart from 0: keyframe k is frame round(t / 0.1).
  std::vector<std::size_t> frame_of;
  for (const auto& k : kfs) frame_of.push_back(static_cast<std::size_t>(std::lround(k.t / 0.1)));
  const double ate = alignedAte(kfs, frame_of);
  std::ifstream in(dir / "agent_1" / "status.json");
  const auto st = nlohmann::json::parse(in);
  std::printf("covor-agent on the distorted video: %zu keyframes, ATE %.3f m; %s\n", kfs.size(), ate,
              st.at("vo").dump().c_str());
  EXPECT_EQ(st.at("vo").at("tracking_losses").get<int>(), 0);
  EXPECT_LT(ate, 0.6);
}
