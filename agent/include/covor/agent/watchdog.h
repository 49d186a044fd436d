#pragma once
// The systemd watchdog as the daemon's main thread feeds it: only while the
// fusion thread shows progress. A pure stage (process) that the main loop
// calls every tick; the loop does the notifying and logging it decides.
#include <chrono>
#include <cstdint>

namespace covor::agent {

class WatchdogGate {
 public:
  using Duration = std::chrono::steady_clock::duration;

  /// Half of the unit's WatchdogSec (watchdog_usec from sd_watchdog_enabled),
  /// so that a notification sent just before a stall still leaves systemd
  /// half a period to see it; without a watchdog (0), 5 s, for the log.
  static std::chrono::microseconds stallLimit(std::uint64_t watchdog_usec);

  explicit WatchdogGate(std::chrono::microseconds stall_limit);

  struct Decision {
    bool notify = false;       ///< send WATCHDOG=1 now
    bool stall_began = false;  ///< log once: no progress for `since`
    bool stall_ended = false;  ///< log once: progress again after a stall
    Duration stall_length{};   ///< with stall_ended: the longest `since` of that stall
  };
  /// One tick: `since` is the time since the fusion thread's last progress.
  Decision process(Duration since);

  bool stalled() const { return stalled_; }
  std::uint64_t stalls() const { return stalls_; }  ///< stalls begun so far
  Duration longestStall() const { return longest_; }  ///< longest `since` seen during a stall
  std::chrono::microseconds limit() const { return limit_; }

 private:
  std::chrono::microseconds limit_;
  bool stalled_ = false;
  std::uint64_t stalls_ = 0;
  Duration longest_{}, current_{};
};

}  // namespace covor::agent
