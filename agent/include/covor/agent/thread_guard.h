// What ends a daemon thread by an exception: nothing a thread of covor-agent
// calls is meant to throw once it runs (bad input is rejected and counted
// where it arrives), so an exception that gets this far is a fault, e.g.
// std::bad_alloc or an unforeseen library error. Uncaught, it would call
// std::terminate and abort the daemon with the journal's last records in its
// buffer. Caught here, it stops the node in order: the other threads end,
// the journal is flushed, and the daemon exits with 1 and the reason, so
// that systemd restarts it.
#pragma once

#include <exception>
#include <functional>
#include <string>

namespace covor::agent {

/// Runs `body`; if it throws, calls `on_failure` with what it threw and
/// returns false. Never throws itself.
inline bool runGuarded(const std::function<void()>& body, const std::function<void(const std::string&)>& on_failure) {
  try {
    body();
    return true;
  } catch (const std::exception& e) {
    on_failure(e.what());
  } catch (...) {
    on_failure("an exception that is not a std::exception");
  }
  return false;
}

}  // namespace covor::agent
