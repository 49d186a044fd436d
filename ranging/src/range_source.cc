#include "covor/ranging/range_source.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace covor::ranging {

bool parseCsvRow(const std::string& line, RangeSample* s) {
  std::vector<std::string> f;
  std::stringstream ss(line);
  std::string tok;
  while (std::getline(ss, tok, ',')) f.push_back(tok);
  if (f.size() != 6 && f.size() != 8) return false;
  try {
    std::size_t pos = 0;
    auto num = [&](const std::string& x) {
      const double v = std::stod(x, &pos);
      if (pos != x.size()) throw std::invalid_argument(x);
      return v;
    };
    auto uint = [&](const std::string& x) {
      const unsigned long v = std::stoul(x, &pos);
      if (pos != x.size() || v > 0xffffffffUL) throw std::invalid_argument(x);
      return static_cast<std::uint32_t>(v);
    };
    RangeSample r;
    r.t = num(f[0]);
    r.agent = uint(f[1]);
    if (f[2] == "agent") {
      r.peer_kind = RangeSample::PeerKind::kAgent;
    } else if (f[2] == "anchor") {
      r.peer_kind = RangeSample::PeerKind::kAnchor;
    } else {
      return false;
    }
    r.peer = uint(f[3]);
    r.range = num(f[4]);
    r.sigma = num(f[5]);
    if (f.size() == 8) {
      r.rx_power_dbm = num(f[6]);
      r.fp_power_dbm = num(f[7]);
    }
    if (!std::isfinite(r.t) || !std::isfinite(r.sigma) || !(r.sigma > 0)) return false;
    *s = r;
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

void keepInTimeOrder(std::vector<RangeSample>& out, std::size_t from, double& last_t, std::uint64_t& dropped,
                     DecodeStats& stats, double slack) {
  std::size_t kept = from;
  for (std::size_t i = from; i < out.size(); ++i) {
    RangeSample s = out[i];
    if (s.t < last_t - slack) {
      ++dropped;
      --stats.samples;
      continue;
    }
    s.t = std::max(s.t, last_t);
    last_t = s.t;
    out[kept++] = s;
  }
  out.resize(kept);
}

std::string formatCsvRow(const RangeSample& s) {
  char buf[256];
  const char* kind = s.peer_kind == RangeSample::PeerKind::kAgent ? "agent" : "anchor";
  if (std::isfinite(s.rx_power_dbm) && std::isfinite(s.fp_power_dbm)) {
    std::snprintf(buf, sizeof buf, "%.6f,%u,%s,%u,%.4f,%.4f,%.2f,%.2f", s.t, s.agent, kind, s.peer,
                  s.range, s.sigma, s.rx_power_dbm, s.fp_power_dbm);
  } else {
    std::snprintf(buf, sizeof buf, "%.6f,%u,%s,%u,%.4f,%.4f", s.t, s.agent, kind, s.peer, s.range, s.sigma);
  }
  return buf;
}

void writeCsv(const std::string& path, const std::vector<RangeSample>& samples) {
  std::ofstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot write");
  f << "# t,agent,kind,peer,range,sigma[,rx_power_dbm,fp_power_dbm]\n";
  for (const auto& s : samples) f << formatCsvRow(s) << '\n';
}

ReplaySource::ReplaySource(std::vector<RangeSample> samples) : samples_(std::move(samples)) {
  std::stable_sort(samples_.begin(), samples_.end(),
                   [](const RangeSample& a, const RangeSample& b) { return a.t < b.t; });
  stats_.decode.samples = samples_.size();
}

CsvReplaySource::CsvReplaySource(const std::string& path, double max_range) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot open range log");
  std::string line;
  double last_t = -std::numeric_limits<double>::infinity();
  while (std::getline(f, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    ++stats_.decode.lines;
    RangeSample s;
    if (!parseCsvRow(line, &s)) {
      ++stats_.decode.garbled;
      continue;
    }
    if (!plausibleRange(s.range, max_range)) {
      ++stats_.decode.impossible;
      continue;
    }
    if (s.t < last_t) {
      ++stats_.decode.backwards;
      continue;
    }
    last_t = s.t;
    samples_.push_back(s);
    ++stats_.decode.samples;
  }
}

std::size_t ReplaySource::pollUntil(double until, std::vector<RangeSample>& out) {
  std::size_t n = 0;
  while (next_ < samples_.size() && samples_[next_].t <= until) {
    out.push_back(samples_[next_++]);
    ++n;
  }
  return n;
}

std::size_t ReplaySource::poll(std::chrono::milliseconds, std::vector<RangeSample>& out) {
  return pollUntil(std::numeric_limits<double>::infinity(), out);
}

}  // namespace covor::ranging
