#!/usr/bin/env bash
# The command lines in the deploy manifests that are never started here (deploy/README.md: the
# systemd units, the Kubernetes and the Compose files) use flags the binaries know, with values
# their parser takes. Each command line is given to its binary with --helpshort: Abseil parses
# every flag first and prints "ERROR: Unknown command line flag" or "ERROR: Illegal value"
# before any help. A renamed or removed flag, or a malformed duration, fails here instead of at a
# lab's first `systemctl start`. Usage: deploy_manifest_flags_test.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
src="$1"
build="$2"
declare -A bin=([reps-server]="$build/server/reps-server" [reps-sim]="$build/sim/reps-sim"
                [reps-cli]="$build/client/reps-cli")
fail() { echo "FAIL: $*" >&2; exit 1; }
for b in "${bin[@]}"; do [[ -x "$b" ]] || fail "$b is not built"; done

# parse FILE: one line per command, "BINARY ARG ARG ...". YAML lists: "- reps-X" starts a command
# and the "- --flag=value" items after it are its arguments (a trailing "# comment" dropped); a
# systemd ExecStart=/path/reps-X line and its "--flag \" continuation lines likewise.
parse() {
  awk '
    function flush() { if (cmd != "") print cmd; cmd = "" }
    /^[[:space:]]*-[[:space:]]+reps-(server|sim|cli)[[:space:]]*$/ {
      flush(); sub(/^[[:space:]]*-[[:space:]]+/, ""); sub(/[[:space:]]*$/, ""); cmd = $0; next }
    /^ExecStart=.*\/reps-(server|sim|cli)/ {
      flush(); n = split($1, p, "/"); cmd = p[n]; sub(/^ExecStart=/, "", cmd); next }
    cmd != "" && /^[[:space:]]*-[[:space:]]+--/ {
      a = $0; sub(/^[[:space:]]*-[[:space:]]+/, "", a); sub(/[[:space:]]+#.*$/, "", a)
      sub(/[[:space:]]*$/, "", a); cmd = cmd " " a; next }
    cmd != "" && /^[[:space:]]+--/ {
      a = $0; sub(/^[[:space:]]+/, "", a); sub(/[[:space:]]*\\$/, "", a); cmd = cmd " " a; next }
    { flush() }
    END { flush() }' "$1"
}

# check WHERE BINARY ARGS...: the binary's parser takes ARGS.
check() {
  local where="$1" name="$2"
  shift 2
  [[ $# -gt 0 ]] || fail "$where: $name with no flags (the parser above missed them)"
  local out
  out="$("${bin[$name]}" "$@" --helpshort 2>&1)" || true
  if grep -q '^ERROR:' <<<"$out"; then fail "$where: $name: $(grep '^ERROR:' <<<"$out")"; fi
}

# The check itself can fail: an unknown flag and a malformed duration are caught.
if ( check self reps-server --no_such_flag=1 ) 2>/dev/null; then fail "an unknown flag passed"; fi
if ( check self reps-sim --connect_timeout=5 ) 2>/dev/null; then fail "a duration without unit passed"; fi

commands=0
for f in systemd/reps-server.service systemd/reps-sim@.service k8s/learner.yaml k8s/workers.yaml \
         compose.yaml; do
  while read -r name args; do
    # shellcheck disable=SC2086  # the manifest's arguments hold no blanks
    check "deploy/$f" "$name" $args
    echo "deploy/$f: $name $args: ok"
    commands=$((commands + 1))
  done < <(parse "$src/deploy/$f")
done
# Two systemd units, the learner and the workers in k8s, and Compose's learner, sim and cli.
[[ $commands -eq 7 ]] || fail "found $commands command lines in the manifests, expected 7"
echo "every manifest's flags parse: ok"
