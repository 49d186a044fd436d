#include "covor/ranging/uwb_fit.h"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace covor::ranging {

double median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  double m = *mid;
  if (v.size() % 2 == 0) m = 0.5 * (m + *std::max_element(v.begin(), mid));
  return m;
}

namespace {
double mad(const std::vector<double>& v, double m) {
  std::vector<double> d;
  d.reserve(v.size());
  for (double x : v) d.push_back(std::abs(x - m));
  return 1.4826 * median(d);
}
}  // namespace

UwbFit fitUwbModel(const std::vector<RangeObservation>& obs, double outlier_k) {
  UwbFit f;
  f.outlier_k = outlier_k;
  f.n = obs.size();
  if (obs.empty()) return f;
  std::vector<double> err;
  err.reserve(obs.size());
  f.d_min = std::numeric_limits<double>::infinity();
  f.d_max = 0;
  double sum = 0, sum2 = 0;
  for (const auto& o : obs) {
    const double e = o.z - o.d_true;
    err.push_back(e);
    sum += e;
    sum2 += e * e;
    f.d_min = std::min(f.d_min, o.d_true);
    f.d_max = std::max(f.d_max, o.d_true);
  }
  const double n = static_cast<double>(obs.size());
  f.mean_err = sum / n;
  f.std_err = std::sqrt(std::max(0.0, sum2 / n - f.mean_err * f.mean_err));
  f.median_err = median(err);
  const double s0 = mad(err, f.median_err);

  // Linear bias against distance, least squares on the inliers (two passes).
  double b0 = f.median_err, b1 = 0.0, scale = s0;
  for (int pass = 0; pass < 3; ++pass) {
    double sw = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (std::size_t i = 0; i < obs.size(); ++i) {
      const double r = err[i] - (b0 + b1 * obs[i].d_true);
      if (std::abs(r) > 3.0 * scale) continue;
      const double x = obs[i].d_true;
      sw += 1;
      sx += x;
      sy += err[i];
      sxx += x * x;
      sxy += x * err[i];
    }
    const double den = sw * sxx - sx * sx;
    if (sw < 3 || std::abs(den) < 1e-12) break;
    b1 = (sw * sxy - sx * sy) / den;
    b0 = (sy - b1 * sx) / sw;
    std::vector<double> res;
    for (std::size_t i = 0; i < obs.size(); ++i) res.push_back(err[i] - (b0 + b1 * obs[i].d_true));
    scale = mad(res, median(res));
  }
  f.b0 = b0;
  f.b_dist = b1;
  f.sigma_pooled = scale;

  // Per-link median bias and the white noise around it.
  std::map<std::string, std::vector<std::size_t>> by_link;
  for (std::size_t i = 0; i < obs.size(); ++i) by_link[obs[i].link].push_back(i);
  std::vector<double> resid(obs.size(), 0.0);
  for (auto& [link, idx] : by_link) {
    std::vector<double> e;
    for (std::size_t i : idx) e.push_back(err[i]);
    LinkStats ls;
    ls.n = idx.size();
    ls.median_bias = median(e);
    ls.sigma = mad(e, ls.median_bias);
    for (std::size_t i : idx) resid[i] = err[i] - ls.median_bias;
    f.links[link] = ls;
  }
  f.sigma = mad(resid, 0.0);
  std::size_t out = 0;
  for (double r : resid) out += std::abs(r) > outlier_k * f.sigma;
  f.outlier_fraction = static_cast<double>(out) / n;

  // Multipath: autocovariance of the per-link residual at two lags.
  auto autocov = [&](double lag) {
    double acc = 0;
    std::size_t cnt = 0;
    for (auto& [link, idx] : by_link) {
      std::vector<std::size_t> s = idx;
      std::sort(s.begin(), s.end(), [&](std::size_t a, std::size_t b) { return obs[a].t < obs[b].t; });
      std::size_t j = 0;
      for (std::size_t i = 0; i < s.size(); ++i) {
        const double target = obs[s[i]].t + lag;
        while (j < s.size() && obs[s[j]].t < target - 1e-3) ++j;
        if (j >= s.size()) break;
        if (std::abs(obs[s[j]].t - target) > 0.02 + 0.01 * lag) continue;
        const double a = resid[s[i]], b = resid[s[j]];
        if (std::abs(a) > outlier_k * f.sigma || std::abs(b) > outlier_k * f.sigma) continue;
        acc += a * b;
        ++cnt;
      }
    }
    return cnt > 10 ? acc / static_cast<double>(cnt) : 0.0;
  };
  double c0 = 0;
  std::size_t cnt0 = 0;
  for (double r : resid)
    if (std::abs(r) <= outlier_k * f.sigma) {
      c0 += r * r;
      ++cnt0;
    }
  c0 = cnt0 ? c0 / static_cast<double>(cnt0) : 0.0;
  const double l1 = 0.5, l2 = 2.0;
  const double c1 = autocov(l1), c2 = autocov(l2);
  if (c1 > 0 && c2 > 0 && c1 > c2) {
    f.multipath_tau = (l2 - l1) / std::log(c1 / c2);
    const double var_m = std::min(c0, c1 * std::exp(l1 / f.multipath_tau));
    f.multipath_sigma_m = std::sqrt(var_m);
    f.multipath_sigma_rw = f.multipath_sigma_m * std::sqrt(2.0 / f.multipath_tau);
    f.eta_sigma = std::sqrt(std::max(0.0, c0 - var_m));
  } else {
    f.eta_sigma = std::sqrt(c0);
  }
  return f;
}

double predictedMedianBias(const UwbFit& f, const std::vector<RangeObservation>& obs) {
  std::vector<double> b;
  b.reserve(obs.size());
  for (const auto& o : obs) b.push_back(f.b0 + f.b_dist * o.d_true);
  return median(b);
}

namespace {

// "YYYY-MM-DD H:MM:SS.fff" -> seconds of the day. Each field is a whole
// number in its range (seconds with a fraction); anything else is refused
// (sscanf's %d had no bound: a field beyond int was undefined).
double parseClock(const std::string& s, const std::string& file, std::size_t line) {
  const auto bad = [&] { return std::runtime_error(file + ":" + std::to_string(line) + ": bad time '" + s + "'"); };
  const auto sp = s.find(' ');
  if (sp == std::string::npos) throw bad();
  const std::string t = s.substr(sp + 1);
  const auto c1 = t.find(':');
  const auto c2 = c1 == std::string::npos ? c1 : t.find(':', c1 + 1);
  if (c2 == std::string::npos) throw bad();
  // A field of digits (and one point, for the seconds) below `limit`.
  auto field = [&](const std::string& f, double limit, bool fraction) {
    const bool digits = !f.empty() && f.size() <= 12 && std::all_of(f.begin(), f.end(), [&](char c) {
      return (c >= '0' && c <= '9') || (fraction && c == '.');
    }) && std::count(f.begin(), f.end(), '.') <= 1 && f.front() != '.';
    if (!digits) throw bad();
    const double v = std::strtod(f.c_str(), nullptr);
    if (!(v < limit)) throw bad();
    return v;
  };
  return field(t.substr(0, c1), 48, false) * 3600.0 + field(t.substr(c1 + 1, c2 - c1 - 1), 60, false) * 60.0 +
         field(t.substr(c2 + 1), 61, true);
}

std::vector<std::string> splitCsv(const std::string& line) {
  std::vector<std::string> f;
  std::string cur;
  for (char c : line) {
    if (c == ',') {
      f.push_back(cur);
      cur.clear();
    } else if (c != '\r') {
      cur.push_back(c);
    }
  }
  f.push_back(cur);
  return f;
}

double toNumber(const std::string& s) {
  if (s.empty()) return std::numeric_limits<double>::quiet_NaN();
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  return end == s.c_str() ? std::numeric_limits<double>::quiet_NaN() : v;
}

std::ifstream openIn(const std::string& p) {
  std::ifstream f(p);
  if (!f) throw std::runtime_error(p + ": cannot open");
  return f;
}

}  // namespace

LiasRun readLiasRun(const std::string& dir, const std::string& run) {
  LiasRun r;
  // Anchors and tags of the 2022-08-14 session (used by the dynamic runs).
  {
    auto f = openIn(dir + "/anchors.csv");
    std::string line;
    std::getline(f, line);
    while (std::getline(f, line)) {
      const auto v = splitCsv(line);
      if (v.size() >= 5 && v[0] == "2022-08-14") r.anchors.push_back({toNumber(v[2]), toNumber(v[3]), toNumber(v[4])});
    }
    auto g = openIn(dir + "/tags_local.csv");
    std::getline(g, line);
    while (std::getline(g, line)) {
      const auto v = splitCsv(line);
      if (v.size() >= 5 && v[0] == "2022-08-14") r.tags_L.push_back({toNumber(v[2]), toNumber(v[3]), toNumber(v[4])});
    }
    if (r.anchors.size() != 8 || r.tags_L.size() != 3)
      throw std::runtime_error(dir + ": expected 8 anchors and 3 tags for session 2022-08-14");
  }
  const std::string mocap_path = dir + "/dynamic/motion_capture_dynamic_exp_" + run + ".csv";
  const std::string uwb_path = dir + "/dynamic/UWB_dynamic_exp_" + run + ".csv";
  double t0 = std::numeric_limits<double>::quiet_NaN();
  {
    auto f = openIn(mocap_path);
    std::string line;
    std::getline(f, line);  // header
    std::size_t n = 1;
    while (std::getline(f, line)) {
      ++n;
      const auto v = splitCsv(line);
      if (v.size() < 8) throw std::runtime_error(mocap_path + ":" + std::to_string(n) + ": expected 8 fields");
      std::array<double, 8> m{};
      m[0] = parseClock(v[0], mocap_path, n);
      for (int i = 1; i < 8; ++i) m[static_cast<std::size_t>(i)] = toNumber(v[static_cast<std::size_t>(i)]);
      if (std::isnan(t0)) t0 = m[0];
      m[0] -= t0;
      r.mocap.push_back(m);
    }
  }
  {
    auto f = openIn(uwb_path);
    std::string line;
    std::size_t n = 0;
    while (std::getline(f, line)) {
      ++n;
      const auto v = splitCsv(line);
      if (v.size() < 25) throw std::runtime_error(uwb_path + ":" + std::to_string(n) + ": expected 25 fields");
      std::array<double, 25> u{};
      u[0] = parseClock(v[0], uwb_path, n) - t0;
      for (std::size_t i = 1; i < 25; ++i) u[i] = toNumber(v[i]);
      r.uwb.push_back(u);
    }
  }
  // True ranges: mocap interpolated at the UWB times.
  const Eigen::Matrix3d flip = Eigen::Vector3d(1, -1, -1).asDiagonal();
  std::size_t j = 0;
  for (const auto& u : r.uwb) {
    const double t = u[0];
    while (j + 1 < r.mocap.size() && r.mocap[j + 1][0] < t) ++j;
    if (j + 1 >= r.mocap.size() || t < r.mocap[j][0]) continue;
    const auto& a = r.mocap[j];
    const auto& b = r.mocap[j + 1];
    const double w = (t - a[0]) / (b[0] - a[0]);
    if (b[0] - a[0] > 0.1) continue;  // a mocap gap
    const Eigen::Vector3d p = (1 - w) * Eigen::Vector3d(a[1], a[2], a[3]) + w * Eigen::Vector3d(b[1], b[2], b[3]);
    const Eigen::Quaterniond qa(a[4], a[5], a[6], a[7]), qb(b[4], b[5], b[6], b[7]);
    const Eigen::Matrix3d R = qa.normalized().slerp(w, qb.normalized()).toRotationMatrix();
    for (std::size_t an = 0; an < 8; ++an) {
      for (std::size_t tg = 0; tg < 3; ++tg) {
        const double z = u[1 + 3 * an + tg];
        if (!std::isfinite(z)) continue;
        const Eigen::Vector3d tag = p + R * flip * Eigen::Vector3d(r.tags_L[tg][0], r.tags_L[tg][1], r.tags_L[tg][2]);
        const Eigen::Vector3d anc(r.anchors[an][0], r.anchors[an][1], r.anchors[an][2]);
        r.obs.push_back({"a" + std::to_string(an) + "-t" + std::to_string(tg), t, (tag - anc).norm(), z});
      }
    }
  }
  return r;
}

std::vector<RangeObservation> readMurpTrial(const std::string& dir) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(dir)) throw std::runtime_error(dir + ": not a directory");
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".csv") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  std::vector<RangeObservation> out;
  for (const auto& p : files) {
    auto f = openIn(p.string());
    std::string line;
    if (!std::getline(f, line)) continue;
    const auto header = splitCsv(line);
    std::map<std::string, std::size_t> col;
    for (std::size_t i = 0; i < header.size(); ++i) col[header[i]] = i;
    if (!col.count("t")) throw std::runtime_error(p.string() + ": no 't' column");
    // File name: TT_base-A_targ-B_...
    const std::string name = p.filename().string();
    const auto base = name.find("base-"), targ = name.find("targ-");
    const std::string pair = base == std::string::npos || targ == std::string::npos
                                 ? name
                                 : "r" + name.substr(base + 5, 1) + "-r" + name.substr(targ + 5, 1);
    while (std::getline(f, line)) {
      const auto v = splitCsv(line);
      if (v.size() != header.size()) continue;
      const double t = toNumber(v[col["t"]]);
      for (int i = 1; i <= 6; ++i)
        for (int k = 1; k <= 6; ++k) {
          const std::string key = std::to_string(i) + "_" + std::to_string(k);
          if (!col.count(key) || !col.count(key + "_t")) continue;
          const double z = toNumber(v[col[key]]), d = toNumber(v[col[key + "_t"]]);
          if (!std::isfinite(z) || !std::isfinite(d)) continue;
          out.push_back({pair + "-" + key, t, d, z});
        }
    }
  }
  return out;
}

}  // namespace covor::ranging
