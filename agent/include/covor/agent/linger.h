// How long a robot whose own sources have ended waits for its peers
// (AgentConfig::linger_s, linger_max_s). Pure: the fusion thread feeds it a
// count of the swarm's progress and asks it whether to leave.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>

namespace covor::agent {

class Linger {
 public:
  using Clock = std::chrono::steady_clock;
  enum class Verdict {
    kStay,
    kIdle,  ///< nothing progressed for idle_s (reported first when both hold)
    kMax,   ///< max_s since the own sources ended, while the swarm still progressed
  };

  /// `idle_s`: leave once the progress count has not grown for this long;
  /// `max_s` (at least idle_s): leave this long after the own sources ended
  /// in any case. Asserts 0 <= idle_s <= max_s.
  Linger(double idle_s, double max_s);

  /// The own sources ended; `progress` is a count that grows whenever the
  /// swarm gets closer to complete (Replica::progress, plus the repair
  /// requests this robot served). The first call starts both clocks.
  Verdict check(Clock::time_point now, std::uint64_t progress);

  /// Since the own sources ended (0 before the first check).
  double waitedS(Clock::time_point now) const;
  /// Since the progress count last grew (0 before the first check).
  double idleS(Clock::time_point now) const;
  /// How often the count grew after the own sources ended.
  std::uint64_t progressSeen() const { return grew_; }

 private:
  std::chrono::duration<double> idle_, max_;
  std::optional<Clock::time_point> since_, last_progress_;
  std::uint64_t progress_ = 0, grew_ = 0;
};

}  // namespace covor::agent
