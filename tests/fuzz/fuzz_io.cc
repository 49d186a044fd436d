// Fuzz targets: UWB device lines, configuration files, trajectory files,
// image folders' lists and calibrations, systemd unit files.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "covor/agent/agent_config.h"
#include "covor/agent/credential_dates.h"
#include "covor/agent/journal.h"
#include "covor/agent/service_check.h"
#include "covor/agent/service_unit.h"
#include "covor/fusion/swarm_graph.h"
#include "covor/net/cyclone_config.h"
#include "covor/ranging/line_protocols.h"
#include "covor/ranging/linktrack.h"
#include "covor/ranging/pipe_source.h"
#include "covor/ranging/range_source.h"
#include "covor/vo/frame_source.h"
#include "covor/vo/trajectory_io.h"
#include "fuzz_targets.h"

namespace covor::fuzz {
namespace {

/// A temporary file holding the bytes, removed at scope exit.
class TempFile {
 public:
  TempFile(const std::uint8_t* data, std::size_t size, const char* suffix) {
    std::string tmpl = std::string("/tmp/covor-fuzz-XXXXXX") + suffix;
    const int fd = mkstemps(tmpl.data(), static_cast<int>(std::string(suffix).size()));
    FUZZ_CHECK(fd >= 0);
    std::size_t done = 0;
    while (done < size) {
      const ssize_t w = ::write(fd, data + done, size - done);
      FUZZ_CHECK(w > 0);
      done += static_cast<std::size_t>(w);
    }
    ::close(fd);
    path_ = tmpl;
  }
  ~TempFile() { ::unlink(path_.c_str()); }
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

/// A temporary directory, removed with what it holds at scope exit.
class TempDir {
 public:
  TempDir() {
    std::string tmpl = "/tmp/covor-fuzz-dir-XXXXXX";
    FUZZ_CHECK(mkdtemp(tmpl.data()) != nullptr);
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

/// Reads every frame of `src`: times finite and increasing, as many frames as
/// `expected` when it is given.
void checkFrames(vo::FrameSource& src, std::size_t expected) {
  std::size_t n = 0;
  double last = -INFINITY;
  while (auto f = src.next()) {
    FUZZ_CHECK(f->index == n);
    FUZZ_CHECK(std::isfinite(f->t) && f->t > last);
    FUZZ_CHECK(f->gray.empty() == !f->error.empty());
    last = f->t;
    ++n;
  }
  FUZZ_CHECK(expected == 0 || n == expected);
}

void checkCamera(const vo::PinholeCamera& c) {
  FUZZ_CHECK(std::isfinite(c.fx) && c.fx > 0 && std::isfinite(c.fy) && c.fy > 0);
  FUZZ_CHECK(std::isfinite(c.cx) && std::isfinite(c.cy) && std::isfinite(c.baseline));
}

/// Only names in the folder itself (the images that a list names are read,
/// and a name such as /dev/zero would be read for ever).
bool plainNames(const std::string& list) { return list.find('/') == std::string::npos; }

void checkSamples(const std::vector<ranging::RangeSample>& out, const ranging::DecoderConfig& c) {
  for (const auto& s : out) {
    FUZZ_CHECK(std::isfinite(s.t));
    FUZZ_CHECK(std::isfinite(s.range) && s.range >= 0.0 && s.range <= c.max_range);
    FUZZ_CHECK(std::isfinite(s.sigma) && s.sigma > 0.0);
    FUZZ_CHECK(s.agent == c.agent);
  }
}

}  // namespace

void uwbLines(const std::uint8_t* data, std::size_t size) {
  ranging::DecoderConfig c;
  c.agent = 3;
  // The first byte splits the input into chunks, as reads from a serial port do.
  const std::size_t chunk = size == 0 ? 1 : 1 + data[0] % 64;
  for (const std::string protocol : {"dwm1001", "covor"}) {
    auto decoder = ranging::makeDecoder(protocol, c);
    FUZZ_CHECK(decoder != nullptr);
    ranging::LineSplitter split(256);
    ranging::DecodeStats stats;
    std::vector<std::string> lines;
    std::vector<ranging::RangeSample> out;
    double t_host = 100.0;
    for (std::size_t i = 0; i < size; i += chunk) {
      const std::size_t n = std::min(chunk, size - i);
      lines.clear();
      split.process(std::string_view(reinterpret_cast<const char*>(data) + i, n), lines, stats);
      for (const auto& line : lines) {
        FUZZ_CHECK(line.size() <= 256);
        t_host += 0.01;
        decoder->process(line, t_host, out, stats);
      }
    }
    checkSamples(out, c);
    FUZZ_CHECK(stats.samples == out.size());
  }
  // A stream decoder on the same reads: a range pipe's rows (Unix time), and
  // the binary LinkTrack frames (NodeFrame2, NodeFrame3, TagFrame0).
  const auto stream = [&](ranging::StreamDecoder& decoder, bool rows) {  // rows: stamps the pipe's rule bounds
    ranging::DecodeStats stats;
    std::vector<ranging::RangeSample> out;
    double t_host = 100.0;
    for (std::size_t i = 0; i < size; i += chunk) {
      t_host += 0.01;
      decoder.process(std::string_view(reinterpret_cast<const char*>(data) + i, std::min(chunk, size - i)), t_host,
                      out, stats);
    }
    decoder.finish(t_host, out, stats);
    if (rows)
      for (const auto& s : out) FUZZ_CHECK(s.t <= t_host + 1.0);  // none from the future
    checkSamples(out, c);
    FUZZ_CHECK(stats.samples == out.size());
  };
  ranging::PipeSourceConfig pc;
  pc.agent = c.agent;
  ranging::LineStreamDecoder pipe(
      std::make_unique<ranging::PipeRowDecoder>(pc, [](double unix_t) { return unix_t - 1.8e9; }), 256);
  stream(pipe, true);
  ranging::LinkTrackDecoder linktrack(c);
  stream(linktrack, false);
}

void agentConfig(const std::uint8_t* data, std::size_t size) {
  TempFile f(data, size, ".json");
  config::EffectiveConfig effective;
  try {
    const agent::AgentConfig c = agent::parseAgentConfig(f.path(), &effective);
    FUZZ_CHECK(c.rate > 0.0 && std::isfinite(c.rate));
    FUZZ_CHECK(c.domain_id <= 232);
    FUZZ_CHECK(c.output_period_s > 0.0 && c.flush_period_s > 0.0);
  } catch (const config::ConfigError& e) {
    FUZZ_CHECK(!e.path().empty());
    return;
  }
  // What --print-config prints is a configuration that parses to the same
  // settings and prints the same.
  const std::string printed = effective.json().dump();
  TempFile again(reinterpret_cast<const std::uint8_t*>(printed.data()), printed.size(), ".json");
  config::EffectiveConfig effective2;
  bool parses = true;
  try {
    agent::parseAgentConfig(again.path(), &effective2);
  } catch (const config::ConfigError& e) {
    std::fprintf(stderr, "the configuration in effect is refused: %s\n", e.what());
    parses = false;
  }
  FUZZ_CHECK(parses);
  FUZZ_CHECK(effective2.json() == effective.json());
}

void trajectoryFile(const std::uint8_t* data, std::size_t size) {
  TempFile f(data, size, ".txt");
  auto check = [](const vo::Trajectory& traj) {
    for (const auto& p : traj) {
      FUZZ_CHECK(std::isfinite(p.t));
      FUZZ_CHECK(p.S_W_C.translation().allFinite() && p.S_W_C.quat().coeffs().allFinite());
      FUZZ_CHECK(std::abs(p.S_W_C.quat().norm() - 1.0) < 1e-6);
    }
  };
  try {
    check(vo::readKitti(f.path()));
  } catch (const std::runtime_error&) {
  }
  try {
    check(vo::readTum(f.path()));
  } catch (const std::runtime_error&) {
  }
  try {
    check(vo::readAny(f.path()));
  } catch (const std::runtime_error&) {
  }
}

namespace {
// The checksums of a journal as if it had been written so: without them a
// mutated input almost never gets past the header's CRC.
std::vector<std::uint8_t> withValidCrcs(const std::uint8_t* data, std::size_t n) {
  std::vector<std::uint8_t> b(data, data + n);
  auto put = [&](std::size_t at, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) b[at + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(v >> (8 * i));
  };
  if (n < agent::kJournalHeaderBytes) return b;
  put(agent::kJournalHeaderBytes - 4, agent::crc32(b.data(), agent::kJournalHeaderBytes - 4));
  std::size_t off = agent::kJournalHeaderBytes;
  while (off + 13 <= n) {
    std::uint32_t len = 0;
    for (int i = 0; i < 4; ++i) len |= std::uint32_t{b[off + 5 + static_cast<std::size_t>(i)]} << (8 * i);
    if (len > n || off + 13 + len > n) break;
    put(off + 9 + len, agent::crc32(b.data() + off, 9 + len));
    off += 13 + len;
  }
  return b;
}
}  // namespace

void journalFile(const std::uint8_t* raw, std::size_t raw_size) {
  // The first byte chooses: the bytes as they are, or with their checksums made valid.
  if (raw_size == 0) return;
  const std::vector<std::uint8_t> fixed = (raw[0] & 1) ? withValidCrcs(raw + 1, raw_size - 1)
                                                       : std::vector<std::uint8_t>(raw + 1, raw + raw_size);
  const std::uint8_t* data = fixed.data();
  const std::size_t size = fixed.size();
  const agent::JournalDecode d = agent::decodeJournal(data, size);
  FUZZ_CHECK(d.good_bytes <= size);
  if (d.header != agent::JournalDecode::Header::kOk) {
    FUZZ_CHECK(d.entries.empty() && d.statuses.empty());
  } else {
    // What decodes is exactly the prefix it came from: encoding it again gives
    // the same bytes.
    std::vector<std::uint8_t> again;
    agent::encodeHeader(again, d.agent, d.fingerprint, d.epoch, d.version);
    std::size_t next_status = 0;
    const auto statusesBefore = [&](std::size_t entries) {
      while (next_status < d.statuses.size() && d.statuses[next_status].entries_before == entries)
        agent::encodeStatus(again, d.statuses[next_status++]);
    };
    for (std::size_t i = 0; i < d.entries.size(); ++i) {
      statusesBefore(i);
      agent::encodeEntry(again, d.entries[i]);
    }
    statusesBefore(d.entries.size());
    FUZZ_CHECK(next_status == d.statuses.size());
    FUZZ_CHECK(d.version >= 2 || d.statuses.empty());
    FUZZ_CHECK(again.size() == d.good_bytes);
    FUZZ_CHECK(std::equal(again.begin(), again.end(), data));
    FUZZ_CHECK(d.good_bytes == size || d.torn || !d.damage.empty());
    FUZZ_CHECK(!(d.torn && !d.damage.empty()));
    // As a file: the writer restores the same entries, keeps it (or aside
    // when damaged) and appends after the good prefix.
    TempFile f(data, size, ".covor");
    try {
      agent::JournalLoad load;
      {
        agent::JournalWriter w(f.path(), d.agent, d.fingerprint, d.epoch, &load);
        FUZZ_CHECK(load.entries.size() == d.entries.size());
        FUZZ_CHECK(load.statuses.size() == d.statuses.size() && load.version == d.version);
        FUZZ_CHECK(load.damaged_bytes == (d.damage.empty() ? 0 : size - d.good_bytes));
        if (!d.entries.empty()) w.append(d.entries.front());
      }
      agent::JournalLoad again_load;
      agent::JournalWriter w2(f.path(), d.agent, d.fingerprint, d.epoch, &again_load);
      FUZZ_CHECK(again_load.entries.size() == d.entries.size() + (d.entries.empty() ? 0 : 1));
      FUZZ_CHECK(again_load.torn_bytes == 0 && again_load.damaged_bytes == 0);
    } catch (const agent::JournalError&) {
      FUZZ_CHECK(false);  // a valid header of these parameters is never refused
    }
    ::unlink((f.path() + ".damaged").c_str());
    // Into a graph, as a restart feeds it: validated like any sample.
    fusion::AgentSetup a, b;
    a.id = 1;
    b.id = 2;
    fusion::SwarmGraph g(fusion::GraphConfig{}, {a, b}, {fusion::Anchor{}});
    for (const auto& e : d.entries) {
      if (const auto* k = std::get_if<fusion::KeyframeMeasurement>(&e.value)) g.addKeyframe(*k);
      if (const auto* i = std::get_if<fusion::InterRangeMeasurement>(&e.value)) g.addInterRange(*i);
      if (const auto* r = std::get_if<fusion::AnchorRangeMeasurement>(&e.value)) g.addAnchorRange(*r);
    }
    FUZZ_CHECK(g.pendingConsistent());
  }
}

}  // namespace covor::fuzz

namespace covor::fuzz {

void imageFolders(const std::uint8_t* data, std::size_t size) {
  // The input is up to three parts, split at NUL bytes: a KITTI calib.txt, a
  // times.txt that is also a TUM rgb.txt, and a EuRoC data.csv.
  const std::string in(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> parts(1);
  for (const char c : in) {
    if (c == '\0' && parts.size() < 3) parts.emplace_back();
    else parts.back() += c;
  }
  namespace fs = std::filesystem;
  const TempDir d;
  const fs::path kitti = d.path() / "kitti";
  for (const char* side : {"image_0", "image_1"}) {
    fs::create_directories(kitti / side);
    for (const char* f : {"000000.png", "000001.png", "000002.png"}) std::ofstream(kitti / side / f) << "x";
  }
  std::ofstream(kitti / "calib.txt") << parts[0];
  if (parts.size() > 1) std::ofstream(kitti / "times.txt") << parts[1];
  for (const bool stereo : {false, true}) {
    try {
      auto src = vo::openKitti(kitti.string(), stereo);
      checkCamera(src->camera());
      FUZZ_CHECK(!stereo || src->camera().baseline > 0);
      checkFrames(*src, 3);
    } catch (const std::runtime_error&) {
    }
  }
  const vo::PinholeCamera cam{500, 500, 320, 240, 0};
  if (parts.size() > 1) {
    std::ofstream(d.path() / "rgb.txt") << parts[1];
    try {
      auto src = vo::openTum(d.path().string(), cam);
      if (plainNames(parts[1])) checkFrames(*src, 0);
    } catch (const std::runtime_error&) {
    }
  }
  if (parts.size() > 2) {
    fs::create_directories(d.path() / "mav0" / "cam0");
    std::ofstream(d.path() / "mav0" / "cam0" / "data.csv") << parts[2];
    try {
      auto src = vo::openEuroc(d.path().string(), cam);
      if (plainNames(parts[2])) checkFrames(*src, 0);
    } catch (const std::runtime_error&) {
    }
  }
}

}  // namespace covor::fuzz

namespace covor::fuzz {

void rangeLog(const std::uint8_t* data, std::size_t size) {
  TempFile f(data, size, ".csv");
  constexpr double kMaxRange = 200.0;
  ranging::CsvReplaySource src(f.path(), kMaxRange);
  const auto& st = src.stats().decode;
  FUZZ_CHECK(st.lines == st.samples + st.garbled + st.impossible + st.backwards);
  std::vector<ranging::RangeSample> out;
  FUZZ_CHECK(src.pollUntil(INFINITY, out) == st.samples && out.size() == st.samples);
  double last = -INFINITY;
  for (const auto& s : out) {
    FUZZ_CHECK(std::isfinite(s.t) && s.t >= last);
    FUZZ_CHECK(std::isfinite(s.range) && s.range > 0 && s.range <= kMaxRange);
    FUZZ_CHECK(std::isfinite(s.sigma) && s.sigma > 0);
    last = s.t;
  }
}

void configTexts(const std::uint8_t* data, std::size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> xml;
  for (const auto& part : net::cycloneConfigParts(bytes)) {
    FUZZ_CHECK(part.text.find(',') == std::string::npos);
    if (part.is_xml) FUZZ_CHECK(part.text[0] == '<');  // a file's name may be anything (file://<x)
    if (part.is_xml) xml.push_back(part.text);
  }
  xml.push_back(bytes);  // and the whole as one text
  for (const auto& t : xml)
    for (const auto& id : net::cycloneDomainIds(t)) FUZZ_CHECK(net::cycloneDomainApplies(id, 7) || id != "any");
  for (const std::uint32_t d : {0u, 7u, 232u}) {
    const auto trace = net::cycloneTraceFile(xml, d);
    FUZZ_CHECK(!trace || trace->size() <= bytes.size() + 14);  // at most "cyclonedds.log"
  }
  (void)net::cycloneConfigRefusal(bytes);
  // The PEM and permissions readers: a validity never before 1900 or
  // beyond 9999 (the DER and XML forms cannot say more), give or take a
  // zone offset of up to 14 h.
  auto plausible = [](std::optional<std::int64_t> t) {
    return !t || (*t >= -2208988800LL - 50400 && *t <= 253402300800LL + 50400);
  };
  for (const auto& v : agent::pemCertificateValidity(bytes)) FUZZ_CHECK(plausible(v.not_before) && plausible(v.not_after));
  FUZZ_CHECK(plausible(agent::pemCrlNextUpdate(bytes)));
  const auto p = agent::permissionsValidity(bytes);
  FUZZ_CHECK(plausible(p.not_before) && plausible(p.not_after));
  if (p.not_after) FUZZ_CHECK(agent::utcDate(*p.not_after).size() >= 10);
}

void serviceUnit(const std::uint8_t* data, std::size_t size) {
  // A unit file and a drop-in (split at the first NUL), as systemd would load
  // them, into the sandbox and --check's judgement of a few fixed paths.
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  const auto nul = bytes.find('\0');
  agent::ServiceUnit u;
  u.name = "covor-agent.service";
  agent::parseUnitText(bytes.substr(0, nul), "unit", u);
  if (nul != std::string::npos) agent::parseUnitText(bytes.substr(nul + 1), "drop-in", u);
  for (const auto& st : u.settings) {
    FUZZ_CHECK(!st.key.empty() && st.line >= 1);
    FUZZ_CHECK(st.value.find('\n') == std::string::npos && st.key.find('\n') == std::string::npos);
  }
  const agent::ServiceSandbox box = agent::sandboxOf(u);
  for (const auto& r : box.rules) FUZZ_CHECK(std::filesystem::path(r.path).is_absolute());
  for (const auto& b : box.binds)
    FUZZ_CHECK(std::filesystem::path(b.source).is_absolute() && std::filesystem::path(b.dest).is_absolute());
  if (const auto c = agent::unitConfigPath(u)) FUZZ_CHECK(std::filesystem::path(*c).is_absolute());
  using Need = agent::ServicePath::Need;
  const std::vector<agent::ServicePath> paths = {{"/scenario/gt", "/etc/covor/gt.txt", Need::kRead},
                                                 {"/output_dir", "/var/lib/covor/out", Need::kWriteDir},
                                                 {"/ranging/device", "/dev/null", Need::kReadWrite},
                                                 {"/odometry/trajectory", "rel/poses.txt", Need::kRead}};
  for (const auto& line : agent::serviceProblems(paths, box)) FUZZ_CHECK(line.rfind("/", 0) == 0);
  const std::vector<agent::AgentConfig::Credential> named = {
      {"/dds_security/private_key", "/run/credentials/covor-agent.service/agent.key"},
      {"/dds_security/crl", "/run/credentials/other.service/crl.pem"}};
  const auto checks = agent::credentialChecks(named, box, {});
  FUZZ_CHECK(checks.size() == named.size() && checks[1].start_fails);
  // The same bytes as an EnvironmentFile=, and substituted into a command.
  const auto env = agent::parseEnvironmentFile(bytes);
  std::map<std::string, std::string> vars;
  for (const auto& [k, v] : env) {
    FUZZ_CHECK(!k.empty() && k.find_first_of("= \t\n") == std::string::npos);
    vars[k] = v;
  }
  std::vector<std::string> unset;
  const auto argv = agent::expandCommand(agent::unitWords(bytes.substr(0, nul)), vars, unset);
  for (const auto& n : unset) FUZZ_CHECK(vars.count(n) == 0);
  (void)argv;
}

}  // namespace covor::fuzz
