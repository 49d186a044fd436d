#include "covor/agent/watchdog.h"

#include <algorithm>
#include <cassert>

namespace covor::agent {

std::chrono::microseconds WatchdogGate::stallLimit(std::uint64_t watchdog_usec) {
  if (watchdog_usec == 0) return std::chrono::microseconds(5'000'000);
  return std::chrono::microseconds(static_cast<std::chrono::microseconds::rep>(std::max<std::uint64_t>(1, watchdog_usec / 2)));
}

WatchdogGate::WatchdogGate(std::chrono::microseconds stall_limit) : limit_(stall_limit) {
  assert(stall_limit.count() > 0);
}

WatchdogGate::Decision WatchdogGate::process(Duration since) {
  Decision d;
  if (since < limit_) {
    d.notify = true;
    d.stall_ended = stalled_;
    if (stalled_) d.stall_length = current_;
    stalled_ = false;
    return d;
  }
  if (!stalled_) {
    stalled_ = true;
    ++stalls_;
    d.stall_began = true;
    current_ = since;
  }
  current_ = std::max(current_, since);
  longest_ = std::max(longest_, since);
  return d;
}

}  // namespace covor::agent
