// PeerLiveness: which peers are heard from, and when one falls silent or
// comes back (net/peer_liveness.h). Pure: the times are given.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "covor/net/peer_liveness.h"

using covor::net::PeerLiveness;
using C = PeerLiveness::Change;

TEST(PeerLiveness, ReportsSilenceOnceAndTheReturnWithItsLength) {
  PeerLiveness l({2, 3, 4}, 10.0, 100.0);
  // Peer 2 is heard at once; 3 after 4 s; 4 never.
  auto e = l.heard(2, 100.5);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->change, C::kFirstHeard);
  EXPECT_DOUBLE_EQ(e->silent_s, 0.5);
  EXPECT_FALSE(l.heard(2, 102.0));  // heard before: nothing to report
  EXPECT_FALSE(l.heard(9, 102.0));  // not of the swarm: ignored
  EXPECT_EQ(l.peers().count(9), 0u);
  e = l.heard(3, 104.0);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->change, C::kFirstHeard);
  for (double t = 104.5; t < 110.0; t += 0.5) {
    l.heard(2, t);
    l.heard(3, t);
    EXPECT_TRUE(l.check(t).empty()) << t;  // peer 4: not yet silence_s
  }
  auto ev = l.check(110.0);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].peer, 4u);
  EXPECT_EQ(ev[0].change, C::kNeverHeard);
  EXPECT_DOUBLE_EQ(ev[0].silent_s, 10.0);
  EXPECT_EQ(l.check(200.0).size(), 2u);  // 2 and 3 went silent after 109.5; 4 is not reported twice
  EXPECT_TRUE(l.check(300.0).empty());
  EXPECT_TRUE(l.peers().at(2).lost);
  EXPECT_EQ(l.peers().at(2).outages, 1u);
  EXPECT_EQ(l.peers().at(4).outages, 0u);  // never heard is not an outage
  // Peer 2 comes back after 190.5 s.
  e = l.heard(2, 300.0);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->change, C::kBack);
  EXPECT_DOUBLE_EQ(e->silent_s, 190.5);
  EXPECT_FALSE(l.peers().at(2).lost);
  EXPECT_DOUBLE_EQ(l.peers().at(2).longest_silence_s, 190.5);
  // Peer 4 at last: first heard, 250 s after the start.
  e = l.heard(4, 350.0);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->change, C::kFirstHeard);
  EXPECT_DOUBLE_EQ(e->silent_s, 250.0);
}

TEST(PeerLiveness, APeerThatFinishedLeavesWithoutAnOutage) {
  PeerLiveness l({1}, 5.0, 0.0);
  l.heard(1, 1.0);
  l.heard(1, 2.0, /*finished=*/true);
  l.heard(1, 3.0);  // a keyframe it sends again on a peer's request: still finished
  const auto ev = l.check(8.5);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].change, C::kLeft);
  EXPECT_EQ(l.peers().at(1).outages, 0u);
  // A restarted peer is back, and its next silence is an outage again.
  const auto e = l.heard(1, 20.0, false);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->change, C::kBack);
  const auto ev2 = l.check(26.0);
  ASSERT_EQ(ev2.size(), 1u);
  EXPECT_EQ(ev2[0].change, C::kLost);
  EXPECT_EQ(l.peers().at(1).outages, 1u);
}

TEST(PeerLiveness, APeerHeardThatAnswersNoneOfOurStatusesDoesNotHearUs) {
  // silence 10 s, unanswered 12 s; our statuses go every 2 s (sent at even
  // times), each peer's status answers our latest one that it has.
  PeerLiveness l({2, 3}, 10.0, 0.0, 12.0);
  std::vector<PeerLiveness::Event> events;
  auto run = [&](double from, double to, bool two_hears_us, bool three_heard = true) {
    for (double t = from; t < to; t += 1.0) {
      l.heard(2, t, false);
      if (two_hears_us && t >= 1.0) {
        EXPECT_FALSE(l.answered(2, 2.0 * std::floor((t - 0.5) / 2.0), t)) << t;
      }
      if (three_heard) {
        l.heard(3, t, false);
        l.answered(3, 2.0 * std::floor((t - 0.5) / 2.0), t);
      }
      for (const auto& e : l.check(t)) events.push_back(e);
    }
  };
  run(0.0, 30.0, true);
  EXPECT_TRUE(events.empty());
  EXPECT_TRUE(l.anyHearsUs());
  // From 30 s on, peer 2 hears nothing of ours, and we still hear it: the
  // newest status of ours it answered was sent at 28 s, so at 40 s it is deaf.
  run(30.0, 60.0, false);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].peer, 2u);
  EXPECT_EQ(events[0].change, C::kDeaf);
  EXPECT_DOUBLE_EQ(events[0].silent_s, 12.0);
  EXPECT_TRUE(l.peers().at(2).deaf);
  EXPECT_EQ(l.peers().at(2).deaf_spells, 1u);
  EXPECT_FALSE(l.peers().at(2).lost);
  EXPECT_TRUE(l.anyHearsUs());  // peer 3 does
  // A late answer to an old status of ours is no sign that it hears us now.
  EXPECT_FALSE(l.answered(2, 28.0, 60.0));
  EXPECT_TRUE(l.peers().at(2).deaf);
  // It hears us again: our status of 60 s answered at 61 s.
  const auto back = l.answered(2, 60.0, 61.0);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->change, C::kHearsAgain);
  EXPECT_FALSE(l.peers().at(2).deaf);
  // An answer to a status we have not sent yet is not ours.
  EXPECT_FALSE(l.answered(3, 90.0, 61.0));

  // Peer 3 falls silent, and peer 2 stops hearing us: nobody hears us.
  // (Peer 3 is not judged: no status of its arrives that could show it.)
  events.clear();
  run(62.0, 90.0, false, false);
  ASSERT_EQ(events.size(), 2u);
  EXPECT_EQ(events[0].peer, 3u);
  EXPECT_EQ(events[0].change, C::kLost);
  EXPECT_EQ(events[1].peer, 2u);
  EXPECT_EQ(events[1].change, C::kDeaf);
  EXPECT_DOUBLE_EQ(events[1].silent_s, 12.0);  // since our status of 60 s, at 72 s
  EXPECT_FALSE(l.anyHearsUs());
  EXPECT_EQ(l.peers().at(2).deaf_spells, 2u);
}

TEST(PeerLiveness, APeerBackFromAnOutageOrNewlyHeardHasTimeToAnswer) {
  PeerLiveness l({2}, 10.0, 0.0, 12.0);
  // First heard at 5 s, and it never answers: deaf 12 s after it was heard.
  for (double t = 5.0; t < 17.0; t += 1.0) {
    l.heard(2, t, false);
    EXPECT_TRUE(l.check(t).empty()) << t;
  }
  l.heard(2, 17.0, false);
  auto ev = l.check(17.0);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].change, C::kDeaf);
  EXPECT_DOUBLE_EQ(ev[0].silent_s, 12.0);
  // Then out of reach: lost, no longer deaf; back at 40 s, it has 12 s
  // again before it counts as not hearing us, and answers at 43 s.
  ev = l.check(27.5);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].change, C::kLost);
  EXPECT_FALSE(l.peers().at(2).deaf);
  EXPECT_FALSE(l.anyHearsUs());
  for (double t = 40.0; t < 60.0; t += 1.0) {
    l.heard(2, t, false);
    if (t >= 43.0) l.answered(2, t - 1.0, t);
    EXPECT_TRUE(l.check(t).empty()) << t;
  }
  EXPECT_TRUE(l.anyHearsUs());
  // Only its statuses answer ours: its other samples show nothing.
  PeerLiveness samples({2}, 10.0, 0.0, 12.0);
  for (double t = 0.0; t < 100.0; t += 1.0) {
    samples.heard(2, t);
    EXPECT_TRUE(samples.check(t).empty()) << t;
  }
  // Without unanswered_s nobody is judged.
  PeerLiveness never({2}, 10.0, 0.0);
  for (double t = 0.0; t < 100.0; t += 1.0) {
    never.heard(2, t, false);
    EXPECT_TRUE(never.check(t).empty()) << t;
  }
  EXPECT_TRUE(never.anyHearsUs());
}

TEST(PeerLiveness, AnOutageBothWaysIsNoOneWayLink) {
  // The radio goes down at 20 s: the last status of the peer (at 19.5 s)
  // answered ours of 18 s. Nothing arrives after it, so only the silence is
  // reported, 10 s after it, and never that the peer does not hear us,
  // although our status of 18 s is 10 s old (unanswered_s, as the daemon's
  // default: peer_silence_s) at 28 s, before the silence is.
  PeerLiveness l({2}, 10.0, 0.0, 10.0);
  std::vector<PeerLiveness::Event> events;
  for (double t = 0.0; t < 60.0; t += 0.5) {
    if (t < 20.0 || t >= 45.0) {
      l.heard(2, t, false);
      if (t >= 1.0) l.answered(2, 2.0 * std::floor((t - 0.5) / 2.0), t);
    }
    for (const auto& e : l.check(t)) events.push_back(e);
  }
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].change, C::kLost);
  EXPECT_DOUBLE_EQ(events[0].silent_s, 10.0);
  EXPECT_EQ(l.peers().at(2).deaf_spells, 0u);
  EXPECT_TRUE(l.anyHearsUs());  // back at 45 s
}
