#!/usr/bin/env bash
# Multi-process swarm test on loopback: runs scripts/swarm-sim with the given
# options and asserts replica agreement, accuracy against the offline replay,
# and (with --rogue) that bad samples were rejected and counted.
set -euo pipefail
root="$1"; build="$2"; name="$3"; shift 3
out="$build/swarm_tests/$name"
COVOR_BUILD_DIR="$build" "$root/scripts/swarm-sim" --out "$out" "$@"
/usr/bin/python3 - "$out" "$@" <<'PY'
import glob, json, math, os, sys
out, args = sys.argv[1], sys.argv[2:]
r = json.load(open(out + "/report.json"))
ok = True
def check(cond, what):
    global ok
    print(("PASS " if cond else "FAIL ") + what)
    ok = ok and cond
check(r["missing_outputs"] == 0, "every agent wrote every trajectory")
check(not r["incomplete_outputs"], "every replica holds every keyframe of every agent (%s)" % r["incomplete_outputs"])
# How each agent left: with every peer complete. Under loss a peer's last
# status (it says complete) can be lost for good while the peer waits up to
# 15 s for its acknowledgement (docs/messages.md, "Discovery"); an agent that never
# heard it leaves once nothing has progressed for linger_s.
ends = {e["agent"]: e for e in r["mission_end"]}
allowed = ("complete", "linger_s") if "--loss" in args else ("complete",)
check(sorted(ends) == list(range(1, len(r["agents"]) + 1)) and all(e["left"] in allowed for e in ends.values()),
      "every agent left with every peer complete%s (%s)" % (" or after linger_s" if len(allowed) > 1 else "",
      ", ".join("%d: %s after %.1f s" % (k, e["left"], e["waited_s"]) for k, e in sorted(ends.items()))))
check(r["replica_max_disagreement_m"] <= 1e-6, "the replicas agree to the trajectory file's 1 um (max %.2e m)" % r["replica_max_disagreement_m"])
for a in r["agents"]:
    if "--clock-offset" in args:  # not the offline replay's measurement times: only reported
        print("agent %d ATE %.3f m (the offline replay, clocks in step: %.3f m)" % (a["id"], a["ate_m"], a["ate_offline_m"]))
        continue
    check(a["ate_rel_diff"] <= 0.05, "agent %d ATE %.3f m within 5%% of the offline replay %.3f m" % (a["id"], a["ate_m"], a["ate_offline_m"]))
    # The same measurements in the same wire form: the offline replay's very
    # estimate, keyframe by keyframe, whatever the network, losses and restarts.
    check(a["offline_max_difference_m"] <= 1e-6, "agent %d: every keyframe where the offline replay has it (%.2e m)"
          % (a["id"], a["offline_max_difference_m"]))
    check(a["ate_m"] < 6.0, "agent %d ATE %.3f m < 6 m" % (a["id"], a["ate_m"]))
for f in sorted(glob.glob(out + "/agent_*/status.json")):
    s = json.load(open(f))
    diag = s.get("latest_covariance_diag", [])
    check(len(diag) == 7 and all(v > 0 for v in diag), "%s: latest covariance has a positive diagonal" % f)
    sig = s.get("latest_position_sigma_m", 0)
    check(0 < sig < 100, "%s: latest position sigma %.2f m" % (f, sig))
if "--rogue-as" in args:
    # A robot of the secure swarm turned rogue (agent K's credentials): it may
    # not write in another agent's partition, and what it publishes for other
    # agents' ids is refused and counted; what it says about itself is
    # validated like any sample.
    k = int(args[args.index("--rogue-as") + 1])
    log = open(out + "/logs/rogue.log").read()
    check("partition was refused" in log, "the rogue may not write in another agent's partition")
    for f in sorted(glob.glob(out + "/agent_*/status.json")):
        s = json.load(open(f))
        own = f.endswith("agent_%d/status.json" % k)
        n = s["foreign_id_samples"]
        check(n == 0 if own else n > 1000, "%s: %d samples for other agents' ids refused" % (f, n))
elif "--rogue" in args and "--secure" in args:
    # DDS Security: the rogue has no credentials, so nothing it sends arrives.
    sent = open(out + "/logs/rogue.log").read()
    check("bad samples" in sent, "the rogue peer ran: " + sent.strip().splitlines()[-1])
    for f in sorted(glob.glob(out + "/agent_*/status.json")):
        s = json.load(open(f))
        absurd = s["counters"]["rejected"].get("value beyond its plausible bound", 0)
        check(absurd == 0, "%s: no out-of-bounds sample arrived (%d)" % (f, absurd))
        check(s["counters"]["pending"] < 1000, "%s: none of the far-future flood arrived (%d pending)" % (f, s["counters"]["pending"]))
        check(s["malformed_messages"] == 0, "%s: no malformed message arrived (%d)" % (f, s["malformed_messages"]))
elif "--rogue" in args:
    rejected = 0; malformed = 0
    for f in glob.glob(out + "/agent_*/status.json"):
        s = json.load(open(f))
        rejected += sum(s["counters"]["rejected"].values())
        malformed += s["malformed_messages"]
        # The rogue's finite but absurd keyframes and range times (one such
        # keyframe used to abort every daemon that connected it).
        absurd = s["counters"]["rejected"].get("value beyond its plausible bound", 0)
        check(absurd > 0, "%s: %d out-of-bounds samples rejected" % (f, absurd))
        # Its far-future ranges wait (for keyframes that never come).
        pending = s["counters"]["pending"]
        check(pending >= 1000, "%s: %d far-future ranges wait in the buffer" % (f, pending))
        # Its statuses of agents outside the swarm, answering the real ones
        # with stamps of any value: counted as malformed (with the random
        # keyframes), and never taken as a clock exchange, so none of those
        # impossible exchanges is there to be rejected.
        check(s["malformed_messages"] > 10, "%s: %d malformed messages counted" % (f, s["malformed_messages"]))
        check(s["clocks"]["rejected_exchanges"] == 0,
              "%s: no stranger's answer taken as a clock exchange (%d rejected)" % (f, s["clocks"]["rejected_exchanges"]))
    check(rejected > 0, "bad samples rejected and counted (%d rejections, %d malformed)" % (rejected, malformed))
if "--census" in args:
    # scripts/rtps-census sniffed the namespace's loopback: it must have seen
    # what lo counted, every keyframe as DATA of its topic, and known the
    # topic of every endpoint it saw.
    import os
    p = out + "/rtps_census.json"
    if not os.path.exists(p):
        print("SKIP census: swarm-sim had no network namespace of its own")
    else:
        c, bw = json.load(open(p)), r["bandwidth"]
        rows = c["rows"]
        # It runs a little longer than lo is counted, so it may also have seen
        # the kernel repeat an IGMP report after the agents left.
        extra = sum(x["bytes"] for x in rows if x["topic"] == "non-RTPS" and x["kind"] == "not UDP")
        check(c["frames_missed"] == 0, "the census missed no frame (%d)" % c["frames_missed"])
        check(0 <= c["ip_bytes"] - bw["wire_bytes_lo"] <= extra,
              "the census saw what lo counted: %d B in %d packets, lo %d B in %d (%d B of IGMP and the like)" %
              (c["ip_bytes"], c["ip_packets"], bw["wire_bytes_lo"], bw["wire_packets"], extra))
        kf_data = sum(x["count"] for x in rows if x["topic"] == "covor_keyframes" and x["kind"] == "DATA")
        kfs = sum(a["keyframes"] for a in r["agents"])
        check(kf_data >= kfs, "%d keyframe DATA submessages on the wire for %d keyframes" % (kf_data, kfs))
        unknown = sum(x["bytes"] for x in rows if x["topic"] in ("user (unknown topic)", "other"))
        check(unknown == 0, "the census knew every endpoint's topic (%d B not attributed, entities %s)"
              % (unknown, c["unknown_entities"]))
if "--dds-timing" in args:
    want = args[args.index("--dds-timing") + 1]
    for f in sorted(glob.glob(out + "/logs/agent_*.log")):
        log = open(f).read()
        check(("DDS's sparse timing" in log) == (want == "sparse"), "%s: DDS's %s timing" % (f, want))
if "--rogue" not in args:  # a rogue (random hellos) is not what this checks
    su = r["setup"]
    check(len(su["fingerprints"]) == 1 and len(su["versions"]) == 1 and su["peers_that_differ"] == 0
          and su["parts_that_differ"] == [],
          "every agent runs %s with set-up %s, and none heard of a peer with another (parts that differ: %s)" %
          (", ".join(su["versions"]), ", ".join(su["fingerprints"]), ", ".join(su["parts_that_differ"]) or "none"))
if "--loss" in args:
    # Loss is mended by DDS's retransmissions and the replicas' repairs; no
    # write may have been refused (their retry is not what this drill tests).
    n = r["network"]
    print("network: %d repair requests, %d keyframes sent again" % (n["repair_requests"], n["keyframes_sent_again"]))
    check(n["writes_refused"] == 0, "no write refused by DDS (%d)" % n["writes_refused"])
if "--radio-kbit-s" in args:
    # A radio narrower than the mission: the own samples waited for the
    # budget, and what waited at the end drained while the peers lingered.
    # They waited longer than linger_s, since a sample kept arriving.
    linger = float(args[args.index("--linger") + 1].split(":")[0]) if "--linger" in args else 60.0
    for k in range(1, len(r["agents"]) + 1):
        ra = json.load(open(out + "/agent_%d/status.json" % k))["radio"]
        check(ra["waited"] > 0 and ra["waiting"] == 0,
              "agent %d: %d own samples waited for the radio (at most %.1f s), none is left" % (k, ra["waited"], ra["longest_wait_s"]))
        e = json.load(open(out + "/agent_%d/status.json" % k))["mission_end"]
        check(e["waited_s"] > linger, "agent %d: every peer complete %.1f s after its own sources ended (linger_s %g s)" % (k, e["waited_s"], linger))
if "--kill-restart" in args:
    # The restarted agent started from its journal (what it had received
    # before the kill), then its peers and its own sources sent it again.
    k = int(args[args.index("--kill-restart") + 1].split(":")[0])
    s = json.load(open(out + "/agent_%d/status.json" % k))
    j = s["journal"]
    check(j["restored"] > 100 and j["damaged_bytes"] == 0 and j["records_lost"] == 0,
          "agent %d restored %d measurements from its journal (%d torn bytes dropped)" % (k, j["restored"], j["torn_bytes"]))
    check(ends[k]["restored"] == j["restored"] and ends[k]["restored_statuses"] == j["restored_statuses"],
          "the swarm report says agent %d started from its journal (%d measurements, %d statuses)"
          % (k, ends[k]["restored"], ends[k]["restored_statuses"]))
# The ranges at the final estimate, per link: every replica holds the same
# measurements and solved them the same (equal trajectories, above), so each
# says the same of every link, and its ranges.csv has a row per range.
if "--rogue" not in args and "--rogue-as" not in args:
    seen = None
    for f in sorted(glob.glob(out + "/agent_*/status.json")):
        links = json.load(open(f))["range_residuals"]
        rows = sum(1 for _ in open(f.replace("status.json", "ranges.csv"))) - 1
        check(rows == sum(l["ranges"] for l in links), "%s: ranges.csv has a row per range (%d)" % (f, rows))
        if seen is None:
            seen = links
        else:
            same = [(l["link"], l["ranges"], l["gated"], round(l["mean_m"], 6)) for l in links] == \
                   [(l["link"], l["ranges"], l["gated"], round(l["mean_m"], 6)) for l in seen]
            check(same, "%s: the links' ranges as every other replica says" % f)
    check(r["range_residuals"]["links"] == seen, "the swarm report's links are the replicas' (%d links)" % len(seen))
# The plots (swarm-sim runs scripts/plot_swarm.py when Debian's python3 has matplotlib).
if os.system("/usr/bin/python3 -c 'import matplotlib' 2>/dev/null") == 0:
    for p in ("trajectories.png", "ranges.png"):
        f = os.path.join(out, p)
        check(os.path.exists(f) and open(f, "rb").read(8) == b"\x89PNG\r\n\x1a\n", "the plot is a PNG: " + f)
# Every measurement has one value: a sample sent again (a restarted agent's
# journal, a repair) must be the very same, or each peer rejects it as a
# conflict and a replica that saw only the second copy would differ. A rogue
# may forge conflicting samples, so its drills do not count.
if "--rogue" not in args and "--rogue-as" not in args:
    for f in sorted(glob.glob(out + "/agent_*/status.json")):
        n = json.load(open(f))["counters"]["rejected"].get("conflicts with an earlier measurement of the same key", 0)
        check(n == 0, "%s: no measurement arrived with two values (%d conflicts)" % (f, n))
# Clocks: every agent measured every peer's offset, at least twice (a status
# answers up to 8 peers, so a swarm of up to 9 measures each pair at every
# status period, and the 10-agent swarm in turn; docs/clocks.md). On one host the truth is
# 0, or with --clock-offset K:S agent K's clock is S * rate swarm seconds behind.
rate = float(args[args.index("--rate") + 1]) if "--rate" in args else 10.0
shifted, shift_s = None, 0.0
if "--clock-offset" in args:
    k, v = args[args.index("--clock-offset") + 1].split(":")
    shifted, shift_s = int(k), float(v) * rate
n_agents = int(args[args.index("--agents") + 1]) if "--agents" in args else 4
for f in sorted(glob.glob(out + "/agent_*/status.json")):
    me = int(f.split("agent_")[-1].split("/")[0])
    c = json.load(open(f))["clocks"]
    strangers = sorted(set(c["peers"]) - {str(p) for p in range(1, n_agents + 1)})
    check(not strangers, "%s: clocks of the swarm's agents only (others: %s)" % (f, ", ".join(strangers) or "none"))
    for peer in range(1, n_agents + 1):
        if peer == me:
            continue
        p = c["peers"].get(str(peer))
        check(p is not None and p["exchanges"] >= 2,
              "%s: agent %d's clock measured %d times" % (f, peer, p["exchanges"] if p else 0))
        if p is None:
            continue
        truth = (-shift_s if peer == shifted else shift_s if me == shifted else 0.0) * 1e3
        check(abs(p["offset_ms"] - truth) <= p["uncertainty_ms"] + 0.01,
              "%s: agent %d's clock %+.2f ms +- %.2f ms (truth %+.0f ms)" % (f, peer, p["offset_ms"], p["uncertainty_ms"], truth))
        check(p["beyond_limit"] == (shifted is not None and shifted in (me, peer)),
              "%s: agent %d beyond max_clock_offset_s: %s" % (f, peer, p["beyond_limit"]))
# The report: how far apart the clocks certainly are is at most the truth
# (each pair's offset lies within its uncertainty), and with a shifted clock
# close to it.
certain = r["clocks"]["max_certain_offset_ms"]
check(certain <= abs(shift_s) * 1e3 + 0.01 and (shifted is None or certain >= abs(shift_s) * 1e3 - 50.0),
      "the report: the clocks apart by at least %.2f ms (truth %.0f ms)" % (certain, abs(shift_s) * 1e3))
if shifted is not None:
    for k in range(1, n_agents + 1):
        log = open(out + "/logs/agent_%d.log" % k).read()
        check(("beyond max_clock_offset_s" in log) == True, "agent %d logged the clock offset" % k)
for f in sorted(glob.glob(out + "/agent_*/status.json")):
    j = json.load(open(f))["journal"]
    check(j["error"] == "" and j["records_lost"] == 0, "%s: journal intact (%d records, %d bytes)" % (f, j["records_written"], j["bytes"]))
sys.exit(0 if ok else 1)
PY
