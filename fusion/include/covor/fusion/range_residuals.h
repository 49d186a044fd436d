// The ranges of a graph at its current estimate: what each measured, what the
// estimate says it should have measured, and per link (a pair of agents, an
// agent and an anchor) the statistics of the difference. A diagnostic of the
// UWB ranging after a solve (covor-journal solve, covor-replay): a link whose
// innovations have a mean far from 0 is biased (an antenna offset, multipath),
// one whose normalised residuals have an RMS far above 1 is noisier than its
// sigma says, one with many gated ranges has outliers.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "covor/fusion/swarm_graph.h"

namespace covor::fusion {

/// One range factor of a graph at the graph's estimate.
struct RangeResidual {
  FactorKind kind = FactorKind::kInterRange;  ///< kInterRange or kAnchorRange
  std::uint32_t a = 0;    ///< the lower agent id, or the agent
  std::uint32_t b = 0;    ///< the higher agent id, or the anchor
  double t = 0.0;         ///< swarm time [s]
  double Z = 0.0;         ///< the measured range [m]
  double predicted = 0.0; ///< between the antennas (and the anchor) at the estimate [m], bias not added
  double bias = 0.0;      ///< the link's estimated bias [m]; 0 unless GraphConfig::estimate_bias
  double sigma = 0.0;     ///< the factor's [m]: an anchor range's includes the anchor's position uncertainty
  bool gated = false;     ///< excluded by the chi-square gate at the last solve
  /// Measured minus predicted [m]: positive for a range longer than the estimate (NLOS, multipath).
  double innovation() const { return Z - predicted; }
  /// What the solve weighs: (Z - predicted - bias) / sigma.
  double normalised() const { return (Z - predicted - bias) / sigma; }
};

/// Every range factor of the graph (fused ranges, not those that wait for
/// their keyframes), in the graph's canonical factor order.
std::vector<RangeResidual> rangeResiduals(const SwarmGraph& g);

/// The residuals of one link. The statistics are over its ranges that are not
/// gated (`used`); with none, they are 0.
struct LinkResiduals {
  FactorKind kind = FactorKind::kInterRange;
  std::uint32_t a = 0, b = 0;
  std::size_t ranges = 0;  ///< all of the link's
  std::size_t gated = 0;
  std::size_t used = 0;    ///< ranges - gated
  double bias = 0.0;       ///< [m], as RangeResidual::bias
  double mean = 0.0;       ///< of the innovations [m]
  double std_dev = 0.0;    ///< of the innovations [m] (sample standard deviation; 0 for one)
  double median = 0.0;     ///< of the innovations [m]
  double rms_normalised = 0.0;  ///< RMS of the normalised residuals (about 1 when sigma is right)
};

/// Per link, in the order of the residuals' first appearance (the canonical
/// order: inter-agent links by agent pair, then anchor links).
std::vector<LinkResiduals> linkResiduals(const std::vector<RangeResidual>& residuals);

}  // namespace covor::fusion
