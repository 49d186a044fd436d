#include "covor/agent/swarm_link.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "covor/agent/journal.h"

namespace covor::agent {
namespace {
std::set<fusion::AgentId> peersOf(const std::vector<fusion::AgentSetup>& setups, fusion::AgentId me) {
  std::set<fusion::AgentId> p;
  for (const auto& s : setups)
    if (s.id != me) p.insert(s.id);
  return p;
}
}  // namespace

SetupParts setupParts(const std::vector<fusion::AgentSetup>& setups, const std::vector<fusion::Anchor>& anchors,
                      double rate, const std::string& fusion_settings) {
  // The journal's fingerprint of each part (for no agent in particular),
  // with what it leaves out: the priors' off-diagonal terms and the anchors'
  // position uncertainty, which the fusion weighs the ranges with.
  std::string priors, anchor_cov;
  for (const auto& st : setups)
    for (Eigen::Index i = 0; i < st.info_prior.size(); ++i) priors += fmt::format("{:.17g} ", st.info_prior(i));
  for (const auto& a : anchors)
    for (Eigen::Index i = 0; i < a.cov_p.size(); ++i) anchor_cov += fmt::format("{:.17g} ", a.cov_p(i));
  SetupParts p;
  p.agents = journalFingerprint(0, setups, {}, "swarm agents prior=" + priors);
  p.anchors = journalFingerprint(0, {}, anchors, "swarm anchors cov=" + anchor_cov);
  p.rate = rate;
  p.fusion = settingsFingerprint(fusion_settings);
  return p;
}

std::uint64_t swarmFingerprint(const SetupParts& p) {
  return journalFingerprint(0, {}, {},
                            fmt::format("swarm agents={:016x} anchors={:016x} rate={:.17g} fusion={:016x}", p.agents,
                                        p.anchors, p.rate, p.fusion));
}

std::uint64_t swarmFingerprint(const std::vector<fusion::AgentSetup>& setups, const std::vector<fusion::Anchor>& anchors,
                               double rate, const std::string& fusion_settings) {
  return swarmFingerprint(setupParts(setups, anchors, rate, fusion_settings));
}

std::vector<std::string> differingParts(const SetupParts& a, const SetupParts& b) {
  std::vector<std::string> d;
  if (a.agents != b.agents) d.emplace_back("agents");
  if (a.anchors != b.anchors) d.emplace_back("anchors");
  if (a.rate != b.rate) d.emplace_back("rate");
  if (a.fusion != b.fusion) d.emplace_back("fusion settings");
  return d;
}

std::uint64_t settingsFingerprint(const std::string& fusion_settings) {
  return journalFingerprint(0, {}, {}, fusion_settings);
}

void LinkLedger::count(const char* topic, bool out, std::size_t bytes) {
  std::lock_guard<std::mutex> lk(m_);
  auto& t = s_.topics[topic];
  if (out) {
    ++t.samples_out;
    t.bytes_out += bytes;
  } else {
    ++t.samples_in;
    t.bytes_in += bytes;
  }
}

void LinkLedger::countWriteFailure(const char* topic) {
  std::lock_guard<std::mutex> lk(m_);
  ++s_.topics[topic].write_failures;
}

void LinkLedger::countMalformed() {
  std::lock_guard<std::mutex> lk(m_);
  ++s_.malformed;
}

void LinkLedger::countNewRepair() {
  std::lock_guard<std::mutex> lk(m_);
  ++s_.repairs_new;
}

void LinkLedger::countForeign() {
  std::lock_guard<std::mutex> lk(m_);
  ++s_.foreign;
}

void LinkLedger::clock(fusion::AgentId peer, const std::optional<net::ClockEstimate>& e, std::size_t newly_rejected) {
  std::lock_guard<std::mutex> lk(m_);
  s_.clock_rejected += newly_rejected;
  if (e) s_.clocks[peer] = *e;
}

void LinkLedger::countAnswerNotOurs() {
  std::lock_guard<std::mutex> lk(m_);
  ++s_.clock_not_ours;
}

void LinkLedger::published(std::uint32_t keyframes, std::uint32_t inter, std::uint32_t anchor) {
  std::lock_guard<std::mutex> lk(m_);
  s_.published_keyframes = keyframes;
  s_.published_inter = inter;
  s_.published_anchor = anchor;
}

void LinkLedger::hello(fusion::AgentId peer, const Snapshot::Hello& h) {
  std::lock_guard<std::mutex> lk(m_);
  s_.hellos[peer] = h;
}

void LinkLedger::links(const net::PeerLiveness& l, double now_s) {
  std::lock_guard<std::mutex> lk(m_);
  for (const auto& [p, s] : l.peers()) {
    auto& o = s_.links[p];
    o.silent_s = s.last_heard_s ? std::optional<double>(now_s - *s.last_heard_s) : std::nullopt;
    o.lost = s.lost;
    o.finished = s.finished;
    o.outages = s.outages;
    o.longest_silence_s = s.longest_silence_s;
    o.hears_us = !s.deaf;
    o.one_way_spells = s.deaf_spells;
  }
}

void LinkLedger::radio(const Snapshot::Radio& r) {
  std::lock_guard<std::mutex> lk(m_);
  s_.radio = r;
}

LinkLedger::Snapshot LinkLedger::snapshot() const {
  std::lock_guard<std::mutex> lk(m_);
  return s_;
}

namespace {
// How long a heard peer may leave our statuses unanswered before it counts as
// not hearing us: a status answers up to kMaxStatusEchoes peers, in turn
// beyond, so a peer answers one of ours at least every ceil(peers / 8)
// status periods; two more for the status in flight and the answer's.
double unansweredS(const AgentConfig& cfg, std::size_t peers) {
  const double turns = std::ceil(static_cast<double>(peers) / static_cast<double>(net::kMaxStatusEchoes));
  return std::max(cfg.peer_silence_s, cfg.status_period_s * (turns + 2.0));
}
}  // namespace

// One reader per topic, for the samples of one peer (owner: a secure swarm,
// where each agent publishes in its own partition) or of anyone (owner 0).
struct SwarmLink::Readers {
  Readers(const net::Participant& pp, const std::array<const net::Topic*, 6>& t, const net::Qos& q,
          std::uint16_t owner_id)
      : owner(owner_id),
        kf(pp, *t[0], q),
        ir(pp, *t[1], q),
        ar(pp, *t[2], q),
        st(pp, *t[3], q),
        rp(pp, *t[4], q),
        hl(pp, *t[5], q) {}
  std::uint16_t owner;
  net::Reader kf, ir, ar, st, rp, hl;
};

SwarmLink::SwarmLink(const net::Participant& pp, const AgentConfig& cfg,
                     const std::vector<fusion::AgentSetup>& setups, LinkLedger& ledger,
                     std::function<double()> swarm_now, std::shared_ptr<spdlog::logger> log,
                     std::uint64_t setup)
    : cfg_(cfg),
      ledger_(ledger),
      swarm_now_(std::move(swarm_now)),
      log_(std::move(log)),
      me_(static_cast<std::uint16_t>(cfg.agent_id)),
      own_qos_(net::agentPartition(me_)),
      t_kf_(pp, &covor_msg_KeyframeMsg_desc, net::kKeyframeTopic),
      t_ir_(pp, &covor_msg_InterRangeMsg_desc, net::kInterRangeTopic),
      t_ar_(pp, &covor_msg_AnchorRangeMsg_desc, net::kAnchorRangeTopic),
      t_st_(pp, &covor_msg_StatusMsg_desc, net::kStatusTopic),
      t_rp_(pp, &covor_msg_RepairRequestMsg_desc, net::kRepairTopic),
      t_hl_(pp, &covor_msg_HelloMsg_desc, net::kHelloTopic),
      // A secure swarm: each agent writes in its own partition only.
      w_kf_(pp, t_kf_, cfg.dds_security.enabled() ? own_qos_ : qos_),
      w_ir_(pp, t_ir_, cfg.dds_security.enabled() ? own_qos_ : qos_),
      w_ar_(pp, t_ar_, cfg.dds_security.enabled() ? own_qos_ : qos_),
      w_st_(pp, t_st_, cfg.dds_security.enabled() ? own_qos_ : qos_),
      w_rp_(pp, t_rp_, cfg.dds_security.enabled() ? own_qos_ : qos_),
      w_hl_(pp, t_hl_, cfg.dds_security.enabled() ? own_qos_ : qos_),
      w_kf_repair_(pp, t_kf_, cfg.dds_security.enabled() ? own_qos_ : qos_),
      setup_(setup),
      last_status_(Clock::now() - std::chrono::hours(1)),
      last_flush_(Clock::now()),
      peers_(peersOf(setups, cfg.agent_id)),
      liveness_(std::vector<fusion::AgentId>(peers_.begin(), peers_.end()), cfg.peer_silence_s, 0.0,
                unansweredS(cfg, peers_.size())) {
  // Open swarm: one reader per topic, for everyone. Secure swarm: one per
  // peer in that peer's partition, and a sample must be about its publisher
  // (a credentialed robot cannot publish for another's id).
  const std::array<const net::Topic*, 6> topics{&t_kf_, &t_ir_, &t_ar_, &t_st_, &t_rp_, &t_hl_};
  if (cfg.dds_security.enabled()) {
    for (const auto& s : setups) {
      if (s.id == cfg.agent_id) continue;
      peer_qos_.push_back(std::make_unique<net::Qos>(net::agentPartition(s.id)));
      readers_.push_back(std::make_unique<Readers>(pp, topics, *peer_qos_.back(), static_cast<std::uint16_t>(s.id)));
    }
  } else {
    readers_.push_back(std::make_unique<Readers>(pp, topics, qos_, 0));
  }
  ws_ = std::make_unique<net::WaitSet>(pp);
  for (const auto& r : readers_)
    for (const auto* x : {&r->kf, &r->ir, &r->ar, &r->st, &r->rp, &r->hl}) ws_->attach(*x);
  if (cfg.radio_kbit_s > 0) {
    // Unicast discovery sends each sample to each peer; multicast once.
    const bool multicast = cfg.dds_network ? cfg.dds_network->multicast : cfg.dds_multicast;
    receivers_ = multicast ? 1 : std::max<std::size_t>(1, liveness_.peers().size());
    const double rate = cfg.radio_kbit_s * 1000.0 / 8.0 * net::kRadioShare;
    budget_.emplace(rate, std::max(rate, net::sampleWireBytes(net::kKeyframeCdrBytes, receivers_)), nowS());
    log_->info("radio budget: {} kbit/s, {:.0f} B/s of it for the own samples ({} on the radio each)",
               cfg.radio_kbit_s, rate, receivers_ == 1 ? std::string("one copy") : fmt::format("{} copies", receivers_));
  }
  reportRadio();
  sendHello();
}

SwarmLink::~SwarmLink() = default;

void SwarmLink::sendHello() {
  const covor_msg_HelloMsg m = net::helloMsg(me_, COVOR_VERSION, setup_);
  if (!w_hl_.write(&m)) {
    refused("hello", w_hl_);
    return;
  }
  wrote("hello");
  hello_sent_ = true;
  ledger_.count("hello", true, net::kHelloCdrBytes);
}

void SwarmLink::heardHello(const covor_msg_HelloMsg& m) {
  const LinkLedger::Snapshot::Hello h{m.protocol, net::helloVersion(m), m.setup == 0 || setup_ == 0 || m.setup == setup_,
                                      m.setup};
  ledger_.hello(m.agent, h);
  if (h.protocol == net::kSwarmProtocol) {
    log_->info("agent {}: runs CoVOR {}", m.agent, h.version);
    if (!h.setup_matches && setup_warned_.insert(m.agent).second)
      log_->error("agent {}: its swarm set-up differs from this agent's (fingerprint {:016x}, this one {:016x}): "
                  "the agents' initial frames, lever arms or priors, the anchors, the rate, or the fusion's "
                  "settings. Their replicas will not agree: give every robot the same swarm configuration "
                  "(each agent logs its fingerprint's parts at start-up, `covor-agent --check` prints them, and "
                  "covor-swarm-report names the parts that differ)",
                  m.agent, m.setup, setup_);
  } else if (protocol_warned_.insert(m.agent).second) {
    log_->error("agent {}: runs CoVOR {}, which speaks swarm protocol {}; this agent runs {} (protocol {}). DDS "
                "delivers none of the messages that differ between the two (the statuses, from protocol 1 to 2: "
                "no repairs, completion or clock exchange), so their replicas may not agree: run the same CoVOR "
                "version on every robot",
                m.agent, h.version, h.protocol, COVOR_VERSION, net::kSwarmProtocol);
  }
}

template <typename M>
bool SwarmLink::foreign(const Readers& r, const M& m) {
  if (r.owner == 0 || net::isAbout(m, r.owner)) return false;
  ledger_.countForeign();
  return true;
}

void SwarmLink::publish(const NetOutput& o) {
  // After a refused write (or one over the budget), later ones wait behind
  // it: the order of the own keyframes on the wire stays the order of their
  // ids. Keyframes a peer asked for again go first: later ones are of no use
  // to it before the gap is filled.
  if (!backlog_.empty() || !repair_due_.empty() || !write(o)) backlog_.push_back({o, nowS()});
}

bool SwarmLink::afford(std::size_t cdr_bytes) {
  return !budget_ || budget_->take(nowS(), net::sampleWireBytes(cdr_bytes, receivers_));
}

void SwarmLink::drain() {
  while (!backlog_.empty() && repair_due_.empty() && write(backlog_.front().o)) {
    const double wait = nowS() - backlog_.front().since_s;
    longest_wait_s_ = std::max(longest_wait_s_, wait);
    ++waited_;
    backlog_.pop_front();
  }
}

void SwarmLink::reportRadio() {
  LinkLedger::Snapshot::Radio r;
  r.budget_kbit_s = budget_ ? cfg_.radio_kbit_s : 0.0;
  r.waiting = backlog_.size();
  r.waiting_repairs = repair_due_.size();
  r.oldest_wait_s = backlog_.empty() ? 0.0 : nowS() - backlog_.front().since_s;
  r.longest_wait_s = longest_wait_s_;
  r.waited = waited_;
  ledger_.radio(r);
  // A backlog that does not clear: the budget is too small for the mission.
  if (budget_ && !backlog_warned_ && r.oldest_wait_s > 30.0) {
    backlog_warned_ = true;
    log_->warn("{} own measurements waiting for the radio budget ({} kbit/s), the oldest for {:.0f} s: the radio "
               "is too narrow for this mission (or radio_kbit_s too small); the peers get them late",
               r.waiting, cfg_.radio_kbit_s, r.oldest_wait_s);
  } else if (backlog_warned_ && backlog_.empty()) {
    backlog_warned_ = false;
    log_->info("the radio budget has caught up: nothing waiting (the longest wait was {:.1f} s)", longest_wait_s_);
  }
}

template <typename Msg>
bool SwarmLink::writeRange(net::Writer& w, const Msg& m, const RangeKey& key, const char* topic, std::size_t bytes,
                           std::uint32_t& published) {
  if (sent_ranges_.count(key)) return true;
  if (!afford(bytes)) return false;
  if (!w.write(&m)) {
    refused(topic, w);
    return false;
  }
  wrote(topic);
  sent_ranges_.insert(key);
  ledger_.count(topic, true, bytes);
  ++published;
  ledger_.published(static_cast<std::uint32_t>(sent_kf_.size()), pub_inter_, pub_anchor_);
  return true;
}

bool SwarmLink::write(const NetOutput& o) {
  if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&o)) {
    const auto m = net::toMsg(*kf);
    if (sent_kf_.count(m.id)) return true;
    if (!afford(net::kKeyframeCdrBytes)) return false;
    if (!w_kf_.write(&m)) {
      refused("keyframes", w_kf_);
      return false;
    }
    wrote("keyframes");
    sent_kf_[m.id] = m;
    ledger_.count("keyframes", true, net::kKeyframeCdrBytes);
    ledger_.published(static_cast<std::uint32_t>(sent_kf_.size()), pub_inter_, pub_anchor_);
    return true;
  }
  if (const auto* ir = std::get_if<fusion::InterRangeMeasurement>(&o)) {
    auto m = net::toMsg(*ir);
    m.publisher = me_;
    const RangeKey key{0, std::min<std::uint32_t>(m.agent_a, m.agent_b), std::max<std::uint32_t>(m.agent_a, m.agent_b),
                       m.t_us};
    return writeRange(w_ir_, m, key, "inter_ranges", net::kInterRangeCdrBytes, pub_inter_);
  }
  auto m = net::toMsg(std::get<fusion::AnchorRangeMeasurement>(o));
  m.publisher = me_;
  return writeRange(w_ar_, m, RangeKey{1, m.agent, m.anchor, m.t_us}, "anchor_ranges", net::kAnchorRangeCdrBytes,
                    pub_anchor_);
}

void SwarmLink::refused(const char* topic, const net::Writer& w) {
  ledger_.countWriteFailure(topic);
  if (refusing_[topic]++ == 0)
    log_->warn("DDS refused a write on covor_{}: {}. It is tried again; a measurement that DDS refused waits, with "
               "the own measurements after it, until it goes out (status.json: traffic.{}.write_failures)",
               topic, w.lastError(), topic);
}

void SwarmLink::wrote(const char* topic) {
  if (refusing_.empty()) return;
  const auto it = refusing_.find(topic);
  if (it == refusing_.end()) return;
  log_->info("writes on covor_{} go out again, after {} refused", topic, it->second);
  refusing_.erase(it);
}

void SwarmLink::requestRepair(const RepairRequest& r) {
  covor_msg_RepairRequestMsg m{};
  m.requester = me_;
  m.target = static_cast<std::uint16_t>(r.target);
  m.from_id = r.from;
  m.to_id = r.to;
  if (w_rp_.write(&m)) {
    wrote("repair");
    ledger_.count("repair", true, net::kRepairCdrBytes);
  } else {
    refused("repair", w_rp_);  // the replica asks again while the gap stays
  }
}

void SwarmLink::sendStatus(const Announcement& a) {
  last_status_ = Clock::now();
  covor_msg_StatusMsg s{};
  s.agent = me_;
  s.keyframes = static_cast<std::uint32_t>(sent_kf_.size());
  s.inter_ranges = pub_inter_;
  s.anchor_ranges = pub_anchor_;
  s.done = a.done && backlog_.empty();  // not done while a refused (or unpaid) write waits
  s.complete = a.complete;
  s.t_us = net::toMicros(swarm_now_());
  const auto word = std::make_tuple(s.keyframes, s.inter_ranges, s.anchor_ranges, static_cast<bool>(s.done),
                                    static_cast<bool>(s.complete));
  if (last_word_ != word) {
    last_word_ = word;
    same_word_since_t_us_ = s.t_us;
  }
  own_stamps_.sent(s.t_us);
  std::array<covor_msg_StatusEcho, net::kMaxStatusEchoes> answers{};
  std::uint32_t n = 0;
  for (const auto& e : echoes_.next(answers.size()))
    if (const auto answer = net::statusEcho(e, s.t_us)) answers[n++] = *answer;
  s.echoes._maximum = static_cast<std::uint32_t>(answers.size());
  s.echoes._length = n;
  s.echoes._buffer = answers.data();
  s.echoes._release = false;
  if (w_st_.write(&s)) {
    wrote("status");
    ledger_.count("status", true, net::statusCdrBytes(n));
  } else {
    refused("status", w_st_);  // the next one follows after status_period_s
  }
}

void SwarmLink::flushAll() {
  for (auto* w : {&w_hl_, &w_st_, &w_kf_, &w_ir_, &w_ar_, &w_rp_, &w_kf_repair_}) w->flush();
}

void SwarmLink::flushIfDue(const Announcement& a, Clock::time_point now) {
  if (now - last_flush_ < std::chrono::duration<double>(cfg_.flush_period_s)) return;
  if (!hello_sent_) sendHello();
  sendRepairs();
  drain();
  reportRadio();
  if (now - last_status_ >= std::chrono::duration<double>(cfg_.status_period_s)) sendStatus(a);
  last_flush_ = now;
  flushAll();
}

void SwarmLink::clockExchange(const covor_msg_StatusMsg& m, std::int64_t rx_us) {
  echoes_.received(m.agent, m.t_us, rx_us);
  const auto x = net::exchangeFor(m, me_, rx_us);
  if (!x) return;
  if (!own_stamps_.contains(x->t1_us)) {  // not to a status of this run: of the run before a restart
    ledger_.countAnswerNotOurs();
    return;
  }
  // It heard the status of ours stamped t1: sent that long ago, on the wall
  // (the stamps are swarm time, `rate` times the wall's). t1 comes from the
  // network: in doubles, so that no stamp overflows the difference.
  const double now = nowS();
  const double age_s = (static_cast<double>(rx_us) - static_cast<double>(x->t1_us)) * 1e-6 / cfg_.rate;
  if (const auto e = liveness_.answered(m.agent, now - age_s, now)) logLiveness(*e);
  if (x->t1_us <= rx_us) {  // a stamp of ours, not one from the future
    auto [it, first] = answered_t_us_.try_emplace(m.agent, x->t1_us);
    if (!first) it->second = std::max(it->second, x->t1_us);
  }
  auto& est = clock_of_[m.agent];
  const std::size_t rejected_before = est.rejected();
  const auto e = est.process(*x);
  ledger_.clock(m.agent, e, est.rejected() - rejected_before);
  if (!e) return;
  if (e->beyond(cfg_.max_clock_offset_s) && clock_warned_.insert(m.agent).second)
    log_->warn("agent {}: its swarm clock is {:+.3f} s from ours (within {:.3f} s), beyond max_clock_offset_s "
               "{} s: its measurements are that far off in time; synchronise the clocks (chrony, PTP) and "
               "check that every agent has the same epoch_unix and rate",
               m.agent, e->offset_s, e->uncertainty_s, cfg_.max_clock_offset_s);
  else if (std::abs(e->offset_s) <= cfg_.max_clock_offset_s && clock_warned_.erase(m.agent))
    log_->info("agent {}: its swarm clock is back within {} s of ours ({:+.3f} s)", m.agent,
               cfg_.max_clock_offset_s, e->offset_s);
}

void SwarmLink::receive(double timeout_s, const std::function<void(FusionItem)>& sink) {
  ws_->wait(timeout_s);
  for (auto& rd : readers_) {
    Readers& r = *rd;
    // Statuses first, stamped just after they are taken: the stamp is then
    // never before their arrival, as the clock exchange needs.
    // They are on loan (their answers are a sequence), returned at the end
    // of this scope.
    const auto statuses = r.st.loan<covor_msg_StatusMsg>();
    const std::int64_t rx_us = net::toMicros(swarm_now_());
    for (const covor_msg_StatusMsg* sm : statuses.samples()) {
      const covor_msg_StatusMsg& m = *sm;
      if (foreign(r, m) || m.agent == me_) continue;
      ledger_.count("status", false, net::statusCdrBytes(std::min<std::size_t>(m.echoes._length, net::kMaxStatusEchoes)));
      if (peers_.count(m.agent) == 0) {  // not of this swarm: no answer, no clock, no announcement
        ledger_.countMalformed();
        continue;
      }
      heard(m.agent, static_cast<bool>(m.done && m.complete));
      clockExchange(m, rx_us);
      sink({PeerStatus{m.agent, m.keyframes, m.inter_ranges, m.anchor_ranges, m.done, m.complete}, false, m.agent});
    }
    for (const auto& m : r.kf.take<covor_msg_KeyframeMsg>()) {
      if (foreign(r, m) || m.agent == me_) continue;  // our own, delivered locally (open swarm)
      ledger_.count("keyframes", false, net::kKeyframeCdrBytes);
      heard(m.agent);
      if (auto kf = net::fromMsg(m))
        sink({*kf, false, m.agent});
      else
        ledger_.countMalformed();
    }
    for (const auto& m : r.ir.take<covor_msg_InterRangeMsg>()) {
      if (foreign(r, m) || m.publisher == me_) continue;
      ledger_.count("inter_ranges", false, net::kInterRangeCdrBytes);
      heard(m.publisher);
      sink({net::fromMsg(m), false, m.publisher});
    }
    for (const auto& m : r.ar.take<covor_msg_AnchorRangeMsg>()) {
      if (foreign(r, m) || m.publisher == me_) continue;
      ledger_.count("anchor_ranges", false, net::kAnchorRangeCdrBytes);
      heard(m.publisher);
      sink({net::fromMsg(m), false, m.publisher});
    }
    for (const auto& m : r.hl.take<covor_msg_HelloMsg>()) {
      if (foreign(r, m) || m.agent == me_) continue;
      ledger_.count("hello", false, net::kHelloCdrBytes);
      if (!liveness_.peers().count(m.agent)) {  // not an agent of this swarm
        ledger_.countMalformed();
        continue;
      }
      heardHello(m);
    }
    for (const auto& m : r.rp.take<covor_msg_RepairRequestMsg>()) {
      if (foreign(r, m) || m.target != me_) continue;
      ledger_.count("repair", false, net::kRepairCdrBytes);
      if (peers_.count(m.requester) == 0) {  // not of this swarm: not served, no progress
        ledger_.countMalformed();
        continue;
      }
      heard(m.requester);
      const auto asked = std::make_pair(m.from_id, m.to_id);
      if (const auto [it, first] = last_request_.try_emplace(m.requester, asked); first || it->second != asked) {
        it->second = asked;
        ledger_.countNewRepair();
      }
      serveRepair(m.from_id, m.to_id);
    }
  }
  const double now = nowS();
  for (const auto& e : liveness_.check(now)) logLiveness(e);
  ledger_.links(liveness_, now);
}

void SwarmLink::serveRepair(std::uint32_t from, std::uint32_t to) {
  // Every reader gets a repair, so a keyframe sent again a moment ago (for
  // another peer's request) is not sent again; and one request is bounded,
  // whatever range it names.
  const auto now = Clock::now();
  std::size_t n = 0;
  for (auto it = sent_kf_.lower_bound(from); it != sent_kf_.end() && it->first <= to && n < kMaxRepair; ++it) {
    const auto at = resent_at_.find(it->first);
    if (at != resent_at_.end() && now - at->second < std::chrono::seconds(2)) continue;
    if (repair_due_.insert(it->first).second) ++n;
  }
  sendRepairs();
}

void SwarmLink::sendRepairs() {
  if (repair_due_.empty()) return;
  const auto now = Clock::now();
  while (!repair_due_.empty()) {
    const std::uint32_t id = *repair_due_.begin();
    if (!afford(net::kKeyframeCdrBytes)) break;  // the rest at the next flush
    repair_due_.erase(repair_due_.begin());
    resent_at_[id] = now;
    if (w_kf_repair_.write(&sent_kf_.at(id))) {
      wrote("keyframes");
      ledger_.count("keyframes", true, net::kKeyframeCdrBytes);
    } else {
      refused("keyframes", w_kf_repair_);  // the peer asks again
    }
  }
  w_kf_repair_.flush();
}

void SwarmLink::heard(fusion::AgentId peer, std::optional<bool> finished) {
  if (const auto e = liveness_.heard(peer, nowS(), finished)) logLiveness(*e);
}

void SwarmLink::logLiveness(const net::PeerLiveness::Event& e) {
  using C = net::PeerLiveness::Change;
  switch (e.change) {
    case C::kFirstHeard:
      log_->info("agent {}: first heard, {:.1f} s after the start", e.peer, e.silent_s);
      break;
    case C::kLost:
      log_->warn("agent {}: nothing heard for {:.0f} s: out of reach (its radio, its range, or its daemon). Carrying "
                 "on with what arrived; what it sends meanwhile follows when it is back",
                 e.peer, e.silent_s);
      break;
    case C::kBack:
      log_->info("agent {}: heard again after {:.1f} s of silence", e.peer, e.silent_s);
      break;
    case C::kLeft:
      log_->info("agent {}: silent since it finished", e.peer);
      break;
    case C::kDeaf:
      log_->warn("agent {}: heard, but it has answered none of our statuses for {:.0f} s: it does not hear us (a "
                 "one-way link: its radio reaches us, ours not it). What we send waits until it hears us again",
                 e.peer, e.silent_s);
      break;
    case C::kHearsAgain:
      log_->info("agent {}: hears us again (it answers our statuses)", e.peer);
      break;
    case C::kNeverHeard:
      if (protocol_warned_.count(e.peer))
        log_->warn("agent {}: nothing heard from it {:.0f} s after the start: it speaks another swarm protocol (its "
                   "hello, above)",
                   e.peer, e.silent_s);
      else
        log_->warn("agent {}: nothing heard from it {:.0f} s after the start: check that it runs, with DDS domain {}, "
                   "that the network reaches it (dds_network: interface, peers), and that it runs the same CoVOR "
                   "version",
                   e.peer, e.silent_s, cfg_.domain_id);
      break;
  }
}

void SwarmLink::leave(const Announcement& a, double ack_wait_s) {
  sendRepairs();
  drain();
  sendStatus(a);
  flushAll();
  // DDS waits for every matched reader, and one whose robot is out of reach
  // or does not hear us never acknowledges: a dead robot's readers stay
  // matched for the DDS lease (60 s). So the wait also ends once every peer
  // that hears us has answered this last status, or an earlier one that said
  // the same, in one of its own (the clock exchange's echo): it has our last
  // word. A peer that left just before us answered such an earlier one, and
  // will answer nothing more. Meanwhile the link goes on receiving, so that
  // those answers arrive, a peer falls silent, and repairs are served.
  const std::int64_t last = same_word_since_t_us_;
  const auto end = Clock::now() + std::chrono::duration<double>(ack_wait_s);
  for (;;) {
    if (!liveness_.anyHearsUs()) {
      log_->info("leaving without waiting for the last status to be acknowledged: no peer hears us");
      return;
    }
    bool unanswered = false;
    for (const auto& [p, st] : liveness_.peers()) {
      const auto it = answered_t_us_.find(p);
      if (net::PeerLiveness::hearsUs(st) && (it == answered_t_us_.end() || it->second < last))
        unanswered = true;
    }
    if (!unanswered) {
      log_->info("leaving: every peer that hears us answered the last status, or one that said the same");
      return;
    }
    if (dds_wait_for_acks(w_st_.get(), DDS_MSECS(50)) == DDS_RETCODE_OK || Clock::now() >= end) return;
    receive(0.05, [](FusionItem) {});  // the fusion has finished: what arrives now is not taken
    // The same last status again every status period: it answers the peers'
    // statuses, so that a peer leaving at the same time has its answer too.
    if (Clock::now() - last_status_ >= std::chrono::duration<double>(cfg_.status_period_s)) {
      sendStatus(a);
      flushAll();
    }
  }
}

}  // namespace covor::agent
