// covor-agent on a live UWB device: a simulated device on a pseudo-terminal
// speaking the CoVOR line protocol, on a crystal 100 ppm fast, ranging to one
// anchor while the robot drives a monocular VO trajectory at half scale. The
// device is unplugged for a while in the middle. Its ranges must reach the
// graph on the mission clock and make the trajectory metric; status.json's
// `uwb` section and the STATUS line must show the device as it was. The same
// for ranges that another program writes to a named pipe (DDS domain 209),
// and for a Nooploop LinkTrack module's binary NodeFrame2 frames (domain 210).
#include <fcntl.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <spdlog/fmt/fmt.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <fstream>
#include <random>
#include <thread>


#include "covor/agent/agent_config.h"
#include "covor/agent/agent_node.h"
#include "covor/ranging/line_protocols.h"
#include "covor/ranging/linktrack.h"
#include "covor/vo/trajectory_io.h"
#include "pty_util.h"
#include "file_logger.h"

using namespace covor;
namespace fs = std::filesystem;

namespace {

constexpr unsigned kSeed = 137;
constexpr int kDomain = 137;
constexpr int kPipeDomain = 209;
constexpr int kLinkTrackDomain = 210;

double unixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The robot's true position at mission time t [s], in G.
Eigen::Vector3d truePosition(double t) { return {8.0 * std::sin(0.1 * t), 0.0, 4.0 * t}; }

// A monocular VO's poses of truePosition at `vo_scale`, 10 a second for
// `mission_s`, as DIR/vo.tum.
void writeScaledVo(const fs::path& dir, double mission_s, double vo_scale) {
  vo::Trajectory traj;
  for (int i = 0; i <= static_cast<int>(mission_s * 10); ++i) {
    const double t = 0.1 * i;
    traj.push_back({t, fusion::Sim3d(Eigen::Quaterniond::Identity(), vo_scale * truePosition(t), 1.0)});
  }
  vo::writeTum((dir / "vo.tum").string(), traj);
}

// Agent 1 alone with anchor 7 at p_G_anchor, on DIR/vo.tum, with `ranging`
// (a JSON object): its configuration, written as DIR/agent.json and parsed.
agent::AgentConfig agentConfig(const fs::path& dir, int domain, const Eigen::Vector3d& p_G_anchor,
                               const std::string& ranging) {
  char text[2048];
  std::snprintf(text, sizeof text,
                R"({"agent_id": 1, "domain_id": %d, "output_dir": "%s", "rate": 1.0, "output_period_s": 0.5,
  "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "monocular": true}],
            "anchors": [{"id": 7, "p_G": [%g, %g, %g]}]},
  "odometry": {"source": "trajectory", "trajectory": "%s"},
  "ranging": %s})",
                domain, (dir / "agent_1").string().c_str(), p_G_anchor.x(), p_G_anchor.y(), p_G_anchor.z(),
                (dir / "vo.tum").string().c_str(), ranging.c_str());
  std::ofstream(dir / "agent.json") << text;
  return agent::parseAgentConfig((dir / "agent.json").string());
}

// An empty DIR, the robot's VO at `vo_scale` for `mission_s` in it, and
// agent 1 started on it with `ranging` on DDS domain `domain`, its swarm
// clock starting 0.5 s from now.
struct LiveAgent {
  LiveAgent(const std::string& name, int domain, double mission_s, double vo_scale, const Eigen::Vector3d& p_G_anchor,
            const std::function<std::string(const fs::path& dir)>& ranging)
      : dir(fs::temp_directory_path() / name) {
    fs::remove_all(dir);
    fs::create_directories(dir);
    writeScaledVo(dir, mission_s, vo_scale);
    cfg = agentConfig(dir, domain, p_G_anchor, ranging(dir));
    epoch = unixNow() + 0.5;
    cfg.epoch_unix = epoch;
    node = std::make_unique<agent::AgentNode>(cfg, test::fileLogger("a1", (dir / "agent.log").string()));
    node->start();
  }
  /// Sleeps until mission time t.
  void waitFor(double t) const {
    std::this_thread::sleep_for(std::chrono::duration<double>(std::max(0.0, epoch + t - unixNow())));
  }
  fs::path dir;
  agent::AgentConfig cfg;
  double epoch = 0.0;
  std::unique_ptr<agent::AgentNode> node;
};

// Lets the last samples arrive, stops the node and reads its final status.json.
nlohmann::json stopAndReadStatus(agent::AgentNode& node, const fs::path& dir) {
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  node.requestStop();
  node.wait();
  std::ifstream in(dir / "agent_1" / "status.json");
  auto st = nlohmann::json::parse(in);
  std::printf("uwb status: %s\n", st.at("uwb").dump().c_str());
  return st;
}

using covor::test::Pty;

}  // namespace

TEST(AgentNode, ReadsALiveUwbDeviceOnASerialPort) {
  std::printf("seed %u\n", kSeed);
  const double mission_s = 24.0;
  const double vo_scale = 0.5;  // the monocular VO's units are 2 m
  const Eigen::Vector3d p_G_anchor(-20.0, -10.0, 50.0);
  std::unique_ptr<Pty> pty;
  fs::path link;  // like /dev/serial/by-id/...
  const LiveAgent a("covor_uwb_device", kDomain, mission_s, vo_scale, p_G_anchor, [&](const fs::path& dir) {
    pty = std::make_unique<Pty>();
    link = dir / "uwb";
    fs::create_symlink(pty->slave_name, link);
    return R"({"source": "serial", "device": ")" + link.string() + R"(", "protocol": "covor", "sigma": 0.1})";
  });
  auto& node = *a.node;
  const fs::path& dir = a.dir;

  // The device: 10 ranges a second, stamped on its own clock.
  std::mt19937 rng(kSeed);
  std::normal_distribution<double> noise(0.0, 0.05);
  const double skew = 100e-6;
  bool unplugged = false, said_not_connected = false;
  for (int i = 0; i <= static_cast<int>(mission_s * 10); ++i) {
    const double t = 0.1 * i;
    a.waitFor(t);
    if (t >= 10.0 && t < 13.0) {  // unplugged for 3 s
      if (!unplugged) {
        pty.reset();
        fs::remove(link);
        unplugged = true;
      }
      said_not_connected = said_not_connected || node.statusLine().find("UWB device not connected") != std::string::npos;
      continue;
    }
    if (unplugged) {
      pty = std::make_unique<Pty>();
      fs::create_symlink(pty->slave_name, link);
      unplugged = false;
    }
    const double t_dev_ms = (500.0 + t * (1.0 + skew)) * 1e3;
    const double r = (p_G_anchor - truePosition(t)).norm() + noise(rng);
    std::string line = ranging::formatCovorLine(t_dev_ms, true, 7, r, -80, -81);
    if (i == 40) pty->write("\x01garbage$CVR,zz*00\r\n");
    if (i == 41) line[8] = line[8] == '1' ? '2' : '1';  // a digit corrupted on the wire: checksum
    pty->write(line);
  }
  const auto st = stopAndReadStatus(*a.node, dir);
  const auto& u = st.at("uwb");
  EXPECT_TRUE(said_not_connected) << "the STATUS line never said the device was away";
  EXPECT_EQ(u.at("source"), "serial");
  EXPECT_EQ(u.at("protocol"), "covor");
  EXPECT_EQ(u.at("likely_nlos"), 0) << "received -80 dBm, first path -81 dBm: line of sight";
  EXPECT_EQ(u.at("opens").get<int>(), 2);
  EXPECT_EQ(u.at("disconnects").get<int>(), 1);
  EXPECT_EQ(u.at("error"), "") << "connected again at the end";
  // The garbage line's "$CVR,zz*00" and the corrupted digit.
  EXPECT_EQ(u.at("rejected").at("bad_checksum").get<int>(), 2);
  EXPECT_EQ(u.at("rejected").at("garbled").get<int>(), 0);
  EXPECT_EQ(u.at("rejected").at("backwards").get<int>(), 0);
  EXPECT_EQ(u.at("rejected").at("clock_back").get<int>(), 0);
  EXPECT_EQ(u.at("device_resets").get<int>(), 0);
  EXPECT_EQ(u.at("host_clock_steps").get<int>(), 0);
  // 241 lines less the 3 s unplugged, the corrupted one and what the re-open missed.
  EXPECT_GE(u.at("samples").get<int>(), 170);
  ASSERT_FALSE(u.at("device_skew_ppm").is_null()) << "the device clock's rate was never fitted";
  // Host minus device time falls by 100 ppm; a few hundred microseconds of
  // scheduling noise over 24 s: -120 and -104 ppm in two runs here.
  EXPECT_NEAR(u.at("device_skew_ppm").get<double>(), -100.0, 150.0);
  const auto& c = st.at("counters");
  // Every range reached the graph; those after the last keyframe wait for the next.
  EXPECT_TRUE(c.at("rejected").empty()) << c.dump();
  EXPECT_GE(c.at("anchor_ranges").get<int>() + c.at("pending").get<int>(), u.at("samples").get<int>());
  EXPECT_GE(c.at("anchor_ranges").get<int>(), u.at("samples").get<int>() - 10);

  // The fused trajectory is metric: the ranges found the VO's scale.
  const auto est = vo::readTum((dir / "agent_1" / "agent_1.tum").string());
  ASSERT_GE(est.size(), 20u);  // 48 VO units at a keyframe per 2.5 units or 1 s
  double se = 0, se_vo = 0;
  for (const auto& p : est) {
    const Eigen::Vector3d truth = truePosition(p.t);
    se += (p.S_W_C.translation() - truth).squaredNorm();
    se_vo += ((vo_scale - 1.0) * truth).squaredNorm();
  }
  const double ate = std::sqrt(se / static_cast<double>(est.size()));
  const double ate_vo = std::sqrt(se_vo / static_cast<double>(est.size()));
  std::printf("%zu keyframes: fused ATE %.3f m, VO at its own scale %.1f m; final scale error %.2f m over %.0f m\n",
              est.size(), ate, ate_vo, (est.back().S_W_C.translation() - truePosition(est.back().t)).norm(),
              truePosition(est.back().t).norm());
  EXPECT_LT(ate, 0.5);
  EXPECT_LT((est.back().S_W_C.translation() - truePosition(est.back().t)).norm(), 1.0);
}

// Another program's ranges through a named pipe ("ranging": {"source":
// "pipe"}): rows of the range log stamped with their Unix time, a writer that
// closes the pipe and comes back, and rows the agent must reject.
TEST(AgentNode, TakesRangesThatAnotherProgramWritesToANamedPipe) {
  std::printf("seed %u\n", kSeed);
  const double mission_s = 14.0;
  const double vo_scale = 0.5;
  const Eigen::Vector3d p_G_anchor(-20.0, -10.0, 50.0);
  fs::path pipe;  // the agent makes it
  const LiveAgent a("covor_range_pipe", kPipeDomain, mission_s, vo_scale, p_G_anchor, [&](const fs::path& dir) {
    pipe = dir / "ranges";
    return R"({"source": "pipe", "pipe": ")" + pipe.string() + R"("})";
  });
  auto& node = *a.node;
  const fs::path& dir = a.dir;
  const double epoch = a.epoch;

  // A writer opens the pipe once the agent reads it (ENXIO until then).
  const auto openWriter = [&] {
    for (int k = 0; k < 200; ++k) {
      const int fd = ::open(pipe.c_str(), O_WRONLY | O_NONBLOCK | O_CLOEXEC);
      if (fd >= 0) return fd;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return -1;
  };
  const auto put = [](int fd, const std::string& s) {
    ASSERT_EQ(::write(fd, s.data(), s.size()), static_cast<ssize_t>(s.size()));
  };
  int fd = openWriter();
  ASSERT_GE(fd, 0) << "the agent never opened " << pipe;
  std::mt19937 rng(kSeed);
  std::normal_distribution<double> noise(0.0, 0.05);
  bool away = false, said_no_writer = false;
  int written = 0;
  for (int i = 0; i <= static_cast<int>(mission_s * 10); ++i) {
    const double t = 0.1 * i;
    a.waitFor(t);
    if (t >= 5.0 && t < 6.5) {  // the driver restarts: its pipe closed for 1.5 s
      if (!away) {
        ::close(fd);
        away = true;
      }
      said_no_writer = said_no_writer || node.statusLine().find("no writer on the range pipe") != std::string::npos;
      continue;
    }
    if (away) {
      fd = openWriter();
      ASSERT_GE(fd, 0);
      away = false;
    }
    const double r = (p_G_anchor - truePosition(t)).norm() + noise(rng);
    char row[160];
    std::snprintf(row, sizeof row, "%.6f,1,anchor,7,%.4f,0.1000,-80.00,-81.00\n", epoch + t, r);
    std::string rows = row;
    if (i == 20) rows += "# a comment\n" + std::string("not,a,row\n");                   // garbled
    if (i == 21) rows += fmt::format("{:.6f},2,anchor,7,10.0,0.1\n", epoch + t);          // another agent's
    if (i == 22) rows += fmt::format("{:.6f},1,anchor,7,10.0,0.1\n", epoch + t + 60.0);   // a minute ahead
    if (i == 23) {  // stamped 50 ms ahead of this host's clock: taken, and said
      rows = fmt::format("{:.6f},1,anchor,7,{:.4f},0.1000,-80.00,-81.00\n", epoch + t + 0.05, r);
    }
    put(fd, rows);
    ++written;
  }
  ::close(fd);
  const auto st = stopAndReadStatus(*a.node, dir);
  const auto& u = st.at("uwb");
  EXPECT_TRUE(said_no_writer) << "the STATUS line never said the pipe had no writer";
  EXPECT_EQ(u.at("source"), "pipe");
  EXPECT_EQ(u.at("path"), pipe.string());
  EXPECT_EQ(u.at("writers_left").get<int>(), 2) << "the restart's and the end's";
  EXPECT_EQ(u.at("rejected").at("garbled").get<int>(), 1);
  EXPECT_EQ(u.at("rejected").at("foreign").get<int>(), 1);
  EXPECT_EQ(u.at("rejected").at("future").get<int>(), 1);
  EXPECT_EQ(u.at("rejected").at("backwards").get<int>(), 0);
  EXPECT_EQ(u.at("samples").get<int>(), written) << "every good row, none lost while the writer was away";
  EXPECT_EQ(u.at("likely_nlos").get<int>(), 0);
  EXPECT_EQ(u.at("stamped_ahead").get<int>(), 1) << "the row stamped 50 ms ahead";
  {  // The settings this run took, next to its outputs; a start of them runs the same.
    const auto in_effect = nlohmann::json::parse(std::ifstream(dir / "agent_1" / "config.json"));
    EXPECT_DOUBLE_EQ(in_effect.at("epoch_unix").get<double>(), epoch);
    EXPECT_EQ(in_effect.at("ranging").at("pipe"), pipe.string());
    EXPECT_EQ(in_effect.at("journal").at("sync_period_s"), 1.0) << "a default";
    std::ofstream(dir / "again.json") << in_effect.dump();
    config::EffectiveConfig again;
    agent::parseAgentConfig((dir / "again.json").string(), &again);
    EXPECT_EQ(again.json(), in_effect);
  }
  ASSERT_TRUE(u.at("arrival_lag_s").is_object());
  EXPECT_NEAR(u.at("arrival_lag_s").at("min").get<double>(), -0.05, 0.03);
  // The others were written once their time had come: a delay of a few ms.
  EXPECT_GT(u.at("arrival_lag_s").at("max").get<double>(), 0.0);
  EXPECT_GT(u.at("arrival_lag_s").at("mean").get<double>(), -0.005);
  EXPECT_LT(u.at("arrival_lag_s").at("mean").get<double>(), 0.05);
  const auto& c = st.at("counters");
  EXPECT_TRUE(c.at("rejected").empty()) << c.dump();
  EXPECT_GE(c.at("anchor_ranges").get<int>(), written - 10);

  const auto est = vo::readTum((dir / "agent_1" / "agent_1.tum").string());
  ASSERT_GE(est.size(), 10u);
  double se = 0;
  for (const auto& p : est) se += (p.S_W_C.translation() - truePosition(p.t)).squaredNorm();
  const double ate = std::sqrt(se / static_cast<double>(est.size()));
  std::printf("%zu keyframes from %d rows: fused ATE %.3f m (the VO alone is at half scale)\n", est.size(), written,
              ate);
  EXPECT_LT(ate, 0.5);
}

// A Nooploop LinkTrack module on a serial port ("protocol": "linktrack"): the
// binary NodeFrame2 frames, 10 a second, whose bytes the reads cut anywhere,
// with junk between frames, a block of a role that is no range, a frame
// corrupted on the wire, and every tenth range of a power gap that flags it
// as likely NLOS. Each range is stamped at its ranging's own time on the
// modules' clock (20 ms before its frame's, as in Nooploop's published frame),
// on a crystal 100 ppm fast.
TEST(AgentNode, ReadsANooploopLinkTrackModulesBinaryFrames) {
  std::printf("seed %u\n", kSeed);
  const double mission_s = 20.0;  // the clock's rate is fitted after 10-15 s
  const double vo_scale = 0.5;
  const Eigen::Vector3d p_G_anchor(-20.0, -10.0, 50.0);
  Pty pty;
  const LiveAgent a("covor_linktrack_device", kLinkTrackDomain, mission_s, vo_scale, p_G_anchor,
                    [&](const fs::path& dir) {
                      fs::create_symlink(pty.slave_name, dir / "uwb");
                      return R"({"source": "serial", "device": ")" + (dir / "uwb").string() +
                             R"(", "protocol": "linktrack", "sigma": 0.1})";
                    });
  EXPECT_EQ(a.cfg.serial.baud, 921600);
  const fs::path& dir = a.dir;

  std::mt19937 rng(kSeed);
  std::normal_distribution<double> noise(0.0, 0.05);
  const double skew = 100e-6;
  int sent = 0, nlos_sent = 0;
  for (int i = 0; i <= static_cast<int>(mission_s * 10); ++i) {
    const double t = 0.1 * i;  // the frame's time; the ranging was 20 ms before
    a.waitFor(t);
    const double t_range = t - 0.02;
    const auto ms = [&](double mission_t) {
      return static_cast<std::uint32_t>(std::lround((500.0 + mission_t * (1.0 + skew)) * 1e3));
    };
    ranging::LinkTrackNode anchor;
    anchor.role = 1;
    anchor.id = 7;
    anchor.distance_m = (p_G_anchor - truePosition(t_range)).norm() + noise(rng);
    anchor.system_time_ms = ms(t_range);
    const bool nlos = i % 10 == 5;
    anchor.fp_dbm = nlos ? -90.0 : -81.0;
    anchor.rx_dbm = -80.0;
    ranging::LinkTrackNode console;  // role 3: no range
    console.role = 3;
    console.id = 40;
    console.distance_m = 1.0;
    console.system_time_ms = ms(t_range);
    std::string frame = ranging::encodeLinkTrackFrame(1, ms(t), i == 30 ? std::vector<ranging::LinkTrackNode>{anchor, console}
                                                                        : std::vector<ranging::LinkTrackNode>{anchor});
    if (i == 50) {  // a bit flipped in the distance on the wire: the checksum fails
      frame[ranging::LinkTrackDecoder::kFixedPart + 3] = static_cast<char>(frame[ranging::LinkTrackDecoder::kFixedPart + 3] ^ 0x10);
    } else {
      ++sent;
      nlos_sent += nlos ? 1 : 0;
    }
    if (i == 70) frame = "\x13\x37junk" + frame;  // bytes between frames
    if (i % 7 == 3) {  // the read cuts the frame
      pty.write(frame.substr(0, 61));
      std::this_thread::sleep_for(std::chrono::milliseconds(15));
      pty.write(frame.substr(61));
    } else {
      pty.write(frame);
    }
  }
  const auto st = stopAndReadStatus(*a.node, dir);
  const auto& u = st.at("uwb");
  EXPECT_EQ(u.at("source"), "serial");
  EXPECT_EQ(u.at("protocol"), "linktrack");
  EXPECT_EQ(u.at("opens").get<int>(), 1);
  EXPECT_EQ(u.at("error"), "");
  EXPECT_EQ(u.at("rejected").at("bad_checksum").get<int>(), 1) << "the flipped bit";
  EXPECT_EQ(u.at("rejected").at("garbled").get<int>(), 0);
  EXPECT_EQ(u.at("rejected").at("backwards").get<int>(), 0);
  EXPECT_EQ(u.at("rejected").at("clock_back").get<int>(), 0);
  EXPECT_EQ(u.at("device_resets").get<int>(), 0);
  // Every whole frame's range, however the reads cut it; the first may come
  // before the port is open (whose opening drops what waits in it).
  EXPECT_LE(u.at("samples").get<int>(), sent);
  EXPECT_GE(u.at("samples").get<int>(), sent - 1) << "every whole frame's range, however the reads cut it";
  EXPECT_EQ(u.at("likely_nlos").get<int>(), nlos_sent) << "received -80 dBm, first path -90 dBm: a 10 dB gap";
  ASSERT_FALSE(u.at("device_skew_ppm").is_null());
  EXPECT_NEAR(u.at("device_skew_ppm").get<double>(), -100.0, 150.0);
  const auto& c = st.at("counters");
  EXPECT_TRUE(c.at("rejected").empty()) << c.dump();
  EXPECT_GE(c.at("anchor_ranges").get<int>(), sent - 10);

  const auto est = vo::readTum((dir / "agent_1" / "agent_1.tum").string());
  ASSERT_GE(est.size(), 10u);
  double se = 0;
  for (const auto& p : est) se += (p.S_W_C.translation() - truePosition(p.t)).squaredNorm();
  const double ate = std::sqrt(se / static_cast<double>(est.size()));
  std::printf("%zu keyframes from %d frames (%d likely NLOS): fused ATE %.3f m (the VO alone is at half scale)\n",
              est.size(), sent, nlos_sent, ate);
  EXPECT_LT(ate, 0.5);
}
