#!/usr/bin/env bash
# Makes what a networked reps-server needs (with neither TLS nor tokens it serves 127.0.0.1
# only, whatever --listen asks, so no other host or container reaches it): a self-signed TLS
# certificate and key, and a tokens file with one admin and one worker token, plus each token in
# its own file for the clients (--token_file). For compose, Kubernetes and systemd
# (deploy/README.md). A real deployment should use certificates from its own CA.
#
#   deploy/make-secrets.sh [--out DIR] [--names learner,reps-learner,...] [--days N]
#                          [--world-readable]
#
# --out    where to write (default deploy/secrets; created mode 0755 with a .gitignore of *);
#          for Kubernetes deploy/k8s/secrets, what deploy/kustomization.yaml reads
# --names  comma-separated DNS names the certificate is valid for (default: learner,
#          reps-learner and its Kubernetes service names, localhost); an IPv4 address becomes
#          an IP entry; 127.0.0.1 is always included
# --days   certificate lifetime, a positive number of days (default 365)
# --world-readable  make the key and tokens mode 0644 (default 0600), for containers that run
#          as another uid and read DIR through a bind mount (compose); the server then warns
#          that its tokens file is readable by others, rightly: keep DIR on a private host.
# Files: server.pem (certificate, also the clients' --tls_ca), server.key, tokens,
# admin.token, worker.token. Existing files are kept (delete them to rotate).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
out="$here/secrets"
names="learner,reps-learner,reps-learner.default.svc,reps-learner.default.svc.cluster.local,localhost"
days=365
mode=0600
# The value of option $1 (the next argument); a missing or empty one is a usage error, not
# bash's "$2: unbound variable".
value() {
  if [[ $# -lt 2 || -z "$2" || "$2" == --* ]]; then
    echo "make-secrets.sh: $1 needs a value (try --help)" >&2
    exit 2
  fi
  printf '%s' "$2"
}
while [[ $# -gt 0 ]]; do
  case "$1" in
    --out) out="$(value "$@")"; shift 2 ;;
    --names) names="$(value "$@")"; shift 2 ;;
    --days) days="$(value "$@")"; shift 2 ;;
    --world-readable) mode=0644; shift ;;
    -h|--help) sed -n '2,21p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "make-secrets.sh: unknown option '$1' (try --help)" >&2; exit 2 ;;
  esac
done
# Every value is checked before anything is written.
if ! [[ "$days" =~ ^[1-9][0-9]{0,5}$ ]]; then
  echo "make-secrets.sh: --days: '$days' is not a positive whole number of days (1 to 999999)" >&2
  exit 2
fi
san="IP:127.0.0.1"
first=""
if [[ "$names" == ,* || "$names" == *, || "$names" == *,,* ]]; then
  echo "make-secrets.sh: --names: empty name in '$names' (comma-separated DNS names)" >&2
  exit 2
fi
IFS=',' read -ra list <<< "$names"
for n in "${list[@]}"; do
  if [[ "$n" =~ ^([0-9]+)\.([0-9]+)\.([0-9]+)\.([0-9]+)$ ]]; then
    for octet in "${BASH_REMATCH[@]:1}"; do
      if [[ ${#octet} -gt 3 || $((10#$octet)) -gt 255 ]]; then  # before: openssl's "bad ip address"
        echo "make-secrets.sh: --names: '$n' is not an IPv4 address (each part 0..255)" >&2
        exit 2
      fi
    done
    [[ "$n" == 127.0.0.1 ]] || san="$san,IP:$n"
  elif [[ "$n" =~ ^(\*\.)?[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?)*$ ]]; then
    san="$san,DNS:$n"
    first="${first:-$n}"
  else
    echo "make-secrets.sh: --names: '$n' (in '$names') is not a DNS name or an IPv4 address" >&2
    exit 2
  fi
done
first="${first:-localhost}"
command -v openssl >/dev/null || { echo "make-secrets.sh: openssl is not installed" >&2; exit 1; }
if [[ -e "$out" && ! -d "$out" ]]; then
  echo "make-secrets.sh: --out: '$out' exists and is not a directory" >&2
  exit 2
fi
mkdir -p "$out"
[[ -f "$out/.gitignore" ]] || printf '*\n' > "$out/.gitignore"

if [[ ! -f "$out/server.pem" || ! -f "$out/server.key" ]]; then
  # openssl's progress output is dropped; its error, when it fails, is shown.
  if ! err="$(openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
      -days "$days" -subj "/CN=$first" -addext "subjectAltName=$san" \
      -keyout "$out/server.key" -out "$out/server.pem" 2>&1)"; then
    rm -f "$out/server.key" "$out/server.pem" 2>/dev/null || true
    printf 'make-secrets.sh: openssl could not make the certificate:\n%s\n' "$err" >&2
    exit 1
  fi
  echo "wrote $out/server.pem and server.key (valid for $san, $days days)"
else
  echo "kept the existing $out/server.pem and server.key"
fi
token() { head -c 24 /dev/urandom | od -An -tx1 | tr -d ' \n'; }
if [[ ! -f "$out/tokens" ]]; then
  admin="$(token)"
  worker="$(token)"
  printf '# <worker|admin> <token> [name]  (reps-server --tokens_file)\nadmin %s operator\nworker %s workers\n' \
    "$admin" "$worker" > "$out/tokens"
  printf '%s\n' "$admin" > "$out/admin.token"
  printf '%s\n' "$worker" > "$out/worker.token"
  echo "wrote $out/tokens, admin.token and worker.token"
else
  echo "kept the existing $out/tokens"
  # A deleted admin.token or worker.token is written again from the tokens file (before, the
  # chmod below failed on it with a raw error).
  for role in admin worker; do
    [[ -f "$out/$role.token" ]] && continue
    value="$(awk -v r="$role" '$1 == r { print $2; exit }' "$out/tokens")"
    if [[ -z "$value" ]]; then
      echo "make-secrets.sh: $out/tokens has no $role line; delete it to make new tokens" >&2
      exit 1
    fi
    printf '%s\n' "$value" > "$out/$role.token"
    echo "wrote $out/$role.token again from $out/tokens"
  done
fi
chmod 0644 "$out/server.pem"
chmod "$mode" "$out/server.key" "$out/tokens" "$out/admin.token" "$out/worker.token"
