#include "covor/net/messages.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

namespace covor::net {

namespace {
// The rotation a message's float quaternion (x, y, z, w) stands for. A float
// quaternion is unit to ~1e-7, so it is renormalised; one that is not close to
// unit is no rotation (nullopt).
std::optional<Eigen::Quaterniond> decodeRotation(const float* w) {
  const Eigen::Quaterniond q(w[3], w[0], w[1], w[2]);
  const double n = q.norm();
  if (!std::isfinite(n) || std::abs(n - 1.0) >= 1e-4) return std::nullopt;
  return q.normalized();
}

// Whether the float quaternion w decodes to exactly the rotation q, as fromMsg
// gives it (in a Sim3d, which normalises once more).
bool decodesTo(const float* w, const Eigen::Quaterniond& q) {
  const auto back = decodeRotation(w);
  return back && fusion::Sim3d(*back, Eigen::Vector3d::Zero(), 0.0).quat().coeffs() == q.coeffs();
}

// The float quaternion for a rotation, such that a decoded rotation encodes
// to the message it came from. Rounding a renormalised quaternion to float
// does not always give the floats it was decoded from (for about 1 % of
// rotations a component is an ulp or more off), and a measurement sent again
// from its decoded form (a restarted agent's journal) would then be another
// value of the same key: a conflict at every peer. A decoded q is w / |w| for
// floats w with |w| within about 2e-7 of 1, so the largest component's float
// is within a few ulps of q's rounded one, and each candidate for it fixes
// |w| and so the other three floats. The candidates are tried nearest first;
// a rotation that no float quaternion decodes to (a fresh one) is rounded.
void encodeRotation(const Eigen::Quaterniond& q, float* out) {
  const double c[4] = {q.x(), q.y(), q.z(), q.w()};
  for (int i = 0; i < 4; ++i) out[i] = static_cast<float>(c[i]);
  if (!q.coeffs().allFinite()) return;
  int big = 0;
  for (int i = 1; i < 4; ++i)
    if (std::abs(c[i]) > std::abs(c[big])) big = i;
  if (!(std::abs(c[big]) >= 0.25)) return;  // no rotation: the graph rejects it
  constexpr float kInf = std::numeric_limits<float>::infinity();
  float lo = out[big], hi = out[big];
  for (int k = 0; k <= 8; ++k) {  // 0, -1, +1, ..., -4, +4 ulps
    float w_big = out[big];
    if (k % 2 == 1) w_big = lo = std::nextafter(lo, -kInf);
    if (k > 0 && k % 2 == 0) w_big = hi = std::nextafter(hi, kInf);
    const double norm = static_cast<double>(w_big) / c[big];
    float w[4];
    for (int i = 0; i < 4; ++i) w[i] = i == big ? w_big : static_cast<float>(c[i] * norm);
    if (decodesTo(w, q)) {
      std::copy(w, w + 4, out);
      return;
    }
  }
}
}  // namespace

covor_msg_KeyframeMsg toMsg(const fusion::KeyframeMeasurement& m) {
  covor_msg_KeyframeMsg w{};
  w.agent = static_cast<std::uint16_t>(m.agent);
  w.id = m.id;
  w.t_us = toMicros(m.t);
  encodeRotation(m.S_L_Ck.quat(), w.q);
  for (int i = 0; i < 3; ++i) w.p[i] = static_cast<float>(m.S_L_Ck.translation()(i));
  w.log_s = static_cast<float>(m.S_L_Ck.logScale());
  // Covariance = information^-1 as standard deviations and correlations.
  fusion::Mat7 cov = m.info_odom.inverse();
  int k = 0;
  for (int i = 0; i < 7; ++i) w.sd[i] = static_cast<float>(std::sqrt(std::max(cov(i, i), 0.0)));
  for (int i = 0; i < 7; ++i) {
    for (int j = i + 1; j < 7; ++j) {
      const double d = std::sqrt(cov(i, i) * cov(j, j));
      const double c = d > 0 ? std::clamp(cov(i, j) / d, -1.0, 1.0) : 0.0;
      w.corr[k++] = static_cast<std::int8_t>(std::lround(std::isfinite(c) ? 127.0 * c : 0.0));
    }
  }
  w.features = m.features;
  return w;
}

std::optional<fusion::KeyframeMeasurement> fromMsg(const covor_msg_KeyframeMsg& w) {
  fusion::KeyframeMeasurement m;
  m.agent = w.agent;
  m.id = w.id;
  m.t = fromMicros(w.t_us);
  m.features = w.features;
  // A rotation that is not close to unit stays visible to the graph's validation.
  const auto q = decodeRotation(w.q);
  m.S_L_Ck = fusion::Sim3d(q ? *q : Eigen::Quaterniond(NAN, NAN, NAN, NAN), Eigen::Vector3d(w.p[0], w.p[1], w.p[2]),
                           w.log_s);
  fusion::Mat7 cov = fusion::Mat7::Zero();
  for (int i = 0; i < 7; ++i) {
    if (!std::isfinite(w.sd[i]) || !(w.sd[i] > 0.0f)) return std::nullopt;
    cov(i, i) = static_cast<double>(w.sd[i]) * static_cast<double>(w.sd[i]);
  }
  int k = 0;
  for (int i = 0; i < 7; ++i)
    for (int j = i + 1; j < 7; ++j) {
      cov(i, j) = cov(j, i) = (w.corr[k++] / 127.0) * w.sd[i] * w.sd[j];
    }
  m.info_odom = cov.inverse();
  m.info_odom = fusion::symmetrised(m.info_odom);  // exactly symmetric
  return m;
}

namespace {
std::int8_t encodeDb(double db) {
  if (!std::isfinite(db)) return -128;
  return static_cast<std::int8_t>(std::clamp(std::lround(db), -127L, 127L));
}

// NLOS-aware weighting from the device's quality field: rx - first-path power
// above 6 dB (-128 = unknown) suggests a non-line-of-sight range.
double weightedSigma(float sigma, std::int8_t rx_fp_db) {
  return rx_fp_db > 6 ? 3.0 * sigma : static_cast<double>(sigma);
}
}  // namespace

covor_msg_InterRangeMsg toMsg(const fusion::InterRangeMeasurement& m, double rx_fp_db) {
  covor_msg_InterRangeMsg w{};
  w.agent_a = static_cast<std::uint16_t>(std::min(m.agent_a, m.agent_b));
  w.agent_b = static_cast<std::uint16_t>(std::max(m.agent_a, m.agent_b));
  w.t_us = toMicros(m.t);
  w.range = static_cast<float>(m.Z_a_b);
  w.sigma = static_cast<float>(m.sigma);
  w.rx_fp_db = encodeDb(rx_fp_db);
  return w;
}

fusion::InterRangeMeasurement fromMsg(const covor_msg_InterRangeMsg& w) {
  fusion::InterRangeMeasurement m;
  m.agent_a = w.agent_a;
  m.agent_b = w.agent_b;
  m.t = fromMicros(w.t_us);
  m.Z_a_b = w.range;
  m.sigma = weightedSigma(w.sigma, w.rx_fp_db);
  return m;
}

covor_msg_AnchorRangeMsg toMsg(const fusion::AnchorRangeMeasurement& m, double rx_fp_db) {
  covor_msg_AnchorRangeMsg w{};
  w.agent = static_cast<std::uint16_t>(m.agent);
  w.anchor = static_cast<std::uint16_t>(m.anchor);
  w.t_us = toMicros(m.t);
  w.range = static_cast<float>(m.Z_a_anc);
  w.sigma = static_cast<float>(m.sigma);
  w.rx_fp_db = encodeDb(rx_fp_db);
  return w;
}

fusion::AnchorRangeMeasurement fromMsg(const covor_msg_AnchorRangeMsg& w) {
  fusion::AnchorRangeMeasurement m;
  m.agent = w.agent;
  m.anchor = w.anchor;
  m.t = fromMicros(w.t_us);
  m.Z_a_anc = w.range;
  m.sigma = weightedSigma(w.sigma, w.rx_fp_db);
  return m;
}

fusion::KeyframeMeasurement quantise(const fusion::KeyframeMeasurement& m) {
  auto r = fromMsg(toMsg(m));
  return r ? *r : m;
}
fusion::InterRangeMeasurement quantise(const fusion::InterRangeMeasurement& m) { return fromMsg(toMsg(m)); }
fusion::AnchorRangeMeasurement quantise(const fusion::AnchorRangeMeasurement& m) { return fromMsg(toMsg(m)); }

std::optional<covor_msg_StatusEcho> statusEcho(const EchoScheduler::Echo& e, std::int64_t t3_us) {
  // Stamps from the network may be anything: no overflow in the difference.
  if (e.t2_us > t3_us || t3_us - e.t2_us > std::int64_t{std::numeric_limits<std::uint32_t>::max()}) return std::nullopt;
  covor_msg_StatusEcho a{};
  a.t_us = e.t1_us;
  a.hold_us = static_cast<std::uint32_t>(t3_us - e.t2_us);
  a.agent = e.peer;
  return a;
}

std::optional<ClockExchange> exchangeFor(const covor_msg_StatusMsg& m, std::uint16_t me, std::int64_t t4_us) {
  if (m.echoes._buffer == nullptr) return std::nullopt;
  const std::size_t n = std::min<std::size_t>(m.echoes._length, kMaxStatusEchoes);
  for (std::size_t i = 0; i < n; ++i) {
    const covor_msg_StatusEcho& a = m.echoes._buffer[i];
    if (a.agent != me) continue;
    // t2 = t3 - hold, on the peer's clock; t3 from the network may be anything.
    if (m.t_us < std::numeric_limits<std::int64_t>::min() + std::int64_t{a.hold_us}) return std::nullopt;
    return ClockExchange{a.t_us, m.t_us - std::int64_t{a.hold_us}, m.t_us, t4_us};
  }
  return std::nullopt;
}

covor_msg_HelloMsg helloMsg(std::uint16_t agent, const std::string& version, std::uint64_t setup) {
  covor_msg_HelloMsg m{};
  m.agent = agent;
  m.protocol = kSwarmProtocol;
  m.setup = setup;
  version.copy(m.version, sizeof m.version - 1);
  return m;
}

std::string helloVersion(const covor_msg_HelloMsg& m) {
  std::string v;
  for (std::size_t i = 0; i + 1 < sizeof m.version && m.version[i] != '\0'; ++i) {
    const auto c = static_cast<unsigned char>(m.version[i]);
    v += (c >= 0x20 && c < 0x7f) ? static_cast<char>(c) : '?';
  }
  return v;
}

}  // namespace covor::net
