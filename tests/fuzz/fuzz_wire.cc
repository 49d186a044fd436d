// Fuzz target: the DDS boundary. Own measurements of any value go through
// the wire conversion (toMsg, as published, and quantise, as inserted), and
// raw message bytes from a peer through fromMsg; everything ends in a graph.
#include <array>
#include <cmath>
#include <map>
#include <set>
#include <utility>
#include <vector>

#include "covor/fusion/swarm_graph.h"
#include "covor/net/clock_sync.h"
#include "covor/net/messages.h"
#include "fuzz_input.h"
#include "fuzz_targets.h"

namespace covor::fuzz {

namespace {
template <typename Msg>
Msg rawMessage(FuzzInput& in) {
  Msg m;
  auto* bytes = reinterpret_cast<unsigned char*>(&m);
  for (std::size_t i = 0; i < sizeof m; ++i) bytes[i] = in.u8();
  return m;
}

void checkKeyframe(const fusion::KeyframeMeasurement& m) {
  // What fromMsg returns is either finite or left for the graph to reject;
  // its information is exactly symmetric, as the graph's check requires.
  FUZZ_CHECK((m.info_odom - m.info_odom.transpose()).cwiseAbs().maxCoeff() == 0.0 ||
             !m.info_odom.allFinite());
}
}  // namespace

void wireSamples(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  std::vector<fusion::AgentSetup> setups(3);
  for (std::size_t k = 0; k < setups.size(); ++k) setups[k].id = static_cast<fusion::AgentId>(k + 1);
  fusion::Anchor anchor;
  fusion::SwarmGraph graph({}, setups, {anchor});
  net::ClockOffsetEstimator clock;
  net::EchoScheduler echoes;
  std::map<std::uint16_t, std::pair<std::int64_t, std::int64_t>> latest;  // each peer's latest status: t1, t2
  std::map<std::uint16_t, std::size_t> answered;                          // how often it was answered
  for (int op = 0; op < 200 && !in.done(); ++op) {
    switch (in.u8() % 7) {
      case 0: {  // own keyframe, any values
        fusion::KeyframeMeasurement m;
        m.agent = 1 + in.u8() % 3;
        m.id = in.u8() % 8;
        m.t = in.pick(0.1 * m.id);
        // One read a statement (arguments are evaluated in no set order).
        const double qw = in.pick(1.0), qx = in.pick(0.0), tx = in.pick(0.0), tz = in.pick(1.0 * m.id),
                     log_s = in.pick(0.0);
        m.S_L_Ck = fusion::Sim3d(Eigen::Quaterniond(qw, qx, 0.0, 0.0), Eigen::Vector3d(tx, 0.0, tz), log_s);
        m.info_odom = fusion::makeInformation(0.02, 0.002, 0.01);
        const std::uint8_t r = in.u8() % 7, c = in.u8() % 7;
        m.info_odom(r, c) = m.info_odom(c, r) = in.pick(m.info_odom(r, c));
        (void)net::toMsg(m);  // as published
        const fusion::KeyframeMeasurement q = net::quantise(m);
        checkKeyframe(q);
        graph.addKeyframe(q);
        break;
      }
      case 1: {  // own ranges, any values
        const fusion::InterRangeMeasurement m{1 + in.u8() % 3u, 1 + in.u8() % 3u, in.pick(0.5),
                                              in.pick(10.0), in.pick(0.1)};
        (void)net::toMsg(m, in.pick(3.0));
        graph.addInterRange(net::quantise(m));
        const fusion::AnchorRangeMeasurement a{1 + in.u8() % 3u, 0, in.pick(0.5), in.pick(100.0),
                                               in.pick(0.1)};
        (void)net::toMsg(a, in.pick(3.0));
        graph.addAnchorRange(net::quantise(a));
        break;
      }
      case 2: {
        const auto w = rawMessage<covor_msg_KeyframeMsg>(in);
        if (const auto m = net::fromMsg(w)) {
          checkKeyframe(*m);
          graph.addKeyframe(*m);
        }
        break;
      }
      case 3: graph.addInterRange(net::fromMsg(rawMessage<covor_msg_InterRangeMsg>(in))); break;
      case 4: graph.addAnchorRange(net::fromMsg(rawMessage<covor_msg_AnchorRangeMsg>(in))); break;
      case 5: {  // a peer's status, any bytes: its clock exchange
        // Any bytes in its fields and answers, any length (DDS bounds it at 8
        // when it deserialises; exchangeFor must not rely on that).
        auto m = rawMessage<covor_msg_StatusMsg>(in);
        std::array<covor_msg_StatusEcho, net::kMaxStatusEchoes> answers{};
        for (auto& a : answers) a = rawMessage<covor_msg_StatusEcho>(in);
        m.echoes._maximum = static_cast<std::uint32_t>(answers.size());
        m.echoes._length = in.u8();
        m.echoes._buffer = answers.data();
        m.echoes._release = false;
        const std::int64_t rx = static_cast<std::int64_t>(op) * 1'000'000;
        echoes.received(m.agent, m.t_us, rx);
        if (const auto x = net::exchangeFor(m, 1, rx))
          if (const auto e = clock.process(*x)) {
            FUZZ_CHECK(std::isfinite(e->offset_s) && e->round_trip_s >= 0.0 && e->uncertainty_s >= 0.0);
            FUZZ_CHECK(e->round_trip_s <= 60.0);
            // A status answered again counts once, and its longest answer
            // is at least its best.
            FUZZ_CHECK(e->exchanges >= 1 && e->exchanges <= e->answers);
            FUZZ_CHECK(e->longest_round_trip_s >= e->round_trip_s);
          }
        latest[m.agent] = {m.t_us, rx};
        answered[m.agent] = 0;
        // Each peer's latest status, each peer at most once a status, each
        // status at most kAnswersPerStatus times; the one just heard is
        // answered unless the status is full.
        const auto due = echoes.next(net::kMaxStatusEchoes);
        FUZZ_CHECK(due.size() <= net::kMaxStatusEchoes);
        std::set<std::uint16_t> peers;
        for (const auto& e : due) {
          FUZZ_CHECK(peers.insert(e.peer).second);
          const auto it = latest.find(e.peer);
          FUZZ_CHECK(it != latest.end() && it->second == std::make_pair(e.t1_us, e.t2_us));
          FUZZ_CHECK(++answered[e.peer] <= net::kAnswersPerStatus);
          if (const auto a = net::statusEcho(e, rx + static_cast<std::int64_t>(in.u32())))
            FUZZ_CHECK(a->agent == e.peer && a->t_us == e.t1_us);
        }
        FUZZ_CHECK(due.size() == net::kMaxStatusEchoes || peers.count(m.agent) == 1);
        break;
      }
      default: {  // a peer's message with a valid frame but one field replaced
        covor_msg_KeyframeMsg w{};
        w.agent = static_cast<std::uint16_t>(1 + in.u8() % 3);
        w.id = in.u8() % 8;
        w.t_us = static_cast<std::int64_t>(w.id) * 100000;
        w.q[3] = 1.0f;
        for (float& s : w.sd) s = 0.01f;
        const std::uint8_t field = in.u8() % 4;
        const float v = static_cast<float>(in.rawDouble());
        if (field == 0) w.p[2] = v;
        if (field == 1) w.log_s = v;
        if (field == 2) w.sd[in.u8() % 7] = v;
        if (field == 3) w.corr[in.u8() % 21] = static_cast<std::int8_t>(in.u8());
        if (const auto m = net::fromMsg(w)) {
          checkKeyframe(*m);
          graph.addKeyframe(*m);
        }
      }
    }
  }
}

}  // namespace covor::fuzz
