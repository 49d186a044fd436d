#include "covor/vo/trajectory_io.h"

#include "text_rows.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <stdexcept>
#include <system_error>

namespace covor::vo {
namespace {

using text::fileError;
using text::forEachRow;

fusion::Sim3d fromRt(const Eigen::Matrix3d& R_in, const Eigen::Vector3d& t, const std::string& path,
                     std::size_t lineno) {
  // Re-orthonormalise (files carry ~7 significant digits).
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R_in, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0 || (R - R_in).norm() > 1e-2)
    throw fileError(path, lineno, "rotation block is not a rotation");
  return fusion::Sim3d(Eigen::Quaterniond(R), t, 0.0);
}

}  // namespace

std::vector<double> readTimes(const std::string& path) {
  std::vector<double> times;
  forEachRow(path, false, [&](std::size_t n, const std::vector<double>& v) {
    if (v.size() != 1) throw fileError(path, n, "expected one time per line");
    text::appendIncreasing(times, v[0], path, n);
    return true;
  });
  return times;
}

Trajectory readKitti(const std::string& poses_path, const std::string& times_path) {
  const std::vector<double> times = times_path.empty() ? std::vector<double>() : readTimes(times_path);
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
  std::vector<double> times;
  forEachRow(path, true, [&](std::size_t n, const std::vector<double>& v) {
    if (v.size() != 8) throw fileError(path, n, "expected 8 numbers (t tx ty tz qx qy qz qw)");
    Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (std::abs(q.norm() - 1.0) > 1e-2) throw fileError(path, n, "quaternion not of unit norm");
    text::appendIncreasing(times, v[0], path, n);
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
  if (!f) throw std::runtime_error(path + ": cannot write: " + std::system_category().message(errno));
  f << std::setprecision(9);
  for (const auto& p : traj) {
    const auto& q = p.S_W_C.quat();
    const auto& t = p.S_W_C.translation();
    f << std::fixed << std::setprecision(6) << p.t << std::setprecision(6) << ' ' << t.x() << ' '
      << t.y() << ' ' << t.z() << std::setprecision(9) << ' ' << q.x() << ' ' << q.y() << ' '
      << q.z() << ' ' << q.w() << '\n';
  }
  f.close();  // the last buffer goes out here: a full disk can refuse it too
  if (f.fail()) throw std::runtime_error(path + ": write failed: " + std::system_category().message(errno));
}

void writeKitti(const std::string& path, const Trajectory& traj) {
  std::ofstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot write: " + std::system_category().message(errno));
  f << std::scientific << std::setprecision(6);
  for (const auto& p : traj) {
    const Eigen::Matrix3d R = p.S_W_C.rotation();
    const auto& t = p.S_W_C.translation();
    for (int r = 0; r < 3; ++r)
      f << R(r, 0) << ' ' << R(r, 1) << ' ' << R(r, 2) << ' ' << t(r) << (r == 2 ? '\n' : ' ');
  }
  f.close();  // the last buffer goes out here: a full disk can refuse it too
  if (f.fail()) throw std::runtime_error(path + ": write failed: " + std::system_category().message(errno));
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
