// The daemon's stages driven directly, without its threads. The replica (the
// fusion stage, no DDS): when it holds the swarm's data, which keyframes it
// asks for again, what it journals, and a restart that ends where an
// uninterrupted run does. The swarm link (the network stage, DDS domains 128
// and 130): each key published once, announcements, repairs, the clock
// exchange, and a radio budget. How long the end of the mission waits
// (agent/linger.h).
#include <gtest/gtest.h>
#include <spdlog/logger.h>
#include <spdlog/sinks/null_sink.h>
#include <spdlog/sinks/ringbuffer_sink.h>

#include <dds/dds.h>

#include <atomic>
#include <cstdio>
#include <cstring>
#include <deque>
#include <filesystem>
#include <limits>
#include <map>
#include <thread>

#include "covor/agent/linger.h"
#include "covor/agent/replica.h"
#include "covor/agent/scenario.h"
#include "covor/agent/status_json.h"
#include "covor/agent/swarm_link.h"
#include "covor/agent/thread_guard.h"
#include "dds_write_shim.h"
#include "synthetic_drive.h"

// A write that DDS refuses for a while, then takes again: this test binary
// interposes Cyclone's dds_write (the executable's definition wins over
// libddsc's, for the covor libraries linked into it), and while
// g_refuse_topic names a writer's topic it returns what Cyclone returns when
// it is out of resources. Nothing else in Cyclone refuses a KEEP_LAST
// writer and then takes it again.
namespace {
std::atomic<const char*> g_refuse_topic{nullptr};
std::atomic<unsigned> g_refused_writes{0};
std::atomic<unsigned> g_refuse_status_of{0};  ///< with the status topic: only this agent's statuses

/// Refuses the writes on `topic` while it lives (on the status topic, with
/// `agent`, only that agent's statuses), so that a test that ends early (a
/// failed ASSERT) leaves the other tests' writes alone.
class RefuseWrites {
 public:
  explicit RefuseWrites(const char* topic, unsigned agent = 0) {
    g_refused_writes = 0;
    g_refuse_status_of = agent;
    g_refuse_topic = topic;
  }
  ~RefuseWrites() { end(); }
  RefuseWrites(const RefuseWrites&) = delete;
  RefuseWrites& operator=(const RefuseWrites&) = delete;
  void end() { g_refuse_topic = nullptr; }
};
}  // namespace

// While set, dds_wait_for_acks behaves as with a matched reader that never
// acknowledges (a robot that died before its DDS lease ran out): it waits
// out its timeout.
std::atomic<bool> g_acks_never{false};

extern "C" dds_return_t dds_wait_for_acks(dds_entity_t entity, dds_duration_t timeout) {
  if (g_acks_never.load()) {
    std::this_thread::sleep_for(std::chrono::nanoseconds(timeout));
    return DDS_RETCODE_TIMEOUT;
  }
  using Wait = dds_return_t (*)(dds_entity_t, dds_duration_t);
  static const Wait real = [] {
    Wait f = nullptr;
    void* sym = dlsym(RTLD_NEXT, "dds_wait_for_acks");
    std::memcpy(&f, &sym, sizeof f);
    return f;
  }();
  return real ? real(entity, timeout) : DDS_RETCODE_ERROR;
}

extern "C" dds_return_t dds_write(dds_entity_t writer, const void* data) {
  const unsigned only = g_refuse_status_of.load();
  if (const char* refuse = g_refuse_topic.load();
      refuse && covor::test::writerTopicIs(writer, refuse) &&
      (only == 0 || static_cast<const covor_msg_StatusMsg*>(data)->agent == only)) {
    ++g_refused_writes;
    return DDS_RETCODE_OUT_OF_RESOURCES;
  }
  const auto real = covor::test::realDdsWrite();
  return real ? real(writer, data) : DDS_RETCODE_ERROR;
}

namespace covor::agent {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
constexpr std::uint64_t kSeed = 7;

std::shared_ptr<spdlog::logger> quietLog() {
  return std::make_shared<spdlog::logger>("a1.fusion", std::make_shared<spdlog::sinks::null_sink_mt>());
}

Scenario threeAgents() {
  std::printf("scenario seed %llu\n", static_cast<unsigned long long>(kSeed));
  ScenarioConfig sc;
  sc.agents = 3;
  sc.seed = kSeed;
  sc.anchors = {defaultAnchor()};
  sc.anchors[0].p_G_anc = Eigen::Vector3d(60, -10, 0);
  sc.uwb.rate_hz = 1.0;
  return buildScenario(test::syntheticDrive(), sc);
}

/// An event as the fusion thread receives it: from its source when agent
/// `self` measured it, else from the measuring peer over the network.
FusionItem item(const Event& e, fusion::AgentId self) {
  const fusion::AgentId from = e.kind == Event::Kind::kKeyframe ? e.kf.agent : e.range.agent;
  const auto& r = e.range;
  switch (e.kind) {
    case Event::Kind::kKeyframe: return {e.kf, from == self, from};
    case Event::Kind::kInterRange:
      return {fusion::InterRangeMeasurement{r.agent, r.peer, r.t, r.range, r.sigma}, from == self, from};
    case Event::Kind::kAnchorRange: break;
  }
  return {fusion::AnchorRangeMeasurement{r.agent, r.peer, r.t, r.range, r.sigma}, from == self, from};
}

/// What each agent publishes in a scenario, as its status announces it.
std::map<fusion::AgentId, PeerStatus> announcements(const Scenario& s) {
  std::map<fusion::AgentId, PeerStatus> out;
  for (const auto& e : s.events) {
    const fusion::AgentId a = e.kind == Event::Kind::kKeyframe ? e.kf.agent : e.range.agent;
    PeerStatus& p = out[a];
    p.agent = a;
    p.done = true;
    if (e.kind == Event::Kind::kKeyframe) ++p.keyframes;
    if (e.kind == Event::Kind::kInterRange) ++p.inter_ranges;
    if (e.kind == Event::Kind::kAnchorRange) ++p.anchor_ranges;
  }
  return out;
}

AgentConfig agentOne() {
  AgentConfig c;
  c.agent_id = 1;
  return c;
}

TEST(Replica, HoldsEverythingOnlyOnceEveryPeerIsDoneAndWhatItAnnouncedIsHere) {
  const Scenario s = threeAgents();
  const AgentConfig cfg = agentOne();
  Replica rep(cfg, s.setups, s.anchors, nullptr, quietLog());
  const auto ann = announcements(s);
  // Everything but agent 3's last keyframe and one range agent 2 measured.
  std::optional<Event> last_kf3, range2;
  for (const auto& e : s.events) {
    if (e.kind == Event::Kind::kKeyframe && e.kf.agent == 3 && e.kf.id + 1 == ann.at(3).keyframes) {
      last_kf3 = e;
      continue;
    }
    if (!range2 && e.kind == Event::Kind::kInterRange && e.range.agent == 2) {
      range2 = e;
      continue;
    }
    rep.apply(item(e, 1));
  }
  ASSERT_TRUE(last_kf3 && range2);
  EXPECT_FALSE(rep.holdsEverything()) << "no peer has announced anything yet";
  using Lines = std::vector<std::string>;
  EXPECT_EQ(rep.waitingFor(), (Lines{"agent 2: not heard from since this start", "agent 3: not heard from since this start"}));
  PeerStatus st2 = ann.at(2), st3 = ann.at(3);
  rep.apply({st2, false, 2});
  rep.apply({st3, false, 3});
  rep.apply({PeerStatus{9, 5, 0, 0, true, true}, false, 9});  // not of this swarm: ignored
  EXPECT_EQ(rep.peers().size(), 2u);
  EXPECT_FALSE(rep.holdsEverything()) << "a keyframe and a range are missing";
  EXPECT_EQ(rep.waitingFor(), (Lines{"agent 2: 1 announced range not here", "agent 3: 1 announced keyframe not here"}));
  rep.apply(item(*last_kf3, 1));
  EXPECT_FALSE(rep.holdsEverything()) << "a range is missing";
  rep.apply(item(*range2, 1));
  EXPECT_TRUE(rep.holdsEverything());
  rep.apply(item(*range2, 1));  // a duplicate counts once
  EXPECT_TRUE(rep.holdsEverything());
  st2.done = false;  // agent 2 still has data to send
  rep.apply({st2, false, 2});
  EXPECT_FALSE(rep.holdsEverything());
  EXPECT_EQ(rep.waitingFor().at(0), "agent 2: not done yet");
  st2.done = true;
  rep.apply({st2, false, 2});
  EXPECT_TRUE(rep.holdsEverything());

  EXPECT_FALSE(rep.peersComplete());
  st2.complete = true;
  rep.apply({st2, false, 2});
  EXPECT_FALSE(rep.peersComplete()) << "agent 3 has not said it holds everything";
  EXPECT_EQ(rep.waitingFor(), (Lines{"agent 3: has not said it holds everything"}));
  st3.complete = true;
  rep.apply({st3, false, 3});
  EXPECT_TRUE(rep.peersComplete());
  EXPECT_TRUE(rep.waitingFor().empty());
}

TEST(Replica, CountsTheSwarmsProgressFromPeersOnly) {
  // What the end of the mission waits for (agent/linger.h): each peer
  // measurement the graph takes, a peer's first status, and a peer newly done
  // or complete. Own measurements, duplicates, rejections, a status that says
  // nothing new and one of a foreign agent do not count.
  const Scenario s = threeAgents();
  const AgentConfig cfg = agentOne();
  Replica rep(cfg, s.setups, s.anchors, nullptr, quietLog());
  std::uint64_t peer_taken = 0;
  std::optional<Event> peer_kf;
  for (const auto& e : s.events) {
    const FusionItem it = item(e, 1);
    const std::uint64_t before = rep.progress();
    rep.apply(it);
    const std::uint64_t grew = rep.progress() - before;
    ASSERT_LE(grew, 1u);
    if (it.own) {
      EXPECT_EQ(grew, 0u) << "an own measurement is no progress of the swarm";
    }
    peer_taken += grew;
    if (!peer_kf && !it.own && e.kind == Event::Kind::kKeyframe) peer_kf = e;
  }
  ASSERT_TRUE(peer_kf);
  std::size_t peer_events = 0;
  for (const auto& e : s.events) peer_events += item(e, 1).own ? 0 : 1;
  std::printf("%zu peer measurements, %llu taken, %llu rejected in all\n", peer_events,
              static_cast<unsigned long long>(peer_taken),
              static_cast<unsigned long long>(rep.graph().counters().totalRejected()));
  EXPECT_LE(peer_taken, peer_events);
  EXPECT_GT(peer_taken, peer_events * 9 / 10);
  const std::uint64_t p0 = rep.progress();
  rep.apply(item(*peer_kf, 1));
  EXPECT_EQ(rep.progress(), p0) << "a duplicate";
  fusion::KeyframeMeasurement bad = peer_kf->kf;
  bad.id += 100000;
  bad.t = std::numeric_limits<double>::quiet_NaN();
  rep.apply({bad, false, bad.agent});
  EXPECT_EQ(rep.progress(), p0) << "a rejection";
  PeerStatus st{2, 10, 0, 0, false, false};
  rep.apply({st, false, 2});
  EXPECT_EQ(rep.progress(), p0 + 1) << "agent 2's first status";
  st.keyframes = 20;
  rep.apply({st, false, 2});
  EXPECT_EQ(rep.progress(), p0 + 1) << "more announced is no progress here";
  st.done = true;
  rep.apply({st, false, 2});
  EXPECT_EQ(rep.progress(), p0 + 2) << "agent 2 done";
  rep.apply({st, false, 2});
  EXPECT_EQ(rep.progress(), p0 + 2) << "said again";
  st.complete = true;
  rep.apply({st, false, 2});
  EXPECT_EQ(rep.progress(), p0 + 3) << "agent 2 complete";
  rep.apply({PeerStatus{9, 5, 0, 0, true, true}, false, 9});
  EXPECT_EQ(rep.progress(), p0 + 3) << "not of this swarm";
}

TEST(Linger, LeavesWhenNothingProgressesForIdleOrAtTheMaximum) {
  using C = Linger::Clock;
  const C::time_point t0{};
  const auto at = [&](double s) { return t0 + std::chrono::duration_cast<C::duration>(std::chrono::duration<double>(s)); };
  {
    // Nothing arrives: gone after idle_s, as the fixed linger (0.2.9 and before) was.
    Linger l(30, 600);
    EXPECT_EQ(l.check(at(0), 7), Linger::Verdict::kStay);
    EXPECT_EQ(l.check(at(29.9), 7), Linger::Verdict::kStay);
    EXPECT_EQ(l.check(at(30), 7), Linger::Verdict::kIdle);
    EXPECT_DOUBLE_EQ(l.waitedS(at(30)), 30);
    EXPECT_EQ(l.progressSeen(), 0u);
  }
  {
    // A late peer's history drains for 100 s, a measurement every 10 s:
    // stay, then leave idle_s after the last.
    Linger l(30, 600);
    std::uint64_t p = 0;
    for (double t = 0; t <= 100; t += 10) EXPECT_EQ(l.check(at(t), p++), Linger::Verdict::kStay) << t;
    EXPECT_EQ(l.progressSeen(), 10u);
    --p;  // the count the last check saw
    EXPECT_EQ(l.check(at(129.9), p), Linger::Verdict::kStay);
    EXPECT_NEAR(l.idleS(at(129.9)), 29.9, 1e-9);
    EXPECT_EQ(l.check(at(130), p), Linger::Verdict::kIdle);
  }
  {
    // A peer that never stops delivering (a live source): gone at max_s.
    Linger l(30, 600);
    std::uint64_t p = 0;
    for (double t = 0; t < 600; t += 5) ASSERT_EQ(l.check(at(t), p++), Linger::Verdict::kStay) << t;
    EXPECT_EQ(l.check(at(600), p++), Linger::Verdict::kMax);
    EXPECT_DOUBLE_EQ(l.idleS(at(600)), 0);
  }
  {
    // The count that the first check sees is the baseline, not progress;
    // any change of it is (a counter read from two places may be reset).
    Linger l(0, 0);
    EXPECT_EQ(l.check(at(0), 1000), Linger::Verdict::kIdle) << "linger_s 0: leave at once";
    Linger m(5, 5);
    EXPECT_EQ(m.check(at(0), 1000), Linger::Verdict::kStay);
    EXPECT_EQ(m.check(at(4), 3), Linger::Verdict::kStay);
    EXPECT_EQ(m.progressSeen(), 1u);
    EXPECT_EQ(m.check(at(5), 3), Linger::Verdict::kMax) << "idle 1 s, but 5 s since the sources ended";
  }
}

TEST(Replica, KeepsTheFirstValueOfAMeasurementThatComesAgainWithAnotherAndSaysSo) {
  // A peer's keyframe and range arrive again with other values (a robot of
  // another version or set-up, or a forger): the first values are kept, each
  // conflict is counted, and the log names the measurement at the 1st, 10th,
  // 100th, ... conflict.
  const Scenario s = threeAgents();
  const AgentConfig cfg = agentOne();
  auto ring = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(64);
  Replica rep(cfg, s.setups, s.anchors, nullptr, std::make_shared<spdlog::logger>("a1.fusion", ring));
  std::optional<fusion::KeyframeMeasurement> kf2;
  std::optional<fusion::InterRangeMeasurement> r2;
  for (const auto& e : s.events) {
    const FusionItem it = item(e, 1);
    rep.apply(it);
    if (!kf2 && e.kind == Event::Kind::kKeyframe && e.kf.agent == 2 && e.kf.id == 5) kf2 = e.kf;
    if (!r2 && e.kind == Event::Kind::kInterRange && e.range.agent == 2)
      r2 = std::get<fusion::InterRangeMeasurement>(it.value);
  }
  ASSERT_TRUE(kf2 && r2);
  const auto conflicts = [&] {
    return rep.graph().counters().rejected[static_cast<std::size_t>(fusion::Reject::kConflict)];
  };
  ASSERT_EQ(conflicts(), 0u);
  const Eigen::Vector3d first = rep.graph().estimate(2, 5)->translation();
  fusion::KeyframeMeasurement moved = *kf2;
  moved.S_L_Ck = fusion::Sim3d(kf2->S_L_Ck.quat(), kf2->S_L_Ck.translation() + Eigen::Vector3d(0.5, 0, 0),
                               kf2->S_L_Ck.logScale());
  rep.apply({moved, false, 2});
  fusion::InterRangeMeasurement longer = *r2;
  longer.Z_a_b += 0.7;
  for (int i = 0; i < 9; ++i) rep.apply({longer, false, 2});
  EXPECT_EQ(conflicts(), 10u);
  EXPECT_EQ(rep.graph().estimate(2, 5)->translation(), first) << "the first value is kept";
  const auto lines = ring->last_formatted();
  std::vector<std::string> said;
  for (const auto& l : lines)
    if (l.find("came again with another value") != std::string::npos) said.push_back(l);
  ASSERT_EQ(said.size(), 2u) << "the 1st and the 10th conflict";
  EXPECT_NE(said[0].find("agent 2's keyframe 5"), std::string::npos) << said[0];
  EXPECT_NE(said[0].find("1 such conflict so far"), std::string::npos) << said[0];
  EXPECT_NE(said[1].find("the range between agents"), std::string::npos) << said[1];
  EXPECT_NE(said[1].find("10 such conflicts so far"), std::string::npos) << said[1];
}

TEST(Replica, AsksAPeerAgainForAnnouncedKeyframesThatStayMissing) {
  const Scenario s = threeAgents();
  const AgentConfig cfg = agentOne();
  Replica rep(cfg, s.setups, s.anchors, nullptr, quietLog());
  const auto ann = announcements(s);
  const std::uint32_t n2 = ann.at(2).keyframes;
  ASSERT_GT(n2, 20u);
  std::vector<Event> held_back;
  for (const auto& e : s.events) {
    if (e.kind == Event::Kind::kKeyframe && e.kf.agent == 2 && e.kf.id >= 10 && e.kf.id < 15) {
      held_back.push_back(e);  // lost on the way
      continue;
    }
    rep.apply(item(e, 1));
  }
  for (const auto& [a, p] : ann)
    if (a != 1) rep.apply({p, false, a});
  for (const auto& [a, p] : ann) rep.linkDelay(a, 0.002);  // a fast link: round trips of 2 ms
  const auto t0 = Replica::Clock::time_point{} + 1h;
  EXPECT_TRUE(rep.gaps(t0).empty()) << "a gap is given time to fill by itself";
  EXPECT_TRUE(rep.gaps(t0 + 2s).empty());
  auto rq = rep.gaps(t0 + 3500ms);
  ASSERT_EQ(rq.size(), 1u) << "only agent 2 has a gap";
  EXPECT_EQ(rq[0].target, 2u);
  EXPECT_EQ(rq[0].from, 10u) << "the first keyframe not connected";
  EXPECT_EQ(rq[0].to, 14u) << "exactly the missing ones: 15 on are here, waiting";
  EXPECT_TRUE(rep.gaps(t0 + 4s).empty()) << "not asked again at once";
  EXPECT_TRUE(rep.gaps(t0 + 9s).empty()) << "backing off: twice the time";
  EXPECT_EQ(rep.gaps(t0 + 9600ms).size(), 1u) << "asked again after 6 s without progress";
  EXPECT_TRUE(rep.gaps(t0 + 21s).empty()) << "then after 12 s";
  EXPECT_EQ(rep.gaps(t0 + 21700ms).size(), 1u);
  // Keyframes 10 and 11 arrive: the gap is shrinking, and a shrinking gap is
  // in flight (a slow radio), so nothing is asked until it stops shrinking.
  rep.apply(item(held_back[0], 1));
  rep.apply(item(held_back[1], 1));
  EXPECT_EQ(rep.graph().numActive(2), 12u);
  EXPECT_TRUE(rep.gaps(t0 + 22s).empty());
  EXPECT_TRUE(rep.gaps(t0 + 24500ms).empty()) << "a shrinking gap is in flight";
  rq = rep.gaps(t0 + 25500ms, 3s, 2);
  ASSERT_EQ(rq.size(), 1u) << "3 s without progress";
  EXPECT_EQ(rq[0].from, 12u);
  EXPECT_EQ(rq[0].to, 13u) << "max_keyframes 2";
  // Agent 2's link holds samples for up to 4 s (a congested radio's queue,
  // from the clock exchanges): a gap is in flight for three round trips.
  rep.linkDelay(2, 4.0);
  rep.apply(item(held_back[2], 1));
  EXPECT_TRUE(rep.gaps(t0 + 26s).empty());
  EXPECT_TRUE(rep.gaps(t0 + 37s).empty()) << "11 s: less than three round trips";
  rq = rep.gaps(t0 + 38500ms);
  ASSERT_EQ(rq.size(), 1u) << "12.5 s without progress";
  EXPECT_EQ(rq[0].from, 13u);
  EXPECT_TRUE(rep.gaps(t0 + 60s).empty()) << "then twice that";
  EXPECT_EQ(rep.gaps(t0 + 63s).size(), 1u);
  for (std::size_t i = 3; i < held_back.size(); ++i) rep.apply(item(held_back[i], 1));
  EXPECT_EQ(rep.graph().numActive(2), n2);
  EXPECT_TRUE(rep.gaps(t0 + 80s).empty());
  EXPECT_TRUE(rep.holdsEverything());
}

TEST(Replica, GivesAGapThreeTimesLongerWhileThePeersRoundTripIsUnknown) {
  // At the start no clock exchange has measured the link yet, and on a
  // narrow radio discovery and the peers' history take seconds.
  const Scenario s = threeAgents();
  const AgentConfig cfg = agentOne();
  Replica rep(cfg, s.setups, s.anchors, nullptr, quietLog());
  for (const auto& e : s.events)
    if (!(e.kind == Event::Kind::kKeyframe && e.kf.agent == 2 && e.kf.id >= 10 && e.kf.id < 15)) rep.apply(item(e, 1));
  for (const auto& [a, p] : announcements(s))
    if (a != 1) rep.apply({p, false, a});
  const auto t0 = Replica::Clock::time_point{} + 1h;
  EXPECT_TRUE(rep.gaps(t0).empty());
  EXPECT_TRUE(rep.gaps(t0 + 8500ms).empty()) << "no round trip measured: 9 s";
  const auto rq = rep.gaps(t0 + 9500ms);
  ASSERT_EQ(rq.size(), 1u);
  EXPECT_EQ(rq[0].from, 10u);
  rep.linkDelay(2, 0.002);  // measured now: a fast link, 3 s, backing off to 6
  EXPECT_TRUE(rep.gaps(t0 + 15s).empty());
  EXPECT_EQ(rep.gaps(t0 + 15600ms).size(), 1u);
}

TEST(Replica, TakesThePeersRoundTripInSwarmTimeAndWaitsOnTheWallClock) {
  // A simulation at rate 10: the clock exchanges measure 4 s of swarm time,
  // i.e. 0.4 s on the wall, so the gap waits 3 s (the least), not 12 s, and
  // surely not 120 s.
  const Scenario s = threeAgents();
  AgentConfig cfg = agentOne();
  cfg.rate = 10;
  Replica rep(cfg, s.setups, s.anchors, nullptr, quietLog());
  for (const auto& e : s.events)
    if (!(e.kind == Event::Kind::kKeyframe && e.kf.agent == 2 && e.kf.id >= 10 && e.kf.id < 15)) rep.apply(item(e, 1));
  for (const auto& [a, p] : announcements(s))
    if (a != 1) rep.apply({p, false, a});
  rep.linkDelay(2, 4.0);
  const auto t0 = Replica::Clock::time_point{} + 1h;
  EXPECT_TRUE(rep.gaps(t0).empty());
  EXPECT_TRUE(rep.gaps(t0 + 2900ms).empty());
  ASSERT_EQ(rep.gaps(t0 + 3100ms).size(), 1u) << "three wall round trips are 1.2 s: the 3 s least wait";
  // 20 s of swarm time: 2 s on the wall, three of them 6 s.
  rep.linkDelay(2, 20.0);
  EXPECT_TRUE(rep.gaps(t0 + 3100ms + 11900ms).empty()) << "the first request's back-off: twice 6 s";
  EXPECT_EQ(rep.gaps(t0 + 3100ms + 12100ms).size(), 1u);
}

std::vector<fusion::Sim3d> estimates(const fusion::SwarmGraph& g) {
  std::vector<fusion::Sim3d> out;
  for (fusion::AgentId a : g.agentIds())
    for (const auto& [t, S] : g.trajectory(a)) out.push_back(S);
  return out;
}

bool bitEqual(const fusion::Sim3d& a, const fusion::Sim3d& b) {
  double pa[fusion::Sim3d::kNumParameters], pb[fusion::Sim3d::kNumParameters];
  a.toParams(pa);
  b.toParams(pb);
  return std::memcmp(pa, pb, sizeof pa) == 0;
}

TEST(Replica, JournalsWhatItTakesAndARestartEndsWhereAnUninterruptedRunDoes) {
  const Scenario s = threeAgents();
  const AgentConfig cfg = agentOne();
  const fs::path dir = fs::temp_directory_path() / ("covor_replica_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const std::string path = (dir / "journal.covor").string();
  const std::uint64_t fp = journalFingerprint(1, s.setups, s.anchors, "replica test");

  // The reference: every event, without interruption.
  Replica whole(cfg, s.setups, s.anchors, nullptr, quietLog());
  for (const auto& e : s.events)
    if (whole.apply(item(e, 1))) whole.fuse();
  EXPECT_EQ(whole.finish(false, "every peer complete"), "canonical");

  // The first run takes 60 % of the events, each of them twice, and some
  // that cannot be; it is killed (its journal flushed as after each cycle).
  const std::size_t cut = s.events.size() * 6 / 10;
  std::size_t taken = 0;
  {
    JournalLoad load;
    JournalWriter jw(path, 1, fp, 100.0, &load);
    ASSERT_TRUE(load.created);
    Replica first(cfg, s.setups, s.anchors, &jw, quietLog());
    for (std::size_t i = 0; i < cut; ++i) {
      const FusionItem it = item(s.events[i], 1);
      const fusion::AddResult verdict = std::visit([&](const auto& m) { return first.graph().check(m); }, *wireForm(it));
      taken += verdict.ok() && verdict.status != fusion::AddResult::Status::kDuplicate ? 1 : 0;
      if (first.apply(it)) first.fuse();
      first.apply(it);  // a resend: a duplicate, not journalled again
    }
    first.apply({fusion::InterRangeMeasurement{1, 2, 10.0, std::nan(""), 0.1}, false, 2});  // rejected
    first.apply({fusion::AnchorRangeMeasurement{2, 77, 10.0, 30.0, 0.1}, false, 2});        // unknown anchor
    first.flushJournal(true);
    EXPECT_GT(first.graph().counters().duplicates, cut / 2);
    EXPECT_EQ(first.graph().counters().rejected[static_cast<std::size_t>(fusion::Reject::kNonFinite)], 1u);
    EXPECT_EQ(jw.recordsWritten(), taken)
        << "what the graph took or holds until its keyframes arrive; no duplicate, no rejection";
  }

  // The restart: the journal, and the rest of the events arriving during its solve.
  JournalLoad load;
  JournalWriter jw(path, 1, fp, 100.0, &load);
  ASSERT_FALSE(load.created);
  const std::size_t restored = load.entries.size();
  std::deque<FusionItem> rest;
  for (std::size_t i = cut; i < s.events.size(); ++i) rest.push_back(item(s.events[i], 1));
  const std::size_t n_rest = rest.size();
  Replica again(cfg, s.setups, s.anchors, &jw, quietLog());
  const Replica::Restored r = again.restore(load.entries, load.statuses, [&]() -> std::optional<FusionItem> {
    if (rest.empty()) return std::nullopt;
    FusionItem it = rest.front();
    rest.pop_front();
    return it;
  });
  EXPECT_EQ(r.solve, "canonical");
  EXPECT_EQ(r.arrivals, n_rest) << "everything arrived during the solve";
  EXPECT_EQ(again.finish(false, "every peer complete"), "canonical");
  EXPECT_GT(jw.recordsWritten(), n_rest / 2) << "the arrivals are journalled";
  EXPECT_EQ(again.graph().numActiveTotal(), whole.graph().numActiveTotal());
  const auto a = estimates(again.graph()), b = estimates(whole.graph());
  ASSERT_EQ(a.size(), b.size());
  std::size_t differ = 0;
  for (std::size_t i = 0; i < a.size(); ++i) differ += bitEqual(a[i], b[i]) ? 0 : 1;
  EXPECT_EQ(differ, 0u) << "the canonical solution of the same measurements, bit for bit";

  // A third start holds everything: the first run's records and the arrivals.
  {
    JournalLoad third;
    JournalWriter j3(path, 1, fp, 100.0, &third);
    EXPECT_EQ(third.entries.size(), restored + jw.recordsWritten());
    Replica check(cfg, s.setups, s.anchors, nullptr, quietLog());
    for (const auto& e : third.entries)
      check.apply({std::visit([](const auto& v) { return FusionInput(v); }, e.value), false, e.from});
    EXPECT_EQ(check.graph().numActiveTotal(), whole.graph().numActiveTotal());
  }
  fs::remove_all(dir);
}

TEST(Replica, ARestartAfterTheSwarmLeftKnowsFromItsJournalThatItHoldsEverything) {
  const Scenario s = threeAgents();
  const AgentConfig cfg = agentOne();
  const fs::path dir = fs::temp_directory_path() / "covor_replica_statuses";
  fs::remove_all(dir);
  const std::string path = (dir / "journal.covor").string();
  const std::uint64_t fp = journalFingerprint(1, s.setups, s.anchors, "replica test");
  const auto ann = announcements(s);
  std::optional<Event> own_range;  // an own measurement that only the restart's source produces
  {
    JournalLoad load;
    JournalWriter jw(path, 1, fp, 100.0, &load);
    Replica first(cfg, s.setups, s.anchors, &jw, quietLog());
    for (const auto& e : s.events) {
      if (!own_range && e.kind == Event::Kind::kAnchorRange && e.range.agent == 1) {
        own_range = e;
        continue;
      }
      first.apply(item(e, 1));
    }
    ASSERT_TRUE(own_range);
    first.flushJournal(true);
    const std::uint64_t measurements = jw.recordsWritten();
    PeerStatus st2 = ann.at(2), st3 = ann.at(3);
    st2.done = false;
    first.apply({st2, false, 2});  // not done: its counts still grow, no record
    st2.done = true;
    for (int i = 0; i < 3; ++i) first.apply({st2, false, 2});  // the same status again: one record
    first.apply({st3, false, 3});
    first.ownSourcesEnded();
    st2.complete = st3.complete = true;
    first.apply({st2, false, 2});
    first.apply({st3, false, 3});
    EXPECT_TRUE(first.holdsEverything());
    EXPECT_TRUE(first.peersComplete());
    first.flushJournal(true);
    EXPECT_EQ(jw.recordsWritten(), measurements) << "statuses are no measurements";
    EXPECT_EQ(jw.statusesWritten(), 5u)
        << "each done peer's done status, the own counts when the own sources ended, each peer's complete status";
  }

  // The swarm has left; this agent starts again with its journal.
  const auto restart = [&](Replica& rep) {
    JournalLoad load;
    JournalWriter jw(path, 1, fp, 100.0, &load);
    EXPECT_EQ(load.version, kJournalVersion);
    EXPECT_EQ(load.statuses.size(), 5u);
    rep.restore(load.entries, load.statuses, [] { return std::optional<FusionItem>(); });
  };
  using Lines = std::vector<std::string>;
  {
    Replica again(cfg, s.setups, s.anchors, nullptr, quietLog());
    restart(again);
    EXPECT_TRUE(again.heardBeforeStart(2) && again.heardBeforeStart(3));
    EXPECT_TRUE(again.holdsEverything()) << "the done peers' final counts are the journal's";
    EXPECT_FALSE(again.peersComplete()) << "not before the own sources have ended";
    again.ownSourcesEnded();
    EXPECT_TRUE(again.peersComplete()) << "they said so of what this agent still has";
    EXPECT_TRUE(again.waitingFor().empty());
    EXPECT_TRUE(again.gaps(Replica::Clock::now() + 1h).empty());
  }
  {
    // This start's own source measured one more range: the peers' earlier
    // word does not cover it.
    Replica again(cfg, s.setups, s.anchors, nullptr, quietLog());
    restart(again);
    again.apply(item(*own_range, 1));
    again.ownSourcesEnded();
    EXPECT_TRUE(again.holdsEverything());
    EXPECT_FALSE(again.peersComplete());
    EXPECT_EQ(again.waitingFor(),
              (Lines{"agent 2: has not said it holds everything since this start (before it, it held less of ours)",
                     "agent 3: has not said it holds everything since this start (before it, it held less of ours)"}));
    PeerStatus st2 = ann.at(2);
    st2.complete = true;
    again.apply({st2, false, 2});  // agent 2 is back and says so
    EXPECT_FALSE(again.heardBeforeStart(2));
    EXPECT_EQ(again.waitingFor().size(), 1u);
    PeerStatus st3 = ann.at(3);
    st3.complete = true;
    again.apply({st3, false, 3});
    EXPECT_TRUE(again.peersComplete());
  }
  {
    // A peer's announced keyframe that the journal lacks is named, with where the word came from.
    Replica partial(cfg, s.setups, s.anchors, nullptr, quietLog());
    JournalLoad load;
    JournalWriter jw(path, 1, fp, 100.0, &load);
    std::vector<JournalEntry> fewer;
    bool dropped = false;
    for (const auto& e : load.entries) {
      const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&e.value);
      if (!dropped && kf && kf->agent == 3 && kf->id + 1 == ann.at(3).keyframes) {
        dropped = true;
        continue;
      }
      fewer.push_back(e);
    }
    ASSERT_TRUE(dropped);
    partial.restore(fewer, load.statuses, [] { return std::optional<FusionItem>(); });
    partial.ownSourcesEnded();
    EXPECT_FALSE(partial.holdsEverything());
    EXPECT_EQ(partial.waitingFor(),
              (Lines{"agent 3: 1 announced keyframe not here (its status from before this start)"}));
  }
  fs::remove_all(dir);
}

double unixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Agents 1 and 2 of the three-agent scenario, each with its swarm link, in
// this process on DDS domain `domain`; fast flushes, statuses and liveness,
// so that a test takes seconds. Agent 1 may have a radio budget.
struct TwoLinks {
  /// `dds_extra`: a Cyclone fragment over the loopback configuration.
  explicit TwoLinks(std::uint32_t domain, double radio_kbit_s = 0, const std::string& dds_extra = "",
                    std::shared_ptr<spdlog::logger> log1 = quietLog(), std::uint64_t setup = 0,
                    double peer_silence_s = 0.5)
      : c1(fast(1, radio_kbit_s, peer_silence_s)),
        c2(fast(2, 0, peer_silence_s)),
        p1(domain, net::loopbackConfig() + (dds_extra.empty() ? "" : "," + dds_extra)),
        p2(domain, net::loopbackConfig()),
        a1(p1, c1, s.setups, l1, unixNow, std::move(log1), setup),
        a2(p2, c2, s.setups, l2, unixNow, quietLog(), setup) {}
  static AgentConfig fast(fusion::AgentId id, double radio_kbit_s, double peer_silence_s = 0.5) {
    AgentConfig c = agentOne();
    c.agent_id = id;
    c.radio_kbit_s = radio_kbit_s;
    c.flush_period_s = 0.01;
    c.status_period_s = 0.05;
    c.peer_silence_s = peer_silence_s;
    return c;
  }
  /// Flushes and receives on both (agent 1 done, neither complete) until
  /// `until` holds or `limit` has passed; whether it holds.
  bool pump(const std::function<void(FusionItem)>& sink1, const std::function<void(FusionItem)>& sink2,
            const std::function<bool()>& until, std::chrono::seconds limit) {
    const auto end = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < end && !until()) {
      a1.flushIfDue({true, false});
      a2.flushIfDue({false, false});
      a1.receive(0.01, sink1);
      a2.receive(0.01, sink2);
    }
    return until();
  }
  const Scenario s = threeAgents();
  AgentConfig c1, c2;
  net::Participant p1, p2;
  LinkLedger l1, l2;
  SwarmLink a1, a2;
};

TEST(SwarmLink, PublishesEachKeyOnceAnnouncesItAndServesRepairs) {
  TwoLinks w(128);
  const Scenario& s = w.s;
  SwarmLink &a1 = w.a1, &a2 = w.a2;
  LinkLedger &l1 = w.l1, &l2 = w.l2;
  // Agent 1 publishes what it measured, every key twice (a restart's journal, then its source).
  std::uint32_t n_kf = 0, n_ir = 0, n_ar = 0;
  for (int pass = 0; pass < 2; ++pass)
    for (const auto& e : s.events) {
      const FusionItem it = item(e, 1);
      if (!it.own) continue;
      if (pass == 0) {
        n_kf += e.kind == Event::Kind::kKeyframe ? 1 : 0;
        n_ir += e.kind == Event::Kind::kInterRange ? 1 : 0;
        n_ar += e.kind == Event::Kind::kAnchorRange ? 1 : 0;
      }
      std::visit(
          [&](const auto& v) {
            if constexpr (!std::is_same_v<std::decay_t<decltype(v)>, PeerStatus>) a1.publish(v);
          },
          it.value);
    }
  ASSERT_GT(n_kf, 20u);
  ASSERT_GT(n_ir, 0u);
  std::map<std::uint32_t, int> kf_seen;  // at agent 2, by id
  std::size_t ranges_seen = 0;
  std::optional<PeerStatus> last1;
  const auto sink2 = [&](FusionItem it) {
    if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&it.value)) {
      EXPECT_EQ(it.from, 1u);
      EXPECT_FALSE(it.own);
      ++kf_seen[kf->id];
    } else if (const auto* st = std::get_if<PeerStatus>(&it.value)) {
      last1 = *st;
    } else {
      ++ranges_seen;
    }
  };
  const auto sink1 = [&](FusionItem it) { EXPECT_TRUE(std::holds_alternative<PeerStatus>(it.value)); };
  const auto pump = [&](const std::function<bool()>& until, std::chrono::seconds limit = 20s) {
    return w.pump(sink1, sink2, until, limit);
  };
  ASSERT_TRUE(pump([&] {
    return kf_seen.size() == n_kf && ranges_seen == n_ir + n_ar && last1 && last1->keyframes == n_kf &&
           l1.snapshot().clocks.count(2) && l2.snapshot().clocks.count(1);
  })) << kf_seen.size() << " of " << n_kf << " keyframes, " << ranges_seen << " ranges";
  for (const auto& [id, n] : kf_seen) EXPECT_EQ(n, 1) << "keyframe " << id << " went out once";
  EXPECT_EQ(last1->inter_ranges, n_ir);
  EXPECT_EQ(last1->anchor_ranges, n_ar);
  EXPECT_TRUE(last1->done);
  EXPECT_FALSE(last1->complete);
  const auto t1 = l1.snapshot();
  EXPECT_EQ(t1.published_keyframes, n_kf);
  EXPECT_EQ(t1.topics.at("keyframes").samples_out, n_kf);
  EXPECT_EQ(t1.topics.at("keyframes").bytes_out, n_kf * net::kKeyframeCdrBytes);
  // One host, one clock: each offset is within its uncertainty.
  const auto t2 = l2.snapshot();
  for (const net::ClockEstimate* t : {&t1.clocks.at(2), &t2.clocks.at(1)}) {
    std::printf("clock offset %+.3f ms +- %.3f ms\n", t->offset_s * 1e3, t->uncertainty_s * 1e3);
    EXPECT_LE(std::abs(t->offset_s), t->uncertainty_s + 1e-6);
  }
  // Agent 3 of the scenario does not run: out of reach, never heard; agent 2 is heard.
  ASSERT_TRUE(pump([&] { return l1.snapshot().links.at(3).lost; }));
  for (const auto& t : {l1.snapshot(), l2.snapshot()}) {
    EXPECT_FALSE(t.links.at(3).silent_s);
    EXPECT_EQ(t.links.at(3).outages, 0u);  // never heard is not an outage
  }
  const auto heard2 = l1.snapshot().links.at(2);
  ASSERT_TRUE(heard2.silent_s);
  EXPECT_LT(*heard2.silent_s, 0.5);
  EXPECT_FALSE(heard2.lost);
  EXPECT_FALSE(l2.snapshot().links.at(1).lost);

  // Agent 2 lost keyframes 3..5 (say): agent 1 sends them again on request.
  kf_seen.clear();
  a2.requestRepair({1, 3, 5});
  ASSERT_TRUE(pump([&] { return kf_seen.size() == 3; }));
  EXPECT_EQ(kf_seen.begin()->first, 3u);
  EXPECT_EQ(kf_seen.rbegin()->first, 5u);
  EXPECT_EQ(l1.snapshot().topics.at("repair").samples_in, 1u);
  EXPECT_EQ(l1.snapshot().repairs_new, 1u);
  // The same request again (agent 2 did not hear the answer, say) is served,
  // but is not new: it is no progress for agent 1's linger. Another one is.
  a2.requestRepair({1, 3, 5});
  ASSERT_TRUE(pump([&] { return l1.snapshot().topics.at("repair").samples_in == 2; }));
  EXPECT_EQ(l1.snapshot().repairs_new, 1u);
  a2.requestRepair({1, 4, 5});
  ASSERT_TRUE(pump([&] { return l1.snapshot().topics.at("repair").samples_in == 3; }));
  EXPECT_EQ(l1.snapshot().repairs_new, 2u);
  // A request of an agent that is not in the swarm is counted as malformed,
  // not served, and no progress.
  kf_seen.clear();
  const auto malformed = l1.snapshot().malformed;
  net::Topic t_repair(w.p2, &covor_msg_RepairRequestMsg_desc, net::kRepairTopic);
  net::Writer stranger(w.p2, t_repair, net::Qos());
  covor_msg_RepairRequestMsg rq{};
  rq.requester = 9;
  rq.target = 1;
  rq.from_id = 0;
  rq.to_id = 2;
  ASSERT_TRUE(stranger.write(&rq));
  stranger.flush();
  ASSERT_TRUE(pump([&] { return l1.snapshot().topics.at("repair").samples_in == 4; }));
  pump([&] { return !kf_seen.empty(); }, 1s);
  EXPECT_TRUE(kf_seen.empty());
  EXPECT_EQ(l1.snapshot().malformed, malformed + 1);
  EXPECT_EQ(l1.snapshot().repairs_new, 2u);
  // A repair asked of another agent is not served by agent 1.
  kf_seen.clear();
  a2.requestRepair({3, 0, 10});
  pump([&] { return !kf_seen.empty(); }, 1s);
  EXPECT_TRUE(kf_seen.empty());
  // Leaving, agent 1 says at once that it is complete.
  a1.leave({true, true});
  ASSERT_TRUE(pump([&] { return last1 && last1->complete; }));
}

TEST(SwarmLink, APeerThatStopsHearingUsIsFoundOneWayAndAgainWhenItHears) {
  TwoLinks w(198);
  const auto none = [](FusionItem) {};
  const auto pump = [&](const std::function<bool()>& until) { return w.pump(none, none, until, 20s); };
  // Both hear each other, and each answers the other's statuses.
  ASSERT_TRUE(pump([&] { return w.l1.snapshot().clocks.count(2) && w.l2.snapshot().clocks.count(1); }));
  for (const auto& [l, peer] : {std::pair{&w.l1, 2}, std::pair{&w.l2, 1}}) {
    const auto link = l->snapshot().links.at(static_cast<fusion::AgentId>(peer));
    EXPECT_TRUE(link.hears_us);
    EXPECT_EQ(link.one_way_spells, 0u);
  }
  // Agent 2's statuses no longer reach agent 1 (DDS refuses their writes):
  // agent 1 hears nothing of agent 2 (its only samples), and agent 2 still
  // hears agent 1, whose statuses answer none of its own after 0.5 s
  // (peer_silence_s; statuses every 0.05 s).
  const auto start = std::chrono::steady_clock::now();
  {
    RefuseWrites drop(net::kStatusTopic, 2);
    ASSERT_TRUE(pump([&] { return !w.l2.snapshot().links.at(1).hears_us; }));
    const double found_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("agent 2 found agent 1 one-way after %.2f s (%u statuses of agent 2 refused)\n", found_s,
                g_refused_writes.load());
    EXPECT_GT(g_refused_writes.load(), 5u);
    const auto l2 = w.l2.snapshot().links.at(1);
    EXPECT_FALSE(l2.lost);  // heard all along
    EXPECT_EQ(l2.one_way_spells, 1u);
    ASSERT_TRUE(pump([&] { return w.l1.snapshot().links.at(2).lost; }));
    EXPECT_EQ(w.l1.snapshot().links.at(2).one_way_spells, 0u);  // out of reach: no status shows anything
    // Agent 3 of the scenario never runs: never heard, never judged.
    EXPECT_EQ(w.l2.snapshot().links.at(3).one_way_spells, 0u);
  }
  // The statuses go again: agent 1 hears agent 2 and answers it.
  ASSERT_TRUE(pump([&] { return w.l2.snapshot().links.at(1).hears_us && !w.l1.snapshot().links.at(2).lost; }));
  EXPECT_EQ(w.l2.snapshot().links.at(1).one_way_spells, 1u);
  EXPECT_EQ(w.l1.snapshot().links.at(2).outages, 1u);
}

TEST(SwarmLink, ALeaveEndsOnceEveryPeerThatHearsUsAnsweredTheLastStatus) {
  // A reader that never acknowledges (dds_wait_for_acks waits out its
  // timeout, as with a dead robot's readers within the DDS lease): the leave
  // must end once agent 2 has answered the last status, not after 15 s.
  {
    TwoLinks w(200);
    ASSERT_TRUE(w.pump([](FusionItem) {}, [](FusionItem) {},
                       [&] {
                         const auto t = w.l1.snapshot();
                         return t.clocks.count(2) && t.links.count(3) && t.links.at(3).lost;
                       },
                       20s));
    std::atomic<bool> leaving{true};
    std::atomic<bool> complete_seen{false};
    std::thread agent2([&] {  // agent 2 goes on, answering agent 1's statuses
      while (leaving.load()) {
        w.a2.flushIfDue({false, false});
        w.a2.receive(0.01, [&](FusionItem it) {
          if (const auto* st = std::get_if<PeerStatus>(&it.value); st && st->complete) complete_seen = true;
        });
      }
    });
    g_acks_never = true;
    const auto t0 = std::chrono::steady_clock::now();
    w.a1.leave({true, true}, SwarmLink::kLeaveAckWaitEndS);
    const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    g_acks_never = false;
    std::this_thread::sleep_for(200ms);  // what agent 2 still had in flight
    leaving = false;
    agent2.join();
    std::printf("the leave took %.2f s (a reader that never acknowledges; statuses every 0.05 s)\n", took);
    EXPECT_TRUE(complete_seen.load());  // agent 2 has the last status, which says complete
    EXPECT_LT(took, 0.5 * SwarmLink::kLeaveAckWaitEndS);
  }
  // When agent 2 does not hear agent 1 either (agent 1's statuses reach
  // nobody; agent 3 never ran), there is nothing to wait for.
  TwoLinks alone(201);
  g_acks_never = true;
  RefuseWrites drop(net::kStatusTopic, 1);
  ASSERT_TRUE(alone.pump([](FusionItem) {}, [](FusionItem) {}, [&] {
    const auto l = alone.l1.snapshot().links;
    return l.count(3) && l.at(3).lost && l.count(2) && l.at(2).silent_s && !l.at(2).hears_us;
  }, 20s));
  const auto t1 = std::chrono::steady_clock::now();
  alone.a1.leave({true, true}, SwarmLink::kLeaveAckWaitEndS);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  g_acks_never = false;
  std::printf("with no peer that hears us, the leave took %.3f s\n", took);
  EXPECT_LT(took, 0.5 * SwarmLink::kLeaveAckWaitEndS);
}

// A peer that left just before us answered our statuses until it went, and
// answers none of ours any more: it has our last word (done, complete, the
// same counts), so the leave does not wait for it to fall silent. Before
// 0.2.12 it waited for an answer to the very last status, i.e. until the
// peer was silent for peer_silence_s (docs/messages.md, "The leave's wait").
// Domain 207.
TEST(SwarmLink, ALeaveDoesNotWaitForAPeerThatHasOurLastWordAndLeft) {
  constexpr std::uint32_t kDomain = 207;
  std::printf("DDS domain %u\n", kDomain);
  TwoLinks w(kDomain, 0, "", quietLog(), 0, /*peer_silence_s=*/8.0);
  const auto none = [](FusionItem) {};
  // Both done and complete, until agent 2 has answered agent 1's word.
  const auto end = std::chrono::steady_clock::now() + 20s;
  while (std::chrono::steady_clock::now() < end && !w.l1.snapshot().clocks.count(2)) {
    w.a1.flushIfDue({true, true});
    w.a2.flushIfDue({true, true});
    w.a1.receive(0.01, none);
    w.a2.receive(0.01, none);
  }
  ASSERT_TRUE(w.l1.snapshot().clocks.count(2)) << "agent 2 answered agent 1's statuses";
  // Agent 2 has gone quiet (it left; its readers stay matched, as a process
  // that is gone stays matched until the DDS lease ends).
  g_acks_never = true;
  const auto t0 = std::chrono::steady_clock::now();
  w.a1.leave({true, true}, SwarmLink::kLeaveAckWaitEndS);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  g_acks_never = false;
  std::printf("the leave took %.3f s (peer_silence_s 8 s, ack wait %.0f s)\n", took, SwarmLink::kLeaveAckWaitEndS);
  EXPECT_LT(took, 1.0);
  // A word agent 2 has not answered yet is still waited for.
  g_acks_never = true;
  const auto t1 = std::chrono::steady_clock::now();
  w.a1.leave({true, false}, 2.0);  // another word: not complete
  const double took2 = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  g_acks_never = false;
  std::printf("with a new word that nobody answers, the leave took %.3f s (its limit 2 s)\n", took2);
  EXPECT_GE(took2, 1.9);
}

// A restarted agent hears its peers answer the last status of its run before
// (each peer answers a status until it hears a newer one): no clock exchange,
// whose round trip would span the restart, and no sign that the peer hears
// the new run. Before, the first exchanges of a restarted agent could take
// those, and give an offset of seconds within seconds (domain 206).
TEST(SwarmLink, AnAnswerToAStatusOfTheRunBeforeARestartIsNoClockExchange) {
  constexpr std::uint32_t kDomain = 206;
  std::printf("DDS domain %u\n", kDomain);
  TwoLinks w(kDomain);
  const auto none = [](FusionItem) {};
  ASSERT_TRUE(w.pump(none, none, [&] { return w.l1.snapshot().clocks.count(2) && w.l2.snapshot().clocks.count(1); },
                     20s));
  // The new run of agent 2 listens while the old one still sends: agent 1's
  // statuses answer the old run's, which the new run never sent.
  net::Participant p2b(kDomain, net::loopbackConfig());
  LinkLedger l2b;
  SwarmLink a2b(p2b, w.c2, w.s.setups, l2b, unixNow, quietLog(), 0);
  const auto end = std::chrono::steady_clock::now() + 20s;
  while (std::chrono::steady_clock::now() < end && l2b.snapshot().clock_not_ours < 3) {
    w.a1.flushIfDue({false, false});
    w.a2.flushIfDue({false, false});
    w.a1.receive(0.01, none);
    w.a2.receive(0.01, none);
    a2b.receive(0.01, none);
  }
  const auto heard = l2b.snapshot();
  std::printf("the new run took %llu answers as not to its statuses\n",
              static_cast<unsigned long long>(heard.clock_not_ours));
  ASSERT_GE(heard.clock_not_ours, 3u);
  EXPECT_EQ(heard.clocks.count(1), 0u) << "an answer to the old run's status is no exchange";
  EXPECT_EQ(heard.clock_rejected, 0u);
  // The old run has ended; the new one sends its statuses, and agent 1
  // answers them: exchanges of its own, with the loopback's round trips.
  const auto end2 = std::chrono::steady_clock::now() + 20s;
  while (std::chrono::steady_clock::now() < end2 &&
         !(l2b.snapshot().clocks.count(1) && l2b.snapshot().clocks.at(1).exchanges >= 3)) {
    w.a1.flushIfDue({false, false});
    a2b.flushIfDue({false, false});
    w.a1.receive(0.01, none);
    a2b.receive(0.01, none);
  }
  const auto now = l2b.snapshot();
  ASSERT_TRUE(now.clocks.count(1));
  const auto& c = now.clocks.at(1);
  std::printf("the new run: agent 1's clock %+.3f ms +- %.3f ms (%zu exchanges)\n", c.offset_s * 1e3,
              c.uncertainty_s * 1e3, c.exchanges);
  EXPECT_GE(c.exchanges, 3u);
  EXPECT_LE(std::abs(c.offset_s), c.uncertainty_s + 1e-6);
  EXPECT_LT(c.longest_round_trip_s, 1.0) << "no round trip that spans the restart";
}

TEST(SwarmLink, ARadioBudgetHoldsTheOwnSamplesBackInOrderAndLosesNone) {
  // 64 kbit/s: 4000 B/s for the own samples; on the loopback's unicast each
  // sample goes to both peers of the three-agent swarm (2 copies).
  TwoLinks w(130, 64);
  const Scenario& s = w.s;
  SwarmLink &a1 = w.a1, &a2 = w.a2;
  LinkLedger& l1 = w.l1;
  const double rate = 64e3 / 8 * net::kRadioShare;
  double cost = 0;  // on the radio, of all the own samples
  std::uint32_t n_kf = 0, n_rg = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (const auto& e : s.events) {
    const FusionItem it = item(e, 1);
    if (!it.own) continue;
    std::visit(
        [&](const auto& v) {
          using T = std::decay_t<decltype(v)>;
          if constexpr (std::is_same_v<T, fusion::KeyframeMeasurement>) {
            ++n_kf;
            cost += net::sampleWireBytes(net::kKeyframeCdrBytes, 2);
          } else if constexpr (!std::is_same_v<T, PeerStatus>) {
            ++n_rg;
            cost += net::sampleWireBytes(net::kInterRangeCdrBytes, 2);
          }
          if constexpr (!std::is_same_v<T, PeerStatus>) a1.publish(v);
        },
        it.value);
  }
  std::printf("%u keyframes and %u ranges, %.0f B on the radio at %.0f B/s\n", n_kf, n_rg, cost, rate);
  ASSERT_GT(cost, 3 * rate);
  // At once only the burst (1 s of the budget) went out; the rest waits.
  std::this_thread::sleep_for(20ms);  // flush_period_s
  a1.flushIfDue({true, false});
  const auto first = l1.snapshot();
  EXPECT_LE(first.published_keyframes * net::sampleWireBytes(net::kKeyframeCdrBytes, 2) +
                (first.published_inter + first.published_anchor) * net::sampleWireBytes(net::kInterRangeCdrBytes, 2),
            rate * 1.1 + 400);
  EXPECT_GT(first.radio.waiting, 0u);
  EXPECT_EQ(first.radio.waiting + first.published_keyframes + first.published_inter + first.published_anchor,
            n_kf + n_rg);
  EXPECT_DOUBLE_EQ(first.radio.budget_kbit_s, 64);

  std::map<std::uint32_t, int> kf_seen;
  std::size_t ranges_seen = 0;
  std::optional<PeerStatus> last1;
  const auto sink2 = [&](FusionItem it) {
    if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&it.value)) {
      ++kf_seen[kf->id];
    } else if (const auto* st = std::get_if<PeerStatus>(&it.value)) {
      last1 = *st;
    } else {
      ++ranges_seen;
    }
  };
  const auto sink1 = [&](FusionItem) {};
  const auto pump = [&](const std::function<bool()>& until, std::chrono::seconds limit = 40s) {
    return w.pump(sink1, sink2, until, limit);
  };
  ASSERT_TRUE(pump([&] { return kf_seen.size() == n_kf && ranges_seen == n_rg && last1 && last1->done; }))
      << kf_seen.size() << " of " << n_kf << " keyframes, " << ranges_seen << " of " << n_rg << " ranges";
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("all arrived after %.2f s (the budget allows no less than %.2f s)\n", took, (cost - rate) / rate);
  // The bucket cannot let more out than its burst plus its rate.
  EXPECT_GE(took, (cost - rate) / rate - 0.05);
  for (const auto& [id, n] : kf_seen) EXPECT_EQ(n, 1) << "keyframe " << id << " went out once";
  EXPECT_EQ(last1->keyframes, n_kf);
  const auto done = l1.snapshot();
  EXPECT_EQ(done.radio.waiting, 0u);
  EXPECT_GT(done.radio.waited, 0u);
  EXPECT_GT(done.radio.longest_wait_s, 0.5);
  EXPECT_EQ(done.topics.at("keyframes").write_failures, 0u);  // waiting for the budget is no failure

  // A repair of 30 keyframes (more than one burst) goes out as the budget
  // allows, all of it.
  kf_seen.clear();
  a2.requestRepair({1, 0, 29});
  ASSERT_TRUE(pump([&] { return kf_seen.size() == 30; })) << kf_seen.size() << " of 30 sent again";
  EXPECT_EQ(l1.snapshot().topics.at("keyframes").samples_out, n_kf + 30);
  EXPECT_EQ(l1.snapshot().radio.waiting_repairs, 0u);
}

/// Agent 1's first `n_kf` keyframes and `n_ranges` inter-agent ranges of the
/// scenario (the ranges as the link publishes them).
void agentOnesFirst(const Scenario& s, std::size_t n_kf, std::size_t n_ranges,
                    std::vector<fusion::KeyframeMeasurement>& kfs,
                    std::vector<fusion::InterRangeMeasurement>& ranges) {
  for (const auto& e : s.events) {
    if (e.kind == Event::Kind::kKeyframe && e.kf.agent == 1 && kfs.size() < n_kf) kfs.push_back(e.kf);
    if (e.kind == Event::Kind::kInterRange && e.range.agent == 1 && ranges.size() < n_ranges)
      ranges.push_back(std::get<fusion::InterRangeMeasurement>(item(e, 1).value));
  }
}

TEST(SwarmLink, AWriteThatDdsRefusesIsCountedTriedAgainAndHoldsBackWhatFollows) {
  // Cyclone refuses a sample larger than Internal/MaxSampleSize: at 80 B a
  // keyframe (about 100 B) is refused, a range (25 B) and a status (48 B with its one answer)
  // are not. (A reliable KEEP_LAST writer never blocks for a slow reader:
  // Cyclone does not throttle such writers, so a refusal has other causes.)
  TwoLinks w(132, 0,
             "<CycloneDDS><Domain id=\"any\"><Internal><MaxSampleSize>80 B</MaxSampleSize></Internal></Domain>"
             "</CycloneDDS>");
  const Scenario& s = w.s;
  SwarmLink& a1 = w.a1;
  LinkLedger& l1 = w.l1;
  std::vector<fusion::KeyframeMeasurement> kfs;
  std::vector<fusion::InterRangeMeasurement> ranges;
  agentOnesFirst(s, 1, 2, kfs, ranges);
  ASSERT_EQ(kfs.size(), 1u);
  ASSERT_EQ(ranges.size(), 2u);
  const fusion::KeyframeMeasurement* kf = &kfs[0];
  std::size_t ranges_in = 0, kf_in = 0;
  std::optional<PeerStatus> last1;
  const auto sink2 = [&](FusionItem it) {
    if (std::holds_alternative<fusion::KeyframeMeasurement>(it.value)) ++kf_in;
    if (std::holds_alternative<fusion::InterRangeMeasurement>(it.value)) ++ranges_in;
    if (const auto* st = std::get_if<PeerStatus>(&it.value)) last1 = *st;
  };
  const auto sink1 = [&](FusionItem) {};
  a1.publish(ranges[0]);  // goes out
  a1.publish(*kf);        // refused
  a1.publish(ranges[1]);  // waits behind it: the own samples keep their order
  EXPECT_EQ(l1.snapshot().topics["keyframes"].write_failures, 1u);
  ASSERT_TRUE(w.pump(sink1, sink2, [&] { return last1 && ranges_in >= 1; }, 20s)) << "nothing arrived";
  w.pump(sink1, sink2, [] { return false; }, 1s);  // 100 flushes
  auto l = l1.snapshot();
  const std::uint64_t refused = l.topics["keyframes"].write_failures;
  std::printf("%llu writes of the keyframe refused in 1 s\n", static_cast<unsigned long long>(refused));
  EXPECT_GT(refused, 10u) << "tried again at each flush (every 10 ms here)";
  EXPECT_EQ(l.topics["keyframes"].samples_out, 0u);
  EXPECT_EQ(l.radio.waiting, 2u) << "the keyframe and the range after it wait; nothing is dropped";
  EXPECT_EQ(l.published_keyframes, 0u);
  EXPECT_EQ(l.published_inter, 1u);
  EXPECT_EQ(ranges_in, 1u) << "the second range waits behind the refused keyframe";
  EXPECT_EQ(kf_in, 0u);
  ASSERT_TRUE(last1);
  EXPECT_EQ(last1->agent, 1u);
  EXPECT_FALSE(last1->done) << "agent 1 is not done while a refused write waits";
  EXPECT_EQ(last1->keyframes, 0u) << "the status announces what went out only";
  EXPECT_EQ(last1->inter_ranges, 1u);
}

TEST(SwarmLink, WhenDdsTakesWritesAgainWhatWaitedGoesOutInOrderAndTheAgentIsDone) {
  // DDS refuses agent 1's keyframe writes for a while (the dds_write shim
  // above), then takes them again. The keyframes and the range behind them
  // must go out, once each and in order, the status must announce them and
  // say done, and the log must say when the writes went out again.
  auto ring = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(64);
  TwoLinks w(192, 0, "", std::make_shared<spdlog::logger>("a1", ring));
  const Scenario& s = w.s;
  std::vector<fusion::KeyframeMeasurement> kfs;
  std::vector<fusion::InterRangeMeasurement> ranges;
  agentOnesFirst(s, 2, 2, kfs, ranges);
  ASSERT_EQ(kfs.size(), 2u);
  ASSERT_EQ(ranges.size(), 2u);
  std::vector<fusion::KeyframeId> kf_ids_in;
  std::size_t ranges_in = 0;
  std::optional<PeerStatus> last1;
  const auto sink2 = [&](FusionItem it) {
    if (const auto* k = std::get_if<fusion::KeyframeMeasurement>(&it.value)) kf_ids_in.push_back(k->id);
    if (std::holds_alternative<fusion::InterRangeMeasurement>(it.value)) ++ranges_in;
    if (const auto* st = std::get_if<PeerStatus>(&it.value)) last1 = *st;
  };
  const auto sink1 = [&](FusionItem) {};
  RefuseWrites refusing(net::kKeyframeTopic);
  w.a1.publish(ranges[0]);  // goes out
  w.a1.publish(kfs[0]);     // refused
  w.a1.publish(ranges[1]);  // waits behind it
  w.a1.publish(kfs[1]);     // and so does this
  ASSERT_TRUE(w.pump(sink1, sink2, [&] { return last1 && ranges_in >= 1; }, 20s)) << "nothing arrived";
  w.pump(sink1, sink2, [] { return false; }, 1s);
  const unsigned refused = g_refused_writes.load();
  auto l = w.l1.snapshot();
  EXPECT_GT(refused, 10u) << "tried again at each flush";
  EXPECT_EQ(l.radio.waiting, 3u);
  EXPECT_TRUE(kf_ids_in.empty());
  EXPECT_EQ(ranges_in, 1u);
  ASSERT_TRUE(last1);
  EXPECT_FALSE(last1->done);
  refusing.end();  // DDS takes them again
  const bool all = w.pump(sink1, sink2, [&] {
    return kf_ids_in.size() >= 2 && ranges_in >= 2 && last1 && last1->done && last1->keyframes == 2;
  }, 20s);
  w.pump(sink1, sink2, [] { return false; }, 1s);  // and nothing more comes
  l = w.l1.snapshot();
  std::printf("%u keyframe writes refused, then %zu keyframes and %zu ranges arrived; waiting %zu\n", refused,
              kf_ids_in.size(), ranges_in, l.radio.waiting);
  ASSERT_TRUE(all) << kf_ids_in.size() << " keyframes, " << ranges_in << " ranges";
  EXPECT_EQ(kf_ids_in, (std::vector<fusion::KeyframeId>{kfs[0].id, kfs[1].id})) << "once each, in order";
  EXPECT_EQ(ranges_in, 2u);
  EXPECT_EQ(l.radio.waiting, 0u);
  EXPECT_EQ(l.published_keyframes, 2u);
  EXPECT_EQ(l.published_inter, 2u);
  EXPECT_EQ(l.topics["keyframes"].samples_out, 2u);
  EXPECT_EQ(l.topics["keyframes"].write_failures, refused);
  EXPECT_EQ(last1->inter_ranges, 2u);
  bool said_refused = false, said_again = false;
  for (const auto& line : ring->last_formatted()) {
    said_refused |= line.find("DDS refused a write on covor_keyframes") != std::string::npos;
    said_again |= line.find("writes on covor_keyframes go out again, after") != std::string::npos;
  }
  EXPECT_TRUE(said_refused) << "the refusal is logged";
  EXPECT_TRUE(said_again) << "and so is its end";
}

TEST(SwarmLink, TheSetUpFingerprintsPartsSayWhichPartDiffers) {
  const Scenario s3 = threeAgents();
  const std::string fusion = fusionSettings(agentOne());
  const SetupParts base = setupParts(s3.setups, s3.anchors, 1.0, fusion);
  EXPECT_EQ(swarmFingerprint(base), swarmFingerprint(s3.setups, s3.anchors, 1.0, fusion));
  EXPECT_TRUE(differingParts(base, base).empty());
  auto looser = s3.anchors;
  looser.at(0).cov_p *= 4.0;  // the anchor's position known to 2 cm instead of 1: the ranges weigh otherwise
  auto moved_antenna = s3.setups;
  moved_antenna.at(1).l_C_ant.y() += 0.1;
  auto correlated = s3.setups;  // a prior with an off-diagonal term
  correlated.at(0).info_prior(0, 4) = correlated.at(0).info_prior(4, 0) = 1.0;
  AgentConfig wider;
  wider.solver.window += 1;
  const std::vector<std::pair<SetupParts, std::vector<std::string>>> cases = {
      {setupParts(s3.setups, looser, 1.0, fusion), {"anchors"}},
      {setupParts(moved_antenna, s3.anchors, 1.0, fusion), {"agents"}},
      {setupParts(correlated, s3.anchors, 1.0, fusion), {"agents"}},
      {setupParts(s3.setups, s3.anchors, 2.0, fusion), {"rate"}},
      {setupParts(s3.setups, s3.anchors, 1.0, fusionSettings(wider)), {"fusion settings"}},
      {setupParts(moved_antenna, looser, 2.0, fusion), {"agents", "anchors", "rate"}},
  };
  for (const auto& [parts, differ] : cases) {
    EXPECT_EQ(differingParts(base, parts), differ);
    EXPECT_NE(swarmFingerprint(parts), swarmFingerprint(base)) << "the whole differs with any part";
  }
}

TEST(SwarmLink, SaysWhichVersionEachPeerRunsAndWhenItsProtocolOrSetUpDiffers) {
  // Agent 2 runs this CoVOR with the same swarm set-up. "Agent 3" first says
  // it has another set-up (its replica would not agree), then that it speaks
  // another swarm protocol (this one could not read its other messages).
  auto ring = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(64);
  const Scenario s3 = threeAgents();
  const AgentConfig defaults = agentOne();
  const std::string fusion = fusionSettings(defaults);
  const std::uint64_t setup = swarmFingerprint(s3.setups, s3.anchors, 1.0, fusion);
  EXPECT_NE(setup, swarmFingerprint(s3.setups, s3.anchors, 2.0, fusion)) << "the rate is part of it";
  auto moved = s3.anchors;
  moved.at(0).p_G_anc.x() += 0.5;
  EXPECT_NE(setup, swarmFingerprint(s3.setups, moved, 1.0, fusion)) << "so are the anchors";
  AgentConfig wider;
  wider.solver.window += 1;
  EXPECT_NE(setup, swarmFingerprint(s3.setups, s3.anchors, 1.0, fusionSettings(wider))) << "and the fusion's settings";
  AgentConfig other_robot = TwoLinks::fast(2, 0);
  other_robot.output_dir = "/elsewhere";
  EXPECT_EQ(setup, swarmFingerprint(s3.setups, s3.anchors, 1.0, fusionSettings(other_robot)))
      << "but not what is the robot's own";
  TwoLinks w(133, 0, "", std::make_shared<spdlog::logger>("a1.net", ring), setup);
  net::Topic t_hello(w.p2, &covor_msg_HelloMsg_desc, net::kHelloTopic);
  net::Writer other(w.p2, t_hello, net::Qos());
  const auto none = [](FusionItem) {};
  const auto errors = [&] {
    std::string e;
    for (const auto& line : ring->last_formatted())
      if (line.find("[error]") != std::string::npos) e += line;
    return e;
  };
  covor_msg_HelloMsg h = net::helloMsg(3, "0.1.0", setup ^ 1);
  ASSERT_TRUE(other.write(&h));
  other.flush();
  ASSERT_TRUE(w.pump(none, none, [&] {
    const auto h1 = w.l1.snapshot().hellos, h2 = w.l2.snapshot().hellos;
    return h1.count(2) && h1.count(3) && h2.count(1);
  }, 20s)) << "the hellos did not arrive";
  auto h1 = w.l1.snapshot().hellos;
  EXPECT_EQ(h1.at(2).protocol, net::kSwarmProtocol);
  EXPECT_EQ(h1.at(2).version, COVOR_VERSION);
  EXPECT_TRUE(h1.at(2).setup_matches);
  EXPECT_EQ(w.l2.snapshot().hellos.at(1).version, COVOR_VERSION);
  EXPECT_FALSE(h1.at(3).setup_matches);
  EXPECT_EQ(h1.at(3).setup, setup ^ 1);
  EXPECT_NE(errors().find("agent 3: its swarm set-up differs from this agent's"), std::string::npos) << errors();
  EXPECT_FALSE(w.l1.snapshot().hellos.count(1)) << "its own hello is not a peer's";

  h = net::helloMsg(3, "9.9.9\n\x01.rc", 0);
  h.protocol = static_cast<std::uint16_t>(net::kSwarmProtocol + 1);
  ASSERT_TRUE(other.write(&h));
  other.flush();
  ASSERT_TRUE(w.pump(none, none, [&] { return w.l1.snapshot().hellos.at(3).protocol != net::kSwarmProtocol; }, 20s));
  h1 = w.l1.snapshot().hellos;
  EXPECT_EQ(h1.at(3).protocol, net::kSwarmProtocol + 1);
  EXPECT_EQ(h1.at(3).version, "9.9.9??.rc") << "unprintable characters are not logged as they came";
  EXPECT_NE(errors().find("agent 3: runs CoVOR 9.9.9??.rc, which speaks swarm protocol " +
                          std::to_string(net::kSwarmProtocol + 1)),
            std::string::npos)
      << errors();
  EXPECT_EQ(errors().find("agent 2"), std::string::npos) << "agent 2 speaks this protocol, with this set-up";
  // The hello is kept for late joiners (transient-local): a link that starts
  // now still learns what agent 3 runs, and says so once.
  LinkLedger l3;
  AgentConfig c3 = TwoLinks::fast(3, 0);
  SwarmLink late(w.p2, c3, w.s.setups, l3, unixNow, quietLog());
  const auto end = std::chrono::steady_clock::now() + 10s;
  while (std::chrono::steady_clock::now() < end && !l3.snapshot().hellos.count(1)) late.receive(0.05, none);
  EXPECT_EQ(l3.snapshot().hellos.count(1), 1u) << "a late joiner gets agent 1's hello";
}

// The sections of status.json (agent/status_json.h), from the stages' state.
TEST(StatusJson, NamesOnlyTheReasonsThatRejectedAndEveryAgentsKeyframes) {
  const Scenario s = threeAgents();
  Replica rep(agentOne(), s.setups, s.anchors, nullptr, quietLog());
  std::size_t kf2 = 0;
  for (const auto& e : s.events) {
    rep.apply(item(e, 1));
    kf2 += e.kind == Event::Kind::kKeyframe && e.kf.agent == 2;
  }
  fusion::InterRangeMeasurement nan{1, 2, 1.0, std::numeric_limits<double>::quiet_NaN(), 0.1};
  rep.apply({nan, false, 1});
  const auto counters = countersJson(rep.graph());
  ASSERT_EQ(counters.at("rejected").size(), 1u) << counters.dump();
  EXPECT_EQ(counters.at("rejected").begin().value(), 1);
  EXPECT_EQ(counters.at("keyframes"), rep.graph().counters().keyframes);
  const auto kfs = keyframesJson(rep.graph());
  EXPECT_EQ(kfs.size(), 3u);
  EXPECT_EQ(kfs.at("2"), kf2);
}

TEST(StatusJson, APeerNeverHeardIsListedAndAClockIsBeyondTheLimitOnlyWhenCertainly) {
  const Scenario s = threeAgents();
  Replica rep(agentOne(), s.setups, s.anchors, nullptr, quietLog());
  rep.apply({PeerStatus{2, 5, 1, 0, true, false}, false, 2});
  LinkLedger::Snapshot t;
  t.links[2].silent_s = 0.5;
  t.links[3] = {};  // never heard from
  t.hellos[2] = {static_cast<std::uint16_t>(net::kSwarmProtocol + 1), "9.9.9", false, 0xabcu};
  net::ClockEstimate near, far;
  near.offset_s = 0.030;
  near.uncertainty_s = 0.015;  // 15-45 ms apart: maybe within 20 ms
  far.offset_s = -0.030;
  far.uncertainty_s = 0.005;  // 25-35 ms apart: certainly beyond
  t.clocks[2] = near;
  t.clocks[3] = far;
  const auto peers = peersJson(rep, t);
  ASSERT_EQ(peers.size(), 2u) << peers.dump();
  EXPECT_EQ(peers.at("2").at("keyframes"), 5);
  EXPECT_TRUE(peers.at("2").at("heard"));
  EXPECT_FALSE(peers.at("2").at("protocol_matches"));
  EXPECT_FALSE(peers.at("2").at("setup_matches"));
  EXPECT_EQ(peers.at("2").at("setup_fingerprint"), "0000000000000abc");
  EXPECT_FALSE(peers.at("3").at("heard"));
  EXPECT_TRUE(peers.at("3").at("silent_s").is_null());
  EXPECT_FALSE(peers.at("3").contains("keyframes")) << "no status of it";
  const auto clocks = clocksJson(t, 0.020);
  EXPECT_EQ(clocks.at("max_offset_ms"), 20.0);
  EXPECT_FALSE(clocks.at("peers").at("2").at("beyond_limit"));
  EXPECT_TRUE(clocks.at("peers").at("3").at("beyond_limit"));
  EXPECT_NEAR(clocks.at("peers").at("3").at("offset_ms").get<double>(), -30.0, 1e-9);
  const auto traffic = trafficJson(t);
  EXPECT_TRUE(traffic.at("traffic").is_object()) << "an object before any sample too";
  EXPECT_EQ(traffic.at("radio").at("budget_kbit_s"), 0.0);
}

TEST(ThreadGuard, AThreadThatThrowsReportsWhatAndTheCallerGoesOn) {
  std::vector<std::string> failures;
  const auto note = [&failures](const std::string& what) { failures.push_back(what); };
  EXPECT_TRUE(runGuarded([] {}, note));
  EXPECT_FALSE(runGuarded([] { throw std::runtime_error("disk on fire"); }, note));
  EXPECT_FALSE(runGuarded([] { throw std::bad_alloc(); }, note));
  EXPECT_FALSE(runGuarded([] { throw 42; }, note));
  ASSERT_EQ(failures.size(), 3u);
  EXPECT_EQ(failures[0], "disk on fire");
  EXPECT_NE(failures[1].find("bad_alloc"), std::string::npos) << failures[1];
  EXPECT_EQ(failures[2], "an exception that is not a std::exception");
}

}  // namespace
}  // namespace covor::agent
