// covor-swarm-report: evaluates a swarm-sim output directory: per-agent ATE
// of each replica, replica agreement, agreement with the offline replay on
// the same seed, and the bandwidth report (with the CCM-SLAM / dSLAM model).
#include <nlohmann/json.hpp>
#include <spdlog/fmt/fmt.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "covor/agent/replay.h"
#include "covor/config/cli.h"
#include "covor/fusion/metrics.h"

using namespace covor;
namespace fs = std::filesystem;

namespace {
// Bandwidth model of map-sharing collaborative SLAM (docs/bandwidth.md).
struct VisualSlamModel {
  double features_per_kf = 2000;     // ORB-SLAM2 KITTI setting (nFeatures)
  double bytes_per_feature = 32 + 8 + 4;  // ORB descriptor, keypoint (2 floats), octave/angle
  double new_map_points_per_kf = 150;
  double bytes_per_map_point = 12 + 32 + 8;  // position, descriptor, normal/depth range (packed)
  double bow_bytes_per_kf = 2000 * 8;        // bag-of-words vector (word id + weight)
  double netvlad_bytes_per_kf = 128 * 4;     // place-recognition descriptor (dSLAM)
  double dslam_match_rate = 0.05;            // fraction of keyframes that trigger a relative-pose query
  double ccm(double kfs) const {
    return kfs * (features_per_kf * bytes_per_feature + new_map_points_per_kf * bytes_per_map_point + bow_bytes_per_kf);
  }
  double dslam(double kfs) const {
    return kfs * (netvlad_bytes_per_kf + dslam_match_rate * features_per_kf * bytes_per_feature);
  }
};
}  // namespace

int main(int argc, char** argv) {
  std::string out, gt_path, times_path;
  double agents_n = 4, seed_n = 1, uwb_rate = 1.0, wire_bytes = -1, wire_packets = -1, duration = 0;
  // The numeric options: each in [lo, hi] (whole for a count or a seed).
  struct Number {
    double lo, hi;
    bool whole;
    double* to;
  };
  const std::map<std::string, Number> numbers = {
      {"--agents", {1, 64, true, &agents_n}},        {"--seed", {0, 1e15, true, &seed_n}},
      {"--uwb-rate", {0.01, 100, false, &uwb_rate}}, {"--wire-bytes", {0, 1e15, false, &wire_bytes}},
      {"--wire-packets", {0, 1e15, false, &wire_packets}}, {"--duration", {0, 1e9, false, &duration}}};
  for (int i = 1; i < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::printf(
          "usage: covor-swarm-report --out DIR --gt FILE [--times FILE] [--agents K] [--seed N]\n"
          "                          [--uwb-rate HZ] [--wire-bytes B --wire-packets P --duration S]\n"
          "Reports on a swarm run's output directory (scripts/swarm-sim writes one): each\n"
          "agent's ATE in its own replica and in every other, the agreement with the\n"
          "offline replay on the same seed, the replicas' agreement, the clocks, how each\n"
          "agent left, and the bandwidth against visual collaborative SLAM. Writes\n"
          "DIR/report.json; exits 1 when an output is missing or incomplete.\n\n"
          "  --out DIR        the run's directory (agent_<k>/, gt/)\n"
          "  --gt FILE        the ground truth (KITTI poses or TUM), --times its times.txt\n"
          "  --agents K       agents of the scenario (default 4), --seed its seed (default 1)\n"
          "  --uwb-rate HZ    ranging epochs per second (default 1)\n"
          "  --wire-bytes B, --wire-packets P, --duration S\n"
          "                   what the network carried (IP packets and bytes in S seconds)\n");
      return 0;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "covor-swarm-report: %s needs a value (--help)\n", a.c_str());
      return 2;
    }
    const std::string v = argv[i + 1];
    if (a == "--out") {
      out = v;
    } else if (a == "--gt") {
      gt_path = v;
    } else if (a == "--times") {
      times_path = v;
    } else if (const auto n = numbers.find(a); n != numbers.end()) {
      const Number& num = n->second;
      const auto x = config::parseNumberIn(v.c_str(), num.lo, num.hi, num.whole);
      if (!x) {
        std::fprintf(stderr, "covor-swarm-report: %s: expected %s in [%g, %g], got '%s'\n", a.c_str(),
                     num.whole ? "a whole number" : "a number", num.lo, num.hi, v.c_str());
        return 2;
      }
      *num.to = *x;
    } else {
      std::fprintf(stderr, "covor-swarm-report: unknown option %s\n", a.c_str());
      return 2;
    }
  }
  const int agents = static_cast<int>(agents_n);
  const auto seed = static_cast<std::uint64_t>(seed_n);
  try {
    const vo::Trajectory gt = vo::readAny(gt_path, times_path);
    agent::ScenarioConfig sc;
    sc.agents = agents;
    sc.seed = seed;
    sc.uwb.rate_hz = uwb_rate;
    sc.anchors = {agent::defaultAnchor()};
    const agent::Scenario s = agent::buildScenario(gt, sc);
    // Offline replay on the same seed (the reference for the daemon's ATE).
    agent::ReplayConfig rc;
    rc.run_batch = false;
    rc.wire_form = true;  // as the daemons insert the measurements
    const agent::ModeResult offline = agent::runMode(s, rc, agent::Mode::kVoInterAnchor, nullptr);

    fs::create_directories(fs::path(out) / "gt");
    std::map<fusion::AgentId, vo::Trajectory> truth;
    for (const auto& a : s.agents) {
      for (const auto& e : agent::agentKeyframes(s, a.id)) truth[a.id].push_back({e.t, e.S_G_C_true});
      vo::writeTum((fs::path(out) / "gt" / ("agent_" + std::to_string(a.id) + ".tum")).string(), truth[a.id]);
    }
    nlohmann::json report;
    report["seed"] = seed;
    report["agents_n"] = agents;
    nlohmann::json ja = nlohmann::json::array();
    double max_disagreement = 0;
    double offline_max_diff = 0;  // of any own replica's keyframe from the offline replay's
    std::size_t missing = 0;
    nlohmann::json incomplete = nlohmann::json::array();  // of the trajectories written
    std::string incomplete_lines;
    std::map<int, std::map<fusion::AgentId, vo::Trajectory>> est;  // replica -> agent -> trajectory
    for (int k = 1; k <= agents; ++k)
      for (const auto& a : s.agents) {
        const auto p = fs::path(out) / ("agent_" + std::to_string(k)) / ("agent_" + std::to_string(a.id) + ".tum");
        if (fs::exists(p)) {
          est[k][a.id] = vo::readTum(p.string());
        } else {
          ++missing;
        }
      }
    std::printf("agent  keyframes  ATE own replica [m]  ATE offline replay [m]  diff   ATE in every replica [m]\n");
    for (const auto& a : s.agents) {
      nlohmann::json j;
      j["id"] = a.id;
      std::vector<Eigen::Vector3d> g;
      for (const auto& p : truth[a.id]) g.push_back(p.S_W_C.translation());
      auto ateOf = [&](const vo::Trajectory& t) {
        std::vector<Eigen::Vector3d> e;
        for (const auto& p : t) e.push_back(p.S_W_C.translation());
        if (e.size() != g.size()) return std::numeric_limits<double>::quiet_NaN();
        return fusion::ateRmse(e, g);
      };
      const double off = ateOf(offline.incremental.at(a.id));
      std::vector<double> per_replica;
      for (int k = 1; k <= agents; ++k) {
        auto it = est[k].find(a.id);
        per_replica.push_back(it == est[k].end() ? std::numeric_limits<double>::quiet_NaN() : ateOf(it->second));
      }
      const double own = per_replica[a.id - 1];
      // The largest position difference of two estimates of the same keyframes
      // (infinite when they do not hold the same number).
      auto difference = [](const vo::Trajectory& x, const vo::Trajectory& y) {
        if (x.size() != y.size()) return static_cast<double>(INFINITY);
        double d = 0.0;
        for (std::size_t n = 0; n < x.size(); ++n)
          d = std::max(d, (x[n].S_W_C.translation() - y[n].S_W_C.translation()).norm());
        return d;
      };
      // Of the keyframes that both hold, matched by their stamps: two replicas
      // agree on what they hold even when one of them is incomplete (counted
      // in incomplete_outputs).
      auto commonDifference = [](const vo::Trajectory& x, const vo::Trajectory& y) {
        std::map<double, Eigen::Vector3d> at;
        for (const auto& p : y) at[p.t] = p.S_W_C.translation();
        double d = 0.0;
        for (const auto& p : x)
          if (const auto it = at.find(p.t); it != at.end()) d = std::max(d, (p.S_W_C.translation() - it->second).norm());
        return d;
      };
      // Replica agreement: every replica's estimate of this agent's keyframes.
      for (int k1 = 1; k1 <= agents; ++k1)
        for (int k2 = k1 + 1; k2 <= agents; ++k2) {
          auto i1 = est[k1].find(a.id), i2 = est[k2].find(a.id);
          if (i1 == est[k1].end() || i2 == est[k2].end()) continue;
          max_disagreement = std::max(max_disagreement, commonDifference(i1->second, i2->second));
        }
      // A replica that holds fewer (or more) of this agent's keyframes than the
      // agent had.
      for (int k = 1; k <= agents; ++k)
        if (const auto it = est[k].find(a.id); it != est[k].end() && it->second.size() != truth[a.id].size()) {
          incomplete.push_back({{"replica", k}, {"agent", a.id}, {"keyframes", it->second.size()},
                                {"of", truth[a.id].size()}});
          incomplete_lines += fmt::format("  replica {} holds {} of agent {}'s {} keyframes\n", k,
                                          it->second.size(), a.id, truth[a.id].size());
        }
      // The own replica against the offline replay, keyframe by keyframe: the
      // same measurements in the same wire form give the same estimate, to the
      // trajectory file's 1 µm.
      const auto& mine = est[static_cast<int>(a.id)];
      const auto it_own = mine.find(a.id);
      const double off_diff =
          it_own == mine.end() ? static_cast<double>(INFINITY) : difference(it_own->second, offline.incremental.at(a.id));
      offline_max_diff = std::max(offline_max_diff, off_diff);
      j["offline_max_difference_m"] = off_diff;
      j["keyframes"] = truth[a.id].size();
      j["ate_m"] = own;
      j["ate_offline_m"] = off;
      j["ate_rel_diff"] = std::abs(own - off) / off;
      j["ate_every_replica_m"] = per_replica;
      ja.push_back(j);
      // A replica that wrote no trajectory of this agent: "missing"; an
      // incomplete one: "incomplete".
      auto cell = [](double v, int width, bool written = false) {
        return std::isfinite(v) ? fmt::format("{:{}.3f}", v, width)
                                : fmt::format("{:>{}}", written ? "incomplete" : "missing", width);
      };
      std::printf("%5u %10zu %s %s %s  ", a.id, truth[a.id].size(), cell(own, 20).c_str(), cell(off, 23).c_str(),
                  std::isfinite(own) ? fmt::format("{:5.1f}%", 100.0 * std::abs(own - off) / off).c_str() : "     -");
      for (int k = 1; k <= agents; ++k)
        std::printf(" %s", cell(per_replica[static_cast<std::size_t>(k - 1)], 0, est[k].count(a.id) > 0).c_str());
      std::printf("\n");
    }
    report["agents"] = ja;
    report["replica_max_disagreement_m"] = max_disagreement;
    report["offline_max_difference_m"] = offline_max_diff;
    report["missing_outputs"] = missing;
    report["incomplete_outputs"] = incomplete;
    std::printf("replica agreement: max position difference between replicas %.6f m (%zu outputs missing, %zu "
                "incomplete); from the offline replay %.6f m\n%s",
                max_disagreement, missing, incomplete.size(), offline_max_diff, incomplete_lines.c_str());

    // Every agent's final status.json.
    std::map<int, nlohmann::json> statuses;
    for (int k = 1; k <= agents; ++k) {
      const auto p = fs::path(out) / ("agent_" + std::to_string(k)) / "status.json";
      if (!fs::exists(p)) continue;
      std::ifstream f(p);
      statuses[k] = nlohmann::json::parse(f);
    }

    // Clocks: each agent's measured offset of every peer's swarm clock
    // (docs/clocks.md). On one host the truth is 0 unless a drill shifted one.
    {
      nlohmann::json pairs = nlohmann::json::array();
      // A measurement says that the clocks are at least |offset| - uncertainty
      // apart: the largest of that is the offset that is certain. One of a
      // long round trip (while discovery settles, on a congested radio)
      // may be seconds with an uncertainty of seconds: the loosest is named.
      struct Pair {
        int agent = 0, peer = 0;
        double offset_ms = 0, uncertainty_ms = 0;
      };
      const auto certain = [](const Pair& q) { return std::max(0.0, std::abs(q.offset_ms) - q.uncertainty_ms); };
      std::optional<Pair> largest, loosest;
      double max_abs = 0;
      int beyond = 0;
      for (const auto& [k, st] : statuses) {
        if (!st.contains("clocks")) continue;
        for (const auto& [peer, c] : st.at("clocks").at("peers").items()) {
          const double off = c.at("offset_ms").get<double>(), unc = c.at("uncertainty_ms").get<double>();
          const bool out_of_limit = c.at("beyond_limit").get<bool>();
          pairs.push_back({{"agent", k}, {"peer", std::stoi(peer)}, {"offset_ms", off}, {"uncertainty_ms", unc},
                           {"beyond_limit", out_of_limit}});
          beyond += out_of_limit ? 1 : 0;
          max_abs = std::max(max_abs, std::abs(off));
          const Pair p{k, std::stoi(peer), off, unc};
          if (!largest || certain(p) > certain(*largest) ||
              (certain(p) == certain(*largest) && unc < largest->uncertainty_ms))
            largest = p;
          if (!loosest || unc > loosest->uncertainty_ms) loosest = p;
        }
      }
      const double certain_ms = largest ? certain(*largest) : 0.0;
      report["clocks"] = {{"pairs", pairs},
                          {"max_abs_offset_ms", max_abs},
                          {"max_certain_offset_ms", certain_ms},
                          {"max_uncertainty_ms", loosest ? loosest->uncertainty_ms : 0.0},
                          {"beyond_limit", beyond}};
      if (largest)
        std::printf("clocks: %zu agent pairs measured, %d beyond max_clock_offset_s; apart by at least %.2f ms "
                    "(agent %d of agent %d: %+.2f ms +- %.2f ms); the loosest: agent %d of agent %d, %+.2f ms +- "
                    "%.2f ms (swarm time)\n",
                    pairs.size(), beyond, certain_ms, largest->peer, largest->agent, largest->offset_ms,
                    largest->uncertainty_ms, loosest->peer, loosest->agent, loosest->offset_ms,
                    loosest->uncertainty_ms);
      else
        std::printf("clocks: no agent pair measured\n");
    }

    // What each agent runs and the set-up it fingerprints (the hellos,
    // docs/messages.md, "Versions"), and the peers each heard of another.
    {
      std::set<std::string> versions, setups;
      // Each part of the set-up (status.json "setup_parts"): its values among the agents.
      std::map<std::string, std::set<std::string>> parts;
      int mismatches = 0;
      for (const auto& [k, st] : statuses) {
        versions.insert(st.value("version", std::string("?")) + " (protocol " +
                        std::to_string(st.value("swarm_protocol", 0)) + ")");
        setups.insert(st.value("setup_fingerprint", std::string("?")));
        if (st.contains("setup_parts") && st.at("setup_parts").is_object())
          for (const auto& [part, v] : st.at("setup_parts").items()) parts[part].insert(v.dump());
        for (const auto& [peer, p] : st.at("peers").items())
          mismatches += !p.value("setup_matches", true) || !p.value("protocol_matches", true);
      }
      auto joined = [](const std::set<std::string>& items) {
        std::string text;
        for (const auto& v : items) text += (text.empty() ? "" : ", ") + v;
        return text;
      };
      std::set<std::string> differ;
      for (const auto& [part, values] : parts)
        if (values.size() > 1) differ.insert(part == "fusion_settings" ? "fusion settings" : part);
      report["setup"] = {{"versions", versions},
                         {"fingerprints", setups},
                         {"parts_that_differ", differ},
                         {"peers_that_differ", mismatches}};
      const std::string how = setups.size() == 1 ? ""
                              : differ.empty()    ? " (they differ)"
                                                  : " (they differ in: " + joined(differ) + ")";
      if (statuses.empty())
        std::printf("set-up: unknown (no agent wrote a status.json)\n");
      else
        std::printf("set-up: CoVOR %s; swarm set-up fingerprint%s %s%s; %d peers heard of with another\n",
                    joined(versions).c_str(), setups.size() == 1 ? "" : "s", joined(setups).c_str(), how.c_str(),
                    mismatches);
    }

    // How each agent left (status.json "mission_end"; agent/linger.h): with
    // every peer complete, or after linger_s without progress, linger_max_s,
    // or a stop; and how long after its own sources ended.
    {
      nlohmann::json ends = nlohmann::json::array();
      std::map<std::string, std::vector<int>> by;
      std::vector<std::string> waiting;  // what held a linger that ended it
      std::vector<std::string> restarts;  // the agents that started from their journals
      double longest = 0;
      for (const auto& [k, st] : statuses) {
        if (!st.contains("mission_end")) continue;  // a version before 0.2.10
        const auto& e = st.at("mission_end");
        const std::string left = e.value("left", std::string());
        const double waited = e.value("waited_s", 0.0);
        const auto waiting_for = e.value("waiting_for", std::vector<std::string>());
        const nlohmann::json journal = st.value("journal", nlohmann::json::object());
        const auto restored = journal.value("restored", std::uint64_t{0});
        const auto restored_statuses = journal.value("restored_statuses", std::uint64_t{0});
        if (restored + restored_statuses > 0)
          restarts.push_back("agent " + std::to_string(k) + " started from its journal: " + std::to_string(restored) +
                             " measurements, " + std::to_string(restored_statuses) +
                             (restored_statuses == 1 ? " status" : " statuses"));
        ends.push_back({{"agent", k}, {"left", left}, {"waited_s", waited}, {"waiting_for", waiting_for},
                        {"restored", restored}, {"restored_statuses", restored_statuses}});
        by[left.empty() ? "running" : left].push_back(k);
        longest = std::max(longest, waited);
        for (const auto& w : waiting_for) waiting.push_back("agent " + std::to_string(k) + " waited for " + w);
      }
      report["mission_end"] = ends;
      std::string text;
      for (const auto& [left, ks] : by) {
        std::string ids;
        for (int k : ks) ids += (ids.empty() ? "" : " ") + std::to_string(k);
        text += (text.empty() ? "" : "; ") + left + ": agent" + (ks.size() == 1 ? " " : "s ") + ids;
      }
      if (!ends.empty())
        std::printf("mission end: %s (the longest wait for the peers %.1f s after the own sources ended)\n",
                    text.c_str(), longest);
      for (const auto& w : waiting) std::printf("  %s\n", w.c_str());
      for (const auto& r : restarts) std::printf("  %s\n", r.c_str());
    }

    // The ranges at the final estimate, per link (status.json "range_residuals",
    // docs/uwb_model.md): the same in every replica that holds the same
    // measurements, so the first agent's; the link most off and the noisiest.
    for (const auto& [k, st] : statuses) {
      if (!st.contains("range_residuals")) continue;  // not final, or a version before 0.2.13
      const auto& links = st.at("range_residuals");
      report["range_residuals"] = {{"agent", k}, {"links", links}};
      const nlohmann::json* off = nullptr;
      const nlohmann::json* noisy = nullptr;
      std::uint64_t ranges = 0, gated = 0;
      for (const auto& l : links) {
        ranges += l.value("ranges", std::uint64_t{0});
        gated += l.value("gated", std::uint64_t{0});
        if (l.value("ranges", 0) - l.value("gated", 0) < 10) continue;  // too few to say
        // The innovation (measured - predicted) holds the bias: its mean is the offset.
        if (!off || std::abs(l.value("mean_m", 0.0)) > std::abs(off->value("mean_m", 0.0))) off = &l;
        if (!noisy || l.value("std_m", 0.0) > noisy->value("std_m", 0.0)) noisy = &l;
      }
      std::printf("ranges at agent %d's final estimate: %zu links, %llu ranges, %llu gated", k, links.size(),
                  static_cast<unsigned long long>(ranges), static_cast<unsigned long long>(gated));
      if (off && noisy)
        std::printf("; most off: %s (innovation mean %+.3f m); noisiest: %s (std %.3f m)",
                    off->value("link", std::string()).c_str(), off->value("mean_m", 0.0),
                    noisy->value("link", std::string()).c_str(), noisy->value("std_m", 0.0));
      std::printf("\n");
      break;
    }

    // Loss and its remedies (docs/messages.md, "Loss"): repairs asked, keyframes
    // sent again to serve them, and writes that DDS refused (retried).
    {
      double repairs = 0, kf_sent = 0, kf_published = 0, refused = 0;
      for (const auto& [k, st] : statuses) {
        const auto& tr = st.at("traffic");
        if (tr.contains("repair")) repairs += tr.at("repair").at("samples_out").get<double>();
        if (tr.contains("keyframes")) kf_sent += tr.at("keyframes").at("samples_out").get<double>();
        kf_published += st.at("published").at("keyframes").get<double>();
        for (const auto& [topic, t] : tr.items()) refused += t.value("write_failures", 0.0);
      }
      report["network"] = {{"repair_requests", repairs},
                           {"keyframes_sent_again", kf_sent - kf_published},
                           {"writes_refused", refused}};
      std::printf("network: %.0f repair requests, %.0f keyframes sent again, %.0f writes refused by DDS\n", repairs,
                  kf_sent - kf_published, refused);
    }

    // Bandwidth: payload counts from every agent's status, wire bytes measured.
    std::map<std::string, std::pair<double, double>> topics;  // samples, bytes (out)
    double kfs_total = 0;
    for (const auto& entry : statuses) {
      const nlohmann::json& st = entry.second;
      for (auto it = st.at("traffic").begin(); it != st.at("traffic").end(); ++it) {
        topics[it.key()].first += it.value().at("samples_out").get<double>();
        topics[it.key()].second += it.value().at("bytes_out").get<double>();
      }
      kfs_total += st.at("published").at("keyframes").get<double>();
    }
    if (kfs_total <= 0) {
      // Nothing to divide by: the agents published nothing (they failed to start, or ran no source).
      std::printf("\nbandwidth: no agent published a keyframe (see the agents' logs)\n");
      report["bandwidth"] = nullptr;
    } else {
      nlohmann::json bw;
      double payload = 0;
      std::printf("\nbandwidth (sent, all agents)   samples    payload bytes   bytes/keyframe\n");
      for (const auto& [name, v] : topics) {
        payload += v.second;
        bw["topics"][name] = {{"samples", v.first}, {"payload_bytes", v.second},
                              {"payload_bytes_per_keyframe", v.second / kfs_total}};
        std::printf("%-28s %10.0f %15.0f %16.1f\n", name.c_str(), v.first, v.second, v.second / kfs_total);
      }
      bw["keyframes"] = kfs_total;
      bw["payload_bytes"] = payload;
      bw["payload_bytes_per_keyframe"] = payload / kfs_total;
      // Loopback counts every datagram once on transmit, as IP + UDP + RTPS:
      // loopback_xmit counts the bytes after eth_type_trans has taken the
      // 14-byte link header off (10 datagrams of 100 B count 1,280 B).
      const double per_keyframe = wire_bytes >= 0 ? wire_bytes / kfs_total : payload / kfs_total;
      if (wire_bytes >= 0) {
        const double rtps_per_keyframe = (wire_bytes - 28.0 * wire_packets) / kfs_total;
        bw["wire_bytes_lo"] = wire_bytes;
        bw["wire_packets"] = wire_packets;
        bw["wire_ip_bytes"] = wire_bytes;
        bw["wire_ip_bytes_per_keyframe"] = per_keyframe;
        bw["wire_rtps_bytes_per_keyframe"] = rtps_per_keyframe;
        bw["duration_s"] = duration;
        if (duration > 0) bw["wire_ip_bytes_per_s"] = wire_bytes / duration;
        std::printf("wire (IP+UDP+RTPS incl. discovery and heartbeats): %.0f bytes in %.0f packets = %.1f bytes per "
                    "keyframe (%.1f without IP/UDP headers)%s\n",
                    wire_bytes, wire_packets, per_keyframe, rtps_per_keyframe,
                    duration > 0 ? (", " + std::to_string(static_cast<long>(wire_bytes / duration)) + " B/s").c_str()
                                 : "");
      }
      const VisualSlamModel model;
      nlohmann::json curve = nlohmann::json::array();
      for (double n : {100.0, 250.0, 500.0, 1000.0, 1500.0, 2000.0}) {
        const double covor = n * per_keyframe;
        curve.push_back({{"keyframes", n}, {"covor_bytes", covor}, {"ccm_slam_bytes", model.ccm(n)},
                         {"dslam_bytes", model.dslam(n)}});
      }
      bw["vs_visual_cslam"] = curve;
      std::printf("per keyframe: CoVOR %.0f B, CCM-SLAM model %.0f B, dSLAM model %.0f B\n",
                  per_keyframe, model.ccm(1), model.dslam(1));
      report["bandwidth"] = bw;
    }
    std::ofstream o(fs::path(out) / "report.json");
    o << report.dump(2) << '\n';
    std::printf("wrote %s/report.json\n", out.c_str());
    // Exit 1 when a replica wrote no trajectory of an agent or an incomplete one.
    return (missing == 0 && incomplete.empty() && std::isfinite(max_disagreement)) ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-swarm-report: %s\n", e.what());
    return 1;
  }
}
