// Ranging: decoders (captured and fuzzed bytes), pty end-to-end with unplug
// and replug, CSV replay, two-way de-duplication.
#include <fcntl.h>
#include <pty.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <thread>

#include "covor/ranging/device_clock.h"
#include "covor/ranging/line_protocols.h"
#include "covor/ranging/linktrack.h"
#include "covor/ranging/pipe_source.h"
#include "covor/ranging/range_source.h"
#include "covor/ranging/serial_source.h"
#include "nlink_frames.h"
#include "pty_util.h"

using namespace covor::ranging;

namespace {
constexpr unsigned kSeed = 1234;

// DWM1001 PANS shell output as printed by the firmware (lec, les, lep and the
// prompt), e.g. as captured in public integration notes.
const char* kLec =
    "DIST,4,AN0,022E,7.94,8.03,0.00,3.44,AN1,9280,7.95,0.00,0.00,5.68,AN2,DCAE,0.00,8.03,0.00,7.76,"
    "AN3,5431,0.00,0.00,0.00,8.73,POS,6.95,5.37,-1.97,52\r\n";
const char* kLes =
    "022E[7.94,8.03,0.00]=3.38 9280[7.95,0.00,0.00]=5.49 DCAE[0.00,8.03,0.00]=7.73 "
    "5431[0.00,0.00,0.00]=9.01 le_us=3082 est[6.97,5.17,-1.77,53]\r\n";

std::vector<RangeSample> decodeAll(LineDecoder& d, const std::string& bytes, DecodeStats& st, double t_host = 1.0) {
  LineSplitter split;
  std::vector<std::string> lines;
  split.process(bytes, lines, st);
  std::vector<RangeSample> out;
  for (const auto& l : lines) d.process(l, t_host, out, st);
  return out;
}

// `good` with up to max_mutations - 1 bytes flipped, inserted or deleted; one
// time in ten pure noise instead.
std::string mutated(const std::string& good, std::mt19937& rng, unsigned max_mutations) {
  std::string chunk = good;
  const auto mutations = rng() % max_mutations;
  for (decltype(rng()) m = 0; m < mutations; ++m) {
    const std::size_t pos = rng() % chunk.size();
    switch (rng() % 3) {
      case 0: chunk[pos] = static_cast<char>(rng() % 256); break;
      case 1: chunk.insert(pos, 1, static_cast<char>(rng() % 256)); break;
      default: chunk.erase(pos, 1); break;
    }
  }
  if (rng() % 10 == 0) chunk = std::string(rng() % 600, static_cast<char>(rng() % 256));
  return chunk;
}
}  // namespace

TEST(Dwm1001, DecodesLecAndLes) {
  Dwm1001Decoder d({7, 200.0, 0.1, 10.0});
  DecodeStats st;
  const auto s = decodeAll(d, std::string("dwm> lec\r\n") + kLec + "POS,7.10,5.24,-2.03,53\r\n" + kLes, st);
  ASSERT_EQ(s.size(), 8u);
  EXPECT_EQ(s[0].peer, 0x022Eu);
  EXPECT_EQ(s[0].peer_kind, RangeSample::PeerKind::kAnchor);
  EXPECT_EQ(s[0].agent, 7u);
  EXPECT_DOUBLE_EQ(s[0].range, 3.44);
  EXPECT_EQ(s[3].peer, 0x5431u);
  EXPECT_DOUBLE_EQ(s[3].range, 8.73);
  EXPECT_DOUBLE_EQ(s[4].range, 3.38);
  EXPECT_DOUBLE_EQ(s[7].range, 9.01);
  EXPECT_EQ(st.rejected(), 0u);
  EXPECT_EQ(st.ignored, 2u);  // prompt echo and the position-only line
}

TEST(Dwm1001, RejectsConvolutedAndImpossibleLines) {
  Dwm1001Decoder d({1, 200.0, 0.1, 10.0});
  DecodeStats st;
  // Two reports run together at high update rates (a known firmware artefact).
  const std::string convoluted = "DIST,4,AN0,0090,0.00,0.00,0.00,3.25,AN1,DIST,4,AN0,0090,0.00\r\n";
  const std::string negative = "DIST,1,AN0,0090,0.00,0.00,0.00,-3.25\r\n";
  const std::string far = "DIST,1,AN0,0090,0.00,0.00,0.00,999.0\r\n";
  const std::string nan = "DIST,1,AN0,0090,0.00,0.00,0.00,nan\r\n";
  const auto s = decodeAll(d, convoluted + negative + far + nan, st);
  EXPECT_TRUE(s.empty());
  EXPECT_EQ(st.garbled, 1u);
  EXPECT_EQ(st.impossible, 3u);
}

TEST(CovorProtocol, ChecksumsTimesAndResets) {
  CovorLineDecoder d({3, 200.0, 0.1, 10.0});
  DecodeStats st;
  // Each line is received 5 ms after its device time, on a host clock 100 s ahead.
  std::vector<RangeSample> s;
  auto feed = [&](const std::string& line, double t_host_ms) {
    for (const auto& x : decodeAll(d, line, st, 100.0 + t_host_ms * 1e-3)) s.push_back(x);
  };
  feed(formatCovorLine(60000, false, 2, 12.345, -80.5, -82.0), 60005);
  feed(formatCovorLine(60100, true, 9, 4.5, -70, -71), 60105);
  std::string bad = formatCovorLine(60200, true, 9, 4.6, -70, -71);
  bad[7] = bad[7] == '5' ? '6' : '5';  // corrupt a digit: checksum fails
  feed(bad, 60205);
  feed(formatCovorLine(60050, true, 9, 4.7, -70, -71), 60300);  // time went backwards 50 ms
  feed(formatCovorLine(30, true, 9, 4.8, -70, -71), 60400);     // device restart
  feed(formatCovorLine(80, true, 9, -1.0, -70, -71), 60450);    // impossible
  ASSERT_EQ(s.size(), 3u);  // 60000, 60100 and the one after the restart
  EXPECT_EQ(s[0].peer_kind, RangeSample::PeerKind::kAgent);
  EXPECT_EQ(s[0].peer, 2u);
  EXPECT_NEAR(s[0].range, 12.345, 1e-9);
  EXPECT_NEAR(s[0].rx_power_dbm, -80.5, 1e-9);
  EXPECT_NEAR(s[0].t, 100.0 + 60.005, 1e-9);  // the host time, less nothing yet known of the delay
  EXPECT_NEAR(s[1].t - s[0].t, 0.1, 1e-9);     // device clock spacing kept
  EXPECT_NEAR(s[2].t, 100.0 + 60.4, 1e-9);     // mapped anew after the restart
  EXPECT_EQ(st.bad_checksum, 1u);
  EXPECT_EQ(st.backwards, 1u);
  EXPECT_EQ(st.device_resets, 1u);
  EXPECT_EQ(st.impossible, 1u);
  EXPECT_EQ(st.host_clock_steps, 0u);
}

namespace {
using covor::test::fromHex;
using covor::test::kNooploopNodeFrame2;
using covor::test::kNooploopNodeFrame3;
using covor::test::kNooploopTagFrame0;

std::vector<RangeSample> feed(StreamDecoder& d, const std::string& bytes, std::size_t piece, DecodeStats& st,
                              double t_host = 1000.0) {
  std::vector<RangeSample> out;
  for (std::size_t at = 0; at < bytes.size(); at += piece)
    d.process(std::string_view(bytes).substr(at, piece), t_host, out, st);
  return out;
}
}  // namespace

TEST(LinkTrack, DecodesNooploopsPublishedNodeFrame2) {
  const std::string frame = fromHex(kNooploopNodeFrame2);
  ASSERT_EQ(frame.size(), 172u);
  for (const std::size_t piece : {std::size_t{1}, std::size_t{7}, frame.size()}) {  // as reads cut it
    LinkTrackDecoder d({5, 200.0, 0.1, 10.0});
    DecodeStats st;
    const auto out = feed(d, frame, piece, st);
    ASSERT_EQ(out.size(), 4u) << "piece " << piece;
    const double range[] = {3.179, 5.548, 6.728, 4.651}, fp[] = {-88.5, -90.0, -101.0, -99.0},
                 rx[] = {-79.5, -80.5, -79.5, -80.0};
    for (std::size_t i = 0; i < 4; ++i) {
      EXPECT_EQ(out[i].agent, 5u);
      EXPECT_EQ(out[i].peer_kind, RangeSample::PeerKind::kAnchor);
      EXPECT_EQ(out[i].peer, i);
      EXPECT_NEAR(out[i].range, range[i], 1e-9);
      EXPECT_DOUBLE_EQ(out[i].fp_power_dbm, fp[i]);
      EXPECT_DOUBLE_EQ(out[i].rx_power_dbm, rx[i]);
      EXPECT_DOUBLE_EQ(out[i].sigma, 0.1);
      EXPECT_DOUBLE_EQ(out[i].t, out[0].t) << "one ranging time, 1926822 ms, for all four";
    }
    EXPECT_EQ(st.lines, 1u);
    EXPECT_EQ(st.samples, 4u);
    EXPECT_EQ(st.rejected(), 0u);
    EXPECT_EQ(st.ignored, 0u);
    ASSERT_NE(d.deviceClock(), nullptr);
    EXPECT_DOUBLE_EQ(d.deviceClock()->lastDeviceTime(), 1926.822) << "the nodes' time, 20 ms before the frame's";
  }
}

namespace {
/// `f` with its last byte the checksum of the others.
std::string withChecksum(std::string f) {
  unsigned sum = 0;
  for (std::size_t i = 0; i + 1 < f.size(); ++i) sum += static_cast<unsigned char>(f[i]);
  f.back() = static_cast<char>(sum & 0xffu);
  return f;
}
}  // namespace

TEST(LinkTrack, DecodesNooploopsPublishedTagFrame0AndNodeFrame3) {
  const std::string tag = fromHex(kNooploopTagFrame0), node3 = fromHex(kNooploopNodeFrame3);
  ASSERT_EQ(tag.size(), 128u);
  ASSERT_EQ(node3.size(), 50u);
  for (const std::size_t piece : {std::size_t{1}, std::size_t{9}, tag.size()}) {
    LinkTrackDecoder d({5, 200.0, 0.1, 10.0});
    DecodeStats st;
    const auto out = feed(d, tag, piece, st);
    ASSERT_EQ(out.size(), 4u) << "piece " << piece << ": anchors 4-7 not ranged (0)";
    const double range[] = {3.125, 5.539, 6.861, 4.684};
    for (std::size_t i = 0; i < 4; ++i) {
      EXPECT_EQ(out[i].agent, 5u);
      EXPECT_EQ(out[i].peer_kind, RangeSample::PeerKind::kAnchor);
      EXPECT_EQ(out[i].peer, i);
      EXPECT_NEAR(out[i].range, range[i], 1e-9);
      EXPECT_TRUE(std::isnan(out[i].fp_power_dbm)) << "no powers in a TagFrame0";
    }
    EXPECT_EQ(st.lines, 1u);
    EXPECT_EQ(st.rejected(), 0u);
    EXPECT_DOUBLE_EQ(d.deviceClock()->lastDeviceTime(), 71.627);
  }
  for (const std::size_t piece : {std::size_t{1}, std::size_t{9}, node3.size()}) {
    LinkTrackDecoder d({5, 200.0, 0.1, 10.0});
    DecodeStats st;
    const auto out = feed(d, node3, piece, st);
    ASSERT_EQ(out.size(), 4u) << "piece " << piece;
    const double range[] = {2.85, 6.051, 7.304, 5.35}, fp[] = {-90.5, -91.0, -85.0, -92.0},
                 rx[] = {-79.5, -80.0, -79.5, -80.0};
    for (std::size_t i = 0; i < 4; ++i) {
      EXPECT_EQ(out[i].peer_kind, RangeSample::PeerKind::kAnchor);
      EXPECT_EQ(out[i].peer, i);
      EXPECT_NEAR(out[i].range, range[i], 1e-9);
      EXPECT_DOUBLE_EQ(out[i].fp_power_dbm, fp[i]);
      EXPECT_DOUBLE_EQ(out[i].rx_power_dbm, rx[i]);
    }
    EXPECT_EQ(st.lines, 1u);
    EXPECT_EQ(st.rejected(), 0u);
    EXPECT_DOUBLE_EQ(d.deviceClock()->lastDeviceTime(), 7262.319) << "the frame's system time";
  }
  // A TagFrame0 with a negative distance to anchor 5 and one beyond max_range
  // to anchor 6 (200.001 m, 0x030d41), then one with a flipped bit, then a good one.
  std::string odd = tag;
  for (std::size_t k = 0; k < 3; ++k) odd[22 + 3 * 5 + k] = static_cast<char>(0xff);  // -1 mm
  odd[22 + 3 * 6] = 0x41, odd[22 + 3 * 6 + 1] = 0x0d, odd[22 + 3 * 6 + 2] = 0x03;
  odd = withChecksum(odd);
  std::string flipped = tag;
  flipped[30] = static_cast<char>(flipped[30] ^ 0x01);
  LinkTrackDecoder d({5, 200.0, 0.1, 10.0});
  DecodeStats st;
  const auto out = feed(d, odd + flipped + tag, 11, st);
  EXPECT_EQ(out.size(), 8u) << "4 of the odd frame, 4 of the good one";
  EXPECT_EQ(st.impossible, 2u);
  EXPECT_EQ(st.bad_checksum, 1u);
  EXPECT_EQ(st.lines, 3u);
}

TEST(LinkTrack, FindsFramesAgainAfterJunkBadChecksumsOtherFramesAndCutOnes) {
  const std::string good = fromHex(kNooploopNodeFrame2);
  std::string bad = good;
  bad[50] = static_cast<char>(bad[50] ^ 0x10);  // one bit: the checksum fails
  std::string long_len = good.substr(0, 4);
  long_len[2] = static_cast<char>(0xff);  // 0xffac: beyond any NodeFrame2
  long_len[3] = static_cast<char>(0xff);
  // The start of an AoA frame (NLink 0x07), which carries no range of ours.
  const std::string other = fromHex("55 07 42 00 02 00 be 73 02 00 00 00 00 00 00 00 f1 06 ef 12 04 01 00 ff");
  const std::string stream = "\x01\x02junk\x55" + bad + long_len + other + good + "\x55\x55" + good;
  for (const std::size_t piece : {std::size_t{1}, std::size_t{13}, stream.size()}) {
    LinkTrackDecoder d({1, 200.0, 0.1, 10.0});
    DecodeStats st;
    const auto out = feed(d, stream, piece, st);
    EXPECT_EQ(out.size(), 8u) << "piece " << piece << ": the two good frames";
    EXPECT_EQ(st.bad_checksum, 1u);
    EXPECT_EQ(st.garbled, 1u) << "the impossible length";
    EXPECT_GE(st.ignored, 3u) << "the junk, the other frame, the stray headers";
    EXPECT_EQ(st.lines, 4u);
  }
  // A frame cut by a reopened port is dropped, and the next one is whole.
  LinkTrackDecoder d({1, 200.0, 0.1, 10.0});
  DecodeStats st;
  std::vector<RangeSample> out;
  d.process(std::string_view(good).substr(0, 100), 1000.0, out, st);
  d.reset();
  d.process(good, 1000.1, out, st);
  EXPECT_EQ(out.size(), 4u);
  EXPECT_EQ(st.rejected(), 0u);
}

TEST(LinkTrack, WhatIsEncodedDecodesAndEachRoleIsAnAnchorAnAgentOrNothing) {
  LinkTrackDecoder d({1, 200.0, 0.1, 10.0});
  DecodeStats st;
  std::vector<RangeSample> out;
  const std::uint32_t t0 = 5'000'000;
  const std::vector<LinkTrackNode> nodes = {
      {1, 7, 12.345, -85.0, -80.5, t0 - 20},  // an anchor
      {2, 3, 4.5, -90.0, -81.0, t0 - 20},     // a tag: a robot
      {0, 4, 150.0, -95.5, -82.0, t0 - 20},   // a node (distributed ranging): a robot
      {3, 9, 2.0, -80.0, -80.0, t0 - 20},     // a console: no range of ours
      {1, 8, 0.0, -80.0, -80.0, t0 - 20},     // no distance
      {1, 8, -1.0, -80.0, -80.0, t0 - 20},    // negative
      {1, 8, 250.0, -80.0, -80.0, t0 - 20},   // beyond max_range
      {1, 10, 6.0, -80.0, -80.0, t0 - 5000},  // a node time 5 s old: the frame's time is taken
  };
  d.process(encodeLinkTrackFrame(1, t0, nodes), 100.0, out, st);
  d.process(encodeLinkTrackFrame(1, t0 + 100, {{1, 7, 12.0, -85.0, -80.0, t0 + 80}}), 100.1, out, st);
  ASSERT_EQ(out.size(), 5u);
  EXPECT_EQ(out[0].peer_kind, RangeSample::PeerKind::kAnchor);
  EXPECT_EQ(out[0].peer, 7u);
  EXPECT_NEAR(out[0].range, 12.345, 1e-9);
  EXPECT_DOUBLE_EQ(out[0].fp_power_dbm, -85.0);
  EXPECT_DOUBLE_EQ(out[0].rx_power_dbm, -80.5);
  EXPECT_EQ(out[1].peer_kind, RangeSample::PeerKind::kAgent);
  EXPECT_EQ(out[1].peer, 3u);
  EXPECT_EQ(out[2].peer_kind, RangeSample::PeerKind::kAgent);
  EXPECT_EQ(out[2].peer, 4u);
  EXPECT_NEAR(out[2].range, 150.0, 1e-9);
  EXPECT_EQ(out[3].peer, 10u);
  // Device times mapped by the least delay (DeviceClock): the frame's time t0
  // for anchor 10 (its own is 5 s old), and t0 + 80 ms for the next frame's
  // ranging, which arrived 100 ms later.
  EXPECT_NEAR(out[4].t - out[3].t, 0.080, 1e-9);
  EXPECT_LE(out[4].t, 100.1);
  EXPECT_DOUBLE_EQ(d.deviceClock()->lastDeviceTime(), (t0 + 80) * 1e-3);
  EXPECT_EQ(st.impossible, 3u);
  EXPECT_EQ(st.ignored, 1u) << "the console";
  // A fixed module that reports the role node is an anchor when named so.
  LinkTrackDecoder named({1, 200.0, 0.1, 10.0}, {4});
  DecodeStats st2;
  std::vector<RangeSample> out2;
  named.process(encodeLinkTrackFrame(1, t0, nodes), 100.0, out2, st2);
  ASSERT_EQ(out2.size(), 4u);
  EXPECT_EQ(out2[2].peer, 4u);
  EXPECT_EQ(out2[2].peer_kind, RangeSample::PeerKind::kAnchor);
  EXPECT_EQ(out2[1].peer_kind, RangeSample::PeerKind::kAgent) << "tag 3 is not named";
  EXPECT_EQ(st.lines, 2u);
  EXPECT_EQ(st.samples, 5u);
}

TEST(NlosWeighting, TriplesTheSigmaOfARangeWhoseReceivedPowerExceedsItsFirstPathsBy6dB) {
  RangeSample s;
  s.sigma = 0.1;
  bool flagged = true;
  const NlosWeighting w;  // DW1000 APS006: beyond 6 dB, likely NLOS
  EXPECT_DOUBLE_EQ(w.apply(s, &flagged).sigma, 0.1) << "no power fields (a simulator, the DWM1001 shell)";
  EXPECT_FALSE(flagged);
  s.rx_power_dbm = -80.0;
  s.fp_power_dbm = -85.5;  // 5.5 dB
  EXPECT_DOUBLE_EQ(w.apply(s, &flagged).sigma, 0.1);
  EXPECT_FALSE(flagged);
  s.fp_power_dbm = -88.5;  // 8.5 dB
  EXPECT_DOUBLE_EQ(w.apply(s, &flagged).sigma, 0.30000000000000004);
  EXPECT_TRUE(flagged);
  EXPECT_DOUBLE_EQ((NlosWeighting{10.0, 3.0}.apply(s).sigma), 0.1) << "a gap set to 10 dB";
  EXPECT_DOUBLE_EQ((NlosWeighting{6.0, 1.0}.apply(s, &flagged).sigma), 0.1) << "scale 1: off";
  EXPECT_TRUE(flagged) << "still said";
}

TEST(PipeRowDecoder, TakesThisAgentsRowsOnTheSwarmClockAndCountsTheRest) {
  PipeSourceConfig c;
  c.agent = 3;
  const double epoch = 1.8e9;
  PipeRowDecoder d(c, [epoch](double unix_t) { return unix_t - epoch; });
  DecodeStats st;
  std::vector<RangeSample> out;
  const double now = 100.0;  // swarm time of the arrival
  for (const char* row : {"1800000099.5,3,anchor,7,12.5,0.1,-80.0,-81.5", "1800000099.6,3,agent,2,4.25,0.2",
                          "# a comment", "", "1800000099.7,2,anchor,7,12.5,0.1", "1800000099.7,3,anchor,7,-1,0.1",
                          "1800000099.7,3,anchor,7,250,0.1", "1800000102.0,3,anchor,7,12.5,0.1",
                          "1800000099.7,3,anchor,7,12.5", "1800000099.7,3,robot,7,12.5,0.1"})
    d.process(row, now, out, st);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_DOUBLE_EQ(out[0].t, 99.5);
  EXPECT_EQ(out[0].peer_kind, RangeSample::PeerKind::kAnchor);
  EXPECT_DOUBLE_EQ(out[0].fp_power_dbm, -81.5);
  EXPECT_EQ(out[1].peer_kind, RangeSample::PeerKind::kAgent);
  EXPECT_EQ(out[1].peer, 2u);
  EXPECT_DOUBLE_EQ(out[1].sigma, 0.2) << "the row's own sigma";
  EXPECT_EQ(st.foreign, 1u);
  EXPECT_EQ(st.impossible, 2u);
  EXPECT_EQ(st.future, 1u) << "2 s after its arrival";
  EXPECT_EQ(st.garbled, 2u);
  EXPECT_EQ(st.ignored, 2u) << "the comment and the empty line";
  c.stamp_on_arrival = true;
  PipeRowDecoder arrival(c, [](double) { return 0.0; });
  out.clear();
  arrival.process("0,3,anchor,7,12.5,0.1", now, out, st);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_DOUBLE_EQ(out[0].t, now);
}

TEST(ArrivalLag, SaysARowStampedAfterItArrived) {
  ArrivalLag l;
  EXPECT_EQ(l.mean_s(), 0.0);
  l.add(10.0, 9.98);    // 20 ms on the way
  l.add(10.1, 10.0995);  // rounding of the stamp: not ahead
  l.add(10.2, 10.25);   // 50 ms ahead
  EXPECT_EQ(l.n, 3u);
  EXPECT_EQ(l.ahead, 1u);
  EXPECT_NEAR(l.min_s, -0.05, 1e-9);
  EXPECT_NEAR(l.max_s, 0.02, 1e-9);
  EXPECT_NEAR(l.mean_s(), (0.02 + 0.0005 - 0.05) / 3.0, 1e-9);
}

TEST(LinkTrack, SurvivesFuzzedBytes) {
  std::printf("seed %u\n", kSeed);
  std::mt19937 rng(kSeed);
  const std::string good = fromHex(kNooploopNodeFrame2) + encodeLinkTrackFrame(2, 77, {{2, 5, 3.0, -80, -80, 70}});
  LinkTrackDecoder d({1, 200.0, 0.1, 10.0});
  DecodeStats st;
  std::vector<RangeSample> out;
  for (int i = 0; i < 3000; ++i) {
    std::string chunk = mutated(good, rng, 4);
    if (rng() % 20 == 0) chunk = "\x55\x04" + std::string(rng() % 4000, '\x55');  // headers everywhere
    for (std::size_t off = 0; off < chunk.size();) {
      const std::size_t n = std::min<std::size_t>(chunk.size() - off, 1 + rng() % 200);
      d.process(std::string_view(chunk).substr(off, n), 1.0 + i * 0.1, out, st);
      off += n;
    }
  }
  for (const auto& s : out) {
    EXPECT_TRUE(std::isfinite(s.range));
    EXPECT_GT(s.range, 0.0);
    EXPECT_LE(s.range, 200.0);
    EXPECT_LT(s.peer, 256u);
  }
  EXPECT_EQ(st.samples, out.size());
  EXPECT_GT(st.samples, 4000u) << "most frames are whole";
  EXPECT_GT(st.bad_checksum, 0u);
}

namespace {
// A device whose crystal runs `skew` fast, 10 lines a second, each received
// 2 ms plus an exponential 4 ms after its event, 1 % of them 0.1-0.3 s late (a
// USB hiccup), in order.
struct SimDevice {
  double skew = 50e-6, dev0 = 1234.5;
  std::mt19937 rng{kSeed};
  std::exponential_distribution<double> delay{1.0 / 0.004};
  std::uniform_real_distribution<double> u{0.0, 1.0};
  double last_rx = -1e9;
  double devTime(double t) const { return dev0 + t * (1.0 + skew); }
  // A line cannot overtake the one before it: a late line holds up the next.
  double receive(double t) {
    double d = 0.002 + delay(rng);
    if (u(rng) < 0.01) d += 0.1 + 0.2 * u(rng);
    last_rx = std::max(last_rx, t + d);
    return last_rx;
  }
};
}  // namespace

TEST(DeviceClock, FollowsAFastCrystalByTheLeastDelay) {
  std::printf("seed %u\n", kSeed);
  SimDevice dev;
  DeviceClock clock;
  double first_offset = 0.0;  // what the first sample alone gives (the mapping before)
  double worst = 0.0, worst_fixed = 0.0, last = -1e9;
  for (int i = 0; i < 36000; ++i) {  // an hour
    const double t = 0.1 * i;
    // The first 3 s were buffered before the host read them, all at once.
    const double rx = i < 30 ? dev.receive(3.0) : dev.receive(t);
    const auto m = clock.map(dev.devTime(t), rx);
    ASSERT_TRUE(m.t) << i;
    EXPECT_LE(*m.t, rx) << "stamped after it was received, sample " << i;
    EXPECT_GE(*m.t, last) << "a stamp went back, sample " << i;
    last = *m.t;
    if (i == 0) first_offset = rx - dev.devTime(t);
    if (t >= 30.0) {
      worst = std::max(worst, std::abs(*m.t - (t + 0.002)));  // the fixed 2 ms cannot be seen
      worst_fixed = std::max(worst_fixed, std::abs(dev.devTime(t) + first_offset - t));
    }
  }
  std::printf("an hour at +50 ppm: worst stamp error %.2f ms, rate error fitted %.2f ppm; mapped at the first "
              "sample %.0f ms\n", worst * 1e3, clock.skew() * 1e6, worst_fixed * 1e3);
  EXPECT_LT(worst, 0.001);
  EXPECT_GT(worst_fixed, 0.15);  // the fixed mapping: 3 s stale plus 180 ms of drift
  ASSERT_TRUE(clock.skewFitted());
  EXPECT_NEAR(clock.skew() * 1e6, -50.0, 2.0);  // host minus device falls as the device runs fast
  EXPECT_EQ(clock.hostSteps(), 0u) << "late lines are not clock steps";
}

TEST(DeviceClock, TellsRestartsAndHostClockSteps) {
  std::printf("seed %u\n", kSeed);
  SimDevice dev;
  DeviceClock clock;
  double host_error = 0.0, dev_restart = 0.0;
  std::vector<std::pair<int, DeviceClock::Event>> events;
  double worst_after = 0.0;
  for (int i = 0; i < 24000; ++i) {
    const double t = 0.1 * i;
    if (i == 6000) host_error = -5.0;  // chrony sets the host clock back by 5 s
    if (i == 12000) host_error = 0.0;  // and forward again
    if (i == 18000) dev_restart = dev.devTime(t) - 0.5;  // the device restarts: its clock from 0.5 s
    const double rx = dev.receive(t) + host_error;
    const auto m = clock.map(dev.devTime(t) - dev_restart, rx);
    if (m.event != DeviceClock::Event::kNone) events.emplace_back(i, m.event);
    ASSERT_TRUE(m.t);
    // Each new mapping starts from one sample, and the forward step shows only
    // in the first whole bucket after it.
    const bool settling = (i >= 6000 && i < 6000 + 20) || (i >= 12000 && i < 12000 + 110) ||
                          (i >= 18000 && i < 18000 + 20);
    if (i > 300 && !settling) worst_after = std::max(worst_after, std::abs(*m.t - (t + 0.002 + host_error)));
  }
  ASSERT_EQ(events.size(), 4u);
  EXPECT_EQ(events[0], std::make_pair(0, DeviceClock::Event::kStarted));
  EXPECT_EQ(events[1], std::make_pair(6000, DeviceClock::Event::kHostStepBack));  // at once
  EXPECT_EQ(events[2].second, DeviceClock::Event::kHostStepForward);
  EXPECT_GE(events[2].first, 12000);
  EXPECT_LE(events[2].first, 12000 + 100) << "within two buckets";
  EXPECT_EQ(events[3], std::make_pair(18000, DeviceClock::Event::kDeviceReset));
  EXPECT_EQ(clock.hostSteps(), 2u);
  std::printf("stamp error apart from settling: %.2f ms\n", worst_after * 1e3);
  EXPECT_LT(worst_after, 0.002);
  // A small step back of the device is dropped; so is a stamp that is not finite.
  const double d = dev.devTime(2400.0) - dev_restart;
  EXPECT_EQ(clock.map(d - 1.0, 2400.0).event, DeviceClock::Event::kBackwards);
  EXPECT_FALSE(clock.map(d - 1.0, 2400.0).t);
  EXPECT_EQ(clock.map(std::nan(""), 2400.0).event, DeviceClock::Event::kInvalid);
}

TEST(Decoders, SurviveFuzzedBytes) {
  std::printf("seed %u\n", kSeed);
  std::mt19937 rng(kSeed);
  const std::string good = std::string(kLec) + kLes + formatCovorLine(5, true, 1, 3.0, -80, -80);
  for (int proto = 0; proto < 2; ++proto) {
    auto d = makeDecoder(proto ? "covor" : "dwm1001", {1, 200.0, 0.1, 10.0});
    LineSplitter split(256);
    DecodeStats st;
    std::vector<RangeSample> out;
    for (int i = 0; i < 3000; ++i) {
      const std::string chunk = mutated(good, rng, 6);
      // Feed in random-sized pieces (partial lines).
      std::size_t off = 0;
      while (off < chunk.size()) {
        const std::size_t n = std::min<std::size_t>(chunk.size() - off, 1 + rng() % 40);
        std::vector<std::string> lines;
        split.process(std::string_view(chunk).substr(off, n), lines, st);
        for (const auto& l : lines) d->process(l, 1.0, out, st);
        off += n;
      }
    }
    for (const auto& s : out) {
      EXPECT_TRUE(std::isfinite(s.range));
      EXPECT_GT(s.range, 0.0);
      EXPECT_LE(s.range, 200.0);
    }
    EXPECT_GT(st.samples, 0u);
    EXPECT_GT(st.rejected(), 0u);
  }
}

namespace {
using covor::test::Pty;

double wallClock() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

TEST(DeviceClock, SurvivesAnyStamps) {
  // Random walks with jumps either way, huge and non-finite values: every
  // mapped stamp is finite, and within a mapping the stamps never go back.
  std::printf("seed %u\n", kSeed);
  std::mt19937 rng(kSeed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  DeviceClock clock;
  double dev = 0, host = 0, last = -1e300;
  std::size_t given = 0;
  for (int i = 0; i < 50000; ++i) {
    const double r = u(rng);
    dev += r < 0.02 ? (u(rng) - 0.7) * 1e4 : 0.1 * u(rng);
    host += r > 0.98 ? (u(rng) - 0.5) * 1e3 : 0.1 * u(rng);
    double d = dev, h = host;
    if (u(rng) < 0.01) d = std::nan("");
    if (u(rng) < 0.01) h = u(rng) < 0.5 ? 1e300 : -std::numeric_limits<double>::infinity();
    const auto m = clock.map(d, h);
    if (!m.t) continue;
    ++given;
    ASSERT_TRUE(std::isfinite(*m.t)) << i;
    if (m.event == DeviceClock::Event::kNone) {
      ASSERT_GE(*m.t, last) << i;
    }
    last = *m.t;
  }
  EXPECT_GT(given, 40000u);
}

TEST(SerialSource, PtyEndToEndWithUnplugAndReplug) {
  const auto link = std::filesystem::temp_directory_path() / ("covor_uwb_" + std::to_string(::getpid()));
  std::filesystem::remove(link);
  auto pty = std::make_unique<Pty>();
  std::filesystem::create_symlink(pty->slave_name, link);  // like /dev/serial/by-id/...

  SerialSourceConfig cfg;
  cfg.device = link.string();
  cfg.protocol = "covor";
  cfg.backoff_initial_s = 0.02;
  cfg.backoff_max_s = 0.2;
  cfg.decoder = {5, 200.0, 0.1, 10.0};
  SerialSource src(cfg, wallClock, nullptr);
  std::vector<RangeSample> out;
  auto pump = [&](std::size_t want, double max_s) {
    const double t0 = wallClock();
    while (out.size() < want && wallClock() - t0 < max_s) src.poll(std::chrono::milliseconds(20), out);
  };
  src.poll(std::chrono::milliseconds(10), out);  // opens
  ASSERT_TRUE(src.connected());
  // A line split over two writes, garbage in between, then more lines.
  const std::string l1 = formatCovorLine(100, false, 2, 10.0, -80, -81);
  pty->write(l1.substr(0, 9));
  src.poll(std::chrono::milliseconds(20), out);
  pty->write(l1.substr(9) + "\x01\x02garbage$CVR,zz*00\r\n");
  pty->write(formatCovorLine(200, true, 4, 3.5, -75, -76));
  pump(2, 2.0);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_NEAR(out[0].range, 10.0, 1e-9);
  EXPECT_EQ(out[1].peer, 4u);
  EXPECT_GE(src.stats().decode.rejected(), 1u);

  // Unplug: the device disappears. The reader notices, keeps polling without
  // blocking, and reconnects when a device shows up at the same path.
  pty.reset();
  std::filesystem::remove(link);
  const double t_unplug = wallClock();
  for (int i = 0; i < 20; ++i) src.poll(std::chrono::milliseconds(10), out);
  EXPECT_LT(wallClock() - t_unplug, 2.0) << "poll must honour its timeout";
  EXPECT_FALSE(src.connected());
  EXPECT_GE(src.stats().disconnects, 1u);
  pty = std::make_unique<Pty>();
  std::filesystem::create_symlink(pty->slave_name, link);
  const double t0 = wallClock();
  while (!src.connected() && wallClock() - t0 < 3.0) src.poll(std::chrono::milliseconds(20), out);
  ASSERT_TRUE(src.connected());
  pty->write(formatCovorLine(300, true, 4, 3.6, -75, -76));
  pump(3, 2.0);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_NEAR(out[2].range, 3.6, 1e-9);
  EXPECT_GE(src.stats().reopens, 2u);
  std::filesystem::remove(link);
}

TEST(SerialSource, DropsWhatWasBufferedBeforeTheOpenAndStampsOnlyForward) {
  const auto link = std::filesystem::temp_directory_path() / ("covor_uwb_fwd_" + std::to_string(::getpid()));
  std::filesystem::remove(link);
  Pty pty;
  std::filesystem::create_symlink(pty.slave_name, link);
  // Written before the reader opens the port: stale, however it is stamped.
  pty.write(kLec);
  SerialSourceConfig cfg;
  cfg.device = link.string();
  cfg.protocol = "dwm1001";  // stamped with the host receive time
  cfg.latency_s = 0.02;      // less the device's ranging cycle
  cfg.decoder = {5, 200.0, 0.1, 10.0};
  double host = 100.0;  // the host clock, set by the test
  SerialSource src(cfg, [&] { return host; }, nullptr);
  std::vector<RangeSample> out;
  src.poll(std::chrono::milliseconds(10), out);  // opens
  ASSERT_TRUE(src.connected());
  EXPECT_TRUE(src.stats().connected);
  auto lineAt = [&](double t) {
    host = t;
    const std::size_t before = out.size();
    pty.write(kLec);
    const double t0 = wallClock();
    while (out.size() == before && wallClock() - t0 < 1.0) src.poll(std::chrono::milliseconds(20), out);
    return out.size() - before;
  };
  EXPECT_EQ(lineAt(100.0), 4u) << "only the line written after the open";
  EXPECT_EQ(src.stats().decode.samples, 4u);
  EXPECT_EQ(lineAt(97.0), 0u) << "the host clock was set back 3 s: dropped until it passes 100 s";
  EXPECT_EQ(src.stats().decode.clock_back, 4u);
  EXPECT_EQ(lineAt(100.5), 4u);
  EXPECT_NEAR(out.back().t, 100.5 - 0.02, 1e-12);
  EXPECT_EQ(src.stats().decode.samples, 8u);
  std::filesystem::remove(link);
}

TEST(CsvReplay, RoundTripAndBadRows) {
  const auto path = (std::filesystem::temp_directory_path() / "covor_test_ranges.csv").string();
  std::vector<RangeSample> in(3);
  in[0] = {1, RangeSample::PeerKind::kAgent, 2, 0.5, 10.25, 0.1};
  in[1] = {1, RangeSample::PeerKind::kAnchor, 0, 0.6, 30.5, 0.2, -80.0, -83.5};
  in[2] = {2, RangeSample::PeerKind::kAgent, 1, 0.7, 11.0, 0.1};
  writeCsv(path, in);
  {
    std::ofstream f(path, std::ios::app);
    f << "0.8,1,agent,2,nan,0.1\n0.9,1,robot,2,1.0,0.1\nnot,a,row\n0.1,1,agent,2,1.0,0.1\n1.0,1,agent,2,-4,0.1\n";
  }
  CsvReplaySource src(path);
  EXPECT_EQ(src.all().size(), 3u);
  EXPECT_EQ(src.stats().decode.garbled, 2u);
  EXPECT_EQ(src.stats().decode.impossible, 2u);
  EXPECT_EQ(src.stats().decode.backwards, 1u);
  std::vector<RangeSample> out;
  EXPECT_EQ(src.pollUntil(0.55, out), 1u);
  EXPECT_EQ(src.pollUntil(10, out), 2u);
  EXPECT_TRUE(src.finished());
  EXPECT_NEAR(out[1].fp_power_dbm, -83.5, 1e-9);
  EXPECT_EQ(out[1].peer_kind, RangeSample::PeerKind::kAnchor);
  EXPECT_THROW(CsvReplaySource("/nonexistent.csv"), std::runtime_error);
}

