# shellcheck shell=bash
# Sourced by the tests that stop a deploy/ script with a signal and check that nothing it started
# is left running (tests/service/run_demo_script_signal_test.sh,
# tests/robot_bridge/run_robot_script_term_test.sh).
#
# leftover_patterns: strings a left-over process's command line would contain (the script's
# temporary folder, the server's address); the test fills it in.
leftover_patterns=()

# leftovers: the pids of running processes whose command line contains a leftover pattern, read
# from /proc without starting a process, so the scan does not find itself.
leftovers() {
  local f line p pids=()
  for f in /proc/[0-9]*/cmdline; do
    { line="$(tr '\0' ' ' < "$f")"; } 2>/dev/null || continue  # the process may have ended
    for p in "${leftover_patterns[@]}"; do
      if [[ -n "$p" && "$line" == *"$p"* ]]; then pids+=("${f//[^0-9]/}"); break; fi
    done
  done
  echo "${pids[*]}"
}

# fail MESSAGE: says so, kills what is left over, exits 1.
fail() {
  echo "FAIL: $*" >&2
  local left
  left="$(leftovers)"
  # shellcheck disable=SC2086  # a list of pids
  [[ -n "$left" ]] && kill -KILL $left 2>/dev/null
  exit 1
}

# stop_script PID SIGNAL NAME: sends SIGNAL to the script PID alone, waits up to 30 s for it to
# end (a failure otherwise) and sets script_status to its exit status.
# shellcheck disable=SC2034  # script_status is read by the sourcing test
stop_script() {
  kill "-$2" "$1"
  for _ in $(seq 1 300); do kill -0 "$1" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$1" 2>/dev/null; then
    kill -KILL "$1"
    fail "$3 still running 30 s after $2"
  fi
  script_status=0
  wait "$1" || script_status=$?
}

# expect_nothing_left MARKER: after the script ended, no leftover process and no temporary folder
# MARKER* (the script's mktemp prefix).
expect_nothing_left() {
  sleep 0.5
  local left
  left="$(leftovers)"
  [[ -z "$left" ]] || fail "still running after the script ended: $left"
  if compgen -G "$1*" >/dev/null; then fail "temporary folder left behind: $(ls "$(dirname "$1")")"; fi
}
