// Fuzz target: the swarm link's bookkeeping of its peers. A script of peers'
// statuses (their stamps and echoes of ours honest or anything at all), other
// samples, silences and own statuses drives what SwarmLink::clockExchange and
// SwarmLink::heard do: net::exchangeFor, EchoScheduler, ClockOffsetEstimator
// and PeerLiveness. Checked: every event is a change of the state it names,
// the states agree with hearsUs, the clock estimates are possible, an
// estimate from honest exchanges contains the true offset, and the echoes
// scheduled are the latest statuses, each peer once and each at most
// kAnswersPerStatus times.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <vector>

#include "covor/net/clock_sync.h"
#include "covor/net/messages.h"
#include "covor/net/peer_liveness.h"
#include "fuzz_input.h"
#include "fuzz_targets.h"

namespace covor::fuzz {

namespace {
using Change = net::PeerLiveness::Change;
using State = net::PeerLiveness::State;

constexpr std::uint16_t kMe = 1;
constexpr std::array<std::uint16_t, 3> kPeers = {2, 3, 4};

// One peer as the script plays it: its clock's offset from ours, and whether
// every exchange its estimator took was honest (true stamps, real delays).
struct ScriptPeer {
  double offset_s = 0.0;
  bool honest = true;
};

void checkEvent(const net::PeerLiveness::Event& e, const State& before, const State& after) {
  FUZZ_CHECK(std::isfinite(e.silent_s));
  switch (e.change) {
    case Change::kFirstHeard: FUZZ_CHECK(!before.last_heard_s && after.last_heard_s); break;
    case Change::kBack: FUZZ_CHECK(before.lost && !after.lost); break;
    case Change::kLost:
    case Change::kLeft:
      FUZZ_CHECK(!before.lost && after.lost && !after.deaf && before.last_heard_s);
      FUZZ_CHECK((e.change == Change::kLeft) == after.finished);
      break;
    case Change::kNeverHeard: FUZZ_CHECK(!before.lost && after.lost && !after.last_heard_s); break;
    case Change::kDeaf:
      FUZZ_CHECK(!before.deaf && !before.lost && after.deaf && after.last_status_s);
      FUZZ_CHECK(after.deaf_spells == before.deaf_spells + 1);
      break;
    case Change::kHearsAgain: FUZZ_CHECK(before.deaf && !after.deaf); break;
  }
}

void checkStates(const net::PeerLiveness& live) {
  bool any = false;
  for (const auto& [p, s] : live.peers()) {
    FUZZ_CHECK(net::PeerLiveness::hearsUs(s) == (s.last_heard_s && !s.lost && !s.deaf));
    any = any || net::PeerLiveness::hearsUs(s);
    FUZZ_CHECK(!s.deaf || (s.last_heard_s && s.last_status_s && !s.lost));
    FUZZ_CHECK(s.longest_silence_s >= 0 && std::isfinite(s.longest_silence_s));
    FUZZ_CHECK(!s.last_status_s || (s.last_heard_s && *s.last_status_s <= *s.last_heard_s));
  }
  FUZZ_CHECK(live.anyHearsUs() == any);
}

void checkEstimate(const net::ClockEstimate& e, const net::ClockSyncConfig& cfg, const ScriptPeer& p) {
  FUZZ_CHECK(std::isfinite(e.offset_s));
  FUZZ_CHECK(e.round_trip_s >= 0 && e.round_trip_s <= cfg.max_round_trip_s);
  FUZZ_CHECK(e.uncertainty_s == 0.5 * e.round_trip_s);
  FUZZ_CHECK(e.longest_round_trip_s >= e.round_trip_s);
  FUZZ_CHECK(e.exchanges >= 1 && e.exchanges <= e.answers);
  // The true offset lies within offset +- uncertainty, up to the stamps'
  // rounding to microseconds (four of them).
  if (p.honest) FUZZ_CHECK(std::abs(e.offset_s - p.offset_s) <= e.uncertainty_s + 4e-6);
}
}  // namespace

void peerClocks(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  const double silence_s = 0.05 + 5.0 * in.unit();
  const double unanswered_s = in.u8() % 4 == 0 ? 0.0 : 0.05 + 5.0 * in.unit();
  const std::size_t answers_per_status = 1 + in.u8() % 4;
  net::ClockSyncConfig clock_cfg;
  clock_cfg.window = in.u8() % 10;  // 0 keeps one
  clock_cfg.max_round_trip_s = 0.01 + 100.0 * in.unit();
  // The caller's clock (seconds, monotonic) and our swarm clock (its stamps).
  double now = 1e6 * in.unit();
  const double swarm_epoch = in.pick(1.7e9);
  // (Within 2e9 s, so that a double holds its microseconds.)
  const double swarm_base = std::isfinite(swarm_epoch) && std::abs(swarm_epoch) < 2e9 ? swarm_epoch : 0.0;
  auto ourUs = [&] { return net::toMicros(swarm_base + now); };

  net::PeerLiveness live({kPeers.begin(), kPeers.end()}, silence_s, now, unanswered_s);
  net::EchoScheduler echoes(answers_per_status);
  std::map<std::uint16_t, net::ClockOffsetEstimator> clocks;
  std::map<std::uint16_t, ScriptPeer> script;
  for (const auto p : kPeers) {
    ScriptPeer& sp = script[p];
    sp.offset_s = in.pick(0.5 * in.unit() - 0.25);
    // An offset beyond this makes its stamps anything: not an honest clock.
    sp.honest = std::abs(sp.offset_s) < 1e3;
  }
  std::vector<std::int64_t> sent;                // stamps of our statuses
  // What SwarmLink remembers of them: fewer than `sent` holds, so that echoes
  // of statuses it forgot (a run before a restart, say) come too.
  constexpr std::size_t kOwnCapacity = 32;
  net::OwnStatusStamps own(kOwnCapacity);
  std::map<std::uint16_t, std::size_t> given;    // answers given to each peer's latest status
  std::map<std::uint16_t, std::int64_t> latest;  // each peer's latest status stamp, as the scheduler got it

  auto peerId = [&]() -> std::uint16_t {
    const std::uint8_t b = in.u8();
    return b < 240 ? kPeers[b % kPeers.size()] : static_cast<std::uint16_t>((b << 8) | in.u8());
  };
  auto heard = [&](std::uint16_t peer, std::optional<bool> finished) {
    const auto it = live.peers().find(peer);
    const State before = it == live.peers().end() ? State{} : it->second;
    const auto e = live.heard(peer, now, finished);
    if (it == live.peers().end()) {
      FUZZ_CHECK(!e);
      return;
    }
    if (e) {
      FUZZ_CHECK(e->peer == peer);
      checkEvent(*e, before, live.peers().at(peer));
    }
  };

  for (int step = 0; step < 400 && !in.done(); ++step) {
    switch (in.u8() % 6) {
      case 0:
      case 1: {  // a peer's status
        const std::uint16_t peer = peerId();
        const bool known = script.count(peer) > 0;
        ScriptPeer& sp = script[peer];
        const bool forged = !known || in.u8() % 8 == 0;
        covor_msg_StatusMsg m{};
        m.agent = peer;
        m.done = in.u8() % 2;
        m.complete = in.u8() % 2;
        // Its stamp: on its clock, sent one path delay ago (or anything).
        const double delay_out = 0.2 * in.unit() * in.unit();
        const std::int64_t rx_us = ourUs();
        const std::int64_t honest_t3 = net::toMicros(swarm_base + now - delay_out + sp.offset_s);
        m.t_us = forged ? static_cast<std::int64_t>(in.u32()) << (in.u8() % 33) ^ honest_t3 : honest_t3;
        if (forged && in.u8() % 4 == 0) m.t_us = in.u8() % 2 ? std::numeric_limits<std::int64_t>::max()
                                                              : std::numeric_limits<std::int64_t>::min();
        std::array<covor_msg_StatusEcho, net::kMaxStatusEchoes + 2> buf{};
        const std::size_t n = in.u8() % buf.size();
        std::array<bool, buf.size()> echo_forged{};
        for (std::size_t i = 0; i < n; ++i) {
          covor_msg_StatusEcho& a = buf[i];
          a.agent = in.u8() % 3 == 0 ? peerId() : kMe;
          if (!sent.empty() && in.u8() % 8 != 0) {
            // One of our statuses, received when its stamp says plus a delay.
            const std::int64_t t1 = sent[in.u32() % sent.size()];
            a.t_us = t1;
            const double t1_s = static_cast<double>(t1) * 1e-6 - swarm_base;
            const double delay_in = 0.2 * in.unit() * in.unit();
            const double t2_peer = std::min(t1_s + delay_in, now - delay_out) + sp.offset_s;
            const std::int64_t t2_us = net::toMicros(swarm_base + t2_peer);
            // An echo of a status sent after the peer's own is not honest
            // (nor a hold that does not fit).
            if (forged || t1_s > now - delay_out || m.t_us - t2_us > std::numeric_limits<std::uint32_t>::max())
              echo_forged[i] = true;
            a.hold_us = static_cast<std::uint32_t>(
                std::clamp<std::int64_t>(forged ? 0 : m.t_us - t2_us, 0, std::numeric_limits<std::uint32_t>::max()));
          } else {
            a.t_us = static_cast<std::int64_t>(in.u32()) << (in.u8() % 33);
            a.hold_us = in.u32();
            echo_forged[i] = true;
          }
          if (in.u8() % 16 == 0) {
            a.hold_us = in.u32();
            echo_forged[i] = true;
          }
        }
        m.echoes._buffer = n == 0 && in.u8() % 2 ? nullptr : buf.data();
        m.echoes._length = static_cast<std::uint32_t>(n);
        m.echoes._maximum = static_cast<std::uint32_t>(buf.size());
        m.echoes._release = false;
        // As SwarmLink::clockExchange.
        echoes.received(peer, m.t_us, rx_us);
        latest[peer] = m.t_us;
        given[peer] = 0;
        auto x = net::exchangeFor(m, kMe, rx_us);
        if (x) {
          // Ours only when it is one of the last kOwnCapacity statuses;
          // SwarmLink takes any other neither as an exchange nor as heard.
          bool recent = false;
          for (std::size_t i = sent.size() > kOwnCapacity ? sent.size() - kOwnCapacity : 0; i < sent.size(); ++i)
            recent = recent || sent[i] == x->t1_us;
          FUZZ_CHECK(own.contains(x->t1_us) == recent);
          if (!recent) x.reset();
        }
        if (x) {
          FUZZ_CHECK(x->t4_us == rx_us && x->t3_us == m.t_us);
          const double age_s = (static_cast<double>(rx_us) - static_cast<double>(x->t1_us)) * 1e-6;
          const auto it = live.peers().find(peer);
          const State before = it == live.peers().end() ? State{} : it->second;
          const double sent_s = now - age_s;
          const auto e = live.answered(peer, sent_s, now);
          // A deaf peer hears us again when it answered a status of the last unanswered_s.
          FUZZ_CHECK(e.has_value() == (before.deaf && sent_s <= now && now - sent_s < unanswered_s));
          if (e) {
            FUZZ_CHECK(e->change == Change::kHearsAgain && e->peer == peer);
            checkEvent(*e, before, live.peers().at(peer));
          }
          // Which echo exchangeFor took: the first for us. It is honest when
          // neither its status nor that echo was made up.
          bool this_forged = forged;
          for (std::size_t i = 0; i < std::min(n, net::kMaxStatusEchoes); ++i)
            if (buf[i].agent == kMe) {
              FUZZ_CHECK(x->t1_us == buf[i].t_us);
              this_forged = this_forged || echo_forged[i];
              break;
            }
          auto& est = clocks.try_emplace(peer, clock_cfg).first->second;
          const auto before_e = est.estimate();
          const std::size_t rejected = est.rejected();
          const auto est_e = est.process(*x);
          if (est.rejected() == rejected) {
            sp.honest = sp.honest && !this_forged;
            FUZZ_CHECK(est_e.has_value());
          } else {
            FUZZ_CHECK(est_e.has_value() == before_e.has_value());
          }
          if (est_e) checkEstimate(*est_e, clock_cfg, sp);
        }
        heard(peer, static_cast<bool>(m.done && m.complete));
        break;
      }
      case 2:  // another sample (a keyframe, a range, a repair)
        heard(peerId(), std::nullopt);
        break;
      case 3: {  // the link's periodic check
        std::map<fusion::AgentId, State> before(live.peers().begin(), live.peers().end());
        const auto events = live.check(now);
        std::set<std::pair<fusion::AgentId, int>> seen;
        for (const auto& e : events) {
          FUZZ_CHECK(before.count(e.peer) == 1);
          FUZZ_CHECK(seen.insert({e.peer, static_cast<int>(e.change)}).second);
          // A peer found deaf and lost in one check: judge the loss against
          // its state after the deaf judgement.
          State b = before.at(e.peer);
          if (e.change != Change::kDeaf && seen.count({e.peer, static_cast<int>(Change::kDeaf)})) {
            b.deaf = true;
            ++b.deaf_spells;
          }
          checkEvent(e, b, live.peers().at(e.peer));
        }
        // What the check leaves: no peer in reach whose statuses answered
        // nothing of ours for unanswered_s is still taken to hear us.
        for (const auto& [p, st] : live.peers()) {
          if (st.lost || st.deaf || unanswered_s == 0 || !st.heard_since_s || !st.last_status_s) continue;
          const double since = std::max(*st.heard_since_s, st.answered_sent_s.value_or(*st.heard_since_s));
          FUZZ_CHECK(*st.last_status_s - since < unanswered_s);
        }
        break;
      }
      case 4: {  // an own status: its stamp, and the answers it carries
        sent.push_back(ourUs());
        if (sent.size() > 64) sent.erase(sent.begin());
        own.sent(sent.back());
        FUZZ_CHECK(own.contains(sent.back()));
        const std::size_t max = in.u8() % 6;
        const auto out = echoes.next(max);
        FUZZ_CHECK(out.size() <= max);
        std::set<std::uint16_t> peers_out;
        for (const auto& e : out) {
          FUZZ_CHECK(peers_out.insert(e.peer).second);
          FUZZ_CHECK(latest.count(e.peer) == 1 && latest[e.peer] == e.t1_us);
          FUZZ_CHECK(++given[e.peer] <= answers_per_status);
        }
        // Every status still waiting is answered when there is room.
        std::size_t waiting = 0;
        for (const auto& [p, g] : given)
          if (g < answers_per_status && !peers_out.count(p)) ++waiting;
        FUZZ_CHECK(out.size() == max || waiting == 0);
        break;
      }
      default:  // time passes
        now += in.u8() % 4 == 0 ? 10.0 * in.unit() : 0.05 * in.unit();
        break;
    }
    checkStates(live);
  }
}

}  // namespace covor::fuzz
