# Sourced by the shell tests that drive one covor-agent (full_disk_test.sh,
# sync_failure_test.sh, sigterm_test.sh, the VO tests). Needs $root (the
# repository) and $build.

# scratch_dir NAME: $out, the test's own directory under $build, emptied.
scratch_dir() {
  out="$build/$1"; rm -rf "$out"; mkdir -p "$out"
}

# kitti06_clip: $clip, the real KITTI-06 clip of the shared data
# ($COVOR_SHARED_DATA, or ../shared/data next to the repository); the test
# fails when it is not there.
kitti06_clip() {
  clip="${COVOR_SHARED_DATA:-$root/../shared/data}/kitti_odometry_06_frames000-050_gray"
  [ -f "$clip/calib.txt" ] || { echo "no KITTI-06 clip at $clip"; exit 1; }
}

# one_agent_config FILE DOMAIN OUTPUT_DIR RATE [EXTRA]: a one-robot mission on
# the bundled KITTI-00 (seed 1, ranges at 20 Hz) that ends by itself; EXTRA is
# more top-level JSON, e.g. '"journal": {"sync_period_s": 0.2}'.
one_agent_config() {
  local extra="${5:+, $5}"
  cat > "$1" <<JSON
{"agent_id": 1, "domain_id": $2, "output_dir": "$3", "rate": $4, "linger_s": 0, "output_period_s": 0.5,
 "scenario": {"gt": "$root/data/kitti00/00.txt", "times": "$root/data/kitti00/times.txt", "agents": 1, "seed": 1,
              "uwb_rate_hz": 20}$extra}
JSON
}

# listen_notify SOCKET SECONDS OUTFILE: what systemd would see of the agents
# started with NOTIFY_SOCKET=SOCKET, as lines in OUTFILE (tests/notify_listen.py),
# in the background; $listener is its pid. Returns once the socket is there.
listen_notify() {
  rm -f "$1"
  /usr/bin/python3 "$root/tests/notify_listen.py" "$1" "$2" > "$3" &
  listener=$!
  for _ in $(seq 50); do [ -S "$1" ] && break; sleep 0.1; done
}
