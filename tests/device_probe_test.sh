#!/usr/bin/env bash
# covor-agent --check --probe: a robot's live devices, read for a few seconds
# before a mission. A simulated UWB device on a pseudo-terminal
# (tests/fake_uwb.py: anchor 7, an anchor 9 the swarm does not know, agent 2,
# one corrupted line) and a GStreamer test camera. The report must say what
# each gave and where the configuration disagrees; a device that gives nothing
# makes it exit 1, and a device held by a running agent is not read.
set -uo pipefail
root="$1"; build="$2"
agent="$build/agent/covor-agent"
out="$build/device_probe_test"; rm -rf "$out"; mkdir -p "$out"
fails=0
check() {  # check PATTERN: the last report holds it
  if grep -q -- "$1" "$out/report.txt"; then echo "PASS: $1"; else echo "FAIL: no '$1' in:"; cat "$out/report.txt"; fails=$((fails + 1)); fi
}
pids=""  # the simulated devices and writers, killed at the exit
trap 'kill $pids 2>/dev/null' EXIT
fake_device() {  # fake_device LINK SECONDS [KIND]: tests/fake_uwb.py at LINK, once it is there
  python3 "$root/tests/fake_uwb.py" "$@" & pids="$pids $!"
  for _ in $(seq 50); do [ -e "$1" ] && break; sleep 0.1; done
}
fake_device "$out/uwb" 30
config() {  # config FILE UWB_DEVICE CAMERA_WIDTH
  cat > "$1" <<JSON
{"agent_id": 1, "domain_id": 138, "output_dir": "$out/run",
 "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}},
                      {"id": 2, "S_G_L": {"t": [5, 0, 0], "q_xyzw": [0, 0, 0, 1]}}],
           "anchors": [{"id": 7, "p_G": [0, -5, 20]}]},
 "odometry": {"source": "camera",
              "camera": {"device": "videotestsrc is-live=true ! video/x-raw,format=GRAY8,width=$3,height=240,framerate=15/1 ! appsink"},
              "calibration": {"fx": 300, "fy": 300, "cx": 160, "cy": 120, "width": 320, "height": 240}},
 "ranging": {"source": "serial", "device": "$2", "protocol": "covor"}}
JSON
}
probe() {  # probe WANT_RC CONFIG
  local got=0
  "$agent" --config "$2" --probe 2 > "$out/report.txt" 2> "$out/stderr.txt" || got=$?
  if [ "$got" -eq "$1" ]; then echo "PASS: exit $got"; else echo "FAIL: exit $got, want $1"; cat "$out/report.txt" "$out/stderr.txt"; fails=$((fails + 1)); fi
}

config "$out/good.json" "$out/uwb" 320
probe 0 "$out/good.json"
check "uwb: $out/uwb (covor protocol, 115200 baud): opened; "
check "uwb:   anchor 7: [1-9][0-9]* ranges, 12.0[0-9]-12.0[0-9] m$"
check "uwb:   anchor 9: [1-9][0-9]* ranges, 3.20-3.20 m: not in swarm/anchors: the graph would reject them (unknown anchor)"
check "uwb:   agent 2: [1-9][0-9]* ranges, 4.30-4.30 m$"
check "uwb:   device clock: host time minus device time"
check "uwb:   received minus first-path power: 1.0 dB median, 1.0 to 1.0 dB; likely NLOS (over 6 dB): 0 of [1-9][0-9]* ranges"
check "camera: .*appsink: opened"
check "camera: .*appsink: [1-9][0-9]* frames in [0-9.]* s ([0-9.]* a second), calibration 320x240"

# A UWB device that is not there, and a camera of another size than its calibration.
config "$out/bad.json" "$out/not_there" 160
probe 1 "$out/bad.json"
check "uwb: $out/not_there (covor protocol, 115200 baud): cannot open: $out/not_there: No such file or directory"
check "delivers 160x240 frames, calibrated for 320x240; they are rejected"
check "camera:   rejected: not of the calibrated size [1-9]"

# A DWM1001: its anchors by their short addresses (022E = 558 is configured, 9280 is not).
fake_device "$out/dwm" 15 dwm1001
config "$out/dwm.json" "$out/dwm" 320
sed -i 's/"protocol": "covor"/"protocol": "dwm1001"/; s/"id": 7,/"id": 558,/' "$out/dwm.json"
probe 0 "$out/dwm.json"
check "uwb: $out/dwm (dwm1001 protocol, 115200 baud): opened; "
check "uwb:   anchor 558 (short address 022E): [1-9][0-9]* ranges, 3.44-3.44 m$"
check "uwb:   anchor 37504 (short address 9280): [1-9][0-9]* ranges, 5.68-5.68 m: not in swarm/anchors"

# A Nooploop LinkTrack module (binary NodeFrame2 frames): its default baud
# rate, the peers by their module ids and roles, the bad frame counted.
fake_device "$out/linktrack" 15 linktrack
config "$out/linktrack.json" "$out/linktrack" 320
sed -i 's/"protocol": "covor"/"protocol": "linktrack"/' "$out/linktrack.json"
probe 0 "$out/linktrack.json"
check "uwb: $out/linktrack (linktrack protocol, 921600 baud): opened; [1-9][0-9]* frames in "
check "uwb:   anchor 7: [1-9][0-9]* ranges, 12.0[0-9]-12.0[0-9] m$"
check "uwb:   anchor 9: [1-9][0-9]* ranges, 3.20-3.20 m: not in swarm/anchors"
check "uwb:   agent 2: [1-9][0-9]* ranges, 4.30-4.30 m$"
check "uwb:   rejected: bad checksum [1-9][0-9]*$"
check "uwb:   device clock: host time minus device time"
# Its powers (received -80, first path -90 dBm): every range likely NLOS, and said.
check "uwb:   received minus first-path power: 10.0 dB median, 10.0 to 10.0 dB; likely NLOS (over 6 dB): \([1-9][0-9]*\) of \1 ranges, their sigma times 3$"
check "uwb:   most ranges would be weighted as likely NLOS: .* raise ranging/nlos/power_gap_db above 10.0 dB$"

# A LinkTrack tag of the anchor-based mode (TagFrame0): the anchors by their
# index in the frame, no powers.
fake_device "$out/lp_tag" 15 linktrack-tag
config "$out/lp_tag.json" "$out/lp_tag" 320
sed -i 's/"protocol": "covor"/"protocol": "linktrack"/' "$out/lp_tag.json"
probe 0 "$out/lp_tag.json"
check "uwb: $out/lp_tag (linktrack protocol, 921600 baud): opened; [1-9][0-9]* frames in "
check "uwb:   anchor 0: [1-9][0-9]* ranges, 12.0[0-9]-12.0[0-9] m: not in swarm/anchors"
check "uwb:   anchor 3: [1-9][0-9]* ranges, 3.20-3.20 m: not in swarm/anchors"
check "uwb:   rejected: bad checksum [1-9][0-9]*$"
if grep -q "first-path power" "$out/report.txt"; then echo "FAIL: powers from a TagFrame0"; fails=$((fails + 1)); fi

# A range pipe: another program writes the range log's rows, stamped with
# their Unix time (one of them another agent's).
mkfifo "$out/pipe"
python3 - "$out/pipe" <<'PY' & writer=$!; pids="$pids $writer"
import sys, time
try:
    with open(sys.argv[1], "w") as f:  # waits for the probe to open it
        for i in range(60):
            f.write("%.6f,1,anchor,7,%.4f,0.1000\n" % (time.time(), 12.0 + 0.01 * (i % 5)))
            if i == 3:
                f.write("%.6f,2,anchor,7,5.0,0.1\n" % time.time())
            if i == 10:  # stamped 30 ms ahead of this host's clock (taken: under 1 s)
                f.write("%.6f,1,anchor,7,12.0000,0.1000\n" % (time.time() + 0.03))
            f.flush()
            time.sleep(0.05)
except BrokenPipeError:  # the probe has read enough
    pass
PY
config "$out/pipe.json" "$out/unused" 320
sed -i 's|"ranging": {"source": "serial", "device": "[^"]*", "protocol": "covor"}|"ranging": {"source": "pipe", "pipe": "'"$out"'/pipe"}|' "$out/pipe.json"
probe 0 "$out/pipe.json"
check "uwb: range pipe $out/pipe: opened; [1-9][0-9]* rows in "
check "uwb:   anchor 7: [1-9][0-9]* ranges, 12.0[0-9]-12.0[0-9] m$"
check "uwb:   rejected: of another agent 1$"
check "uwb:   arrival minus stamp: -*[0-9.]* s mean, -0.0[0-9]* to "
check "uwb:   stamped after they arrived: 1 rows, up to 0.0[1-3][0-9] s: the writer's clock"
kill $writer 2>/dev/null
# Not there: a probe makes nothing.
sed -i 's|/pipe"|/no_pipe"|' "$out/pipe.json"
probe 1 "$out/pipe.json"
check "uwb: range pipe $out/no_pipe: not there: a start makes it"
[ ! -e "$out/no_pipe" ] || { echo "FAIL: the probe made $out/no_pipe"; fails=$((fails + 1)); }

# An agent running on this output directory holds the devices: not read.
mkdir -p "$out/run"
python3 - "$out/run/.covor-agent.lock" <<'PY' & holder=$!
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644)
fcntl.flock(fd, fcntl.LOCK_EX)
os.ftruncate(fd, 0)
os.write(fd, b"%d\n" % os.getpid())
time.sleep(20)
PY
for _ in $(seq 50); do [ -s "$out/run/.covor-agent.lock" ] && break; sleep 0.1; done
probe 1 "$out/good.json"
check "probe: not run: covor-agent pid $holder is reading the devices"
kill $holder 2>/dev/null

echo "$fails failed"
[ "$fails" -eq 0 ]
