#include "covor/vo/trajectory_io.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <iomanip>
#include <sstream>
#include <stdexcept>

namespace covor::vo {
namespace {

std::runtime_error fileError(const std::string& path, std::size_t line, const std::string& what) {
  return std::runtime_error(path + ":" + std::to_string(line) + ": " + what);
}

std::vector<double> parseNumbers(const std::string& path, std::size_t lineno, std::string line) {
  // Strip an optional "label:" prefix (KITTI calib style).
  const auto colon = line.find(':');
  if (colon != std::string::npos) line = line.substr(colon + 1);
  std::vector<double> v;
  std::istringstream is(line);
  std::string tok;
  while (is >> tok) {
    char* end = nullptr;
    const double x = std::strtod(tok.c_str(), &end);
    if (end == tok.c_str() || *end != '\0') throw fileError(path, lineno, "not a number: '" + tok + "'");
    if (!std::isfinite(x)) throw fileError(path, lineno, "non-finite value");
    v.push_back(x);
  }
  return v;
}

std::ifstream openOrThrow(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot open");
  return f;
}

bool isBlankOrComment(const std::string& line) {
  const auto p = line.find_first_not_of(" \t\r");
  return p == std::string::npos || line[p] == '#';
}

fusion::Sim3d fromRt(const Eigen::Matrix3d& R_in, const Eigen::Vector3d& t, const std::string& path,
                     std::size_t lineno) {
  // Re-orthonormalise (files carry ~7 significant digits).
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R_in, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0 || (R - R_in).norm() > 1e-2)
    throw fileError(path, lineno, "rotation block is not a rotation");
  return fusion::Sim3d(Eigen::Quaterniond(R), t, 0.0);
}

// Calls row(line number, numbers) for every data line of a text file (blank
// and '#' lines skipped); stops early when row returns false.
void forEachRow(const std::string& path, bool commas_are_spaces,
                const std::function<bool(std::size_t, const std::vector<double>&)>& row) {
  auto f = openOrThrow(path);
  std::string line;
  std::size_t n = 0;
  while (std::getline(f, line)) {
    ++n;
    if (isBlankOrComment(line)) continue;
    if (commas_are_spaces) std::replace(line.begin(), line.end(), ',', ' ');
    if (!row(n, parseNumbers(path, n, line))) return;
  }
}

}  // namespace

Trajectory readKitti(const std::string& poses_path, const std::string& times_path) {
  std::vector<double> times;
  if (!times_path.empty()) {
    forEachRow(times_path, false, [&](std::size_t n, const std::vector<double>& v) {
      if (v.size() != 1) throw fileError(times_path, n, "expected one time per line");
      if (!times.empty() && !(v[0] > times.back())) throw fileError(times_path, n, "times must increase");
      times.push_back(v[0]);
      return true;
    });
  }
  Trajectory out;
  forEachRow(poses_path, false, [&](std::size_t n, const std::vector<double>& v) {
    if (v.size() != 12) throw fileError(poses_path, n, "expected 12 numbers, got " + std::to_string(v.size()));
    Eigen::Matrix3d R;
    R << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
    StampedPose p;
    p.S_W_C = fromRt(R, Eigen::Vector3d(v[3], v[7], v[11]), poses_path, n);
    p.t = 0.1 * static_cast<double>(out.size());
    out.push_back(p);
    return true;
  });
  if (!times.empty()) {
    if (times.size() != out.size())
      throw std::runtime_error(times_path + ": " + std::to_string(times.size()) + " times for " +
                               std::to_string(out.size()) + " poses in " + poses_path);
    for (std::size_t i = 0; i < out.size(); ++i) out[i].t = times[i];
  }
  if (out.empty()) throw std::runtime_error(poses_path + ": no poses");
  return out;
}

Trajectory readTum(const std::string& path) {
  Trajectory out;
  forEachRow(path, true, [&](std::size_t n, const std::vector<double>& v) {
    if (v.size() != 8) throw fileError(path, n, "expected 8 numbers (t tx ty tz qx qy qz qw)");
    Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (std::abs(q.norm() - 1.0) > 1e-2) throw fileError(path, n, "quaternion not of unit norm");
    if (!out.empty() && !(v[0] > out.back().t)) throw fileError(path, n, "timestamps must increase");
    StampedPose p;
    p.t = v[0];
    p.S_W_C = fusion::Sim3d(q.normalized(), Eigen::Vector3d(v[1], v[2], v[3]), 0.0);
    out.push_back(p);
    return true;
  });
  if (out.empty()) throw std::runtime_error(path + ": no poses");
  return out;
}

Trajectory readAny(const std::string& path, const std::string& times_path) {
  std::size_t fields = 0;
  forEachRow(path, true, [&](std::size_t n, const std::vector<double>& v) {
    if (v.size() != 8 && v.size() != 12) throw fileError(path, n, "neither TUM (8 fields) nor KITTI (12 fields)");
    fields = v.size();
    return false;  // the first data line decides
  });
  if (fields == 8) return readTum(path);
  if (fields == 12) return readKitti(path, times_path);
  throw std::runtime_error(path + ": empty trajectory file");
}

void writeTum(const std::string& path, const Trajectory& traj) {
  std::ofstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot write: " + std::strerror(errno));
  f << std::setprecision(9);
  for (const auto& p : traj) {
    const auto& q = p.S_W_C.quat();
    const auto& t = p.S_W_C.translation();
    f << std::fixed << std::setprecision(6) << p.t << std::setprecision(6) << ' ' << t.x() << ' '
      << t.y() << ' ' << t.z() << std::setprecision(9) << ' ' << q.x() << ' ' << q.y() << ' '
      << q.z() << ' ' << q.w() << '\n';
  }
  f.close();  // the last buffer goes out here: a full disk can refuse it too
  if (f.fail()) throw std::runtime_error(path + ": write failed: " + std::strerror(errno));
}

void writeKitti(const std::string& path, const Trajectory& traj) {
  std::ofstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot write: " + std::strerror(errno));
  f << std::scientific << std::setprecision(6);
  for (const auto& p : traj) {
    const Eigen::Matrix3d R = p.S_W_C.rotation();
    const auto& t = p.S_W_C.translation();
    for (int r = 0; r < 3; ++r)
      f << R(r, 0) << ' ' << R(r, 1) << ' ' << R(r, 2) << ' ' << t(r) << (r == 2 ? '\n' : ' ');
  }
  f.close();  // the last buffer goes out here: a full disk can refuse it too
  if (f.fail()) throw std::runtime_error(path + ": write failed: " + std::strerror(errno));
}

fusion::Sim3d interpolate(const Trajectory& traj, double t) {
  if (traj.empty()) return {};
  if (t <= traj.front().t) return traj.front().S_W_C;
  if (t >= traj.back().t) return traj.back().S_W_C;
  const auto it = std::upper_bound(traj.begin(), traj.end(), t,
                                   [](double x, const StampedPose& p) { return x < p.t; });
  const StampedPose& b = *it;
  const StampedPose& a = *std::prev(it);
  const double u = (t - a.t) / (b.t - a.t);
  return fusion::Sim3d(a.S_W_C.quat().slerp(u, b.S_W_C.quat()),
                       (1 - u) * a.S_W_C.translation() + u * b.S_W_C.translation(),
                       (1 - u) * a.S_W_C.logScale() + u * b.S_W_C.logScale());
}

double pathLength(const Trajectory& traj) {
  double d = 0.0;
  for (std::size_t i = 1; i < traj.size(); ++i)
    d += (traj[i].S_W_C.translation() - traj[i - 1].S_W_C.translation()).norm();
  return d;
}

}  // namespace covor::vo
