#!/usr/bin/env bash
# The project's test command: installs and builds (deploy/setup.sh), then runs every test.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$here/deploy/setup.sh"
ctest --test-dir "${REPS_BUILD_DIR:-$here/build}" --output-on-failure -j2
