// PeerLiveness: which peers are heard from, and when one falls silent or
// comes back (net/peer_liveness.h). Pure: the times are given.
#include <gtest/gtest.h>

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
