#!/usr/bin/env bash
# Issue 5's acceptance protocol for the robot bridge, through the service, on this machine: per
# observation (vision: the 601 camera numbers; joints: theta, theta_dot, previous torque) and
# seed, a fresh reps-server (loopback, temporary data directory) with the committed experiment
# config, reps-robot-bridge --robot=sim --camera=sim --lockstep learning until the learner has
# done ITERATIONS updates (30 initial + 10 roll-outs per update), then an evaluation of the
# newest policy's mean on 20 roll-outs with a fixed seed (nothing uploaded) against the issue's
# criterion: at least half end within 0.3 rad of upright for their last 10 steps, and the same 20
# roll-outs with actions sampled from the policy (its noise, as in learning). Writes per run
# the learning curve (CSV, PNG), the Fig. 8a phase plot of the last 10 learning roll-outs from
# the server's store, and the logs; prints one summary line per run and a table at the end.
# Runs one after another (each is CPU-heavy).
#
#   bash deploy/run-robot.sh                          # vision and joints, seeds 1 2 3
#   bash deploy/run-robot.sh --only joints --seeds 1  # one run (about 2-3 min here), into
#                                                     # build/scratch/run-robot/
#
# Options:
#   --results DIR      output folder (default: results/robot/service in the repository for the
#                      full protocol, that is both observations, seeds 1,2,3 and the default
#                      iterations, safety and evaluation seed; any other run defaults to
#                      build/scratch/run-robot/, ignored by git and emptied at the start of such
#                      a run, so that it never overwrites the committed results)
#   --seeds A,B        bridge seeds (exploration noise, camera timing and noise; default 1,2,3)
#   --only A,B         observations to run: vision, joints (default both)
#   --iterations K     learner updates before the evaluation (default 15)
#   --safety NAME      the bridge's joint-limit feedback: paper, sim-tuned, sim-envelope, servo
#                      (default servo, App. C in the simulated drive's 1 ms loop, under which
#                      the swing-up exists and survives the frame timing; see
#                      robot_bridge/README.md)
#   --eval-seed S      the evaluation's seed (default 1000; never used for learning)
#   --build DIR        build folder with the binaries (default build/ or $REPS_BUILD_DIR; the
#                      three targets are (re)built there with -j2 first)
#   --skip-build       use the binaries in the build folder as they are (the test suite does)
# Exit status: 0 when every run completed (whatever the verdicts), 1 otherwise; 130, 143 or 129
# when stopped by INT (Ctrl-C), TERM or HUP, after stopping the bridge and the server.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
results=""
seeds="1,2,3"
only="vision,joints"
iterations=15
safety="servo"
eval_seed=1000
build="${REPS_BUILD_DIR:-$here/build}"
skip_build=0
# The value of option $1 (the next argument); a missing or empty one is a usage error, not
# bash's "$2: unbound variable".
value() {
  if [[ $# -lt 2 || -z "$2" || "$2" == --* ]]; then
    echo "run-robot.sh: $1 needs a value (try --help)" >&2
    exit 2
  fi
  printf '%s' "$2"
}
while [[ $# -gt 0 ]]; do
  case "$1" in
    --results) results="$(value "$@")"; shift 2 ;;
    --seeds) seeds="$(value "$@")"; shift 2 ;;
    --only) only="$(value "$@")"; shift 2 ;;
    --iterations) iterations="$(value "$@")"; shift 2 ;;
    --safety) safety="$(value "$@")"; shift 2 ;;
    --eval-seed) eval_seed="$(value "$@")"; shift 2 ;;
    --build) build="$(value "$@")"; shift 2 ;;
    --skip-build) skip_build=1; shift ;;
    -h|--help) sed -n '2,36p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "run-robot.sh: unknown option '$1' (try --help)" >&2; exit 2 ;;
  esac
done
for option in only:"$only" seeds:"$seeds"; do
  list="${option#*:}"
  if [[ "$list" == ,* || "$list" == *, || "$list" == *,,* ]]; then
    echo "run-robot.sh: --${option%%:*}: empty entry in '$list' (a comma-separated list)" >&2
    exit 2
  fi
done
for o in ${only//,/ }; do
  if [[ "$o" != vision && "$o" != joints ]]; then
    echo "run-robot.sh: --only: unknown observation '$o'; valid: vision, joints" >&2
    exit 2
  fi
done
for s in ${seeds//,/ }; do
  if ! [[ "$s" =~ ^[0-9]+$ ]]; then
    echo "run-robot.sh: --seeds: '$s' is not a non-negative integer" >&2
    exit 2
  fi
done
# A repeated entry would run twice into the same files (and --seeds 1,2,3,3 counted as the full
# protocol, whose check compares the sorted unique lists).
for option in only:"$only" seeds:"$seeds"; do
  list="${option#*:}"
  repeated="$(tr ',' '\n' <<< "$list" | sort | uniq -d | head -n 1)"
  if [[ -n "$repeated" ]]; then
    echo "run-robot.sh: --${option%%:*}: '$repeated' is listed twice in '$list'" >&2
    exit 2
  fi
done
case "$safety" in
  paper|sim-tuned|sim-envelope|servo) ;;
  *) echo "run-robot.sh: --safety: unknown preset '$safety'; valid: paper, sim-tuned, sim-envelope, servo" >&2
     exit 2 ;;
esac
if ! [[ "$eval_seed" =~ ^[0-9]+$ ]]; then
  echo "run-robot.sh: --eval-seed: '$eval_seed' is not a non-negative integer" >&2
  exit 2
fi
if ! [[ "$iterations" =~ ^[1-9][0-9]*$ ]]; then
  echo "run-robot.sh: --iterations: '$iterations' is not a positive integer" >&2
  exit 2
fi

# The full protocol (both observations, seeds 1-3, the default settings) writes
# results/robot/service; any other run, unless --results says where, a scratch folder git
# ignores, started afresh.
sorted() { tr ',' '\n' <<< "$1" | sed '/^$/d' | sort -u | tr '\n' ' '; }
scratch=""
if [[ -z "$results" ]]; then
  if [[ "$(sorted "$only")" == "$(sorted vision,joints)" &&
        "$(sorted "$seeds")" == "$(sorted 1,2,3)" && "$iterations" == 15 &&
        "$safety" == servo && "$eval_seed" == 1000 ]]; then
    results="$here/results/robot/service"
  else
    scratch="$here/build/scratch/run-robot"
    results="$scratch"
  fi
fi

if [[ $skip_build -eq 0 ]]; then
  if [[ ! -f "$build/CMakeCache.txt" ]]; then
    cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=Release
  fi
  cmake --build "$build" -j2 --target reps-server reps-robot-bridge reps-cli >/dev/null
fi
server_bin="$build/server/reps-server"
bridge="$build/robot_bridge/reps-robot-bridge"
cli="$build/client/reps-cli"
for b in "$server_bin" "$bridge" "$cli"; do
  if [[ ! -x "$b" ]]; then
    echo "run-robot.sh: $b is missing; build it (or drop --skip-build)" >&2
    exit 1
  fi
done
if [[ -n "$scratch" ]]; then
  rm -rf "$scratch"
  echo "run-robot.sh: not the full protocol (--only $only --seeds $seeds --iterations $iterations" \
    "--safety $safety --eval-seed $eval_seed, no --results): writing to the scratch folder" \
    "$scratch (git-ignored, emptied each such run), not results/robot/service"
fi
mkdir -p "$results"

# stop_group, in_group (which sets child_pgid) and trap_signals.
source "$here/deploy/process-groups.sh"
server_pid=""
tmp=""
stop_server() {
  if [[ -n "$child_pgid" ]]; then stop_group "$child_pgid" 15; child_pgid=""; fi
  if [[ -n "$server_pid" ]]; then stop_group "$server_pid" 30; server_pid=""; fi
  if [[ -n "$tmp" ]]; then rm -rf "$tmp"; tmp=""; fi
}
trap stop_server EXIT
# shellcheck disable=SC2317  # called from the signal traps
interrupted() { echo; echo "run-robot.sh: interrupted; stopping the bridge and the server"; }
trap_signals interrupted

summary=()
failed=0
start=$SECONDS
for obs in ${only//,/ }; do
  experiment="robot-$obs"
  config="$here/deploy/experiments/$experiment.textproto"
  for seed in ${seeds//,/ }; do
    name="$obs-seed$seed"
    run_start=$SECONDS
    printf '\n=== [%4ds] %s: %s, --safety=%s, seed %s, %s updates\n' \
      $((SECONDS - start)) "$name" "$experiment" "$safety" "$seed" "$iterations"
    tmp="$(mktemp -d "${TMPDIR:-/tmp}/reps-robot.XXXXXX")"
    setsid "$server_bin" --listen=127.0.0.1:0 --data_dir="$tmp/data" --port_file="$tmp/port" \
      --metrics_port=-1 --experiments="$config" >"$results/$name-server.log" 2>&1 </dev/null &
    server_pid=$!
    for _ in $(seq 1 600); do
      [[ -s "$tmp/port" ]] && break
      kill -0 "$server_pid" 2>/dev/null || break
      sleep 0.1
    done
    address="$(sed -n 's/^grpc=//p' "$tmp/port" 2>/dev/null || true)"
    if [[ -z "$address" ]]; then
      echo "run-robot.sh: reps-server did not start; its log:" >&2
      cat "$results/$name-server.log" >&2
      stop_server
      failed=1
      summary+=("$name: server did not start")
      continue
    fi
    common=(--server="$address" --experiment="$experiment" --observation="$obs" --robot=sim
            --camera=sim --lockstep --safety="$safety")
    set +e
    # The learning run in its own process group, its log shown as it grows (one roll-out line
    # per learner iteration) by a tail that ends with it.
    : >"$results/$name-learn.log"
    setsid "$bridge" "${common[@]}" --seed="$seed" --until_iteration="$iterations" \
      --buffer_dir="$tmp/buffer" >>"$results/$name-learn.log" 2>&1 </dev/null &
    child_pgid=$!
    tail -n +1 -f --pid="$child_pgid" "$results/$name-learn.log" |
      awk '/^\[ *[0-9.]+s\] roll-out / {   # one roll-out line per learner iteration
             if (match($0, /iteration [0-9]+/) && substr($0, RSTART, RLENGTH) != last) {
               last = substr($0, RSTART, RLENGTH); print; fflush()
             }
             next
           }
           { print; fflush() }' &
    shown_pid=$!
    wait "$child_pgid"
    learn_status=$?
    child_pgid=""
    wait "$shown_pid"
    in_group "$bridge" "${common[@]}" --seed="$eval_seed" --evaluate=20 \
      --buffer_dir="$tmp/eval-buffer" >"$results/$name-eval.log" 2>&1 </dev/null
    eval_status=$?
    # The same 20 roll-outs with the policy's own noise (as learning runs it), for the record.
    in_group "$bridge" "${common[@]}" --seed="$eval_seed" --evaluate=20 --eval_action=sample \
      --buffer_dir="$tmp/eval-sample-buffer" >"$results/$name-eval-sampled.log" 2>&1 </dev/null
    sampled_status=$?
    "$cli" --server="$address" curve --experiment="$experiment" --format=csv \
      >"$results/$name-curve.csv"
    "$cli" --server="$address" curve --experiment="$experiment" --plot="$results/$name-curve.png" \
      >/dev/null
    "$cli" --server="$address" rollouts phase-plot --experiment="$experiment" --newest=10 \
      --plot="$results/$name-phase.png" >/dev/null
    set -e
    stop_server
    verdict="$(sed -n 's/^reps-robot-bridge: evaluation of .*: \(.*\) (criterion.*/\1/p' \
      "$results/$name-eval.log" | tail -n 1)"
    # (an incomplete evaluation prints "... incomplete: k of N roll-outs scored ... -> no verdict":
    # reported as such, not as a score)
    sampled="$(sed -n -e 's/^reps-robot-bridge: evaluation of .* incomplete: \([0-9]* of [0-9]*\) roll-outs scored.*/incomplete (\1 scored)/p' \
      -e 's/^reps-robot-bridge: evaluation of .*): \([0-9]* of [0-9]*\) roll-outs.*/\1/p' \
      "$results/$name-eval-sampled.log" | tail -n 1)"
    best="$(tail -n +2 "$results/$name-curve.csv" | cut -d, -f5 | sort -g | tail -n 1)"
    line="$(printf '%-14s learn exit %s, eval exit %s, %4ds; best training reward/step %s; %s; with sampled actions %s' \
      "$name" "$learn_status" "$eval_status" $((SECONDS - run_start)) "${best:-?}" \
      "${verdict:-no evaluation line (see $name-eval.log)}" \
      "${sampled:-? (exit $sampled_status, see $name-eval-sampled.log)}")"
    echo "$line"
    summary+=("$line")
    if [[ $learn_status -ne 0 || $eval_status -ne 0 || -z "$verdict" ]]; then failed=1; fi
  done
done

echo
echo "================ robot protocol summary ($((SECONDS - start)) s; $results) ================"
if [[ -n "$scratch" ]]; then
  echo "(a scratch folder, not the committed results/robot/service; --results DIR to keep them)"
fi
printf '%s\n' "${summary[@]}" | tee "$results/summary.txt"
exit $failed
