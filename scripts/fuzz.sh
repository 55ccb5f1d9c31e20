#!/usr/bin/env bash
# Builds the fuzz targets (fuzz/: clang, libFuzzer, AddressSanitizer, UndefinedBehaviorSanitizer)
# and runs each on a corpus seeded from the tests' synthetic files, ../shared/datasets and the
# built-in JSON files. Fails on any finding (a crash, a sanitizer report, an exception other than
# mocha::Error, a hang over 10 s, more than 2 GB of memory); the input that found it is kept in
# build-fuzz/findings/<target>/ and the command to replay it is printed.
#   scripts/fuzz.sh                      100,000 inputs per target (what CI runs, about 2 min)
#   MOCHA_FUZZ_RUNS=1000000 scripts/fuzz.sh      longer
#   MOCHA_FUZZ_SECONDS=600 scripts/fuzz.sh       by time instead (per target; runs is then unlimited)
#   MOCHA_FUZZ_TARGETS="bvh checkpoint" scripts/fuzz.sh
# The corpus grows in build-fuzz/corpus/<target>/ and is reused by the next run.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
build=${MOCHA_FUZZ_BUILD_DIR:-$here/build-fuzz}
runs=${MOCHA_FUZZ_RUNS:-100000}
seconds=${MOCHA_FUZZ_SECONDS:-0}
targets=${MOCHA_FUZZ_TARGETS:-bvh model_bundle checkpoint dataset_cache profile_json character_json osc}
shared=$(cd "$here/.." && pwd)/shared

if [ "${MOCHA_SKIP_APT:-0}" != 1 ]; then
  "$here/scripts/install-packages.sh" clang libclang-rt-14-dev llvm cmake ninja-build nlohmann-json3-dev libgtest-dev
fi
flags="-O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined,fuzzer-no-link -fno-sanitize-recover=all"
cmake -S "$here" -B "$build" -G Ninja -DMOCHA_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_CXX_FLAGS="$flags" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" >"$build.configure.log" 2>&1 ||
  { cat "$build.configure.log"; exit 1; }
cmake --build "$build" -j "$(nproc)" --target fuzz_seeds $(for t in $targets; do echo "fuzz_$t"; done)

# Seeds: synthetic files of every format, shortened real BVH files, the built-in JSON.
corpus=$build/corpus
mkdir -p "$corpus"
real=()
if [ -d "$shared/datasets" ]; then
  while IFS= read -r f; do real+=("$f"); done < <(find "$shared/datasets" -name '*.bvh' | sort | awk 'NR % 40 == 1' | head -n 8)
fi
ASAN_OPTIONS=detect_leaks=0 "$build/fuzz/fuzz_seeds" "$corpus" "${real[@]}"
mkdir -p "$corpus/profile_json" "$corpus/character_json"
cp "$here"/data/profiles/*.json "$corpus/profile_json/"
cp "$here"/data/characters/*.json "$corpus/character_json/"
echo "fuzz: seeds from the tests' generators, ${#real[@]} real BVH files and data/*.json"

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:symbolize=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
status=0
for t in $targets; do
  findings=$build/findings/$t
  mkdir -p "$findings" "$corpus/$t"
  limit=(-runs="$runs")
  [ "$seconds" != 0 ] && limit=(-max_total_time="$seconds")
  log=$build/fuzz_$t.log
  start=$(date +%s)
  if "$build/fuzz/fuzz_$t" "${limit[@]}" -max_len=65536 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
      -artifact_prefix="$findings/" "$corpus/$t" >"$log" 2>&1; then
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo '?')
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -n 1 | grep -o '[0-9]*' || echo '?')
    echo "fuzz: $t: $execs inputs, 0 findings, coverage $cov edges, corpus $(ls "$corpus/$t" | wc -l) files, $(( $(date +%s) - start )) s"
  else
    status=1
    echo "fuzz: $t: FINDING ($(ls "$findings" | wc -l) input(s) in $findings); replay: $build/fuzz/fuzz_$t $findings/<file>"
    grep -E "ERROR|SUMMARY|runtime error|terminate|deadly|Timeout|out-of-memory" "$log" | head -n 8 | sed 's/^/  /'
    grep -E "^    #[0-9]+ " "$log" | head -n 12 | sed 's/^/  /'
  fi
done
exit "$status"
