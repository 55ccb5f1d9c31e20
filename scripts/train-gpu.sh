#!/usr/bin/env bash
# The recipe's stage 1 on a CUDA machine within a fixed wall clock, and its CPU continuation.
# A GPU is never required: this only moves the start of scripts/train-recipe.sh there.
#
#   scripts/train-gpu.sh [OUT]         on the CUDA machine (OUT default: runs/gpu). Builds mocha
#                                      against the installed PyTorch's libtorch into build-gpu/,
#                                      then runs the recipe (scripts/train-recipe.sh OUT) up to
#                                      stage 1 with a checkpoint every minute, stopped with a
#                                      checkpoint when the budget's minutes are spent; then cuts
#                                      the checkpoint into parts under 16 MiB in OUT/parts/ with the
#                                      loss logs and their SHA-256 sums (what a lease brings back).
#   scripts/train-gpu.sh --join OUT    on the CPU machine, with OUT/parts/ copied there: the parts
#                                      checked and joined into OUT/stage1/checkpoint.mck.
#   scripts/train-recipe.sh OUT        ... then the recipe goes on there: stage 1 resumes from that
#                                      checkpoint (the same command, settings and step count).
#   scripts/train-gpu.sh --deps DIR    here (Debian, libcli11-dev and nlohmann-json3-dev installed):
#                                      those header-only libraries as a CMake prefix DIR (1.4 MB) to
#                                      carry to a CUDA machine that lacks them (MOCHA_DEPS_PREFIX=DIR).
#
# Settings (environment, defaults in brackets): MOCHA_GPU_BUDGET_MINUTES [9.5: the whole run,
# build and dataset cache included; training gets what is left, less half a minute for the
# parts], MOCHA_DATA [bandai-namco-2: as for the recipe; on a machine without ../shared, the
# dataset's folder or .tar.xz], TORCH_PREFIX [python3's torch.utils.cmake_prefix_path],
# MOCHA_DEPS_PREFIX [more CMake prefixes, e.g. a folder holding CLI11 and nlohmann_json where
# they are not installed], and the recipe's own STAGE1_* settings (keep them the same on both
# machines).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
t0=$(date +%s)
say() { echo "[$(date -u '+%F %T')] train-gpu: $*"; }
part_mb=15

if [ "${1:-}" = --deps ]; then
  dir=${2:?usage: scripts/train-gpu.sh --deps DIR}
  for d in /usr/include/CLI /usr/include/nlohmann /usr/share/cmake/CLI11 /usr/share/cmake/nlohmann_json; do
    [ -d "$d" ] || { echo "train-gpu: $d is missing (apt-get install libcli11-dev nlohmann-json3-dev)" >&2; exit 1; }
  done
  mkdir -p "$dir/include" "$dir/share/cmake"
  cp -r /usr/include/CLI /usr/include/nlohmann "$dir/include/"
  cp -r /usr/share/cmake/CLI11 /usr/share/cmake/nlohmann_json "$dir/share/cmake/"
  say "CLI11 and nlohmann_json in $dir (MOCHA_DEPS_PREFIX=$dir)"
  exit 0
fi

if [ "${1:-}" = --join ]; then
  out=${2:?usage: scripts/train-gpu.sh --join OUT}
  parts="$out/parts"
  [ -f "$parts/SHA256SUMS" ] || { echo "train-gpu: $parts/SHA256SUMS is missing (copy the whole parts folder)" >&2; exit 1; }
  (cd "$parts" && sha256sum --quiet -c SHA256SUMS) || { echo "train-gpu: $parts: a part does not match its sum" >&2; exit 1; }
  mkdir -p "$out/stage1"
  cat "$parts"/checkpoint.mck.part-* > "$out/stage1/checkpoint.mck.tmp"
  mv "$out/stage1/checkpoint.mck.tmp" "$out/stage1/checkpoint.mck"
  for f in losses.csv validation.csv; do [ -f "$parts/$f" ] && cp "$parts/$f" "$out/stage1/$f"; done
  say "joined $(ls "$parts"/checkpoint.mck.part-* | wc -l) parts into $out/stage1/checkpoint.mck; continue with: scripts/train-recipe.sh $out"
  exit 0
fi

out=${1:-$here/runs/gpu}
mkdir -p "$out"
out=$(cd "$out" && pwd)

# 1. The build, against the libtorch of the installed PyTorch (with CUDA), without tests or
# benchmarks. oneDNN (the CPU runtime's packed products) is left out: training does not use it.
if [ ! -x "$here/build-gpu/mocha" ]; then
  prefix=${TORCH_PREFIX:-$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')}
  say "building against $prefix"
  gen=(); command -v ninja > /dev/null && gen=(-G Ninja)
  cmake -S "$here" -B "$here/build-gpu" "${gen[@]}" -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_PREFIX_PATH="$prefix${MOCHA_DEPS_PREFIX:+;$MOCHA_DEPS_PREFIX}" \
    -DMOCHA_BUILD_TESTS=OFF -DMOCHA_BUILD_BENCH=OFF -DMOCHA_WITH_ONEDNN=OFF > "$out/build.log" 2>&1 ||
    { tail -30 "$out/build.log" >&2; echo "train-gpu: configure failed (whole log: $out/build.log)" >&2; exit 1; }
  cmake --build "$here/build-gpu" --target mocha -j "$(nproc)" >> "$out/build.log" 2>&1 ||
    { tail -30 "$out/build.log" >&2; echo "train-gpu: build failed (whole log: $out/build.log)" >&2; exit 1; }
fi
"$here/build-gpu/mocha" train stage1 --help > /dev/null
python3 -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)' 2> /dev/null ||
  say "warning: PyTorch sees no CUDA device here; stage 1 will train on the CPU"

# 2. The recipe up to stage 1, on CUDA, stopped with a checkpoint when the budget is spent.
budget=${MOCHA_GPU_BUDGET_MINUTES:-9.5}
spent=$(( $(date +%s) - t0 ))
minutes=$(awk -v b="$budget" -v s="$spent" 'BEGIN { m = b - s / 60 - 0.5; printf "%.2f", (m > 0.5 ? m : 0.5) }')
say "$((spent / 60)) min $((spent % 60)) s spent before training; stage 1 gets $minutes min"
set +e
MOCHA_BIN="$here/build-gpu/mocha" MOCHA_REFRESH_BINARY=1 MOCHA_RANKS=1 MOCHA_CHECKPOINT_MINUTES=1 \
  STAGE1_STOP_MINUTES="$minutes" STOP_AFTER_STAGE1=1 "$here/scripts/train-recipe.sh" "$out"
status=$?
set -e
ckpt="$out/stage1/checkpoint.mck"
[ -f "$ckpt" ] || { echo "train-gpu: no checkpoint was written (recipe exit status $status)" >&2; exit 1; }

# 3. The parts: each under 16 MiB, with their sums (checked again by --join).
rm -rf "$out/parts.tmp"
mkdir -p "$out/parts.tmp"
split -b "${part_mb}M" -d -a 2 "$ckpt" "$out/parts.tmp/checkpoint.mck.part-"
for f in losses.csv validation.csv; do [ -f "$out/stage1/$f" ] && cp "$out/stage1/$f" "$out/parts.tmp/"; done
(cd "$out/parts.tmp" && sha256sum checkpoint.mck.part-* > SHA256SUMS)
rm -rf "$out/parts"
mv "$out/parts.tmp" "$out/parts"
step=$(tail -1 "$out/stage1/losses.csv" 2> /dev/null | cut -d, -f1)  # the loss log's last row
say "stage 1 logged to step ${step:-?} after $(( ($(date +%s) - t0) / 60 )) min in all; $(ls "$out/parts" | wc -l) files in $out/parts"
say "on the CPU machine: scripts/train-gpu.sh --join OUT (with OUT/parts copied there), then scripts/train-recipe.sh OUT"
