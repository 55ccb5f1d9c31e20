#!/usr/bin/env bash
# One bench from two builds, interleaved (A, B, A, B, ...), so that a machine's drift and
# neighbours fall on both: the way to tell whether a change moved a bench's figure.
#   scripts/bench-compare.sh BUILD_A BUILD_B BENCH [--rounds N] [-- BENCH ARGS...]
#   e.g. scripts/bench-compare.sh ../old/build build stage1_train_bench -- --config cpu --steps 15 --threads 2
# Pause training runs first (pkill -STOP -f "mocha train"; afterwards pkill -CONT ...): they take
# the same cores. Prints each run's last line, labelled A or B.
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: $0 BUILD_A BUILD_B BENCH [--rounds N] [-- BENCH ARGS...]" >&2
  exit 2
fi
a=$1 b=$2 bench=$3
shift 3
rounds=3
if [ "${1:-}" = --rounds ]; then
  rounds=$2
  shift 2
fi
[ "${1:-}" = -- ] && shift
for d in "$a" "$b"; do
  [ -x "$d/bench/$bench" ] || { echo "$0: $d/bench/$bench is not built (cmake --build $d --target $bench)" >&2; exit 1; }
done
for ((r = 1; r <= rounds; r++)); do
  for side in A B; do
    d=$a
    [ $side = B ] && d=$b
    printf '%s (round %d): ' "$side" "$r"
    "$d/bench/$bench" "$@" 2>&1 | tail -n 1
  done
done
