#!/usr/bin/env bash
# covor-pose-echo prints the poses a running covor-agent publishes
# (docs/pose_output.md): a consumer on the robot, as a new user would check it.
set -euo pipefail
root="$1"; build="$2"
out="$build/pose_echo_test"; rm -rf "$out"; mkdir -p "$out"
cat > "$out/agent.json" <<JSON
{"agent_id": 2, "domain_id": 122, "output_dir": "$out/agent", "rate": 20, "output_period_s": 0.5,
 "pose_output": {"topic": "/robot2/fused_pose", "frame_id": "covor_g"},
 "scenario": {"gt": "$root/data/kitti00/00.txt", "times": "$root/data/kitti00/times.txt", "agents": 4, "seed": 1}}
JSON
"$build/agent/covor-agent" --config "$out/agent.json" > "$out/agent.log" 2>&1 &
pid=$!
trap 'kill -TERM $pid 2>/dev/null || true' EXIT
rc=0
"$build/agent/covor-pose-echo" --loopback --domain 122 --topic /robot2/fused_pose --count 5 --timeout 30 \
  > "$out/echo.txt" 2> "$out/echo.err" || rc=$?
kill -TERM "$pid"; wait "$pid" || true; trap - EXIT
[ "$rc" -eq 0 ] || { echo "FAIL: covor-pose-echo exit $rc"; cat "$out/echo.err" "$out/agent.log"; exit 1; }
/usr/bin/python3 - "$out/echo.txt" <<'PY' || { echo "FAIL: the echoed poses"; cat "$out/echo.txt"; exit 1; }
import math, sys
lines = [l.split() for l in open(sys.argv[1])]
assert len(lines) == 5, len(lines)
last = 0.0
for f in lines:
    assert len(f) == 10 and f[1] == "covor_g", f
    stamp, q, sigma = float(f[0]), [float(v) for v in f[5:9]], float(f[9])
    assert stamp >= last, (stamp, last)
    last = stamp
    assert abs(math.sqrt(sum(v * v for v in q)) - 1) < 1e-5, f
    assert 0 < sigma < 1e3, f
print(f"echoed 5 poses, last stamp {last:.3f} s, last position {lines[-1][2:5]} m, sigma {lines[-1][9]} m")
PY
grep -q "pose output: /robot2/fused_pose (DDS topic rt/robot2/fused_pose, domain 122" "$out/agent.log" ||
  { echo "FAIL: the agent does not log its pose output"; cat "$out/agent.log"; exit 1; }
echo "PASS covor-pose-echo: 5 poses from a running covor-agent"
