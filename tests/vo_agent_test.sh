#!/usr/bin/env bash
# covor-agent with the built-in VO on the real KITTI-06 clip (one agent, no
# ranges): it must run, exit 0 on its own and write its keyframe trajectory,
# and its pose output must carry the live pose at every frame
# (docs/pose_output.md), read here by covor-pose-echo.
set -euo pipefail
root="$1"; build="$2"
. "$(dirname "$0")/agent_test_lib.sh"
kitti06_clip
scratch_dir vo_agent_test
cat > "$out/agent.json" <<JSON
{
  "agent_id": 1, "domain_id": 109, "output_dir": "$out/agent_1", "rate": 2.0, "linger_s": 2,
  "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "monocular": true}]},
  "odometry": {"source": "images", "kitti": "$clip"},
  "ranging": {"source": "none"},
  "pose_output": {}
}
JSON
"$build/agent/covor-pose-echo" --loopback --domain 109 --timeout 60 > "$out/poses.txt" 2> "$out/echo.err" &
echo_pid=$!
# The mission starts 2 s after the agent does, so that the echo has found the
# pose output before the first frame (discovery can take most of a second:
# a pose written before it is one the echo never sees).
epoch=$(awk "BEGIN {printf \"%.3f\", $(date +%s.%N) + 2.0}")
timeout 120 "$build/agent/covor-agent" --config "$out/agent.json" --epoch "$epoch"
sleep 1
kill "$echo_pid" 2>/dev/null || true
wait "$echo_pid" 2>/dev/null || true
n=$(wc -l < "$out/agent_1/agent_1.tum")
echo "keyframes written: $n"
[ "$n" -ge 20 ] || { echo "FAIL: expected at least 20 keyframes"; exit 1; }
grep -q '"final": true' "$out/agent_1/status.json" || { echo "FAIL: no final status"; exit 1; }
/usr/bin/python3 - "$out/poses.txt" "$out/agent_1/agent_1.tum" "$n" <<'PY' || { echo "FAIL: pose output"; cat "$out/echo.err"; exit 1; }
import sys
poses = [l.split() for l in open(sys.argv[1]) if l.strip()]
tum = [l.split() for l in open(sys.argv[2]) if l.strip() and not l.startswith("#")]
keyframes = int(sys.argv[3])
print(f"pose output: {len(poses)} poses for {keyframes} keyframes of 51 frames")
# The live pose at (nearly) every frame, more than one per keyframe, then the final estimate.
assert keyframes + 5 <= len(poses) <= 52, len(poses)
assert all(p[1] == "covor_g" for p in poses)
stamps = [float(p[0]) for p in poses]
assert all(b >= a for a, b in zip(stamps, stamps[1:])), "stamps go back"
last = [float(v) for v in poses[-1][2:5]]
final = [float(v) for v in tum[-1][1:4]]
d = sum((a - b) ** 2 for a, b in zip(last, final)) ** 0.5
print(f"the last pose is {d:.4f} m from the final keyframe estimate")
assert d < 2e-3, (last, final)
PY
echo PASS
