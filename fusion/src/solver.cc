#include "covor/fusion/solver.h"

#include <ceres/covariance.h>
#include <ceres/loss_function.h>
#include <ceres/problem.h>
#include <ceres/solver.h>

#include <algorithm>
#include <chrono>
#include <set>
#include <tuple>
#include <unordered_set>

namespace covor::fusion {
namespace {

double msSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// The agents whose keyframes a factor touches (one or two), each once.
std::set<AgentId> agentsOf(const Factor& f) {
  std::set<AgentId> agents;
  for (int j = 0; j < f.num_nodes; ++j) agents.insert(nodeAgent(f.keyframe_nodes[j]));
  return agents;
}

// Reports every LM iteration to FusionSolver's progress callback.
class ProgressTick : public ceres::IterationCallback {
 public:
  explicit ProgressTick(const std::function<void()>& progress) : progress_(progress) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary&) override {
    progress_();
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const std::function<void()>& progress_;
};

ceres::Problem::Options problemOptions() {
  ceres::Problem::Options po;
  po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  return po;
}

// Covariances (7x7, in the manifold's tangent) of the given parameter blocks
// of `problem`, by sparse QR; nullopt when the problem is rank deficient or a
// block's covariance is not finite.
std::optional<std::vector<Mat7>> tangentCovariances(ceres::Problem& problem,
                                                    const std::vector<const double*>& blocks) {
  ceres::Covariance::Options co;
  co.algorithm_type = ceres::SPARSE_QR;
  co.num_threads = 1;
  co.apply_loss_function = false;
  ceres::Covariance cov(co);
  std::vector<std::pair<const double*, const double*>> pairs;
  pairs.reserve(blocks.size());
  for (const double* p : blocks) pairs.emplace_back(p, p);
  if (!cov.Compute(pairs, &problem)) return std::nullopt;
  std::vector<Mat7> out;
  out.reserve(blocks.size());
  for (const double* p : blocks) {
    Eigen::Matrix<double, 7, 7, Eigen::RowMajor> C;
    if (!cov.GetCovarianceBlockInTangentSpace(p, p, C.data()) || !C.allFinite()) return std::nullopt;
    out.push_back(Mat7(C));
  }
  return out;
}

}  // namespace

FusionSolver::FusionSolver(SwarmGraph& graph, SolverConfig config)
    : graph_(graph), config_(config) {
  switch (config_.loss) {
    case RobustLoss::kNone: loss_ = nullptr; break;
    case RobustLoss::kHuber: loss_ = new ceres::HuberLoss(config_.loss_scale); break;
    case RobustLoss::kCauchy: loss_ = new ceres::CauchyLoss(config_.loss_scale); break;
  }
}

FusionSolver::~FusionSolver() { delete loss_; }

double FusionSolver::normalisedSquare(const Factor& f) const {
  double r = 0.0;
  if (!f.cost->Evaluate(f.blocks.data(), &r, nullptr)) return 0.0;
  return r * r;
}

FusionSolver::Window FusionSolver::windowNodes(const std::vector<FactorIndex>& new_factors,
                                               const std::map<AgentId, std::size_t>& min_len) const {
  std::set<NodeId> nodes;
  const std::size_t w = static_cast<std::size_t>(std::max(config_.window, 1));
  std::map<AgentId, std::size_t> start;
  for (AgentId a : graph_.agentIds()) {
    const std::size_t n = graph_.numActive(a);
    std::size_t len = w;
    if (auto it = min_len.find(a); it != min_len.end()) len = std::max(len, it->second);
    start[a] = n > len ? n - len : 0;
  }
  for (FactorIndex i : new_factors) {
    const Factor& f = graph_.factors()[i];
    if (!f.is_range) continue;
    for (int j = 0; j < f.num_nodes; ++j) {
      const AgentId a = nodeAgent(f.keyframe_nodes[j]);
      auto it = last_ranged_.find(a);
      if (it == last_ranged_.end()) continue;
      const std::size_t n = graph_.numActive(a);
      const std::size_t from = it->second > w ? it->second - w : 0;
      const std::size_t bridge_limit = n > static_cast<std::size_t>(config_.max_bridge)
                                           ? n - static_cast<std::size_t>(config_.max_bridge)
                                           : 0;
      start[a] = std::min(start[a], std::max(from, bridge_limit));
    }
  }
  // An agent that is not initialised yet: its whole history, so that a range
  // can correct its scale along all of it (SolveSpec).
  for (FactorIndex i : new_factors) {
    const Factor& f = graph_.factors()[i];
    if (!f.is_range) continue;
    for (int j = 0; j < f.num_nodes; ++j) {
      const AgentId a = nodeAgent(f.keyframe_nodes[j]);
      const auto it = initialised_.find(a);
      if ((it == initialised_.end() || !it->second) &&
          graph_.numActive(a) <= static_cast<std::size_t>(config_.max_bridge))
        start[a] = 0;
    }
  }
  for (const auto& [a, s] : start)
    for (std::size_t k = s; k < graph_.numActive(a); ++k)
      nodes.insert(makeNodeId(a, static_cast<KeyframeId>(k)));
  for (FactorIndex i : new_factors) {
    const Factor& f = graph_.factors()[i];
    for (int j = 0; j < f.num_nodes; ++j) nodes.insert(f.keyframe_nodes[j]);
  }
  Window win;
  win.nodes.assign(nodes.begin(), nodes.end());
  win.start = std::move(start);
  return win;
}

void FusionSolver::noteRanged(const std::vector<FactorIndex>& fresh) {
  for (FactorIndex i : fresh) {
    const Factor& f = graph_.factors()[i];
    if (!f.is_range) continue;
    for (int j = 0; j < f.num_nodes; ++j) {
      const AgentId a = nodeAgent(f.keyframe_nodes[j]);
      const KeyframeId k = nodeKeyframe(f.keyframe_nodes[j]);
      auto [it, inserted] = last_ranged_.emplace(a, k);
      if (!inserted) it->second = std::max(it->second, k);
    }
  }
}

std::vector<FactorIndex> FusionSolver::touching(const std::vector<NodeId>& free_nodes,
                                                bool with_bias_priors) const {
  const auto& factors = graph_.factors();
  std::vector<FactorIndex> set;
  std::unordered_set<FactorIndex> seen;
  for (NodeId n : free_nodes)
    for (FactorIndex i : graph_.node(n)->factors)
      if (seen.insert(i).second) set.push_back(i);
  if (with_bias_priors) {
    // Bias priors of the bias blocks that these factors touch.
    std::unordered_set<const double*> biases;
    for (FactorIndex i : set)
      if (factors[i].is_range) biases.insert(factors[i].blocks.back());
    for (FactorIndex i = 0; i < factors.size(); ++i)
      if (factors[i].key.kind == FactorKind::kBiasPrior && biases.count(factors[i].blocks[0]))
        set.push_back(i);
  }
  std::sort(set.begin(), set.end(),
            [&](FactorIndex x, FactorIndex y) { return factors[x].key < factors[y].key; });
  return set;
}

std::size_t FusionSolver::buildProblem(ceres::Problem& problem, const std::vector<NodeId>& free_nodes,
                                       const std::vector<FactorIndex>& set, bool all_free,
                                       bool bias_free, bool gaussian) {
  std::unordered_set<const double*> free_blocks;
  for (NodeId n : free_nodes) {
    KeyframeNode* node = graph_.mutableNode(n);
    problem.AddParameterBlock(node->S_G_C.data(), 8, graph_.manifold());
    free_blocks.insert(node->S_G_C.data());
  }
  std::size_t used = 0;
  for (FactorIndex i : set) {
    Factor& f = graph_.factors()[i];
    if (f.gated) continue;
    for (std::size_t b = 0; b < f.blocks.size(); ++b) {
      double* p = f.blocks[b];
      if (problem.HasParameterBlock(p)) continue;
      const bool is_bias =
          f.key.kind == FactorKind::kBiasPrior || (f.is_range && b + 1 == f.blocks.size());
      if (is_bias) {
        problem.AddParameterBlock(p, 1);
        if (!bias_free) problem.SetParameterBlockConstant(p);
      } else {
        problem.AddParameterBlock(p, 8, graph_.manifold());
        if (!all_free && free_blocks.count(p) == 0) problem.SetParameterBlockConstant(p);
      }
    }
    const bool robust = !gaussian && f.is_range && factorInitialised(f);
    problem.AddResidualBlock(f.cost.get(), robust ? loss_ : nullptr, f.blocks);
    ++used;
  }
  return used;
}

FusionSolver::SolveSpec FusionSolver::wholeGraph(int max_iterations, bool initialising) {
  SolveSpec spec;
  spec.all_factors = true;
  spec.max_iterations = max_iterations;
  spec.regate = !initialising;
  spec.hold_biases = initialising;
  return spec;
}

FusionSolver::SolveResult FusionSolver::solveOver(const std::vector<NodeId>& free_nodes,
                                                  const SolveSpec& spec) {
  auto& factors = graph_.factors();
  SolveResult result;
  const bool all_factors = spec.all_factors;
  // Residual set: all factors, or those touching a free node.
  std::vector<FactorIndex> set = all_factors ? graph_.canonicalOrder()
                                             : touching(free_nodes, graph_.config().estimate_bias);
  if (spec.uninitialised_ranges_need_whole_history) {
    std::map<AgentId, std::size_t> free_count;
    for (NodeId n : free_nodes) ++free_count[nodeAgent(n)];
    const auto held_uninitialised = [&](AgentId a) {
      if (std::find(spec.initialising.begin(), spec.initialising.end(), a) != spec.initialising.end())
        return false;
      const auto it = initialised_.find(a);
      return (it == initialised_.end() || !it->second) && free_count[a] < graph_.numActive(a);
    };
    set.erase(std::remove_if(set.begin(), set.end(),
                             [&](FactorIndex i) {
                               const Factor& f = factors[i];
                               if (!f.is_range) return false;
                               for (int j = 0; j < f.num_nodes; ++j)
                                 if (held_uninitialised(nodeAgent(f.keyframe_nodes[j]))) return true;
                               return false;
                             }),
              set.end());
  }
  if (set.empty()) return result;

  for (int pass = 0; pass < 2; ++pass) {
    ceres::Problem problem(problemOptions());
    const std::size_t used = buildProblem(problem, free_nodes, set, all_factors,
                                          graph_.config().estimate_bias && !spec.hold_biases, false);
    if (used == 0) return result;
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    so.minimizer_type = ceres::TRUST_REGION;
    so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
    so.max_num_iterations = spec.max_iterations;
    so.initial_trust_region_radius = config_.lm_initial_radius;
    so.num_threads = 1;
    so.logging_type = ceres::SILENT;
    so.minimizer_progress_to_stdout = false;
    so.function_tolerance = spec.function_tolerance;
    so.gradient_tolerance = all_factors ? 1e-14 : 1e-10;
    so.parameter_tolerance = all_factors ? 1e-12 : 1e-6;
    ProgressTick tick(progress_);
    if (progress_) so.callbacks.push_back(&tick);
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    result.iterations += static_cast<int>(summary.iterations.size());

    if (!config_.gating || !spec.regate) break;
    // Re-decide the gate of every range in the set at the new estimate: a
    // range gated while the estimate was poor comes back once it fits.
    std::uint64_t newly = 0;
    std::int64_t change = 0;
    bool changed = false;
    for (FactorIndex i : set) {
      Factor& f = factors[i];
      if (!f.is_range || !factorInitialised(f)) continue;
      const bool out = normalisedSquare(f) > config_.gate_chi2;
      if (out && !f.gated) ++newly;
      if (out != f.gated) {
        change += out ? 1 : -1;
        changed = true;
      }
      f.gated = out;
    }
    result.gated += newly;
    graph_.countGated(change);
    if (!changed) break;
  }
  return result;
}

bool FusionSolver::initialised(AgentId agent) const {
  const auto it = initialised_.find(agent);
  return it != initialised_.end() && it->second;
}

bool FusionSolver::factorInitialised(const Factor& f) const {
  if (plain_) return false;
  for (int j = 0; j < f.num_nodes; ++j) {
    auto it = initialised_.find(nodeAgent(f.keyframe_nodes[j]));
    if (it == initialised_.end() || !it->second) return false;
  }
  return true;
}

std::vector<AgentId> FusionSolver::countRanges(const std::vector<FactorIndex>& fresh) {
  std::vector<AgentId> became;
  for (FactorIndex i : fresh) {
    const Factor& f = graph_.factors()[i];
    if (!f.is_range) continue;
    for (AgentId a : agentsOf(f)) ++ranges_per_agent_[a];
  }
  for (const auto& [a, n] : ranges_per_agent_) {
    if (!initialised_[a] && n >= config_.init_min_ranges) became.push_back(a);
  }
  return became;
}

void FusionSolver::startFromMeasurements() {
  // From the measurements alone: an agent's ranges are robust once it has
  // init_min_ranges of them, and every gate is decided again by the solve.
  std::int64_t restored = 0;
  for (auto& f : graph_.factors()) {
    restored += f.gated ? 1 : 0;
    f.gated = false;
  }
  graph_.countGated(-restored);
  std::map<AgentId, int> count;
  for (const Factor& f : graph_.factors()) {
    if (!f.is_range) continue;
    for (AgentId a : agentsOf(f)) ++count[a];
  }
  ranges_per_agent_ = count;
  initialised_.clear();
  for (const auto& [a, n] : count) initialised_[a] = n >= config_.init_min_ranges;
}

void FusionSolver::noteRecentRanges(const std::vector<FactorIndex>& fresh) {
  for (FactorIndex i : fresh) {
    const Factor& f = graph_.factors()[i];
    if (!f.is_range) continue;
    for (AgentId a : agentsOf(f)) {
      auto& q = recent_ranges_[a];
      q.push_back(i);
      while (q.size() > static_cast<std::size_t>(config_.reinit_min_ranges)) q.pop_front();
    }
  }
}

std::vector<AgentId> FusionSolver::drifted(const std::vector<FactorIndex>& fresh) const {
  // Agents with fresh ranges whose latest reinit_min_ranges ranges, gated or
  // not, disagree with the current estimate.
  std::set<AgentId> touched;
  for (FactorIndex i : fresh)
    if (graph_.factors()[i].is_range)
      for (AgentId a : agentsOf(graph_.factors()[i])) touched.insert(a);
  std::vector<AgentId> out;
  for (AgentId a : touched) {
    auto it = initialised_.find(a);
    if (it == initialised_.end() || !it->second) continue;
    auto q = recent_ranges_.find(a);
    if (q == recent_ranges_.end() ||
        q->second.size() < static_cast<std::size_t>(config_.reinit_min_ranges))
      continue;
    if (auto r = last_reinit_.find(a);
        r != last_reinit_.end() &&
        graph_.numActive(a) < r->second + static_cast<std::size_t>(config_.reinit_cooldown))
      continue;
    if (medianNormalisedSquare({q->second.begin(), q->second.end()}) > config_.reinit_chi2)
      out.push_back(a);
  }
  return out;
}

FusionSolver::SolveResult FusionSolver::reacquire(const std::vector<AgentId>& lost) {
  // Plain least squares for the drifted agents' ranges with their histories
  // free (a drift built up out of range is spread over all of it; at most
  // max_bridge keyframes, so that the work stays bounded), optionally the
  // recent keyframes of the peers they ranged to, and the other agents held;
  // the robust window follows in update().
  std::vector<NodeId> free_nodes;
  const auto bridge = static_cast<std::size_t>(config_.max_bridge);
  for (AgentId a : lost) {
    initialised_[a] = false;
    recent_ranges_[a].clear();
    const std::size_t n = graph_.numActive(a);
    last_reinit_[a] = n;
    for (std::size_t k = n > bridge ? n - bridge : 0; k < n; ++k)
      free_nodes.push_back(makeNodeId(a, static_cast<KeyframeId>(k)));
  }
  if (config_.reinit_peer_keyframes > 0) {
    const std::set<AgentId> lost_set(lost.begin(), lost.end());
    std::set<AgentId> peers;
    for (FactorIndex i : touching(free_nodes, false)) {
      const Factor& f = graph_.factors()[i];
      if (!f.is_range) continue;
      for (AgentId b : agentsOf(f))
        if (lost_set.count(b) == 0) peers.insert(b);
    }
    const auto w = static_cast<std::size_t>(config_.reinit_peer_keyframes);
    for (AgentId b : peers) {
      const std::size_t n = graph_.numActive(b);
      for (std::size_t k = n > w ? n - w : 0; k < n; ++k)
        free_nodes.push_back(makeNodeId(b, static_cast<KeyframeId>(k)));
    }
  }
  SolveSpec spec;
  spec.max_iterations = config_.max_iterations;
  spec.hold_biases = true;
  spec.function_tolerance = 1e-6;
  const SolveResult r = solveOver(free_nodes, spec);
  for (AgentId a : lost) initialised_[a] = true;
  return r;
}

double FusionSolver::medianNormalisedSquare(const std::vector<FactorIndex>& ranges) const {
  if (ranges.empty()) return 0.0;
  std::vector<double> v;
  v.reserve(ranges.size());
  for (FactorIndex i : ranges) v.push_back(normalisedSquare(graph_.factors()[i]));
  auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

void FusionSolver::windowedSolve(const std::vector<FactorIndex>& fresh, UpdateStats& st) {
  // Where the correction at an agent's oldest free keyframe is still large,
  // the window of that agent is doubled and solved again, so that
  // corrections reach as far back as they matter and no further.
  const auto& factors = graph_.factors();
  std::map<AgentId, std::size_t> min_len;
  for (int round = 0;; ++round) {
    const Window win = windowNodes(fresh, min_len);
    SolveSpec spec;
    spec.max_iterations = config_.max_iterations;
    spec.regate = round == 0;
    spec.function_tolerance = config_.function_tolerance;
    spec.uninitialised_ranges_need_whole_history = true;
    const SolveResult r = solveOver(win.nodes, spec);
    st.iterations += r.iterations;
    st.gated += r.gated;
    st.window_keyframes = std::max(st.window_keyframes, win.nodes.size());
    if (round >= config_.max_extensions) break;
    bool extend = false;
    for (const auto& [a, k] : win.start) {
      if (k == 0) continue;
      // Tension of the odometry factor that ties the window to the fixed past.
      const KeyframeNode* n = graph_.node(makeNodeId(a, static_cast<KeyframeId>(k)));
      for (FactorIndex i : n->factors) {
        const Factor& f = factors[i];
        if (f.key.kind != FactorKind::kOdometry || f.key.t_us != static_cast<std::int64_t>(k))
          continue;
        Vec7 res;
        f.cost->Evaluate(f.blocks.data(), res.data(), nullptr);
        if (res.squaredNorm() > config_.propagate_chi2) {
          min_len[a] = 2 * (graph_.numActive(a) - k);
          extend = true;
        }
      }
    }
    if (!extend) break;
  }
}

UpdateStats FusionSolver::update() {
  UpdateStats st;
  const auto t0 = std::chrono::steady_clock::now();
  auto& factors = graph_.factors();
  std::vector<FactorIndex> fresh;
  double chi2_sum = 0.0;
  int n_ranges = 0;
  for (FactorIndex i = seen_factors_; i < factors.size(); ++i) {
    fresh.push_back(i);
    if (factors[i].is_range) {
      chi2_sum += normalisedSquare(factors[i]);
      ++n_ranges;
    }
  }
  const std::size_t kfs = graph_.numActiveTotal();
  const bool too_long = kfs - keyframes_at_last_solve_ >=
                        static_cast<std::size_t>(config_.max_keyframes_between_solves);
  const bool disagree = n_ranges > 0 && chi2_sum / n_ranges > config_.check_chi2;
  bool full = config_.full_solve_every > 0 &&
              kfs - keyframes_at_last_full_ >= static_cast<std::size_t>(config_.full_solve_every);
  st.check_ms = msSince(t0);
  if (fresh.empty() || (!too_long && !disagree && !full)) return st;

  const auto t1 = std::chrono::steady_clock::now();
  st.solved = true;
  // An agent whose scale just became observable: first solve its window
  // without robust loss (it is not initialised yet), then correct its past.
  const std::vector<AgentId> became = countRanges(fresh);
  std::vector<NodeId> init_nodes;  // the bounded initialisation's free keyframes
  // Its solves: the whole-graph ones (plain, then robust) over init_nodes only.
  const auto boundedInitialisation = [&](bool plain) {
    SolveSpec spec = wholeGraph(config_.max_iterations, plain);
    spec.all_factors = false;
    spec.uninitialised_ranges_need_whole_history = true;
    return spec;
  };
  if (!became.empty()) {
    // Plain least squares for these agents' ranges: their scale can only
    // change through all their keyframes at once. The whole graph while it is
    // affordable, else the recent part (whole_graph_max_keyframes).
    if (wholeGraphAffordable()) {
      solveOver(graph_.activeNodes(), wholeGraph(config_.max_iterations, true));
      full = true;
    } else {
      init_nodes = initialisationNodes(became);
      SolveSpec spec = boundedInitialisation(true);
      spec.initialising = became;
      st.iterations += solveOver(init_nodes, spec).iterations;
      st.bounded_instead_of_whole = true;
    }
    for (AgentId a : became) initialised_[a] = true;
  }
  noteRecentRanges(fresh);
  const std::vector<AgentId> lost =
      full || !init_nodes.empty() ? std::vector<AgentId>{} : drifted(fresh);
  if (!lost.empty()) {
    st.reacquired = lost.size();
    st.iterations += reacquire(lost).iterations;
  }
  if (full) {
    st.full = true;
    const auto nodes = graph_.activeNodes();
    const SolveResult r = solveOver(nodes, wholeGraph(config_.max_iterations, false));
    st.iterations = r.iterations;
    st.gated = r.gated;
    st.window_keyframes = nodes.size();
    st.window_factors = factors.size();
    keyframes_at_last_full_ = kfs;
  } else if (!init_nodes.empty()) {
    // The robust, re-gated solve that follows an initialisation, over the same keyframes.
    const SolveResult r = solveOver(init_nodes, boundedInitialisation(false));
    st.iterations += r.iterations;
    st.gated += r.gated;
    st.window_keyframes = init_nodes.size();
  } else {
    windowedSolve(fresh, st);
  }
  noteRanged(fresh);
  seen_factors_ = factors.size();
  keyframes_at_last_solve_ = kfs;
  if (config_.recover_gated > 0.0 && (!in_canonical_run_ || !wholeGraphAffordable()) &&
      tooManyGated(config_.recover_gated, static_cast<std::size_t>(config_.recover_ranges)) &&
      (!keyframes_at_last_recovery_ ||
       kfs - *keyframes_at_last_recovery_ >= static_cast<std::size_t>(config_.recover_cooldown))) {
    recover(st);
    keyframes_at_last_recovery_ = kfs;
  }
  st.fusion_ms = msSince(t1);
  return st;
}

void FusionSolver::recover(UpdateStats& st) {
  // The incremental path has lost the estimate (see recover_gated).
  if (!wholeGraphAffordable()) {
    // A long mission: no canonical solution during the run (its work grows
    // with the graph). The bounded remedy instead frees the last
    // whole_graph_max_keyframes keyframes at once: the drift of a long
    // mission reaches further back than recover_keyframes, and the fraction
    // of gated ranges can fall below the guard's threshold after a re-solve
    // that is too short to bring the estimate back (docs/accuracy.md).
    resolveRecent(static_cast<std::size_t>(std::max(config_.whole_graph_max_keyframes, config_.recover_keyframes)), st);
    st.local_recovery = true;
    st.bounded_instead_of_whole = true;
    return;
  }
  // First the bounded remedy over the recent keyframes.
  if (config_.recover_keyframes > 0) {
    resolveRecent(static_cast<std::size_t>(config_.recover_keyframes), st);
    st.local_recovery = true;
    if (!tooManyGated(config_.recover_gated, static_cast<std::size_t>(config_.recover_ranges)))
      return;
  }
  // Still lost (e.g. monocular scales collapsed while ranges arrived late):
  // the canonical solution, which depends on the measurements only.
  resolveCanonical(st);
  st.full = true;
}

void FusionSolver::resolveRecent(std::size_t keyframes, UpdateStats& st) {
  // The last `keyframes` keyframes (shared among the agents) free, their
  // ranges' gates open again, robust LM; then the gates are re-decided at
  // the result.
  const std::vector<NodeId> free_nodes = recentNodes(keyframes);
  std::int64_t opened = 0;
  for (FactorIndex i : touching(free_nodes, false)) {
    Factor& f = graph_.factors()[i];
    if (f.is_range && f.gated) {
      f.gated = false;
      --opened;
    }
  }
  graph_.countGated(opened);
  SolveSpec spec;
  spec.max_iterations = config_.recover_iterations;
  spec.regate = true;
  spec.function_tolerance = 1e-6;
  spec.uninitialised_ranges_need_whole_history = true;
  const SolveResult r = solveOver(free_nodes, spec);
  st.iterations += r.iterations;
  st.gated += r.gated;
  st.window_keyframes = std::max(st.window_keyframes, free_nodes.size());
}

void FusionSolver::resolveCanonical(UpdateStats& st) {
  const UpdateStats b = solveCanonical();
  st.iterations += b.iterations;
  st.gated = b.gated;
  st.canonical_fallback = true;
}

UpdateStats FusionSolver::solveCanonical() { return inOrderRun(true); }

UpdateStats FusionSolver::replayInOrder() { return inOrderRun(false); }

UpdateStats FusionSolver::inOrderRun(bool whole_graph_finish) {
  const auto t0 = std::chrono::steady_clock::now();
  // The measurements in the canonical order: by time; at equal times
  // keyframes, then inter-agent ranges, then anchor ranges; then by ids.
  const MeasurementLog log = graph_.measurements();
  struct Item {
    double t;
    int kind;
    std::uint32_t a, b;
    std::size_t index;
  };
  std::vector<Item> order;
  order.reserve(log.keyframes.size() + log.inter.size() + log.anchor.size());
  for (std::size_t i = 0; i < log.keyframes.size(); ++i)
    order.push_back({log.keyframes[i].t, 0, log.keyframes[i].agent, log.keyframes[i].id, i});
  for (std::size_t i = 0; i < log.inter.size(); ++i)
    order.push_back({log.inter[i].t, 1, log.inter[i].agent_a, log.inter[i].agent_b, i});
  for (std::size_t i = 0; i < log.anchor.size(); ++i)
    order.push_back({log.anchor[i].t, 2, log.anchor[i].agent, log.anchor[i].anchor, i});
  std::sort(order.begin(), order.end(), [](const Item& x, const Item& y) {
    return std::tie(x.t, x.kind, x.a, x.b) < std::tie(y.t, y.kind, y.a, y.b);
  });

  // A fresh replica fed in that order, updated after every measurement and
  // finished, as the in-order incremental path; without the guards that
  // would call this again. Beyond whole_graph_max_keyframes the recovery
  // guard's remedy is bounded and cannot call this, so there the in-order
  // run keeps it, as the live path does: without it, a long mission's
  // in-order path could lose a monocular scale for good, and its warm finish
  // end in the wrong basin (KITTI-00 driven 10 times, seed 1: agents 2 and
  // 4 at 50.6 and 60.2 m, where the live estimate was 5.0 and 5.6 m).
  SwarmGraph replica(graph_.config(), graph_.setups(), graph_.anchors());
  SolverConfig inner = config_;
  inner.finish_fallback_gated = 1.0;
  FusionSolver solver(replica, inner);
  solver.in_canonical_run_ = true;
  solver.progress_ = progress_;
  UpdateStats st;
  for (const Item& it : order) {
    if (it.kind == 0)
      replica.addKeyframe(log.keyframes[it.index]);
    else if (it.kind == 1)
      replica.addInterRange(log.inter[it.index]);
    else
      replica.addAnchorRange(log.anchor[it.index]);
    st.iterations += solver.update().iterations;
    if (progress_) progress_();
  }
  if (whole_graph_finish) st.iterations += solver.finish(FinishMode::kWarm).iterations;

  // Its estimate, gates and per-agent state become this solver's.
  graph_.copyEstimatesFrom(replica);
  startFromMeasurements();
  std::map<FactorKey, bool> gates;
  for (const Factor& f : replica.factors())
    if (f.is_range) gates[f.key] = f.gated;
  std::int64_t change = 0;
  for (Factor& f : graph_.factors()) {
    if (!f.is_range) continue;
    const auto g = gates.find(f.key);
    const bool gated = g != gates.end() && g->second;
    if (gated != f.gated) change += gated ? 1 : -1;
    f.gated = gated;
  }
  graph_.countGated(change);
  st.solved = true;
  st.full = whole_graph_finish;
  st.gated = graph_.counters().gated;
  st.window_keyframes = graph_.numActiveTotal();
  st.window_factors = graph_.factors().size();
  seen_factors_ = graph_.factors().size();
  keyframes_at_last_solve_ = keyframes_at_last_full_ = graph_.numActiveTotal();
  st.fusion_ms = msSince(t0);
  return st;
}

bool FusionSolver::tooManyGated(double fraction, std::size_t recent) const {
  if (recent == 0) {
    const std::uint64_t ranges = graph_.counters().inter_ranges + graph_.counters().anchor_ranges;
    return ranges > 0 &&
           static_cast<double>(graph_.counters().gated) > fraction * static_cast<double>(ranges);
  }
  // The latest `recent` ranges, newest first (factors are stored in arrival order).
  const auto& factors = graph_.factors();
  std::size_t ranges = 0, gated = 0;
  for (std::size_t i = factors.size(); i-- > 0 && ranges < recent;) {
    if (!factors[i].is_range) continue;
    ++ranges;
    gated += factors[i].gated ? 1 : 0;
  }
  return ranges > 0 && static_cast<double>(gated) > fraction * static_cast<double>(ranges);
}

UpdateStats FusionSolver::finish(FinishMode mode) {
  if (mode == FinishMode::kCanonical) return solveCanonical();
  UpdateStats st;
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<FactorIndex> fresh;
  for (FactorIndex i = seen_factors_; i < graph_.factors().size(); ++i) fresh.push_back(i);
  const std::vector<AgentId> became = countRanges(fresh);
  if (!became.empty()) {
    solveOver(graph_.activeNodes(), wholeGraph(config_.max_iterations, true));
    for (AgentId a : became) initialised_[a] = true;
  }
  // Re-decide every gate from the robust solution, as the batch does, so
  // that the end result does not depend on the path taken.
  startFromMeasurements();
  const auto nodes = graph_.activeNodes();
  const SolveResult r = solveOver(nodes, wholeGraph(config_.batch_max_iterations, false));
  noteRanged(fresh);
  st.solved = st.full = true;
  st.iterations = r.iterations;
  st.gated = r.gated;
  st.window_keyframes = nodes.size();
  seen_factors_ = graph_.factors().size();
  keyframes_at_last_solve_ = keyframes_at_last_full_ = graph_.numActiveTotal();
  if (tooManyGated(config_.finish_fallback_gated, 0)) resolveCanonical(st);
  st.fusion_ms = msSince(t0);
  return st;
}

UpdateStats FusionSolver::solveBatch(const BatchOptions& opt) {
  UpdateStats st;
  const auto t0 = std::chrono::steady_clock::now();
  // The reference re-decides every gate, so it depends on the measurements only.
  startFromMeasurements();
  if (opt.from_dead_reckoning) {
    graph_.resetToDeadReckoning();
    // From scratch the monocular scales are unknown: plain least squares first
    // (as at each agent's initialisation), then robust loss and gating.
    plain_ = true;
    solveOver(graph_.activeNodes(), wholeGraph(opt.max_iterations, true));
    plain_ = false;
  }
  const auto nodes = graph_.activeNodes();
  const SolveResult r = solveOver(nodes, wholeGraph(opt.max_iterations, false));
  st.solved = true;
  st.full = true;
  st.iterations = r.iterations;
  st.gated = r.gated;
  st.window_keyframes = nodes.size();
  st.window_factors = graph_.factors().size();
  seen_factors_ = graph_.factors().size();
  keyframes_at_last_solve_ = keyframes_at_last_full_ = graph_.numActiveTotal();
  st.fusion_ms = msSince(t0);
  return st;
}

bool FusionSolver::wholeGraphAffordable() const {
  return config_.whole_graph_max_keyframes <= 0 ||
         graph_.numActiveTotal() <= static_cast<std::size_t>(config_.whole_graph_max_keyframes);
}

std::vector<NodeId> FusionSolver::initialisationNodes(const std::vector<AgentId>& became) const {
  std::set<NodeId> nodes;
  for (NodeId n : recentNodes(static_cast<std::size_t>(std::max(config_.recover_keyframes, 0))))
    nodes.insert(n);
  const auto share = std::max<std::size_t>(
      static_cast<std::size_t>(config_.whole_graph_max_keyframes / 2) / std::max<std::size_t>(became.size(), 1),
      static_cast<std::size_t>(std::max(config_.window, 1)));
  for (AgentId a : became) {
    const std::size_t n = graph_.numActive(a);
    for (std::size_t k = n > share ? n - share : 0; k < n; ++k)
      nodes.insert(makeNodeId(a, static_cast<KeyframeId>(k)));
  }
  return {nodes.begin(), nodes.end()};
}

std::vector<NodeId> FusionSolver::recentNodes(std::size_t total) const {
  std::vector<NodeId> nodes;
  const std::size_t agents = std::max<std::size_t>(graph_.agentIds().size(), 1);
  const auto w = std::max(total / agents, static_cast<std::size_t>(std::max(config_.window, 1)));
  for (AgentId b : graph_.agentIds()) {
    const std::size_t n = graph_.numActive(b);
    for (std::size_t k = n > w ? n - w : 0; k < n; ++k)
      nodes.push_back(makeNodeId(b, static_cast<KeyframeId>(k)));
  }
  return nodes;
}

std::optional<Mat7> FusionSolver::latestCovariance(AgentId agent) {
  if (!graph_.hasAgent(agent)) return std::nullopt;
  const auto last = graph_.latest(agent);
  if (!last) return std::nullopt;
  // Free: the recent keyframes of every agent, since ranges tie this agent to
  // its peers and their uncertainty is part of its own; what is older is held
  // constant (bounded work: about covariance_keyframes nodes in all).
  const std::vector<NodeId> free_nodes =
      recentNodes(static_cast<std::size_t>(std::max(config_.covariance_keyframes, 1)));
  ceres::Problem problem(problemOptions());
  // The covariance of the Gaussian model: no robust loss; biases held.
  buildProblem(problem, free_nodes, touching(free_nodes, false), false, false, true);
  const auto C = tangentCovariances(problem, {graph_.node(makeNodeId(agent, *last))->S_G_C.data()});
  if (!C) return std::nullopt;
  return C->front();
}

std::optional<std::vector<Mat7>> FusionSolver::marginalCovariances(
    const std::vector<NodeId>& nodes) {
  std::vector<const double*> blocks;
  blocks.reserve(nodes.size());
  for (NodeId n : nodes) {
    const KeyframeNode* node = graph_.node(n);
    if (!node || !node->active) return std::nullopt;
    blocks.push_back(node->S_G_C.data());
  }
  ceres::Problem problem(problemOptions());
  buildProblem(problem, graph_.activeNodes(), graph_.canonicalOrder(), true, false, true);
  return tangentCovariances(problem, blocks);
}

}  // namespace covor::fusion
