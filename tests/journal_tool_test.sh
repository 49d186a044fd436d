#!/usr/bin/env bash
# covor-journal on the journals of a real two-agent mission (two covor-agent
# processes on DDS domain 208): `info` says what agent 2's journal holds, and
# `solve` gives, from the journal alone, agent 2's final estimate of both
# agents to the trajectory files' last digit. Neither changes the journal.
# Cut, damaged, foreign and missing journals, and usage errors, each get
# their exit code and reason.
set -euo pipefail
root="$1"; build="$2"
source "$root/tests/agent_test_lib.sh"
scratch_dir journal_tool_test
tool="$build/agent/covor-journal"
fail() { echo "FAIL: $*"; exit 1; }

head -1000 "$root/data/kitti00/00.txt" > "$out/gt.txt"
head -1000 "$root/data/kitti00/times.txt" > "$out/times.txt"
for k in 1 2; do
  cat > "$out/agent_$k.json" <<JSON
{"agent_id": $k, "domain_id": 208, "output_dir": "$out/agent_$k", "rate": 40, "linger_s": 20, "output_period_s": 0.5,
 "scenario": {"gt": "$out/gt.txt", "times": "$out/times.txt", "agents": 2, "seed": 3}}
JSON
done
echo "DDS domain 208, scenario seed 3"
epoch=$(( $(date +%s) + 2 ))
"$build/agent/covor-agent" --config "$out/agent_1.json" --epoch "$epoch" > "$out/agent_1.log" 2>&1 & a1=$!
"$build/agent/covor-agent" --config "$out/agent_2.json" --epoch "$epoch" > "$out/agent_2.log" 2>&1 & a2=$!
wait "$a1" || fail "agent 1: exit $?"; wait "$a2" || fail "agent 2: exit $?"
journal="$out/agent_2/journal.covor"
sum=$(sha256sum "$journal" | cut -d' ' -f1)

# info
"$tool" info "$journal" > "$out/info.txt" || fail "info on a whole journal: exit $?"
cat "$out/info.txt"
grep -q "format 2, agent 2, swarm set-up fingerprint " "$out/info.txt" || fail "info: the header"
grep -q "from agent 1: [1-9][0-9]* keyframes" "$out/info.txt" || fail "info: agent 1's measurements"
grep -q "from agent 2 (its own): [1-9][0-9]* keyframes" "$out/info.txt" || fail "info: the own measurements"
grep -q "agent 1 last said: .*, done, holding everything" "$out/info.txt" || fail "info: agent 1's last status"
grep -q "its own sources ended with [1-9][0-9]* keyframes" "$out/info.txt" || fail "info: the own counts"
grep -q "^end: clean" "$out/info.txt" || fail "info: a clean end"
"$tool" info --json "$journal" > "$out/info.json" || fail "info --json: exit $?"
/usr/bin/python3 - "$out/info.json" "$out/agent_2/status.json" <<'PY' || fail "info --json"
import json, sys
j, s = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
assert j["format"] == 2 and j["agent"] == 2 and j["end"] == "clean", j
assert j["measurements"] == s["journal"]["records_written"] == j["keyframes"] + j["inter_ranges"] + j["anchor_ranges"], j
# Agent 1's done status, then its complete one (one record when the first it
# was heard to say was both), and the own counts when the own sources ended.
assert j["status_records"] == s["journal"]["statuses_written"] and 2 <= j["status_records"] <= 3, j
assert j["statuses"]["1"]["done"] and j["statuses"]["1"]["complete"] and j["statuses"]["2"]["done"], j
assert j["from"]["1"]["keyframes"] == s["keyframes"]["1"] and j["from"]["2"]["keyframes"] == s["keyframes"]["2"], j
print("PASS: info --json: %d measurements, %d statuses, as status.json counted them" % (j["measurements"], j["status_records"]))
PY

# solve: the daemon's final estimate, from the journal alone
"$tool" solve --config "$out/agent_2.json" --out "$out/solved" > "$out/solve.txt" || fail "solve: exit $?"
cat "$out/solve.txt"
grep -q "canonical solution" "$out/solve.txt" || fail "solve: canonical"
[ "$(grep -c "ATE [0-9.]* m against the scenario's ground truth" "$out/solve.txt")" -eq 2 ] ||
  fail "solve: each agent's ATE against the scenario's ground truth"
for a in 1 2; do
  cmp -s "$out/agent_2/agent_$a.tum" "$out/solved/agent_$a.tum" ||
    fail "agent $a's trajectory solved from the journal differs from the daemon's"
done
echo "PASS: solved from the journal, both agents' trajectories equal the daemon's byte for byte"
# The ranges at that estimate: one CSV row per fused range, and per link the
# table's count is the CSV's; the spread is about the simulated noise (0.10 m).
/usr/bin/python3 - "$out/solved/ranges.csv" "$out/solve.txt" "$out/agent_2/status.json" <<'PY' || fail "solve: the ranges"
import csv, re, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1])))
status = __import__("json").load(open(sys.argv[3]))
taken = status["counters"]["inter_ranges"] + status["counters"]["anchor_ranges"]
assert 0 < len(rows) <= taken, (len(rows), taken)
table = {}
for line in open(sys.argv[2]):
    m = re.match(r"(agents \d+-\d+|agent \d+, anchor \d+) +(\d+) +(\d+) +([-+]\d+\.\d+) +(\d+\.\d+)", line)
    if m: table[m.group(1)] = (int(m.group(2)), int(m.group(3)), float(m.group(4)), float(m.group(5)))
links = {}
for r in rows:
    name = "agents %s-%s" % (r["a"], r["b"]) if r["kind"] == "agent" else "agent %s, anchor %s" % (r["a"], r["b"])
    links.setdefault(name, []).append(r)
    assert abs(float(r["range"]) - float(r["predicted"]) - float(r["innovation"])) < 2e-4, r
assert set(links) == set(table) and len(links) >= 2, (sorted(links), sorted(table))
for name, rs in links.items():
    used = [float(r["innovation"]) for r in rs if r["gated"] == "0"]
    n, gated, mean, std = table[name]
    assert n == len(rs) and gated == len(rs) - len(used), (name, table[name], len(rs))
    assert abs(statistics.mean(used) - mean) < 2e-3, (name, mean)
    if len(used) >= 10: assert 0.03 < std < 0.3, (name, std)
print("PASS: ranges.csv: %d ranges in %d links, each link's count, mean and spread as the table says" % (len(rows), len(links)))
PY
[ "$(sha256sum "$journal" | cut -d' ' -f1)" = "$sum" ] || fail "info or solve changed the journal"
echo "PASS: the journal is unchanged"

expect() {  # expect CODE PATTERN ARGS...: exit code and a line of the output
  local want="$1" pattern="$2"; shift 2
  set +e; "$tool" "$@" > "$out/o.txt" 2>&1; local rc=$?; set -e
  [ "$rc" -eq "$want" ] && grep -q -- "$pattern" "$out/o.txt" ||
    { cat "$out/o.txt"; fail "covor-journal $* -> exit $rc (want $want), no '$pattern'"; }
  echo "PASS: covor-journal $* -> exit $rc: $(grep -m1 -- "$pattern" "$out/o.txt")"
}
size=$(stat -c %s "$journal")
head -c $((size - 5)) "$journal" > "$out/torn.covor"
expect 0 "^end: a cut-off last record" info "$out/torn.covor"
cp "$journal" "$out/damaged.covor"
printf '\xff' | dd of="$out/damaged.covor" bs=1 seek=$((size / 2)) conv=notrunc status=none
expect 1 "^end: damage after byte" info "$out/damaged.covor"
expect 0 "solving the [0-9]* measurements before it" solve --config "$out/agent_2.json" --journal "$out/damaged.covor" --out "$out/solved_damaged"
expect 2 "not a CoVOR journal" info "$out/gt.txt"
expect 2 "no such file" info "$out/none.covor"
expect 2 "not a regular file" info "$out"
expect 2 "is agent 1's journal, and .*agent_2.json is agent 2's configuration" solve --config "$out/agent_2.json" --journal "$out/agent_1/journal.covor" --out "$out/x"
sed 's/"seed": 3/"seed": 4/' "$out/agent_2.json" > "$out/other_seed.json"
expect 2 "another swarm set-up" solve --config "$out/other_seed.json" --journal "$journal" --out "$out/x"
expect 2 "config error" solve --config "$out/gt.txt" --out "$out/x"
expect 2 "a command: info or solve" 
expect 2 "unknown command 'dump'" dump "$journal"
expect 2 "solve wants --out DIR" solve --config "$out/agent_2.json"
expect 2 "--final-solve is canonical or warm" solve --config "$out/agent_2.json" --out "$out/x" --final-solve best
expect 0 "usage: covor-journal info \[--json\] FILE" --help
expect 2 "info takes one journal file" info --json
echo "PASS: covor-journal"
