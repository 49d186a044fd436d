#!/usr/bin/env bash
# The odometry input tells where a VO runs on each DDS that ROS 2 runs on, not
# Cyclone DDS alone (docs/external_odometry.md, "Several robots on one
# domain"). Only Cyclone DDS is installed here, so tests/foreign_dds_publisher.py
# speaks RTPS as a Fast DDS or RTI Connext participant would: its vendor id,
# the discovery properties that name its host, a nav_msgs/msg/Odometry writer,
# 60 poses. `covor-agent --probe` reads the topic (DDS domain 190, loopback)
# and must name each publisher's host and DDS, and take or reject its poses by
# publisher_host ("this"). Two more publishers look as another DDS's ROS 2
# writer can: one with XTypes type ids of its own (Fast DDS 3 derives other ids
# for ROS 2's types than Cyclone's idlc), whose poses must be taken, and one
# that writes XCDR2, which DDS must refuse and the probe and the daemon must say
# why (docs/external_odometry.md, "DDS interoperability"). The last two write
# payloads that cannot be deserialized, which the daemon must count: on the
# odometry topic, and on the swarm's keyframe topic (as a peer of the open
# swarm, reliable and transient-local), where they must leave the graph as it
# was.
set -euo pipefail
root="$1"; build="$2"
out="$build/foreign_dds_test"; rm -rf "$out"; mkdir -p "$out"
domain=190
echo "DDS domain $domain"
cat > "$out/agent.json" <<JSON
{"agent_id": 1, "domain_id": $domain, "output_dir": "$out/agent", "dds_participants": 50,
 "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "monocular": true}],
           "anchors": [{"id": 7, "p_G": [0, 0, 50]}]},
 "odometry": {"source": "ros2", "ros2": {"topic": "/vio/odometry", "keyframes": {"min_distance": 0.5}}},
 "ranging": {"source": "none"}}
JSON
this_host=$(cat /proc/sys/kernel/hostname)
machine_id=$(head -c 32 /etc/machine-id 2>/dev/null || true)
fails=0
# name, vendor, what the probe must say of the publisher, taken (1) or rejected (0), properties...
run() {
  local name="$1" vendor="$2" says="$3" taken="$4"; shift 4
  local props=()
  for p in "$@"; do
    case "$p" in --*) props+=("$p") ;; *) props+=(--property "$p") ;; esac  # a publisher option, or a property
  done
  "$build/agent/covor-agent" --config "$out/agent.json" --probe 8 > "$out/probe_$name.txt" 2>&1 &
  local probe=$!
  /usr/bin/python3 "$root/tests/foreign_dds_publisher.py" --domain $domain --topic rt/vio/odometry \
    --vendor "$vendor" --count 60 --rate 20 --wait 2.5 "${props[@]}" > "$out/publish_$name.txt" 2>&1 || true
  wait $probe || true
  local line
  line=$(grep -F "poses from $says" "$out/probe_$name.txt" || true)
  if [ -z "$line" ]; then
    echo "FAIL $name: the probe does not say 'poses from $says'"; sed 's/^/  /' "$out/probe_$name.txt"
    fails=$((fails + 1)); return
  fi
  local n; n=$(echo "$line" | awk '{print $2}')
  if [ "$taken" = 1 ] && echo "$line" | grep -q ': rejected'; then
    echo "FAIL $name: rejected: $line"; fails=$((fails + 1)); return
  fi
  if [ "$taken" = 0 ] && ! echo "$line" | grep -q ': rejected, publisher_host is'; then
    echo "FAIL $name: taken: $line"; fails=$((fails + 1)); return
  fi
  if [ "$n" -lt 30 ]; then
    echo "FAIL $name: only $n of 60 poses arrived: $line"; fails=$((fails + 1)); return
  fi
  # What the keyframing stage took: all of them, or none.
  local took; took=$(sed -n 's/^odometry: *\([0-9]*\) poses taken.*/\1/p' "$out/probe_$name.txt")
  if { [ "$taken" = 1 ] && [ "${took:-0}" -ne "$n" ]; } || { [ "$taken" = 0 ] && [ "${took:-0}" -ne 0 ]; }; then
    echo "FAIL $name: ${took:-no} poses taken of $n: $line"; fails=$((fails + 1)); return
  fi
  echo "PASS $name: $(echo "$line" | sed 's/^odometry: *//'); $took taken"
}
run fastdds2_other_host fastdds "host 'covor-robot3' (pid 4242; Fast DDS): rejected" 0 \
  fastdds.physical_data.host=covor-robot3:0 fastdds.physical_data.process=4242 fastdds.physical_data.user=ros
run fastdds2_this_host fastdds "host '$this_host' (pid 4243; Fast DDS)" 1 \
  "fastdds.physical_data.host=$this_host:0" fastdds.physical_data.process=4243
run connext_other_host connext "host 'covor-robot4' (pid 77, orb_node; RTI Connext): rejected" 0 \
  dds.sys_info.hostname=covor-robot4 dds.sys_info.process_id=77 dds.sys_info.executable_filepath=/opt/vo/bin/orb_node
run connext_this_host connext "host '${this_host^^}' (pid 78, orb_node; RTI Connext)" 1 \
  "dds.sys_info.hostname=${this_host^^}" dds.sys_info.process_id=78 dds.sys_info.executable_filepath=/opt/vo/bin/orb_node
if [ ${#machine_id} -eq 32 ]; then
  run fastdds3_this_machine fastdds "machine id $machine_id (pid 79; Fast DDS)" 1 \
    "fastdds.physical_data.host=$machine_id" fastdds.physical_data.process=79
  run fastdds3_other_machine fastdds "machine id 0123456789abcdef0123456789abcdef (pid 80; Fast DDS): rejected" 0 \
    fastdds.physical_data.host=0123456789abcdef0123456789abcdef fastdds.physical_data.process=80
else
  echo "(no /etc/machine-id here: the Fast DDS 3 runs are left out)"
fi
run silent other "a publisher that does not say where it runs" 1
run fastdds3_type_information fastdds "host '$this_host' (pid 81; Fast DDS)" 1 --type-information \
  "fastdds.physical_data.host=$this_host:0" fastdds.physical_data.process=81

# XCDR2: refused by DDS, and said so by the probe, the daemon's log and its status.json.
refused="DDS refused a publisher of this type on the topic for its data representation: it writes XCDR2"
"$build/agent/covor-agent" --config "$out/agent.json" --probe 6 > "$out/probe_xcdr2.txt" 2>&1 &
probe=$!
/usr/bin/python3 "$root/tests/foreign_dds_publisher.py" --domain $domain --topic rt/vio/odometry --vendor fastdds \
  --count 40 --rate 20 --wait 2.5 --data-representation xcdr2 > "$out/publish_xcdr2.txt" 2>&1 || true
wait $probe || true
if grep -qF "$refused" "$out/probe_xcdr2.txt" && grep -q "^odometry: .*no publisher matched" "$out/probe_xcdr2.txt"; then
  echo "PASS xcdr2 (probe): $(grep -o 'no publisher matched.*representation' "$out/probe_xcdr2.txt")"
else
  echo "FAIL xcdr2 (probe): it does not say '$refused'"; sed 's/^/  /' "$out/probe_xcdr2.txt"; fails=$((fails + 1))
fi
# daemon_with NAME PUBLISHER-OPTIONS...: the daemon, on a fresh output
# directory, while the publisher sends 40 samples; stopped once it has written
# its status (every output_period_s, 2 s). Its log: $out/daemon_NAME.txt.
daemon_with() {
  local name="$1"; shift
  rm -rf "$out/agent"
  "$build/agent/covor-agent" --config "$out/agent.json" > "$out/daemon_$name.txt" 2>&1 &
  local daemon=$!
  /usr/bin/python3 "$root/tests/foreign_dds_publisher.py" --domain $domain --vendor fastdds \
    --count 40 --rate 20 --wait 2.5 "$@" > /dev/null 2>&1 || true
  sleep 2.5
  kill -TERM $daemon; wait $daemon || true
}
daemon_with xcdr2 --topic rt/vio/odometry --data-representation xcdr2
verdict=$(/usr/bin/python3 - "$out/agent/status.json" <<'PY'
import json, sys
o = json.load(open(sys.argv[1]))["odometry"]
ok = o["refused_publishers"] >= 1 and o["publishers"] == 0 and o["poses"] == 0
print(("ok" if ok else "bad") + f" refused_publishers {o['refused_publishers']}, publishers {o['publishers']}, poses {o['poses']}")
PY
)
if grep -q "odometry: DDS refused a publisher of nav_msgs/msg/Odometry .* for its data representation" \
     "$out/daemon_xcdr2.txt" && [ "${verdict%% *}" = ok ]; then
  echo "PASS xcdr2 (daemon): logged; status.json ${verdict#ok }"
else
  echo "FAIL xcdr2 (daemon): $verdict"; sed 's/^/  /' "$out/daemon_xcdr2.txt"; fails=$((fails + 1))
fi
# Payloads that cannot be deserialized: Cyclone drops each and logs it; the
# daemon counts them by topic in status.json (dds_undeserialized).
daemon_with malformed --topic rt/vio/odometry --malformed
verdict=$(/usr/bin/python3 - "$out/agent/status.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
n = j["dds_undeserialized"].get("rt/vio/odometry", 0)
ok = n >= 30 and j["odometry"]["poses"] == 0
print(("ok" if ok else "bad") + f" dds_undeserialized rt/vio/odometry {n} of 40 sent, poses {j['odometry']['poses']}")
PY
)
if [ "${verdict%% *}" = ok ] && [ "$(grep -c 'deserialization rt/vio/odometry' "$out/daemon_malformed.txt")" -le 3 ]; then
  echo "PASS malformed (daemon): status.json ${verdict#ok }; logged once, with a count of the rest"
else
  echo "FAIL malformed (daemon): $verdict"; sed 's/^/  /' "$out/daemon_malformed.txt"; fails=$((fails + 1))
fi
# The same on a swarm topic: keyframes of agent 9 that end after their keys.
daemon_with malformed_swarm --topic covor_keyframes --type-name covor::msg::KeyframeMsg --keyed --reliable \
  --transient-local --by-source-timestamp --malformed
verdict=$(/usr/bin/python3 - "$out/agent/status.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
n = j["dds_undeserialized"].get("covor_keyframes", 0)
c = j["counters"]
ok = n >= 30 and c["keyframes"] == 0 and not c["rejected"] and j["malformed_messages"] == 0 \
    and j["foreign_id_samples"] == 0
print(("ok" if ok else "bad") + f" dds_undeserialized covor_keyframes {n} of 40 sent; graph keyframes "
      f"{c['keyframes']}, rejected {c['rejected']}, malformed_messages {j['malformed_messages']}")
PY
)
if [ "${verdict%% *}" = ok ] && [ "$(grep -c 'deserialization covor_keyframes' "$out/daemon_malformed_swarm.txt")" -le 3 ]; then
  echo "PASS malformed swarm keyframes (daemon): status.json ${verdict#ok }"
else
  echo "FAIL malformed swarm keyframes (daemon): $verdict"; sed 's/^/  /' "$out/daemon_malformed_swarm.txt"
  fails=$((fails + 1))
fi
[ "$fails" -eq 0 ] || { echo "$fails failed"; exit 1; }
echo "all passed"
