#include "covor/net/clock_sync.h"

#include <algorithm>
#include <cassert>
#include <cmath>

namespace covor::net {

bool ClockEstimate::beyond(double limit_s) const { return std::abs(offset_s) - uncertainty_s > limit_s; }

std::optional<ClockEstimate> ClockOffsetEstimator::process(const ClockExchange& x) {
  // Stamps from the network may be anything: beyond 1e11 s (the graph's
  // bound on measurement times) the differences below could overflow.
  constexpr std::int64_t kMaxAbsUs = 100'000'000'000'000'000;  // 1e11 s
  for (const std::int64_t t : {x.t1_us, x.t2_us, x.t3_us, x.t4_us})
    if (t > kMaxAbsUs || t < -kMaxAbsUs) {
      ++rejected_;
      return estimate();
    }
  // In microseconds as integers first: a round trip of a few microseconds
  // between large stamps is exact that way.
  const std::int64_t rtt_us = (x.t4_us - x.t1_us) - (x.t3_us - x.t2_us);
  const double rtt = static_cast<double>(rtt_us) * 1e-6;
  // Our own stamps must not go backwards, nor the peer's, and the round trip
  // cannot be negative whatever the offset: such an exchange is a stale or
  // corrupt echo.
  if (x.t4_us < x.t1_us || x.t3_us < x.t2_us || rtt_us < 0 || rtt > cfg_.max_round_trip_s) {
    ++rejected_;
    return estimate();
  }
  const double offset = 0.5 * static_cast<double>((x.t2_us - x.t1_us) + (x.t3_us - x.t4_us)) * 1e-6;
  ++answers_;
  const auto same = std::find_if(recent_.begin(), recent_.end(),
                                 [&](const Sample& s) { return s.t1_us == x.t1_us; });
  if (same != recent_.end()) {
    // The status answered again: the same outbound leg, another way back.
    if (rtt < same->round_trip_s) {
      same->offset_s = offset;
      same->round_trip_s = rtt;
    }
    same->longest_round_trip_s = std::max(same->longest_round_trip_s, rtt);
    return estimate();
  }
  recent_.push_back({x.t1_us, offset, rtt, rtt});
  while (recent_.size() > std::max<std::size_t>(cfg_.window, 1)) recent_.pop_front();
  ++accepted_;
  return estimate();
}

std::optional<ClockEstimate> ClockOffsetEstimator::estimate() const {
  if (recent_.empty()) return std::nullopt;
  // The smallest round trip; of equal ones the newest.
  const Sample* best = &recent_.front();
  ClockEstimate e;
  for (const Sample& s : recent_) {
    if (s.round_trip_s <= best->round_trip_s) best = &s;
    e.longest_round_trip_s = std::max(e.longest_round_trip_s, s.longest_round_trip_s);
  }
  e.offset_s = best->offset_s;
  e.round_trip_s = best->round_trip_s;
  e.uncertainty_s = 0.5 * best->round_trip_s;
  e.exchanges = accepted_;
  e.answers = answers_;
  e.rejected = rejected_;
  return e;
}

OwnStatusStamps::OwnStatusStamps(std::size_t capacity) : capacity_(capacity) { assert(capacity_ >= 1); }

void OwnStatusStamps::sent(std::int64_t t_us) {
  stamps_.push_back(t_us);
  if (stamps_.size() > capacity_) stamps_.pop_front();
}

bool OwnStatusStamps::contains(std::int64_t t_us) const {
  // Newest first: an answer is mostly to one of the last few.
  return std::find(stamps_.rbegin(), stamps_.rend(), t_us) != stamps_.rend();
}

EchoScheduler::EchoScheduler(std::size_t answers_per_status) : answers_(answers_per_status) {
  assert(answers_ >= 1);
}

void EchoScheduler::received(std::uint16_t peer, std::int64_t t1_us, std::int64_t t2_us) {
  waiting_[peer] = Waiting{Echo{peer, t1_us, t2_us}, 0};
}

std::vector<EchoScheduler::Echo> EchoScheduler::next(std::size_t max) {
  std::vector<Echo> out;
  const std::size_t n = std::min(max, waiting_.size());
  auto it = waiting_.upper_bound(last_);
  while (out.size() < n) {
    if (it == waiting_.end()) it = waiting_.begin();
    out.push_back(it->second.echo);
    last_ = it->first;
    if (++it->second.answered >= answers_)
      it = waiting_.erase(it);
    else
      ++it;
  }
  return out;
}

}  // namespace covor::net
