#!/usr/bin/env bash
# deploy/process-groups.sh on its own: trap_signals exits 128 + the signal also when the message
# function fails (before, under set -e a failed echo, as to a hung-up terminal, ended the handler
# with exit 1); in_group returns the command's status and clears child_pgid; stop_group stops
# every process of a group. Usage: process_groups_test.sh SOURCE_DIR
set -euo pipefail
helper="$1/deploy/process-groups.sh"
fail() { echo "FAIL: $*" >&2; exit 1; }

for pair in HUP:129 TERM:143 INT:130; do
  sig="${pair%:*}" want="${pair#*:}"
  set +e
  # The message goes to fd 3, which is closed: the echo fails.
  bash -c 'set -euo pipefail; source "$1"; say() { echo "stopping" >&3; }; trap_signals say
           kill -'"$sig"' $$; sleep 5; exit 0' _ "$helper" 3>&- 2>/dev/null
  got=$?
  set -e
  [[ $got -eq $want ]] || fail "$sig with a failing message: exit $got, expected $want"
done
echo "trap_signals exits 128 + the signal, also when its message cannot be written: ok"

# shellcheck source=/dev/null  # the helper under test, named by the first argument
source "$helper"
status=0
in_group bash -c 'exit 7' || status=$?
[[ $status -eq 7 && -z "$child_pgid" ]] || fail "in_group: status $status, child_pgid '$child_pgid'"
echo "in_group returns the command's status: ok"

setsid bash -c 'sleep 100 & sleep 100 & wait' &
group=$!
sleep 0.3
kill -0 -- "-$group" 2>/dev/null || fail "the group did not start (the check could not fail)"
stop_group "$group" 5
sleep 0.2
if kill -0 -- "-$group" 2>/dev/null; then
  kill -KILL -- "-$group"
  fail "stop_group left members of group $group running"
fi
wait "$group" 2>/dev/null || true
echo "stop_group stops the whole group: ok"
