// covor-agent --check's account of the recorded inputs (input_check.h): its
// numbers against what the files hold and what a start takes from them.
#include <gtest/gtest.h>

#include <filesystem>
#include <grp.h>
#include <pwd.h>
#include <sys/stat.h>
#include <sys/xattr.h>
#include <unistd.h>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "covor/agent/agent_config.h"
#include "covor/agent/input_check.h"
#include "covor/agent/scenario.h"
#include "covor/agent/service_check.h"
#include "covor/vo/trajectory_io.h"
#include "test_data.h"

using namespace covor;
namespace fs = std::filesystem;

namespace {

std::string kitti06() { return test::sharedDataDir() + "/kitti_odometry_06_frames000-050_gray"; }

// A fresh directory of the running test's own.
fs::path scratch() {
  const auto d = fs::temp_directory_path() /
                 ("covor_input_check_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

// A configuration of two agents and anchor 0, with `odometry` and `ranging` sections.
agent::AgentConfig parse(const fs::path& dir, const std::string& odometry, const std::string& ranging) {
  const fs::path p = dir / "agent.json";
  write(p, R"({"agent_id": 1, "output_dir": ")" + (dir / "out").string() + R"(",
  "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}},
                       {"id": 2, "S_G_L": {"t": [5, 0, 0], "q_xyzw": [0, 0, 0, 1]}}],
            "anchors": [{"id": 0, "p_G": [1, 2, 3]}]},
  "odometry": )" + odometry + R"(, "ranging": )" + ranging + "}");
  return agent::parseAgentConfig(p.string());
}

bool has(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

std::string oneDecimal(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f", v);
  return b;
}

}  // namespace

TEST(AgentInputs, TheScenarioIsCountedAsTheAgentTakesIt) {
  const std::string data = test::sourceDir() + "/data/kitti00";
  const fs::path dir = scratch();
  write(dir / "agent.json", R"({"agent_id": 3, "output_dir": ")" + (dir / "out").string() + R"(",
    "scenario": {"gt": ")" + data + R"(/00.txt", "times": ")" + data + R"(/times.txt", "agents": 4, "seed": 5}})");
  const auto cfg = agent::parseAgentConfig((dir / "agent.json").string());
  const auto r = agent::checkInputs(cfg);
  std::cout << "seed 5\n" << r.text;
  EXPECT_FALSE(r.start_fails);
  // KITTI-00: 4541 poses over 470.6 s (times.txt).
  EXPECT_TRUE(has(r.text, "4541 poses over 470.6 s, split among 4 agents")) << r.text;
  const auto sc = agent::buildScenario(vo::readAny(cfg.gt_path, cfg.times_path), cfg.scenario);
  std::size_t kfs = 0, inter = 0, anchor = 0;
  for (const auto& e : sc.events) {
    kfs += e.kind == agent::Event::Kind::kKeyframe && e.kf.agent == 3;
    inter += e.kind == agent::Event::Kind::kInterRange && e.range.agent == 3;
    anchor += e.kind == agent::Event::Kind::kAnchorRange && e.range.agent == 3;
  }
  ASSERT_GT(kfs, 100u);
  EXPECT_TRUE(has(r.text, "agent 3: " + std::to_string(kfs) + " keyframes (simulated VO), " + std::to_string(inter) +
                              " ranges to peers, " + std::to_string(anchor) + " to anchors"))
      << r.text;
}

TEST(AgentInputs, AnInputThisUserCannotReachIsNamedWithItsKey) {
  // As a service's dynamic user meets /root (ProtectHome=yes) or a directory
  // of mode 700: the start names the key and the reason, not a bare
  // "filesystem error: status: Permission denied". Run as nobody in a child.
  if (::geteuid() != 0) GTEST_SKIP() << "needs root, to become another user";
  const fs::path d = scratch();
  fs::permissions(d, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec | fs::perms::others_read |
                         fs::perms::others_exec);
  fs::create_directories(d / "locked" / "kitti");
  fs::copy_file(test::sourceDir() + "/data/kitti00/00.txt", d / "locked" / "00.txt");
  fs::permissions(d / "locked", fs::perms::owner_all);
  write(d / "gt.json", R"({"agent_id": 1, "output_dir": "/tmp/x", "scenario": {"gt": ")" + (d / "locked/00.txt").string() +
                           R"(", "agents": 4}})");
  write(d / "kitti.json", R"({"agent_id": 1, "output_dir": "/tmp/x",
    "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}}]},
    "odometry": {"source": "images", "kitti": ")" + (d / "locked/kitti").string() + R"("}, "ranging": {"source": "none"}})");
  for (const auto& f : {d / "gt.json", d / "kitti.json"})
    fs::permissions(f, fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read | fs::perms::others_read);
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  auto asNobody = [](const std::string& config) {
    if (::setgid(65534) != 0 || ::setuid(65534) != 0) std::_Exit(3);
    try {
      agent::parseAgentConfig(config);
      std::cerr << "parsed\n";
    } catch (const std::exception& e) {
      std::cerr << e.what() << "\n";
    }
    std::_Exit(0);
  };
  EXPECT_EXIT(asNobody((d / "gt.json").string()), ::testing::ExitedWithCode(0),
              "gt.json:/scenario/gt: cannot reach .*locked/00.txt \\(Permission denied\\)");
  EXPECT_EXIT(asNobody((d / "kitti.json").string()), ::testing::ExitedWithCode(0),
              "kitti.json:/odometry/kitti: cannot reach .*locked/kitti/calib.txt \\(Permission denied\\)");
}

TEST(AgentInputs, ATrajectoryIsKeyframedWhateverItsFirstTime) {
  // KITTI-06 frames 0-50 (times from 0) and the same poses as a TUM file
  // stamped in Unix time: the same keyframes, at the same swarm times.
  const fs::path dir = scratch();
  const vo::Trajectory kitti = vo::readAny(kitti06() + "/poses.txt", kitti06() + "/times.txt");
  vo::Trajectory unix_time = kitti;
  for (auto& p : unix_time) p.t += 1.7e9;
  vo::writeTum((dir / "vo.tum").string(), unix_time);
  const auto a = agent::trajectoryKeyframes(kitti, 1);
  const auto b = agent::trajectoryKeyframes(vo::readAny((dir / "vo.tum").string()), 1);
  ASSERT_EQ(a.size(), b.size());
  // KITTI-06 drives about 1 m per frame: a keyframe every 2.5 m of the policy.
  EXPECT_GT(a.size(), 12u);
  EXPECT_LT(a.size(), 30u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].kf.id, i);
    EXPECT_NEAR(a[i].t, b[i].t, 1e-5);
    EXPECT_LT((a[i].kf.S_L_Ck.translation() - b[i].kf.S_L_Ck.translation()).norm(), 1e-5);
  }
  const auto r = agent::checkInputs(
      parse(dir, R"({"source": "trajectory", "trajectory": ")" + (dir / "vo.tum").string() + "\"}", R"({"source": "none"})"));
  EXPECT_FALSE(r.start_fails);
  EXPECT_TRUE(has(r.text, "51 poses over " + oneDecimal(kitti.back().t - kitti.front().t) + " s, " + std::to_string(a.size()) +
                              " keyframes"))
      << r.text;
}

TEST(AgentInputs, AnImageFolderIsCountedAndItsFirstImageDecoded) {
  const fs::path dir = scratch();
  const std::string odo = R"({"source": "images", "kitti": ")" + kitti06() + "\"}";
  const auto r = agent::checkInputs(parse(dir, odo, R"({"source": "none"})"));
  EXPECT_FALSE(r.start_fails);
  // 51 frames, times.txt from 0 to 5.187 s, P0's focal length 707.0912 px, 1226x370 images.
  EXPECT_TRUE(has(r.text, "51 images over 5.2 s (times.txt), fx 707.1 px, the first 1226x370\n")) << r.text;
  EXPECT_FALSE(has(r.text, "principal point")) << r.text;

  // A copy whose first image is not a PNG, and whose calibration is another camera's.
  const fs::path copy = dir / "kitti";
  fs::create_directories(copy / "image_0");
  for (const auto& e : fs::directory_iterator(kitti06() + "/image_0")) fs::copy(e.path(), copy / "image_0");
  fs::copy(kitti06() + "/times.txt", copy);
  write(copy / "calib.txt", "P0: 700 0 2000 0 0 700 185 0 0 0 1 0\n");
  write(copy / "image_0" / "000000.png", "not an image");
  const auto bad = agent::checkInputs(parse(dir, R"({"source": "images", "kitti": ")" + copy.string() + "\"}",
                                            R"({"source": "none"})"));
  EXPECT_FALSE(bad.start_fails);  // the VO counts the frame and goes on
  EXPECT_TRUE(has(bad.text, "000000.png does not decode: a start counts each such frame and goes on")) << bad.text;
  fs::copy(kitti06() + "/image_0/000001.png", copy / "image_0" / "000000.png", fs::copy_options::overwrite_existing);
  const auto off = agent::checkInputs(parse(dir, R"({"source": "images", "kitti": ")" + copy.string() + "\"}",
                                            R"({"source": "none"})"));
  EXPECT_TRUE(has(off.text, "the principal point (2000.0, 185.0) is outside the 1226x370 image")) << off.text;
}

TEST(AgentInputs, AVideoIsMeasuredAgainstItsCalibration) {
  const fs::path dir = scratch();
  const fs::path video = dir / "clip.avi";
  {
    cv::VideoWriter w(video.string(), cv::CAP_FFMPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0,
                      cv::Size(64, 48), false);
    ASSERT_TRUE(w.isOpened());
    for (int i = 0; i < 20; ++i) w.write(cv::Mat(48, 64, CV_8UC1, cv::Scalar(10 * i)));
  }
  auto config = [&](const fs::path& v, int w, int h) {
    return parse(dir,
                 R"({"source": "video", "video": ")" + v.string() +
                     R"(", "calibration": {"fx": 50, "fy": 50, "cx": 32, "cy": 24, "width": )" + std::to_string(w) +
                     R"(, "height": )" + std::to_string(h) + "}}",
                 R"({"source": "none"})");
  };
  const auto ok = agent::checkInputs(config(video, 64, 48));
  EXPECT_FALSE(ok.start_fails);
  EXPECT_TRUE(has(ok.text, "clip.avi: 20 frames at 10 a second (2.0 s), 64x48, calibrated for 64x48\n")) << ok.text;
  EXPECT_FALSE(has(ok.text, "not the calibrated size")) << ok.text;
  const auto other = agent::checkInputs(config(video, 80, 60));
  EXPECT_FALSE(other.start_fails);
  EXPECT_TRUE(has(other.text, "frame 0: 64x48, not the calibrated size: a start counts each such frame")) << other.text;
  write(dir / "text.avi", "not a video");
  cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);  // each back-end's failure to open it
  const auto none = agent::checkInputs(config(dir / "text.avi", 64, 48));
  EXPECT_TRUE(none.start_fails);
  EXPECT_TRUE(has(none.text, "text.avi: cannot open video")) << none.text;
}

TEST(AgentInputs, ARangeLogSaysWhatAStartWouldRejectAndWhatTheFusionWould) {
  const fs::path dir = scratch();
  write(dir / "ranges.csv",
        "# t,agent,kind,peer,range,sigma\n"
        "0.5,1,agent,2,10.0,0.1\n"   // taken
        "0.7,1,anchor,0,5.0,0.1\n"   // taken
        "0.6,1,anchor,0,5.0,0.1\n"   // back in time
        "a row of nothing\n"          // not a row
        "1.0,2,agent,1,4.0,0.1\n"    // agent 2's, taken
        "1.1,3,agent,7,4.0,0.1\n"    // agents the swarm does not have
        "1.2,1,anchor,9,4.0,0.1\n"   // an anchor it does not have
        "2.0,1,anchor,0,-1,0.1\n");  // impossible
  const auto r = agent::checkInputs(
      parse(dir, R"({"source": "trajectory", "trajectory": ")" + kitti06() + R"(/poses.txt"})", R"({"source": "csv", "csv": ")" + (dir / "ranges.csv").string() + "\"}"));
  EXPECT_FALSE(r.start_fails);
  EXPECT_TRUE(has(r.text, "ranges.csv: 8 rows, 5 ranges over 0.7 s (3 to peers, 2 to anchors)\n")) << r.text;
  EXPECT_TRUE(has(r.text, "a start rejects 3 rows: 1 not a row of the log, 1 no possible range, 1 back in time"))
      << r.text;
  EXPECT_TRUE(has(r.text, "rows measured by agent 2, not this one")) << r.text;
  EXPECT_TRUE(has(r.text, "agent 3 not in the swarm")) << r.text;
  EXPECT_TRUE(has(r.text, "peer 7 not in the swarm")) << r.text;
  EXPECT_TRUE(has(r.text, "anchor 9 not in the swarm")) << r.text;
}

TEST(AgentInputs, TheScenarioIsBuiltFromWhatTheConfigurationRead) {
  // A start (and --check) takes the ground truth and the VO poses that the
  // configuration read and checked: a file replaced or removed after that
  // changes nothing, so a configuration found valid cannot fail its start.
  const std::string data = test::sourceDir() + "/data/kitti00";
  const fs::path dir = scratch();
  const vo::Trajectory gt = vo::readAny(data + "/00.txt", data + "/times.txt");
  vo::Trajectory head(gt.begin(), gt.begin() + 400);
  vo::writeKitti((dir / "gt.txt").string(), head);
  vo::Trajectory vo_poses = head;
  for (auto& p : vo_poses) p.S_W_C = fusion::Sim3d(p.S_W_C.quat(), 0.5 * p.S_W_C.translation(), 0.0);
  vo::writeTum((dir / "vo.tum").string(), vo_poses);
  write(dir / "agent.json", R"({"agent_id": 2, "output_dir": ")" + (dir / "out").string() + R"(",
    "scenario": {"gt": ")" + (dir / "gt.txt").string() + R"(", "agents": 2, "seed": 3,
                 "vo_trajectory": ")" + (dir / "vo.tum").string() + R"("}})");
  const auto cfg = agent::parseAgentConfig((dir / "agent.json").string());
  ASSERT_TRUE(cfg.scenario_gt && cfg.scenario.vo_poses);
  // The scenario from the files as they are now, read again.
  agent::AgentConfig bare = cfg;
  bare.scenario_gt.reset();
  bare.scenario.vo_poses.reset();
  const auto sc = agent::buildScenario(*agent::scenarioTruth(bare), bare.scenario);
  const auto before = agent::checkInputs(cfg);
  fs::remove(dir / "gt.txt");
  vo::writeTum((dir / "vo.tum").string(), vo::Trajectory(head.begin(), head.begin() + 10));  // now too short
  const auto after = agent::checkInputs(cfg);
  std::cout << "seed 3\n" << after.text;
  EXPECT_FALSE(after.start_fails);
  EXPECT_EQ(after.text, before.text);
  EXPECT_TRUE(has(after.text, "400 poses")) << after.text;
  ASSERT_TRUE(after.setups && after.setups->size() == 2u);
  // The same scenario as one built from the files as they were.
  const auto again = agent::buildScenario(*agent::scenarioTruth(cfg), cfg.scenario);
  ASSERT_EQ(again.events.size(), sc.events.size());
  for (std::size_t i = 0; i < sc.events.size(); ++i) {
    EXPECT_EQ(again.events[i].t, sc.events[i].t);
    if (sc.events[i].kind == agent::Event::Kind::kKeyframe) {
      EXPECT_TRUE(again.events[i].kf.S_L_Ck.matrix().isApprox(sc.events[i].kf.S_L_Ck.matrix(), 1e-12)) << i;
    }
  }
  // A configuration made in code, without them, reads the files (gone now).
  EXPECT_THROW(agent::scenarioTruth(bare), std::runtime_error);

  // The odometry source "trajectory" alike.
  vo::writeTum((dir / "own.tum").string(), vo_poses);
  const auto own = parse(dir, R"({"source": "trajectory", "trajectory": ")" + (dir / "own.tum").string() + "\"}",
                         R"({"source": "none"})");
  const std::string counted = agent::checkInputs(own).text;
  fs::remove(dir / "own.tum");
  EXPECT_EQ(agent::checkInputs(own).text, counted);
  EXPECT_TRUE(has(counted, "400 poses")) << counted;
}

TEST(ServiceCheck, SaysWhatTheUnitsSandboxKeepsOutOfReach) {
  // The sandbox of covor-agent.service (DynamicUser, ProtectHome, PrivateTmp,
  // ProtectSystem=strict, StateDirectory), with its directories in a scratch
  // directory: each path out of reach is named with its reason, and only those.
  const fs::path d = scratch();
  using A = agent::ServiceSandbox::Access;
  agent::ServiceSandbox box;
  box.rules = {{"/", A::kReadOnly, "ProtectSystem=strict"},
               {(d / "home").string(), A::kHidden, "ProtectHome=yes"},
               {(d / "tmp").string(), A::kPrivateTmp, "PrivateTmp=yes"},
               {(d / "state").string(), A::kOwn, "StateDirectory=covor"}};
  for (const char* sub : {"home/u", "tmp", "etc", "locked", "dev", "state/out"}) fs::create_directories(d / sub);
  auto file = [&](const std::string& rel, fs::perms mode) {
    write(d / rel, "x\n");
    fs::permissions(d / rel, mode);
    return (d / rel).string();
  };
  using P = fs::perms;
  const P r644 = P::owner_read | P::owner_write | P::group_read | P::others_read;
  const std::string hidden = file("home/u/gt.txt", r644), in_tmp = file("tmp/ranges.csv", r644),
                    ok = file("etc/agent.json", r644), key = file("etc/agent.key", P::owner_read | P::owner_write),
                    behind = file("locked/poses.txt", r644);
  fs::permissions(d / "locked", P::owner_all);
  fs::create_symlink(hidden, d / "etc" / "link.txt");
  const std::string tty = file("dev/ttyUWB", P::owner_read | P::owner_write | P::group_read | P::group_write);
  using Need = agent::ServicePath::Need;
  std::vector<agent::ServicePath> paths = {
      {"configuration", ok, Need::kRead},
      {"/scenario/gt", hidden, Need::kRead},
      {"/scenario/times", (d / "etc" / "link.txt").string(), Need::kRead},
      {"/ranging/csv", in_tmp, Need::kRead},
      {"/dds_security/private_key", key, Need::kRead},
      {"/odometry/trajectory", behind, Need::kRead},
      {"/output_dir", (d / "state" / "out").string(), Need::kWriteDir},
      {"/journal/path", (d / "var").string(), Need::kWriteDir},
      {"/journal/path", (d / "tmp" / "out").string(), Need::kWriteDir},
      {"/ranging/device", (d / "dev" / "gone").string(), Need::kReadWrite},  // not there: the others say so
  };
  const auto problems = agent::serviceProblems(paths, box);
  for (const auto& p : problems) std::cout << p << "\n";
  auto named = [&](const std::string& what, const std::string& why) {
    for (const auto& p : problems)
      if (p.rfind(what + " ", 0) == 0 && has(p, why)) return true;
    return false;
  };
  EXPECT_TRUE(named("/scenario/gt", "which the service does not see (ProtectHome=yes)"));
  EXPECT_TRUE(named("/scenario/times", "which the service does not see (ProtectHome=yes)"));  // through the link
  EXPECT_TRUE(named("/ranging/csv", "(PrivateTmp=yes): it does not see this file"));
  EXPECT_TRUE(named("/dds_security/private_key", "may not read it (mode 600") &&
              named("/dds_security/private_key", "LoadCredential="));
  EXPECT_TRUE(named("/odometry/trajectory", "the directory " + (d / "locked").string() + " (mode 700"));
  EXPECT_TRUE(named("/journal/path", "read-only for the service (ProtectSystem=strict)"));
  EXPECT_TRUE(named("/journal/path", "what it writes there is gone when it stops"));
  EXPECT_EQ(problems.size(), 7u);  // not the configuration, the state directory or the missing device

  // A device is read and written: in a supplementary group with rw, it is in
  // reach; otherwise not.
  const std::vector<agent::ServicePath> dev = {{"/ranging/device", tty, Need::kReadWrite}};
  EXPECT_TRUE(has(agent::serviceProblems(dev, box).at(0), "may not read and write it (mode 660"));
  const struct group* dialout = ::getgrnam("dialout");  // single-threaded here
  if (dialout && ::chown(tty.c_str(), static_cast<uid_t>(-1), dialout->gr_gid) == 0) {
    EXPECT_TRUE(agent::serviceProblems(dev, box).empty()) << agent::serviceProblems(dev, box).at(0);
  }

  // A file with an ACL is judged by it: one that grants only another user
  // leaves it out of reach, one that grants a group of the service's lets it.
  {
    const std::string acl_file = file("etc/acl.key", P::owner_read | P::owner_write);
    // POSIX ACL xattr: version 2, then (tag, perm, id) entries sorted by tag:
    // user::rw-, user:12345:r--, group::---, mask::r--, other::---.
    std::vector<std::uint8_t> acl = {2, 0, 0, 0};
    auto entry = [&](std::uint16_t tag, std::uint16_t perm, std::uint32_t id) {
      for (int i = 0; i < 2; ++i) acl.push_back(static_cast<std::uint8_t>(tag >> (8 * i)));
      for (int i = 0; i < 2; ++i) acl.push_back(static_cast<std::uint8_t>(perm >> (8 * i)));
      for (int i = 0; i < 4; ++i) acl.push_back(static_cast<std::uint8_t>(id >> (8 * i)));
    };
    entry(0x01, 6, 0xffffffffu);
    entry(0x02, 4, 12345);
    entry(0x04, 0, 0xffffffffu);
    const std::vector<std::uint8_t> head = acl;
    entry(0x10, 4, 0xffffffffu);
    entry(0x20, 0, 0xffffffffu);
    const std::vector<agent::ServicePath> acl_key = {{"/dds_security/private_key", acl_file, Need::kRead}};
    if (::setxattr(acl_file.c_str(), "system.posix_acl_access", acl.data(), acl.size(), 0) == 0) {
      const auto p = agent::serviceProblems(acl_key, box);
      ASSERT_EQ(p.size(), 1u);
      EXPECT_TRUE(has(p[0], "; nor does its ACL let it (getfacl " + acl_file + ")")) << p[0];
      // group:dialout:r-- (under the mask r--): in reach.
      const struct group* dialout_group = ::getgrnam("dialout");  // single-threaded here
      if (dialout_group) {
        acl = head;
        entry(0x08, 4, dialout_group->gr_gid);
        entry(0x10, 4, 0xffffffffu);
        entry(0x20, 0, 0xffffffffu);
        ASSERT_EQ(::setxattr(acl_file.c_str(), "system.posix_acl_access", acl.data(), acl.size(), 0), 0);
        EXPECT_TRUE(agent::serviceProblems(acl_key, box).empty()) << agent::serviceProblems(acl_key, box).at(0);
        // The same entry masked to nothing: out of reach again.
        acl = head;
        entry(0x08, 4, dialout_group->gr_gid);
        entry(0x10, 0, 0xffffffffu);
        entry(0x20, 0, 0xffffffffu);
        ASSERT_EQ(::setxattr(acl_file.c_str(), "system.posix_acl_access", acl.data(), acl.size(), 0), 0);
        EXPECT_EQ(agent::serviceProblems(acl_key, box).size(), 1u);
      }
    } else {
      std::cout << "no POSIX ACLs on " << d << " (errno " << errno << "): the ACL case not run\n";
    }
  }

  // A relative path starts where the service runs (/), not here.
  const fs::path here = fs::current_path();
  fs::current_path(d);
  const std::vector<agent::ServicePath> rel = {{"/scenario/gt", "etc/agent.json", Need::kRead},
                                               {"/output_dir", "state/out", Need::kWriteDir}};
  const auto from_root = agent::serviceProblems(rel, box);
  agent::ServiceSandbox box_here = box;
  box_here.working_dir = d.string();
  const auto from_here = agent::serviceProblems(rel, box_here);
  fs::current_path(here);
  ASSERT_EQ(from_root.size(), 2u);
  EXPECT_TRUE(has(from_root[0], "relative, so the service (in /) takes /etc/agent.json; there is no such file"))
      << from_root[0];
  EXPECT_TRUE(has(from_root[1], "takes /state/out; read-only for the service")) << from_root[1];
  EXPECT_TRUE(from_here.empty()) << from_here.at(0);

  // What a configuration names: its file, the recorded inputs and the outputs.
  write(d / "vo.tum", "0 0 0 0 0 0 0 1\n1 0 0 1 0 0 0 1\n");
  write(d / "ranges.csv", "0.1,1,anchor,0,5,0.1\n");
  const auto cfg = parse(d, R"({"source": "trajectory", "trajectory": ")" + (d / "vo.tum").string() + "\"}",
                         R"({"source": "csv", "csv": ")" + (d / "ranges.csv").string() + "\"}");
  std::set<std::string> whats;
  for (const auto& p : agent::servicePaths(cfg, (d / "agent.json").string())) whats.insert(p.what);
  EXPECT_EQ(whats, (std::set<std::string>{"configuration", "/odometry/trajectory", "/ranging/csv", "/output_dir"}));
  // And a Cyclone configuration given as a file (the pose output's, here).
  write(d / "cyclone.xml", "<CycloneDDS/>\n");
  write(d / "pose.json", R"({"agent_id": 1, "output_dir": ")" + (d / "out").string() + R"(",
    "scenario": {"gt": ")" + test::sourceDir() + R"(/data/kitti00/00.txt", "agents": 4},
    "pose_output": {"domain_id": 5, "dds_config": "file://)" + (d / "cyclone.xml").string() + R"("}})");
  const auto pose_cfg = agent::parseAgentConfig((d / "pose.json").string());
  bool listed = false;
  for (const auto& p : agent::servicePaths(pose_cfg, (d / "pose.json").string()))
    listed = listed || (p.what == "/pose_output/dds_config" && p.path == (d / "cyclone.xml").string());
  EXPECT_TRUE(listed);
  // Each file of the swarm's list (Cyclone's: file:// or a bare path), once,
  // though the pose output on its own domain takes the same list.
  write(d / "more.xml", "<CycloneDDS/>\n");
  write(d / "list.json", R"({"agent_id": 1, "output_dir": ")" + (d / "out").string() + R"(",
    "dds_config": "file://)" + (d / "cyclone.xml").string() + ",<CycloneDDS/>, " + (d / "more.xml").string() + R"(",
    "scenario": {"gt": ")" + test::sourceDir() + R"(/data/kitti00/00.txt", "agents": 4},
    "pose_output": {"domain_id": 5}})");
  std::vector<std::string> files;
  for (const auto& p : agent::servicePaths(agent::parseAgentConfig((d / "list.json").string()),
                                           (d / "list.json").string()))
    if (p.what == "/dds_config") files.push_back(p.path);
  EXPECT_EQ(files, (std::vector<std::string>{(d / "cyclone.xml").string(), (d / "more.xml").string()}));
  // The trace file Cyclone writes when a configuration traces: by default
  // cyclonedds.log in the working directory, which is / for the service, read-only.
  // The path that the service check judges for a configuration's trace file.
  auto tracePath = [&](const std::string& name, const std::string& tracing) {
    write(d / name, R"({"agent_id": 1, "output_dir": ")" + (d / "out").string() +
                        R"(", "dds_config": "<CycloneDDS><Domain id='any'><Tracing><Verbosity>fine</Verbosity>)" +
                        tracing + R"(</Tracing></Domain></CycloneDDS>", "scenario": {"gt": ")" + test::sourceDir() +
                        R"(/data/kitti00/00.txt", "agents": 4}})");
    const auto service_paths = agent::servicePaths(agent::parseAgentConfig((d / name).string()), (d / name).string());
    const auto it = std::find_if(service_paths.begin(), service_paths.end(),
                                 [](const auto& p) { return p.what == "/dds_config (Tracing/OutputFile)"; });
    return it == service_paths.end() ? std::optional<agent::ServicePath>() : std::optional<agent::ServicePath>(*it);
  };
  const auto traced = tracePath("trace.json", "");
  ASSERT_TRUE(traced);
  EXPECT_EQ(traced->path, ".");
  EXPECT_EQ(traced->need, Need::kWriteDir);
  bool said = false;
  for (const auto& line : agent::serviceProblems({*traced}, agent::ServiceSandbox{})) {
    std::cout << line << "\n";
    said = said || has(line, "/dds_config (Tracing/OutputFile) .: relative, so the service (in /) takes /; read-only");
  }
  EXPECT_TRUE(said);
  // A name that Cyclone makes from variables (a new file at each start): its
  // directory, which the service must be able to write in.
  const auto pid_traced = tracePath("pid_trace.json", "<OutputFile>/var/log/covor/dds.${CYCLONEDDS_PID}.log</OutputFile>");
  ASSERT_TRUE(pid_traced);
  EXPECT_EQ(pid_traced->path, "/var/log/covor");
  EXPECT_EQ(pid_traced->need, Need::kWriteDir);
}

namespace {
// The shipped unit (config/covor-agent.service.in) with its @…@ filled in.
std::string shippedUnit(const std::string& config) {
  std::ifstream in(test::sourceDir() + "/config/covor-agent.service.in");
  std::ostringstream s;
  s << in.rdbuf();
  std::string text = s.str();
  for (const auto& [key, value] : {std::pair<std::string, std::string>{"@COVOR_AGENT_BIN@", "/usr/bin/covor-agent"},
                                   {"@COVOR_AGENT_CONFIG@", config},
                                   {"@CMAKE_INSTALL_FULL_DATADIR@", "/usr/share"}})
    for (auto at = text.find(key); at != std::string::npos; at = text.find(key)) text.replace(at, key.size(), value);
  return text;
}

std::string joined(const std::vector<std::string>& lines) {
  std::string s;
  for (const auto& l : lines) s += l + "\n";
  return s;
}
}  // namespace

TEST(ServiceUnit, IsReadAsSystemdLoadsIt) {
  // A unit in the later directory of the load path, drop-ins in both: the
  // more specific drop-in directory, then the earlier directory, gives a name;
  // a drop-in linked to /dev/null masks its name; they apply by name.
  const fs::path d = scratch();
  const fs::path etc = d / "etc", lib = d / "lib";
  for (const char* sub : {"etc/covor-agent.service.d", "etc/covor-.service.d", "lib/covor-agent.service.d",
                          "lib/service.d"})
    fs::create_directories(d / sub);
  write(lib / "covor-agent.service", "[Unit]\nDescription=x\nUser=ignored\n# a comment\n[Service]\n"
                                     "ExecStart=/usr/bin/covor-agent \\\n  --config \"/etc/covor/my agent.json\"\n"
                                     "User = covor\n; another comment\nReadWritePaths=/a /b\n");
  write(lib / "covor-agent.service.d/10-rw.conf", "[Service]\nReadWritePaths=/lib-10\n");
  write(etc / "covor-agent.service.d/10-rw.conf", "[Service]\nReadWritePaths=\nReadWritePaths=/etc-10\n");
  write(etc / "covor-.service.d/20-groups.conf", "[Service]\nSupplementaryGroups=video\n");
  write(lib / "service.d/05-all.conf", "[Service]\nPrivateTmp=yes\n");
  write(lib / "covor-agent.service.d/30-gone.conf", "[Service]\nUser=gone\n");
  fs::create_symlink("/dev/null", etc / "covor-agent.service.d/30-gone.conf");
  write(etc / "covor-agent.service.d/40-other.txt", "[Service]\nUser=not-a-conf\n");
  // One name in the earlier directory's prefix drop-ins and the later one's
  // own: the earlier directory gives it; in service.d/ of the earlier
  // directory and the later one's own: the unit's own gives it (as
  // systemd 252's DropInPaths has them, tests/deployment_drill.sh).
  fs::create_directories(etc / "service.d");
  write(etc / "covor-.service.d/50-a.conf", "[Service]\nReadOnlyPaths=/etc-prefix\n");
  write(lib / "covor-agent.service.d/50-a.conf", "[Service]\nReadOnlyPaths=/lib-own\n");
  write(etc / "service.d/60-b.conf", "[Service]\nReadOnlyPaths=/etc-type\n");
  write(lib / "covor-agent.service.d/60-b.conf", "[Service]\nReadOnlyPaths=/lib-own-b\n");
  const auto r = agent::loadServiceUnit("covor-agent.service", {etc.string(), lib.string()});
  ASSERT_EQ(r.outcome, agent::UnitLookup::Outcome::kFound);
  const auto& u = r.unit;
  EXPECT_EQ(u.files, (std::vector<std::string>{(lib / "covor-agent.service").string(),
                                               (lib / "service.d/05-all.conf").string(),
                                               (etc / "covor-agent.service.d/10-rw.conf").string(),
                                               (etc / "covor-.service.d/20-groups.conf").string(),
                                               (etc / "covor-.service.d/50-a.conf").string(),
                                               (lib / "covor-agent.service.d/60-b.conf").string()}));
  ASSERT_TRUE(u.last("User"));
  EXPECT_EQ(u.last("User")->value, "covor");  // [Unit]'s is not the service's; the masked one is gone
  EXPECT_EQ(u.last("User")->line, 8);
  ASSERT_EQ(u.list("ReadWritePaths").size(), 1u);  // the empty assignment reset the unit's
  EXPECT_EQ(u.list("ReadWritePaths")[0].value, "/etc-10");
  EXPECT_EQ(agent::unitConfigPath(u), std::optional<std::string>("/etc/covor/my agent.json"));
  // Masked: the unit file linked to /dev/null in the earlier directory.
  fs::create_symlink("/dev/null", etc / "covor-agent.service");
  const auto masked = agent::loadServiceUnit("covor-agent.service", {etc.string(), lib.string()});
  EXPECT_EQ(masked.outcome, agent::UnitLookup::Outcome::kMasked);
  EXPECT_EQ(masked.masked_by, (etc / "covor-agent.service").string());
  EXPECT_EQ(agent::loadServiceUnit("other.service", {etc.string(), lib.string()}).outcome,
            agent::UnitLookup::Outcome::kNotFound);

  EXPECT_EQ(agent::unitWords(R"(a "b c" 'd e'f g\ h)"), (std::vector<std::string>{"a", "b c", "d ef", "g h"}));
  EXPECT_EQ(agent::unitBool("On"), std::optional<bool>(true));
  EXPECT_EQ(agent::unitBool("0"), std::optional<bool>(false));
  EXPECT_EQ(agent::unitBool("maybe"), std::nullopt);
  EXPECT_EQ(agent::unitWordFields(R"(-/a\:b:/c:rbind "/d:e" /f)"),
            (std::vector<std::vector<std::string>>{{"-/a:b", "/c", "rbind"}, {"/d:e"}, {"/f"}}));
}

TEST(ServiceUnit, SpecifiersResolveAsTheSystemManagerHasThem) {
  agent::ServiceUnit u;
  u.name = "covor-agent@rover\\x2d1-front.service";  // an instance "rover\x2d1-front"
  u.files = {"/lib/systemd/system/covor-agent@.service"};
  auto r = [&](const std::string& v) { return agent::resolveSpecifiers(v, u); };
  EXPECT_EQ(r("%S/%N/100%%"), std::optional<std::string>("/var/lib/covor-agent@rover\\x2d1-front/100%"));
  EXPECT_EQ(r("%p|%P|%i|%I|%j|%J|%f"),
            std::optional<std::string>("covor-agent|covor/agent|rover\\x2d1-front|rover-1/front|agent|agent|/rover-1/front"));
  // The manager's user, not User=: root's.
  EXPECT_EQ(r("%h/%u/%U/%g/%G"), std::optional<std::string>("/root/root/0/root/0"));
  EXPECT_EQ(r("%d/key"), std::optional<std::string>("/run/credentials/covor-agent@rover\\x2d1-front.service/key"));
  EXPECT_EQ(r("%Y|%y"), std::optional<std::string>("/lib/systemd/system|/lib/systemd/system/covor-agent@.service"));
  // The host's values: unknown until filled in.
  EXPECT_EQ(r("/srv/%H"), std::nullopt);
  EXPECT_EQ(r("%o"), std::nullopt);
  u.host.known = true;
  u.host.hostname = "rover1.swarm.lan";
  u.host.machine_id = "0123456789abcdef0123456789abcdef";
  u.host.os_release = {{"ID", "debian"}, {"VERSION_ID", "12"}};
  EXPECT_EQ(r("/srv/%H/%l/%q/%m/%o%w%W"),
            std::optional<std::string>("/srv/rover1.swarm.lan/rover1/rover1/0123456789abcdef0123456789abcdef/debian12"));
  EXPECT_EQ(r("%s"), std::nullopt);  // root's shell: a host value
  u.host.root_shell = "/bin/bash";
  EXPECT_EQ(r("%s"), std::optional<std::string>("/bin/bash"));
  EXPECT_EQ(r("%Z"), std::nullopt);
  EXPECT_EQ(r("x%"), std::nullopt);
  // This host's values are read.
  const agent::SpecifierHost here = agent::hostSpecifiers();
  EXPECT_TRUE(here.known);
  EXPECT_FALSE(here.hostname.empty());
  EXPECT_FALSE(here.kernel_release.empty());
  EXPECT_EQ(here.boot_id.size(), 32u) << here.boot_id;
  EXPECT_EQ(here.root_shell.front(), '/') << here.root_shell;
}

TEST(ServiceUnit, TheCommandGetsTheUnitsEnvironment) {
  // EnvironmentFile= as systemd.exec(5) parses it.
  const auto parsed = agent::parseEnvironmentFile(
      "# a comment\n; another\nA=plain value  \nB = 'single $x \\n'\nC=\"double \\\" \\$ \\q\"\n"
      "D=con\\\ntinued\nnot an assignment\n1BAD=x\nE=x\"y\"  # kept\nF='multi\nline'\nG=\n"
      "# a comment continued \\\nH=in the comment\n");
  const std::vector<std::pair<std::string, std::string>> want = {
      {"A", "plain value"}, {"B", "single $x \\n"},   {"C", "double \" $ \\q"}, {"D", "continued"},
      {"E", "x\"y\"  # kept"}, {"F", "multi\nline"}, {"G", ""}};
  EXPECT_EQ(parsed, want);

  // The substitution of systemd.service(5)'s example.
  std::vector<std::string> unset;
  const std::map<std::string, std::string> env = {{"ONE", "one"}, {"TWO", "two two"}};
  EXPECT_EQ(agent::expandCommand({"echo", "$ONE", "$TWO", "${TWO}", "a${ONE}b", "$$HOME", "$NONE", "${GONE}x"}, env,
                                 unset),
            (std::vector<std::string>{"echo", "one", "two", "two", "two two", "aoneb", "$HOME", "x"}));
  EXPECT_EQ(unset, (std::vector<std::string>{"NONE", "GONE"}));

  // A unit whose ExecStart= names its configuration through the environment:
  // EnvironmentFile= wins over Environment=, the manager sets $STATE_DIRECTORY.
  const fs::path d = scratch();
  write(d / "covor.env", "COVOR_CONFIG=" + (d / "from-file.json").string() + "\n");
  agent::ServiceUnit u;
  u.name = "covor-agent.service";
  agent::parseUnitText("[Service]\nDynamicUser=yes\nStateDirectory=covor\nEnvironment=COVOR_CONFIG=/etc/covor/env.json "
                       "\"ARGS=--epoch 0\"\nEnvironmentFile=" + (d / "covor.env").string() +
                           "\nEnvironmentFile=-/no/such/file\nExecStart=/usr/bin/covor-agent --config ${COVOR_CONFIG} "
                           "$ARGS\n",
                       "covor-agent.service", u);
  const auto e = agent::unitEnvironment(u);
  EXPECT_EQ(e.vars.at("STATE_DIRECTORY"), "/var/lib/covor");
  EXPECT_EQ(e.vars.at("USER"), "covor-agent");
  EXPECT_EQ(e.vars.at("ARGS"), "--epoch 0");
  EXPECT_TRUE(e.problems.empty()) << joined(e.problems);
  EXPECT_EQ(agent::unitConfigPath(u), std::optional<std::string>((d / "from-file.json").string()));
  EXPECT_TRUE(agent::sandboxOf(u).notes.empty()) << joined(agent::sandboxOf(u).notes);
  // A variable the unit does not set is named; a missing file without "-"
  // fails every start.
  agent::parseUnitText("[Service]\nExecStart=\nExecStart=/usr/bin/covor-agent --config ${STATE_DIRECTORY}/a.json "
                       "$EXTRA\nEnvironmentFile=/no/such/covor.env\n",
                       "override.conf", u);
  EXPECT_EQ(agent::unitConfigPath(u), std::optional<std::string>("/var/lib/covor/a.json"));
  const auto b = agent::sandboxOf(u);
  ASSERT_EQ(b.notes.size(), 1u) << joined(b.notes);
  EXPECT_TRUE(has(b.notes[0], "$EXTRA in ExecStart= (override.conf): the unit does not set it")) << b.notes[0];
  ASSERT_EQ(b.problems.size(), 1u) << joined(b.problems);
  EXPECT_TRUE(has(b.problems[0], "EnvironmentFile=/no/such/covor.env in override.conf: there is no such file: every "
                                 "start fails"))
      << b.problems[0];
  // ExecStartPre= may write it: then it is named, not a failed start.
  agent::parseUnitText("[Service]\nExecStartPre=/usr/local/bin/make-env\n", "pre.conf", u);
  const auto pre = agent::unitEnvironment(u);
  EXPECT_TRUE(pre.problems.empty()) << joined(pre.problems);
  ASSERT_EQ(pre.ignored.size(), 1u) << joined(pre.ignored);
  EXPECT_TRUE(has(pre.ignored[0], "an ExecStartPre= may write it")) << pre.ignored[0];
  // A device is not read here (it could be read for ever), and named.
  agent::parseUnitText("[Service]\nEnvironmentFile=\nEnvironmentFile=/dev/zero\n", "zero.conf", u);
  const auto zero = agent::unitEnvironment(u);
  EXPECT_TRUE(zero.problems.empty()) << joined(zero.problems);
  ASSERT_EQ(zero.ignored.size(), 1u) << joined(zero.ignored);
  EXPECT_TRUE(has(zero.ignored[0], "EnvironmentFile=/dev/zero in zero.conf (not a regular file: not read here)"))
      << zero.ignored[0];
}

TEST(ServiceCheck, TheShippedUnitIsTheSandboxAssumedWithoutOne) {
  // --check judges a configuration with ServiceSandbox{} when no unit is
  // installed: that must be what the shipped unit sets up.
  agent::ServiceUnit u;
  u.name = "covor-agent.service";
  agent::parseUnitText(shippedUnit("/etc/covor/agent.json"), "covor-agent.service", u);
  const agent::ServiceSandbox b = agent::sandboxOf(u), assumed;
  auto text = [](const agent::ServiceSandbox& x) {
    std::set<std::string> s;
    for (const auto& r : x.rules) s.insert(r.path + " " + std::to_string(static_cast<int>(r.access)) + " " + r.why);
    return s;
  };
  EXPECT_EQ(text(b), text(assumed));
  EXPECT_EQ(b.groups, assumed.groups);
  EXPECT_EQ(b.working_dir, "/");
  EXPECT_TRUE(b.not_judged.empty() && b.problems.empty() && b.credentials.empty());
  if (!::getpwnam("covor-agent")) {  // single-threaded here
    EXPECT_EQ(b.user, agent::ServiceSandbox::User::kDynamic);
  }
  EXPECT_EQ(agent::unitConfigPath(u), std::optional<std::string>("/etc/covor/agent.json"));
}

TEST(ServiceCheck, DropInsChangeWhatTheServiceReaches) {
  // The shipped unit on a scratch load path, then drop-ins as `systemctl edit`
  // writes them: --check's service lines follow each one. The scratch
  // directory must be where the unit's sandbox does not hide it or give the
  // service its own (not /tmp or /home): /var/lib/covor-test.
  const fs::path d = fs::path("/var/lib/covor-test") / "DropInsChangeWhatTheServiceReaches";
  std::error_code ec;
  fs::remove_all(d, ec);
  if (!fs::create_directories(d, ec) || ec) GTEST_SKIP() << "cannot make " << d << ": " << ec.message();
  const fs::path etc = d / "etc", lib = d / "lib", data = d / "data";
  for (const fs::path& p : {etc / "covor-agent.service.d", lib, data}) fs::create_directories(p);
  fs::permissions(data, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                            fs::perms::others_read | fs::perms::others_exec);
  write(d / "gt.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n");
  const std::string kitti = test::sourceDir() + "/data/kitti00";
  fs::copy_file(kitti + "/00.txt", d / "00.txt");
  const std::string conf = (d / "agent.json").string();
  write(conf, R"({"agent_id": 1, "output_dir": ")" + (data / "out").string() + R"(",
    "scenario": {"gt": ")" + (d / "00.txt").string() + R"(", "agents": 4}})");
  const auto cfg = agent::parseAgentConfig(conf);
  agent::ServiceSetup setup;
  setup.unit_path = {etc.string(), lib.string()};
  setup.installed_config = conf;
  setup.installed_unit = (lib / "covor-agent.service").string();
  auto report = [&] {
    const auto r = agent::serviceReport(cfg, conf, setup);
    std::cout << r.text;
    return r;
  };
  // Not installed: judged as shipped.
  auto r = report();
  EXPECT_TRUE(has(r.text, "is not installed (not on systemd's unit path)")) << r.text;
  EXPECT_TRUE(has(r.text, "cannot use /output_dir " + (data / "out").string() +
                              ": read-only for the service (ProtectSystem=strict): it writes only in /var/lib/covor "
                              "(StateDirectory=covor)"))
      << r.text;
  // Installed where systemd does not look.
  setup.unit_path = {etc.string()};
  write(lib / "covor-agent.service", shippedUnit(conf));
  r = report();
  EXPECT_TRUE(has(r.text, "is installed as " + setup.installed_unit + ", which is not on systemd's unit path"));
  // On the path, with a drop-in that lets it write in data/: the mode bits
  // (root's 755) still do not.
  setup.unit_path = {etc.string(), lib.string()};
  const fs::path over = etc / "covor-agent.service.d/override.conf";
  write(over, "[Service]\nReadWritePaths=" + data.string() + "\n");
  r = report();
  EXPECT_TRUE(has(r.text, "as systemd loads it: " + setup.installed_unit + "; drop-ins " + over.string())) << r.text;
  EXPECT_TRUE(has(r.text, "cannot use /output_dir " + (data / "out").string() + ": the service's dynamic user may not "
                          "write in " + data.string() + " (mode 755"))
      << r.text;
  EXPECT_FALSE(r.start_fails);
  fs::permissions(data, fs::perms::all);
  r = report();
  EXPECT_TRUE(has(r.text, "reaches every file this configuration names")) << r.text;
  // ExecStart= replaced with another configuration: this one is not the unit's,
  // and that one is not there.
  write(over, "[Service]\nExecStart=\nExecStart=/usr/bin/covor-agent -c /etc/covor/other.json\n");
  r = report();
  EXPECT_TRUE(has(r.text, "runs covor-agent --config /etc/covor/other.json (its ExecStart=), not this file")) << r.text;
  EXPECT_TRUE(has(r.text, "runs covor-agent --config '/etc/covor/other.json' (its ExecStart=, as systemd substitutes "
                          "it), and there is no such file: every start fails"))
      << r.text;
  EXPECT_TRUE(r.start_fails);
  EXPECT_FALSE(has(r.text, "reaches"));
  // Through an EnvironmentFile= whose value keeps what follows its quotes
  // (systemd passes "…/agent.json# note" too: tests/deployment_drill.sh).
  write(d / "covor.env", "COVOR_CONFIG='" + conf + "'  # note\n");
  write(over, "[Service]\nEnvironmentFile=" + (d / "covor.env").string() +
                  "\nExecStart=\nExecStart=/usr/bin/covor-agent --config ${COVOR_CONFIG}\n");
  r = report();
  EXPECT_TRUE(has(r.text, "runs covor-agent --config '" + conf + "# note' (its ExecStart=, as systemd substitutes it), "
                          "and there is no such file"))
      << r.text;
  write(d / "covor.env", "COVOR_CONFIG='" + conf + "'\n");
  r = report();
  EXPECT_TRUE(has(r.text, "; environment " + (d / "covor.env").string())) << r.text;
  EXPECT_TRUE(has(r.text, "cannot use /output_dir")) << r.text;  // judged: this is the unit's configuration
  EXPECT_FALSE(has(r.text, "no such file")) << r.text;
  // A static user: its own files are in reach, others' by their modes.
  write(over, "[Service]\nDynamicUser=no\nUser=nobody\nProtectSystem=full\nProtectHome=no\nPrivateTmp=no\n"
              "BindPaths=/srv:/mnt\n");
  fs::permissions(d / "gt.txt", fs::perms::owner_read | fs::perms::owner_write);
  agent::ServicePath gt{"/scenario/gt", (d / "gt.txt").string(), agent::ServicePath::Need::kRead};
  agent::ServiceUnit u = agent::loadServiceUnit("covor-agent.service", setup.unit_path).unit;
  const agent::ServiceSandbox nobody = agent::sandboxOf(u);
  if (::getpwnam("nobody")) {
    ASSERT_EQ(nobody.user, agent::ServiceSandbox::User::kStatic);
    const auto p = agent::serviceProblems({gt}, nobody);
    ASSERT_EQ(p.size(), 1u);
    EXPECT_TRUE(has(p[0], "the service's user nobody may not read it (mode 600, owner root")) << p[0];
    EXPECT_TRUE(nobody.not_judged.empty()) << joined(nobody.not_judged);
    ASSERT_EQ(nobody.binds.size(), 1u);
    EXPECT_EQ(nobody.binds[0].source + " " + nobody.binds[0].dest, "/srv /mnt");
    // With DynamicUser=no, ProtectSystem=full leaves the state directory's
    // parent to the modes: /var/lib is root's.
    bool etc_ro = false;
    for (const auto& rule : nobody.rules) etc_ro = etc_ro || (rule.path == "/etc" && rule.why == "ProtectSystem=full");
    EXPECT_TRUE(etc_ro);
  }
  // Specifiers in User=, Group= and SupplementaryGroups= resolve: %u is the
  // manager's user (root), %g its group.
  write(over, "[Service]\nDynamicUser=no\nUser=%u\nGroup=%g\nSupplementaryGroups=%g\n");
  u = agent::loadServiceUnit("covor-agent.service", setup.unit_path).unit;
  const agent::ServiceSandbox by_specifier = agent::sandboxOf(u);
  EXPECT_TRUE(by_specifier.problems.empty()) << joined(by_specifier.problems);
  EXPECT_EQ(by_specifier.user, agent::ServiceSandbox::User::kRoot);
  // A numeric User= is a UID, with or without an entry.
  write(over, "[Service]\nDynamicUser=no\nUser=54321\n");
  u = agent::loadServiceUnit("covor-agent.service", setup.unit_path).unit;
  const agent::ServiceSandbox by_uid = agent::sandboxOf(u);
  EXPECT_TRUE(by_uid.problems.empty()) << joined(by_uid.problems);
  EXPECT_EQ(by_uid.user, agent::ServiceSandbox::User::kStatic);
  EXPECT_EQ(by_uid.uid, 54321u);
  write(over, "[Service]\nDynamicUser=no\nUser=no-such-user-here\n");
  r = report();
  EXPECT_TRUE(has(r.text, "User=no-such-user-here in " + over.string() + ": no such user on this host")) << r.text;
  EXPECT_TRUE(r.start_fails);
  // "+": full privileges, no sandbox.
  write(over, "[Service]\nExecStart=\nExecStart=+/usr/bin/covor-agent --config " + conf + "\n");
  u = agent::loadServiceUnit("covor-agent.service", setup.unit_path).unit;
  EXPECT_TRUE(agent::serviceProblems({gt, {"/output_dir", "/usr/x", agent::ServicePath::Need::kWriteDir}},
                                     agent::sandboxOf(u))
                  .empty());
  // DynamicUser=yes keeps ProtectSystem=strict and PrivateTmp, whatever a
  // drop-in says.
  write(over, "[Service]\nProtectSystem=no\nPrivateTmp=no\nProtectHome=no\n");
  u = agent::loadServiceUnit("covor-agent.service", setup.unit_path).unit;
  const auto kept = agent::serviceProblems({{"/output_dir", "/usr/x", agent::ServicePath::Need::kWriteDir},
                                            {"/ranging/csv", "/tmp/x.csv", agent::ServicePath::Need::kWriteDir},
                                            {"/output_dir", "/home/x", agent::ServicePath::Need::kWriteDir}},
                                           agent::sandboxOf(u));
  ASSERT_EQ(kept.size(), 3u) << joined(kept);
  EXPECT_TRUE(has(kept[0], "(ProtectSystem=strict)")) << kept[0];
  EXPECT_TRUE(has(kept[1], "(PrivateTmp=yes, implied by DynamicUser=yes)")) << kept[1];
  EXPECT_TRUE(has(kept[2], "read-only for the service (ProtectHome=read-only, implied by DynamicUser=yes)")) << kept[2];
  // Masked.
  fs::create_symlink("/dev/null", etc / "covor-agent.service");
  r = report();
  EXPECT_TRUE(has(r.text, "is masked (" + (etc / "covor-agent.service").string() + ")")) << r.text;
  EXPECT_TRUE(r.start_fails);
  fs::remove_all(d, ec);
  fs::remove(d.parent_path(), ec);  // /var/lib/covor-test, when no other run uses it
}

TEST(ServiceCheck, BindsShowTheHostsFilesWhereTheServiceLooks) {
  // ProtectHome=tmpfs with BindPaths= into it, as systemd.exec(5) suggests
  // for a service that needs one directory of a home: the host's file behind
  // the bind is judged; the rest of the home stays hidden, and so does a bind
  // under an inaccessible path.
  const fs::path d = scratch();
  fs::create_directories(d / "data");
  fs::create_directories(d / "ro");
  write(d / "data" / "gt.txt", "x\n");
  auto judge = [&](const std::string& service, const std::vector<agent::ServicePath>& paths) {
    agent::ServiceUnit u;
    u.name = "covor-agent.service";
    agent::parseUnitText(shippedUnit("/etc/covor/agent.json") + "\n[Service]\n" + service, "override.conf", u);
    return agent::serviceProblems(paths, agent::sandboxOf(u));
  };
  using Need = agent::ServicePath::Need;
  const std::string unit = "ProtectHome=tmpfs\nBindPaths=" + (d / "data").string() + ":/home/robot/data\n"
                           "BindReadOnlyPaths=-" + (d / "ro").string() + ":/srv/covor-ro:rbind\n"
                           "InaccessiblePaths=/mnt\nBindPaths=" + (d / "data").string() + ":/mnt/data\n";
  const auto p = judge(unit, {{"/scenario/gt", "/home/robot/data/gt.txt", Need::kRead},
                              {"/scenario/times", "/home/robot/times.txt", Need::kRead},
                              {"/output_dir", "/home/robot/data/out", Need::kWriteDir},
                              {"/journal/path", "/srv/covor-ro/out", Need::kWriteDir},
                              {"/odometry/trajectory", "/mnt/data/gt.txt", Need::kRead}});
  std::cout << joined(p);
  ASSERT_EQ(p.size(), 4u) << joined(p);
  EXPECT_TRUE(has(p[0], "/scenario/times /home/robot/times.txt: under /home, which the service does not see "
                        "(ProtectHome=tmpfs)"))
      << p[0];
  // The bind is writable, but the host's directory is root's 755.
  EXPECT_TRUE(has(p[1], "/output_dir /home/robot/data/out: the service's dynamic user may not write in " +
                            (d / "data").string() + " (mode 755"))
      << p[1];
  EXPECT_TRUE(has(p[2], "/journal/path /srv/covor-ro/out: read-only for the service (BindReadOnlyPaths= in "
                        "override.conf, from " + (d / "ro" / "out").string() + ")"))
      << p[2];
  EXPECT_TRUE(has(p[3], "/odometry/trajectory /mnt/data/gt.txt: under /mnt, which the service does not see "
                        "(InaccessiblePaths= in override.conf)"))
      << p[3];
  // Without the bind the data is hidden too.
  const auto hidden = judge("ProtectHome=tmpfs\n", {{"/scenario/gt", "/home/robot/data/gt.txt", Need::kRead}});
  ASSERT_EQ(hidden.size(), 1u);
  EXPECT_TRUE(has(hidden[0], "(ProtectHome=tmpfs)"));
}

TEST(ServiceCheck, DeviceRulesCanCloseTheUwbDevice) {
  // ProtectClock=yes implies DeviceAllow=char-rtc r, and with any DeviceAllow=
  // the policy auto closes every other device but the pseudo ones: a UWB
  // device would no longer open. /dev/tty (char-/dev/tty, mode 666) stands
  // in for it; /dev/null for a pseudo device.
  struct stat st {};
  if (::stat("/dev/tty", &st) != 0 || !S_ISCHR(st.st_mode)) GTEST_SKIP() << "no /dev/tty here";
  auto judge = [](const std::string& service, const std::string& dev) {
    agent::ServiceUnit u;
    u.name = "covor-agent.service";
    agent::parseUnitText(shippedUnit("/etc/covor/agent.json") + "\n[Service]\n" + service, "unit", u);
    const auto p = agent::serviceProblems({{"/ranging/device", dev, agent::ServicePath::Need::kReadWrite}},
                                          agent::sandboxOf(u));
    return p.empty() ? std::string() : p[0];
  };
  EXPECT_EQ(judge("", "/dev/tty"), "");
  const std::string closed = judge("ProtectClock=yes\n", "/dev/tty");
  EXPECT_TRUE(has(closed, "/ranging/device /dev/tty: a device (char-/dev/tty) that the unit's device rules keep "
                          "closed to it (DevicePolicy=auto; DeviceAllow= lets it open only char-rtc r (ProtectClock=yes))"))
      << closed;
  EXPECT_EQ(judge("ProtectClock=yes\n", "/dev/null"), "");  // a pseudo device
  EXPECT_EQ(judge("ProtectClock=yes\nDeviceAllow=char-/dev/tty rw\n", "/dev/tty"), "");
  EXPECT_EQ(judge("ProtectClock=yes\nDeviceAllow=/dev/tty rw\n", "/dev/tty"), "");
  EXPECT_TRUE(has(judge("DeviceAllow=/dev/tty r\n", "/dev/tty"), "keep closed"));  // read only
  EXPECT_TRUE(has(judge("DevicePolicy=strict\n", "/dev/null"), "DevicePolicy=strict; DeviceAllow= lists none"));
}

TEST(ServiceCheck, TheUnitsRestrictionsOnCycloneAreNamed) {
  // Raw Ethernet needs AF_PACKET, which the shipped unit's
  // RestrictAddressFamilies= leaves out; a real-time thread class is refused
  // under RestrictRealtime=yes. A drop-in that allows them clears the lines.
  const fs::path d = scratch();
  write(d / "agent.json", R"({"agent_id": 1, "output_dir": ")" + (d / "out").string() + R"(",
    "dds_config": "<CycloneDDS><Domain id=\"any\"><General><Transport>raweth</Transport></General><Threads><Thread name=\"recv\"><Scheduling><Class>Realtime</Class></Scheduling></Thread></Threads></Domain></CycloneDDS>",
    "scenario": {"gt": ")" + test::sourceDir() + R"(/data/kitti00/00.txt", "agents": 4}})");
  const auto cfg = agent::parseAgentConfig((d / "agent.json").string());
  agent::ServiceUnit u;
  u.name = "covor-agent.service";
  agent::parseUnitText(shippedUnit("/etc/covor/agent.json"), "covor-agent.service", u);
  const auto p = agent::ddsProblems(cfg, agent::sandboxOf(u));
  std::cout << joined(p);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_TRUE(has(p[0], "/dds_config: Cyclone's raw Ethernet transport (raweth) needs AF_PACKET, which "
                        "RestrictAddressFamilies= (covor-agent.service) leaves out"))
      << p[0];
  EXPECT_TRUE(has(p[1], "/dds_config: a thread of the real-time scheduling class, which RestrictRealtime=yes refuses"));
  agent::parseUnitText("[Service]\nRestrictAddressFamilies=AF_PACKET\nRestrictRealtime=no\n", "override.conf", u);
  EXPECT_TRUE(agent::ddsProblems(cfg, agent::sandboxOf(u)).empty());
  // A deny list without AF_PACKET allows it.
  agent::ServiceUnit deny;
  deny.name = u.name;
  agent::parseUnitText("[Service]\nRestrictAddressFamilies=~AF_PACKET\n", "a.conf", deny);
  EXPECT_EQ(agent::ddsProblems(cfg, agent::sandboxOf(deny)).size(), 1u);
  agent::ServiceUnit other;
  other.name = u.name;
  agent::parseUnitText("[Service]\nRestrictAddressFamilies=~AF_BLUETOOTH\n", "a.conf", other);
  EXPECT_TRUE(agent::ddsProblems(cfg, agent::sandboxOf(other)).empty());
  // What a comment holds is not the configuration.
  write(d / "commented.json", R"({"agent_id": 1, "output_dir": ")" + (d / "out").string() + R"(",
    "dds_config": "<CycloneDDS><Domain id=\"any\"><General><!-- <Transport>raweth</Transport> --><Transport>udp</Transport></General><Threads><Thread name=\"recv\"><Scheduling><Class>default</Class><!-- realtime: <Class>realtime</Class> --></Scheduling></Thread></Threads></Domain></CycloneDDS>",
    "scenario": {"gt": ")" + test::sourceDir() + R"(/data/kitti00/00.txt", "agents": 4}})");
  const auto commented = agent::parseAgentConfig((d / "commented.json").string());
  agent::ServiceUnit shipped;
  shipped.name = u.name;
  agent::parseUnitText(shippedUnit("/etc/covor/agent.json"), "covor-agent.service", shipped);
  EXPECT_TRUE(agent::ddsProblems(commented, agent::sandboxOf(shipped)).empty())
      << joined(agent::ddsProblems(commented, agent::sandboxOf(shipped)));
}

TEST(ServiceCheck, CredentialsAreHandedOverOrTheStartFails) {
  // How the unit hands over each credential the configuration names: a
  // missing LoadCredential=, or one whose file is not there, fails the start.
  const fs::path d = scratch();
  fs::create_directories(d / "store");
  fs::create_directories(d / "keys");
  write(d / "keys" / "agent_1.key", "k\n");
  write(d / "store" / "ca.pem", "c\n");
  const std::string own = "/run/credentials/covor-agent.service/";
  const std::vector<agent::AgentConfig::Credential> named = {
      {"/dds_security/private_key", own + "agent.key"},  {"/dds_security/identity_ca", own + "ca.pem"},
      {"/dds_security/permissions", own + "perms.p7s"},  {"/dds_security/governance", own + "gov.p7s"},
      {"/dds_security/crl", "/run/credentials/other.service/crl.pem"}, {"/dds_security/identity_certificate", own + "keys_agent_1.key"}};
  agent::ServiceSandbox box;
  const std::string f = "/etc/systemd/system/covor-agent.service.d/key.conf";
  box.credentials = {{"agent.key", "LoadCredential", (d / "keys" / "agent_1.key").string(), f},
                     {"ca.pem", "LoadCredential", "ca.pem", f},
                     {"perms.p7s", "LoadCredential", (d / "none.p7s").string(), f},
                     {"keys", "LoadCredential", (d / "keys").string(), f}};
  const auto c = agent::credentialChecks(named, box, {(d / "store").string()});
  ASSERT_EQ(c.size(), named.size());
  for (const auto& x : c) std::cout << x.text << (x.start_fails ? " [fails]" : "") << "\n";
  EXPECT_TRUE(has(c[0].text, "LoadCredential= in " + f + " loads it from " + (d / "keys/agent_1.key").string()));
  EXPECT_FALSE(c[0].start_fails);
  EXPECT_TRUE(has(c[1].text, "loads it from the credential store: " + (d / "store/ca.pem").string())) << c[1].text;
  EXPECT_FALSE(c[1].start_fails);
  EXPECT_TRUE(has(c[2].text, "which does not exist: every start fails") && c[2].start_fails) << c[2].text;
  EXPECT_TRUE(has(c[3].text, "covor-agent.service hands over no credential gov.p7s: add LoadCredential=gov.p7s:FILE"));
  EXPECT_TRUE(c[3].start_fails);
  EXPECT_TRUE(has(c[4].text, "a credential of other.service, but the agent runs as covor-agent.service") &&
              c[4].start_fails);
  EXPECT_TRUE(has(c[5].text, "loads it from " + (d / "keys/agent_1.key").string())) << c[5].text;  // ID_FILE of a directory
  EXPECT_FALSE(c[5].start_fails);
}

TEST(AgentInputs, ALiveDeviceIsSaidToBeThereOrNot) {
  // --check says whether the UWB device (and a camera's /dev path) is there;
  // a start opens a missing one once it appears, so that is no failure.
  const fs::path dir = scratch();
  const std::string odo = R"({"source": "trajectory", "trajectory": ")" + kitti06() + R"(/poses.txt"})";
  auto serial = [&](const std::string& dev) {
    return agent::checkInputs(parse(dir, odo, R"({"source": "serial", "device": ")" + dev + "\"}"));
  };
  const auto missing = serial((dir / "ttyUWB").string());
  EXPECT_FALSE(missing.start_fails);
  EXPECT_TRUE(has(missing.text, "ranging: UWB device " + (dir / "ttyUWB").string() +
                                    ": not there now: a start opens it once it appears"))
      << missing.text;
  EXPECT_TRUE(has(serial("/dev/null").text, "ranging: UWB device /dev/null: a device (--probe SECONDS reads it)"));
  write(dir / "plain", "x");
  EXPECT_TRUE(has(serial((dir / "plain").string()).text, ": there, but not a device"));
}
