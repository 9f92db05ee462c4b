# shellcheck shell=bash
# Sourced by deploy/run-demo.sh, run-robot.sh and run-experiments.sh (not run on its own): the
# children those scripts start each run in a process group of their own (setsid), so one signal
# stops a child with everything it started, and a TERM sent to the script alone (`kill PID`, a
# job runner's cancel, a closed terminal's HUP) reaches them through the script's traps.

# stop_group PGID SECONDS: TERM to the process group, KILL after SECONDS if any member is left.
stop_group() {
  kill -TERM -- "-$1" 2>/dev/null || return 0
  for _ in $(seq 1 $(($2 * 10))); do kill -0 -- "-$1" 2>/dev/null || return 0; sleep 0.1; done
  kill -KILL -- "-$1" 2>/dev/null || true
}

# in_group CMD...: runs CMD in its own process group and waits for it; child_pgid holds the group
# while it runs (for the EXIT trap to stop), and CMD's exit status is returned. A foreground child
# would hold off a TERM sent to the script until it ended (a learning run: many minutes); `wait`
# lets the trap run at once.
child_pgid=""
in_group() {
  setsid "$@" &
  child_pgid=$!
  local status=0
  wait "$child_pgid" || status=$?
  child_pgid=""
  return "$status"
}

# trap_signals FUNCTION: on INT, TERM or HUP, FUNCTION prints why the script stops, and the script
# exits 128 + the signal's number (130, 143, 129), the shells' convention, so a caller can tell
# Ctrl-C from a TERM. The script's EXIT trap then stops what it started. A failed message (after a
# HUP the terminal may be gone) does not stop the handler early under set -e.
trap_signals() {
  # shellcheck disable=SC2064  # the function's name is meant to be expanded now
  trap "$1 || true; exit 130" INT
  # shellcheck disable=SC2064
  trap "$1 || true; exit 143" TERM
  # shellcheck disable=SC2064
  trap "$1 || true; exit 129" HUP
}
