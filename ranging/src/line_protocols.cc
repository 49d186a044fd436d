#include "covor/ranging/line_protocols.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "covor/ranging/linktrack.h"

namespace covor::ranging {

std::string_view trimLine(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

namespace {

std::vector<std::string_view> split(std::string_view s, char sep) {
  std::vector<std::string_view> out;
  std::size_t start = 0;
  for (std::size_t i = 0; i <= s.size(); ++i) {
    if (i == s.size() || s[i] == sep) {
      out.push_back(trimLine(s.substr(start, i - start)));
      start = i + 1;
    }
  }
  return out;
}

bool parseDouble(std::string_view s, double* v) {
  if (s.empty() || s.size() > 64) return false;
  char buf[65];
  s.copy(buf, s.size());
  buf[s.size()] = '\0';
  char* end = nullptr;
  *v = std::strtod(buf, &end);
  return end == buf + s.size();
}

bool parseHex(std::string_view s, std::uint32_t* v) {
  if (s.empty() || s.size() > 8) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), *v, 16);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

bool parseUint(std::string_view s, std::uint32_t* v) {
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), *v, 10);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

RangeSample anchorSample(const DecoderConfig& c, std::uint32_t anchor, double t, double range) {
  RangeSample s;
  s.agent = c.agent;
  s.peer_kind = RangeSample::PeerKind::kAnchor;
  s.peer = anchor;
  s.t = t;
  s.range = range;
  s.sigma = c.sigma;
  return s;
}

}  // namespace

void LineSplitter::process(std::string_view bytes, std::vector<std::string>& out, DecodeStats& stats) {
  for (char ch : bytes) {
    if (ch == '\n' || ch == '\r') {
      if (overflow_) {
        ++stats.too_long;
        overflow_ = false;
      } else if (!partial_.empty()) {
        out.push_back(partial_);
        ++stats.lines;
      }
      partial_.clear();
      continue;
    }
    if (overflow_) continue;
    if (partial_.size() >= max_len_) {
      overflow_ = true;
      partial_.clear();
      continue;
    }
    partial_.push_back(ch);
  }
}

void Dwm1001Decoder::process(std::string_view raw, double t_host, std::vector<RangeSample>& out,
                             DecodeStats& stats) {
  std::string_view line = trimLine(raw);
  // Shell prompts and echoes: "dwm> lec", "dwm>".
  if (line.rfind("dwm>", 0) == 0) {
    line = trimLine(line.substr(4));
    if (line.empty() || line == "lec" || line == "les" || line == "lep") {
      ++stats.ignored;
      return;
    }
  }
  const auto dist = line.find("DIST,");
  if (dist != std::string_view::npos) {
    // lec: DIST,n,AN0,id,x,y,z,d,...[,POS,x,y,z,qf]
    const auto f = split(line.substr(dist), ',');
    std::uint32_t n = 0;
    if (f.size() < 2 || !parseUint(f[1], &n) || n > 64 || f.size() < 2 + 6 * static_cast<std::size_t>(n)) {
      ++stats.garbled;
      return;
    }
    std::vector<RangeSample> parsed;
    for (std::uint32_t i = 0; i < n; ++i) {
      const std::size_t b = 2 + 6 * static_cast<std::size_t>(i);
      double x, y, z, d;
      std::uint32_t id = 0;
      if (f[b].rfind("AN", 0) != 0 || !parseHex(f[b + 1], &id) || !parseDouble(f[b + 2], &x) ||
          !parseDouble(f[b + 3], &y) || !parseDouble(f[b + 4], &z) || !parseDouble(f[b + 5], &d)) {
        ++stats.garbled;
        return;  // a convoluted line: drop it whole
      }
      if (!plausibleRange(d, c_.max_range)) {
        ++stats.impossible;
        continue;
      }
      parsed.push_back(anchorSample(c_, id, t_host, d));
    }
    const std::size_t rest = 2 + 6 * static_cast<std::size_t>(n);
    if (f.size() > rest && !(f[rest] == "POS" && f.size() == rest + 5)) {
      ++stats.garbled;
      return;
    }
    stats.samples += parsed.size();
    out.insert(out.end(), parsed.begin(), parsed.end());
    return;
  }
  if (line.find('[') != std::string_view::npos && line.find("]=") != std::string_view::npos) {
    // les: id[x,y,z]=d ... le_us=N est[x,y,z,qf]
    std::vector<RangeSample> parsed;
    for (const auto tok : split(line, ' ')) {
      if (tok.empty() || tok.rfind("le_us=", 0) == 0 || tok.rfind("est[", 0) == 0) continue;
      const auto lb = tok.find('['), eq = tok.find("]=");
      std::uint32_t id = 0;
      double d = 0;
      if (lb == std::string_view::npos || eq == std::string_view::npos || eq < lb ||
          !parseHex(tok.substr(0, lb), &id) || !parseDouble(tok.substr(eq + 2), &d)) {
        ++stats.garbled;
        return;
      }
      const auto xyz = split(tok.substr(lb + 1, eq - lb - 1), ',');
      double v;
      if (xyz.size() != 3 || !parseDouble(xyz[0], &v) || !parseDouble(xyz[1], &v) || !parseDouble(xyz[2], &v)) {
        ++stats.garbled;
        return;
      }
      if (!plausibleRange(d, c_.max_range)) {
        ++stats.impossible;
        continue;
      }
      parsed.push_back(anchorSample(c_, id, t_host, d));
    }
    stats.samples += parsed.size();
    out.insert(out.end(), parsed.begin(), parsed.end());
    return;
  }
  if (line.rfind("POS,", 0) == 0 || line.empty()) {
    ++stats.ignored;  // lep position-only output carries no range
    return;
  }
  ++stats.ignored;
}

std::optional<double> mapDeviceTime(DeviceClock& clock, double t_dev, double t_host, DecodeStats& stats) {
  const DeviceClock::Mapped m = clock.map(t_dev, t_host);
  switch (m.event) {
    case DeviceClock::Event::kBackwards:
    case DeviceClock::Event::kInvalid: ++stats.backwards; return std::nullopt;
    case DeviceClock::Event::kDeviceReset: ++stats.device_resets; break;
    case DeviceClock::Event::kHostStepBack:
    case DeviceClock::Event::kHostStepForward: ++stats.host_clock_steps; break;
    case DeviceClock::Event::kNone:
    case DeviceClock::Event::kStarted: break;
  }
  return m.t;
}

DeviceClockConfig withResetJump(DeviceClockConfig clock, double reset_jump) {
  clock.reset_jump_s = reset_jump;
  return clock;
}

CovorLineDecoder::CovorLineDecoder(DecoderConfig c, DeviceClockConfig clock)
    : c_(c), clock_(withResetJump(clock, c.reset_jump)) {}

void CovorLineDecoder::process(std::string_view raw, double t_host, std::vector<RangeSample>& out,
                               DecodeStats& stats) {
  const std::string_view line = trimLine(raw);
  const auto start = line.find("$CVR,");
  if (start == std::string_view::npos) {
    ++stats.ignored;
    return;
  }
  const std::string_view body_star = line.substr(start + 1);
  const auto star = body_star.rfind('*');
  if (star == std::string_view::npos || star + 3 != body_star.size()) {
    ++stats.garbled;
    return;
  }
  const std::string_view body = body_star.substr(0, star);
  std::uint32_t want = 0;
  if (!parseHex(body_star.substr(star + 1), &want)) {
    ++stats.garbled;
    return;
  }
  std::uint8_t sum = 0;
  for (char ch : body) sum = static_cast<std::uint8_t>(sum ^ static_cast<std::uint8_t>(ch));
  if (sum != want) {
    ++stats.bad_checksum;
    return;
  }
  const auto f = split(body, ',');
  // CVR, t_ms, kind, peer, range [, rx, fp]
  if (f.size() != 5 && f.size() != 7) {
    ++stats.garbled;
    return;
  }
  double t_ms = 0, range = 0;
  std::uint32_t peer = 0;
  if (!parseDouble(f[1], &t_ms) || !std::isfinite(t_ms) || (f[2] != "A" && f[2] != "N") ||
      !parseUint(f[3], &peer) || !parseDouble(f[4], &range)) {
    ++stats.garbled;
    return;
  }
  RangeSample s;
  if (f.size() == 7) {
    if (!parseDouble(f[5], &s.rx_power_dbm) || !parseDouble(f[6], &s.fp_power_dbm)) {
      ++stats.garbled;
      return;
    }
  }
  if (!plausibleRange(range, c_.max_range)) {
    ++stats.impossible;
    return;
  }
  const auto t = mapDeviceTime(clock_, t_ms * 1e-3, t_host, stats);
  if (!t) return;
  s.agent = c_.agent;
  s.peer_kind = f[2] == "A" ? RangeSample::PeerKind::kAgent : RangeSample::PeerKind::kAnchor;
  s.peer = peer;
  s.t = *t;
  s.range = range;
  s.sigma = c_.sigma;
  out.push_back(s);
  ++stats.samples;
}

std::unique_ptr<LineDecoder> makeDecoder(const std::string& protocol, DecoderConfig c) {
  if (protocol == "dwm1001") return std::make_unique<Dwm1001Decoder>(c);
  if (protocol == "covor") return std::make_unique<CovorLineDecoder>(c);
  throw std::invalid_argument("unknown UWB protocol \"" + protocol + "\" (dwm1001, covor or linktrack)");
}

void LineStreamDecoder::process(std::string_view bytes, double t_host, std::vector<RangeSample>& out,
                                DecodeStats& stats) {
  lines_.clear();
  splitter_.process(bytes, lines_, stats);
  for (const auto& l : lines_) decoder_->process(l, t_host, out, stats);
}

std::unique_ptr<StreamDecoder> makeStreamDecoder(const std::string& protocol, DecoderConfig c,
                                                 const std::vector<std::uint32_t>& anchor_ids) {
  if (protocol == "linktrack") return std::make_unique<LinkTrackDecoder>(c, anchor_ids);
  return std::make_unique<LineStreamDecoder>(makeDecoder(protocol, c));
}

std::string formatCovorLine(double t_ms, bool peer_is_anchor, std::uint32_t peer, double range_m,
                            double rx_dbm, double fp_dbm) {
  char body[160];
  std::snprintf(body, sizeof body, "CVR,%.0f,%c,%u,%.3f,%.1f,%.1f", t_ms, peer_is_anchor ? 'N' : 'A',
                peer, range_m, rx_dbm, fp_dbm);
  std::uint8_t sum = 0;
  for (const char* p = body; *p; ++p) sum = static_cast<std::uint8_t>(sum ^ static_cast<std::uint8_t>(*p));
  char line[200];
  std::snprintf(line, sizeof line, "$%s*%02X\r\n", body, sum);
  return line;
}

}  // namespace covor::ranging
