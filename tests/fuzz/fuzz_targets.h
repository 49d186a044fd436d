// Fuzz targets: each takes arbitrary bytes and drives one input boundary of
// CoVOR (UWB device lines, peers' samples into the swarm graph and solver,
// configuration files, trajectory files, another VO's poses, peers' statuses,
// systemd unit files).
// They return normally for every
// input; a broken invariant aborts (FUZZ_CHECK), so that libFuzzer
// (tests/fuzz/libfuzzer_main.cc, -DCOVOR_FUZZ=ON with clang) and the
// deterministic corpus test (tests/test_fuzz.cc, in the normal suite) both
// catch it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

namespace covor::fuzz {

/// Bytes -> LineSplitter -> the DWM1001 and CoVOR line decoders and a range
/// pipe's rows, and the LinkTrack decoder (NodeFrame2, NodeFrame3, TagFrame0), on the same reads.
void uwbLines(const std::uint8_t* data, std::size_t size);
/// Bytes -> a script of keyframes, ranges, duplicates and updates from three
/// agents, with extreme and non-finite values mixed in, into a SwarmGraph and
/// its FusionSolver.
void swarmGraph(const std::uint8_t* data, std::size_t size);
/// Bytes -> own measurements of any value through the wire conversion, and
/// raw DDS message structs from peers through fromMsg, into a SwarmGraph.
void wireSamples(const std::uint8_t* data, std::size_t size);
/// Bytes -> a JSON file -> parseAgentConfig (a ConfigError or a valid config).
void agentConfig(const std::uint8_t* data, std::size_t size);
/// Bytes -> a trajectory file -> the KITTI and TUM readers.
void trajectoryFile(const std::uint8_t* data, std::size_t size);
/// Bytes -> the measurement journal's decoder, its file writer and a graph.
void journalFile(const std::uint8_t* data, std::size_t size);
/// Bytes -> a range log (CSV) -> ranging::CsvReplaySource: every row taken
/// or counted, the samples in order and plausible.
void rangeLog(const std::uint8_t* data, std::size_t size);
/// Bytes -> an image folder's calib.txt, times.txt, TUM rgb.txt and EuRoC
/// data.csv -> vo::openKitti, openTum, openEuroc and their frames.
void imageFolders(const std::uint8_t* data, std::size_t size);
/// Bytes -> ROS 2 odometry messages of any value -> net::fromRos -> the
/// keyframing stage of another VO's poses (vo::ExternalOdometry).
void externalOdometry(const std::uint8_t* data, std::size_t size);
/// Bytes -> peers' statuses (honest or forged stamps and echoes), other
/// samples, silences and own statuses -> net::exchangeFor, EchoScheduler,
/// ClockOffsetEstimator and PeerLiveness, as the swarm link drives them.
void peerClocks(const std::uint8_t* data, std::size_t size);
/// Bytes -> a systemd unit file and a drop-in -> the unit's [Service]
/// settings, its sandbox (agent::sandboxOf) and --check's judgement of a few
/// paths and credentials under it.
void serviceUnit(const std::uint8_t* data, std::size_t size);
/// Bytes -> a Cyclone configuration list and its XML (net/cyclone_config.h),
/// and the credentials' PEM and permissions texts (agent/credential_dates.h).
void configTexts(const std::uint8_t* data, std::size_t size);

[[noreturn]] inline void fuzzFail(const char* what, const char* file, int line) {
  std::fprintf(stderr, "%s:%d: fuzz invariant broken: %s\n", file, line, what);
  std::abort();
}

}  // namespace covor::fuzz

#define FUZZ_CHECK(cond) \
  ((cond) ? (void)0 : ::covor::fuzz::fuzzFail(#cond, __FILE__, __LINE__))
