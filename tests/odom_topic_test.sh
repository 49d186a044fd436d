#!/usr/bin/env bash
# covor-agent fusing another VO's poses from a ROS 2 topic, as a user runs it:
# two processes, covor-agent ("odometry": {"source": "ros2"}) and
# covor-odom-publish playing a monocular VO's trajectory at half scale as a
# REP 103 body (nav_msgs/msg/Odometry), on DDS domain 186 over loopback; ranges
# to two anchors from a CSV log (docs/external_odometry.md). As root, a second
# covor-odom-publish runs as another robot's VO on the same topic and domain,
# with the same frame names, on a host of its own (a UTS namespace: hostname
# covor-robot2): its poses must all be rejected (other_host), and the fusion
# be as without it.
set -euo pipefail
root="$1"; build="$2"
out="$build/odom_topic_test"; rm -rf "$out"; mkdir -p "$out"
echo "DDS domain 186, seed 186"
# The truth (the camera in G), its trajectory file and the ranges.
/usr/bin/python3 - "$out" <<'PY'
import math, random, sys
out = sys.argv[1]
random.seed(186)
anchors = {7: (-20.0, -10.0, 50.0), 8: (25.0, -5.0, 80.0)}
def pos(t): return (8.0 * math.sin(0.1 * t), 0.0, 4.0 * t)
def heading(t): return math.atan2(0.8 * math.cos(0.1 * t), 4.0)  # about the down axis y
with open(f"{out}/camera.tum", "w") as f:
    for i in range(0, 16 * 20 + 1):
        t = 0.05 * i; p = pos(t); h = heading(t)
        f.write(f"{t:.3f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} 0 {math.sin(h / 2):.12f} 0 {math.cos(h / 2):.12f}\n")
with open(f"{out}/ranges.csv", "w") as f:
    for i in range(0, 16 * 10 + 1):
        for k, (a, pa) in enumerate(sorted(anchors.items())):
            t = 0.1 * i + 0.05 * k
            d = math.dist(pa, pos(t)) + random.gauss(0.0, 0.05)
            f.write(f"{t:.3f},1,anchor,{a},{d:.4f},0.1\n")
h0 = heading(0.0)
print(f"{math.sin(h0 / 2):.12f} {math.cos(h0 / 2):.12f}", file=open(f"{out}/q0", "w"))
PY
read -r qy qw < "$out/q0"
cat > "$out/agent.json" <<JSON
{"agent_id": 1, "domain_id": 186, "output_dir": "$out/agent", "rate": 1.0, "output_period_s": 0.5,
 "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, $qy, 0, $qw]}, "monocular": true}],
           "anchors": [{"id": 7, "p_G": [-20, -10, 50]}, {"id": 8, "p_G": [25, -5, 80]}]},
 "odometry": {"source": "ros2", "ros2": {"topic": "/vio/odometry", "camera_in_child": "optical",
              "keyframes": {"min_distance": 1.0}}},
 "ranging": {"source": "csv", "csv": "$out/ranges.csv"}}
JSON
"$build/agent/covor-agent" --config "$out/agent.json" --check > "$out/check.txt" ||
  { echo "FAIL: --check"; cat "$out/check.txt"; exit 1; }
grep -q "odometry: ros2 /vio/odometry (nav_msgs/msg/Odometry, domain 186)" "$out/check.txt" ||
  { echo "FAIL: --check does not say where the odometry comes from"; cat "$out/check.txt"; exit 1; }
epoch=$(/usr/bin/python3 -c 'import time; print(f"{time.time() + 3:.3f}")')
"$build/agent/covor-agent" --config "$out/agent.json" --epoch "$epoch" > "$out/agent.log" 2>&1 &
pid=$!
trap 'kill -TERM $pid 2>/dev/null || true' EXIT
rc=0 other=0 other_pid=""
if [ "$(id -u)" -eq 0 ] && unshare --uts true 2>/dev/null; then
  # Robot 2's VO: the same path at another scale, on another host.
  unshare --uts /bin/sh -c 'hostname covor-robot2 && exec "$@"' sh \
    "$build/agent/covor-odom-publish" --loopback --domain 186 --trajectory "$out/camera.tum" --scale 0.8 --rep103 \
    --epoch "$epoch" --wait 20 > "$out/publish_robot2.txt" 2>&1 &
  other_pid=$!; other=321
else
  echo "SKIP the second robot's VO: needs root for a UTS namespace"
fi
"$build/agent/covor-odom-publish" --loopback --domain 186 --trajectory "$out/camera.tum" --scale 0.5 --rep103 \
  --epoch "$epoch" --wait 20 > "$out/publish.txt" 2>&1 || rc=$?
if [ -n "$other_pid" ]; then
  wait "$other_pid" || { echo "FAIL: robot 2's covor-odom-publish"; cat "$out/publish_robot2.txt"; exit 1; }
fi
sleep 1
kill -TERM "$pid"; wait "$pid" || { echo "FAIL: covor-agent's exit"; tail -20 "$out/agent.log"; exit 1; }
trap - EXIT
[ "$rc" -eq 0 ] || { echo "FAIL: covor-odom-publish exit $rc"; cat "$out/publish.txt"; exit 1; }
cat "$out/publish.txt"
grep -qE "odometry: [12] publishers? of nav_msgs/msg/Odometry on /vio/odometry" "$out/agent.log" ||
  { echo "FAIL: the agent never saw the publisher"; tail -30 "$out/agent.log"; exit 1; }
if [ -n "$other_pid" ]; then
  grep "a publisher on host" "$out/agent.log"
  grep -q "a publisher on host 'covor-robot2' .*its poses are rejected" "$out/agent.log" ||
    { echo "FAIL: the agent did not name the other robot's VO"; tail -30 "$out/agent.log"; exit 1; }
fi
/usr/bin/python3 - "$out" "$other" <<'PY' || { echo "FAIL: the fused trajectory"; tail -30 "$out/agent.log"; exit 1; }
import json, math, sys
out, other = sys.argv[1], int(sys.argv[2])
st = json.load(open(f"{out}/agent/status.json"))
o = st["odometry"]
print("odometry status:", json.dumps(o))
assert o["messages"] == 321 + other, o["messages"]  # the publishers waited for the agent: every pose arrived
assert o["poses"] == 321 and o["relinks"] == 0, o
assert o["rejected"]["other_host"] == other and sum(o["rejected"].values()) == other, o["rejected"]
if other:
    print(f"robot 2's VO on the same topic: its {other} poses rejected (other_host)")
est = [[float(v) for v in l.split()] for l in open(f"{out}/agent/agent_1.tum")]
assert len(est) == o["keyframes"] and len(est) >= 25, (len(est), o["keyframes"])
se = sum(math.dist(e[1:4], (8.0 * math.sin(0.1 * e[0]), 0.0, 4.0 * e[0])) ** 2 for e in est)
ate = math.sqrt(se / len(est))
vo = math.sqrt(sum((0.5 * math.hypot(8.0 * math.sin(0.1 * e[0]), 4.0 * e[0])) ** 2 for e in est) / len(est))
print(f"{len(est)} keyframes: fused ATE {ate:.3f} m, the VO at its own scale {vo:.1f} m")
assert ate < 0.5, ate
PY
echo "PASS covor-agent fused a VO's poses from a ROS 2 topic in another process"
