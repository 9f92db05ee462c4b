#!/usr/bin/env bash
# deploy/run-robot.sh stops at once on a TERM sent to it alone (as `kill PID`, a timeout or a
# service manager sends it), stopping the bridge and the server it started, and exits 143.
# Before, the learning bridge ran in the foreground, so the trap waited for it to finish its
# updates (here 500: many minutes). Usage: run_robot_script_term_test.sh SOURCE_DIR BUILD_DIR
# WORK_DIR
set -uo pipefail
source_dir="$1"
build="$2"
work="$3"
rm -rf "$work"
mkdir -p "$work/tmp"
marker="$work/tmp/reps-robot."  # every temporary path the script's children are given

source "$source_dir/tests/script_signal_lib.sh"  # leftovers, fail, stop_script, expect_nothing_left
leftover_patterns=("$marker")

TMPDIR="$work/tmp" bash "$source_dir/deploy/run-robot.sh" --skip-build --build "$build" \
  --only joints --seeds 7 --iterations 500 --results "$work/results" >"$work/out.txt" 2>&1 &
script=$!
log="$work/results/joints-seed7-learn.log"
for _ in $(seq 1 600); do
  grep -q 'roll-out ' "$log" 2>/dev/null && break
  kill -0 "$script" 2>/dev/null || break
  sleep 0.1
done
grep -q 'roll-out ' "$log" 2>/dev/null || fail "the bridge never started learning: $(cat "$work/out.txt")"
[[ -n "$(leftovers)" ]] || fail "found no bridge or server to stop (the check could not fail)"

stop_script "$script" TERM run-robot.sh
[[ $script_status -eq 143 ]] || fail "exit $script_status after TERM, expected 143 (128 + 15)"
grep -q "interrupted; stopping the bridge and the server" "$work/out.txt" ||
  fail "no interruption message: $(tail -n 5 "$work/out.txt")"
expect_nothing_left "$marker"
echo "run-robot.sh stops its bridge and server on TERM: ok"
