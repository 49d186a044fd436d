// Two-way ranging gives both ends the same physical measurement. Both agents
// may publish it; the deduplicator lets each one through once. Key: the
// unordered agent pair and the measurement time in microseconds (TWR stamps
// a range with the initiator's time, which both ends report).
#pragma once

#include <cmath>
#include <cstdint>
#include <deque>
#include <set>
#include <tuple>

#include "covor/ranging/range_sample.h"

namespace covor::ranging {

class TwoWayDeduplicator {
 public:
  explicit TwoWayDeduplicator(double horizon_s = 30.0) : horizon_(horizon_s) {}
  /// True when the sample is new (and remembers it); false for a duplicate.
  bool accept(const RangeSample& s) {
    const bool agent = s.peer_kind == RangeSample::PeerKind::kAgent;
    const std::uint32_t lo = agent ? std::min(s.agent, s.peer) : s.agent;
    const std::uint32_t hi = agent ? std::max(s.agent, s.peer) : s.peer;
    const Key k{lo, hi, agent, static_cast<std::int64_t>(std::llround(s.t * 1e6))};
    if (!seen_.insert(k).second) {
      ++duplicates_;
      return false;
    }
    order_.push_back({s.t, k});
    // Forget what is older than the horizon (bounded memory).
    while (!order_.empty() && order_.front().first < s.t - horizon_) {
      seen_.erase(order_.front().second);
      order_.pop_front();
    }
    return true;
  }
  std::uint64_t duplicates() const { return duplicates_; }

 private:
  using Key = std::tuple<std::uint32_t, std::uint32_t, bool, std::int64_t>;
  double horizon_;
  std::set<Key> seen_;
  std::deque<std::pair<double, Key>> order_;
  std::uint64_t duplicates_ = 0;
};

}  // namespace covor::ranging
