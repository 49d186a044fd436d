#include "covor/vo/kitti_folder.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include "covor/vo/trajectory_io.h"
#include "text_rows.h"

namespace covor::vo {
namespace fs = std::filesystem;

PinholeCamera readKittiCalib(const std::string& path) {
  // P0 (the left camera), P1 (the right), then any others: 3x4 each.
  std::vector<std::vector<double>> rows;
  text::forEachRow(path, false, [&](std::size_t n, const std::vector<double>& v) {
    if (v.size() != 12) throw text::fileError(path, n, "expected a 3x4 matrix (12 numbers)");
    rows.push_back(v);
    return true;
  });
  if (rows.empty()) throw std::runtime_error(path + ": no projection matrix");
  PinholeCamera c;
  c.fx = rows[0][0];
  c.fy = rows[0][5];
  c.cx = rows[0][2];
  c.cy = rows[0][6];
  if (!(c.fx > 0 && c.fy > 0)) throw std::runtime_error(path + ": focal length must be positive");
  if (rows.size() > 1 && rows[1][3] != 0) {
    // P1 = K [I | -K^-1 (fx b, 0, 0)]: its fourth column is -fx * baseline.
    if (!(rows[1][0] > 0)) throw std::runtime_error(path + ": P1's focal length must be positive");
    c.baseline = -rows[1][3] / rows[1][0];
    if (!std::isfinite(c.baseline)) throw std::runtime_error(path + ": P1 gives no finite baseline");
  }
  return c;
}

KittiFolder readKittiFolder(const std::string& dir, bool stereo) {
  if (text::fileType(dir) != fs::file_type::directory) throw std::runtime_error(dir + ": not a directory");
  const fs::path img = fs::path(dir) / "image_0";
  if (text::fileType(img.string()) != fs::file_type::directory) throw std::runtime_error(dir + ": no image_0/ folder");
  KittiFolder k;
  k.camera = readKittiCalib((fs::path(dir) / "calib.txt").string());
  for (const auto& e : text::directoryEntries(img.string()))
    if (e.extension() == ".png") k.left.push_back(e.string());
  std::sort(k.left.begin(), k.left.end());
  if (k.left.empty()) throw std::runtime_error(img.string() + ": no .png images");
  const fs::path tp = fs::path(dir) / "times.txt";
  if (text::fileType(tp.string()) != fs::file_type::not_found) {
    k.times_path = tp.string();
    k.times = readTimes(k.times_path);
    if (k.times.size() < k.left.size())
      throw std::runtime_error(k.times_path + ": " + std::to_string(k.times.size()) + " times for " +
                               std::to_string(k.left.size()) + " images");
    k.times.resize(k.left.size());
  }
  if (stereo) {
    const fs::path img1 = fs::path(dir) / "image_1";
    if (text::fileType(img1.string()) != fs::file_type::directory) throw std::runtime_error(dir + ": stereo needs image_1/ (right images)");
    if (!(k.camera.baseline > 0)) throw std::runtime_error(dir + "/calib.txt: stereo needs P1 with a baseline");
    for (const auto& f : k.left) k.right.push_back((img1 / fs::path(f).filename()).string());
  }
  if (const fs::path pp = fs::path(dir) / "poses.txt"; text::fileType(pp.string()) != fs::file_type::not_found) k.poses_path = pp.string();
  return k;
}

}  // namespace covor::vo
