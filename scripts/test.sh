#!/usr/bin/env bash
# Runs the test suite (unit tests, plus real-data tests when ../shared/datasets exists).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
build=${MOCHA_BUILD_DIR:-$here/build}
ctest --test-dir "$build" --output-on-failure -j "$(nproc)" "$@"
