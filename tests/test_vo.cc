// Visual odometry: rendered sequences with exact ground truth (turns, stops,
// failure frames, pure rotation), the map correction, bad inputs, and the
// real KITTI-06 clip.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include <filesystem>
#include <functional>
#include <fstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "covor/fusion/metrics.h"
#include "covor/vo/frame_source.h"
#include "covor/vo/mono_vo.h"
#include "covor/vo/renderer.h"
#include "covor/vo/simulated_vo.h"
#include "test_data.h"

#include <random>

using namespace covor;
using namespace covor::vo;

namespace {
constexpr std::uint32_t kSeed = 5;

PinholeCamera smallCamera() {
  PinholeCamera c;
  c.fx = c.fy = 420;
  c.cx = 320;
  c.cy = 120;
  return c;
}

// A drive: forward at 0.8 m/frame, a left turn, a stop, a right turn.
std::vector<fusion::Sim3d> drivePath(int n) {
  std::vector<fusion::Sim3d> poses;
  double yaw = 0, x = 0, z = -150;
  for (int i = 0; i < n; ++i) {
    double speed = 0.8, yaw_rate = 0.0;
    if (i >= 30 && i < 50) yaw_rate = 0.01;
    if (i >= 60 && i < 66) speed = 0.0;  // stop
    if (i >= 80 && i < 100) yaw_rate = -0.01;
    yaw += yaw_rate;
    x += speed * std::sin(yaw);
    z += speed * std::cos(yaw);
    poses.emplace_back(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d(0, 1, 0))), Eigen::Vector3d(x, 0, z), 0.0);
  }
  return poses;
}

struct RunResult {
  std::vector<fusion::KeyframeMeasurement> kfs;
  std::vector<std::size_t> kf_frame;
  int losses = 0;
};

RunResult runVo(MonoVo& vo, const std::vector<cv::Mat>& images, std::size_t from = 0, std::size_t to = SIZE_MAX) {
  RunResult r;
  for (std::size_t i = from; i < std::min(to, images.size()); ++i) {
    Frame f;
    f.index = i;
    f.t = 0.1 * static_cast<double>(i);
    f.gray = images[i];
    const auto out = vo.process(f);
    for (const auto& k : out.keyframes) {
      r.kfs.push_back(k);
      r.kf_frame.push_back(static_cast<std::size_t>(std::llround(k.t / 0.1)));
    }
    r.losses += out.lost;
  }
  return r;
}

double alignedAte(const RunResult& r, const std::vector<fusion::Sim3d>& gt, double* path = nullptr) {
  std::vector<Eigen::Vector3d> e, g;
  for (std::size_t i = 0; i < r.kfs.size(); ++i) {
    e.push_back(r.kfs[i].S_L_Ck.translation());
    g.push_back((gt.front().inverse() * gt[r.kf_frame[i]]).translation());
  }
  if (path) {
    *path = 0;
    for (std::size_t i = 1; i < g.size(); ++i) *path += (g[i] - g[i - 1]).norm();
  }
  const auto al = fusion::umeyama(e, g, true);
  return al ? fusion::ateRmse(e, g, *al) : 1e9;
}

double meanChi2(const RunResult& r, const std::vector<fusion::Sim3d>& gt, double scale);

std::vector<cv::Mat> render(const std::vector<fusion::Sim3d>& path) {
  const auto scene = makeStreetScene(kSeed);
  std::vector<cv::Mat> out;
  for (const auto& T : path) out.push_back(renderView(scene, smallCamera(), T, 640, 240));
  return out;
}
}  // namespace

TEST(VoSynthetic, TurnsAndStopsWithinOnePercent) {
  std::printf("seed %u\n", kSeed);
  const auto gt = drivePath(120);
  const auto images = render(gt);
  MonoVo vo(1, smallCamera());
  const auto r = runVo(vo, images);
  double path = 0;
  const double ate = alignedAte(r, gt, &path);
  std::printf("%zu keyframes, ATE %.3f m over %.1f m (%.2f%%), %d losses\n", r.kfs.size(), ate, path, 100 * ate / path,
              r.losses);
  EXPECT_EQ(r.losses, 0);
  EXPECT_GT(r.kfs.size(), 10u);
  EXPECT_LT(ate, 0.01 * path);
  // Keyframe ids are consecutive and times increase.
  for (std::size_t i = 1; i < r.kfs.size(); ++i) {
    EXPECT_EQ(r.kfs[i].id, r.kfs[i - 1].id + 1);
    EXPECT_GT(r.kfs[i].t, r.kfs[i - 1].t);
  }
  // The odometry information is usable by the fusion.
  for (std::size_t i = 1; i < r.kfs.size(); ++i) {
    Eigen::SelfAdjointEigenSolver<fusion::Mat7> es(r.kfs[i].info_odom);
    EXPECT_GT(es.eigenvalues().minCoeff(), 0.0);
  }
}

TEST(VoSynthetic, FailureFramesAreReportedAndTrackingResumes) {
  const auto gt = drivePath(110);
  auto images = render(gt);
  images[40] = cv::Mat::zeros(images[40].size(), CV_8UC1);                 // black
  images[41] = cv::Mat(images[41].size(), CV_8UC1, cv::Scalar(128));      // blank
  images[70] = images[69].clone();                                          // duplicated
  cv::blur(images[90], images[90], cv::Size(15, 1));                        // motion blur
  images[95] = cv::Mat();                                                   // unreadable
  MonoVo vo(1, smallCamera());
  const auto r = runVo(vo, images);
  std::printf("%zu keyframes, %d losses\n", r.kfs.size(), r.losses);
  EXPECT_GE(r.losses, 2);
  ASSERT_FALSE(r.kfs.empty());
  EXPECT_GT(r.kf_frame.back(), 100u) << "tracking resumed after the bad frames";
  for (std::size_t i = 1; i < r.kfs.size(); ++i) EXPECT_EQ(r.kfs[i].id, r.kfs[i - 1].id + 1);
}

TEST(VoSynthetic, PureRotationDoesNotBreakIt) {
  std::vector<fusion::Sim3d> path;
  for (int i = 0; i < 40; ++i)
    path.emplace_back(Eigen::Quaterniond(Eigen::AngleAxisd(0.02 * i, Eigen::Vector3d(0, 1, 0))), Eigen::Vector3d(0, 0, -150), 0.0);
  const auto images = render(path);
  MonoVo vo(1, smallCamera());
  const auto r = runVo(vo, images);
  for (const auto& k : r.kfs) EXPECT_TRUE(k.S_L_Ck.translation().allFinite());
  SUCCEED() << r.kfs.size() << " keyframes from a rotation-only sequence";
}

TEST(VoSynthetic, MapCorrectionMovesTheLivePoseAndKeepsOdometryConsistent) {
  const auto gt = drivePath(80);
  const auto images = render(gt);
  MonoVo a(1, smallCamera()), b(1, smallCamera());
  runVo(a, images, 0, 40);
  runVo(b, images, 0, 40);
  fusion::Vec7 xi;
  xi << 3.0, -1.0, 2.0, 0.0, 0.2, 0.0, std::log(2.0);
  const fusion::Sim3d S = fusion::Sim3d::exp(xi);
  b.applyCorrection(S);
  RunResult ra, rb;
  for (std::size_t i = 40; i < images.size(); ++i) {
    Frame f;
    f.index = i;
    f.t = 0.1 * static_cast<double>(i);
    f.gray = images[i];
    const auto oa = a.process(f), ob = b.process(f);
    ASSERT_EQ(oa.tracking, ob.tracking);
    ASSERT_TRUE(ob.tracking) << "tracking continues after the correction, frame " << i;
    // The live pose is in the corrected frame...
    const fusion::Sim3d expect = S * oa.S_L_C;
    EXPECT_LT((ob.S_F_C.translation() - expect.translation()).norm(), 1e-6 * (1 + expect.translation().norm()));
    EXPECT_LT(ob.S_F_C.quat().angularDistance(expect.quat()), 1e-6);
    // ...while keyframe measurements stay pure odometry in L.
    ASSERT_EQ(oa.keyframes.size(), ob.keyframes.size());
    for (std::size_t k = 0; k < oa.keyframes.size(); ++k)
      EXPECT_LT((oa.keyframes[k].S_L_Ck.translation() - ob.keyframes[k].S_L_Ck.translation()).norm(), 1e-9);
  }
}

TEST(VoSources, BadInputsGiveClearErrors) {
  namespace fs = std::filesystem;
  EXPECT_THROW(openKitti("/nonexistent"), std::runtime_error);
  const fs::path d = fs::temp_directory_path() / "covor_vo_bad";
  fs::remove_all(d);
  fs::create_directories(d / "image_0");
  EXPECT_THROW(openKitti(d.string()), std::runtime_error);  // no calib.txt
  std::ofstream(d / "calib.txt") << "P0: 1 2 3\n";
  try {
    openKitti(d.string());
    ADD_FAILURE();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("calib.txt:1"), std::string::npos) << e.what();
  }
  std::ofstream(d / "calib.txt") << "7.07e+02 0 6.0e+02 0 0 7.07e+02 1.8e+02 0 0 0 1 0\n";
  EXPECT_THROW(openKitti(d.string()), std::runtime_error);  // no images
  std::ofstream(d / "image_0" / "000000.png") << "not a png";
  auto src = openKitti(d.string());
  const auto f = src->next();
  ASSERT_TRUE(f.has_value());
  EXPECT_TRUE(f->gray.empty());
  EXPECT_NE(f->error.find("unreadable"), std::string::npos);
  MonoVo vo(1, src->camera());
  EXPECT_NO_THROW(vo.process(*f));
}

// Every list and calibration of an image folder is checked line by line; an
// error names the file and line (before, a bad line was skipped or read as
// far as it went, a times.txt too short was filled in 0.1 s apart, and
// EuRoC's stamps went through std::stod, whose error says only "stod").
TEST(VoSources, ImageListsAndCalibrationsAreCheckedLineByLine) {
  namespace fs = std::filesystem;
  const fs::path d = fs::temp_directory_path() / "covor_vo_lists";
  fs::remove_all(d);
  fs::create_directories(d / "kitti" / "image_0");
  for (const char* f : {"000000.png", "000001.png"}) std::ofstream(d / "kitti" / "image_0" / f) << "x";
  const std::string p0 = "7.07e+02 0 6.0e+02 0 0 7.07e+02 1.8e+02 0 0 0 1 0";
  auto error = [](const std::function<void()>& f) -> std::string {
    try {
      f();
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    return "(no error)";
  };
  auto kitti = [&](const std::string& calib, const std::string& times) {
    std::ofstream(d / "kitti" / "calib.txt") << calib;
    fs::remove(d / "kitti" / "times.txt");
    if (!times.empty()) std::ofstream(d / "kitti" / "times.txt") << times;
    return error([&] { openKitti((d / "kitti").string()); });
  };
  auto ends = [](const std::string& e, const std::string& tail) {
    return e.size() >= tail.size() && e.compare(e.size() - tail.size(), tail.size(), tail) == 0;
  };
  EXPECT_EQ(kitti("P0: " + p0 + "\nP1: " + p0 + "\n", "0\n0.1\n"), "(no error)");
  EXPECT_TRUE(ends(kitti("P0: " + p0 + "\nP1: 7.07e+02 0 6e2 x4 0 7.07e+02 1.8e+02 0 0 0 1 0\n", ""),
                   "calib.txt:2: not a number: 'x4'"));
  EXPECT_TRUE(ends(kitti("P0: " + p0 + "\nP1: 0 0 6e2 -3.8e2 0 7.07e+02 1.8e+02 0 0 0 1 0\n", ""),
                   "calib.txt: P1's focal length must be positive"));
  EXPECT_TRUE(ends(kitti("P0: " + p0 + "\nP1: 1e-300 0 6e2 -1e300 0 7.07e+02 1.8e+02 0 0 0 1 0\n", ""),
                   "calib.txt: P1 gives no finite baseline"));
  EXPECT_TRUE(ends(kitti(p0 + "\n", "0\n"), "times.txt: 1 times for 2 images"));
  EXPECT_TRUE(ends(kitti(p0 + "\n", "0.2\n0.1\n"), "times.txt:2: times must increase"));
  EXPECT_TRUE(ends(kitti(p0 + "\n", "0\n0.1 0.2\n"), "times.txt:2: expected one time per line"));
  EXPECT_EQ(kitti(p0 + "\n", "0\n0.1\n0.2\n"), "(no error)") << "a times.txt of more images";
  // TUM RGB-D's rgb.txt.
  fs::create_directories(d / "tum");
  auto tum = [&](const std::string& list) {
    std::ofstream(d / "tum" / "rgb.txt") << list;
    return error([&] { openTum((d / "tum").string(), PinholeCamera{500, 500, 320, 240, 0}); });
  };
  EXPECT_EQ(tum("# timestamp filename\n1.0 rgb/1.png\n1.1 rgb/2.png\r\n"), "(no error)");
  EXPECT_TRUE(ends(tum("# timestamp filename\n1.0 rgb/1.png\n1.1\n"), "rgb.txt:3: expected 'timestamp filename'"));
  EXPECT_TRUE(ends(tum("1.0 rgb/1.png\nnow rgb/2.png\n"), "rgb.txt:2: not a time: 'now'"));
  EXPECT_TRUE(ends(tum("1.0 rgb/1.png\n1.0 rgb/2.png\n"), "rgb.txt:2: times must increase"));
  EXPECT_TRUE(ends(tum("1e999 rgb/1.png\n"), "rgb.txt:1: a time that is not finite: '1e999'"));
  EXPECT_TRUE(ends(tum("# only a comment\n"), "rgb.txt: no images listed"));
  // EuRoC's mav0/cam0/data.csv.
  fs::create_directories(d / "euroc" / "mav0" / "cam0");
  auto euroc = [&](const std::string& list) {
    std::ofstream(d / "euroc" / "mav0" / "cam0" / "data.csv") << list;
    return error([&] { openEuroc((d / "euroc").string(), PinholeCamera{500, 500, 320, 240, 0}); });
  };
  EXPECT_EQ(euroc("#timestamp [ns],filename\n1403636579763555584,1403636579763555584.png\r\n"), "(no error)");
  EXPECT_TRUE(ends(euroc("#timestamp [ns],filename\n1.4e18,a.png\n"), "data.csv:2: not a time in nanoseconds: '1.4e18'"));
  EXPECT_TRUE(ends(euroc("1403636579763555584 a.png\n"), "data.csv:1: expected 'timestamp [ns],filename'"));
  EXPECT_TRUE(ends(euroc("1403636579763555584,\n"), "data.csv:1: no file name"));
  EXPECT_TRUE(ends(euroc("2,a.png\n1,b.png\n"), "data.csv:2: times must increase"));
  EXPECT_TRUE(ends(euroc(""), "data.csv: no images listed"));
  fs::remove_all(d);
}

TEST(VoKitti06, RealClipAteWithinOnePercent) {
  const std::string dir = test::sharedDataDir() + "/kitti_odometry_06_frames000-050_gray";
  if (!std::filesystem::exists(dir + "/calib.txt")) {
    if (std::getenv("COVOR_ALLOW_MISSING_DATA")) GTEST_SKIP() << "no KITTI-06 clip at " << dir;
    FAIL() << "no KITTI-06 clip at " << dir;
  }
  auto src = openKitti(dir);
  MonoVo vo(1, src->camera());
  std::vector<cv::Mat> images;
  while (auto f = src->next()) images.push_back(f->gray);
  ASSERT_EQ(images.size(), 51u);
  const auto r = runVo(vo, images);
  const auto& gt = src->groundTruth();
  std::vector<fusion::Sim3d> gts;
  for (const auto& p : gt) gts.push_back(p.S_W_C);
  // runVo stamps frame i with t = 0.1 i, so a keyframe's frame is round(t / 0.1).
  std::vector<Eigen::Vector3d> e, g;
  for (std::size_t i = 0; i < r.kfs.size(); ++i) {
    e.push_back(r.kfs[i].S_L_Ck.translation());
    g.push_back(gts[std::min(r.kf_frame[i], gts.size() - 1)].translation());
  }
  const auto al = fusion::umeyama(e, g, true);
  ASSERT_TRUE(al.has_value());
  const double ate = fusion::ateRmse(e, g, *al);
  std::printf("KITTI-06 0-50: %zu keyframes, ATE %.3f m (%.2f%% of %.1f m), %d losses\n", r.kfs.size(), ate,
              100 * ate / pathLength(gt), pathLength(gt), r.losses);
  EXPECT_EQ(r.losses, 0);
  EXPECT_LT(ate, 0.01 * pathLength(gt));
  const double chi2 = meanChi2(r, gts, al->s);
  std::printf("KITTI-06: mean normalised squared error of relative motions %.2f (6 DoF)\n", chi2);
  // Real images: near its degrees of freedom.
  EXPECT_GT(chi2, 6.0 / 2.0);
  EXPECT_LT(chi2, 6.0 * 2.0);
}

namespace {
// Mean normalised squared error of the relative motions (rotation and
// translation, 6 DoF; the scale part is left out since a monocular VO has no
// metric scale), with the VO's own covariance.
double meanChi2(const RunResult& r, const std::vector<fusion::Sim3d>& gt, double scale) {
  double sum = 0;
  int n = 0;
  for (std::size_t i = 1; i < r.kfs.size(); ++i) {
    const fusion::Sim3d Z = r.kfs[i - 1].S_L_Ck.inverse() * r.kfs[i].S_L_Ck;
    fusion::Sim3d T = gt[r.kf_frame[i - 1]].inverse() * gt[r.kf_frame[i]];
    T = fusion::Sim3d(T.quat(), T.translation() / scale, 0.0);
    fusion::Vec7 e = (T.inverse() * Z).log();
    const fusion::Mat7 C = r.kfs[i].info_odom.inverse();
    const Eigen::Matrix<double, 6, 6> C6 = C.topLeftCorner<6, 6>();
    const Eigen::Matrix<double, 6, 1> e6 = e.head<6>();
    sum += e6.dot(C6.ldlt().solve(e6));
    ++n;
  }
  return n ? sum / n : 0;
}
}  // namespace

TEST(VoSynthetic, CovarianceIsConsistent) {
  const auto gt = drivePath(120);
  const auto images = render(gt);
  MonoVo vo(1, smallCamera());
  const auto r = runVo(vo, images);
  std::vector<Eigen::Vector3d> e, g;
  for (std::size_t i = 0; i < r.kfs.size(); ++i) {
    e.push_back(r.kfs[i].S_L_Ck.translation());
    g.push_back((gt.front().inverse() * gt[r.kf_frame[i]]).translation());
  }
  const auto al = fusion::umeyama(e, g, true);
  ASSERT_TRUE(al.has_value());
  const double chi2 = meanChi2(r, gt, al->s);
  std::printf("mean normalised squared error of relative motions: %.2f (6 DoF)\n", chi2);
  // Noise-free renders: the covariance must not be overconfident.
  EXPECT_LT(chi2, 6.0 * 2.0);
}

TEST(VoSynthetic, StereoIsMetric) {
  const auto gt = drivePath(100);
  const auto scene = makeStreetScene(kSeed);
  PinholeCamera cam = smallCamera();
  cam.baseline = 0.54;  // KITTI's
  const fusion::Sim3d right_of_left(Eigen::Quaterniond::Identity(), Eigen::Vector3d(cam.baseline, 0, 0), 0.0);
  MonoVoConfig cfg;
  cfg.stereo = true;
  MonoVo vo(1, cam, cfg);
  RunResult r;
  for (std::size_t i = 0; i < gt.size(); ++i) {
    Frame f;
    f.index = i;
    f.t = 0.1 * static_cast<double>(i);
    f.gray = renderView(scene, cam, gt[i], 640, 240);
    f.right = renderView(scene, cam, gt[i] * right_of_left, 640, 240);
    const auto out = vo.process(f);
    for (const auto& k : out.keyframes) {
      r.kfs.push_back(k);
      r.kf_frame.push_back(i);
    }
    r.losses += out.lost;
  }
  std::vector<Eigen::Vector3d> e, g;
  for (std::size_t i = 0; i < r.kfs.size(); ++i) {
    e.push_back(r.kfs[i].S_L_Ck.translation());
    g.push_back((gt[r.kf_frame.front()].inverse() * gt[r.kf_frame[i]]).translation());
  }
  const auto se3 = fusion::umeyama(e, g, false);
  const auto sim3 = fusion::umeyama(e, g, true);
  ASSERT_TRUE(se3 && sim3);
  double path = 0;
  for (std::size_t i = 1; i < g.size(); ++i) path += (g[i] - g[i - 1]).norm();
  const double ate = fusion::ateRmse(e, g, *se3);
  std::printf("stereo: %zu keyframes, SE(3) ATE %.3f m over %.1f m, scale %.4f\n", r.kfs.size(), ate, path, sim3->s);
  EXPECT_EQ(r.losses, 0);
  EXPECT_LT(ate, 0.01 * path);
  EXPECT_NEAR(sim3->s, 1.0, 0.02);
}

TEST(VoStages, BundleAdjustmentConverges) {
  // Five cameras along a line looking at 200 points; perturb all but the two
  // gauge cameras and the points, and check BA returns to the truth.
  std::mt19937 rng(kSeed);
  std::normal_distribution<double> n(0, 1);
  const PinholeCamera cam = smallCamera();
  std::vector<std::array<double, 6>> truth_poses, poses;
  for (int k = 0; k < 5; ++k) truth_poses.push_back({0.0, 0.02 * k, 0.0, -0.3 * k, 0.0, -1.0 * k});
  std::vector<std::array<double, 3>> truth_pts, pts;
  for (int i = 0; i < 200; ++i)
    truth_pts.push_back({6 * (n(rng) * 0.5), 2 * n(rng) * 0.5, 15 + 5 * std::abs(n(rng))});
  std::vector<BaObservation> obs;
  for (int k = 0; k < 5; ++k)
    for (int i = 0; i < 200; ++i) {
      double p[3];
      const double* pose = truth_poses[static_cast<std::size_t>(k)].data();
      {
        const Eigen::Vector3d aa(pose[0], pose[1], pose[2]);
        const double th = aa.norm();
        const Eigen::Matrix3d R = th > 0 ? Eigen::AngleAxisd(th, aa / th).toRotationMatrix() : Eigen::Matrix3d::Identity();
        const Eigen::Vector3d q = R * Eigen::Vector3d(truth_pts[static_cast<std::size_t>(i)][0], truth_pts[static_cast<std::size_t>(i)][1], truth_pts[static_cast<std::size_t>(i)][2]) + Eigen::Vector3d(pose[3], pose[4], pose[5]);
        p[0] = q.x();
        p[1] = q.y();
        p[2] = q.z();
      }
      obs.push_back({k, i, cam.fx * p[0] / p[2] + cam.cx + 0.3 * n(rng), cam.fy * p[1] / p[2] + cam.cy + 0.3 * n(rng)});
    }
  poses = truth_poses;
  pts = truth_pts;
  for (int k = 2; k < 5; ++k)
    for (int j = 0; j < 6; ++j) poses[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] += (j < 3 ? 0.01 : 0.1) * n(rng);
  for (auto& p : pts)
    for (double& c : p) c += 0.3 * n(rng);
  bundleAdjust(poses, pts, obs, cam, 2, 50);
  double max_t = 0;
  for (int k = 2; k < 5; ++k)
    for (int j = 3; j < 6; ++j)
      max_t = std::max(max_t, std::abs(poses[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] -
                                       truth_poses[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)]));
  std::printf("BA: max camera translation error after convergence %.4f m (perturbed by 0.1 m)\n", max_t);
  EXPECT_LT(max_t, 0.02);
}

TEST(VoStages, KeyframePolicy) {
  KeyframePolicy p;
  const fusion::Sim3d A;
  auto at = [](double z, double yaw) {
    return fusion::Sim3d(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d(0, 1, 0))), Eigen::Vector3d(0, 0, z), 0);
  };
  EXPECT_FALSE(isKeyframe(p, A, 0.0, at(1.0, 0.0), 0.1));                        // not far enough
  EXPECT_TRUE(isKeyframe(p, A, 0.0, at(p.min_distance + 0.1, 0.0), 0.1));       // distance
  EXPECT_TRUE(isKeyframe(p, A, 0.0, at(0.0, (p.min_rotation_deg + 1) * M_PI / 180), 0.1));  // rotation
  EXPECT_TRUE(isKeyframe(p, A, 0.0, at(0.5, 0.0), p.max_interval + 0.1));       // time, moving
  EXPECT_FALSE(isKeyframe(p, A, 0.0, at(0.0, 0.0), p.max_interval + 10.0));     // standing still
}

TEST(VoSources, TumEurocAndVideoLayouts) {
  namespace fs = std::filesystem;
  const auto gt = drivePath(12);
  const auto images = render(gt);
  const fs::path root = fs::temp_directory_path() / "covor_vo_layouts";
  fs::remove_all(root);
  // TUM RGB-D: rgb.txt with "t path".
  fs::create_directories(root / "tum" / "rgb");
  {
    std::ofstream f(root / "tum" / "rgb.txt");
    f << "# timestamp filename\n";
    for (std::size_t i = 0; i < images.size(); ++i) {
      const std::string name = "rgb/" + std::to_string(i) + ".png";
      cv::imwrite((root / "tum" / name).string(), images[i]);
      f << 1000.0 + 0.1 * static_cast<double>(i) << " " << name << "\n";
    }
  }
  auto tum = openTum((root / "tum").string(), smallCamera());
  std::size_t n = 0;
  while (auto f = tum->next()) {
    EXPECT_FALSE(f->gray.empty());
    EXPECT_NEAR(f->t, 1000.0 + 0.1 * static_cast<double>(n), 1e-6);
    ++n;
  }
  EXPECT_EQ(n, images.size());
  // EuRoC: mav0/cam0/data.csv with nanosecond stamps.
  fs::create_directories(root / "euroc" / "mav0" / "cam0" / "data");
  {
    std::ofstream f(root / "euroc" / "mav0" / "cam0" / "data.csv");
    f << "#timestamp [ns],filename\n";
    for (std::size_t i = 0; i < images.size(); ++i) {
      const std::string name = std::to_string(1403636579763555584ull + i * 50000000ull) + ".png";
      cv::imwrite((root / "euroc" / "mav0" / "cam0" / "data" / name).string(), images[i]);
      f << name.substr(0, name.size() - 4) << "," << name << "\n";
    }
  }
  auto euroc = openEuroc((root / "euroc").string(), smallCamera());
  n = 0;
  while (auto f = euroc->next()) {
    EXPECT_FALSE(f->gray.empty());
    ++n;
  }
  EXPECT_EQ(n, images.size());
  EXPECT_THROW(openVideo((root / "missing.avi").string(), CameraCalibration{smallCamera(), {}, 0, 0}), std::runtime_error);
}
