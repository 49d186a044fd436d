#include "covor/ranging/uwb_simulator.h"

#include <algorithm>
#include <cmath>

namespace covor::ranging {

UwbSimulator::UwbSimulator(UwbModelConfig config, std::uint64_t seed)
    : config_(config), rng_(seed) {}

std::optional<RangeSample> UwbSimulator::measure(std::uint32_t agent, RangeSample::PeerKind kind,
                                                 std::uint32_t peer, double t,
                                                 const Eigen::Vector3d& p1,
                                                 const Eigen::Vector3d& p2,
                                                 const Eigen::Vector3d& up) {
  const Eigen::Vector3d los = p2 - p1;
  const double d = los.norm();
  if (d > config_.max_range || d < 1e-6) return std::nullopt;
  // Symmetric link key: two-way ranging measures one physical link.
  const std::uint32_t lo = kind == RangeSample::PeerKind::kAgent ? std::min(agent, peer) : agent;
  const std::uint32_t hi = kind == RangeSample::PeerKind::kAgent ? std::max(agent, peer) : peer;
  Link& link = links_[std::make_tuple(lo, static_cast<int>(kind), hi)];
  if (!link.init) {
    link.init = true;
    link.t = t;
    link.b_m = 0.0;
  } else if (t > link.t) {
    const double dt = t - link.t;
    const double a = std::exp(-dt / config_.multipath_tau);
    link.b_m = a * link.b_m + config_.multipath_sigma * std::sqrt(dt) * normal_(rng_);
    link.t = t;
  }
  // Draw every random number whether or not it is used, so that changing one
  // rate does not reshuffle the others.
  const double u_drop = uniform_(rng_);
  const double u_nlos = uniform_(rng_);
  const double u_excess = uniform_(rng_);
  const double eta = config_.sigma * normal_(rng_);
  if (u_drop < config_.dropout) return std::nullopt;
  const double sin_el = los.dot(up) / d;  // same magnitude at both ends
  const double b_sys = config_.b0 + config_.b_dist * std::min(d, config_.b_dist_range) + config_.b_angle * 2.0 * sin_el * sin_el;
  double z = d + b_sys + link.b_m + eta;
  if (u_nlos < config_.nlos_rate) z += config_.nlos_min + (config_.nlos_max - config_.nlos_min) * u_excess;
  RangeSample s;
  s.agent = agent;
  s.peer_kind = kind;
  s.peer = peer;
  s.t = t;
  s.range = std::max(z, 0.01);
  s.sigma = config_.reported_sigma;
  return s;
}

}  // namespace covor::ranging
