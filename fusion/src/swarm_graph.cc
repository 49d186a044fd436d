#include "covor/fusion/swarm_graph.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <set>
#include <vector>

#include "covor/fusion/factors.h"
#include "covor/fusion/sim3_manifold.h"

namespace covor::fusion {

const char* toString(Reject r) {
  switch (r) {
    case Reject::kNonFinite: return "non-finite value";
    case Reject::kBadRange: return "range not in (0, max_range]";
    case Reject::kBadSigma: return "sigma out of bounds";
    case Reject::kUnknownAgent: return "unknown agent id";
    case Reject::kUnknownAnchor: return "unknown anchor id";
    case Reject::kSelfRange: return "range of an agent with itself";
    case Reject::kConflict: return "conflicts with an earlier measurement of the same key";
    case Reject::kOutOfOrder: return "keyframe time not increasing with its id";
    case Reject::kBadCovariance: return "information matrix not symmetric positive definite";
    case Reject::kBadRotation: return "quaternion not of unit norm";
    case Reject::kBeforeFirstKeyframe: return "measured before the agent's first keyframe";
    case Reject::kBufferFull: return "pending buffer full";
    case Reject::kOutOfBounds: return "value beyond its plausible bound";
    case Reject::kCount: break;
  }
  return "unknown";
}

namespace {
bool finite(const Sim3d& S) {
  return S.quat().coeffs().allFinite() && S.translation().allFinite() &&
         std::isfinite(S.logScale());
}
Sim3d paramsToSim3(const std::array<double, 8>& p) { return Sim3d::fromParams(p.data()); }
bool sameSim3(const Sim3d& a, const Sim3d& b) {
  // q and -q are the same rotation.
  const auto& qa = a.quat().coeffs();
  const auto& qb = b.quat().coeffs();
  return std::min((qa - qb).cwiseAbs().maxCoeff(), (qa + qb).cwiseAbs().maxCoeff()) < 1e-9 &&
         (a.translation() - b.translation()).cwiseAbs().maxCoeff() < 1e-9 &&
         std::abs(a.logScale() - b.logScale()) < 1e-9;
}
Sim3d normalised(const Sim3d& S) { return Sim3d(S.quat().normalized(), S.translation(), S.logScale()); }

// Removes and returns, in key order, the waiting ranges older than t_last.
template <class Key>
std::vector<Key> takeOlder(std::set<std::pair<double, Key>>& waiting, double t_last) {
  std::vector<Key> keys;
  while (!waiting.empty() && waiting.begin()->first < t_last) {
    keys.push_back(waiting.begin()->second);
    waiting.erase(waiting.begin());
  }
  std::sort(keys.begin(), keys.end());
  return keys;
}
}  // namespace

SwarmGraph::SwarmGraph(GraphConfig config, const std::vector<AgentSetup>& agents,
                       const std::vector<Anchor>& anchors)
    : config_(config), manifold_(makeSim3Manifold()) {
  for (const auto& a : agents) {
    assert(agents_.count(a.id) == 0 && "duplicate agent id in set-up");
    agents_[a.id].setup = a;
  }
  for (const auto& a : anchors) anchors_[a.id] = a;
}

AddResult SwarmGraph::reject(Reject r) {
  ++counters_.rejected[static_cast<std::size_t>(r)];
  return {AddResult::Status::kRejected, r};
}

namespace {
constexpr AddResult refused(Reject r) { return {AddResult::Status::kRejected, r}; }
constexpr AddResult kDuplicateResult{AddResult::Status::kDuplicate, Reject::kCount};
constexpr AddResult kTaken{AddResult::Status::kAccepted, Reject::kCount};
}  // namespace

AddResult SwarmGraph::counted(const AddResult& r) {
  if (r.status == AddResult::Status::kRejected) return reject(r.reason);
  if (r.status == AddResult::Status::kDuplicate) ++counters_.duplicates;
  return r;
}

std::vector<AgentId> SwarmGraph::agentIds() const {
  std::vector<AgentId> ids;
  for (const auto& [id, _] : agents_) ids.push_back(id);
  return ids;
}

std::vector<AgentSetup> SwarmGraph::setups() const {
  std::vector<AgentSetup> out;
  for (const auto& [_, a] : agents_) out.push_back(a.setup);
  return out;
}

std::vector<Anchor> SwarmGraph::anchors() const {
  std::vector<Anchor> out;
  for (const auto& [_, a] : anchors_) out.push_back(a);
  return out;
}

MeasurementLog SwarmGraph::measurements() const {
  MeasurementLog log;
  for (const auto& [_, a] : agents_)
    for (const auto& [k, n] : a.kfs) log.keyframes.push_back(n.meas);
  for (const auto& [_, m] : seen_inter_) log.inter.push_back(m);
  for (const auto& [_, m] : seen_anchor_) log.anchor.push_back(m);
  return log;
}

void SwarmGraph::copyEstimatesFrom(const SwarmGraph& other) {
  for (auto& [a, ag] : agents_) {
    auto oa = other.agents_.find(a);
    if (oa == other.agents_.end()) continue;
    for (auto& [k, n] : ag.kfs) {
      auto on = oa->second.kfs.find(k);
      if (on != oa->second.kfs.end() && n.active && on->second.active) n.S_G_C = on->second.S_G_C;
    }
  }
  for (auto& [key, b] : bias_) {
    auto ob = other.bias_.find(key);
    if (ob != other.bias_.end()) b = ob->second;
  }
}

std::size_t SwarmGraph::numActiveTotal() const {
  std::size_t n = 0;
  for (const auto& [_, a] : agents_) n += a.n_active;
  return n;
}

AddResult SwarmGraph::check(const KeyframeMeasurement& m) const {
  auto it = agents_.find(m.agent);
  if (it == agents_.end()) return refused(Reject::kUnknownAgent);
  if (!std::isfinite(m.t) || !finite(m.S_L_Ck) || !m.info_odom.allFinite())
    return refused(Reject::kNonFinite);
  if (std::abs(m.S_L_Ck.quat().norm() - 1.0) > 1e-3) return refused(Reject::kBadRotation);
  if (std::abs(m.t) > config_.max_abs_time ||
      m.S_L_Ck.translation().cwiseAbs().maxCoeff() > config_.max_abs_position ||
      std::abs(m.S_L_Ck.logScale()) > config_.max_abs_log_scale ||
      m.info_odom.cwiseAbs().maxCoeff() > config_.max_information)
    return refused(Reject::kOutOfBounds);
  Mat7 U;
  if (m.id > 0 && !sqrtInformation(m.info_odom, &U)) return refused(Reject::kBadCovariance);
  const AgentState& ag = it->second;
  if (m.id > ag.n_active + config_.max_id_gap) return refused(Reject::kOutOfOrder);
  auto existing = ag.kfs.find(m.id);
  if (existing != ag.kfs.end()) {
    // Stored normalised; a resend compares in the same form.
    const auto& e = existing->second.meas;
    if (std::abs(e.t - m.t) < 1e-9 && sameSim3(e.S_L_Ck, normalised(m.S_L_Ck)) &&
        (e.info_odom - m.info_odom).cwiseAbs().maxCoeff() <=
            1e-9 * (1.0 + e.info_odom.cwiseAbs().maxCoeff()))
      return kDuplicateResult;
    return refused(Reject::kConflict);
  }
  // Times must increase with ids, against both neighbours present.
  auto next = ag.kfs.upper_bound(m.id);
  if (next != ag.kfs.end() && !(m.t < next->second.meas.t)) return refused(Reject::kOutOfOrder);
  if (next != ag.kfs.begin()) {
    auto prev = std::prev(next);
    if (!(prev->second.meas.t < m.t)) return refused(Reject::kOutOfOrder);
  }
  return kTaken;
}

AddResult SwarmGraph::addKeyframe(const KeyframeMeasurement& m) {
  const AddResult r = check(m);
  if (r.status != AddResult::Status::kAccepted) return counted(r);
  AgentState& ag = agents_.at(m.agent);
  const Sim3d S_L_Ck = normalised(m.S_L_Ck);
  KeyframeNode node;
  node.meas = m;
  node.meas.S_L_Ck = S_L_Ck;
  ag.kfs.emplace(m.id, std::move(node));
  ++counters_.keyframes;
  const std::size_t before = ag.n_active;
  activateFrom(m.agent);
  if (ag.n_active != before) retryPending(m.agent);
  return {ag.n_active > m.id ? AddResult::Status::kAccepted : AddResult::Status::kPending,
          Reject::kCount};
}

FactorIndex SwarmGraph::pushFactor(Factor f) {
  const FactorIndex idx = factors_.size();
  for (int i = 0; i < f.num_nodes; ++i) {
    KeyframeNode* n = mutableNode(f.keyframe_nodes[i]);
    assert(n != nullptr);
    if (n->factors.empty() || n->factors.back() != idx) n->factors.push_back(idx);
  }
  factors_.push_back(std::move(f));
  return idx;
}

void SwarmGraph::activateFrom(AgentId a) {
  AgentState& ag = agents_.at(a);
  while (true) {
    const auto k = static_cast<KeyframeId>(ag.n_active);
    auto it = ag.kfs.find(k);
    if (it == ag.kfs.end()) break;
    KeyframeNode& n = it->second;
    Factor f;
    if (k == 0) {
      const Sim3d S0 = ag.setup.S_G_L * n.meas.S_L_Ck;
      S0.toParams(n.S_G_C.data());
      Mat7 U;
      const bool ok = sqrtInformation(ag.setup.info_prior, &U);
      assert(ok && "agent prior information must be positive definite");
      (void)ok;
      f.key = {FactorKind::kPrior, a, 0, 0};
      f.cost = makePriorFactor(S0, U);
      f.blocks = {n.S_G_C.data()};
      f.keyframe_nodes[0] = makeNodeId(a, 0);
      f.num_nodes = 1;
    } else {
      KeyframeNode& p = ag.kfs.at(k - 1);
      const Sim3d Z = p.meas.S_L_Ck.inverse() * n.meas.S_L_Ck;
      (paramsToSim3(p.S_G_C) * Z).toParams(n.S_G_C.data());
      Mat7 U;
      sqrtInformation(n.meas.info_odom, &U);  // validated on insertion
      f.key = {FactorKind::kOdometry, a, 0, k};
      f.cost = makeOdometryFactor(Z, U);
      f.blocks = {p.S_G_C.data(), n.S_G_C.data()};
      f.keyframe_nodes[0] = makeNodeId(a, k - 1);
      f.keyframe_nodes[1] = makeNodeId(a, k);
      f.num_nodes = 2;
    }
    n.active = true;
    ++ag.n_active;
    pushFactor(std::move(f));
  }
}

void SwarmGraph::resetToDeadReckoning() {
  for (auto& [a, ag] : agents_) {
    const KeyframeNode* prev = nullptr;
    for (auto& [k, n] : ag.kfs) {
      if (!n.active) break;
      if (k == 0) {
        (ag.setup.S_G_L * n.meas.S_L_Ck).toParams(n.S_G_C.data());
      } else {
        assert(prev != nullptr && "active keyframes are a prefix from id 0");
        const Sim3d Z = prev->meas.S_L_Ck.inverse() * n.meas.S_L_Ck;
        (paramsToSim3(prev->S_G_C) * Z).toParams(n.S_G_C.data());
      }
      prev = &n;
    }
  }
  for (auto& [key, b] : bias_) b = config_.estimate_bias ? config_.bias_prior_mean : 0.0;
}

SwarmGraph::BracketStatus SwarmGraph::bracket(AgentId a, double t, Bracket* out) {
  AgentState& ag = agents_.at(a);
  if (ag.n_active == 0) return BracketStatus::kPending;
  KeyframeNode& first = ag.kfs.at(0);
  if (t < first.meas.t) return BracketStatus::kBefore;
  const auto last_id = static_cast<KeyframeId>(ag.n_active - 1);
  KeyframeNode& last = ag.kfs.at(last_id);
  // A range at exactly the latest keyframe's time also waits, so that the
  // bracket is always [k, k+1) whatever the arrival order (determinism).
  if (t >= last.meas.t || ag.n_active < 2) return BracketStatus::kPending;
  // Binary search over the active prefix (ids 0..last_id, times increasing).
  KeyframeId lo = 0, hi = last_id;  // invariant: t(lo) <= t < t(hi)
  while (hi - lo > 1) {
    const KeyframeId mid = lo + (hi - lo) / 2;
    if (ag.kfs.at(mid).meas.t <= t) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  KeyframeNode& n0 = ag.kfs.at(lo);
  KeyframeNode& n1 = ag.kfs.at(hi);
  out->n0 = &n0;
  out->n1 = &n1;
  out->alpha = std::clamp((t - n0.meas.t) / (n1.meas.t - n0.meas.t), 0.0, 1.0);
  return BracketStatus::kOk;
}

bool SwarmGraph::beforeFirstKeyframe(AgentId a, double t) const {
  const AgentState& ag = agents_.at(a);
  return ag.n_active > 0 && t < ag.kfs.at(0).meas.t;  // as bracket() says kBefore
}

bool SwarmGraph::waitsOn(AgentId a, double t) const {
  const AgentState& ag = agents_.at(a);
  return ag.n_active == 0 || t >= ag.kfs.at(static_cast<KeyframeId>(ag.n_active - 1)).meas.t;
}

bool SwarmGraph::pendingConsistent() const {
  std::size_t indexed_inter = 0, indexed_anchor = 0;
  for (const auto& [key, m] : pending_inter_) {
    if (seen_inter_.count(key) == 0) return false;
    bool waits = false;
    for (AgentId a : {m.agent_a, m.agent_b}) {
      const bool w = waitsOn(a, m.t);
      if (agents_.at(a).waiting_inter.count({m.t, key}) != (w ? 1u : 0u)) return false;
      indexed_inter += w;
      waits = waits || w;
    }
    if (!waits) return false;
  }
  for (const auto& [key, m] : pending_anchor_) {
    if (seen_anchor_.count(key) == 0 || !waitsOn(m.agent, m.t) ||
        agents_.at(m.agent).waiting_anchor.count({m.t, key}) != 1)
      return false;
    ++indexed_anchor;
  }
  // Each expected entry is present; equal totals mean there are no others.
  std::size_t total_inter = 0, total_anchor = 0;
  for (const auto& [_, ag] : agents_) {
    total_inter += ag.waiting_inter.size();
    total_anchor += ag.waiting_anchor.size();
  }
  return total_inter == indexed_inter && total_anchor == indexed_anchor;
}

double* SwarmGraph::biasBlock(std::uint32_t a, std::uint32_t b, bool anchor) {
  auto key = std::make_tuple(a, b, anchor);
  auto it = bias_.find(key);
  if (it != bias_.end()) return &it->second;
  double& v = bias_[key];
  v = config_.estimate_bias ? config_.bias_prior_mean : 0.0;
  if (config_.estimate_bias) {
    Factor f;
    f.key = {FactorKind::kBiasPrior, a, anchor ? b + 0x80000000u : b, 0};
    f.cost = makeBiasPriorFactor(config_.bias_prior_mean, config_.bias_prior_sigma);
    f.blocks = {&v};
    pushFactor(std::move(f));
  }
  return &v;
}

std::optional<double> SwarmGraph::bias(std::uint32_t a, std::uint32_t b, bool anchor) const {
  auto it = bias_.find(std::make_tuple(a, b, anchor));
  if (it == bias_.end()) return std::nullopt;
  return it->second;
}

bool SwarmGraph::tryAddInter(const InterRangeMeasurement& m) {
  Bracket ba{}, bb{};
  const auto sa = bracket(m.agent_a, m.t, &ba);
  const auto sb = bracket(m.agent_b, m.t, &bb);
  if (sa != BracketStatus::kOk || sb != BracketStatus::kOk) return false;
  const AgentId lo = std::min(m.agent_a, m.agent_b), hi = std::max(m.agent_a, m.agent_b);
  Factor f;
  f.key = {FactorKind::kInterRange, lo, hi, timeKey(m.t)};
  f.is_range = true;
  f.cost = makeInterRangeFactor(m.Z_a_b, m.sigma, ba.alpha, bb.alpha,
                                agents_.at(m.agent_a).setup.l_C_ant,
                                agents_.at(m.agent_b).setup.l_C_ant);
  f.blocks = {ba.n0->S_G_C.data(), ba.n1->S_G_C.data(), bb.n0->S_G_C.data(),
              bb.n1->S_G_C.data(), biasBlock(lo, hi, false)};
  f.keyframe_nodes[0] = makeNodeId(m.agent_a, ba.n0->meas.id);
  f.keyframe_nodes[1] = makeNodeId(m.agent_a, ba.n1->meas.id);
  f.keyframe_nodes[2] = makeNodeId(m.agent_b, bb.n0->meas.id);
  f.keyframe_nodes[3] = makeNodeId(m.agent_b, bb.n1->meas.id);
  f.num_nodes = 4;
  pushFactor(std::move(f));
  return true;
}

bool SwarmGraph::tryAddAnchor(const AnchorRangeMeasurement& m) {
  Bracket br{};
  if (bracket(m.agent, m.t, &br) != BracketStatus::kOk) return false;
  const Anchor& anc = anchors_.at(m.anchor);
  // Isotropic bound of the anchor's position uncertainty (independent of the
  // current estimate, which keeps the factor insertion-order independent).
  const double sigma_eff = std::sqrt(m.sigma * m.sigma + anc.cov_p.trace() / 3.0);
  Factor f;
  f.key = {FactorKind::kAnchorRange, m.agent, m.anchor, timeKey(m.t)};
  f.is_range = true;
  f.cost = makeAnchorRangeFactor(m.Z_a_anc, sigma_eff, br.alpha,
                                 agents_.at(m.agent).setup.l_C_ant, anc.p_G_anc);
  f.blocks = {br.n0->S_G_C.data(), br.n1->S_G_C.data(), biasBlock(m.agent, m.anchor, true)};
  f.keyframe_nodes[0] = makeNodeId(m.agent, br.n0->meas.id);
  f.keyframe_nodes[1] = makeNodeId(m.agent, br.n1->meas.id);
  f.num_nodes = 2;
  pushFactor(std::move(f));
  return true;
}

namespace {
// Two-way ranging: (a, b) and (b, a) at the same time are one measurement.
InterRangeMeasurement ordered(const InterRangeMeasurement& m) {
  InterRangeMeasurement c = m;
  if (c.agent_a > c.agent_b) std::swap(c.agent_a, c.agent_b);
  return c;
}
}  // namespace

AddResult SwarmGraph::check(const InterRangeMeasurement& m) const {
  if (!std::isfinite(m.t) || !std::isfinite(m.Z_a_b) || !std::isfinite(m.sigma))
    return refused(Reject::kNonFinite);
  if (std::abs(m.t) > config_.max_abs_time) return refused(Reject::kOutOfBounds);
  if (!hasAgent(m.agent_a) || !hasAgent(m.agent_b)) return refused(Reject::kUnknownAgent);
  if (m.agent_a == m.agent_b) return refused(Reject::kSelfRange);
  if (!(m.Z_a_b > 0.0) || m.Z_a_b > config_.max_range) return refused(Reject::kBadRange);
  if (m.sigma < config_.min_sigma || m.sigma > config_.max_sigma) return refused(Reject::kBadSigma);
  const InterRangeMeasurement c = ordered(m);
  auto seen = seen_inter_.find(std::make_tuple(c.agent_a, c.agent_b, timeKey(c.t)));
  if (seen != seen_inter_.end())
    return std::abs(seen->second.Z_a_b - c.Z_a_b) < 1e-6 ? kDuplicateResult : refused(Reject::kConflict);
  if (beforeFirstKeyframe(c.agent_a, c.t) || beforeFirstKeyframe(c.agent_b, c.t))
    return refused(Reject::kBeforeFirstKeyframe);
  return kTaken;
}

AddResult SwarmGraph::addInterRange(const InterRangeMeasurement& m) {
  const AddResult r = check(m);
  if (r.status != AddResult::Status::kAccepted) return counted(r);
  const InterRangeMeasurement c = ordered(m);
  const auto key = std::make_tuple(c.agent_a, c.agent_b, timeKey(c.t));
  if (tryAddInter(c)) {
    seen_inter_[key] = c;
    ++counters_.inter_ranges;
    return {AddResult::Status::kAccepted, Reject::kCount};
  }
  if (numPending() >= config_.max_pending) return reject(Reject::kBufferFull);
  seen_inter_[key] = c;
  ++counters_.inter_ranges;
  pending_inter_[key] = c;
  for (AgentId a : {c.agent_a, c.agent_b})
    if (waitsOn(a, c.t)) agents_.at(a).waiting_inter.emplace(c.t, key);
  return {AddResult::Status::kPending, Reject::kCount};
}

AddResult SwarmGraph::check(const AnchorRangeMeasurement& m) const {
  if (!std::isfinite(m.t) || !std::isfinite(m.Z_a_anc) || !std::isfinite(m.sigma))
    return refused(Reject::kNonFinite);
  if (std::abs(m.t) > config_.max_abs_time) return refused(Reject::kOutOfBounds);
  if (!hasAgent(m.agent)) return refused(Reject::kUnknownAgent);
  if (anchors_.count(m.anchor) == 0) return refused(Reject::kUnknownAnchor);
  if (!(m.Z_a_anc > 0.0) || m.Z_a_anc > config_.max_range) return refused(Reject::kBadRange);
  if (m.sigma < config_.min_sigma || m.sigma > config_.max_sigma) return refused(Reject::kBadSigma);
  auto seen = seen_anchor_.find(std::make_tuple(m.agent, m.anchor, timeKey(m.t)));
  if (seen != seen_anchor_.end())
    return std::abs(seen->second.Z_a_anc - m.Z_a_anc) < 1e-6 ? kDuplicateResult : refused(Reject::kConflict);
  if (beforeFirstKeyframe(m.agent, m.t)) return refused(Reject::kBeforeFirstKeyframe);
  return kTaken;
}

AddResult SwarmGraph::addAnchorRange(const AnchorRangeMeasurement& m) {
  const AddResult r = check(m);
  if (r.status != AddResult::Status::kAccepted) return counted(r);
  const auto key = std::make_tuple(m.agent, m.anchor, timeKey(m.t));
  if (tryAddAnchor(m)) {
    seen_anchor_[key] = m;
    ++counters_.anchor_ranges;
    return {AddResult::Status::kAccepted, Reject::kCount};
  }
  if (numPending() >= config_.max_pending) return reject(Reject::kBufferFull);
  seen_anchor_[key] = m;
  ++counters_.anchor_ranges;
  pending_anchor_[key] = m;
  agents_.at(m.agent).waiting_anchor.emplace(m.t, key);
  return {AddResult::Status::kPending, Reject::kCount};
}

void SwarmGraph::retryPending(AgentId a) {
  // Agent a has a new latest active keyframe at t_last: the ranges that
  // waited on it and are older than t_last now have their bracket on a (or
  // lie before a's first keyframe). Only those are re-examined, in key order
  // (inter-agent, then anchor), as a scan of the whole buffer would.
  AgentState& ag = agents_.at(a);
  assert(ag.n_active > 0);
  const double t_last = ag.kfs.at(static_cast<KeyframeId>(ag.n_active - 1)).meas.t;
  // A range that waited for an agent's first keyframe and turns out to be
  // older than it is rejected now, as it would have been had the keyframe
  // come first: the graph's state does not depend on the arrival order, and
  // the range does not wait for ever.
  Bracket tmp{};
  auto before = [&](AgentId b, double t) { return bracket(b, t, &tmp) == BracketStatus::kBefore; };
  for (const InterKey& key : takeOlder(ag.waiting_inter, t_last)) {
    auto it = pending_inter_.find(key);
    assert(it != pending_inter_.end() && "a waiting range is pending");
    const InterRangeMeasurement m = it->second;
    const AgentId other = m.agent_a == a ? m.agent_b : m.agent_a;
    if (tryAddInter(m)) {
      pending_inter_.erase(it);
    } else if (before(m.agent_a, m.t) || before(m.agent_b, m.t)) {
      agents_.at(other).waiting_inter.erase({m.t, key});
      seen_inter_.erase(key);
      --counters_.inter_ranges;
      reject(Reject::kBeforeFirstKeyframe);
      pending_inter_.erase(it);
    }
    // Otherwise it still waits on the other agent, in whose set it is.
  }
  for (const AnchorKey& key : takeOlder(ag.waiting_anchor, t_last)) {
    auto it = pending_anchor_.find(key);
    assert(it != pending_anchor_.end() && "a waiting range is pending");
    const AnchorRangeMeasurement m = it->second;
    if (!tryAddAnchor(m)) {
      assert(before(m.agent, m.t));
      seen_anchor_.erase(key);
      --counters_.anchor_ranges;
      reject(Reject::kBeforeFirstKeyframe);
    }
    pending_anchor_.erase(it);
  }
}

std::optional<Sim3d> SwarmGraph::estimate(AgentId a, KeyframeId k) const {
  const KeyframeNode* n = node(makeNodeId(a, k));
  if (n == nullptr || !n->active) return std::nullopt;
  return paramsToSim3(n->S_G_C);
}

const KeyframeNode* SwarmGraph::node(NodeId id) const {
  auto it = agents_.find(nodeAgent(id));
  if (it == agents_.end()) return nullptr;
  auto k = it->second.kfs.find(nodeKeyframe(id));
  return k == it->second.kfs.end() ? nullptr : &k->second;
}

KeyframeNode* SwarmGraph::mutableNode(NodeId id) {
  return const_cast<KeyframeNode*>(static_cast<const SwarmGraph*>(this)->node(id));
}

std::vector<std::pair<double, Sim3d>> SwarmGraph::trajectory(AgentId a) const {
  std::vector<std::pair<double, Sim3d>> out;
  const AgentState& ag = agents_.at(a);
  for (const auto& [k, n] : ag.kfs) {
    if (!n.active) break;
    out.emplace_back(n.meas.t, paramsToSim3(n.S_G_C));
  }
  return out;
}

std::optional<KeyframeId> SwarmGraph::latest(AgentId a) const {
  const AgentState& ag = agents_.at(a);
  if (ag.n_active == 0) return std::nullopt;
  return static_cast<KeyframeId>(ag.n_active - 1);
}

std::vector<FactorIndex> SwarmGraph::canonicalOrder() const {
  std::vector<FactorIndex> idx(factors_.size());
  for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = i;
  std::sort(idx.begin(), idx.end(),
            [&](FactorIndex x, FactorIndex y) { return factors_[x].key < factors_[y].key; });
  return idx;
}

std::vector<NodeId> SwarmGraph::activeNodes() const {
  std::vector<NodeId> out;
  for (const auto& [a, ag] : agents_)
    for (KeyframeId k = 0; k < ag.n_active; ++k) out.push_back(makeNodeId(a, k));
  return out;
}

}  // namespace covor::fusion
