#include "covor/net/peer_liveness.h"

#include <algorithm>
#include <cassert>

namespace covor::net {

PeerLiveness::PeerLiveness(const std::vector<fusion::AgentId>& peers, double silence_s, double start_s)
    : silence_s_(silence_s), start_s_(start_s) {
  assert(silence_s > 0);
  for (const auto p : peers) peers_[p] = State{};
}

std::optional<PeerLiveness::Event> PeerLiveness::heard(fusion::AgentId peer, double now_s,
                                                       std::optional<bool> finished) {
  const auto it = peers_.find(peer);
  if (it == peers_.end()) return std::nullopt;
  State& s = it->second;
  std::optional<Event> e;
  if (!s.last_heard_s) {
    e = Event{peer, Change::kFirstHeard, now_s - start_s_};
  } else if (s.lost) {
    const double silent = now_s - *s.last_heard_s;
    s.longest_silence_s = std::max(s.longest_silence_s, silent);
    e = Event{peer, Change::kBack, silent};
  }
  s.last_heard_s = std::max(now_s, s.last_heard_s.value_or(now_s));
  s.lost = false;
  if (finished) s.finished = *finished;
  return e;
}

std::vector<PeerLiveness::Event> PeerLiveness::check(double now_s) {
  std::vector<Event> out;
  for (auto& [p, s] : peers_) {
    if (s.lost) continue;
    const double since = s.last_heard_s.value_or(start_s_);
    const double silent = now_s - since;
    if (silent < silence_s_) continue;
    s.lost = true;
    if (!s.last_heard_s)
      out.push_back({p, Change::kNeverHeard, silent});
    else {
      if (!s.finished) ++s.outages;
      out.push_back({p, s.finished ? Change::kLeft : Change::kLost, silent});
    }
  }
  return out;
}

}  // namespace covor::net
