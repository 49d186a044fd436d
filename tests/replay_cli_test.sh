#!/usr/bin/env bash
# covor-replay as a user runs it: every bad argument is refused with exit 2
# and a message that names it, every unusable file with exit 1 and its name;
# a run writes the output directory that users, plots and later tools rely on
# (report.json, <mode>/agent_<k>.tum, the plot), its ATE is the one the
# trajectory files give against the ground-truth files, and the same seed
# gives the same report.
set -uo pipefail
root="$1"; build="$2"
. "$(dirname "$0")/cli_expect.sh"
cli_test "$build/agent/covor-replay" replay_cli_test
replay="$cli"
# The first 800 frames of KITTI-00 (2 agents of 400 frames, about 40 s each).
head -n 800 "$root/data/kitti00/00.txt" > "$out/gt.txt"
head -n 800 "$root/data/kitti00/times.txt" > "$out/times.txt"
mkdir -p "$out/short"  # (a times.txt next to --gt is its times)
head -n 5 "$root/data/kitti00/00.txt" > "$out/short/short.txt"
echo '{"graph": {"colour": 1}}' > "$out/bad_key.json"
expect 0 "usage: covor-replay" --help
# Every tool says how it is used, with exit 0 (covor-swarm-report and
# covor-lias-fuse took --help for an option without its value).
for tool in agent/covor-agent agent/covor-journal agent/covor-lias-fuse agent/covor-odom-publish agent/covor-pose-echo \
            agent/covor-swarm-report ranging/covor-uwb-fit vo/covor-vo; do
  cli="$build/$tool"
  expect 0 "usage: $(basename "$tool")" --help
  expect 0 "usage: $(basename "$tool")" -h
done
cli="$replay"
expect 2 "unknown option\|--frobnicate" --frobnicate
expect 2 "--agents: expected a whole number in \[1, 64\], got '0'" --agents 0
expect 2 "--agents: expected a whole number in \[1, 64\], got '2.5'" --agents 2.5
expect 2 "--seed: expected a whole number in \[0, 1e+15\], got '-1'" --seed -1
expect 2 "--uwb-rate: expected a number in \[0.01, 100\], got 'fast'" --uwb-rate fast
expect 2 "--gt needs a value" --gt
expect 2 "--clock-offset: agent 9 is not in a swarm of 4" --clock-offset 9:0.5
expect 2 "--clock-offset: expected AGENT:SECONDS, got '1:soon'" --clock-offset 1:soon
expect 2 "bad_key.json:/graph/colour" --config "$out/bad_key.json" --out "$out/never"
expect 1 "/nope.txt: cannot open" --gt /nope.txt --out "$out/never"
expect 1 "a trajectory of 5 poses is too short for 4 agents" --gt "$out/short/short.txt" --out "$out/never"
expect 1 "short.txt: 5 poses, but the ground truth has 800" --gt "$out/gt.txt" --vo-trajectory "$out/short/short.txt" --out "$out/never"
[ ! -e "$out/never" ] || { echo "FAIL: a refused run wrote $out/never"; fails=$((fails + 1)); }

# A run, and the same run again, into a directory whose name has a quote and
# a space (the plot is run without a shell: it is one argument).
for run in a "b it's"; do
  "$replay" --gt "$out/gt.txt" --times "$out/times.txt" --agents 2 --seed 7 --out "$out/$run" --quiet \
    > "$out/$run.stdout" 2> "$out/$run.stderr" ||
    { echo "FAIL: the run exited $?"; cat "$out/$run.stdout" "$out/$run.stderr"; exit 1; }
done
grep -q "ATE vo\[m\]  ATE +inter\[m\]  ATE +inter+anchor\[m\]" "$out/a.stdout" ||
  { echo "FAIL: no ATE table on stdout"; cat "$out/a.stdout"; fails=$((fails + 1)); }
/usr/bin/python3 - "$out" "$("$build/agent/covor-agent" --version)" <<'PY' || fails=$((fails + 1))
import json, math, os, sys
out, agent_version = sys.argv[1], sys.argv[2]
ok = True
def check(cond, what):
    global ok
    print(("PASS " if cond else "FAIL ") + what)
    ok = ok and cond
r = json.load(open(out + "/a/report.json"))
check(r["seed"] == 7, "report.json holds the seed (%s)" % r["seed"])
check(("covor-agent " + r["versions"]["covor"] + " ") in agent_version + " " and r["versions"]["ceres"] and r["versions"]["eigen"],
      "and the versions: %s" % r["versions"])
t = r["timing_ms"]
check(all(k in t and t[k] >= 0 for k in ("check_fusion_mean", "fusion_per_keyframe_mean", "fusion_update_p99", "batch_total")),
      "and the timing: CheckFusion %.4f ms, DataFusion %.4f ms per keyframe" % (t["check_fusion_mean"], t["fusion_per_keyframe_mean"]))
check(r["peak_rss_mb"] > 1, "and the peak memory: %.1f MB" % r["peak_rss_mb"])
check([a["id"] for a in r["agents"]] == [1, 2], "two agents")
def tum(p):
    return [[float(x) for x in l.split()] for l in open(p) if l.strip() and not l.startswith("#")]
for a in r["agents"]:
    k = a["id"]
    gt = tum("%s/a/gt/agent_%d.tum" % (out, k))
    check(len(gt) == a["keyframes"] > 50, "agent %d: %d keyframes in gt/agent_%d.tum" % (k, len(gt), k))
    for mode in ("vo", "vo_inter", "vo_inter_anchor"):
        est = tum("%s/a/%s/agent_%d.tum" % (out, mode, k))
        same_times = len(est) == len(gt) and all(abs(e[0] - g[0]) < 1e-6 for e, g in zip(est, gt))
        ate = math.sqrt(sum(sum((e[i] - g[i]) ** 2 for i in (1, 2, 3)) for e, g in zip(est, gt)) / len(gt)) if same_times else float("nan")
        # The files hold 6 decimals (1 um): the ATE from them is the report's to 1e-5 m.
        check(same_times and abs(ate - a["ate_m"][mode]) < 1e-5,
              "agent %d, %s: ATE from the files %.4f m, the report's %.4f m" % (k, mode, ate, a["ate_m"][mode]))
    # Ground truth (KITTI-00's first 800 frames, seed 7): fused well under VO.
    check(a["ate_m"]["vo_inter_anchor"] < 0.6 * a["ate_m"]["vo"],
          "agent %d: fused ATE %.2f m < 0.6 x VO-only %.2f m" % (k, a["ate_m"]["vo_inter_anchor"], a["ate_m"]["vo"]))
    av = a["availability"]
    check(0 <= av["anchor"] <= 1, "agent %d: availability of the anchor %.2f" % (k, av["anchor"]))
b = json.load(open(out + "/b it's/report.json"))
check([a["ate_m"] for a in r["agents"]] == [a["ate_m"] for a in b["agents"]], "the same seed gives the same ATE, bit for bit")
png = out + "/a/trajectories.png"
if os.path.exists("/usr/bin/python3") and os.system("/usr/bin/python3 -c 'import matplotlib' 2>/dev/null") == 0:
    for p in (png, out + "/b it's/trajectories.png"):
        check(os.path.exists(p) and open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n", "the plot is a PNG: " + p)
sys.exit(0 if ok else 1)
PY
[ "$fails" -eq 0 ] || { echo "FAIL: $fails checks"; exit 1; }
echo "PASS: covor-replay's command line"
