#include "covor/vo/renderer.h"

#include <cmath>
#include <algorithm>
#include <limits>

namespace covor::vo {
namespace {

std::uint32_t hash(std::int64_t x, std::int64_t y, std::uint32_t s) {
  std::uint64_t h = static_cast<std::uint64_t>(x) * 0x9E3779B97F4A7C15ull ^
                    static_cast<std::uint64_t>(y) * 0xC2B2AE3D27D4EB4Full ^ (static_cast<std::uint64_t>(s) << 17);
  h ^= h >> 31;
  h *= 0xD6E8FEB86659FD93ull;
  h ^= h >> 32;
  return static_cast<std::uint32_t>(h);
}

// Blocks of random grey at two scales: strong corners for the tracker.
double texture(double u, double v, std::uint32_t seed) {
  const auto coarse = hash(static_cast<std::int64_t>(std::floor(u / 0.6)), static_cast<std::int64_t>(std::floor(v / 0.6)), seed);
  const auto fine = hash(static_cast<std::int64_t>(std::floor(u / 0.15)), static_cast<std::int64_t>(std::floor(v / 0.15)), seed + 7);
  return 40.0 + 150.0 * (coarse % 256) / 255.0 + 60.0 * ((fine % 256) / 255.0 - 0.5);
}

}  // namespace

std::vector<TexturedPlane> makeStreetScene(std::uint32_t seed) {
  std::vector<TexturedPlane> s;
  s.push_back({{0, -1, 0}, -1.6, {1, 0, 0}, {0, 0, 1}, seed + 1});  // ground: y = 1.6 (n.p = -1.6 with n = -y)
  s.push_back({{1, 0, 0}, -8.0, {0, 0, 1}, {0, 1, 0}, seed + 2});   // left facade x = -8
  s.push_back({{-1, 0, 0}, -8.0, {0, 0, 1}, {0, 1, 0}, seed + 3});  // right facade x = +8
  s.push_back({{0, 0, -1}, -400.0, {1, 0, 0}, {0, 1, 0}, seed + 4}); // far wall z = 400
  s.push_back({{0, 0, 1}, -400.0, {1, 0, 0}, {0, 1, 0}, seed + 5});  // wall behind z = -400
  return s;
}

cv::Mat renderView(const std::vector<TexturedPlane>& scene, const PinholeCamera& cam,
                   const fusion::Sim3d& T_W_C, int width, int height) {
  cv::Mat img(height, width, CV_8UC1);
  const Eigen::Matrix3d R = T_W_C.rotation();
  const Eigen::Vector3d o = T_W_C.translation();
  for (int y = 0; y < height; ++y) {
    auto* row = img.ptr<unsigned char>(y);
    for (int x = 0; x < width; ++x) {
      const Eigen::Vector3d ray = R * Eigen::Vector3d((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0);
      double best = std::numeric_limits<double>::infinity();
      double val = 20.0;  // sky
      for (const auto& p : scene) {
        const double den = p.n.dot(ray);
        if (std::abs(den) < 1e-9) continue;
        const double lambda = (p.d - p.n.dot(o)) / den;
        if (lambda <= 0.05 || lambda >= best) continue;
        const Eigen::Vector3d hit = o + lambda * ray;
        // Facades only up to 12 m high (y down: y > -10.4).
        if (std::abs(p.n.x()) > 0.5 && hit.y() < -10.4) continue;
        best = lambda;
        val = texture(hit.dot(p.u), hit.dot(p.v), p.seed);
      }
      row[x] = static_cast<unsigned char>(std::clamp(val, 0.0, 255.0));
    }
  }
  return img;
}

}  // namespace covor::vo
