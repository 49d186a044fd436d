#include "covor/agent/odometry_segment.h"

#include <spdlog/fmt/fmt.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <vector>

#include "covor/fusion/sim3_manifold.h"

namespace covor::agent {

std::string segmentJson(const vo::SegmentState& s, double epoch_unix) {
  const Eigen::Quaterniond q = s.S_L_O.quat();
  const Eigen::Vector3d t = s.S_L_O.translation();
  nlohmann::json j = {{"epoch_unix", epoch_unix},
                      {"frame_id", s.frame_id},
                      {"child_frame_id", s.child_frame_id},
                      {"S_L_O", {{"t", {t.x(), t.y(), t.z()}}, {"q_xyzw", {q.x(), q.y(), q.z(), q.w()}},
                                 {"log_s", s.S_L_O.logScale()}}}};
  return j.dump() + "\n";
}

std::optional<vo::SegmentState> readSegment(const std::string& path, double epoch_unix, std::string& why) {
  std::ifstream in(path);
  if (!in) {
    why = "none kept";
    return std::nullopt;
  }
  try {
    const auto j = nlohmann::json::parse(in);
    if (std::abs(j.at("epoch_unix").get<double>() - epoch_unix) > 1e-3) {
      why = "of another mission";
      return std::nullopt;
    }
    const auto t = j.at("S_L_O").at("t").get<std::vector<double>>();
    const auto q = j.at("S_L_O").at("q_xyzw").get<std::vector<double>>();
    const double log_s = j.at("S_L_O").at("log_s").get<double>();
    if (t.size() != 3 || q.size() != 4) throw std::runtime_error("S_L_O: expected t [3] and q_xyzw [4]");
    // The quaternion as written (Sim3d normalises it); NaNs fail either check.
    const Eigen::Quaterniond qq(q[3], q[0], q[1], q[2]);
    vo::SegmentState s{j.at("frame_id").get<std::string>(), j.at("child_frame_id").get<std::string>(),
                       fusion::Sim3d(qq, Eigen::Vector3d(t[0], t[1], t[2]), log_s)};
    if (!(std::abs(qq.norm() - 1.0) < 1e-6) || !vo::plausibleSegment(s))
      throw std::runtime_error(fmt::format("S_L_O: not a plausible pose (a unit quaternion, |log_s| at most {:g}, "
                                           "t within {:g})",
                                           fusion::kMaxLogScale, vo::kMaxPosition));
    return s;
  } catch (const std::exception& e) {
    why = std::string("unreadable: ") + e.what();
    return std::nullopt;
  }
}

}  // namespace covor::agent
