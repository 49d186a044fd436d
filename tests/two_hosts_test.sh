#!/usr/bin/env bash
# Two robots on two "hosts": network namespaces joined by a veth pair, each
# covor-agent on its own interface with the dds_network a rover uses, once with
# unicast discovery (each names the other's address) and once with multicast.
# Nothing goes over loopback: the swarm must find itself over the "radio",
# agree bit for bit and match the offline replay. A third run takes the radio
# down for longer than peer_silence_s in the middle of the mission: each robot
# must carry on, report the other out of reach and back, hold back the flood
# of DDS send errors, and still end in agreement with everything. A fourth
# runs over a narrow radio (a 64 kbit/s token bucket with a shallow queue on
# each side): queueing delay and bursts of tail drops, with the link three
# quarters full. A fifth runs over a radio narrower than the mission needs
# (32 kbit/s) with "radio_kbit_s" set: the own samples are paced and DDS's
# timing suits the long round trips, so the queue drains, the clocks are
# measured to within milliseconds, and nothing is lost or asked for twice. A
# sixth puts a bridge between the hosts that holds every frame for a random
# 20-200 ms (tests/jitter_bridge.py, netem in user space): most datagrams
# arrive out of order, the round trips vary by a factor of five, and 5 % of
# the frames are lost. A seventh makes the radio one-way in the middle of the
# mission: from then on nothing of host 2's reaches host 1 (a token bucket too
# small for any frame on host 2's side; the neighbours' addresses are fixed, so
# that no ARP is needed), while host 1's still reaches host 2. Robot 2 hears
# everything and must end with the offline replay's estimate; robot 1 must see
# robot 2 go out of reach and never come back; and neither may be held beyond
# linger_s by a peer it cannot complete.
# Each run has hosts of its own, so the six run at the same time; a run's
# verdict is its exit status, and every run's output is printed in order.
# COVOR_TWO_HOSTS_RUNS="narrow jitter" runs only those.
# Needs root (ip netns); otherwise it is skipped (exit 77).
set -euo pipefail
root="$1"; build="$2"
if [ "$(id -u)" -ne 0 ] || ! command -v ip >/dev/null; then echo "SKIP: needs root and ip(8)"; exit 77; fi
out="$build/two_hosts_test"; rm -rf "$out"; mkdir -p "$out"
hosts=()
cleanup() {
  for h in "${hosts[@]}"; do ip netns del "$h" 2>/dev/null || true; done
}
trap cleanup EXIT
# pair N HOST1 HOST2: two hosts whose radio0 interfaces (10.213.47.1 and .2)
# are the ends of one veth pair; multicast on the "radio" needs a route for it.
pair() {
  local n="$1" a="$2" b="$3"
  ip netns add "$a"; hosts+=("$a"); ip netns add "$b"; hosts+=("$b")
  ip link add "v${n}a-$$" type veth peer name "v${n}b-$$"
  ip link set "v${n}a-$$" netns "$a"; ip link set "v${n}b-$$" netns "$b"
  ip -n "$a" link set "v${n}a-$$" name radio0; ip -n "$b" link set "v${n}b-$$" name radio0
  ip -n "$a" addr add 10.213.47.1/24 dev radio0; ip -n "$b" addr add 10.213.47.2/24 dev radio0
  for h in "$a" "$b"; do ip -n "$h" link set radio0 up; ip -n "$h" link set lo up; ip -n "$h" route add 224.0.0.0/4 dev radio0; done
}
gt="$root/data/kitti00/00.txt"; times="$root/data/kitti00/times.txt"
radio_tx() { ip netns exec "$1" cat /proc/net/dev | sed 's/:/ /' | awk '$1 == "radio0" {print $10}'; }
lo_tx() { ip netns exec "$1" cat /proc/net/dev | sed 's/:/ /' | awk '$1 == "lo" {print $10}'; }

run() {  # in the run's subshell, with its hosts in h1 and h2; $1 = name, $2 = agent 1's dds_network, $3 = agent 2's, [$4 = rate, $5 = outage "START_S LENGTH_S", $6 = tc qdisc, $7 = radio_kbit_s, $8 = the radio's least delay each way, ms, $9 = one-way from START_S]
  local name="$1" dir="$out/$1" rate="${4:-40}" outage="${5:-}" qdisc="${6:-}" radio="${7:-0}" delay="${8:-0}" oneway="${9:-}" epoch pids=() k h rc=0
  mkdir -p "$dir"
  for k in 1 2; do
    local net="$2"; [ "$k" = 2 ] && net="$3"
    cat > "$dir/agent_$k.json" <<JSON
{"agent_id": $k, "domain_id": 126, "output_dir": "$dir/agent_$k", "rate": $rate, "linger_s": 30, "linger_max_s": 120,
 "radio_kbit_s": $radio,
 "dds_network": $net,
 "scenario": {"gt": "$gt", "times": "$times", "agents": 2, "seed": 1}}
JSON
  done
  local tx1 tx2 lo1 lo2 drops=0
  if [ -n "$qdisc" ]; then
    for h in "$h1" "$h2"; do ip netns exec "$h" tc qdisc replace dev radio0 root $qdisc; done
  fi
  tx1=$(radio_tx "$h1"); tx2=$(radio_tx "$h2"); lo1=$(lo_tx "$h1"); lo2=$(lo_tx "$h2")
  # What goes over each host's loopback, by kind (scripts/rtps-census): no
  # RTPS datagram may; the kernel's own ICMP errors do (below).
  local census=()
  for k in 1 2; do
    h="$h1"; [ "$k" = 2 ] && h="$h2"
    ip netns exec "$h" /usr/bin/python3 "$root/scripts/rtps-census" lo --out "$dir/lo_census_$k.json" > "$dir/lo_census_$k.log" 2>&1 &
    census+=($!)
  done
  for k in 1 2; do
    for _ in $(seq 100); do grep -q "^rtps-census on" "$dir/lo_census_$k.log" 2>/dev/null && break; sleep 0.1; done
  done
  epoch=$(awk "BEGIN {printf \"%.3f\", $(date +%s.%N) + 1.5}")
  for k in 1 2; do
    h="$h1"; [ "$k" = 2 ] && h="$h2"
    ip netns exec "$h" "$build/agent/covor-agent" --config "$dir/agent_$k.json" --epoch "$epoch" > "$dir/agent_$k.log" 2>&1 &
    pids+=($!)
  done
  if [ -n "$oneway" ]; then
    # Host 2's radio stops sending anything (its token bucket is smaller than
    # any frame); it still receives. Fixed neighbours: no ARP reply is needed.
    ip -n "$h1" neigh replace 10.213.47.2 lladdr "$(ip -n "$h2" -br link show radio0 | awk '{print $3}')" dev radio0 nud permanent
    ip -n "$h2" neigh replace 10.213.47.1 lladdr "$(ip -n "$h1" -br link show radio0 | awk '{print $3}')" dev radio0 nud permanent
    sleep "$(awk "BEGIN {print $epoch - $(date +%s.%N) + $oneway}")"
    ip netns exec "$h2" tc qdisc replace dev radio0 root tbf rate 8bit burst 20 limit 1
    echo "$name: host 2's radio sends nothing from $oneway s on"
  fi
  if [ -n "$outage" ]; then
    # Host 1's radio goes down: its sends fail at once (Cyclone logs each),
    # and what host 2 sends vanishes.
    read -r o_start o_len <<< "$outage"
    sleep "$(awk "BEGIN {print $epoch - $(date +%s.%N) + $o_start}")"
    ip -n "$h1" link set radio0 down; echo "$name: radio down at $o_start s for $o_len s"
    sleep "$o_len"
    ip -n "$h1" link set radio0 up
  fi
  for p in "${pids[@]}"; do wait "$p" || rc=1; done
  kill -TERM "${census[@]}"; for p in "${census[@]}"; do wait "$p" || true; done
  if [ -n "$qdisc" ]; then
    for h in "$h1" "$h2"; do
      drops=$(( drops + $(ip netns exec "$h" tc -s qdisc show dev radio0 | awk '/dropped/ {sub(",", "", $7); print $7}') ))
      ip netns exec "$h" tc qdisc del dev radio0 root
    done
    echo "$name: $qdisc; $drops datagrams dropped by the radio's queues"
  fi
  [ "$rc" -eq 0 ] || { echo "FAIL $name: an agent failed"; tail -20 "$dir"/agent_*.log; exit 1; }
  local radio_bytes=$(( $(radio_tx "$h1") - tx1 + $(radio_tx "$h2") - tx2 ))
  local lo=$(( $(lo_tx "$h1") - lo1 + $(lo_tx "$h2") - lo2 ))
  [ -z "$oneway" ] || ip netns exec "$h2" tc qdisc del dev radio0 root
  # (exit 1 with an incomplete replica, as robot 1's is on a one-way radio)
  "$build/agent/covor-swarm-report" --out "$dir" --gt "$gt" --times "$times" --agents 2 --seed 1 > "$dir/report.txt" 2>&1 ||
    [ -n "$oneway" ] || { echo "FAIL $name: the swarm report"; cat "$dir/report.txt"; exit 1; }
  /usr/bin/python3 - "$dir" "$name" "$radio_bytes" "$lo" "$outage" "$qdisc" "$drops" "$radio" "$delay" "$rate" "$oneway" <<'PY'
import json, sys
d, name, radio, lo = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
outage = [float(x) for x in sys.argv[5].split()] if sys.argv[5] else None
qdisc, drops, budget, delay = sys.argv[6], int(sys.argv[7]), float(sys.argv[8]), float(sys.argv[9])
rate = float(sys.argv[10])
oneway = float(sys.argv[11]) if sys.argv[11] else None
r = json.load(open(d + "/report.json"))
ok = True
def check(cond, what):
    global ok
    print(("PASS " if cond else "FAIL ") + name + ": " + what)
    ok = ok and cond
check(r["missing_outputs"] == 0, "every agent wrote every trajectory")
status = {k: json.load(open("%s/agent_%d/status.json" % (d, k))) for k in (1, 2)}
ends = ", ".join("%d: %s after %.1f s" % (e["agent"], e["left"], e["waited_s"]) for e in r["mission_end"])
if oneway is None:
    check(not r["incomplete_outputs"], "every replica holds every keyframe of every agent (%s)" % r["incomplete_outputs"])
    # Both left with the other complete, or (the radios drop frames in some runs)
    # after linger_s, when the other's last status was lost.
    check(len(r["mission_end"]) == 2 and all(e["left"] in ("complete", "linger_s") for e in r["mission_end"]),
          "both robots left with the other complete or after linger_s (%s)" % ends)
    check(r["replica_max_disagreement_m"] <= 1e-6, "the replicas agree to the file's 1 um (max %.2e m)" % r["replica_max_disagreement_m"])
    for a in r["agents"]:
        check(a["ate_rel_diff"] <= 0.05, "agent %d ATE %.3f m, the offline replay %.3f m" % (a["id"], a["ate_m"], a["ate_offline_m"]))
        check(a["offline_max_difference_m"] <= 1e-6, "agent %d: every keyframe where the offline replay has it (%.2e m)"
              % (a["id"], a["offline_max_difference_m"]))
    for k in (1, 2):
        p = status[k]["peers"][str(3 - k)]
        check(p["one_way_spells"] == 0 and "does not hear us" not in open("%s/agent_%d.log" % (d, k)).read(),
              "agent %d: the other heard it throughout (its statuses answered)" % k)
else:
    # Robot 2 heard everything: its replica is complete, and the offline
    # replay's to the file's 1 um. Robot 1 holds robot 2's keyframes up to
    # about the cut.
    a1, a2 = r["agents"]
    inc = r["incomplete_outputs"]
    # (the cut at 10 s of the mission's 23.5 s on the wall: about 0.43 of them)
    check(len(inc) == 1 and inc[0]["replica"] == 1 and inc[0]["agent"] == 2 and
          0.3 * inc[0]["of"] < inc[0]["keyframes"] < 0.6 * inc[0]["of"],
          "only robot 1's replica lacks keyframes: it holds %s of robot 2's %s" % (inc[0]["keyframes"], inc[0]["of"]) if len(inc) == 1 else str(inc))
    check(a2["offline_max_difference_m"] <= 1e-6, "robot 2's own trajectory is the offline replay's (%.2e m)" % a2["offline_max_difference_m"])
    check(abs(a1["ate_every_replica_m"][1] - a1["ate_offline_m"]) <= 1e-6,
          "robot 2's replica has robot 1's offline ATE, %.3f m (%.6f m)" % (a1["ate_offline_m"], a1["ate_every_replica_m"][1]))
    check(status[2]["traffic"]["keyframes"]["samples_in"] == a1["keyframes"],
          "robot 2 received all %d of robot 1's keyframes, those after the cut never acknowledged (%d)"
          % (a1["keyframes"], status[2]["traffic"]["keyframes"]["samples_in"]))
    p1, p2 = status[1]["peers"]["2"], status[2]["peers"]["1"]
    check(p1["outages"] == 1 and p1["out_of_reach"], "robot 1 saw robot 2 go out of reach and not come back (%d outages, "
          "silent %.1f s at the end)" % (p1["outages"], p1["silent_s"]))
    check(p2["outages"] == 0 and not p2["out_of_reach"], "robot 2 heard robot 1 throughout (%d outages)" % p2["outages"])
    log1, log2 = open(d + "/agent_1.log").read(), open(d + "/agent_2.log").read()
    check("agent 2: nothing heard for" in log1 and "agent 2: heard again after" not in log1,
          "robot 1 logged robot 2 out of reach, and never back")
    # Robot 2 hears robot 1, whose statuses stop answering its own: it knows
    # the link is one-way.
    check(not p2["hears_us"] and p2["one_way_spells"] == 1 and "agent 1: heard, but it has answered none of our statuses" in log2,
          "robot 2 found that robot 1 does not hear it (hears_us %s, %d spells)" % (p2["hears_us"], p2["one_way_spells"]))
    # Neither waits for an acknowledgement that cannot come (DDS would wait
    # the 15 s of a leave for robot 1's reader, or robot 2's).
    check(all("leaving without waiting for the last status to be acknowledged: no peer hears us" in t for t in (log1, log2)),
          "neither robot waited for the last status to be acknowledged")
    # Neither is held by the peer it cannot complete: each leaves once
    # nothing has progressed for linger_s (30 s), not after linger_max_s (120 s).
    check(len(r["mission_end"]) == 2 and all(e["left"] != "linger_max_s" and e["waited_s"] <= 30 + 10
                                              for e in r["mission_end"]),
          "neither robot waited for the other beyond linger_s (%s)" % ends)
for k in (1, 2):
    inn = status[k]["traffic"]["keyframes"]["samples_in"]
    check(inn > 100, "agent %d received %d keyframes from the other host" % (k, inn))
    c = status[k]["clocks"]["peers"].get(str(3 - k))
    check(c is not None and abs(c["offset_ms"]) <= c["uncertainty_ms"] + 0.01,
          "agent %d measured the other's clock: %s" % (k, c and "%+.2f +- %.2f ms" % (c["offset_ms"], c["uncertainty_ms"])))
if outage:
    o_len = outage[1]
    for k in (1, 2):
        s = json.load(open("%s/agent_%d/status.json" % (d, k)))
        p = s["peers"][str(3 - k)]
        check(p["outages"] == 1 and o_len - 1 <= p["longest_silence_s"] <= o_len + 12,
              "agent %d saw the other out of reach once, for %.1f s (the radio was down %.0f s)"
              % (k, p["longest_silence_s"], o_len))
        log = open("%s/agent_%d.log" % (d, k)).read()
        check("agent %d: nothing heard for" % (3 - k) in log and "agent %d: heard again after" % (3 - k) in log,
              "agent %d logged the other out of reach and back" % k)
    errors = open(d + "/agent_1.log").read().count("ddsi_udp_conn_write")
    check(1 <= errors <= 2 + o_len / 10, "agent 1 logged %d lines of failed sends while its radio was down" % errors)
if qdisc:
    print("%s: the radio's queues dropped %d datagrams" % (name, drops))  # varies: 43-585 seen
if qdisc or delay:
    again = r["network"]["keyframes_sent_again"]
    kf = sum(a["keyframes"] for a in r["agents"])
    check(again <= 0.05 * kf, "%d keyframes sent again for %d (the repairs do not add to a full queue)" % (again, kf))
if budget:
    for k in (1, 2):
        s = json.load(open("%s/agent_%d/status.json" % (d, k)))
        r = s["radio"]
        check(r["budget_kbit_s"] == budget and r["waiting"] == 0 and r["waited"] > 0,
              "agent %d paced its samples to the radio: %d waited (up to %.1f s), none left" % (k, r["waited"], r["longest_wait_s"]))
        c = s["clocks"]["peers"][str(3 - k)]
        # Without the budget the queue stays full and the round trips hold
        # seconds of it (offsets within +-1.5 s measured).
        check(c["uncertainty_ms"] <= 50, "agent %d: the radio's queue drains (clock offset within %.2f ms)" % (k, c["uncertainty_ms"]))
if delay:
    for k in (1, 2):
        c = json.load(open("%s/agent_%d/status.json" % (d, k)))["clocks"]["peers"][str(3 - k)]
        # No round trip is shorter than the radio's delay both ways, so the
        # uncertainty (half the shortest) is at least one way: in swarm time,
        # as the stamps are, `rate` times the wall's.
        check(c["uncertainty_ms"] >= delay * rate, "agent %d: the clock's uncertainty, %.1f ms of swarm time (%.1f ms "
              "on the wall), is at least the radio's least delay, %.0f ms" % (k, c["uncertainty_ms"], c["uncertainty_ms"] / rate, delay))
check(radio > 100_000, "%d bytes went over the radio interfaces" % radio)
# No RTPS datagram over loopback: the swarm found itself over the radio.
# The kernel's ICMP errors to its own senders go over loopback: "host
# unreachable" when it has no neighbour on the radio (during an outage, or
# when a full radio queue dropped its ARP probes), which lo counted before
# 0.2.11 and failed a budget run with 9178 bytes.
rtps, other, kinds = 0, 0, {}
for k in (1, 2):
    c = json.load(open("%s/lo_census_%d.json" % (d, k)))
    rtps += c["datagrams"]
    other += c["ip_bytes"] - c["bytes"]
    for row in c["rows"]:
        if row["topic"] == "non-RTPS":
            # "datagram": UDP that is not RTPS (a 1-byte one of each agent as it ends,
            # 29 B with IP and UDP: Cyclone waking its receive thread); "not UDP": ICMP
            kind = {"datagram": "UDP, not RTPS", "not UDP": "not UDP"}.get(row["kind"], row["kind"])
            kinds[kind] = kinds.get(kind, 0) + row["bytes"]
check(rtps == 0, "%d RTPS datagrams over loopback (%d bytes of other packets: %s; lo's counters %d bytes)"
      % (rtps, other, ", ".join("%s %d B" % kv for kv in sorted(kinds.items())) or "none", lo))
sys.exit(0 if ok else 1)
PY
}

runs="${COVOR_TWO_HOSTS_RUNS:-unicast multicast outage narrow budget jitter oneway}"
want() { [[ " $runs " == *" $1 "* ]]; }
uni1='{"interface": "radio0", "peers": ["10.213.47.2"]}' uni2='{"interface": "radio0", "peers": ["10.213.47.1"]}'
# 64 kbit/s each way with an 8 kB queue; the mission at rate 10 needs about 48.
narrow="tbf rate 64kbit burst 1600 limit 8000"
# 32 kbit/s: unpaced, the mission at rate 4 fills it (about 29 kbit/s each way
# with DDS's traffic, CoVOR's own samples about 18 of it); paced to 16, the own
# samples wait up to a few seconds and the queue drains.
budget="tbf rate 32kbit burst 1600 limit 8000"
names=() labels=() pids=()
start() {  # $1 = name, $2 = what it shows, $3... = the command, run in a subshell with the run's hosts
  local name="$1" label="$2"; shift 2
  local n=$(( ${#names[@]} + 1 ))
  h1="covor-$name-1-$$"; h2="covor-$name-2-$$"
  pair "$n" "$h1" "$h2"
  ( "$@" ) > "$out/$name.log" 2>&1 &
  names+=("$name"); labels+=("$label"); pids+=($!)
}
# (if, not &&: set -e does not act on the left of an && list)
if want unicast; then start unicast "unicast discovery over a non-loopback interface" run unicast "$uni1" "$uni2"; fi
if want multicast; then
  start multicast "multicast discovery" \
    run multicast '{"interface": "radio0", "multicast": true}' '{"interface": "radio0", "multicast": true}'
fi
# The radio down for 15 s of a 24 s mission, from 7 s on (longer than
# peer_silence_s, 10 s; shorter than the DDS lease, 60 s).
if want outage; then start outage "a radio outage" run outage "$uni1" "$uni2" 10 "7 15"; fi
# One-way from 10 s of a 24 s mission on.
if want oneway; then start oneway "a radio gone one-way" run oneway "$uni1" "$uni2" 10 "" "" 0 0 10; fi
if want narrow || want budget; then
  probe="covor-tbf-$$"; ip netns add "$probe"; hosts+=("$probe")
  if ip -n "$probe" link add tbf0 type veth peer name tbf1 && ip netns exec "$probe" tc qdisc replace dev tbf0 root $narrow 2>/dev/null; then
    if want narrow; then start narrow "a narrow radio" run narrow "$uni1" "$uni2" 10 "" "$narrow"; fi
    if want budget; then start budget "a radio narrower than the mission" run budget "$uni1" "$uni2" 4 "" "$budget" 32; fi
  else
    echo "SKIP narrow, budget: this kernel has no tbf queueing discipline"
  fi
fi
# jitter: the hosts' radios lead to a third namespace, where the bridge holds
# each frame for 20-200 ms: at rate 10 a host sends a frame every few ms, so
# most overtake or are overtaken. It also drops 5 % of them, so that DDS's
# retransmissions arrive out of order too.
jitter() {  # in its subshell, so the trap's variables are not local
  hm="covor-jitter-m-$$"; local k h
  ip -n "$h1" link del radio0  # and its peer in h2
  ip netns add "$hm"
  for k in 1 2; do
    h="$h1"; [ "$k" = 2 ] && h="$h2"
    ip link add "vj$k-$$" type veth peer name "vm$k-$$"
    ip link set "vj$k-$$" netns "$h"; ip link set "vm$k-$$" netns "$hm"
    ip -n "$h" link set "vj$k-$$" name radio0; ip -n "$h" addr add "10.213.47.$k/24" dev radio0; ip -n "$h" link set radio0 up
    ip netns exec "$hm" sysctl -qw "net.ipv6.conf.vm$k-$$.disable_ipv6=1"
    ip -n "$hm" link set "vm$k-$$" promisc on; ip -n "$hm" link set "vm$k-$$" up
  done
  ip netns exec "$hm" /usr/bin/python3 "$root/tests/jitter_bridge.py" "vm1-$$" "vm2-$$" --delay-ms 20 200 --loss 0.05 --seed 1 \
    --stats "$out/jitter_bridge.json" > "$out/jitter_bridge.log" 2>&1 &
  bridge_pid=$!
  trap 'kill "$bridge_pid" 2>/dev/null || true; ip netns del "$hm" 2>/dev/null || true' EXIT
  sleep 0.5
  run jitter "$uni1" "$uni2" 10 "" "" 0 20
  kill "$bridge_pid"; wait "$bridge_pid" || true
  cat "$out/jitter_bridge.log"
  /usr/bin/python3 - "$out/jitter_bridge.json" <<'PY'
import json, sys
b = json.load(open(sys.argv[1]))
ok = True
for name, d in b["directions"].items():
    share = d["out_of_order"] / max(1, d["frames"])
    good = d["frames"] > 200 and share > 0.2 and d["dropped"] >= 3
    print(("PASS" if good else "FAIL") + " jitter: %s: %d frames, %.0f %% of them out of order, %d dropped"
          % (name, d["frames"], 100 * share, d["dropped"]))
    ok = ok and good
sys.exit(0 if ok else 1)
PY
}
hosts+=("covor-jitter-m-$$")
if want jitter; then start jitter "a lossy radio of random delays that reorders most datagrams" jitter; fi
passed=() failed=0
for i in "${!names[@]}"; do
  rc=0; wait "${pids[$i]}" || rc=$?
  echo "=== ${names[$i]} (exit $rc)"; cat "$out/${names[$i]}.log"
  if [ "$rc" -eq 0 ]; then passed+=("${labels[$i]}"); else failed=1; fi
done
[ "$failed" -eq 0 ] || { echo "FAIL two hosts: a run failed (above)"; exit 1; }
joined=$(printf '%s, ' "${passed[@]}")
echo "PASS two hosts: ${joined%, }"
