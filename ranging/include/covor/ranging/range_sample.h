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
  bool likelyNlos(double power_gap_db = 6.0) const {
    return std::isfinite(rx_power_dbm) && std::isfinite(fp_power_dbm) &&
           rx_power_dbm - fp_power_dbm > power_gap_db;
  }
};

/// How a device's power fields weight its ranges (docs/uwb_serial.md, "Likely
/// NLOS"): one whose received power exceeds its first path's by more than
/// `power_gap_db` gets its sigma multiplied by `sigma_scale`.
struct NlosWeighting {
  double power_gap_db = 6.0;
  double sigma_scale = 3.0;  ///< 1: the power fields weight nothing
  /// `s` weighted; true in `flagged` when it was likely NLOS.
  RangeSample apply(RangeSample s, bool* flagged = nullptr) const {
    const bool nlos = s.likelyNlos(power_gap_db);
    if (nlos) s.sigma *= sigma_scale;
    if (flagged) *flagged = nlos;
    return s;
  }
};

}  // namespace covor::ranging
