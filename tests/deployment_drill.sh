#!/usr/bin/env bash
# Runs inside a booted Debian container (scripts/check-deployment): drives the
# installed covor-agent.service under the container's systemd, with a second
# agent run by hand, and checks what a rover relies on. Prints PASS/FAIL lines;
# exits 1 if anything failed.
set -uo pipefail
domain="${1:-178}"
fail=0
check() {  # check CONDITION-EXIT-CODE "what"
  if [ "$1" -eq 0 ]; then echo "PASS $2"; else echo "FAIL $2"; fail=1; fi
}
prop() { systemctl show -p "$1" --value covor-agent; }
share=/usr/local/share/covor
etc=/usr/local/etc/covor
state=/var/lib/covor

await_end() {  # waits (up to 120 s) for the unit to leave the active state
  for _ in $(seq 1 120); do
    case "$(prop ActiveState)" in inactive|failed) return;; esac
    sleep 1
  done
}
difference() {  # DIR DIR: largest coordinate difference of agents 1 and 2's trajectories [m]
  /usr/bin/python3 - "$1" "$2" <<'PY'
import sys
def load(p):
    return {l.split()[0]: [float(x) for x in l.split()[1:4]] for l in open(p) if l.strip() and not l.startswith("#")}
worst = 0.0
for j in (1, 2):
    a, b = (load("%s/agent_%d.tum" % (d, j)) for d in sys.argv[1:3])
    if set(a) != set(b):
        worst = float("inf")  # not the same keyframes
        continue
    worst = max(worst, max(abs(x - y) for k in a for x, y in zip(a[k], b[k])))
print("%.6f" % worst)
PY
}
# failed_start SECONDS: starts the unit (a start expected to fail: no
# message), waits, and keeps in $unit_log what the unit logged meanwhile.
failed_start() {
  local since
  since=$(date '+%Y-%m-%d %H:%M:%S')
  systemctl start covor-agent 2> /dev/null
  sleep "$1"
  unit_log=$(journalctl -u covor-agent --since "$since" --no-pager)
}
status() { /usr/bin/python3 -c "import json; s = json.load(open('$1/status.json')); print($2)"; }  # DIR EXPR(s)
below() { /usr/bin/python3 -c "import sys; sys.exit(0 if float('$1') <= float('$2') else 1)"; }   # X LIMIT

mkcfg() {  # agent-id output-dir epoch [rate]
  cat <<J
{"agent_id": $1, "domain_id": $domain, "output_dir": "$2", "rate": ${4:-10}, "epoch_unix": $3,
 "scenario": {"gt": "$share/kitti00/00.txt", "times": "$share/kitti00/times.txt",
              "agents": 2, "seed": 1, "uwb_rate_hz": 1},
 "odometry": {"source": "simulated"}, "ranging": {"source": "simulated"}}
J
}

# 1. A mission of two agents: agent 1 is the unit, agent 2 a process by hand.
epoch=$(( $(date +%s) + 6 ))
cp "$etc/agent.json" /root/agent.json.sample
mkcfg 1 "$state" "$epoch" > "$etc/agent.json"
mkdir -p /root/a2
mkcfg 2 /root/a2 "$epoch" > /root/agent2.json
systemctl daemon-reload
systemctl reset-failed covor-agent 2>/dev/null
systemctl start covor-agent
check $? "systemctl start returns once the agent signalled READY (Type=$(prop Type))"
user=$(prop User)
[ "$(prop ActiveState)" = active ] && [ -n "$user" ] && [ "$user" != root ]
check $? "the unit runs under its dynamic user ($user)"
covor-agent --config /root/agent2.json > /root/a2.log 2>&1 &
a2=$!
sleep 12
status=$(prop StatusText)
[ -n "$status" ] && [ "$status" != starting ]
check $? "the agent reports its state to systemd (STATUS=$status)"
# One agent per state directory: a second one by hand is refused, naming the
# unit's pid, and covor-agent --check says who holds it.
pid=$(prop MainPID)
second=$(covor-agent --config "$etc/agent.json" 2>&1); rc=$?
[ "$rc" -eq 1 ] && grep -q "held by another covor-agent (pid $pid)" <<< "$second"
check $? "a second agent on the unit's directory is refused (exit $rc), naming the unit's pid $pid"
preview=$(covor-agent --config "$etc/agent.json" --check 2>&1)
grep -q "in use by covor-agent pid $pid" <<< "$preview"
check $? "covor-agent --check says so: $(grep 'in use by' <<< "$preview")"
grep -q "^service: covor-agent.service reaches every file this configuration names" <<< "$preview"
check $? "covor-agent --check on the unit's configuration finds every file in the sandbox's reach"

# 2. A crash: kill -9. systemd restarts it, and it starts from its journal.
pid=$(prop MainPID)
kill -9 "$pid"
sleep 5
[ "$(prop ActiveState)" = active ] && [ "$(prop MainPID)" != "$pid" ]
check $? "after kill -9 of $pid systemd restarted it (now $(prop MainPID), restarts $(prop NRestarts))"
wait "$a2"
check $? "agent 2 (by hand) finished"
await_end
[ "$(prop ActiveState)" = inactive ] && [ "$(prop Result)" = success ]
check $? "the unit ended with the mission: $(prop ActiveState), result $(prop Result), exit $(prop ExecMainStatus)"
restored=$(status "$state" "s['journal']['restored']")
[ "$restored" -gt 100 ]
check $? "the restarted agent restored $restored measurements from its journal"

# 3. Both replicas end at the same estimate (to the files' last digit), the offline
#    replay's (to the wire's float quantisation).
covor-replay --agents 2 --out /root/replay2 --no-plot --quiet > /dev/null 2>&1
rep=$(difference "$state" /root/a2)
off=$(difference "$state" /root/replay2/vo_inter_anchor)
below "$rep" 0
check $? "the unit's replica and agent 2's agree (largest difference $rep m)"
below "$off" 0.001
check $? "and match the offline replay (largest difference $off m)"
conflict="s['counters']['rejected'].get('conflicts with an earlier measurement of the same key', 0)"
conflicts=$(( $(status "$state" "$conflict") + $(status /root/a2 "$conflict") ))
[ "$conflicts" = 0 ]
check $? "no measurement the restarted agent sent again conflicted ($conflicts conflicts)"

# 3b. A hung fusion thread: held with ptrace (the other threads run on), the
#     agent stops feeding the watchdog, systemd kills it (WatchdogSec=10) and
#     restarts it from its journal, and the mission still ends in agreement.
epoch=$(( $(date +%s) + 4 ))
rm -rf /root/a2w; mkdir -p /root/a2w
mkcfg 1 "$state" "$epoch" 5 > "$etc/agent.json"
mkcfg 2 /root/a2w "$epoch" 5 > /root/agent2w.json
systemctl start covor-agent
covor-agent --config /root/agent2w.json > /root/a2w.log 2>&1 &
a2=$!
sleep 8
pid=$(prop MainPID)
since=$(date '+%Y-%m-%d %H:%M:%S')
/usr/bin/python3 - "$pid" <<'PY' &
import ctypes, os, sys, time
pid = sys.argv[1]
libc = ctypes.CDLL(None, use_errno=True)
libc.ptrace.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
tid = next(int(t) for t in os.listdir("/proc/%s/task" % pid)
           if open("/proc/%s/task/%s/comm" % (pid, t)).read().strip() == "a1-fusion")
libc.ptrace(0x4206, tid, None, None)  # PTRACE_SEIZE
libc.ptrace(0x4207, tid, None, None)  # PTRACE_INTERRUPT: the fusion thread stops
time.sleep(25)                        # systemd kills the process long before
libc.ptrace(17, tid, None, None)      # PTRACE_DETACH (gone by then)
PY
holder=$!
for _ in $(seq 1 30); do [ "$(prop MainPID)" != "$pid" ] && [ "$(prop MainPID)" != 0 ] && break; sleep 1; done
wd=$(journalctl -u covor-agent --since "$since" --no-pager | grep -c "Watchdog timeout")
[ "$wd" -ge 1 ]
check $? "a fusion thread held for good: systemd's watchdog killed $pid and restarted it (now $(prop MainPID))"
kill "$holder" 2>/dev/null; wait "$holder" 2>/dev/null
wait "$a2"
await_end
[ "$(prop Result)" = success ]
check $? "after the watchdog restart the mission ended (result $(prop Result))"
rep=$(difference "$state" /root/a2w)
restored=$(status "$state" "s['journal']['restored']")
below "$rep" 0 && [ "$restored" -gt 50 ]
check $? "it restored $restored measurements, and the replicas agree (largest difference $rep m)"

# 4. systemctl stop in mid-mission: SIGTERM, outputs flushed, exit 0, well
#    within TimeoutStopSec.
epoch=$(( $(date +%s) + 3 ))
mkcfg 1 "$state" "$epoch" > "$etc/agent.json"
systemctl start covor-agent
sleep 10
t0=$(date +%s%N)
systemctl stop covor-agent
ms=$(( ($(date +%s%N) - t0) / 1000000 ))
[ "$(prop Result)" = success ] && [ "$(prop ExecMainStatus)" = 0 ] && [ "$ms" -lt 20000 ]
check $? "systemctl stop took $ms ms, exit $(prop ExecMainStatus)"
ls "$state"/journal.covor.epoch-* > /dev/null 2>&1
check $? "the new epoch set the previous mission's journal aside"

# 5. A configuration error: exit code 2, and no restart.
echo '{"agent_id": 1, "rate": -3}' > "$etc/agent.json"
systemctl start covor-agent 2> /dev/null
sleep 5
[ "$(prop ActiveState)" = failed ] && [ "$(prop ExecMainStatus)" = 2 ] && [ "$(prop NRestarts)" = 0 ]
check $? "a bad configuration fails the unit with exit code 2 and no restart ($(prop ActiveState), restarts $(prop NRestarts))"
why=$(journalctl -u covor-agent --no-pager | grep -o 'config error.*' | tail -1)
[ -n "$why" ]
check $? "the journal says why: $why"

systemctl reset-failed covor-agent

# 6. A secure swarm (docs/security.md): the key stays root's, mode 600, and
#    reaches the dynamic user only as a systemd credential (LoadCredential).
certs=$etc/certs
rm -rf "$certs" /root/a2s
/work/covor/scripts/swarm-certs "$certs" 1 2 > /dev/null 2>&1
check $? "scripts/swarm-certs wrote the swarm's credentials"
chmod 644 "$certs"/*.pem "$certs"/*.p7s
[ "$(stat -c %a "$certs/agent_1.key")" = 600 ] && [ "$(stat -c %U "$certs/agent_1.key")" = root ]
check $? "agent 1's key is root's, mode $(stat -c %a "$certs/agent_1.key")"
security() {  # id key-path
  printf '"dds_security": {"identity_ca": "%s/ca.pem", "identity_certificate": "%s/agent_%s.pem",
   "private_key": "%s", "permissions_ca": "%s/ca.pem", "governance": "%s/governance.p7s",
   "permissions": "%s/permissions_%s.p7s", "crl": "%s/crl.pem"},' \
    "$certs" "$certs" "$1" "$2" "$certs" "$certs" "$certs" "$1" "$certs"
}
epoch=$(( $(date +%s) + 6 ))
mkdir -p /root/a2s
mkcfg 1 "$state" "$epoch" | sed "1a $(security 1 /run/credentials/covor-agent.service/agent.key | tr '\n' ' ')" > "$etc/agent.json"
mkcfg 2 /root/a2s "$epoch" | sed "1a $(security 2 "$certs/agent_2.key" | tr '\n' ' ')" > /root/agent2s.json
# The unit as shipped hands over no key: --check says a start of it is refused.
covor-agent --config "$etc/agent.json" --check > /root/check_nocred.txt 2>&1
rc=$?
[ $rc = 2 ] && grep -q "^service: covor-agent.service credential [^ ]*:/dds_security/private_key /run/credentials/covor-agent.service/agent.key: covor-agent.service hands over no credential agent.key" /root/check_nocred.txt
check $? "--check says the unit hands over no key yet (exit $rc)"
mkdir -p /run/systemd/system/covor-agent.service.d
printf '[Service]\nLoadCredential=agent.key:%s/agent_1.key\n' "$certs" > /run/systemd/system/covor-agent.service.d/key.conf
systemctl daemon-reload
covor-agent --config "$etc/agent.json" --check > /root/check_cred.txt 2>&1
[ $? = 0 ] && grep -q "private_key: /run/credentials/covor-agent.service/agent.key: a systemd credential" /root/check_cred.txt &&
  grep -q "^service: covor-agent.service as systemd loads it: /usr/local/lib/systemd/system/covor-agent.service; drop-ins /run/systemd/system/covor-agent.service.d/key.conf" /root/check_cred.txt &&
  grep -q "credential [^ ]*:/dds_security/private_key .*: LoadCredential= in /run/systemd/system/covor-agent.service.d/key.conf loads it from $certs/agent_1.key" /root/check_cred.txt
check $? "--check follows the drop-in that hands the key over as a credential: $(grep -h 'LoadCredential= in' /root/check_cred.txt | sed 's/.*: LoadCredential=/LoadCredential=/' | cut -c1-90)..."
grep -q "^service: covor-agent.service reaches every file" /root/check_cred.txt
check $? "the secure unit's certificates (mode 644) are in the sandbox's reach"
systemctl start covor-agent
check $? "the secure unit started, its key handed over as a credential"
covor-agent --config /root/agent2s.json > /root/a2s.log 2>&1 &
a2=$!
wait "$a2"
check $? "agent 2 (secure, by hand) finished"
await_end
[ "$(prop Result)" = success ]
check $? "the secure unit ended with the mission (result $(prop Result))"
rep=$(difference "$state" /root/a2s)
kfs=$(status "$state" "s['counters']['keyframes']")
below "$rep" 0 && [ "$kfs" -gt 1000 ]
check $? "the secure replicas agree ($kfs keyframes, largest difference $rep m)"
rm -r /run/systemd/system/covor-agent.service.d
systemctl daemon-reload

# What the sandbox keeps out of reach, said by --check before a start fails on
# it: a ground truth in /root (ProtectHome), outputs in /tmp (PrivateTmp), a
# key of mode 600 (the dynamic user).
cp "$share/kitti00/00.txt" /root/gt00.txt
install -m 600 "$share/kitti00/times.txt" /etc/covor-times.txt
mkcfg 1 /tmp/covor-out "$epoch" | sed "s|$share/kitti00/00.txt|/root/gt00.txt|; s|$share/kitti00/times.txt|/etc/covor-times.txt|" > "$etc/agent.json"
covor-agent --config "$etc/agent.json" --check > /root/check_box.txt 2>&1
rc=$?
[ $rc = 0 ] && grep -q "cannot use /scenario/gt /root/gt00.txt: under /root, which the service does not see (ProtectHome=yes)" /root/check_box.txt &&
  grep -q "cannot use /scenario/times /etc/covor-times.txt: the service's dynamic user may not read it (mode 600" /root/check_box.txt &&
  grep -q "cannot use /output_dir /tmp/covor-out: under /tmp, of which the service has its own (PrivateTmp=yes)" /root/check_box.txt
check $? "--check says what the unit's sandbox keeps out of reach (exit $rc): $(grep -c '^service: covor-agent.service cannot use' /root/check_box.txt) paths"
# The same predictions against real starts: a start of the unit on each of
# the two inputs fails on that path (the output in /tmp would only vanish).
for bad in "s|$share/kitti00/00.txt|/root/gt00.txt|" "s|$share/kitti00/times.txt|/etc/covor-times.txt|"; do
  path=$(sed 's/^s|[^|]*|\([^|]*\)|$/\1/' <<< "$bad")
  mkcfg 1 "$state" "$(( $(date +%s) + 3 ))" | sed "$bad" > "$etc/agent.json"
  covor-agent --config "$etc/agent.json" --check > /root/check_one.txt 2>&1
  said=$(grep -c "^service: covor-agent.service cannot use [^ ]* $path:" /root/check_one.txt)
  failed_start 3
  grep -q "config error: $etc/agent.json:/scenario/[a-z]*: .*$path" <<< "$unit_log"
  failed=$?
  [ "$said" = 1 ] && [ $failed = 0 ] && [ "$(prop ActiveState)" = failed ]
  check $? "--check's $path is the path a start of the unit fails on ($(prop ActiveState): $(grep -o 'config error: .*' <<< "$unit_log" | tail -1 | cut -c1-80))"
  systemctl reset-failed covor-agent 2>/dev/null
done
rm -f /root/gt00.txt /etc/covor-times.txt

# A bind through a tmpfs (ProtectHome=tmpfs, BindReadOnlyPaths= into /home,
# as systemd.exec(5) suggests): --check says it is in reach, and the unit
# runs on the files behind it. On the host /home/robot/data links there.
mkdir -p /srv/robot-data /home/robot
cp "$share/kitti00/00.txt" "$share/kitti00/times.txt" /srv/robot-data/
ln -sfn /srv/robot-data /home/robot/data
mkdir -p /etc/systemd/system/covor-agent.service.d
printf '[Service]\nProtectHome=tmpfs\nBindReadOnlyPaths=/srv/robot-data:/home/robot/data\n' > /etc/systemd/system/covor-agent.service.d/home.conf
systemctl daemon-reload
mkcfg 1 "$state/home" "$(( $(date +%s) + 3 ))" | sed "s|$share/kitti00|/home/robot/data|g" > "$etc/agent.json"
covor-agent --config "$etc/agent.json" --check > /root/check_home.txt 2>&1
rc=$?
[ $rc = 0 ] && grep -q "^service: covor-agent.service reaches every file this configuration names" /root/check_home.txt
check $? "--check finds the inputs behind BindReadOnlyPaths= into ProtectHome=tmpfs in reach (exit $rc)"
systemctl start covor-agent
sleep 8
kfs=$(status "$state/home" "s['counters']['keyframes']" 2>/dev/null)
[ "$(prop ActiveState)" = active ] && [ "${kfs:-0}" -gt 0 ]
check $? "and the unit runs on them ($(prop ActiveState), ${kfs:-0} keyframes so far)"
systemctl stop covor-agent
systemctl reset-failed covor-agent 2>/dev/null
rm -rf /etc/systemd/system/covor-agent.service.d /srv/robot-data /home/robot "$state/home"
systemctl daemon-reload

# A drop-in that lets it write elsewhere (ReadWritePaths=): the file modes
# still hold for the dynamic user, and --check says so until they let it.
mkdir -p /srv/covor && chmod 755 /srv/covor
mkdir -p /etc/systemd/system/covor-agent.service.d
printf '[Service]\nReadWritePaths=/srv/covor\n' > /etc/systemd/system/covor-agent.service.d/override.conf
systemctl daemon-reload
mkcfg 1 /srv/covor/out "$epoch" > "$etc/agent.json"
covor-agent --config "$etc/agent.json" --check > /root/check_rw.txt 2>&1
grep -q "cannot use /output_dir /srv/covor/out: the service's dynamic user may not write in /srv/covor (mode 755" /root/check_rw.txt
check $? "--check follows ReadWritePaths= in a drop-in, and the modes: $(grep -h 'cannot use /output_dir' /root/check_rw.txt | cut -c1-90)..."
chmod 1777 /srv/covor
covor-agent --config "$etc/agent.json" --check > /root/check_rw.txt 2>&1
grep -q "^service: covor-agent.service reaches every file this configuration names" /root/check_rw.txt
check $? "with /srv/covor writable for it, the drop-in's directory is in reach"
rm -r /etc/systemd/system/covor-agent.service.d /srv/covor
systemctl daemon-reload

# What systemd itself loads, against --check. (a) The drop-ins that it
# applies (DropInPaths) when one name is in several directories: /etc against
# /run and /usr/local/lib, the unit's own directory against covor-.service.d
# and service.d.
for d in /etc/systemd/system /run/systemd/system /usr/local/lib/systemd/system; do
  mkdir -p "$d/covor-agent.service.d" "$d/covor-.service.d" "$d/service.d"
done
dropins=(/run/systemd/system/covor-agent.service.d/50-a.conf /etc/systemd/system/covor-.service.d/50-a.conf
         /usr/local/lib/systemd/system/covor-agent.service.d/40-b.conf /etc/systemd/system/service.d/40-b.conf
         /etc/systemd/system/covor-agent.service.d/45-c.conf /run/systemd/system/covor-agent.service.d/45-c.conf
         /usr/local/lib/systemd/system/covor-.service.d/55-d.conf /run/systemd/system/service.d/55-d.conf)
for f in "${dropins[@]}"; do printf '[Service]\nEnvironment=DRILL=%s\n' "$f" > "$f"; done
systemctl daemon-reload
mkcfg 1 "$state" "$(( $(date +%s) + 2 ))" > "$etc/agent.json"
theirs=$(prop DropInPaths | tr ' ' '\n' | grep -v '^$')
ours=$(covor-agent --config "$etc/agent.json" --check 2>&1 |
       sed -n 's/^service: covor-agent.service as systemd loads it: [^;]*; drop-ins \([^;]*\).*/\1/p' | sed 's/, /\n/g')
echo "systemd's drop-ins: $(echo $theirs)"
echo "--check's drop-ins: $(echo $ours)"
[ -n "$ours" ] && [ "$theirs" = "$ours" ]
check $? "--check applies the drop-ins that systemd applies, in its order ($(echo "$theirs" | wc -l) of ${#dropins[@]} files)"
rm -f "${dropins[@]}"

# (b) A configuration that ExecStart= names through EnvironmentFile=, and an
#     output directory that ReadWritePaths= names with specifiers of the
#     host, the manager and the unit: --check resolves them to the directory
#     that systemd does (its ReadWritePaths), finds both, and the unit runs
#     that configuration and writes there.
bin=$(sed -n 's/^ExecStart=\([^ ]*\) .*/\1/p' /usr/local/lib/systemd/system/covor-agent.service)
spec='/srv/covor-%l/%H-%a-%b-%m-%v-%o-%w-%u-%U-%g-%G-%N-%j-%J%h%Y%s'
printf '[Service]\nEnvironmentFile=/etc/default/covor-agent\nReadWritePaths=%s\nExecStart=\nExecStart=%s --config ${COVOR_CONFIG}\n' \
  "$spec" "$bin" > /etc/systemd/system/covor-agent.service.d/env.conf
systemctl daemon-reload
rw=$(prop ReadWritePaths)
echo "systemd resolves ReadWritePaths=$spec to $rw"
[ -n "$rw" ] && [ "${rw#*%}" = "$rw" ] && mkdir -p "$rw" && chmod 1777 "$rw"
check $? "systemd resolved every specifier of ReadWritePaths=$spec"
mkcfg 1 "$rw/out" "$(( $(date +%s) + 3 ))" > "$etc/env-agent.json"
# What follows a quoted value is part of it, for systemd as for --check: the
# unit then names a file that is not there, and its start fails.
echo "COVOR_CONFIG='$etc/env-agent.json'  # a note" > /etc/default/covor-agent
covor-agent --config "$etc/env-agent.json" --check > /root/check_env.txt 2>&1
grep -q "^service: covor-agent.service runs covor-agent --config '$etc/env-agent.json# a note' (its ExecStart=, as systemd substitutes it), and there is no such file: every start fails" /root/check_env.txt
check $? "--check substitutes an EnvironmentFile= value with a note after its quotes as systemd does, and says the start fails"
failed_start 3
grep -q "config error: $etc/env-agent.json# a note: cannot open config file" <<< "$unit_log"
check $? "and systemd's start fails on that very path ($(prop ActiveState))"
systemctl reset-failed covor-agent 2>/dev/null
echo "COVOR_CONFIG='$etc/env-agent.json'" > /etc/default/covor-agent
mkcfg 1 "$rw/out" "$(( $(date +%s) + 3 ))" > "$etc/env-agent.json"
covor-agent --config "$etc/env-agent.json" --check > /root/check_env.txt 2>&1
rc=$?
[ $rc = 0 ] && grep -q "^service: covor-agent.service as systemd loads it: .*; drop-ins /etc/systemd/system/covor-agent.service.d/env.conf; environment /etc/default/covor-agent$" /root/check_env.txt &&
  grep -q "^service: covor-agent.service reaches every file this configuration names" /root/check_env.txt
check $? "--check takes the configuration from EnvironmentFile= and resolves the specifiers to systemd's directory (exit $rc): $(grep -c '^service:' /root/check_env.txt) service lines"
grep '^service:' /root/check_env.txt | grep -v "as systemd loads it" | head -3
systemctl start covor-agent
sleep 8
[ "$(prop ActiveState)" = active ] && [ -f "$rw/out/status.json" ]
check $? "the unit runs the configuration of \${COVOR_CONFIG} and writes in $rw ($(prop ActiveState))"
systemctl stop covor-agent
systemctl reset-failed covor-agent 2>/dev/null
rm -rf /etc/systemd/system/covor-agent.service.d /etc/default/covor-agent "$etc/env-agent.json" /srv/covor-*
systemctl daemon-reload

# A Cyclone configuration that traces: Cyclone writes its OutputFile when the
# domain opens, by default cyclonedds.log in the working directory, which is
# / for the service and read-only (ProtectSystem=strict). --check says so; a
# start of the unit fails on it with exit 2, which systemd does not restart
# (RestartPreventExitStatus=2). With the file in the state directory the unit
# runs and traces there.
loop_xml='<General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>50</MaxAutoParticipantIndex></Discovery>'
echo "<CycloneDDS><Domain id=\"any\">$loop_xml<Tracing><Verbosity>config</Verbosity></Tracing></Domain></CycloneDDS>" > "$etc/trace.xml"
mkcfg 1 "$state/trace" "$(( $(date +%s) + 3 ))" | sed "1s|{|{\"dds_config\": \"file://$etc/trace.xml\", |" > "$etc/agent.json"
covor-agent --config "$etc/agent.json" --check > /root/check_trace.txt 2>&1
grep -q "^service: covor-agent.service cannot use /dds_config (Tracing/OutputFile) \.: .*read-only for the service" /root/check_trace.txt
check $? "--check says the unit cannot write Cyclone's trace file: $(grep -h 'Tracing/OutputFile' /root/check_trace.txt | cut -c1-110)..."
failed_start 5
grep -q "cyclonedds.log: cannot open for writing" <<< "$unit_log" &&
  [ "$(prop ActiveState)" = failed ] && [ "$(prop ExecMainStatus)" = 2 ]
check $? "and a start of the unit fails on it with exit $(prop ExecMainStatus), not restarted ($(prop ActiveState))"
systemctl reset-failed covor-agent 2>/dev/null
echo "<CycloneDDS><Domain id=\"any\">$loop_xml<Tracing><Verbosity>config</Verbosity><OutputFile>$state/cyclonedds.log</OutputFile></Tracing></Domain></CycloneDDS>" > "$etc/trace.xml"
covor-agent --config "$etc/agent.json" --check > /root/check_trace.txt 2>&1
rc=$?
[ $rc = 0 ] && grep -q "^service: covor-agent.service reaches every file this configuration names" /root/check_trace.txt &&
  grep -q "^dds: the swarm's domain $domain (/dds_config): Cyclone opens it on this host, tracing to $state/cyclonedds.log" /root/check_trace.txt
check $? "with the trace file in the state directory --check finds it in reach (exit $rc)"
systemctl start covor-agent
sleep 5
[ "$(prop ActiveState)" = active ] && grep -q "config: Domain/Tracing/OutputFile" "$state/cyclonedds.log"
check $? "and the unit runs, tracing there ($(prop ActiveState), $(wc -l < "$state/cyclonedds.log" 2>/dev/null) lines)"
systemctl stop covor-agent
systemctl reset-failed covor-agent 2>/dev/null
rm -rf "$etc/trace.xml" "$state/trace" "$state/cyclonedds.log"

# The built-in VO under the hardened unit (OpenCV's threads and image decoder
# under SystemCallFilter=@system-service, no capabilities): the real KITTI-06
# clip, which check-deployment binds read-only at /work/shared.
clip=/work/shared/data/kitti_odometry_06_frames000-050_gray
if [ -f "$clip/calib.txt" ]; then
  cat > "$etc/agent.json" <<J
{"agent_id": 1, "domain_id": $domain, "output_dir": "$state/vo", "rate": 2.0, "linger_s": 1,
 "epoch_unix": $(( $(date +%s) + 2 )),
 "swarm": {"agents": [{"id": 1, "S_G_L": {"t": [0, 0, 0], "q_xyzw": [0, 0, 0, 1]}, "monocular": true}]},
 "odometry": {"source": "images", "kitti": "$clip"}, "ranging": {"source": "none"}}
J
  covor-agent --config "$etc/agent.json" --check > /root/check_vo.txt 2>&1
  rc=$?
  [ $rc = 0 ] && grep -q "^service: covor-agent.service reaches every file this configuration names" /root/check_vo.txt
  check $? "--check finds the KITTI-06 clip in the sandbox's reach (exit $rc)"
  systemctl start covor-agent
  await_end
  n=$(grep -vc '^#' "$state/vo/agent_1.tum" 2>/dev/null)
  [ "$(prop Result)" = success ] && [ "${n:-0}" -ge 20 ] && grep -q '"final": true' "$state/vo/status.json"
  check $? "the built-in VO ran the real KITTI-06 clip under the hardened unit (result $(prop Result), ${n:-0} keyframes)"
else
  echo "SKIP the built-in VO under the unit: no KITTI-06 clip at $clip"
fi

cp /root/agent.json.sample "$etc/agent.json"
exit $fail
