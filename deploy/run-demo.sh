#!/usr/bin/env bash
# The NP-REPS demo, end to end on this machine: installs and builds (deploy/setup.sh), starts
# reps-server on loopback with a temporary data directory, creates the pendulum swing-up
# experiment (deploy/experiments/pendulum-demo.textproto) with reps-cli, runs 4 simulator workers
# (reps-sim --workers=4 --rate_hz=0) until the learner has done 20 iterations, prints the
# learning curve, writes reps-demo/learning_curve.png, evaluates whether the final policy's
# mean swings the pendulum up from hanging, and stops everything it started (also on Ctrl-C).
#
#   bash deploy/run-demo.sh                     # everything (as root or with sudo for apt)
#   REPS_SKIP_APT=1 bash deploy/run-demo.sh     # machine already has the packages
#   bash deploy/run-demo.sh --skip-setup        # binaries already built in build/
#
# Options:
#   --iterations N   learner updates to wait for (default 20)
#   --workers N      simulator worker threads (default 4)
#   --out DIR        output folder (default: reps-demo/ in the repository)
#   --max-seconds S  give up on the learning phase after S seconds (default 780, so the whole
#                    demo stays within 15 minutes on a 2-core machine)
#   --skip-setup     do not run deploy/setup.sh (use the binaries in build/ or $REPS_BUILD_DIR)
#   --config FILE    the pendulum experiment config (default deploy/experiments/pendulum-demo.textproto:
#                    V's bandwidths fixed, the rest searched; deploy/experiments/pendulum.textproto
#                    searches everything and swings up less reliably, see the README;
#                    pendulum-exact-dual.textproto searches everything with the dual on exact
#                    kernels). Any experiment name: the workers are told --env=pendulum.
#   --init NAME      the workers' start distribution: uniform (default) | down (for
#                    pendulum-down.textproto); the verdict is always from hanging
# Output: DIR/learning_curve.png (redrawn after every update while it runs),
# DIR/learning_curve.csv, DIR/server.log, DIR/sim.log, DIR/watch.log, DIR/evaluation.txt.
# Exit status 0 when the run completed (whatever the verdict), 1 otherwise; 130, 143 or 129
# when stopped by INT (Ctrl-C), TERM or HUP, after stopping what it started.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${REPS_BUILD_DIR:-$here/build}"
iterations=20
workers=4
out="$here/reps-demo"
max_seconds=780
skip_setup=0
config="$here/deploy/experiments/pendulum-demo.textproto"
init=uniform
# The value of option $1 (the next argument); a missing one is a usage error, not bash's
# "$2: unbound variable".
value() {
  if [[ $# -lt 2 || -z "$2" || "$2" == --* ]]; then
    echo "run-demo.sh: $1 needs a value (try --help)" >&2
    exit 2
  fi
  printf '%s' "$2"
}
while [[ $# -gt 0 ]]; do
  case "$1" in
    --iterations) iterations="$(value "$@")"; shift 2 ;;
    --workers) workers="$(value "$@")"; shift 2 ;;
    --out) out="$(value "$@")"; shift 2 ;;
    --max-seconds) max_seconds="$(value "$@")"; shift 2 ;;
    --skip-setup) skip_setup=1; shift ;;
    --config) config="$(value "$@")"; shift 2 ;;
    --init) init="$(value "$@")"; shift 2 ;;
    -h|--help) sed -n '2,30p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "run-demo.sh: unknown option '$1' (try --help)" >&2; exit 2 ;;
  esac
done

# Whole numbers >= 1: the binaries read 0 as "no limit" (before, --iterations 0 ran the workers
# for the whole --max-seconds and --max-seconds 0 had no time limit at all).
for pair in "iterations:$iterations" "workers:$workers" "max-seconds:$max_seconds"; do
  if [[ ! "${pair#*:}" =~ ^[1-9][0-9]*$ ]]; then
    echo "run-demo.sh: --${pair%%:*} '${pair#*:}' is not a whole number >= 1" >&2
    exit 2
  fi
done
if [[ "$init" != uniform && "$init" != down ]]; then
  echo "run-demo.sh: --init '$init' is not valid; valid: uniform, down" >&2
  exit 2
fi
if [[ ! -f "$config" ]]; then
  echo "run-demo.sh: --config '$config' does not exist" >&2
  exit 2
fi
# The first `name:` line, indented or not, its value in double or single quotes (before, only
# an unindented name: "..." was found, so valid configs were refused).
experiment="$(sed -n "s/^[[:space:]]*name[[:space:]]*:[[:space:]]*[\"']\([^\"']*\)[\"'].*/\1/p" \
  "$config" | head -n 1)"
if [[ -z "$experiment" ]]; then
  echo "run-demo.sh: --config '$config' has no name: \"...\" line" >&2
  exit 2
fi
# The output folder is made before the set-up, so a path that cannot be written fails at once
# (before, only after the packages and the build).
if ! mkdir -p "$out" 2>/dev/null || [[ ! -w "$out" ]]; then
  echo "run-demo.sh: --out '$out' cannot be created or written" >&2
  exit 2
fi

start=$SECONDS
say() { printf '\n=== [%3ds] %s\n' $((SECONDS - start)) "$*"; }

# --- Everything started below is recorded here and stopped on exit, Ctrl-C, TERM or HUP. ---
source "$here/deploy/process-groups.sh"  # stop_group, trap_signals
pgids=()
tmp=""
cleanup() {
  local status=$?
  trap - EXIT INT TERM HUP
  # Newest first: the workers upload what they hold before the server stops (up to 15 s each
  # for a graceful stop, then SIGKILL).
  local i
  for ((i = ${#pgids[@]} - 1; i >= 0; i--)); do stop_group "${pgids[$i]}" 15; done
  if [[ -n "$tmp" ]]; then rm -rf "$tmp"; fi
  exit "$status"
}
trap cleanup EXIT
# shellcheck disable=SC2317  # called from the signal traps
interrupted() { echo; echo "run-demo.sh: interrupted; stopping what it started"; }
trap_signals interrupted

# start_bg LOG CMD...: runs CMD in its own process group (setsid), output to LOG; sets $bg_pid.
start_bg() {
  local log="$1"; shift
  setsid "$@" >"$log" 2>&1 < /dev/null &
  bg_pid=$!
  pgids+=("$bg_pid")
}

if [[ $skip_setup -eq 0 ]]; then
  say "setup: packages and build (deploy/setup.sh)"
  REPS_BUILD_DIR="$build" "$here/deploy/setup.sh"
fi
server_bin="$build/server/reps-server"
cli="$build/client/reps-cli"
sim="$build/sim/reps-sim"
for b in "$server_bin" "$cli" "$sim"; do
  if [[ ! -x "$b" ]]; then
    echo "run-demo.sh: $b is missing; run without --skip-setup (or build first)" >&2
    exit 1
  fi
done

mkdir -p "$out"
rm -f "$out/learning_curve.png" "$out/learning_curve.csv" "$out/evaluation.txt"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/reps-demo.XXXXXX")"

say "starting reps-server on loopback (data in $tmp/data)"
start_bg "$out/server.log" "$server_bin" --listen=127.0.0.1:0 --data_dir="$tmp/data" \
  --port_file="$tmp/port" --metrics_port=0
server_pid=$bg_pid
for _ in $(seq 1 600); do
  [[ -s "$tmp/port" ]] && break
  if ! kill -0 "$server_pid" 2>/dev/null; then
    echo "run-demo.sh: reps-server exited at start; its log:" >&2
    cat "$out/server.log" >&2
    exit 1
  fi
  sleep 0.1
done
address="$(sed -n 's/^grpc=//p' "$tmp/port")"
metrics="$(sed -n 's/^metrics=//p' "$tmp/port")"
if [[ -z "$address" ]]; then
  echo "run-demo.sh: reps-server did not report its port within 60 s" >&2
  exit 1
fi
echo "reps-server listening on $address (metrics: http://127.0.0.1:$metrics/metrics)"
head -n 1 "$out/server.log"

say "creating the pendulum experiment (reps-cli experiments create)"
"$cli" --server="$address" experiments create --config="$config"

say "running $workers simulator workers until iteration $iterations (progress: a line per learner update from reps-cli watch, the workers' every 10 s from reps-sim)"
learn_start=$SECONDS
# reps-sim and reps-cli watch run in their own process groups like the server (the traps stop
# them cleanly); their output is shown by tail. The watch redraws the curve's PNG after every
# update, so it can be opened while the demo runs. `wait` lets INT/TERM traps run at once.
start_bg "$out/watch.log" "$cli" --server="$address" watch --experiment="$experiment" \
  --until_iteration="$iterations" --plot="$out/learning_curve.png"
watch_pid=$bg_pid
# --seed=1: the workers' seed the README's tally of demo runs was measured with (reps-sim's
# default is a fresh seed per run); the runs still differ in timing, so in data.
start_bg "$out/sim.log" "$sim" --server="$address" --experiment="$experiment" --env=pendulum \
  --init="$init" --workers="$workers" --rate_hz=0 --until_iteration="$iterations" \
  --max_seconds="$max_seconds" --progress_seconds=10 --seed=1
sim_pid=$bg_pid
tail -q -n +1 -f --pid="$sim_pid" "$out/watch.log" "$out/sim.log" &
tail_pid=$!
set +e
wait "$sim_pid"
sim_status=$?
wait "$tail_pid"
set -e
# The watch ends by itself at the last iteration; if the workers stopped short (--max-seconds),
# it is told to stop. Its lines after the workers' last one:
for _ in $(seq 1 50); do kill -0 "$watch_pid" 2>/dev/null || break; sleep 0.1; done
stop_group "$watch_pid" 5
learn_seconds=$((SECONDS - learn_start))
if [[ $sim_status -ne 0 ]]; then
  echo "run-demo.sh: reps-sim exited with status $sim_status" >&2
fi

# The workers stop at the target iteration, but updates whose roll-outs were already in may still
# run: wait (up to 2 minutes) until the learner is idle, so that the curve and the verdict are for
# its newest policy (before, the evaluation could catch the version before the last).
for _ in $(seq 1 600); do
  pending="$("$cli" --server="$address" status --experiment="$experiment" 2>/dev/null |
    sed -n 's/.* \([0-9]*\) more until the next update\(.*\)$/\1|\2/p' | head -n 1)"
  if [[ -n "$pending" && "${pending%%|*}" != 0 && "${pending#*|}" != *"update is running"* ]]; then
    break
  fi
  sleep 0.2
done

say "learning curve (reps-cli curve)"
"$cli" --server="$address" curve --experiment="$experiment" --plot="$out/learning_curve.png"
"$cli" --server="$address" curve --experiment="$experiment" --format=csv > "$out/learning_curve.csv"

say "evaluating the final policy's mean from hanging at rest (reps-sim --evaluate)"
"$sim" --server="$address" --experiment="$experiment" --env=pendulum --evaluate |
  tee "$out/evaluation.txt"

iter_done=$(($(wc -l < "$out/learning_curve.csv") - 1))
rollouts="$("$cli" --server="$address" status --experiment="$experiment" |
  sed -n 's/.*roll-outs: \([0-9]*\) stored.*/\1/p' | head -n 1)"
first_reward="$(sed -n '2p' "$out/learning_curve.csv" | cut -d, -f5)"
last_reward="$(tail -n 1 "$out/learning_curve.csv" | cut -d, -f5)"
verdict="$(sed -n 's/^ *swing-up: //p' "$out/evaluation.txt")"
final_angle="$(sed -n 's/.*after [0-9.]* s: \([0-9.]*\) rad from upright.*/\1/p' "$out/evaluation.txt")"
noisy="$(sed -n 's/.*upright: \([0-9]* of [0-9]*\)$/\1/p' "$out/evaluation.txt")"

say "stopping reps-server"
stop_group "$server_pid" 30

total=$((SECONDS - start))
# Learning that stopped short of the target (--max-seconds, a worker error) is a failed run
# (before, reps-sim exited 0 at --max_seconds and so did the demo, without a word).
short=0
if [[ ! "${iter_done:-0}" =~ ^[0-9]+$ || ${iter_done:-0} -lt $iterations ]]; then
  short=1
fi
echo
echo "================ NP-REPS demo summary ================"
printf 'iterations completed:     %s (target %s; learning phase %dm%02ds; whole demo %dm%02ds)\n' \
  "${iter_done:-?}" "$iterations" $((learn_seconds / 60)) $((learn_seconds % 60)) \
  $((total / 60)) $((total % 60))
printf 'roll-outs stored:         %s\n' "${rollouts:-?}"
printf 'training reward per step: %s at iteration 1 -> %s at the last iteration\n' \
  "${first_reward:-?}" "${last_reward:-?}"
printf 'final angle from upright: %s rad after 10 s from hanging (mean policy, no noise)\n' \
  "${final_angle:-?}"
printf 'with control noise:       %s episodes from hanging end within 0.3 rad of upright\n' \
  "${noisy:-?}"
printf 'swing-up:                 %s\n' "${verdict:-unknown}"
printf 'learning curve:           %s\n' "$out/learning_curve.png"
echo "======================================================"
if [[ $short -eq 1 ]]; then
  echo "run-demo.sh: learning stopped at iteration ${iter_done:-?} of $iterations" \
    "(--max-seconds $max_seconds reached, or the workers stopped; see $out/sim.log)" >&2
fi
[[ $sim_status -eq 0 && $short -eq 0 && -s "$out/learning_curve.png" ]]
