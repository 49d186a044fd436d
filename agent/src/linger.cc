#include "covor/agent/linger.h"

#include <cassert>

namespace covor::agent {

Linger::Linger(double idle_s, double max_s) : idle_(idle_s), max_(max_s) {
  assert(idle_s >= 0 && idle_s <= max_s);
}

Linger::Verdict Linger::check(Clock::time_point now, std::uint64_t progress) {
  if (!since_) {
    since_ = last_progress_ = now;
    progress_ = progress;
  } else if (progress != progress_) {
    progress_ = progress;
    last_progress_ = now;
    ++grew_;
  }
  if (now - *last_progress_ >= idle_) return Verdict::kIdle;
  if (now - *since_ >= max_) return Verdict::kMax;
  return Verdict::kStay;
}

double Linger::waitedS(Clock::time_point now) const {
  return since_ ? std::chrono::duration<double>(now - *since_).count() : 0.0;
}

double Linger::idleS(Clock::time_point now) const {
  return last_progress_ ? std::chrono::duration<double>(now - *last_progress_).count() : 0.0;
}

}  // namespace covor::agent
