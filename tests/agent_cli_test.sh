#!/usr/bin/env bash
# covor-agent's command line: every bad argument is refused with exit code 2
# and a message that names it; --help exits 0.
set -uo pipefail
root="$1"; build="$2"
agent="$build/agent/covor-agent"
out="$build/agent_cli_test"; rm -rf "$out"; mkdir -p "$out"
fails=0
expect() {  # expect RC PATTERN ARGS...
  local want="$1" pattern="$2"; shift 2
  local got=0
  "$agent" "$@" > "$out/stdout" 2> "$out/stderr" || got=$?
  if [ "$got" -ne "$want" ] || ! grep -q -- "$pattern" "$out/stdout" "$out/stderr"; then
    echo "FAIL: covor-agent $* -> exit $got (want $want), output:"; cat "$out/stdout" "$out/stderr"
    fails=$((fails + 1))
  else
    echo "PASS: covor-agent $* -> exit $got: $(head -n1 "$out/stderr" "$out/stdout" | grep -v '^==>' | grep -m1 .)"
  fi
}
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
expect 2 "--epoch wants a positive number" --config "$out/ok.json" --epoch nan
expect 2 "config error" --config "$out/missing.json"
expect 2 "/fusion/solver/window: expected an integer" --config "$out/bad_key.json"
expect 2 "invalid JSON" --config "$out/truncated.json"
expect 2 "no_source.json:/: exactly one of" --config "$out/no_source.json"
expect 0 "is valid" --config "$root/config/rover.json" --check
expect 0 "network wlan0 (1 peer)" --config "$root/config/rover.json" --check
expect 0 "pose output /covor/agent_1/pose on domain 0" --config "$root/config/rover.json" --check
expect 0 "swarm: simulated scenario, 4 agents" --config "$out/ok.json" --check
expect 2 "--rate wants a positive number" --config "$out/ok.json" --check --rate -3
[ ! -e "$out/run" ] || { echo "FAIL: a refused command line started the agent"; fails=$((fails + 1)); }
[ "$fails" -eq 0 ] || exit 1
