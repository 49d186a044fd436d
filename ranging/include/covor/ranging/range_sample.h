// One UWB range as every source (simulator, CSV replay, serial device) emits it.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>

namespace covor::ranging {

struct RangeSample {
  enum class PeerKind : std::uint8_t { kAgent, kAnchor };
  std::uint32_t agent = 0;  ///< measuring agent
  PeerKind peer_kind = PeerKind::kAgent;
  std::uint32_t peer = 0;   ///< peer agent or anchor id
  double t = 0.0;           ///< swarm time [s]
  double range = 0.0;       ///< [m]
  double sigma = 0.1;       ///< [m]
  /// Device quality fields; NaN when the device does not report them.
  double rx_power_dbm = std::numeric_limits<double>::quiet_NaN();
  double fp_power_dbm = std::numeric_limits<double>::quiet_NaN();
  /// Heuristic NLOS indicator from RX - FP power (DW1000 APS006: > 6 dB suggests NLOS).
  bool likelyNlos() const {
    return std::isfinite(rx_power_dbm) && std::isfinite(fp_power_dbm) &&
           rx_power_dbm - fp_power_dbm > 6.0;
  }
};

}  // namespace covor::ranging
