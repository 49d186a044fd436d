#!/usr/bin/env bash
# covor-agent's command line (and, at the end, the other tools' numbers):
# every bad argument is refused with exit code 2 and a message that names it;
# --help exits 0.
set -uo pipefail
root="$1"; build="$2"
. "$(dirname "$0")/cli_expect.sh"
cli_test "$build/agent/covor-agent" agent_cli_test
agent="$cli"
echo '{"agent_id": 1, "domain_id": 117, "output_dir": "'"$out"'/run", "scenario": {"gt": "'"$root"'/data/kitti00/00.txt", "agents": 4}}' > "$out/ok.json"
echo '{"agent_id": 1, "domain_id": 117, "fusion": {"solver": {"window": "eight"}},
      "scenario": {"gt": "'"$root"'/data/kitti00/00.txt", "agents": 4}}' > "$out/bad_key.json"
echo '{"agent_id": 1, ' > "$out/truncated.json"
echo '{"agent_id": 1, "domain_id": 117}' > "$out/no_source.json"
expect 0 "usage: covor-agent" --help
expect 0 "covor-agent 0\.[0-9]*\.[0-9]* (Cyclone DDS 0\.10" --version
expect 2 "--config FILE is required"
expect 2 "unknown or incomplete option '--frobnicate'" --frobnicate
expect 2 "unknown or incomplete option '--config'" --config
expect 2 "--rate wants a positive number" --config "$out/ok.json" --rate abc
expect 2 "--rate wants a positive number" --config "$out/ok.json" --rate 0
expect 2 "--rate wants a positive number" --config "$out/ok.json" --rate 2x
expect 2 "--epoch wants a positive number" --config "$out/ok.json" --epoch -1
expect 2 "--probe wants a positive number of seconds up to 600, not '0'" --config "$out/ok.json" --probe 0
expect 2 "--probe wants a positive number of seconds up to 600, not '1000'" --config "$out/ok.json" --probe 1000
expect 0 "probe: no live device configured" --config "$out/ok.json" --probe 0.1
expect 2 "--epoch wants a positive number" --config "$out/ok.json" --epoch nan
expect 2 "config error" --config "$out/missing.json"
expect 2 "config error: $out: a directory, not a config file" --config "$out"
expect 2 "config error: /dev/zero: a device, not a config file" --config /dev/zero
expect 0 "configuration /dev/fd/[0-9]* is valid" --config <(cat "$out/ok.json") --check
# The configuration in effect: the defaults filled in, the options' overrides taken.
expect 0 '"window": 8' --config "$out/ok.json" --print-config
expect 0 '"output_dir": "/elsewhere"' --config "$out/ok.json" --print-config --out /elsewhere
expect 2 "/fusion/solver/window: expected an integer" --config "$out/bad_key.json" --print-config
expect 2 "/fusion/solver/window: expected an integer" --config "$out/bad_key.json"
expect 2 "invalid JSON" --config "$out/truncated.json"
expect 2 "no_source.json:/: exactly one of" --config "$out/no_source.json"
# The rover samples as shipped but for their output directory: /var/lib/covor
# may hold a deployed agent's journal, which --check rightly refuses (exit 2).
for sample in rover rover_vio; do
  sed "s|\"/var/lib/covor\"|\"$out/state_$sample\"|" "$root/config/$sample.json" > "$out/$sample.json"
done
expect 0 "is valid" --config "$out/rover.json" --check
expect 0 "network wlan0 (1 peer)" --config "$out/rover.json" --check
expect 0 "pose output /covor/agent_1/pose on domain 0" --config "$out/rover.json" --check
expect 0 "announced every 5 s to 21 ports of each peer (about 12.1 kbit/s" --config "$out/rover.json" --check
expect 2 "--rate 10: a live camera runs in real time; the rate must be 1" --config "$out/rover.json" --check --rate 10
expect 0 "odometry: ros2 /vio/odometry (nav_msgs/msg/Odometry, domain 0)" --config "$out/rover_vio.json" --check
expect 2 "--rate 10: a live odometry topic runs in real time; the rate must be 1" --config "$out/rover_vio.json" --check --rate 10
expect 0 "swarm: simulated scenario, 4 agents" --config "$out/ok.json" --check
# A private key handed over as a systemd credential (docs/security.md) is there
# only inside the service: --check notes it, a start outside is refused.
f="\"$root/README.md\""
echo '{"agent_id": 1, "domain_id": 117, "output_dir": "'"$out"'/cred", "scenario": {"gt": "'"$root"'/data/kitti00/00.txt", "agents": 4},
      "dds_security": {"identity_ca": '"$f"', "identity_certificate": '"$f"', "permissions_ca": '"$f"', "governance": '"$f"',
                       "permissions": '"$f"', "private_key": "/run/credentials/covor-agent.service/agent.key"}}' > "$out/credential.json"
expect 0 "security: .*credential.json:/dds_security/private_key: /run/credentials/covor-agent.service/agent.key: a systemd credential, there only while covor-agent.service runs" \
  --config "$out/credential.json" --check
expect 2 "credential.json:/dds_security/private_key: /run/credentials/covor-agent.service/agent.key is not there: a systemd credential exists only inside the service that loads it (covor-agent.service" \
  --config "$out/credential.json"
# --check reads the recorded inputs as a start would, and says what they hold;
# a scenario whose files a start cannot split is a configuration error.
expect 0 "scenario: ground truth .*/00.txt: 4541 poses over 454.0 s, split among 4 agents" --config "$out/ok.json" --check
head -n 7 "$root/data/kitti00/00.txt" > "$out/short_gt.txt"
sed "s|$root/data/kitti00/00.txt|$out/short_gt.txt|" "$out/ok.json" > "$out/short_gt.json"
expect 2 "short_gt.json:/scenario/agents: 4 agents need 2 poses each, and .*short_gt.txt has 7" --config "$out/short_gt.json" --check
expect 2 "short_gt.json:/scenario/agents: 4 agents need 2 poses each" --config "$out/short_gt.json"
sed "s|\"agents\": 4|\"agents\": 4, \"vo_trajectory\": \"$out/short_gt.txt\"|" "$out/ok.json" > "$out/short_vo.json"
expect 2 "short_vo.json:/scenario/vo_trajectory: 7 poses, and the ground truth has 4541" --config "$out/short_vo.json" --check
# A video that no back-end opens: the configuration is valid, the start would fail.
echo "not a video" > "$out/clip.avi"
sed 's|"scenario"|"odometry": {"source": "video", "video": "'"$out"'/clip.avi", "calibration": {"fx": 500, "fy": 500, "cx": 320, "cy": 240}}, "scenario"|' "$out/ok.json" > "$out/video.json"
expect 2 "odometry: .*clip.avi: cannot open video (no backend decodes it): a start fails (exit 1)" --config "$out/video.json" --check
expect 2 "--rate wants a positive number" --config "$out/ok.json" --check --rate -3
# The swarm set-up fingerprint that --check prints is what the hellos compare:
# the same for the swarm's other robot and for the defaults written out, another
# for another solver window.
sed 's/"agent_id": 1/"agent_id": 2/; s/192\.168\.50\.12/192.168.50.11/' "$root/config/rover.json" > "$out/rover2.json"
sed 's/"solver": {"window": 8}/"solver": {}/' "$root/config/rover.json" > "$out/rover_defaults.json"
sed 's/"solver": {"window": 8}/"solver": {"window": 9}/' "$root/config/rover.json" > "$out/rover_wide.json"
fp() { "$agent" --config "$1" --check | sed -n 's/^swarm set-up fingerprint \([0-9a-f]\{16\}\) .*/\1/p'; }
fp1=$(fp "$root/config/rover.json"); fp2=$(fp "$out/rover2.json")
fpd=$(fp "$out/rover_defaults.json"); fpw=$(fp "$out/rover_wide.json")
if [ -n "$fp1" ] && [ "$fp1" = "$fp2" ] && [ "$fp1" = "$fpd" ] && [ -n "$fpw" ] && [ "$fpw" != "$fp1" ]; then
  echo "PASS: swarm set-up fingerprints: robots 1 and 2 $fp1, the defaults written out $fpd, another window $fpw"
else
  echo "FAIL: swarm set-up fingerprints: robot 1 '$fp1', robot 2 '$fp2', defaults '$fpd', another window '$fpw'"
  fails=$((fails + 1))
fi
expect 0 "swarm set-up fingerprint [0-9a-f]\{16\} (agents [0-9a-f]\{16\} from the scenario" --config "$out/ok.json" --check
[ ! -e "$out/run" ] || { echo "FAIL: a refused command line started the agent"; fails=$((fails + 1)); }
# An output directory that cannot take files for good is a set-up error (exit
# 2); a full disk is not (tests/full_disk_test.sh).
touch "$out/in_the_way"
expect 2 "/output_dir (or --out): cannot create $out/in_the_way/run" --config "$out/ok.json" --out "$out/in_the_way/run"
expect 2 "/output_dir (or --out): cannot create /sys/covor-test: Operation not permitted" --config "$out/ok.json" --out /sys/covor-test
# A second agent on an output directory in use is refused (exit 1: it may
# start once the first has ended), naming the first; the first runs on.
echo '{"agent_id": 1, "domain_id": 117, "output_dir": "'"$out"'/busy", "rate": 1,
      "scenario": {"gt": "'"$root"'/data/kitti00/00.txt", "agents": 4}}' > "$out/busy.json"
"$agent" --config "$out/busy.json" > "$out/busy.log" 2>&1 & busy=$!
for _ in $(seq 100); do grep -q "running on DDS domain" "$out/busy.log" && break; sleep 0.1; done
expect 1 "busy/.covor-agent.lock is held by another covor-agent (pid $busy)" --config "$out/busy.json"
expect 0 "outputs: $out/busy is in use by covor-agent pid $busy" --config "$out/busy.json" --check
# A simulated scenario's fingerprint, that --check prints, is the one the agent runs with.
fpc=$(fp "$out/busy.json")
fpr=$(sed -n 's/.*swarm set-up fingerprint \([0-9a-f]\{16\}\):.*/\1/p' "$out/busy.log" | head -n1)
if [ -n "$fpc" ] && [ "$fpc" = "$fpr" ]; then
  echo "PASS: a scenario's swarm set-up fingerprint: --check $fpc, the running agent $fpr"
else
  echo "FAIL: a scenario's swarm set-up fingerprint: --check '$fpc', the running agent '$fpr'"
  fails=$((fails + 1))
fi
kill -0 "$busy" 2>/dev/null || { echo "FAIL: the first agent did not run on"; fails=$((fails + 1)); }
kill -TERM "$busy"; wait "$busy" || { echo "FAIL: the first agent's exit"; fails=$((fails + 1)); }
# A journal that is refused stays refused: exit 2, as for a configuration
# error (the unit does not restart it), with the reason and the remedy.
mkdir -p "$out/refused"
echo '{"agent_id": 2, "domain_id": 117, "output_dir": "'"$out"'/refused", "linger_s": 0,
      "scenario": {"gt": "'"$root"'/data/kitti00/00.txt", "agents": 4}}' > "$out/agent2.json"
printf 'not a journal at all, but long enough to hold a header' > "$out/refused/journal.covor"
expect 2 "not a CoVOR journal.*move it away" --config "$out/agent2.json"
rm "$out/refused/journal.covor"; mkdir "$out/refused/journal.covor"
expect 2 "not a regular file" --config "$out/agent2.json"
rmdir "$out/refused/journal.covor"
sed 's/"agent_id": 2/"agent_id": 1/' "$out/agent2.json" > "$out/agent1.json"
timeout 60 "$agent" --config "$out/agent1.json" --rate 1000 > /dev/null 2>&1 || true  # agent 1's journal
expect 2 "belongs to agent 1; move it away" --config "$out/agent2.json"
# With unicast discovery every DDS program on the host with the configuration
# holds a participant index (DDS domain 194): three ddsperf hold 0-2, and an
# agent allowed 0-2 says that they are taken and what to do (exit 1: systemd
# tries again).
echo '<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>2</MaxAutoParticipantIndex></Discovery></Domain></CycloneDDS>' > "$out/three.xml"
echo '{"agent_id": 1, "domain_id": 194, "output_dir": "'"$out"'/index", "dds_network": {"interface": "lo",
      "peers": ["127.0.0.1"], "max_participants": 2}, "scenario": {"gt": "'"$root"'/data/kitti00/00.txt", "agents": 4}}' > "$out/index.json"
holders=()
for _ in 1 2 3; do
  CYCLONEDDS_URI="file://$out/three.xml" timeout 60 ddsperf -D 50 -i 194 sub > /dev/null 2>&1 & holders+=($!)
done
sleep 1.5
expect 1 "participant indices 0-2 are all taken on this host, raise dds_network.max_participants" --config "$out/index.json"
# The same for the pose output, which joins another domain with the same
# configuration: the swarm on domain 195 is free, the pose output's 194 is not.
sed 's/"domain_id": 194,/"domain_id": 195, "pose_output": {"domain_id": 194},/' "$out/index.json" > "$out/index_pose.json"
expect 1 "indices 0-2 are all taken on this host, raise dds_network.max_participants on every robot, or stop another DDS program on domain 194" --config "$out/index_pose.json"
# And for the odometry topic's participant and the transforms', each on a domain of its own.
sed 's|"domain_id": 194,|"domain_id": 195, "odometry": {"source": "ros2", "ros2": {"topic": "/vio/odometry", "domain_id": 194}},|; s|/index"|/index_odom"|' "$out/index.json" > "$out/index_odom.json"
expect 1 "indices 0-2 are all taken on this host, raise dds_network.max_participants on every robot, or stop another DDS program on domain 194" --config "$out/index_odom.json"
sed 's|"domain_id": 194,|"domain_id": 195, "odometry": {"source": "ros2", "ros2": {"topic": "/vio/odometry", "domain_id": 199}}, "tf_output": {"domain_id": 194},|; s|/index"|/index_tf"|; s|"agents": 4|"agents": 4, "monocular": false|' "$out/index.json" > "$out/index_tf.json"
expect 1 "indices 0-2 are all taken on this host, raise dds_network.max_participants on every robot, or stop another DDS program on domain 194" --config "$out/index_tf.json"
kill "${holders[@]}" 2> /dev/null; wait "${holders[@]}" 2> /dev/null
# Cyclone's own reading of a configuration (DDS domain 204, no participant):
# --check opens and deletes the domain and says what Cyclone made of it; a
# start with a configuration Cyclone refuses exits 2, so that systemd does not
# restart it for ever. A file of the list that is not there, or one written
# for another domain (which Cyclone would ignore without a word), is a
# configuration error.
expect 0 "dds: the swarm's domain 117 (the loopback default): Cyclone opens it on this host" --config "$out/ok.json" --check
echo '<CycloneDDS><Domain id="any"><General><AllowMulticast>flase</AllowMulticast></General></Domain></CycloneDDS>' > "$out/flase.xml"
echo '<CycloneDDS><Domain id="7"><General><AllowMulticast>false</AllowMulticast></General></Domain></CycloneDDS>' > "$out/seven.xml"
cyclone_json() {
  echo '{"agent_id": 1, "domain_id": 204, "output_dir": "'"$out"'/cyclone", "dds_config": "'"$1"'",
        "scenario": {"gt": "'"$root"'/data/kitti00/00.txt", "agents": 4}}' > "$out/cyclone.json"
}
cyclone_json "file://$out/flase.xml"
expect 2 "dds: the swarm's domain 204 (/dds_config): Cyclone refuses the configuration: config: //CycloneDDS/Domain/General/AllowMulticast/#text: 'flase' in 'flase' undefined .*: every start fails (exit 2)" --config "$out/cyclone.json" --check
expect 2 "Cyclone refuses the DDS configuration (see above); every start would fail" --config "$out/cyclone.json"
cyclone_json "<CycloneDDS/>,file://$out/none.xml"
expect 2 "cyclone.json:/dds_config: file not found: $out/none.xml" --config "$out/cyclone.json" --check
# Tracing makes Cyclone write its OutputFile when the domain opens: one that
# cannot be written fails every start; --check judges it without opening it.
echo '<CycloneDDS><Domain id="any"><Tracing><Verbosity>fine</Verbosity><OutputFile>'"$out"'/none/trace.log</OutputFile></Tracing></Domain></CycloneDDS>' > "$out/trace.xml"
cyclone_json "file://$out/trace.xml"
expect 2 "Cyclone refuses the configuration: $out/none/trace.log: cannot open for writing: every start fails (exit 2)" --config "$out/cyclone.json" --check
expect 2 "none/trace.log: cannot open for writing" --config "$out/cyclone.json"
cyclone_json "$out/seven.xml"
expect 2 "cyclone.json:/dds_config: its <Domain> elements are for domain 7, none for domain 204 (the swarm's): Cyclone would ignore them" --config "$out/cyclone.json" --check
# --check says what a start would meet on the disk, and changes nothing.
expect 2 "belongs to agent 1: a start is refused (exit 2)" --config "$out/agent2.json" --check
expect 0 "measurements of the mission of epoch .*; a start continues it" --config "$out/agent1.json" --check
expect 0 "the epoch given is another: a start sets it aside" --config "$out/agent1.json" --check --epoch 1000
expect 0 "journal .*/fresh/journal.covor: none yet; a start begins a new one" --config "$out/agent1.json" --check --out "$out/fresh"
# Three missions with journal/keep_missions 1, the second's epoch older than
# the first's (a rover whose clock was wrong): the journal set aside last is
# the one kept, whatever its epoch.
sed 's|"linger_s": 0,|"linger_s": 0, "journal": {"keep_missions": 1},|; s|/refused"|/missions"|' "$out/agent1.json" > "$out/missions.json"
for e in 1000 500 2000; do
  timeout 60 "$agent" --config "$out/missions.json" --rate 1000 --epoch $e > "$out/missions_$e.log" 2>&1 || true
done
if [ "$(cd "$out/missions" && ls journal.covor.epoch-* 2>/dev/null)" = "journal.covor.epoch-500.000" ] &&
   grep -q "journal: removed .*/missions/journal.covor.epoch-1000.000, the journal of the mission of epoch 1000.000 (journal/keep_missions 1)" "$out/missions_2000.log"; then
  echo "PASS: keep_missions 1: the mission before the last (epoch 500) kept, the one of epoch 1000 removed"
else
  echo "FAIL: keep_missions 1: $(ls "$out/missions")"; cat "$out/missions_2000.log"; fails=$((fails + 1))
fi
# A journal that cannot be removed (immutable: not even root may) is a warning,
# and the mission goes on.
if chattr +i "$out/missions/journal.covor.epoch-500.000" 2>/dev/null; then
  code=0
  timeout 60 "$agent" --config "$out/missions.json" --rate 1000 --epoch 3000 > "$out/missions_3000.log" 2>&1 || code=$?
  chattr -i "$out/missions/journal.covor.epoch-500.000"
  if [ "$code" = 0 ] &&
     grep -q "journal: cannot remove .*/missions/journal.covor.epoch-500.000, the journal of the mission of epoch 500.000 (journal/keep_missions 1): Operation not permitted; it stays" "$out/missions_3000.log" &&
     [ "$(cd "$out/missions" && ls journal.covor.epoch-* | tr '\n' ' ')" = "journal.covor.epoch-2000.000 journal.covor.epoch-500.000 " ] &&
     grep -q '"final": true' "$out/missions/status.json"; then
    echo "PASS: keep_missions 1: a journal that cannot be removed is a warning, it stays, and the mission runs to its end"
  else
    echo "FAIL: an immutable journal set aside (exit $code): $(ls "$out/missions")"; cat "$out/missions_3000.log"; fails=$((fails + 1))
  fi
else
  echo "SKIP: chattr +i is not possible here (not root, or the file system has no immutable flag)"
fi
[ ! -e "$out/fresh" ] || { echo "FAIL: --check created the output directory"; fails=$((fails + 1)); }
expect 2 "outputs: $out/in_the_way is not a directory: a start fails (exit 2)" --config "$out/ok.json" --check --out "$out/in_the_way/run"
# The other tools' numbers: refused with exit 2 and the option named (they
# threw std::invalid_argument and aborted).
cli="$build/agent/covor-swarm-report"
expect 2 "covor-swarm-report: --agents: expected a whole number in \[1, 64\], got 'x'" --agents x
expect 2 "covor-swarm-report: --seed: expected a whole number in \[0, 1e+15\], got '-1'" --seed -1
expect 2 "covor-swarm-report: --duration: expected a number in \[0, 1e+09\], got 'nan'" --duration nan
expect 2 "covor-swarm-report: --out needs a value" --out
cli="$build/agent/covor-lias-fuse"
expect 2 "covor-lias-fuse: --rate: expected a rate in \[0.01, 1000\] Hz, got 'x'" --rate x
expect 2 "covor-lias-fuse: --seed: expected a whole number in \[0, 1e15\], got '1.5'" --seed 1.5
expect 2 "covor-lias-fuse: --run needs a value" --run
cli="$root/scripts/swarm-sim"
export COVOR_BUILD_DIR="$build"
expect 2 "swarm-sim: --agents wants a whole number in 1..64, not 'x'" --agents x --out "$out/sim"
expect 2 "swarm-sim: --rate wants a number in \[0.001, 10000\], not '0'" --rate 0 --out "$out/sim"
expect 2 "swarm-sim: --domain wants a whole number in 0..232, not '999'" --domain 999 --out "$out/sim"
expect 2 "swarm-sim: --kill-restart wants AGENT:SECONDS with AGENT in 1..4, not '9:5'" --kill-restart 9:5 --out "$out/sim"
[ ! -e "$out/sim" ] || { echo "FAIL: a refused swarm-sim wrote $out/sim"; fails=$((fails + 1)); }
cli="$build/vo/covor-vo"
expect 2 "covor-vo: --fx: expected a number in \[0.001, 1e+06\], got 'abc'" --fx abc --out "$out/vo.tum"
expect 2 "covor-vo: --max-frames: expected a whole number in \[1, 1e+09\], got '2.5'" --max-frames 2.5 --out "$out/vo.tum"
expect 1 "covor-vo: --size: expected WxH of whole numbers up to 8192" --video /nope.avi --fx 100 --fy 100 --size 99999999999x5 --out "$out/vo.tum"
[ "$fails" -eq 0 ] || exit 1
