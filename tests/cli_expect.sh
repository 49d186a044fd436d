# Sourced by the command-line tests (agent_cli_test.sh, replay_cli_test.sh).
# Needs $build.

# cli_test PROGRAM NAME: $cli, the program that expect runs; $out, the test's
# own directory under $build, emptied; $fails, the count of failures, 0.
cli_test() {
  cli="$1"; out="$build/$2"
  # A run cut off while a file was immutable (agent_cli_test.sh) left it so.
  [ ! -d "$out" ] || chattr -R -i "$out" 2>/dev/null || true
  rm -rf "$out"; mkdir -p "$out"; fails=0
}

# expect RC PATTERN ARGS...: runs "$cli ARGS..."; a PASS when it exits RC and
# its output (stdout or stderr) matches PATTERN (grep), else a FAIL that shows
# the output and counts in $fails.
expect() {
  local want="$1" pattern="$2"; shift 2
  local got=0
  "$cli" "$@" > "$out/stdout" 2> "$out/stderr" || got=$?
  if [ "$got" -ne "$want" ] || ! grep -q -- "$pattern" "$out/stdout" "$out/stderr"; then
    echo "FAIL: $(basename "$cli") $* -> exit $got (want $want), output:"; cat "$out/stdout" "$out/stderr"
    fails=$((fails + 1))
  else
    echo "PASS: $(basename "$cli") $* -> exit $got: $(grep -h -m1 -- "$pattern" "$out/stderr" "$out/stdout" | head -n1)"
  fi
}
