#!/usr/bin/env bash
# Installs mocha's dependencies (Debian bookworm packages) and builds it in Release.
# Idempotent: run it again after pulling; it only installs what is missing and rebuilds what changed.
#   scripts/setup.sh              install + configure + build into ./build
#   MOCHA_BUILD_DIR=dir scripts/setup.sh
#   MOCHA_SKIP_APT=1 scripts/setup.sh   (build only)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
build=${MOCHA_BUILD_DIR:-$here/build}

packages=(
  build-essential cmake ninja-build pkg-config
  libtorch-dev            # neural networks (PyTorch 1.13 C++ API)
  libgloo-dev             # Gloo's headers: distributed training through libtorch's c10d
  libopenblas0-openmp     # fast BLAS for libtorch: the reference BLAS is ~18x slower
  libdnnl-dev             # oneDNN: the runtime's packed matrix products (1.4-3x libtorch's here);
                          # optional: without it the configure warns and uses libtorch's
  libgtest-dev            # unit tests
  nlohmann-json3-dev      # profiles, characters, dataset metadata
  libcli11-dev            # command-line parsing
  xz-utils tar            # unpacking Bandai dataset 2
  chromium                # mocha render and the viewer's browser tests (headless; optional at run time)
  ffmpeg                  # mocha render's GIF and MP4
  fonts-dejavu-core       # the labels in its pictures
)
# npm fetches three.js for the viewer page (viewer/package-lock.json). A machine whose Node.js
# already brings npm (NodeSource's nodejs conflicts with Debian's npm package) keeps its own.
command -v npm >/dev/null || packages+=(npm)

if [ "${MOCHA_SKIP_APT:-0}" != 1 ]; then
  "$here/scripts/install-packages.sh" "${packages[@]}"
  # Make sure libblas.so.3 points at OpenBLAS (it does by priority once installed).
  if command -v update-alternatives >/dev/null; then
    alt=/usr/lib/x86_64-linux-gnu/openblas-openmp/libblas.so.3
    if [ -e "$alt" ] && [ "$(readlink -f /usr/lib/x86_64-linux-gnu/libblas.so.3)" != "$alt" ]; then
      sudo=""; [ "$(id -u)" -ne 0 ] && sudo=sudo
      $sudo update-alternatives --set libblas.so.3-x86_64-linux-gnu "$alt"
    fi
  fi
fi

# three.js at the version viewer/package-lock.json pins (compiled into the binary by the build).
if [ ! -f "$here/viewer/node_modules/.package-lock.json" ] || ! cmp -s "$here/viewer/package-lock.json" "$here/viewer/.installed-lock.json"; then
  (cd "$here/viewer" && npm ci --no-audit --no-fund --loglevel=error)
  cp "$here/viewer/package-lock.json" "$here/viewer/.installed-lock.json"
fi

werror=OFF; [ "${CI:-}" = true ] && werror=ON
cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DMOCHA_WERROR=$werror
cmake --build "$build" -j "$(nproc)"
echo "setup: built $build/mocha"
