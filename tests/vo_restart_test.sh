#!/usr/bin/env bash
# covor-agent with the built-in VO on the real KITTI-06 clip, killed (-9) in
# the middle and restarted: it starts from its journal, the VO goes on after
# its last journalled keyframe (ids continue, no conflicts), and the
# trajectory continues where it was instead of starting again at the origin.
set -euo pipefail
root="$1"; build="$2"
. "$(dirname "$0")/agent_test_lib.sh"
kitti06_clip
scratch_dir vo_restart_test
cat > "$out/agent.json" <<JSON
{
  "agent_id": 1, "domain_id": 112, "output_dir": "$out/agent_1", "rate": 1.0, "linger_s": 1,
  "output_period_s": 0.2,
  "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "monocular": true}]},
  "odometry": {"source": "images", "kitti": "$clip"},
  "ranging": {"source": "none"}
}
JSON
epoch=$(awk "BEGIN {printf \"%.3f\", $(date +%s.%N) + 1.0}")
"$build/agent/covor-agent" --config "$out/agent.json" --epoch "$epoch" > "$out/first.log" 2>&1 &
pid=$!
# Kill it once it has published some keyframes (about halfway through the clip).
for _ in $(seq 1 100); do
  sleep 0.1
  n=$(/usr/bin/python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['keyframes']['1'])" "$out/agent_1/status.json" 2>/dev/null || echo 0)
  [ "$n" -ge 10 ] && break
done
kill -9 "$pid"; wait "$pid" 2>/dev/null || true
echo "killed after $n keyframes"
[ "$n" -ge 10 ] || { echo "FAIL: no keyframes before the kill"; cat "$out/first.log"; exit 1; }
timeout 120 "$build/agent/covor-agent" --config "$out/agent.json" --epoch "$epoch" > "$out/second.log" 2>&1 ||
  { echo "FAIL: the restarted agent failed"; cat "$out/second.log"; exit 1; }
grep -q "VO resumes after keyframe" "$out/second.log" || { echo "FAIL: the VO did not resume"; cat "$out/second.log"; exit 1; }
/usr/bin/python3 - "$out" "$clip" <<'PY'
import json, sys
import numpy as np
out, clip = sys.argv[1], sys.argv[2]
s = json.load(open(out + "/agent_1/status.json"))
ok = True
def check(cond, what):
    global ok
    print(("PASS " if cond else "FAIL ") + what)
    ok = ok and cond
restored = s["journal"]["restored"]
check(restored >= 10, "%d keyframes restored from the journal" % restored)
check(s["final"], "final status written")
rej = s["counters"]["rejected"]
check(not rej, "nothing rejected (no keyframe id reused): %s" % rej)
n = s["keyframes"]["1"]
tum = np.loadtxt(out + "/agent_1/agent_1.tum")
check(len(tum) == n and n >= restored + 5, "%d keyframes in all, %d after the restart" % (n, n - restored))
check(np.all(np.diff(tum[:, 0]) > 0), "keyframe times increase across the restart")
# The trajectory goes on from where it was: the step across the restart is
# like the others (the clip drives straight on; a VO that started again at
# the origin would jump back by the whole path so far).
steps = np.linalg.norm(np.diff(tum[:, 1:4], axis=0), axis=1)
med = np.median(steps)
k = restored - 1
check(steps[k] < 4 * med, "step across the restart %.3f, median step %.3f (VO units)" % (steps[k], med))
path = np.sum(steps[:k])
check(np.linalg.norm(tum[-1, 1:4]) > path, "the end is %.2f from the start, beyond the %.2f driven before the kill" %
      (np.linalg.norm(tum[-1, 1:4]), path))
sys.exit(0 if ok else 1)
PY
echo PASS
