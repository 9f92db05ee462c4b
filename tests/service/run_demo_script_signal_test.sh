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

# Processes whose command line names the temporary folder or the server's address (read without
# starting any process, so the scan does not find itself).
leftovers() {
  local f line pids=()
  for f in /proc/[0-9]*/cmdline; do
    { line="$(tr '\0' ' ' < "$f")"; } 2>/dev/null || continue  # the process may have ended
    [[ "$line" == *"$marker"* || ( -n "$address" && "$line" == *"--server=$address"* ) ]] &&
      pids+=("${f//[^0-9]/}")
  done
  echo "${pids[*]}"
}
address=""
fail() {
  echo "FAIL: $*" >&2
  local left
  left="$(leftovers)"
  [[ -n "$left" ]] && kill -KILL $left 2>/dev/null
  exit 1
}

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
left="$(leftovers)"
[[ $(wc -w <<<"$left") -ge 3 ]] ||
  fail "expected the server, the workers and the watch running, found '$left' (the check could not fail)"

kill -HUP "$script"
for _ in $(seq 1 300); do kill -0 "$script" 2>/dev/null || break; sleep 0.1; done
if kill -0 "$script" 2>/dev/null; then
  kill -KILL "$script"
  fail "run-demo.sh still running 30 s after HUP"
fi
wait "$script"
status=$?
[[ $status -eq 129 ]] || fail "exit $status after HUP, expected 129 (128 + 1)"
grep -q "run-demo.sh: interrupted; stopping what it started" "$work/out.txt" ||
  fail "no interruption message: $(tail -n 5 "$work/out.txt")"
sleep 0.5
left="$(leftovers)"
[[ -z "$left" ]] || fail "still running after the script ended: $left"
compgen -G "$marker*" >/dev/null && fail "temporary folder left behind: $(ls "$work/tmp")"
echo "run-demo.sh stops what it started on HUP, exit 129: ok"
