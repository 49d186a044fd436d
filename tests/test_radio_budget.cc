// The radio budget's token bucket (net/radio_budget.h): what it lets out,
// and when, against the arithmetic of a rate and a burst.
#include <gtest/gtest.h>

#include "covor/net/messages.h"
#include "covor/net/radio_budget.h"

namespace covor::net {
namespace {

TEST(TokenBucket, LetsOutTheBurstThenTheRate) {
  TokenBucket b(1000.0, 500.0, 10.0);  // 1000 B/s, 500 B burst, full at t = 10 s
  EXPECT_DOUBLE_EQ(b.tokens(10.0), 500.0);
  for (int i = 0; i < 5; ++i) EXPECT_TRUE(b.take(10.0, 100.0)) << i;
  EXPECT_FALSE(b.take(10.0, 100.0));  // empty
  EXPECT_FALSE(b.take(10.05, 100.0));  // 50 B after 50 ms
  EXPECT_TRUE(b.take(10.11, 100.0));  // 110 B after 110 ms (the refused attempt took nothing)
  EXPECT_NEAR(b.tokens(10.11), 10.0, 1e-6);
  // Over 10 s at most the burst plus 10 s of the rate goes out.
  double sent = 0;
  for (int k = 0; k <= 1000; ++k) {
    const double t = 10.11 + 0.01 * k;
    while (b.take(t, 40.0)) sent += 40.0;
  }
  EXPECT_LE(sent, 1000.0 * 10.0 + 10.0);
  EXPECT_GE(sent, 1000.0 * 10.0 - 40.0);
}

TEST(TokenBucket, RefillsOnlyUpToTheBurst) {
  TokenBucket b(1000.0, 500.0, 0.0);
  EXPECT_TRUE(b.take(0.0, 500.0));
  EXPECT_DOUBLE_EQ(b.tokens(3600.0), 500.0);  // an hour idle is still one burst
  EXPECT_TRUE(b.take(3600.0, 500.0));
  EXPECT_FALSE(b.take(3600.0, 1.0));
}

TEST(TokenBucket, AFullBucketLetsOneLargerItemThrough) {
  // Nothing may wait for ever: an item larger than the burst goes when the
  // bucket is full, and the debt is paid off before the next one.
  TokenBucket b(100.0, 200.0, 0.0);
  EXPECT_TRUE(b.take(0.0, 500.0));
  EXPECT_NEAR(b.tokens(0.0), -300.0, 1e-9);
  EXPECT_FALSE(b.take(2.9, 100.0));  // -300 + 290
  EXPECT_TRUE(b.take(4.0, 100.0));   // -300 + 400
  EXPECT_FALSE(b.take(4.0, 500.0));  // not full
}

TEST(TokenBucket, AClockThatGoesBackAddsNothing) {
  TokenBucket b(1000.0, 100.0, 5.0);
  EXPECT_TRUE(b.take(5.0, 100.0));
  EXPECT_FALSE(b.take(4.0, 50.0));
  EXPECT_NEAR(b.tokens(4.0), 0.0, 1e-9);
  EXPECT_TRUE(b.take(5.06, 50.0));
}

TEST(RadioBudget, ASampleCostsItsPayloadAndHeadersOncePerReceiver) {
  // A keyframe: 100 B of CDR; measured 128 B DATA + 12 B INFO_TS, plus a
  // share of the datagram's headers.
  EXPECT_DOUBLE_EQ(sampleWireBytes(kKeyframeCdrBytes, 1), 164.0);
  EXPECT_DOUBLE_EQ(sampleWireBytes(kKeyframeCdrBytes, 3), 3 * 164.0);
  EXPECT_DOUBLE_EQ(sampleWireBytes(kInterRangeCdrBytes, 0), 89.0);  // at least one copy
}

}  // namespace
}  // namespace covor::net
