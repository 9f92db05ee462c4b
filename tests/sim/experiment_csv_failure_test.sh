#!/bin/bash
# reps-experiment whose --csv folder disappears mid-run: the failure is said at once, the run
# goes on, the plot and the summary are still written, and the exit status is 1.
# Usage: experiment_csv_failure_test.sh REPS_EXPERIMENT SCRATCH_DIR
set -u
bin="$1" dir="$2"
rm -rf "$dir"
mkdir -p "$dir/csv" "$dir/plots"
"$bin" --env=pendulum --trials=2 --iterations=3 --features=60 --eval_rollouts=5 \
  --csv="$dir/csv/run.csv" --plot="$dir/plots/run.png" >"$dir/out.txt" 2>"$dir/err.txt" &
pid=$!
# The CSV is written after every iteration: once the first one is there, the run is paused
# and the folder moved away in one rename (an rm -rf could race a write into the folder, and
# the run must not finish before the folder is gone), then the run goes on.
for _ in $(seq 1 3000); do
  [[ -f "$dir/csv/run.csv" ]] && break
  sleep 0.01
done
kill -STOP "$pid"
mv "$dir/csv" "$dir/csv.gone"
kill -CONT "$pid"
wait "$pid"
code=$?
fail() {
  echo "FAIL: $*"
  echo "--- stdout"; cat "$dir/out.txt"
  echo "--- stderr"; cat "$dir/err.txt"
  exit 1
}
[[ $code -eq 1 ]] || fail "exit status $code, expected 1"
grep -q "cannot write '$dir/csv/run.csv'.*the run goes on" "$dir/err.txt" ||
  fail "no warning when the CSV failed"
[[ $(grep -c "trial [01] iter 3/3" "$dir/out.txt") -eq 2 ]] || fail "the run did not go on"
grep -q "^summary:" "$dir/out.txt" || fail "no summary"
grep -q "^wrote $dir/plots/run.png" "$dir/out.txt" || fail "no plot"
[[ -s "$dir/plots/run.png" ]] || fail "the plot file is missing"
! grep -q "^wrote $dir/csv/run.csv" "$dir/out.txt" || fail "says it wrote the CSV"
tail -n 1 "$dir/err.txt" | grep -q "cannot write '$dir/csv/run.csv'" ||
  fail "the CSV's failure is not said again at the end"
rm -rf "$dir"
echo PASS
