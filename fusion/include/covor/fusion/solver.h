// Incremental and batch Levenberg-Marquardt over a SwarmGraph.
//
// Incremental update (the paper's CheckFusion + DataFusion):
//  * CheckFusion: cheap test of the factors added since the last solve. It
//    evaluates the new range residuals at the current (dead-reckoned)
//    estimate; a solve is worth it when their mean normalised square exceeds
//    `check_chi2`, or when `max_keyframes_between_solves` keyframes passed.
//  * DataFusion: LM over a bounded window: the last `window` keyframes of each
//    agent plus every keyframe touched by factors added since the last solve.
//    Keyframes outside the window that share a factor with it are held
//    constant. The work per update is bounded by the window, not the graph.
//  * Gating: after a solve, ranges in the window whose normalised residual
//    exceeds `gate_chi2` are excluded and counted, and the window is solved
//    again.
//  * A full batch solve is triggered every `full_solve_every` keyframes (0 =
//    never) and is the reference (solveBatch).
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <optional>
#include <vector>

#include "covor/fusion/swarm_graph.h"

namespace ceres {
class LossFunction;
class Problem;
}  // namespace ceres

namespace covor::fusion {

enum class RobustLoss : std::uint8_t { kNone, kHuber, kCauchy };

struct SolverConfig {
  RobustLoss loss = RobustLoss::kCauchy;
  double loss_scale = 2.0;  ///< in normalised (sigma) units
  bool gating = true;
  double gate_chi2 = 16.0;  ///< 1-dof bound on the normalised squared range residual
  int window = 8;           ///< keyframes per agent in the incremental window
  double check_chi2 = 4.0;
  int max_keyframes_between_solves = 40;  ///< total over all agents
  int full_solve_every = 0;               ///< keyframes (total), 0 = never
  int max_iterations = 3;  ///< per incremental solve (warm-started; the window moves on)
  /// LM's first trust-region radius. Warm-started solves start close to the
  /// optimum, so a near-Gauss-Newton first step (large radius) converges in
  /// fewer iterations than Ceres' default 1e4: on the default replay 30 %
  /// fewer solves and iterations, and a better real-time estimate.
  double lm_initial_radius = 1e8;
  /// Windowed solves stop once an LM step lowers the cost by less than this
  /// fraction (re-acquisitions and recoveries, which start far from the
  /// optimum, use 1e-6; whole-graph solves 1e-12). 1e-2 needs 13 % fewer
  /// instructions than 1e-6, with the same final estimates and as good a
  /// real-time estimate.
  /// Before the canonical finish existed it was 1e-6: with 1e-2, in-process
  /// daemon replicas had ended 202-211 m apart in 3 of 6 runs under load
  /// (AgentNode.ThreeAgentsInOneProcessAgree), since their warm final solves
  /// started from different live estimates. docs/accuracy.md has the measurements.
  double function_tolerance = 1e-2;
  int batch_max_iterations = 100;
  /// Scale initialisation: until an agent has had this many ranges in a
  /// solve, its ranges are solved without robust loss and without gating
  /// (a monocular agent's first scale guess can be off by a large factor,
  /// which a robust loss would read as all-outliers). The solve that
  /// initialises an agent is a full one, so its whole past is corrected.
  int init_min_ranges = 8;
  /// Re-acquisition: an initialised agent whose latest reinit_min_ranges ranges
  /// (gated or not) have a median squared normalised residual above
  /// reinit_chi2 has drifted further than the robust loss and the gate can
  /// follow, typically after a long stretch out of range (the gate ignores
  /// the state's own uncertainty). A median of 3 or more, so one NLOS outlier
  /// does not count. Its ranges are then solved like at initialisation: plain
  /// least squares with its history free (up to max_bridge keyframes; the
  /// other agents held), then robust and gated in the usual window.
  double reinit_chi2 = 25.0;
  int reinit_min_ranges = 3;
  int reinit_cooldown = 30;  ///< keyframes of the agent between two re-acquisitions
  /// Also free the last reinit_peer_keyframes keyframes of every peer the
  /// drifted agent ranged to in that stretch (0: the peers are held). Agents
  /// that range mostly to each other drift together, and held peers pin the
  /// drifted agent to the old error. 200 gives a better real-time estimate
  /// for 1.5-1.9 times the DataFusion time (docs/accuracy.md).
  int reinit_peer_keyframes = 0;
  /// Gap bridging: when an agent gets ranges again after a stretch without,
  /// the window reaches back to `window` keyframes before its last ranged
  /// keyframe, so that the whole gap is corrected (at most max_bridge
  /// keyframes per agent).
  int max_bridge = 400;
  /// Correction propagation: after a windowed solve, an agent whose odometry
  /// factor into the window (from the fixed past) has a squared normalised
  /// residual above this gets a window twice as long, up to max_extensions
  /// times: the correction wants to reach further back.
  double propagate_chi2 = 14.0;
  int max_extensions = 4;
  /// latestCovariance frees the last covariance_keyframes / agents keyframes
  /// of every agent (at least `window`) and holds the rest, so its work does
  /// not grow with the graph or the swarm. The 8-keyframe incremental window
  /// alone would claim 0.2 m where the error is 4.5 m (default replay, mean
  /// NEES 2400); 200 per agent give a mean NEES of 7 at about 20 ms
  /// (docs/accuracy.md).
  int covariance_keyframes = 800;
  /// End of stream, FinishMode::kWarm: when more than this fraction of the
  /// ranges is gated after the warm-started final solve, the incremental path
  /// has left the estimate in another basin (e.g. a monocular scale collapsed
  /// while ranges arrived late and out of order: 27 % gated against 1 %
  /// normally), and finish() solves the canonical solution instead, which
  /// depends on the measurements only.
  double finish_fallback_gated = 0.1;
  /// The same check during the run: when more than recover_gated of the
  /// latest recover_ranges ranges (0: of all ranges) are gated after an
  /// update, the live estimate has left the basin (agents that drifted
  /// together out of the anchor's reach; monocular scales collapsed while
  /// ranges arrived late). The remedy, at most every recover_cooldown
  /// keyframes: a robust solve of the last recover_keyframes keyframes
  /// (shared among the agents, like covariance_keyframes) with their ranges'
  /// gates open again, recover_iterations LM iterations, bounded work (10-45
  /// ms on KITTI-00); when the check still fails after it, or
  /// recover_keyframes is 0, the canonical solution, whose work grows with
  /// the graph (0.3-0.5 s for KITTI-00). recover_gated 0 disables both.
  /// A window of recent ranges keeps the check as sensitive late in a long
  /// mission as early on; docs/accuracy.md has the measurements.
  double recover_gated = 0.05;
  int recover_ranges = 150;
  int recover_cooldown = 200;
  int recover_keyframes = 400;
  int recover_iterations = 10;
  /// Long missions. Two run-time solves take the whole graph: the one that
  /// initialises an agent's scale (and the robust solve after it) and the
  /// recovery guard's canonical re-solve. Their work grows with the mission
  /// (KITTI-00 driven back and forth 10 times, 13,284 keyframes: up to 40 s
  /// for one update, seed 2). They do so only while the graph
  /// holds at most this many keyframes (0: always). Beyond, the
  /// initialisation frees the initialising agents' last
  /// whole_graph_max_keyframes / 2 keyframes and every agent's last
  /// recover_keyframes (shared, as in the recovery), and the recovery
  /// re-solves the last whole_graph_max_keyframes keyframes (shared) the way
  /// it otherwise does the last recover_keyframes, in place of the canonical
  /// solution; solveCanonical's in-order run then keeps the recovery guard.
  /// The default is about 2.25 times the default replay (1,332 keyframes).
  /// The end-of-stream solveCanonical and full_solve_every still take the
  /// whole graph. docs/accuracy.md ("Long missions") has the measurements.
  int whole_graph_max_keyframes = 3000;
};

struct UpdateStats {
  bool solved = false;
  bool full = false;
  double check_ms = 0.0;
  double fusion_ms = 0.0;
  int iterations = 0;
  std::size_t window_keyframes = 0;
  std::size_t window_factors = 0;
  std::uint64_t gated = 0;
  std::size_t reacquired = 0;  ///< agents re-initialised by this update
  bool canonical_fallback = false;  ///< finish(kWarm) or update() fell back to solveCanonical
  bool local_recovery = false;      ///< update() re-solved the recent keyframes (recover_gated)
  /// A solve that would have taken the whole graph was bounded instead
  /// (whole_graph_max_keyframes): an initialisation, or a recovery that
  /// would have fallen back to the canonical solution.
  bool bounded_instead_of_whole = false;
};

struct BatchOptions {
  bool from_dead_reckoning = true;
  int max_iterations = 100;
};

class FusionSolver {
 public:
  FusionSolver(SwarmGraph& graph, SolverConfig config);
  ~FusionSolver();
  FusionSolver(const FusionSolver&) = delete;
  FusionSolver& operator=(const FusionSolver&) = delete;

  /// CheckFusion and, when worth it, DataFusion on what arrived since the last call.
  UpdateStats update();
  /// End of stream. kCanonical (the default): solveCanonical, so that every
  /// replica with the same measurements ends bit for bit at the same estimate
  /// whatever order they arrived in. kWarm: fuses what is left and runs a
  /// warm-started full solve, falling back to solveCanonical when more than
  /// finish_fallback_gated of the ranges end gated; cheaper, but after
  /// another delivery order it can end in a neighbouring optimum (4 agents on
  /// KITTI-02: 3 m from the canonical one in 7 of 8 schedules).
  enum class FinishMode : std::uint8_t { kCanonical, kWarm };
  UpdateStats finish(FinishMode mode = FinishMode::kCanonical);
  /// Solves the whole graph (reference). Deterministic given the measurement set
  /// when from_dead_reckoning is true.
  UpdateStats solveBatch(const BatchOptions& opt);
  /// The canonical solution: a fresh replica of the graph fed every accepted
  /// measurement in time order, with an update after each, then the warm
  /// finish (its fallback off, and the recovery guard only beyond
  /// whole_graph_max_keyframes, where its remedy is bounded: neither calls
  /// this again).
  /// Deterministic given the measurement set, like the batch from dead
  /// reckoning, but it initialises the agents' scales one after another as
  /// the in-order incremental path does, where the batch, starting every
  /// scale at once, can settle in a wrong basin (4 agents on KITTI-02: 16-66 m
  /// against 5-19 m). Replaces this graph's estimate, gates and solver state.
  /// Costs an in-order incremental run (about the batch's time on KITTI-00).
  UpdateStats solveCanonical();
  /// solveCanonical's in-order run without its whole-graph finish: the
  /// estimate a replica fed every measurement in time order holds at the
  /// end, as deterministic. Beyond whole_graph_max_keyframes each of its
  /// updates is bounded, so its time grows only linearly with the mission:
  /// a restart of a long mission (KITTI-00 driven back and forth 10 times,
  /// 13,284 keyframes, seeds 1 and 2) takes 10.0 and 15.7 s instead of
  /// solveCanonical's 37.6 and 42.5 s, whose warm finish alone takes 26 s
  /// on seed 1. What its last measurements did not yet trigger, the next
  /// update() fuses.
  UpdateStats replayInOrder();
  /// Marginal covariance (7x7, tangent order rho, phi, sigma, left
  /// perturbation) of the latest keyframe of an agent under the Gaussian model,
  /// conditioned on the keyframes older than its window (covariance_keyframes;
  /// sparse QR). nullopt when not computable (unknown agent, no keyframe,
  /// rank-deficient problem).
  std::optional<Mat7> latestCovariance(AgentId agent);

  /// Marginal covariances (7x7 each, same tangent as latestCovariance) of the
  /// given keyframes under the Gaussian model of the whole graph: every factor
  /// that is not gated, without robust loss, biases held. At the optimum this
  /// is the Cramer-Rao bound of the linearised problem: no estimator that
  /// uses the same measurements has a smaller expected error. Costs a sparse
  /// QR of the whole graph (seconds for KITTI-00); nullopt when the graph is
  /// rank deficient or a node is unknown.
  std::optional<std::vector<Mat7>> marginalCovariances(const std::vector<NodeId>& nodes);

  /// Whether an agent's scale has been observed: it has had init_min_ranges
  /// ranges in a solve. Before that its estimate is dead reckoning at its
  /// prior scale (for a monocular agent, off by the unknown scale factor).
  bool initialised(AgentId agent) const;

  const SolverConfig& config() const { return config_; }
  /// Whether the graph is still small enough for whole-graph work during the
  /// run (whole_graph_max_keyframes); beyond, the solver bounds it, and the
  /// daemon skips the final solve on a signalled stop.
  bool wholeGraphAffordable() const;

  /// Called after every LM iteration and, in solveCanonical, after every
  /// measurement it replays: long solves show that they make progress (the
  /// daemon's watchdog). Must be cheap; empty by default.
  void setProgressCallback(std::function<void()> progress) { progress_ = std::move(progress); }

 private:
  struct SolveResult {
    int iterations = 0;
    std::uint64_t gated = 0;
  };
  struct SolveSpec {
    bool all_factors = false;  ///< every factor and every node (else: factors touching free_nodes)
    int max_iterations = 3;
    bool regate = false;       ///< re-decide the gates of the set's ranges and solve again
    /// Bias blocks constant (the initialising plain solves: a bias is a
    /// decimetre correction, and free it lets a gross misfit of an unknown
    /// monocular scale settle in a wrong minimum).
    bool hold_biases = false;
    double function_tolerance = 1e-12;  ///< Ceres' relative cost-change stop
    /// Leave out the ranges of an agent that is not initialised unless all
    /// of its keyframes are free. Bounded-window solves do: such an agent's
    /// position is off by what its unknown scale makes of the whole
    /// dead-reckoned path, and with its older keyframes held, a range drags
    /// its peers instead (3-agent KITTI-00, seed 2: one range pulled agent 1
    /// 10.9 m off). windowNodes frees an uninitialised agent's whole history
    /// when it is at most max_bridge keyframes long.
    bool uninitialised_ranges_need_whole_history = false;
    /// Agents being initialised by this solve: their ranges stay in, plain,
    /// whatever part of their history is free.
    std::vector<AgentId> initialising;
  };
  SolveResult solveOver(const std::vector<NodeId>& free_nodes, const SolveSpec& spec);
  /// Whole graph, re-gated; or, initialising (the ranges of agents being
  /// initialised are plain), not re-gated and with the biases held.
  static SolveSpec wholeGraph(int max_iterations, bool initialising);
  bool factorInitialised(const Factor& f) const;
  /// More than `fraction` of the latest `recent` ranges gated (0: of all ranges).
  bool tooManyGated(double fraction, std::size_t recent) const;
  /// The recover_gated remedy: the bounded re-solve, then if needed the
  /// canonical one; beyond whole_graph_max_keyframes the wide bounded re-solve.
  void recover(UpdateStats& st);
  /// Robust re-solve of the last `keyframes` keyframes (shared among the
  /// agents), their ranges' gates open again and re-decided at the result.
  void resolveRecent(std::size_t keyframes, UpdateStats& st);
  /// Replaces the estimate by solveCanonical (the recover_gated /
  /// finish_fallback_gated guards) and adds its work to `st`.
  void resolveCanonical(UpdateStats& st);
  /// solveCanonical (whole_graph_finish) and replayInOrder.
  UpdateStats inOrderRun(bool whole_graph_finish);
  /// Factors touching these nodes, in canonical order.
  std::vector<FactorIndex> touching(const std::vector<NodeId>& free_nodes, bool with_bias_priors) const;
  /// Adds the free nodes and the (non-gated) factors of `set`; others constant.
  std::size_t buildProblem(ceres::Problem& problem, const std::vector<NodeId>& free_nodes,
                           const std::vector<FactorIndex>& set, bool all_free, bool bias_free,
                           bool gaussian);
  /// Updates range counts; returns the agents that reached init_min_ranges.
  std::vector<AgentId> countRanges(const std::vector<FactorIndex>& fresh);
  /// Robust/plain state of every agent from the measurement counts alone, and
  /// every gate open again (finish and the batch decide them afresh).
  void startFromMeasurements();
  /// Keeps the latest reinit_min_ranges ranges of every agent.
  void noteRecentRanges(const std::vector<FactorIndex>& fresh);
  /// Initialised agents whose latest ranges disagree with the estimate (see reinit_chi2).
  std::vector<AgentId> drifted(const std::vector<FactorIndex>& fresh) const;
  SolveResult reacquire(const std::vector<AgentId>& lost);
  double medianNormalisedSquare(const std::vector<FactorIndex>& ranges) const;
  /// The bounded-window DataFusion, extended where corrections reach further back.
  void windowedSolve(const std::vector<FactorIndex>& fresh, UpdateStats& st);
  struct Window {
    std::vector<NodeId> nodes;
    std::map<AgentId, std::size_t> start;  ///< first free keyframe per agent
  };
  Window windowNodes(const std::vector<FactorIndex>& new_factors,
                     const std::map<AgentId, std::size_t>& min_len) const;
  double normalisedSquare(const Factor& f) const;
  /// The last total / agents keyframes of every agent (at least `window`).
  std::vector<NodeId> recentNodes(std::size_t total) const;
  void noteRanged(const std::vector<FactorIndex>& fresh);
  /// Beyond whole_graph_max_keyframes, what an initialisation frees: the
  /// initialising agents' recent histories and every agent's recent keyframes.
  std::vector<NodeId> initialisationNodes(const std::vector<AgentId>& became) const;

  SwarmGraph& graph_;
  SolverConfig config_;
  ceres::LossFunction* loss_ = nullptr;  // owned
  std::size_t seen_factors_ = 0;
  bool plain_ = false;  ///< every range without robust loss or gate (batch from scratch)
  std::map<AgentId, int> ranges_per_agent_;
  std::map<AgentId, KeyframeId> last_ranged_;  ///< newest keyframe touched by a solved range
  std::map<AgentId, bool> initialised_;
  std::map<AgentId, std::deque<FactorIndex>> recent_ranges_;  ///< latest ranges per agent
  std::map<AgentId, std::size_t> last_reinit_;  ///< keyframe count at the last re-acquisition
  std::size_t keyframes_at_last_solve_ = 0;
  std::size_t keyframes_at_last_full_ = 0;
  std::optional<std::size_t> keyframes_at_last_recovery_;
  /// The in-order run of solveCanonical: the recovery guard only beyond
  /// whole_graph_max_keyframes, where its remedy cannot call solveCanonical.
  bool in_canonical_run_ = false;
  std::function<void()> progress_;
};

}  // namespace covor::fusion
