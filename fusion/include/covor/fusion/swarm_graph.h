// SwarmGraph: the keyframes and measurements of K agents, validated, stored in
// canonical (sorted) order, with the factors that connect them.
//
// Determinism: measurements are kept in ordered maps keyed by what they are
// (agent, keyframe id, time), never by arrival. A batch solve from the
// dead-reckoning initialisation therefore gives the same estimate, bit for
// bit, whatever the order in which the same set of measurements arrived.
#pragma once

#include <ceres/cost_function.h>
#include <ceres/manifold.h>

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <tuple>
#include <vector>

#include "covor/fusion/types.h"

namespace covor::fusion {

enum class Reject : std::uint8_t {
  kNonFinite,
  kBadRange,           ///< negative, zero or beyond max_range
  kBadSigma,           ///< sigma not in [min_sigma, max_sigma]
  kUnknownAgent,
  kUnknownAnchor,
  kSelfRange,          ///< inter-agent range of an agent with itself
  kConflict,           ///< same key as an earlier measurement, other value
  kOutOfOrder,         ///< keyframe time not increasing with its id
  kBadCovariance,      ///< information not symmetric positive definite
  kBadRotation,        ///< quaternion far from unit norm
  kBeforeFirstKeyframe,
  kBufferFull,
  kOutOfBounds,        ///< finite but beyond a plausible bound (GraphConfig max_abs_*)
  kCount
};
const char* toString(Reject r);

struct AddResult {
  enum class Status : std::uint8_t { kAccepted, kPending, kDuplicate, kRejected };
  Status status = Status::kAccepted;
  Reject reason = Reject::kCount;
  bool ok() const { return status != Status::kRejected; }
};

struct GraphConfig {
  double max_range = 200.0;  ///< [m], UWB maximum range
  double min_sigma = 1e-3;   ///< [m]
  double max_sigma = 50.0;   ///< [m]
  /// Estimate a constant bias per link (per agent pair, per agent-anchor pair).
  bool estimate_bias = false;
  double bias_prior_mean = 0.0;   ///< [m]
  double bias_prior_sigma = 0.3;  ///< [m]
  /// Ranges that wait for their bracketing keyframes, at most (then
  /// kBufferFull). Waiting ranges are indexed by the agents and times they
  /// wait for, so a keyframe costs the same however many wait.
  std::size_t max_pending = 1'000'000;
  /// Keyframe ids further than this beyond an agent's connected keyframes are
  /// rejected (a spoofed or corrupt id would otherwise wait forever).
  std::uint32_t max_id_gap = 100'000;
  /// Bounds on finite values, far beyond any real robot's, so that one
  /// absurd sample (a corrupt file, a rogue peer) cannot overflow the solve:
  /// |t| of any measurement [s] (keeps timeKey in range),
  double max_abs_time = 1e11;
  /// |translation| of a keyframe's VO pose [VO units],
  double max_abs_position = 1e8;
  /// |log scale| of a keyframe's VO pose (scale within [1e-6, 1e6]),
  double max_abs_log_scale = 13.8;
  /// and the largest entry of an odometry information matrix (sigma >= 1e-8).
  double max_information = 1e16;
};

enum class FactorKind : std::uint8_t { kPrior, kOdometry, kInterRange, kAnchorRange, kBiasPrior };

/// Canonical identity of a factor; the sort order of these keys is the order
/// in which a batch problem is assembled.
struct FactorKey {
  FactorKind kind;
  std::uint32_t a = 0, b = 0;  ///< agents, or agent and anchor
  std::int64_t t_us = 0;       ///< measurement time (ranges) or keyframe id
  bool operator<(const FactorKey& o) const {
    return std::tie(kind, a, b, t_us) < std::tie(o.kind, o.a, o.b, o.t_us);
  }
  bool operator==(const FactorKey& o) const {
    return kind == o.kind && a == o.a && b == o.b && t_us == o.t_us;
  }
};

using FactorIndex = std::size_t;

struct Factor {
  FactorKey key;
  std::unique_ptr<ceres::CostFunction> cost;
  std::vector<double*> blocks;  ///< Sim3 blocks first; a bias block last for ranges
  bool is_range = false;
  bool gated = false;           ///< excluded by the chi-square gate
  std::uint64_t keyframe_nodes[4] = {0, 0, 0, 0};  ///< NodeIds of the Sim3 blocks
  int num_nodes = 0;
};

/// Identifier of a keyframe node: (agent << 32) | id.
using NodeId = std::uint64_t;
inline NodeId makeNodeId(AgentId a, KeyframeId k) { return (std::uint64_t{a} << 32) | k; }
inline AgentId nodeAgent(NodeId n) { return static_cast<AgentId>(n >> 32); }
inline KeyframeId nodeKeyframe(NodeId n) { return static_cast<KeyframeId>(n & 0xffffffffu); }

struct KeyframeNode {
  KeyframeMeasurement meas;
  std::array<double, 8> S_G_C{};  ///< estimate (Sim3 parameter layout)
  bool active = false;            ///< part of the contiguous prefix, has factors
  std::vector<FactorIndex> factors;
};

struct GraphCounters {
  std::uint64_t keyframes = 0, inter_ranges = 0, anchor_ranges = 0, duplicates = 0;
  std::array<std::uint64_t, static_cast<std::size_t>(Reject::kCount)> rejected{};
  std::uint64_t gated = 0;  ///< ranges currently excluded by the gate
  std::uint64_t totalRejected() const {
    std::uint64_t s = 0;
    for (auto r : rejected) s += r;
    return s;
  }
};

/// Every measurement a graph accepted (fused or waiting for its keyframes).
struct MeasurementLog {
  std::vector<KeyframeMeasurement> keyframes;
  std::vector<InterRangeMeasurement> inter;
  std::vector<AnchorRangeMeasurement> anchor;
};

class SwarmGraph {
 public:
  SwarmGraph(GraphConfig config, const std::vector<AgentSetup>& agents,
             const std::vector<Anchor>& anchors);
  SwarmGraph(const SwarmGraph&) = delete;
  SwarmGraph& operator=(const SwarmGraph&) = delete;

  AddResult addKeyframe(const KeyframeMeasurement& m);
  AddResult addInterRange(const InterRangeMeasurement& m);
  AddResult addAnchorRange(const AnchorRangeMeasurement& m);
  /// What add would say now, without adding or counting anything: kRejected
  /// with the reason, kDuplicate, or kAccepted for a measurement it would
  /// take (fused or waiting; only kBufferFull is left to add). The daemon
  /// journals what arrives while a long solve holds the graph with it.
  AddResult check(const KeyframeMeasurement& m) const;
  AddResult check(const InterRangeMeasurement& m) const;
  AddResult check(const AnchorRangeMeasurement& m) const;

  // ---- read access ----
  const GraphConfig& config() const { return config_; }
  const GraphCounters& counters() const { return counters_; }
  std::vector<AgentId> agentIds() const;
  bool hasAgent(AgentId a) const { return agents_.count(a) != 0; }
  const AgentSetup& setup(AgentId a) const { return agents_.at(a).setup; }
  /// Number of active (connected) keyframes of an agent.
  std::size_t numActive(AgentId a) const { return agents_.at(a).n_active; }
  /// The lowest id of a's keyframes held beyond the connected ones (waiting
  /// for a missing predecessor): the missing ones are numActive(a) to it.
  std::optional<KeyframeId> firstWaiting(AgentId a) const {
    const auto& k = agents_.at(a).kfs;
    const auto it = k.lower_bound(static_cast<KeyframeId>(agents_.at(a).n_active));
    return it == k.end() ? std::nullopt : std::optional<KeyframeId>(it->first);
  }
  std::size_t numActiveTotal() const;
  std::size_t numPending() const { return pending_inter_.size() + pending_anchor_.size(); }
  /// Self-check of the pending buffer (for tests and fuzzing; O(n log n)):
  /// every waiting range is pending and indexed under exactly the agents
  /// whose keyframes it still waits for, and every pending range waits.
  bool pendingConsistent() const;
  std::optional<Sim3d> estimate(AgentId a, KeyframeId k) const;
  const KeyframeNode* node(NodeId n) const;
  /// Active keyframes of one agent, in id order: (time, S_G_Ck).
  std::vector<std::pair<double, Sim3d>> trajectory(AgentId a) const;
  /// Latest active keyframe id of an agent, if any.
  std::optional<KeyframeId> latest(AgentId a) const;
  std::vector<AgentSetup> setups() const;
  std::vector<Anchor> anchors() const;
  /// Every accepted measurement, to build the same graph again from scratch.
  MeasurementLog measurements() const;
  /// Takes the keyframe estimates and biases of a graph built from the same
  /// measurements (FusionSolver::solveCanonical).
  void copyEstimatesFrom(const SwarmGraph& other);

  // ---- solver access ----
  std::vector<Factor>& factors() { return factors_; }
  const std::vector<Factor>& factors() const { return factors_; }
  /// All factor indices sorted by key (batch assembly order).
  std::vector<FactorIndex> canonicalOrder() const;
  /// All active keyframe nodes in (agent, id) order.
  std::vector<NodeId> activeNodes() const;
  KeyframeNode* mutableNode(NodeId n);
  /// Re-initialises every estimate from the priors and odometry alone.
  void resetToDeadReckoning();
  ceres::Manifold* manifold() const { return manifold_.get(); }
  /// Sets the estimate of a bias link (for tests and warm starts).
  std::optional<double> bias(std::uint32_t a, std::uint32_t b, bool anchor) const;

  /// The solver reports gate changes (+ gated, - restored).
  void countGated(std::int64_t change) {
    counters_.gated = static_cast<std::uint64_t>(static_cast<std::int64_t>(counters_.gated) + change);
  }

 private:
  using InterKey = std::tuple<AgentId, AgentId, std::int64_t>;   ///< (lower id, higher id, timeKey)
  using AnchorKey = std::tuple<AgentId, AnchorId, std::int64_t>;  ///< (agent, anchor, timeKey)
  struct AgentState {
    AgentSetup setup;
    std::map<KeyframeId, KeyframeNode> kfs;
    std::size_t n_active = 0;
    // The pending ranges whose bracket on this agent is not complete yet (no
    // active keyframe after their time), by time. A new active keyframe
    // re-examines only those older than it, so that a keyframe costs
    // O(log n) however many ranges wait (e.g. far in the future, from a rogue
    // peer). Invariant: a pending range is in an agent's set iff its bracket
    // on that agent is kPending.
    std::set<std::pair<double, InterKey>> waiting_inter;
    std::set<std::pair<double, AnchorKey>> waiting_anchor;
  };
  struct Bracket {
    KeyframeNode* n0;
    KeyframeNode* n1;
    double alpha;
  };
  enum class BracketStatus { kOk, kPending, kBefore };

  AddResult reject(Reject r);
  /// Counts a result that took nothing (a rejection or a duplicate).
  AddResult counted(const AddResult& r);
  void activateFrom(AgentId a);
  BracketStatus bracket(AgentId a, double t, Bracket* out);
  /// Whether t is before a's first keyframe (bracket kBefore).
  bool beforeFirstKeyframe(AgentId a, double t) const;
  /// Whether a range at time t waits for a's keyframes (bracket kPending).
  bool waitsOn(AgentId a, double t) const;
  bool tryAddInter(const InterRangeMeasurement& m);
  bool tryAddAnchor(const AnchorRangeMeasurement& m);
  void retryPending(AgentId a);
  double* biasBlock(std::uint32_t a, std::uint32_t b, bool anchor);
  FactorIndex pushFactor(Factor f);

  GraphConfig config_;
  std::map<AgentId, AgentState> agents_;
  std::map<AnchorId, Anchor> anchors_;
  std::vector<Factor> factors_;
  // Every range ever accepted (fused or pending): duplicate detection, measurements().
  std::map<InterKey, InterRangeMeasurement> seen_inter_;
  std::map<AnchorKey, AnchorRangeMeasurement> seen_anchor_;
  std::map<InterKey, InterRangeMeasurement> pending_inter_;
  std::map<AnchorKey, AnchorRangeMeasurement> pending_anchor_;
  // Bias blocks: key (a, b, is_anchor). std::map nodes keep addresses stable.
  std::map<std::tuple<std::uint32_t, std::uint32_t, bool>, double> bias_;
  std::unique_ptr<ceres::Manifold> manifold_;
  GraphCounters counters_;
};

/// Microsecond key of a measurement time (ranges are keyed by it).
inline std::int64_t timeKey(double t) { return static_cast<std::int64_t>(std::llround(t * 1e6)); }

}  // namespace covor::fusion
