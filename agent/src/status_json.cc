#include "covor/agent/status_json.h"

#include <fmt/format.h>

#include "covor/agent/agent_config.h"
#include "covor/agent/journal.h"
#include "covor/net/messages.h"
#include "covor/vo/live_camera.h"

namespace covor::agent {

nlohmann::json keyframesJson(const fusion::SwarmGraph& g) {
  nlohmann::json kfs = nlohmann::json::object();
  for (fusion::AgentId a : g.agentIds()) kfs[std::to_string(a)] = g.numActive(a);
  return kfs;
}

nlohmann::json countersJson(const fusion::SwarmGraph& g) {
  const auto& c = g.counters();
  nlohmann::json rej = nlohmann::json::object();
  for (std::size_t i = 0; i < c.rejected.size(); ++i)
    if (c.rejected[i]) rej[fusion::toString(static_cast<fusion::Reject>(i))] = c.rejected[i];
  return {{"keyframes", c.keyframes}, {"inter_ranges", c.inter_ranges}, {"anchor_ranges", c.anchor_ranges},
          {"duplicates", c.duplicates}, {"gated", c.gated},          {"pending", g.numPending()},
          {"rejected", rej}};
}

nlohmann::json peersJson(const Replica& rep, const LinkLedger::Snapshot& traffic) {
  nlohmann::json pj = nlohmann::json::object();
  for (const auto& [a, p] : rep.peers())
    pj[std::to_string(a)] = {{"keyframes", p.keyframes}, {"inter_ranges", p.inter_ranges},
                             {"anchor_ranges", p.anchor_ranges}, {"done", p.done},
                             {"complete", p.complete}, {"heard_before_start", rep.heardBeforeStart(a)}};
  // Whether each peer is heard from (net/peer_liveness.h): a peer never heard
  // from appears here too.
  for (const auto& [a, l] : traffic.links) {
    auto& o = pj[std::to_string(a)];
    o["heard"] = l.silent_s.has_value();
    o["silent_s"] = l.silent_s ? nlohmann::json(*l.silent_s) : nlohmann::json();
    o["out_of_reach"] = l.lost;
    o["outages"] = l.outages;
    o["longest_silence_s"] = l.longest_silence_s;
    o["hears_us"] = l.hears_us;
    o["one_way_spells"] = l.one_way_spells;
  }
  // What each peer said it runs (its hello).
  for (const auto& [a, h] : traffic.hellos) {
    auto& o = pj[std::to_string(a)];
    o["version"] = h.version;
    o["protocol"] = h.protocol;
    o["protocol_matches"] = h.protocol == net::kSwarmProtocol;
    o["setup_matches"] = h.setup_matches;
    o["setup_fingerprint"] = fmt::format("{:016x}", h.setup);
  }
  return pj;
}

nlohmann::json fusionJson(const fusion::FusionSolver& solver, const FusionTally& tally,
                          const fusion::SwarmGraph& g) {
  nlohmann::json scale_observed = nlohmann::json::object();
  for (fusion::AgentId a : g.agentIds()) scale_observed[std::to_string(a)] = solver.initialised(a);
  return {{"scale_observed", scale_observed},
          {"updates", tally.updates},
          {"solves", tally.solves},
          {"full_solves", tally.full_solves},
          {"reacquired_agents", tally.reacquired},
          {"local_recoveries", tally.local_recoveries},
          {"canonical_recoveries", tally.canonical_recoveries},
          {"bounded_instead_of_whole", tally.bounded_instead_of_whole},
          {"fusion_ms", tally.fusion_ms}};
}

nlohmann::json journalJson(const JournalWriter& w, const JournalLoad& load, const JournalReport& r) {
  return {{"path", w.path()},
          {"records_written", w.recordsWritten()},
          {"statuses_written", w.statusesWritten()},
          {"records_synced", w.recordsSynced()},
          {"records_lost", w.recordsLost()},
          {"bytes", w.bytes()},
          {"format", w.version()},
          {"restored", r.restored},
          {"restored_statuses", r.restored_statuses},
          {"restore_solve", r.restore.solve},
          {"restore_ms", r.restore.ms},
          {"restore_arrivals", r.restore.arrivals},
          {"torn_bytes", load.torn_bytes},
          {"damaged_bytes", load.damaged_bytes},
          {"damaged_copy", load.damaged_copy},
          {"records_pending", w.recordsPending()},
          {"write_failures", w.writeFailures()},
          {"stopped", w.stopped()},
          {"error", w.error()}};
}

nlohmann::json uwbJson(const AgentConfig& cfg, const ranging::SourceStats& s, std::uint64_t likely_nlos) {
  const auto& d = s.decode;
  nlohmann::json uj = {{"source", cfg.ranging_source},
                       {"lines", d.lines},
                       {"samples", d.samples},
                       {"rejected",
                        {{"garbled", d.garbled},
                         {"bad_checksum", d.bad_checksum},
                         {"impossible", d.impossible},
                         {"backwards", d.backwards},
                         {"too_long", d.too_long},
                         {"clock_back", d.clock_back},
                         {"foreign", d.foreign},
                         {"future", d.future}}},
                       {"likely_nlos", likely_nlos}};
  const auto connection = [&] {  // a live source: a device or a pipe
    uj["connected"] = s.connected;
    uj["error"] = s.error;
    uj["opens"] = s.reopens;
    uj["open_failures"] = s.open_failures;
  };
  if (cfg.ranging_source == "csv") uj["path"] = cfg.csv_path;
  if (cfg.ranging_source == "pipe") {
    uj["path"] = cfg.pipe.path;
    connection();  // connected: a writer has it open
    uj["writers_left"] = s.disconnects;
    // Arrival minus stamp: the writer's delay; below 0, stamps ahead of this host's clock.
    const auto& l = s.arrival_lag;
    uj["arrival_lag_s"] = cfg.pipe.stamp_on_arrival || l.n == 0
                              ? nlohmann::json()
                              : nlohmann::json{{"min", l.min_s}, {"mean", l.mean_s()}, {"max", l.max_s}};
    uj["stamped_ahead"] = l.ahead;
  }
  if (cfg.ranging_source == "serial") {
    uj["device"] = cfg.serial.device;
    uj["protocol"] = cfg.serial.protocol;
    connection();
    uj["disconnects"] = s.disconnects;
    uj["device_resets"] = d.device_resets;
    uj["host_clock_steps"] = d.host_clock_steps;
    uj["device_skew_ppm"] = s.device_skew_ppm ? nlohmann::json(*s.device_skew_ppm) : nlohmann::json();
  }
  return uj;
}

nlohmann::json cameraJson(const AgentConfig& cfg, const vo::LiveCameraStats& s, std::uint64_t dropped,
                          int tracking_losses) {
  return {{"device", cfg.camera.device},     {"connected", s.connected},
          {"frames", s.frames},              {"dropped", dropped},
          {"opens", s.opens},                {"open_failures", s.open_failures},
          {"read_failures", s.read_failures}, {"rejected_size", s.rejected_size},
          {"rejected_format", s.rejected_format}, {"rejected_time", s.rejected_time},
          {"tracking_losses", tracking_losses}};
}

nlohmann::json rosOdometryJson(const AgentConfig& cfg, const RosOdometryStats& s, const std::string& dds_topic,
                               double now) {
  nlohmann::json rj = nlohmann::json::object();
  for (int k = 0; k < static_cast<int>(vo::PoseReject::kCount); ++k)
    rj[vo::toString(static_cast<vo::PoseReject>(k))] = s.ext.rejected[static_cast<std::size_t>(k)];
  nlohmann::json causes = nlohmann::json::object();
  for (int k = 0; k < static_cast<int>(vo::Relink::kCount); ++k)
    causes[vo::toString(static_cast<vo::Relink>(k))] = s.ext.relinks_by[static_cast<std::size_t>(k)];
  return {{"source", "ros2"},
          {"topic", cfg.ros2.topic},
          {"type", cfg.ros2.type},
          {"dds_topic", dds_topic},
          {"domain_id", cfg.ros2.domain_id},
          {"publishers", s.publishers},
          {"refused_publishers", s.refused_publishers},
          {"messages", s.messages},
          {"poses", s.ext.poses},
          {"keyframes", s.ext.keyframes},
          {"relinks", s.ext.relinks},
          {"relink_causes", causes},
          {"resume", !s.ext.resume_continued   ? nlohmann::json()
                     : *s.ext.resume_continued ? nlohmann::json("continued")
                                               : nlohmann::json("re-linked")},
          {"rejected", rj},
          {"lost", s.lost},
          {"last_pose_age_s", s.last_pose_t ? nlohmann::json(now - *s.last_pose_t) : nlohmann::json()}};
}

nlohmann::json clocksJson(const LinkLedger::Snapshot& traffic, double max_clock_offset_s) {
  nlohmann::json cj = nlohmann::json::object();
  for (const auto& [a, e] : traffic.clocks)
    cj[std::to_string(a)] = {{"offset_ms", e.offset_s * 1e3},
                             {"uncertainty_ms", e.uncertainty_s * 1e3},
                             {"round_trip_ms", e.round_trip_s * 1e3},
                             {"longest_round_trip_ms", e.longest_round_trip_s * 1e3},
                             {"exchanges", e.exchanges},
                             {"answers", e.answers},
                             {"beyond_limit", e.beyond(max_clock_offset_s)}};
  return {{"max_offset_ms", max_clock_offset_s * 1e3},
          {"peers", cj},
          {"rejected_exchanges", traffic.clock_rejected},
          {"answers_not_ours", traffic.clock_not_ours}};
}

nlohmann::json trafficJson(const LinkLedger::Snapshot& traffic) {
  nlohmann::json tj = nlohmann::json::object();
  for (const auto& [name, t] : traffic.topics)
    tj[name] = {{"samples_out", t.samples_out}, {"bytes_out", t.bytes_out}, {"samples_in", t.samples_in},
                {"bytes_in", t.bytes_in}, {"write_failures", t.write_failures}};
  const auto& r = traffic.radio;
  return {{"traffic", tj},
          {"radio",
           {{"budget_kbit_s", r.budget_kbit_s},
            {"waiting", r.waiting},
            {"waiting_repairs", r.waiting_repairs},
            {"oldest_wait_s", r.oldest_wait_s},
            {"longest_wait_s", r.longest_wait_s},
            {"waited", r.waited}}},
          {"malformed_messages", traffic.malformed},
          // of traffic.repair.samples_in: not a repeat of the requester's last
          {"repair_requests_new", traffic.repairs_new},
          {"foreign_id_samples", traffic.foreign}};
}

}  // namespace covor::agent
