#include "covor/net/peer_liveness.h"

#include <algorithm>
#include <cassert>

namespace covor::net {

PeerLiveness::PeerLiveness(const std::vector<fusion::AgentId>& peers, double silence_s, double start_s,
                           double unanswered_s)
    : silence_s_(silence_s), start_s_(start_s), unanswered_s_(unanswered_s) {
  assert(silence_s > 0 && unanswered_s >= 0);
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
    s.heard_since_s = now_s;
  } else if (s.lost) {
    const double silent = now_s - *s.last_heard_s;
    s.longest_silence_s = std::max(s.longest_silence_s, silent);
    e = Event{peer, Change::kBack, silent};
    s.heard_since_s = now_s;  // it answers us again within a status period or two
  }
  s.last_heard_s = std::max(now_s, s.last_heard_s.value_or(now_s));
  s.lost = false;
  if (finished) {
    s.finished = *finished;
    s.last_status_s = std::max(now_s, s.last_status_s.value_or(now_s));
  }
  return e;
}

std::optional<PeerLiveness::Event> PeerLiveness::answered(fusion::AgentId peer, double sent_s, double now_s) {
  const auto it = peers_.find(peer);
  if (it == peers_.end() || !(sent_s <= now_s)) return std::nullopt;  // not of the swarm, or not ours
  State& s = it->second;
  s.answered_sent_s = std::max(sent_s, s.answered_sent_s.value_or(sent_s));
  if (!s.deaf || now_s - sent_s >= unanswered_s_) return std::nullopt;
  s.deaf = false;
  return Event{peer, Change::kHearsAgain, 0.0};
}

bool PeerLiveness::anyHearsUs() const {
  for (const auto& [p, s] : peers_)
    if (hearsUs(s)) return true;
  return false;
}

std::vector<PeerLiveness::Event> PeerLiveness::check(double now_s) {
  std::vector<Event> out;
  for (auto& [p, s] : peers_) {
    if (!s.lost && !s.deaf && unanswered_s_ > 0 && s.heard_since_s && s.last_status_s) {
      // Its statuses arrive, but answer nothing of ours sent in the
      // unanswered_s before them: counted from the newest status of ours it
      // answered, or from when it was heard (again), whichever is later. (A
      // peer out of reach sends no status that could show it.)
      const double since = std::max(*s.heard_since_s, s.answered_sent_s.value_or(*s.heard_since_s));
      if (*s.last_status_s - since >= unanswered_s_ && now_s - *s.last_heard_s < silence_s_) {
        s.deaf = true;
        ++s.deaf_spells;
        out.push_back({p, Change::kDeaf, now_s - s.answered_sent_s.value_or(*s.heard_since_s)});
      }
    }
    if (s.lost) continue;
    const double since = s.last_heard_s.value_or(start_s_);
    const double silent = now_s - since;
    if (silent < silence_s_) continue;
    s.lost = true;
    s.deaf = false;  // out of reach, whichever way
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
