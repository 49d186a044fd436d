// Clock offsets between agents, measured from the status samples they
// exchange anyway (docs/clocks.md). The fusion puts every agent's
// measurements on one time axis, so a peer whose swarm clock is off by dt
// puts its ranges and keyframes dt away from where they belong: about v * dt
// of position error at speed v. CoVOR does not set clocks (chrony or PTP do);
// it measures and reports how far apart they are.
//
// The exchange is NTP's (RFC 5905, "on-wire protocol"): agent A stamps its
// status with t1 on its clock; B notes when it received it (t2, B's clock)
// and echoes (t1, t2) in its next status, stamped t3; A receives that at t4.
// Then theta = ((t2 - t1) + (t3 - t4)) / 2 is B's clock minus A's, and
// delta = (t4 - t1) - (t3 - t2) the round trip. Whatever the path delays,
// the true offset lies within theta +- delta / 2, so the estimate is the
// exchange with the smallest round trip among the recent ones (NTP's
// clock filter). Pure: no DDS, no clock reading, no threads.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <map>
#include <optional>
#include <vector>

namespace covor::net {

/// One exchange, all in microseconds of swarm time: t1 and t4 on our clock,
/// t2 and t3 on the peer's.
struct ClockExchange {
  std::int64_t t1_us = 0;  ///< our status's stamp
  std::int64_t t2_us = 0;  ///< when the peer received it
  std::int64_t t3_us = 0;  ///< the peer's answering status's stamp
  std::int64_t t4_us = 0;  ///< when we received that
};

struct ClockEstimate {
  double offset_s = 0.0;       ///< the peer's clock minus ours
  double round_trip_s = 0.0;   ///< of the exchange the offset comes from
  double uncertainty_s = 0.0;  ///< the true offset is within offset_s +- this (round_trip_s / 2)
  /// The longest round trip of the recent exchanges: how long the link holds
  /// a sample now (a congested radio's queue), for the repairs' patience.
  double longest_round_trip_s = 0.0;
  /// Own statuses answered so far: the independent exchanges. The answers
  /// that a peer gives one status again (EchoScheduler) share its outbound
  /// leg, so they count once here.
  std::size_t exchanges = 0;
  std::size_t answers = 0;     ///< answers accepted so far, those given again included
  std::size_t rejected = 0;    ///< exchanges that cannot be (negative round trip, beyond max_round_trip_s)
  /// The offset is certainly beyond the limit: |offset| - uncertainty > limit.
  bool beyond(double limit_s) const;
};

struct ClockSyncConfig {
  std::size_t window = 8;          ///< the estimate is the best of the last `window` own statuses answered
  double max_round_trip_s = 60.0;  ///< longer ones tell nothing useful (a peer's held-back status)
};

/// The offset of one peer's clock from ours.
class ClockOffsetEstimator {
 public:
  explicit ClockOffsetEstimator(ClockSyncConfig config = {}) : cfg_(config) {}
  /// Takes one exchange; the estimate after it, or nullopt when it is
  /// impossible (counted in rejected) and nothing was accepted before. An
  /// answer to an own status already in the window (the same t1, given
  /// again) does not take a place of its own: that status keeps the
  /// smaller of the two round trips for the offset, and the longer for
  /// longest_round_trip_s. The window therefore holds `window` independent
  /// outbound legs however often the peer answered.
  std::optional<ClockEstimate> process(const ClockExchange& x);
  std::optional<ClockEstimate> estimate() const;
  std::size_t rejected() const { return rejected_; }

 private:
  struct Sample {
    std::int64_t t1_us;  ///< the own status answered
    double offset_s, round_trip_s;  ///< of its answer with the smallest round trip
    double longest_round_trip_s;    ///< of all its answers
  };
  ClockSyncConfig cfg_;
  std::deque<Sample> recent_;
  std::size_t accepted_ = 0, answers_ = 0, rejected_ = 0;
};

/// The stamps of the statuses this agent sent lately: an answer counts only
/// when it is to one of them. An answer to another stamp is to a status this
/// run never sent: the run before a restart (the peers answer its last
/// status until they hear a newer one, and the restarted agent hears those
/// answers), or a forgery. Its round trip would span the restart, and the
/// peer's having heard it says nothing of whether it hears this run. The
/// last `capacity` stamps are kept, by count and not by time: the stamps are
/// swarm time, `rate` times the wall's, and a peer may answer a status that
/// is several statuses old (the newer ones lost), however long ago that is.
class OwnStatusStamps {
 public:
  explicit OwnStatusStamps(std::size_t capacity = 1024);
  void sent(std::int64_t t_us);
  bool contains(std::int64_t t_us) const;

 private:
  std::size_t capacity_;
  std::deque<std::int64_t> stamps_;  ///< in the order sent
};

/// How many own statuses answer one status of a peer, at most: until a newer
/// status of that peer arrives, each own status answers the latest again.
inline constexpr std::size_t kAnswersPerStatus = 3;

/// Which peers' statuses the next own status answers. Each peer's latest
/// status is answered in up to `answers_per_status` own statuses, until a
/// newer one of that peer arrives. So an answer that the network lost (or
/// that DDS superseded with the next status before it could repair it) is
/// given again, with a longer hold, and the peer completes an exchange with
/// the next own status that reaches it; its round trip is still only the
/// two path delays. A status answers up to `max` of those waiting, in turn
/// by id after the one answered last, so that in a swarm larger than a
/// status can answer every peer still gets its answers.
class EchoScheduler {
 public:
  struct Echo {
    std::uint16_t peer = 0;
    std::int64_t t1_us = 0;  ///< the peer's stamp
    std::int64_t t2_us = 0;  ///< when we received it
  };
  explicit EchoScheduler(std::size_t answers_per_status = kAnswersPerStatus);
  /// A status from `peer` stamped t1 (its clock), received at t2 (ours).
  void received(std::uint16_t peer, std::int64_t t1_us, std::int64_t t2_us);
  /// The echoes for the next own status (at most `max`, in turn, each peer
  /// at most once); a status answered `answers_per_status` times is spent.
  std::vector<Echo> next(std::size_t max);

 private:
  struct Waiting {
    Echo echo;
    std::size_t answered = 0;
  };
  std::size_t answers_;
  std::map<std::uint16_t, Waiting> waiting_;
  std::uint16_t last_ = 0;
};

}  // namespace covor::net
