#include "covor/agent/replica.h"

#include <algorithm>
#include <cassert>
#include <string>

#include "covor/net/messages.h"

namespace covor::agent {

std::optional<JournalValue> wireForm(const FusionItem& item) {
  if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&item.value))
    return item.own ? net::quantise(*kf) : *kf;
  if (const auto* ir = std::get_if<fusion::InterRangeMeasurement>(&item.value))
    return item.own ? net::quantise(*ir) : *ir;
  if (const auto* ar = std::get_if<fusion::AnchorRangeMeasurement>(&item.value))
    return item.own ? net::quantise(*ar) : *ar;
  return std::nullopt;
}

Replica::Replica(const AgentConfig& cfg, const std::vector<fusion::AgentSetup>& setups,
                 const std::vector<fusion::Anchor>& anchors, JournalWriter* journal,
                 std::shared_ptr<spdlog::logger> log, std::function<void()> beat)
    : cfg_(cfg),
      setups_(setups),
      journal_(journal),
      log_(std::move(log)),
      beat_(std::move(beat)),
      graph_(cfg.graph, setups, anchors),
      solver_(graph_, cfg.solver),
      last_sync_(Clock::now()) {
  beat_();
  solver_.setProgressCallback(beat_);
}

namespace {
std::string describe(const JournalValue& v) {
  if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&v))
    return fmt::format("agent {}'s keyframe {} (t = {:.6f} s)", kf->agent, kf->id, kf->t);
  if (const auto* ir = std::get_if<fusion::InterRangeMeasurement>(&v))
    return fmt::format("the range between agents {} and {} at t = {:.6f} s", ir->agent_a, ir->agent_b, ir->t);
  const auto& ar = std::get<fusion::AnchorRangeMeasurement>(v);
  return fmt::format("agent {}'s range to anchor {} at t = {:.6f} s", ar.agent, ar.anchor, ar.t);
}

bool powerOfTen(std::uint64_t n) {
  while (n >= 10 && n % 10 == 0) n /= 10;
  return n == 1;
}
}  // namespace

void Replica::keep(const fusion::AddResult& r, const JournalValue& v, fusion::AgentId from, bool journalled) {
  if (r.reason == fusion::Reject::kConflict && powerOfTen(++conflicts_))
    log_->warn("{}, from agent {}, came again with another value: the first one is kept ({} such conflict{} so far; "
               "a robot of another version or set-up, or one that forges samples)",
               describe(v), from, conflicts_, conflicts_ == 1 ? "" : "s");
  const bool taken = r.ok() && r.status != fusion::AddResult::Status::kDuplicate;
  if (taken && from != cfg_.agent_id) ++progress_;
  if (journal_ && !journalled && taken) journal_->append({v, from});
}

bool Replica::apply(const FusionItem& item, bool journalled) {
  if (const auto* st = std::get_if<PeerStatus>(&item.value)) {
    if (!graph_.hasAgent(st->agent)) return false;
    const auto it = peers_.find(st->agent);
    if (it == peers_.end() || (st->done && !it->second.done) || (st->complete && !it->second.complete)) ++progress_;
    peers_[st->agent] = *st;
    heard_before_.erase(st->agent);
    journalStatus(*st);
    return false;
  }
  const JournalValue v = *wireForm(item);
  if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&v)) {
    keep(graph_.addKeyframe(*kf), v, item.from, journalled);
    return true;
  }
  if (const auto* ir = std::get_if<fusion::InterRangeMeasurement>(&v)) {
    keep(graph_.addInterRange(*ir), v, item.from, journalled);
    ranges_from_[item.from].insert({0, std::min(ir->agent_a, ir->agent_b), std::max(ir->agent_a, ir->agent_b),
                                    net::toMicros(ir->t)});
  } else if (const auto* ar = std::get_if<fusion::AnchorRangeMeasurement>(&v)) {
    keep(graph_.addAnchorRange(*ar), v, item.from, journalled);
    ranges_from_[item.from].insert({1, ar->agent, ar->anchor, net::toMicros(ar->t)});
  }
  return false;
}

void Replica::flushJournal(bool force_sync, Clock::time_point now) {
  if (!journal_) return;
  const bool sync = force_sync || now - last_sync_ >= std::chrono::duration<double>(cfg_.journal.sync_period_s);
  const bool was_ok = journal_->error().empty(), was_stopped = journal_->stopped();
  journal_->flush(sync);
  if (sync) last_sync_ = now;
  if (journal_->stopped() && !was_stopped) {
    const std::uint64_t unsynced = journal_->recordsWritten() - journal_->recordsSynced();
    log_->error("journal: {}; it stops here ({} measurements not journalled{}), the fusion goes on in memory",
                journal_->error(), journal_->recordsLost(),
                unsynced ? fmt::format(", and the last {} written may not be on the disk", unsynced) : "");
  } else if (was_ok && !journal_->error().empty()) {
    log_->error("journal: {}; {} measurements held in memory (up to {:.0f} MB), trying again every {} s; the "
                "fusion goes on",
                journal_->error(), journal_->recordsPending(), cfg_.journal.max_pending_mb,
                cfg_.journal.retry_period_s);
  } else if (!was_ok && journal_->error().empty()) {
    log_->info("journal: writing again ({} records written in all){}", journal_->recordsWritten(),
               journal_->recordsLost() > 0
                   ? fmt::format("; {} measurements lost while the disk failed", journal_->recordsLost())
                   : std::string("; nothing lost"));
  }
}

fusion::UpdateStats Replica::fuse(Clock::time_point now) {
  flushJournal(false, now);  // before a solve that may take long (a recovery on a long mission)
  const fusion::UpdateStats st = solver_.update();
  ++tally_.updates;
  if (!st.solved) return st;
  ++tally_.solves;
  tally_.full_solves += st.full ? 1 : 0;
  tally_.reacquired += st.reacquired;
  tally_.fusion_ms += st.fusion_ms;
  if (st.bounded_instead_of_whole) {
    if (tally_.bounded_instead_of_whole == 0)
      log_->info("the graph holds more than {} keyframes: initialisations and recoveries now solve the "
                 "recent keyframes only; the whole graph is left to the end of the mission",
                 cfg_.solver.whole_graph_max_keyframes);
    ++tally_.bounded_instead_of_whole;
  }
  if (st.reacquired)
    log_->info("{} agent(s) re-acquired: their history re-solved after drifting out of range", st.reacquired);
  if (st.local_recovery || st.canonical_fallback) {
    tally_.local_recoveries += st.local_recovery ? 1 : 0;
    tally_.canonical_recoveries += st.canonical_fallback ? 1 : 0;
    log_->warn("too many recent ranges gated: {} in {:.1f} ms ({} of all ranges gated now)",
               st.canonical_fallback ? "re-solved the canonical solution" : "re-solved the recent keyframes",
               st.fusion_ms, graph_.counters().gated);
  }
  return st;
}

PeerStatus Replica::ownCounts() const {
  PeerStatus own;
  own.agent = cfg_.agent_id;
  own.keyframes = static_cast<std::uint32_t>(graph_.numActive(cfg_.agent_id));
  if (const auto r = ranges_from_.find(cfg_.agent_id); r != ranges_from_.end())
    for (const auto& key : r->second) ++(std::get<0>(key) == 0 ? own.inter_ranges : own.anchor_ranges);
  own.done = own_done_;
  return own;
}

void Replica::journalStatus(const PeerStatus& st) {
  // Only a done agent's status is worth a record: its counts are final.
  if (!journal_ || !st.done || !graph_.hasAgent(st.agent)) return;
  const auto it = journalled_.find(st.agent);
  if (it != journalled_.end() && it->second == st) return;
  if (journal_->appendStatus({st, 0})) journalled_[st.agent] = st;
}

void Replica::ownSourcesEnded() {
  own_done_ = true;
  journalStatus(ownCounts());
}

bool Replica::stillComplete(const PeerStatus& before) const {
  // The own record is written as the own sources end (done, not complete):
  // with them ended again, the same record means the same own counts.
  return before.complete && own_done_ && own_before_ && ownCounts() == *own_before_;
}

void Replica::load(const std::vector<JournalEntry>& entries, const std::vector<JournalStatus>& statuses) {
  for (const auto& js : statuses) {  // an agent's last one is its latest
    const PeerStatus& st = js.status;
    if (!graph_.hasAgent(st.agent)) continue;
    journalled_[st.agent] = st;
    if (st.agent == cfg_.agent_id) {
      own_before_ = st;
    } else {
      peers_[st.agent] = st;
      heard_before_[st.agent] = st;
    }
  }
  for (const auto& e : entries) {
    beat_();
    apply(FusionItem{std::visit([](const auto& v) { return FusionInput(v); }, e.value), false, e.from}, true);
  }
}

Replica::Restored Replica::restore(const std::vector<JournalEntry>& entries,
                                   const std::vector<JournalStatus>& statuses,
                                   const std::function<std::optional<FusionItem>()>& arrival) {
  Restored out;
  load(entries, statuses);
  if (entries.empty()) return out;
  std::vector<std::pair<FusionItem, bool>> arrived;  // (item, journalled)
  auto last_intake_flush = Clock::now();
  solver_.setProgressCallback([&] {
    beat_();
    while (auto item = arrival()) {
      bool journalled = false;
      if (const auto v = journal_ ? wireForm(*item) : std::nullopt) {
        const fusion::AddResult r = std::visit([&](const auto& m) { return graph_.check(m); }, *v);
        if (r.ok() && r.status != fusion::AddResult::Status::kDuplicate) {
          journal_->append({*v, item->from});
          journalled = true;
        }
      }
      arrived.emplace_back(std::move(*item), journalled);
    }
    if (Clock::now() - last_intake_flush >= std::chrono::milliseconds(50)) {
      last_intake_flush = Clock::now();
      flushJournal(false);
    }
  });
  // Beyond whole_graph_max_keyframes the whole-graph finish is left to the
  // end of the mission, as during the run: the in-order run alone gives the
  // live estimate, in time linear in the mission.
  const bool whole = solver_.wholeGraphAffordable();
  const fusion::UpdateStats st = whole ? solver_.solveCanonical() : solver_.replayInOrder();
  solver_.setProgressCallback(beat_);
  for (const auto& [item, journalled] : arrived) apply(item, journalled);
  out.solve = whole ? "canonical" : "in_order";
  out.ms = st.fusion_ms;
  out.arrivals = arrived.size();
  log_->info("journal: graph restored, {} keyframes, {} ranges, {} waiting; {} in {:.0f} ms; {} samples arrived "
             "meanwhile",
             graph_.numActiveTotal(), graph_.counters().inter_ranges + graph_.counters().anchor_ranges,
             graph_.numPending(), whole ? "canonical solution" : "replayed in time order (no whole-graph solve)",
             st.fusion_ms, arrived.size());
  return out;
}

std::vector<RepairRequest> Replica::gaps(Clock::time_point now, Clock::duration after,
                                         std::uint32_t max_keyframes) {
  assert(max_keyframes > 0);
  std::vector<RepairRequest> out;
  for (const auto& [a, p] : peers_) {
    const std::size_t have = graph_.numActive(a);
    if (p.keyframes <= have) {
      gap_.erase(a);
      continue;
    }
    // Three round trips: a sample lost on the way is sent again after the
    // writer's next heartbeat and the reader's answer.
    Clock::duration base = 3 * after;
    if (const auto rt = round_trip_s_.find(a); rt != round_trip_s_.end())
      base = std::max(after, std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(3 * rt->second)));
    Gap& g = gap_.emplace(a, Gap{now, have, 0}).first->second;
    if (have != g.have) {  // keyframes are connecting: the rest is on its way
      g = Gap{now, have, 0};
      continue;
    }
    if (now - g.since <= base * (1 << std::min(g.asked, 3u))) continue;
    const auto from = static_cast<std::uint32_t>(have);
    std::uint32_t to = std::min(p.keyframes - 1, from + (max_keyframes - 1));
    if (const auto held = graph_.firstWaiting(a); held && *held > from) to = std::min(to, *held - 1);
    out.push_back({a, from, to});
    log_->warn("agent {}: {} keyframes announced, {} connected and none for {:.0f} s; repair of {}-{} requested", a,
               p.keyframes, have, std::chrono::duration<double>(now - g.since).count(), from, to);
    g.since = now;
    ++g.asked;
  }
  return out;
}

std::pair<std::size_t, std::size_t> Replica::notHere(fusion::AgentId peer, const PeerStatus& announced) const {
  const std::size_t kfs = graph_.numActive(peer);
  const auto r = ranges_from_.find(peer);
  const std::size_t ranges = r == ranges_from_.end() ? 0 : r->second.size();
  const std::size_t announced_ranges = std::size_t{announced.inter_ranges} + announced.anchor_ranges;
  return {kfs < announced.keyframes ? announced.keyframes - kfs : 0,
          ranges < announced_ranges ? announced_ranges - ranges : 0};
}

bool Replica::holdsEverything() const {
  for (const auto& s : setups_) {
    if (s.id == cfg_.agent_id) continue;
    const auto it = peers_.find(s.id);
    if (it == peers_.end() || !it->second.done || notHere(s.id, it->second) != std::pair<std::size_t, std::size_t>{})
      return false;
  }
  return true;
}

bool Replica::peersComplete() const {
  for (const auto& s : setups_) {
    if (s.id == cfg_.agent_id) continue;
    const auto it = peers_.find(s.id);
    if (it == peers_.end() || !it->second.complete) return false;
    if (const auto b = heard_before_.find(s.id); b != heard_before_.end() && !stillComplete(b->second)) return false;
  }
  return true;
}

std::vector<std::string> Replica::waitingFor() const {
  std::vector<std::string> out;
  for (const auto& s : setups_) {
    if (s.id == cfg_.agent_id) continue;
    const std::string who = "agent " + std::to_string(s.id) + ": ";
    const auto it = peers_.find(s.id);
    if (it == peers_.end()) {
      out.push_back(who + "not heard from since this start");
      continue;
    }
    const PeerStatus& p = it->second;
    const auto before = heard_before_.find(s.id);
    const std::string when = before == heard_before_.end() ? "" : " (its status from before this start)";
    const auto [kfs, ranges] = notHere(s.id, p);
    const auto count = [](std::size_t n, const char* what) {
      return std::to_string(n) + " announced " + what + (n == 1 ? "" : "s");
    };
    std::string missing;
    if (kfs > 0) missing = count(kfs, "keyframe");
    if (ranges > 0) missing += (missing.empty() ? "" : " and ") + count(ranges, "range");
    if (!missing.empty())
      out.push_back(who + missing + " not here" + when);
    else if (!p.done)
      out.push_back(who + "not done yet" + when);
    else if (!p.complete)
      out.push_back(who + "has not said it holds everything" + when);
    else if (before != heard_before_.end() && !stillComplete(before->second))
      out.push_back(who + "has not said it holds everything since this start (before it, it held less of ours)");
  }
  return out;
}

std::string Replica::finish(bool stopped, const std::string& why) {
  flushJournal(true);
  if (stopped && !solver_.wholeGraphAffordable()) {
    log_->warn("stopped with {} keyframes (more than whole_graph_max_keyframes {}): no final solve, the live "
               "estimate is written{}",
               graph_.numActiveTotal(), cfg_.solver.whole_graph_max_keyframes,
               !journal_                        ? ""
               : journal_->recordsLost() == 0 && journal_->recordsPending() == 0
                   ? "; the journal holds every measurement for the next start"
                   : fmt::format("; the journal lacks {} measurements (its disk failed: {})",
                                 journal_->recordsLost() + journal_->recordsPending(), journal_->error()));
    return "skipped";
  }
  const bool warm = cfg_.final_solve == "warm";
  const fusion::UpdateStats st =
      solver_.finish(warm ? fusion::FusionSolver::FinishMode::kWarm : fusion::FusionSolver::FinishMode::kCanonical);
  log_->info("final solve over {} keyframes in {:.1f} ms ({}{})", st.window_keyframes, st.fusion_ms,
             why,
             st.canonical_fallback ? "; the warm solve left too many ranges gated: canonical solve" : "");
  return st.canonical_fallback || !warm ? "canonical" : "warm";
}

}  // namespace covor::agent
