#include "covor/net/radio_budget.h"

#include <algorithm>
#include <cassert>

namespace covor::net {

double sampleWireBytes(std::size_t cdr_bytes, std::size_t receivers) {
  return static_cast<double>((cdr_bytes + kSampleWireOverheadBytes) * std::max<std::size_t>(receivers, 1));
}

TokenBucket::TokenBucket(double rate_bytes_s, double burst_bytes, double now_s)
    : rate_(rate_bytes_s), burst_(burst_bytes), tokens_(burst_bytes), last_s_(now_s) {
  assert(rate_bytes_s > 0 && burst_bytes > 0);
}

double TokenBucket::tokens(double now_s) const {
  return std::min(burst_, tokens_ + std::max(0.0, now_s - last_s_) * rate_);
}

bool TokenBucket::take(double now_s, double bytes) {
  tokens_ = tokens(now_s);
  last_s_ = std::max(last_s_, now_s);
  if (tokens_ < bytes && tokens_ < burst_) return false;
  tokens_ -= bytes;  // may go below zero for an item larger than the burst
  return true;
}

}  // namespace covor::net
