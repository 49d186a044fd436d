// A budget for what this robot writes onto a narrow radio. DDS (Cyclone) has
// no congestion control: on a radio of a few tens of kbit/s a burst of
// samples overflows the radio's queue, the drops call for retransmissions,
// which are bursts again, and the link ends up full of them. With
// "radio_kbit_s" set, the swarm link lets its own samples (keyframes, ranges,
// keyframes sent again for a repair) out at a share of the radio through a
// token bucket, and keeps the rest in order until there is room; DDS's own
// traffic (heartbeats, acknowledgements, discovery, retransmissions) uses
// the remainder. Pure: no DDS, no clock reading, no threads.
#pragma once

#include <cstddef>

namespace covor::net {

/// The share of the radio's rate that the own samples may use.
constexpr double kRadioShare = 0.5;
/// What one sample costs on the wire besides its CDR payload: its RTPS DATA
/// submessage header, source timestamp and encapsulation (40 B), and its
/// share of the datagram's IP, UDP and RTPS headers when a batch holds a
/// few samples (measured: docs/bandwidth.md).
constexpr std::size_t kSampleWireOverheadBytes = 64;

/// Bytes on the radio for one sample of `cdr_bytes` that goes to `receivers`
/// (with unicast discovery a sample goes once to each peer; multicast: 1).
double sampleWireBytes(std::size_t cdr_bytes, std::size_t receivers);

class TokenBucket {
 public:
  /// `rate_bytes_s` > 0 refills the bucket, up to `burst_bytes` > 0; full at
  /// `now_s` (any monotonic clock, in seconds).
  TokenBucket(double rate_bytes_s, double burst_bytes, double now_s);
  /// Takes `bytes` if the bucket holds them (a full bucket lets one item
  /// larger than the burst through, so that nothing waits for ever).
  bool take(double now_s, double bytes);
  /// What the bucket holds at `now_s` (a clock that went back does not add).
  double tokens(double now_s) const;

 private:
  double rate_, burst_, tokens_, last_s_;
};

}  // namespace covor::net
