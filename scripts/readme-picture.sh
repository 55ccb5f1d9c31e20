#!/usr/bin/env bash
# The README's opening picture: a neutral walk and its characterizations by the shipped model, side
# by side (mocha demo, then mocha render). Run it again whenever models/ changes.
#   scripts/readme-picture.sh [MODEL]     (default: the shipped models/mocha-cpu.mocha)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
mocha=${MOCHA_BIN:-$here/build/mocha}
model=${1:-$here/models/mocha-cpu.mocha}
characters=(feminine elderly exhausted ogre)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$mocha" demo --model "$model" -o "$work/demo" -q
files=("$work/demo/source.bvh")
names=neutral
for c in "${characters[@]}"; do files+=("$work/demo/$c.bvh"); names+=",$c"; done
"$mocha" render "${files[@]}" --names "$names" --title "mocha: a neutral walk into four characters ($(basename "$model"))" \
  --in-place --contacts --size 960x360 --fps 15 -o "$here/docs/images/readme-walk.gif"
