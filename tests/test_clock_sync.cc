// The clock-offset exchange (net/clock_sync.h) against known offsets.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "covor/net/clock_sync.h"
#include "covor/net/messages.h"

using covor::net::ClockExchange;
using covor::net::ClockOffsetEstimator;
using covor::net::ClockSyncConfig;
using covor::net::EchoScheduler;
using covor::net::OwnStatusStamps;

namespace {
/// An exchange with a peer whose clock is `offset_us` ahead of ours: our
/// status leaves at t1 and takes `there_us` to arrive, the peer answers
/// `hold_us` later, and the answer takes `back_us`.
ClockExchange exchange(std::int64_t t1, std::int64_t offset_us, std::int64_t there_us, std::int64_t hold_us,
                       std::int64_t back_us) {
  ClockExchange x;
  x.t1_us = t1;
  x.t2_us = t1 + there_us + offset_us;
  x.t3_us = x.t2_us + hold_us;
  x.t4_us = t1 + there_us + hold_us + back_us;
  return x;
}
}  // namespace

TEST(ClockSync, TheOffsetIsWithinItsUncertaintyWhateverThePathDelays) {
  const unsigned seed = 7;
  std::printf("seed %u\n", seed);
  std::mt19937 rng(seed);
  // Delays of 0.2-40 ms each way, independent (asymmetric paths), answers
  // held 0-2 s; a peer 372.5 ms ahead, and one 1.25 s behind.
  std::uniform_int_distribution<std::int64_t> delay(200, 40'000), hold(0, 2'000'000);
  for (const std::int64_t offset : {std::int64_t{372'500}, std::int64_t{-1'250'000}}) {
    ClockOffsetEstimator est;
    std::int64_t t = 1'000'000'000;
    double best_rtt = 1e9;
    for (int i = 0; i < 40; ++i) {
      const std::int64_t there = delay(rng), back = delay(rng);
      const auto e = est.process(exchange(t, offset, there, hold(rng), back));
      ASSERT_TRUE(e);
      best_rtt = std::min(best_rtt, 1e-6 * static_cast<double>(there + back));
      const double truth = 1e-6 * static_cast<double>(offset);
      EXPECT_LE(std::abs(e->offset_s - truth), e->uncertainty_s + 1e-9) << i;
      EXPECT_DOUBLE_EQ(e->uncertainty_s, 0.5 * e->round_trip_s);
      t += 2'000'000;
    }
    const auto e = *est.estimate();
    std::printf("offset %+.4f s: estimated %+.4f s +- %.4f s after %zu exchanges\n",
                1e-6 * static_cast<double>(offset), e.offset_s, e.uncertainty_s, e.exchanges);
    EXPECT_EQ(e.exchanges, 40u);
    EXPECT_EQ(e.rejected, 0u);
    EXPECT_LT(e.uncertainty_s, 0.02);  // the best of the last 8, not the last one
    EXPECT_GE(e.round_trip_s, best_rtt - 1e-9);
  }
}

TEST(ClockSync, SymmetricDelaysGiveTheOffsetExactly) {
  ClockOffsetEstimator est;
  const auto e = est.process(exchange(5'000'000, -83'000, 1'500, 700'000, 1'500));
  ASSERT_TRUE(e);
  EXPECT_NEAR(e->offset_s, -0.083, 1e-12);
  EXPECT_NEAR(e->round_trip_s, 0.003, 1e-12);
}

TEST(ClockSync, ImpossibleExchangesAreRejectedAndCounted) {
  ClockOffsetEstimator est(ClockSyncConfig{8, 10.0});
  // Before anything is accepted, a rejection leaves no estimate.
  ClockExchange neg = exchange(1'000'000, 0, 1'000, 10'000, 1'000);
  neg.t4_us = neg.t1_us + 5'000;  // back before the peer even answered: negative round trip
  EXPECT_FALSE(est.process(neg));
  EXPECT_EQ(est.rejected(), 1u);
  const auto good = est.process(exchange(2'000'000, 50'000, 1'000, 10'000, 1'000));
  ASSERT_TRUE(good);
  ClockExchange backwards = exchange(3'000'000, 50'000, 1'000, 10'000, 1'000);
  backwards.t3_us = backwards.t2_us - 1;  // the peer's clock ran backwards
  ClockExchange ours_backwards = exchange(3'000'000, 50'000, 1'000, 10'000, 1'000);
  ours_backwards.t4_us = ours_backwards.t1_us - 1;
  // A held-back status answered long after (a late joiner's historical sample).
  const ClockExchange stale = exchange(4'000'000, 50'000, 30'000'000, 10'000, 1'000);
  // Garbage from the network: stamps whose differences would overflow.
  ClockExchange garbage = exchange(3'000'000, 50'000, 1'000, 10'000, 1'000);
  garbage.t1_us = std::numeric_limits<std::int64_t>::min();
  garbage.t3_us = std::numeric_limits<std::int64_t>::max();
  for (const auto& x : {backwards, ours_backwards, stale, garbage}) {
    const auto e = est.process(x);
    ASSERT_TRUE(e);
    EXPECT_DOUBLE_EQ(e->offset_s, good->offset_s);  // unchanged
  }
  EXPECT_EQ(est.rejected(), 5u);
  EXPECT_EQ(est.estimate()->exchanges, 1u);
  EXPECT_EQ(est.estimate()->rejected, 5u);
}

TEST(ClockSync, TheBestExchangeAgesOutOfTheWindow) {
  ClockOffsetEstimator est(ClockSyncConfig{3, 60.0});
  // One exchange with a 2 ms round trip and the offset +10 ms, then three of
  // 20 ms with the offset +30 ms (the peer's clock stepped).
  est.process(exchange(0, 10'000, 1'000, 0, 1'000));
  for (int i = 1; i <= 2; ++i) {
    const auto e = est.process(exchange(i * 1'000'000, 30'000, 10'000, 0, 10'000));
    EXPECT_NEAR(e->offset_s, 0.010, 1e-12) << i;  // still the best of the window
  }
  const auto e = est.process(exchange(3'000'000, 30'000, 10'000, 0, 10'000));
  EXPECT_NEAR(e->offset_s, 0.030, 1e-12);
  EXPECT_NEAR(e->uncertainty_s, 0.010, 1e-12);
}

TEST(ClockSync, TheLongestRecentRoundTripIsHowLongTheLinkHoldsASample) {
  // A congested radio: one exchange waits 6 s in its queue, the others 4 ms.
  ClockOffsetEstimator est(ClockSyncConfig{3, 60.0});
  est.process(exchange(0, 0, 2'000, 0, 2'000));
  auto e = est.process(exchange(1'000'000, 0, 5'000'000, 0, 1'000'000));
  EXPECT_NEAR(e->longest_round_trip_s, 6.0, 1e-12);
  EXPECT_NEAR(e->round_trip_s, 0.004, 1e-12);  // the offset still comes from the best
  est.process(exchange(10'000'000, 0, 2'000, 0, 2'000));
  e = est.process(exchange(11'000'000, 0, 2'000, 0, 2'000));
  EXPECT_NEAR(e->longest_round_trip_s, 6.0, 1e-12) << "still in the window of 3";
  e = est.process(exchange(12'000'000, 0, 2'000, 0, 2'000));
  EXPECT_NEAR(e->longest_round_trip_s, 0.004, 1e-12) << "aged out: the queue has drained";
}

// A status that the peer answers again (EchoScheduler) gives exchanges that
// share their outbound leg. They count as one, and take one place in the
// window, so that the window holds independent outbound legs.
TEST(ClockSync, AnswersGivenAgainToOneStatusAreOneExchangeAndKeepItsBestRoundTrip) {
  ClockOffsetEstimator est(ClockSyncConfig{3, 60.0});
  // Our status at t = 0 takes 1 ms there; the peer (its clock 10 ms ahead)
  // answers it three times, 2 s apart, the answers 19, 3 and 29 ms back.
  est.process(exchange(0, 10'000, 1'000, 500'000, 19'000));
  est.process(exchange(0, 10'000, 1'000, 2'500'000, 3'000));
  auto e = est.process(exchange(0, 10'000, 1'000, 4'500'000, 29'000));
  ASSERT_TRUE(e);
  EXPECT_EQ(e->exchanges, 1u);
  EXPECT_EQ(e->answers, 3u);
  EXPECT_NEAR(e->round_trip_s, 0.004, 1e-12) << "the best of the three answers";
  EXPECT_NEAR(e->offset_s, 0.010 - 0.001, 1e-12);  // (there - back) / 2 off the truth
  EXPECT_NEAR(e->longest_round_trip_s, 0.030, 1e-12) << "the longest of them";
  // Two more statuses, each answered once with a 20 ms round trip: the window
  // of 3 holds three statuses, though five answers arrived.
  est.process(exchange(2'000'000, 10'000, 10'000, 500'000, 10'000));
  e = est.process(exchange(4'000'000, 10'000, 10'000, 500'000, 10'000));
  EXPECT_EQ(e->exchanges, 3u);
  EXPECT_EQ(e->answers, 5u);
  EXPECT_NEAR(e->round_trip_s, 0.004, 1e-12) << "the first status is still in the window";
  // A fourth status pushes the first out, with both its best and its longest.
  e = est.process(exchange(6'000'000, 10'000, 10'000, 500'000, 10'000));
  EXPECT_EQ(e->exchanges, 4u);
  EXPECT_NEAR(e->round_trip_s, 0.020, 1e-12);
  EXPECT_NEAR(e->longest_round_trip_s, 0.020, 1e-12);
  EXPECT_NEAR(e->offset_s, 0.010, 1e-12);
}

TEST(ClockSync, BeyondTheLimitOnlyWhenCertain) {
  covor::net::ClockEstimate e;
  e.offset_s = -0.05;
  e.uncertainty_s = 0.02;
  EXPECT_TRUE(e.beyond(0.02));   // at least 30 ms off
  EXPECT_FALSE(e.beyond(0.04));  // could be 30 ms
  e.offset_s = 0.03;
  EXPECT_FALSE(e.beyond(0.02));  // could be 10 ms
}

TEST(ClockSync, OnlyTheStampsOfTheOwnRecentStatusesAreOurs) {
  OwnStatusStamps own(4);
  EXPECT_FALSE(own.contains(0));  // nothing sent yet
  own.sent(1'000'000);
  own.sent(2'000'000);
  EXPECT_TRUE(own.contains(1'000'000));
  EXPECT_TRUE(own.contains(2'000'000));
  EXPECT_FALSE(own.contains(1'500'000));  // a stamp never sent (a run before a restart, a forgery)
  // By count, not by time: at rate 40 statuses every 2 s are 80 s of swarm
  // time apart, and an answer to one three statuses old is still ours.
  own.sent(82'000'000);
  own.sent(162'000'000);
  EXPECT_TRUE(own.contains(1'000'000));
  own.sent(242'000'000);  // the fifth: the first goes
  EXPECT_FALSE(own.contains(1'000'000));
  EXPECT_TRUE(own.contains(2'000'000));
  // The host clock stepped back: the new stamps are ours as well.
  own.sent(5'000'000);
  EXPECT_TRUE(own.contains(5'000'000));
  EXPECT_TRUE(own.contains(242'000'000));
}

TEST(ClockSync, EachPeersLatestStatusIsAnsweredInTurn) {
  EchoScheduler s(1);  // each status answered once: the turns alone
  EXPECT_TRUE(s.next(8).empty());
  s.received(3, 100, 110);
  s.received(2, 200, 210);
  s.received(3, 300, 310);  // replaces the waiting one: only the latest is answered
  s.received(7, 400, 410);
  const auto all = s.next(8);  // one status answers every peer waiting
  ASSERT_EQ(all.size(), 3u);
  EXPECT_EQ(all[0].peer, 2);
  EXPECT_EQ(all[1].peer, 3);
  EXPECT_EQ(all[1].t1_us, 300);
  EXPECT_EQ(all[1].t2_us, 310);
  EXPECT_EQ(all[2].peer, 7);
  EXPECT_TRUE(s.next(8).empty());  // each once
  // More waiting than a status holds: in turn after the last answered (7),
  // wrapping round, so that none waits more than one status more.
  for (const std::uint16_t p : std::initializer_list<std::uint16_t>{2, 3, 9, 11}) s.received(p, 500 + std::int64_t{p}, 510 + std::int64_t{p});
  const auto first = s.next(2), second = s.next(2);
  ASSERT_EQ(first.size(), 2u);
  ASSERT_EQ(second.size(), 2u);
  EXPECT_EQ(first[0].peer, 9);
  EXPECT_EQ(first[1].peer, 11);
  EXPECT_EQ(second[0].peer, 2);
  EXPECT_EQ(second[1].peer, 3);
  s.received(2, 600, 610);
  s.received(5, 700, 710);
  const auto third = s.next(1);
  ASSERT_EQ(third.size(), 1u);
  EXPECT_EQ(third[0].peer, 5);  // after 3
  EXPECT_EQ(s.next(1)[0].peer, 2);
}

TEST(ClockSync, AStatusIsAnsweredAgainUntilANewerOneArrivesAtMostThreeTimes) {
  EchoScheduler s;  // kAnswersPerStatus
  ASSERT_EQ(covor::net::kAnswersPerStatus, 3u);
  s.received(2, 100, 110);
  for (int i = 0; i < 3; ++i) {
    const auto a = s.next(8);
    ASSERT_EQ(a.size(), 1u) << i;
    EXPECT_EQ(a[0].t1_us, 100);
    EXPECT_EQ(a[0].t2_us, 110);  // the same exchange's stamps: the hold grows with t3
  }
  EXPECT_TRUE(s.next(8).empty());  // spent after three
  s.received(2, 200, 210);
  ASSERT_EQ(s.next(8).at(0).t1_us, 200);
  s.received(2, 300, 310);  // a newer one replaces it, and is answered three times afresh
  for (int i = 0; i < 3; ++i) EXPECT_EQ(s.next(8).at(0).t1_us, 300) << i;
  EXPECT_TRUE(s.next(8).empty());
  // In turn among several, each at most once a status: two statuses of two
  // answers go round three peers, the first of them answered again.
  for (const std::uint16_t p : std::initializer_list<std::uint16_t>{4, 5, 6}) s.received(p, p, p);
  std::vector<std::uint16_t> order;
  for (int i = 0; i < 2; ++i)
    for (const auto& e : s.next(2)) order.push_back(e.peer);
  EXPECT_EQ(order, (std::vector<std::uint16_t>{4, 5, 6, 4}));
}

// Two agents send their statuses every period, half a period apart, and the
// network loses a fifth of them. No repair: the worst case, where DDS
// supersedes a lost status with the next before it can send it again. With
// each status answered once, an exchange needs both of two statuses; answered
// again until a newer one arrives, it needs the answer and one of the last
// three of the other's. Every exchange must still hold the true offset.
TEST(ClockSync, AnswersGivenAgainCompleteMoreExchangesOnALossyLink) {
  const unsigned seed = 11;
  std::printf("seed %u\n", seed);
  const std::int64_t period = 2'000'000, offset = 5'000;  // B's clock 5 ms ahead
  std::size_t completed[2] = {0, 0}, longest_gap[2] = {0, 0}, statuses[2] = {0, 0};
  for (const std::size_t answers : {std::size_t{1}, covor::net::kAnswersPerStatus}) {
    std::mt19937 rng(seed);
    std::bernoulli_distribution lost(0.2);
    std::uniform_int_distribution<std::int64_t> delay(300, 20'000);
    EchoScheduler at_b(answers);
    ClockOffsetEstimator at_a;
    const std::size_t k = answers == 1 ? 0 : 1;
    std::size_t gap = 0;
    for (std::int64_t i = 0; i < 500; ++i) {
      const std::int64_t t1 = i * period;  // A's status, on A's clock
      if (!lost(rng)) at_b.received(1, t1, t1 + delay(rng) + offset);
      const std::int64_t t3 = t1 + period / 2 + offset;  // B's status, on B's clock
      const auto answer = at_b.next(8);
      const bool arrives = !lost(rng);
      if (!answer.empty() && arrives) {
        const ClockExchange x{answer[0].t1_us, answer[0].t2_us, t3, t3 - offset + delay(rng)};
        const auto e = at_a.process(x);
        ASSERT_TRUE(e);
        EXPECT_LE(std::abs(e->offset_s - 1e-6 * offset), e->uncertainty_s + 1e-9) << i;
        ++completed[k];
        EXPECT_EQ(e->answers, completed[k]);
        EXPECT_LE(e->exchanges, e->answers);
        gap = 0;
      } else {
        longest_gap[k] = std::max(longest_gap[k], ++gap);
      }
    }
    EXPECT_EQ(at_a.rejected(), 0u);
    statuses[k] = at_a.estimate()->exchanges;
  }
  std::printf("of 500 periods at 20 %% loss: answered once %zu exchanges (longest gap %zu periods), "
              "answered up to %zu times %zu (longest gap %zu), of %zu and %zu own statuses\n",
              completed[0], longest_gap[0], covor::net::kAnswersPerStatus, completed[1], longest_gap[1],
              statuses[0], statuses[1]);
  EXPECT_EQ(statuses[0], completed[0]) << "answered once, every answer is a status of its own";
  EXPECT_LT(statuses[1], completed[1]);
  // (1 - p)^2 = 0.64 of the periods against (1 - p)(1 - p^3) = 0.79.
  EXPECT_NEAR(static_cast<double>(completed[0]) / 500.0, 0.64, 0.06);
  EXPECT_NEAR(static_cast<double>(completed[1]) / 500.0, 0.79, 0.05);
  EXPECT_LT(longest_gap[1], longest_gap[0]);
}

TEST(ClockSync, AStatusAnswerCarriesTheExchangeOverTheWireForm) {
  // B answers A's status (stamped t1 = 1000 on A's clock, received at
  // t2 = 5200 on B's) in its own, stamped t3 = 7300; A receives that at
  // t4 = 3500 on its clock. B's clock is 4000 us ahead, each path 200 us.
  const EchoScheduler::Echo e{1, 1000, 5200};
  const auto a = covor::net::statusEcho(e, 7300);
  ASSERT_TRUE(a);
  EXPECT_EQ(a->agent, 1);
  EXPECT_EQ(a->t_us, 1000);
  EXPECT_EQ(a->hold_us, 2100u);
  std::array<covor_msg_StatusEcho, covor::net::kMaxStatusEchoes> answers{};  // the rest answer agent 0
  answers[0].agent = 4;  // another agent's answer first
  answers[0].t_us = 1;
  answers[1] = *a;
  answers[2] = *a;
  answers[2].t_us = 999;  // a second answer to agent 1: not used
  covor_msg_StatusMsg m{};
  m.agent = 2;
  m.t_us = 7300;
  m.echoes._maximum = 8;
  m.echoes._length = 3;
  m.echoes._buffer = answers.data();
  const auto x = covor::net::exchangeFor(m, 1, 3500);
  ASSERT_TRUE(x);
  EXPECT_EQ(x->t1_us, 1000);
  EXPECT_EQ(x->t2_us, 5200);
  EXPECT_EQ(x->t3_us, 7300);
  EXPECT_EQ(x->t4_us, 3500);
  const auto est = ClockOffsetEstimator().process(*x);
  ASSERT_TRUE(est);
  EXPECT_NEAR(est->offset_s, 4000e-6, 1e-12);
  EXPECT_NEAR(est->round_trip_s, 400e-6, 1e-12);
  EXPECT_FALSE(covor::net::exchangeFor(m, 3, 3500));  // no answer to agent 3
  m.echoes._length = 1;
  EXPECT_FALSE(covor::net::exchangeFor(m, 1, 3500));  // only the first answer counts as sent
  m.echoes._length = 0xffffffffu;                      // a length beyond the bound reads no further
  EXPECT_TRUE(covor::net::exchangeFor(m, 1, 3500));
  m.echoes._buffer = nullptr;
  EXPECT_FALSE(covor::net::exchangeFor(m, 1, 3500));
  // What cannot be said is not: our clock went back, or a hold beyond
  // uint32 microseconds (4295 s).
  EXPECT_FALSE(covor::net::statusEcho(e, 5199));
  EXPECT_FALSE(covor::net::statusEcho(e, 5200 + 4'294'967'296));
  EXPECT_TRUE(covor::net::statusEcho(e, 5200 + 4'294'967'295));
  // A peer's stamp near the bottom of int64 does not wrap.
  m.echoes._length = 2;
  m.echoes._buffer = answers.data();
  m.t_us = std::numeric_limits<std::int64_t>::min() + 5;
  EXPECT_FALSE(covor::net::exchangeFor(m, 1, 3500));
}
