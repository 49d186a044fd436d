#!/usr/bin/env bash
# covor-swarm-report on made-up swarm outputs, without DDS: every replica
# holding every agent's ground truth agrees exactly (exit 0); a replica that
# wrote no trajectory of an agent is missing, and one that holds fewer of an
# agent's keyframes than the agent had is incomplete (exit 1 for both, each
# named in report.json and on stdout); the replicas' difference is taken over
# the keyframes both hold, matched by their stamps.
set -euo pipefail
root="$1"; build="$2"
out="$build/swarm_report_test"; rm -rf "$out"; mkdir -p "$out"
report() {
  set +e
  "$build/agent/covor-swarm-report" --out "$out" --gt "$root/data/kitti00/00.txt" --times "$root/data/kitti00/times.txt" \
    --agents 2 --seed 1 > "$out/stdout.txt" 2>&1
  rc=$?
  set -e
}
fail() { echo "FAIL: $*"; cat "$out/stdout.txt"; exit 1; }

# Nothing written yet: all four trajectories missing (and the ground truth written).
report
[ "$rc" -eq 1 ] || fail "no outputs: exit $rc, wanted 1"
grep -q "(4 outputs missing, 0 incomplete)" "$out/stdout.txt" || fail "no outputs: 4 missing"
# Every replica holds the ground truth of both agents: exact agreement.
for k in 1 2; do
  mkdir -p "$out/agent_$k"
  for j in 1 2; do cp "$out/gt/agent_$j.tum" "$out/agent_$k/agent_$j.tum"; done
done
report
[ "$rc" -eq 0 ] || fail "complete outputs: exit $rc, wanted 0"
grep -q "between replicas 0.000000 m (0 outputs missing, 0 incomplete)" "$out/stdout.txt" || fail "complete outputs"
# Replica 2 lacks agent 1's last 10 keyframes, and places one it holds 1.5 m off.
n=$(wc -l < "$out/gt/agent_1.tum")
head -n $((n - 10)) "$out/gt/agent_1.tum" | awk 'NR == 5 {$2 = sprintf("%.9f", $2 + 1.5)} {print}' > "$out/agent_2/agent_1.tum"
report
[ "$rc" -eq 1 ] || fail "an incomplete replica: exit $rc, wanted 1"
grep -q "between replicas 1.500000 m (0 outputs missing, 1 incomplete)" "$out/stdout.txt" ||
  fail "an incomplete replica: 1.5 m over the keyframes both hold, 1 incomplete"
grep -q "replica 2 holds $((n - 10)) of agent 1's $n keyframes" "$out/stdout.txt" || fail "the incomplete replica named"
/usr/bin/python3 - "$out/report.json" "$n" <<'PY'
import json, sys
r, n = json.load(open(sys.argv[1])), int(sys.argv[2])
want = [{"replica": 2, "agent": 1, "keyframes": n - 10, "of": n}]
assert r["incomplete_outputs"] == want, r["incomplete_outputs"]
assert r["missing_outputs"] == 0
assert abs(r["replica_max_disagreement_m"] - 1.5) < 1e-6, r["replica_max_disagreement_m"]
print("PASS report.json:", r["incomplete_outputs"])
PY
echo "PASS"
