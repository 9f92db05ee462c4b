#!/usr/bin/env bash
# The long learning experiments of issue 3 (paper Secs. 3.4-3.6), one after another (they
# are CPU-heavy; never run two at once on a small machine). Writes per experiment a CSV, a
# learning-curve PNG (mean +- 2 s.e. over trials), a log with every progress line, and for the
# pendulum the Fig. 3 policy plot (for reaching and the puddle world their policy plots); plus
# the Fig. 2b plot of eps in {0.05, 0.5, 5} and the Fig. 2a plot of the REPS baselines. Prints
# how long each experiment took.
#
#   deploy/run-experiments.sh                       # everything: 10 trials x 20 iterations
#   deploy/run-experiments.sh --trials 2 --iterations 3 --only pendulum-uniform   # smoke run,
#                                                   # into build/scratch/run-experiments/
#
# Options:
#   --results DIR      output folder (default: results/ in the repository for the full protocol,
#                      that is every experiment with the default trials and iterations and no
#                      --extra; any other run defaults to build/scratch/run-experiments/, ignored
#                      by git and emptied at the start of such a run, so that a smoke run never
#                      overwrites the committed results; name the repository's results/ with
#                      --results to write into them, as when rerunning one row of the table)
#   --trials N         trials per experiment (default 10)
#   --iterations K     iterations per trial (default 20; the puddle-paper run uses 15)
#   --only A,B         run only these experiments (names below)
#   --build DIR        build folder holding sim/reps-experiment (default: build/, or
#                      $REPS_BUILD_DIR); the target is (re)built there with -j2 first
#   --skip-build       use the build folder's reps-experiment as it is (no cmake)
#   --extra "FLAGS"    extra flags passed to every reps-experiment run
# Experiments, in order: pendulum-uniform pendulum-down pendulum-eps0.05 pendulum-eps5
#   pendulum-samples (the sample-based model, a baseline of Fig. 2a) pendulum-grid (REPS with
#   a fixed 10 x 10 (x 10) RBF grid, Fig. 2a's other REPS baseline) pendulum-exact (exact
#   kernels, no random features; about 20 min) reaching reaching-samples (the sample-based
#   model of Sec. 3.4 / Fig. 1) puddle
#   puddle-paper (Sec. 3.6: 20 roll-outs per iteration, window 60, 15 iterations)
# Exit status: 0 when every experiment completed, 1 when one failed (the others still run), 2 for
# a bad option; 130, 143 or 129 when stopped by INT (Ctrl-C), TERM or HUP, with its experiment.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
results=""
trials=10
iterations=20
only=""
build="${REPS_BUILD_DIR:-$here/build}"
skip_build=0
extra=""
# The value of option $1 (the next argument); a missing or empty one is a usage error, not
# bash's "$2: unbound variable". --extra's value is flags, so it may start with --.
value() {
  if [[ $# -lt 2 || -z "$2" || ( "$2" == --* && "$1" != --extra ) ]]; then
    echo "run-experiments.sh: $1 needs a value (try --help)" >&2
    exit 2
  fi
  printf '%s' "$2"
}
while [[ $# -gt 0 ]]; do
  case "$1" in
    --results) results="$(value "$@")"; shift 2 ;;
    --trials) trials="$(value "$@")"; shift 2 ;;
    --iterations) iterations="$(value "$@")"; shift 2 ;;
    --only) only="$(value "$@")"; shift 2 ;;
    --build) build="$(value "$@")"; shift 2 ;;
    --skip-build) skip_build=1; shift ;;
    --extra) extra="$(value "$@")"; shift 2 ;;
    -h|--help) sed -n '2,34p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "run-experiments.sh: unknown option '$1' (try --help)" >&2; exit 2 ;;
  esac
done

all="pendulum-uniform pendulum-down pendulum-eps0.05 pendulum-eps5 pendulum-samples"
all="$all pendulum-grid pendulum-exact reaching reaching-samples puddle puddle-paper"
for option in trials:"$trials" iterations:"$iterations"; do
  if ! [[ "${option#*:}" =~ ^[1-9][0-9]*$ ]]; then
    echo "run-experiments.sh: --${option%%:*}: '${option#*:}' is not a positive integer" >&2
    exit 2
  fi
done
if [[ "$only" == ,* || "$only" == *, || "$only" == *,,* ]]; then
  echo "run-experiments.sh: --only: empty entry in '$only' (a comma-separated list)" >&2
  exit 2
fi
selected="${only//,/ }"
selected="${selected:-$all}"
# Split on blanks and newlines without expanding globs (before, `--only '*'` or `--extra --x=*`
# expanded to the current folder's file names); read -d '' reads past the first line.
read -r -d '' -a selected_names <<< "$selected" || true
read -r -d '' -a extra_flags <<< "$extra" || true
selected="${selected_names[*]}"  # as run() below matches it: one blank between names
for name in "${selected_names[@]}"; do
  if [[ " $all " != *" $name "* ]]; then
    echo "run-experiments.sh: --only: unknown experiment '$name'; valid: $all" >&2
    exit 2
  fi
done

# The full protocol (every experiment, 10 x 20, no extra flags) writes results/; any other run,
# unless --results says where, a scratch folder git ignores, started afresh.
sorted() { tr ' ' '\n' <<< "$1" | sed '/^$/d' | sort -u | tr '\n' ' '; }
scratch=""
if [[ -z "$results" ]]; then
  if [[ $trials -eq 10 && $iterations -eq 20 && -z "$extra" &&
        "$(sorted "$selected")" == "$(sorted "$all")" ]]; then
    results="$here/results"
  else
    scratch="$here/build/scratch/run-experiments"
    results="$scratch"
  fi
fi

if [[ $skip_build -eq 0 ]]; then
  if [[ ! -f "$build/CMakeCache.txt" ]]; then
    cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=Release
  fi
  cmake --build "$build" -j2 --target reps-experiment >/dev/null
fi
bin="$build/sim/reps-experiment"
if [[ ! -x "$bin" ]]; then
  echo "run-experiments.sh: $bin is missing; build it (or drop --skip-build)" >&2
  exit 1
fi
bin="$(realpath "$bin")"  # the combined plots run it from inside the results folder
if [[ -n "$scratch" ]]; then
  rm -rf "$scratch"
  echo "run-experiments.sh: not the full protocol (--trials $trials --iterations $iterations," \
    "${only:+--only $only, }${extra:+--extra \"$extra\", }no --results): writing to the scratch" \
    "folder $scratch (git-ignored, emptied each such run), not results/"
fi
mkdir -p "$results"
common=(--trials="$trials" --iterations="$iterations")

# Each experiment runs in its own process group (in_group) and the script waits for it: a TERM or
# HUP sent to the script alone (`kill PID`, a job runner's cancel) stops it at once, with its
# experiment (before, the experiment ran on as an orphan, writing into the results folder; only
# Ctrl-C, which reaches the whole group, stopped it).
source "$here/deploy/process-groups.sh"
current=""
stop_child() {
  if [[ -n "$child_pgid" ]]; then stop_group "$child_pgid" 10; child_pgid=""; fi
}
trap stop_child EXIT
# shellcheck disable=SC2317  # called from the signal traps
interrupted() { echo; echo "run-experiments.sh: interrupted; stopping ${current:-the run}" >&2; }
trap_signals interrupted

# run NAME FLAGS...: one experiment, its progress on stdout and in NAME.log.
run() {
  local name="$1"; shift
  [[ " $selected " == *" $name "* ]] || return 0
  echo "=== $name: $* ${common[*]} $extra ($(date '+%F %T'))"
  local start=$SECONDS
  current="$name"
  local status=0
  REPS_RUN_LOG="$results/$name.log" in_group bash -c \
    'set -o pipefail; "$@" 2>&1 | tee "$REPS_RUN_LOG"' run-experiment \
    "$bin" "$@" "${common[@]}" "${extra_flags[@]}" --csv="$results/$name.csv" --plot="$results/$name.png" ||
    status=$?
  current=""
  local took=$((SECONDS - start))
  local verdict="done"
  if [[ $status -ne 0 ]]; then verdict="FAILED (exit $status)"; failures+=("$name"); fi
  printf '=== %s: %s after %dm%02ds\n' "$name" "$verdict" $((took / 60)) $((took % 60)) |
    tee -a "$results/timings.txt"
}
failures=()

run pendulum-uniform --env=pendulum --init=uniform --epsilon=0.5 \
  --plot_policy="$results/pendulum-uniform-policy.png"
run pendulum-down --env=pendulum --init=down --epsilon=0.5 \
  --plot_policy="$results/pendulum-down-policy.png"
run pendulum-eps0.05 --env=pendulum --init=uniform --epsilon=0.05
run pendulum-eps5 --env=pendulum --init=uniform --epsilon=5
run pendulum-samples --env=pendulum --init=uniform --transition_model=samples \
  --plot_policy="$results/pendulum-samples-policy.png"
run pendulum-grid --env=pendulum --init=uniform --method=rbf-grid --grid_points=10 \
  --plot_policy="$results/pendulum-grid-policy.png"
run pendulum-exact --env=pendulum --init=uniform --method=exact \
  --plot_policy="$results/pendulum-exact-policy.png"
run reaching --env=reaching --plot_policy="$results/reaching-policy.png"
run reaching-samples --env=reaching --transition_model=samples
run puddle --env=puddle --plot_policy="$results/puddle-policy.png"
if [[ " $selected " == *" puddle-paper "* ]]; then
  saved=("${common[@]}")
  common=(--trials="$trials" --iterations="$((iterations < 15 ? iterations : 15))")
  run puddle-paper --env=puddle --initial_rollouts=60 --rollouts_per_iteration=20 \
    --window_rollouts=60 --plot_policy="$results/puddle-paper-policy.png"
  common=("${saved[@]}")
fi

# plot_together OUT TITLE NAME:LABEL...: one plot of the named experiments' curves, from
# whichever of their CSVs exist (at least two; a CSV left by an earlier run into the same
# folder counts, as when one row is rerun into results/). An experiment that failed in this
# run is left out: its CSV holds only the iterations before the failure (before 2026-12-25 it
# was drawn as if complete).
plot_together() {
  local out="$1" title="$2"; shift 2
  local csvs=() labels=() pair file name
  for pair in "$@"; do
    name="${pair%%:*}"
    file="$results/$name.csv"
    if [[ " ${failures[*]} " == *" $name "* ]]; then
      echo "=== $out: leaving out $name (it failed in this run; its CSV is partial)" >&2
      continue
    fi
    if [[ -f "$file" ]]; then csvs+=("$name.csv"); labels+=("${pair#*:}"); fi
  done
  # From inside the results folder, by file name: --csv_in splits at commas, which a folder's
  # path may have (before, such a folder ended the script after every run, with no plots).
  if [[ ${#csvs[@]} -ge 2 ]]; then
    (cd "$results" && IFS=, && "$bin" --csv_in="${csvs[*]}" --labels="${labels[*]}" \
       --title="$title" --plot="$out")
  fi
}
# Fig. 2b: the three KL bounds.
plot_together pendulum-epsilon.png "Pendulum (uniform starts): KL bounds, mean +- 2 s.e." \
  "pendulum-eps0.05:eps 0.05" "pendulum-uniform:eps 0.5" "pendulum-eps5:eps 5"
# Fig. 2a: NP-REPS against the REPS baselines (and exact kernels).
plot_together pendulum-baselines.png \
  "Pendulum (uniform starts): Fig. 2a's baselines, mean +- 2 s.e." \
  "pendulum-uniform:NP-REPS (rff 500)" "pendulum-samples:sample-based model" \
  "pendulum-grid:fixed RBF grid 10x10(x10)" "pendulum-exact:exact kernels"
if [[ -n "$scratch" ]]; then
  echo "results in $results (scratch, not the committed results/; --results DIR to keep them)"
else
  echo "results in $results"
fi
if [[ ${#failures[@]} -gt 0 ]]; then
  echo "failed: ${failures[*]}" >&2
  exit 1
fi
