#!/usr/bin/env bash
# A daemon killed again while its restart is still solving what the journal
# held loses nothing that arrived during that solve: it was journalled at
# once (docs/journal.md). Run 1 journals part of a mission and stops. Run 2
# restarts with a solver made slow on purpose (the whole graph free,
# 50 iterations, a solve after every ranging epoch), so that its restore
# solve takes seconds, and is killed with SIGKILL in the middle of it, while
# its own sources have produced new measurements. Run 3 must restore more
# than run 1 wrote.
set -euo pipefail
root="$1"; build="$2"
out="$build/restore_window_test"; rm -rf "$out"; mkdir -p "$out"
scenario="\"scenario\": {\"gt\": \"$root/data/kitti00/00.txt\", \"times\": \"$root/data/kitti00/times.txt\", \"agents\": 1, \"seed\": 1, \"uwb_rate_hz\": 20}"
cat > "$out/agent.json" <<JSON
{"agent_id": 1, "domain_id": 127, "output_dir": "$out/agent", "rate": 20, "linger_s": 0, $scenario}
JSON
cat > "$out/slow.json" <<JSON
{"agent_id": 1, "domain_id": 127, "output_dir": "$out/agent", "rate": 20, "linger_s": 0,
 "fusion": {"solver": {"window": 100000, "max_iterations": 50, "check_chi2": 0, "function_tolerance": 1e-15}},
 $scenario}
JSON
agent="$build/agent/covor-agent"

# Run 1: 8 s of the mission (160 s of swarm time), then SIGTERM.
"$agent" --config "$out/agent.json" > "$out/run1.log" 2>&1 & pid=$!
sleep 8; kill -TERM "$pid"; wait "$pid"
written=$(/usr/bin/python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['journal']['records_written'])" "$out/agent/status.json")
echo "run 1: $written measurements journalled"

# Run 2: killed 1 s into its restore solve (which takes about 3 s here).
"$agent" --config "$out/slow.json" > "$out/run2.log" 2>&1 & pid=$!
for _ in $(seq 100); do grep -q 'measurements restored' "$out/run2.log" && break; sleep 0.05; done
sleep 1
if grep -q 'graph restored' "$out/run2.log"; then
  kill -KILL "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true
  echo "FAIL: the restore solve ended before the kill (the test could not open its window)"; cat "$out/run2.log"; exit 1
fi
kill -KILL "$pid"; wait "$pid" 2>/dev/null || true
echo "run 2: killed during its restore solve"

# Run 3: what it restores.
"$agent" --config "$out/agent.json" > "$out/run3.log" 2>&1 & pid=$!
for _ in $(seq 200); do grep -q 'graph restored' "$out/run3.log" && break; sleep 0.05; done
kill -TERM "$pid"; wait "$pid"
restored=$(sed -n 's/.*journal: \([0-9]*\) measurements restored.*/\1/p' "$out/run3.log" | head -1)
echo "run 3: $restored measurements restored, $((restored - written)) of them from run 2's restore"
/usr/bin/python3 - "$out/agent/status.json" "$written" "$restored" <<'PY' || { tail -5 "$out"/run*.log; exit 1; }
import json, sys
j = json.load(open(sys.argv[1]))["journal"]
written, restored = int(sys.argv[2]), int(sys.argv[3])
assert restored > written + 50, (restored, written)
assert j["damaged_bytes"] == 0 and j["records_lost"] == 0 and j["error"] == "", j
print("PASS: what arrived during the killed restore solve was journalled (%d torn bytes dropped)" % j["torn_bytes"])
PY
