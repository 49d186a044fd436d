// A misbehaving peer for the fault tests: joins a swarm's DDS domain and
// publishes garbage, NaN, conflicting and far-future samples for a while.
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>
#include <random>
#include <thread>

#include "covor/net/dds.h"
#include "covor/net/messages.h"

using namespace covor;

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: covor-rogue-peer DOMAIN SECONDS [multicast] [CERT_DIR AGENT_ID]\n"
                         "  with CERT_DIR and AGENT_ID: a robot of a secure swarm (its credentials from\n"
                         "  scripts/swarm-certs) that turned rogue\n");
    return 2;
  }
  const auto domain = static_cast<std::uint32_t>(std::atoi(argv[1]));
  const double seconds = std::atof(argv[2]);
  const unsigned seed = 77;
  std::printf("rogue peer on domain %u for %.0f s, seed %u\n", domain, seconds, seed);
  std::mt19937 rng(seed);
  const bool multicast = argc > 3 && std::string(argv[3]) == "true";
  struct DdsShutdown {  // after every entity below (see net::shutdownDds)
    ~DdsShutdown() { net::shutdownDds(); }
  } const dds_shutdown;
  net::SecurityFiles sec;
  std::uint32_t as_agent = 0;
  if (argc > 5) {
    const std::string d = std::string(argv[4]) + "/";
    as_agent = static_cast<std::uint32_t>(std::atoi(argv[5]));
    const std::string k = std::to_string(as_agent);
    sec.identity_ca = sec.permissions_ca = d + "ca.pem";
    sec.identity_certificate = d + "agent_" + k + ".pem";
    sec.private_key = d + "agent_" + k + ".key";
    sec.governance = d + "governance.p7s";
    sec.permissions = d + "permissions_" + k + ".p7s";
    sec.crl = d + "crl.pem";
    std::printf("with the credentials of agent %u\n", as_agent);
  }
  net::Participant pp(domain, net::loopbackConfig(20, multicast), sec);
  // A credentialed robot publishes in its own partition; its permissions do
  // not let it write in another's.
  const net::Qos qos = sec.enabled() ? net::Qos(net::agentPartition(as_agent)) : net::Qos();
  net::Topic t_kf(pp, &covor_msg_KeyframeMsg_desc, net::kKeyframeTopic);
  net::Topic t_ir(pp, &covor_msg_InterRangeMsg_desc, net::kInterRangeTopic);
  net::Topic t_ar(pp, &covor_msg_AnchorRangeMsg_desc, net::kAnchorRangeTopic);
  if (sec.enabled()) {
    const net::Qos other(net::agentPartition(as_agent == 1 ? 2 : 1));
    try {
      net::Writer w(pp, t_kf, other);
      std::printf("a writer in another agent's partition was allowed\n");
    } catch (const net::DdsError& e) {
      std::printf("a writer in another agent's partition was refused: %s\n", e.what());
    }
  }
  net::Topic t_hl(pp, &covor_msg_HelloMsg_desc, net::kHelloTopic);
  net::Topic t_st(pp, &covor_msg_StatusMsg_desc, net::kStatusTopic);
  net::Writer w_kf(pp, t_kf, qos), w_ir(pp, t_ir, qos), w_ar(pp, t_ar, qos), w_hl(pp, t_hl, qos),
      w_st(pp, t_st, qos);
  const auto t0 = std::chrono::steady_clock::now();
  std::uint64_t sent = 0, flooded = 0;
  constexpr int kFloodPerRound = 100;
  constexpr std::int64_t kFloodStart_us = 1'000'000'000'000'000;  // swarm time 1e9 s
  while (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < seconds) {
    // Random bytes as a keyframe.
    covor_msg_KeyframeMsg k{};
    auto* bytes = reinterpret_cast<unsigned char*>(&k);
    for (std::size_t i = 0; i < sizeof k; ++i) bytes[i] = static_cast<unsigned char>(rng());
    k.agent = static_cast<std::uint16_t>(1 + rng() % 3);  // pretend to be a real agent
    k.id = 100000 + static_cast<std::uint32_t>(rng() % 1000);
    w_kf.write(&k);
    // NaN pose for an existing agent's keyframe id 3 (conflict or NaN: rejected).
    covor_msg_KeyframeMsg n{};
    n.agent = 2;
    n.id = 3;
    n.t_us = 1000;
    n.q[0] = NAN;
    n.q[3] = 1;
    for (float& s : n.sd) s = 0.1f;
    w_kf.write(&n);
    // A covariance that is not positive definite (all correlations 1).
    covor_msg_KeyframeMsg c = n;
    c.q[0] = 0;
    c.id = 5;
    for (auto& x : c.corr) x = 127;
    c.corr[0] = -127;
    w_kf.write(&c);
    // Unknown agent.
    covor_msg_KeyframeMsg u = c;
    u.agent = 999;
    w_kf.write(&u);
    // Finite but absurd poses for ids a real agent is about to publish (a log
    // scale of -3e38 once aborted every daemon that connected it): rejected
    // as out of bounds, and the real keyframe of that id is accepted later.
    covor_msg_KeyframeMsg x = c;
    for (auto& v : x.corr) v = 0;
    x.agent = static_cast<std::uint16_t>(1 + rng() % 3);
    x.id = 10 + static_cast<std::uint32_t>(sent / 10 % 200);
    x.t_us = static_cast<std::int64_t>(x.id) * 1000000;
    if (rng() % 2) {
      x.log_s = -3e38f;
    } else {
      x.p[2] = 3e38f;
    }
    w_kf.write(&x);
    // Ranges: NaN, negative, absurd, unknown anchor, self range.
    covor_msg_InterRangeMsg r{};
    r.agent_a = 1;
    r.agent_b = 2;
    r.publisher = 999;
    r.t_us = static_cast<std::int64_t>(rng() % 100000000);
    r.range = NAN;
    r.sigma = 0.1f;
    w_ir.write(&r);
    r.range = -5;
    r.t_us += 1;
    w_ir.write(&r);
    r.range = 1e7f;
    r.t_us += 1;
    w_ir.write(&r);
    r.agent_b = 1;
    r.range = 3;
    r.t_us += 1;
    w_ir.write(&r);
    covor_msg_AnchorRangeMsg a{};
    a.agent = 1;
    a.anchor = 55;
    a.publisher = 999;
    a.t_us = r.t_us;
    a.range = 10;
    a.sigma = 0.1f;
    w_ar.write(&a);
    a.anchor = 0;  // the real anchor, at a time beyond any plausible mission
    a.t_us = std::numeric_limits<std::int64_t>::max() - static_cast<std::int64_t>(rng() % 1000);
    w_ar.write(&a);
    // Plausible ranges between real agents, far in the future: each waits in
    // every agent's pending buffer for keyframes that never come. They must
    // not slow the fusion down (they once cost a scan of the whole buffer
    // per keyframe).
    for (int i = 0; i < kFloodPerRound; ++i) {
      covor_msg_InterRangeMsg f{};
      f.agent_a = static_cast<std::uint16_t>(1 + rng() % 2);
      f.agent_b = static_cast<std::uint16_t>(f.agent_a + 1);
      f.publisher = 999;
      f.t_us = kFloodStart_us + static_cast<std::int64_t>(flooded++) * 1000;
      f.range = 20.0f;
      f.sigma = 0.1f;
      w_ir.write(&f);
    }
    // A hello of random bytes (no NUL in its version, an unknown agent).
    covor_msg_HelloMsg h{};
    for (auto& ch : h.version) ch = static_cast<char>(rng());
    h.agent = static_cast<std::uint16_t>(900 + rng() % 100);
    h.protocol = static_cast<std::uint16_t>(rng());
    w_hl.write(&h);
    // A status of an agent that is not in the swarm, answering the real
    // agents' statuses with stamps of any value: neither answered nor taken
    // as a clock exchange (counted as malformed).
    std::array<covor_msg_StatusEcho, net::kMaxStatusEchoes> answers{};
    for (auto& e : answers) {
      e.agent = static_cast<std::uint16_t>(1 + rng() % 3);
      e.t_us = static_cast<std::int64_t>(rng()) * 1000;
      e.hold_us = static_cast<std::uint32_t>(rng());
    }
    covor_msg_StatusMsg st{};
    st.agent = static_cast<std::uint16_t>(900 + rng() % 100);
    st.keyframes = static_cast<std::uint32_t>(rng());
    st.t_us = static_cast<std::int64_t>(rng()) * 1000;
    st.echoes._maximum = st.echoes._length = static_cast<std::uint32_t>(answers.size());
    st.echoes._buffer = answers.data();
    w_st.write(&st);
    for (auto* w : {&w_kf, &w_ir, &w_ar, &w_hl, &w_st}) w->flush();
    sent += 13 + kFloodPerRound;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::printf("rogue peer sent %llu bad samples, %llu of them far-future ranges\n",
              static_cast<unsigned long long>(sent), static_cast<unsigned long long>(flooded));
  return 0;
}
