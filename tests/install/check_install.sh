#!/usr/bin/env bash
# The installed package as an application sees it: `cmake --install` into a temporary prefix,
# then examples/stream built against it with find_package(mocha) and run on a BVH, and a C
# program built with nothing but `pkg-config --cflags --libs mocha`.
# Usage: check_install.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1 src=$2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cmake --install "$build" --prefix "$tmp/prefix" > "$tmp/install.log"

# find_package(mocha) -> mocha::runtime; the example never sees libtorch's headers.
cmake -S "$src/examples/stream" -B "$tmp/stream" -G Ninja -DCMAKE_PREFIX_PATH="$tmp/prefix" > "$tmp/configure.log"
cmake --build "$tmp/stream" > "$tmp/build.log"
if grep -q -- "-I[^ ]*torch" "$tmp/stream/build.ninja"; then
  echo "the example was compiled with libtorch's include paths"; exit 1
fi
# A neutral walk of the test data, when ../shared/datasets is there.
bvh=$(ls "${MOCHA_SHARED_DIR:-$src/../shared}"/datasets/bandai-namco-1/data/*_walk_normal_*.bvh 2>/dev/null | head -1 || true)
if [ -n "$bvh" ]; then
  "$tmp/stream/mocha_stream" "$src/models/mocha-cpu.mocha" feminine "$bvh" > "$tmp/out.txt"
  frames=$(grep -vc '^#' "$tmp/out.txt")
  [ "$frames" -ge 2 ] || { echo "the example printed $frames frames"; exit 1; }
  echo "examples/stream: $frames frames of $(basename "$bvh") characterized through the installed package"
else
  echo "examples/stream: built against the installed package; not run (../shared/datasets not found)"
fi
# Bad input: a clear message and a non-zero exit.
if "$tmp/stream/mocha_stream" "$src/models/mocha-cpu.mocha" nobody /dev/null 2> "$tmp/err.txt"; then
  echo "an unknown character was accepted"; exit 1
fi
grep -q feminine "$tmp/err.txt" || { echo "the error does not list the characters: $(cat "$tmp/err.txt")"; exit 1; }

# pkg-config alone, from C.
export PKG_CONFIG_PATH=$tmp/prefix/lib/pkgconfig
libdir=$(pkg-config --variable=libdir mocha)
cc -std=c99 -o "$tmp/capi" "$src/tests/capi/mocha_c_test.c" $(pkg-config --cflags --libs mocha) -lm -Wl,-rpath,"$libdir"
"$tmp/capi" "$src/models/mocha-cpu.mocha"
