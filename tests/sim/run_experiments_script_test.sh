#!/usr/bin/env bash
# deploy/run-experiments.sh's combined plots (Fig. 2a, 2b) leave out an experiment that failed in
# the same run: its CSV holds only the iterations before the failure. A stand-in for
# sim/reps-experiment writes a one-row CSV for every experiment, fails (exit 1, CSV written)
# for the names in FAKE_FAIL, and records the combined-plot calls (--csv_in) in FAKE_LOG.
# The results folder's path has a comma, which --csv_in would split at (before, the script
# ended after every run without its combined plots).
# Usage: run_experiments_script_test.sh SOURCE_DIR WORK_DIR
set -euo pipefail
source_dir="$1"
work="$2"
rm -rf "$work"
mkdir -p "$work/build/sim"
fake="$work/build/sim/reps-experiment"
cat > "$fake" <<'EOF'
#!/usr/bin/env bash
csv=""
for a in "$@"; do
  case "$a" in
    --csv_in=*)
      IFS=, read -ra files <<< "${a#--csv_in=}"
      for f in "${files[@]}"; do
        [[ -f "$f" ]] || { echo "fake: no CSV '$f' (from $PWD)" >&2; exit 1; }
      done
      echo "$*" >> "$FAKE_LOG"; exit 0 ;;
    --csv=*) csv="${a#--csv=}" ;;
  esac
done
if [[ -n "${FAKE_ARGS:-}" ]]; then printf '%s\n' "$@" > "$FAKE_ARGS"; fi
if [[ -n "${FAKE_PIDFILE:-}" ]]; then echo $$ > "$FAKE_PIDFILE"; exec sleep 300; fi
printf 'trial,iteration,rollouts,transitions,eval_mean_reward,eta,kl,ess,update_seconds\n' > "$csv"
printf '0,0,0,0,-90,nan,nan,nan,0\n' >> "$csv"
name="$(basename "$csv" .csv)"
if [[ " $FAKE_FAIL " == *" $name "* ]]; then echo "fake: $name fails" >&2; exit 1; fi
exit 0
EOF
chmod +x "$fake"
fail() { echo "FAIL: $*" >&2; exit 1; }

set +e
FAKE_LOG="$work/combined.txt" FAKE_FAIL="pendulum-eps5 pendulum-samples" \
  bash "$source_dir/deploy/run-experiments.sh" --skip-build --build "$work/build" \
  --results "$work/re,sults" --trials 1 --iterations 1 \
  --only pendulum-uniform,pendulum-eps0.05,pendulum-eps5,pendulum-samples,pendulum-exact \
  > "$work/out.txt" 2> "$work/err.txt"
status=$?
set -e
[[ $status -eq 1 ]] || fail "exit $status, expected 1 (two experiments failed)"
grep -q "failed: pendulum-eps5 pendulum-samples" "$work/err.txt" || fail "no failure summary"
grep -q "pendulum-epsilon.png: leaving out pendulum-eps5" "$work/err.txt" ||
  fail "the epsilon plot does not say it leaves out pendulum-eps5"
grep -q "pendulum-baselines.png: leaving out pendulum-samples" "$work/err.txt" ||
  fail "the baselines plot does not say it leaves out pendulum-samples"
[[ -f "$work/re,sults/pendulum-eps5.csv" ]] || fail "the fake did not leave its partial CSV"
epsilon="$(grep -- 'pendulum-epsilon.png' "$work/combined.txt")" || fail "no epsilon plot"
baselines="$(grep -- 'pendulum-baselines.png' "$work/combined.txt")" || fail "no baselines plot"
[[ "$epsilon" == *pendulum-uniform.csv* && "$epsilon" == *pendulum-eps0.05.csv* ]] ||
  fail "epsilon plot misses a finished run: $epsilon"
[[ "$epsilon" != *pendulum-eps5.csv* ]] || fail "epsilon plot draws the failed run: $epsilon"
[[ "$baselines" == *pendulum-uniform.csv* && "$baselines" == *pendulum-exact.csv* ]] ||
  fail "baselines plot misses a finished run: $baselines"
[[ "$baselines" != *pendulum-samples.csv* ]] ||
  fail "baselines plot draws the failed run: $baselines"
echo "run-experiments.sh leaves failed runs out of its combined plots: ok"

# --only and --extra are split on blanks, never expanded as globs (before, `*` became the names
# of the files in the current folder).
(
  cd "$work"
  touch -- "$work/--label=expanded"  # what an expanded `--label=*` would become
  set +e
  out="$(bash "$source_dir/deploy/run-experiments.sh" --skip-build --build "$work/build" \
    --only '*' 2>&1)"
  status=$?
  set -e
  [[ $status -eq 2 && "$out" == *"unknown experiment '*'"* ]] ||
    fail "--only '*': exit $status: $out"
  FAKE_ARGS="$work/args.txt" bash "$source_dir/deploy/run-experiments.sh" --skip-build \
    --build "$work/build" --results "$work/globs" --trials 1 --iterations 1 \
    --only pendulum-uniform --extra '--seed=7  --label=*' > "$work/globs-out.txt" 2>&1 ||
    fail "the run with --extra failed: $(cat "$work/globs-out.txt")"
  grep -qx -- '--seed=7' "$work/args.txt" && grep -qx -- '--label=\*' "$work/args.txt" ||
    fail "--extra's flags did not arrive as given: $(cat "$work/args.txt")"
  # Names on two lines are two names (before, the check read the first line only and then no
  # experiment matched: nothing ran, exit 0).
  bash "$source_dir/deploy/run-experiments.sh" --skip-build --build "$work/build" \
    --results "$work/lines" --trials 1 --iterations 1 --only $'pendulum-uniform\npendulum-down' \
    > "$work/lines-out.txt" 2>&1 || fail "the run with two lines failed: $(cat "$work/lines-out.txt")"
  [[ -f "$work/lines/pendulum-uniform.csv" && -f "$work/lines/pendulum-down.csv" ]] ||
    fail "--only on two lines did not run both: $(ls "$work/lines")"
)
echo "run-experiments.sh passes --only and --extra without expanding globs: ok"

# A TERM or HUP to the script alone stops it at once, with the experiment it runs, and exits
# 128 + the signal's number (before, the experiment ran on as an orphan; and the exit was 130,
# Ctrl-C's, for either). INT cannot be sent this way: a background job starts with INT ignored.
stop_with() {
  local signal="$1" expected="$2"
  rm -f "$work/fake.pid"
  FAKE_PIDFILE="$work/fake.pid" bash "$source_dir/deploy/run-experiments.sh" --skip-build \
    --build "$work/build" --results "$work/term-$signal" --trials 1 --iterations 1 \
    --only pendulum-uniform > "$work/term-out.txt" 2>&1 &
  local script=$!
  for _ in $(seq 1 300); do [[ -s "$work/fake.pid" ]] && break; sleep 0.1; done
  [[ -s "$work/fake.pid" ]] || fail "the experiment never started: $(cat "$work/term-out.txt")"
  local experiment
  experiment="$(cat "$work/fake.pid")"
  kill -0 "$experiment" 2>/dev/null || fail "no experiment process to stop (the check could not fail)"
  kill "-$signal" "$script"
  for _ in $(seq 1 300); do kill -0 "$script" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$script" 2>/dev/null; then
    kill -KILL "$script"; kill -KILL "$experiment" 2>/dev/null
    fail "run-experiments.sh still running 30 s after $signal"
  fi
  set +e
  wait "$script"
  local status=$?
  set -e
  for _ in $(seq 1 50); do kill -0 "$experiment" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$experiment" 2>/dev/null; then
    kill -KILL "$experiment"
    fail "the experiment still runs after the script ended ($signal)"
  fi
  [[ $status -eq $expected ]] || fail "exit $status after $signal, expected $expected"
  grep -q "interrupted; stopping pendulum-uniform" "$work/term-out.txt" ||
    fail "no interruption message after $signal: $(cat "$work/term-out.txt")"
  echo "run-experiments.sh stops its experiment on $signal with exit $expected: ok"
}
stop_with TERM 143
stop_with HUP 129
