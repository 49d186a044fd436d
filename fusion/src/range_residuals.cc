#include "covor/fusion/range_residuals.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <tuple>

namespace covor::fusion {

std::vector<RangeResidual> rangeResiduals(const SwarmGraph& g) {
  // The measured range and the factor's sigma by factor key (factors.h: the
  // residual is (predicted + bias - Z) / sigma, so those two give the rest).
  std::map<FactorKey, std::pair<double, double>> meas;
  const MeasurementLog log = g.measurements();
  for (const auto& m : log.inter) {
    const FactorKey k{FactorKind::kInterRange, std::min(m.agent_a, m.agent_b), std::max(m.agent_a, m.agent_b),
                      timeKey(m.t)};
    meas[k] = {m.Z_a_b, m.sigma};
  }
  std::map<AnchorId, double> anchor_var;  // isotropic bound of the position variance, as tryAddAnchor
  for (const auto& anc : g.anchors()) anchor_var[anc.id] = anc.cov_p.trace() / 3.0;
  for (const auto& m : log.anchor) {
    const auto v = anchor_var.find(m.anchor);
    const FactorKey k{FactorKind::kAnchorRange, m.agent, m.anchor, timeKey(m.t)};
    meas[k] = {m.Z_a_anc, std::sqrt(m.sigma * m.sigma + (v == anchor_var.end() ? 0.0 : v->second))};
  }
  std::vector<RangeResidual> out;
  const auto& factors = g.factors();
  for (const FactorIndex i : g.canonicalOrder()) {
    const Factor& f = factors[i];
    if (!f.is_range) continue;
    const auto it = meas.find(f.key);
    double r = 0.0;
    if (it == meas.end() || f.blocks.empty() || !f.cost->Evaluate(f.blocks.data(), &r, nullptr) || !std::isfinite(r))
      continue;
    RangeResidual e;
    e.kind = f.key.kind;
    e.a = f.key.a;
    e.b = f.key.b;
    e.t = static_cast<double>(f.key.t_us) * 1e-6;
    e.Z = it->second.first;
    e.sigma = it->second.second;
    e.bias = *f.blocks.back();
    e.predicted = r * e.sigma - e.bias + e.Z;
    e.gated = f.gated;
    out.push_back(e);
  }
  return out;
}

std::vector<LinkResiduals> linkResiduals(const std::vector<RangeResidual>& residuals) {
  using Key = std::tuple<FactorKind, std::uint32_t, std::uint32_t>;
  std::vector<Key> order;
  std::map<Key, std::vector<const RangeResidual*>> by_link;
  for (const auto& r : residuals) {
    const Key k{r.kind, r.a, r.b};
    auto& v = by_link[k];
    if (v.empty()) order.push_back(k);
    v.push_back(&r);
  }
  std::vector<LinkResiduals> out;
  for (const Key& k : order) {
    LinkResiduals l;
    std::tie(l.kind, l.a, l.b) = k;
    std::vector<double> innov;
    double sum_n2 = 0.0;
    for (const RangeResidual* r : by_link[k]) {
      ++l.ranges;
      l.bias = r->bias;
      if (r->gated) {
        ++l.gated;
        continue;
      }
      innov.push_back(r->innovation());
      sum_n2 += r->normalised() * r->normalised();
    }
    l.used = innov.size();
    if (!innov.empty()) {
      const double n = static_cast<double>(innov.size());
      double sum = 0.0;
      for (const double x : innov) sum += x;
      l.mean = sum / n;
      double ss = 0.0;
      for (const double x : innov) ss += (x - l.mean) * (x - l.mean);
      l.std_dev = innov.size() > 1 ? std::sqrt(ss / (n - 1.0)) : 0.0;
      std::sort(innov.begin(), innov.end());
      const std::size_t h = innov.size() / 2;
      l.median = innov.size() % 2 ? innov[h] : 0.5 * (innov[h - 1] + innov[h]);
      l.rms_normalised = std::sqrt(sum_n2 / n);
    }
    out.push_back(l);
  }
  return out;
}

}  // namespace covor::fusion
