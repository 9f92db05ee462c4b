#!/usr/bin/env bash
# Installs every dependency of the project from Debian's packages and builds it (Release, in
# build/, with -j2). Idempotent: a second run only rebuilds what changed.
# Usage: deploy/setup.sh            (as root, or as a user with sudo)
# Environment: REPS_BUILD_DIR (default: build), REPS_CMAKE_ARGS (extra cmake arguments),
#              REPS_SKIP_APT=1 to skip the package step on a machine that already has them.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${REPS_BUILD_DIR:-$here/build}"

packages=(
  build-essential cmake pkg-config git ca-certificates
  libeigen3-dev libabsl-dev libgtest-dev libgmock-dev libbenchmark-dev
  libprotobuf-dev protobuf-compiler libgrpc++-dev protobuf-compiler-grpc
  libopencv-dev libsqlite3-dev sqlite3 openssl
)

if [[ "${REPS_SKIP_APT:-0}" != "1" ]]; then
  sudo=""
  if [[ $(id -u) -ne 0 ]]; then sudo="sudo"; fi
  echo "[setup] apt-get update"
  $sudo apt-get update -q
  echo "[setup] installing ${#packages[@]} Debian packages"
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends \
    "${packages[@]}"
fi

echo "[setup] configuring $build_dir (Release)"
# shellcheck disable=SC2086
cmake -S "$here" -B "$build_dir" -DCMAKE_BUILD_TYPE=Release ${REPS_CMAKE_ARGS:-}
echo "[setup] building with -j2"
cmake --build "$build_dir" -j2
echo "[setup] done: binaries in $build_dir"
