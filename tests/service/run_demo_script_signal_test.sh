#!/usr/bin/env bash
# deploy/run-demo.sh stops at once on a HUP sent to it alone (a closed terminal or ssh session),
# stopping the server, the workers and the watch it started, says so and exits 129 (128 + 1).
# Before, it trapped only INT and TERM: a HUP ended it without a word (its EXIT trap still stopped
# the children), and a TERM exited 130, as Ctrl-C does.
# Usage: run_demo_script_signal_test.sh SOURCE_DIR BUILD_DIR WORK_DIR
set -uo pipefail
source_dir="$1"
build="$2"
work="$3"
rm -rf "$work"
mkdir -p "$work/tmp"
marker="$work/tmp/reps-demo."  # the server's data folder is under the script's temporary folder

source "$source_dir/tests/script_signal_lib.sh"  # leftovers, fail, stop_script, expect_nothing_left
leftover_patterns=("$marker")  # and, once known, the server's address

TMPDIR="$work/tmp" REPS_BUILD_DIR="$build" bash "$source_dir/deploy/run-demo.sh" --skip-setup \
  --iterations 30 --workers 2 --max-seconds 300 --out "$work/out" >"$work/out.txt" 2>&1 &
script=$!
for _ in $(seq 1 600); do
  grep -q 'roll-outs' "$work/out/sim.log" 2>/dev/null && break
  kill -0 "$script" 2>/dev/null || break
  sleep 0.1
done
grep -q 'roll-outs' "$work/out/sim.log" 2>/dev/null ||
  fail "the workers never reported: $(cat "$work/out.txt")"
address="$(sed -n 's/^reps-server listening on \([^ ]*\).*/\1/p' "$work/out.txt")"
[[ -n "$address" ]] || fail "no server address in the output: $(cat "$work/out.txt")"
leftover_patterns+=("--server=$address")
left="$(leftovers)"
[[ $(wc -w <<<"$left") -ge 3 ]] ||
  fail "expected the server, the workers and the watch running, found '$left' (the check could not fail)"

stop_script "$script" HUP run-demo.sh
[[ $script_status -eq 129 ]] || fail "exit $script_status after HUP, expected 129 (128 + 1)"
grep -q "run-demo.sh: interrupted; stopping what it started" "$work/out.txt" ||
  fail "no interruption message: $(tail -n 5 "$work/out.txt")"
expect_nothing_left "$marker"
echo "run-demo.sh stops what it started on HUP, exit 129: ok"
