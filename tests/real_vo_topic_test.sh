#!/usr/bin/env bash
# A real VO's output through the ROS 2 path: covor-vo (monocular) on the real
# KITTI-06 clip writes its keyframe trajectory, whose scale is its own;
# covor-odom-publish plays it on a ROS 2 odometry topic in real time; a
# covor-agent takes it ("odometry": {"source": "ros2"}) with ranges to two
# anchors simulated from KITTI's ground truth (noise 0.05 m, seed 189), on DDS
# domain 189. The fused trajectory must come out metric, in G, with no alignment.
set -euo pipefail
root="$1"; build="$2"
. "$(dirname "$0")/agent_test_lib.sh"
kitti06_clip
scratch_dir real_vo_topic_test
echo "DDS domain 189, seed 189"
"$build/vo/covor-vo" --kitti "$clip" --out "$out/vo06.tum" | tee "$out/vo.txt"
/usr/bin/python3 - "$clip" "$out" <<'PY'
import math, random, sys
clip, out = sys.argv[1], sys.argv[2]
random.seed(189)
times = [float(l) for l in open(f"{clip}/times.txt") if l.strip()]
pos = [[float(v) for v in l.split()][3::4] for l in open(f"{clip}/poses.txt") if l.strip()]
anchors = {7: (-15.0, -5.0, 30.0), 8: (15.0, -3.0, 50.0)}
def at(t):
    for i in range(len(times) - 1):
        if times[i] <= t <= times[i + 1]:
            w = (t - times[i]) / (times[i + 1] - times[i])
            return [a + w * (b - a) for a, b in zip(pos[i], pos[i + 1])]
    return None
with open(f"{out}/ranges.csv", "w") as f:
    t = 0.0
    while t <= times[-1]:
        for k, (a, pa) in enumerate(sorted(anchors.items())):
            p = at(t + 0.05 * k)
            if p:
                f.write(f"{t + 0.05 * k:.3f},1,anchor,{a},{math.dist(pa, p) + random.gauss(0, 0.05):.4f},0.1\n")
        t += 0.1
PY
cat > "$out/agent.json" <<JSON
{"agent_id": 1, "domain_id": 189, "output_dir": "$out/agent", "rate": 1.0, "output_period_s": 0.5,
 "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "monocular": true}],
           "anchors": [{"id": 7, "p_G": [-15, -5, 30]}, {"id": 8, "p_G": [15, -3, 50]}]},
 "odometry": {"source": "ros2", "ros2": {"topic": "/covor_vo/odometry", "type": "geometry_msgs/msg/PoseStamped",
              "keyframes": {"min_distance": 0.5}}},
 "ranging": {"source": "csv", "csv": "$out/ranges.csv"}}
JSON
epoch=$(/usr/bin/python3 -c 'import time; print(f"{time.time() + 3:.3f}")')
"$build/agent/covor-agent" --config "$out/agent.json" --epoch "$epoch" > "$out/agent.log" 2>&1 &
pid=$!
trap 'kill -TERM $pid 2>/dev/null || true' EXIT
rc=0
"$build/agent/covor-odom-publish" --loopback --domain 189 --topic /covor_vo/odometry --type geometry_msgs/msg/PoseStamped \
  --trajectory "$out/vo06.tum" --epoch "$epoch" --wait 20 > "$out/publish.txt" 2>&1 || rc=$?
sleep 1.5
kill -TERM "$pid"; wait "$pid" || { echo "FAIL: covor-agent's exit"; tail -20 "$out/agent.log"; exit 1; }
trap - EXIT
[ "$rc" -eq 0 ] || { echo "FAIL: covor-odom-publish exit $rc"; cat "$out/publish.txt"; exit 1; }
cat "$out/publish.txt"
/usr/bin/python3 - "$clip" "$out" <<'PY' || { echo "FAIL: the fused trajectory"; tail -30 "$out/agent.log"; exit 1; }
import json, math, sys
clip, out = sys.argv[1], sys.argv[2]
times = [float(l) for l in open(f"{clip}/times.txt") if l.strip()]
pos = [[float(v) for v in l.split()][3::4] for l in open(f"{clip}/poses.txt") if l.strip()]
def gt(t):
    i = min(range(len(times)), key=lambda k: abs(times[k] - t))
    return pos[i]
st = json.load(open(f"{out}/agent/status.json"))
o = st["odometry"]
print("odometry status:", json.dumps(o))
vo = [[float(v) for v in l.split()] for l in open(f"{out}/vo06.tum") if l.strip() and not l.startswith("#")]
assert o["messages"] == len(vo) and o["poses"] == len(vo), (o["messages"], len(vo))
est = [[float(v) for v in l.split()] for l in open(f"{out}/agent/agent_1.tum")]
assert len(est) == o["keyframes"] and len(est) >= 20, (len(est), o["keyframes"])
rms = lambda errs: math.sqrt(sum(e * e for e in errs) / len(errs))
ate = rms([math.dist(e[1:4], gt(e[0])) for e in est])
# The VO's own trajectory taken as metres, from the same start, with no alignment either.
ate_vo = rms([math.dist([a - b for a, b in zip(v[1:4], vo[0][1:4])], gt(v[0])) for v in vo])
path = sum(math.dist(pos[i], pos[i + 1]) for i in range(len(pos) - 1))
print(f"{len(est)} keyframes over {path:.1f} m: fused ATE {ate:.3f} m (no alignment), the VO's own units as metres {ate_vo:.3f} m")
assert ate < 0.5 * ate_vo and ate < 1.0, (ate, ate_vo)
PY
echo "PASS a real VO's output, fused from a ROS 2 topic, came out metric"
