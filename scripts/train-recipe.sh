#!/usr/bin/env bash
# The shipped model's recipe, every step resumable: run it again after any interruption (a
# reboot, Ctrl-C, a killed session) and it continues where it stopped.
#
#   scripts/train-recipe.sh [OUT]            run (or resume) the recipe into OUT (default runs/recipe)
#   nohup scripts/train-recipe.sh OUT > OUT.log 2>&1 &     ... in the background
#   scripts/train-recipe.sh --status [OUT]   where it stands: step, hours, latest validation
#   scripts/train-recipe.sh --curve [OUT]    measure the stage-1 snapshots written so far (step 3
#                                            alone; beside a running stage 1 on a 2-core machine,
#                                            give each one thread: MOCHA_THREADS=1, for both)
#
# The binary (MOCHA_BIN, default build/mocha) is copied to OUT/bin/mocha on the first run, so
# rebuilding the checkout never changes a run in progress (MOCHA_REFRESH_BINARY=1 copies it again). Steps:
#   1. the training cache at the data's own 30 fps (32-frame windows); the 60 fps cache the
#      evaluation's classifiers read is built after stage 1, before its first use;
#   2. stage 1 (snapshots of the EMA model at every validation, for the time-to-quality curve);
#   3. the quality curve: `mocha eval --rungs reconstruction` on each snapshot not yet measured;
#   4. stage 2 for every character, into OUT/model.mocha (some continued: STAGE2_MORE_STEPS),
#      then that bundle packed with float16 parameters into OUT/model-packed.mocha, and each
#      character's amplitude and stride gains fitted on the training split at the matcher's style
#      strength (`mocha model calibrate`, about 4 min) into OUT/model-ship.mocha (the file to ship);
#   5. the full evaluation ladder of the file to ship into OUT/eval (foot IK and the calibrated
#      gains on, the defaults), and its matching rows with --no-foot-ik into OUT/eval-no-foot-ik
#      and with --amplitude off into OUT/eval-no-amplitude.
# Settings (environment, defaults in brackets): MOCHA_THREADS [0 = all cores; on 2 cores, 1
#   trains at 86 % of 2's speed and keeps it beside other work: docs/training/],
# MOCHA_RANKS [1; 2 on an idle 2-core machine: stage 1 as two processes of one thread at half
#   the batch each, 1.08-1.22x the windows per second of one process with two threads
#   (bench/distributed_train_bench); stage 2 trains two characters at once. MOCHA_THREADS is then
#   per process (0 = its share). Beside other work keep 1 rank with MOCHA_THREADS=1. A checkpoint
#   resumes with either, so a run can switch between sessions],
# STAGE1_STEPS [16000: the 40,000-step run of 2026-12 plateaued at 0.9x the ground truth's
#   reconstruction SRA from step 12,000 (docs/training/); the learning rate drops 10x at 80 %],
# STAGE1_LR [1e-3], STAGE1_WARMUP [500], STAGE1_BATCH [16],
# STAGE1_AUTOCAST [0; 1: bfloat16 autocast, auto: on where the CPU has bfloat16 units; measured
#   1.6x the steps per second but a worse loss per step at this learning rate: docs/training/],
# STAGE2_STEPS [9000: on the step-8,000 stage 1, feminine's matcher at 9,000 steps against 1,800
#   reads 50 % of its outputs as feminine against 43 %, FMD 138 against 206; about 30 min a
#   character on one thread], STAGE2_PAPER [1: `--paper` (Algorithm 1 as the paper writes it),
#   the shipped matchers': on the same stage 1 the style recognised 68.6 % against 67.6 % and
#   the FMD 92.9 against 120.4 for the reference code's settings (0)], STYLE_STRENGTH [1.3: the
#   matcher's style strength, recorded by the calibration (1.2-1.3 measured best with the
#   `--paper` matchers; 1 for the reference settings'): docs/eval/README.md],
#   STAGE2_DB [256 windows per character in the bundle, 3 MB each: the
#   matcher's first frame and --method nn; the evaluation's baseline searches the whole training
#   set], STAGE2_MORE_STEPS [0 = none; N: the matchers of CONTINUE_CHARACTERS (youthful,
#   masculine, exhausted, normal, feminine, active) trained N steps more from their weights. 9,000
#   more took their held-out rollout L1 down 7-17 % but not the style recognised (66.2 % against
#   67.6 % over the seven), so the shipped model has none: docs/eval/README.md],
#   CURVE_CLIPS [4], STOP_AFTER_STAGE1 [0], MOCHA_CHECKPOINT_MINUTES [0: stage 1's
#   checkpoints every 250 steps only; also one each N minutes], STAGE1_STOP_MINUTES [0: stage 1
#   stops, with a checkpoint, after N minutes of this run (a lease's length: scripts/train-gpu.sh)],
# CHARACTERS [the shipped eight: ogre,elderly,feminine,masculine,active,exhausted,youthful,normal].
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)

status=0 curve_only=0
if [ "${1:-}" = --status ]; then status=1; shift; fi
if [ "${1:-}" = --curve ]; then curve_only=1; shift; fi
out=${1:-$here/runs/recipe}
mkdir -p "$out"
out=$(cd "$out" && pwd)

if [ $status = 1 ]; then
  for s in stage1 stage2; do
    [ -d "$out/$s" ] || continue
    echo "== $s"
    find "$out/$s" -name validation.csv | sort | while read -r v; do
      echo "$v:"; head -1 "$v"; tail -3 "$v"
    done
  done
  [ -f "$out/stage1/quality.csv" ] && { echo "== quality curve"; cat "$out/stage1/quality.csv"; }
  [ -f "$out/eval/report.md" ] && { echo "== evaluation"; sed -n 1,12p "$out/eval/report.md"; }
  exit 0
fi

threads=${MOCHA_THREADS:-0}
data=${MOCHA_DATA:-bandai-namco-2}
classifiers=${MOCHA_CLASSIFIERS:-$here/models/classifiers}
characters=${CHARACTERS:-ogre,elderly,feminine,masculine,active,exhausted,youthful,normal}
mkdir -p "$out/bin"
bin=${MOCHA_BIN:-$here/build/mocha}
if [ ! -x "$out/bin/mocha" ] || [ "${MOCHA_REFRESH_BINARY:-0}" = 1 ]; then
  [ -x "$bin" ] || { echo "train-recipe: $bin is missing; run scripts/setup.sh first" >&2; exit 1; }
  cp "$bin" "$out/bin/mocha.tmp" && mv "$out/bin/mocha.tmp" "$out/bin/mocha"
fi
mocha="$out/bin/mocha"
say() { echo "[$(date -u '+%F %T')] $*"; }

# 1. Caches (each built to a temporary name, then renamed: an interrupted build starts again).
[ -f "$out/bandai2-30.mdc" ] || { say "dataset cache, 30 fps"; "$mocha" dataset build -q --data "$data" --fps 30 --window 32 -o "$out/bandai2-30.mdc"; }
# The 60 fps cache the evaluation reads (built before its first use, after stage 1).
cache60() { [ -f "$out/bandai2-60.mdc" ] || { say "dataset cache, 60 fps (evaluation)"; "$mocha" dataset build -q --data "$data" -o "$out/bandai2-60.mdc"; }; }

# 3 (defined here, run after stage 1, or alone with --curve): the quality curve over the
# snapshots (the reconstruction rung, through the streaming path, without output smoothing or
# foot IK: the network's own output, comparable across the whole curve).
curve() {
  cache60
  for snap in "$out"/stage1/snapshots/stage1-*.mocha; do
    [ -f "$snap" ] || continue
    step=$(basename "$snap" .mocha); step=$((10#${step#stage1-}))
    if [ -f "$out/stage1/quality.csv" ] && cut -d, -f1 "$out/stage1/quality.csv" | grep -qx "$step"; then continue; fi
    say "quality curve: step $step"
    "$mocha" eval --model "$snap" --data "$out/bandai2-60.mdc" --rungs reconstruction --context-points 0 --smooth 0 --no-foot-ik \
      --characters "$characters" --max-clips "${CURVE_CLIPS:-4}" --style-classifier "$classifiers/style.mcl" --content-classifier "$classifiers/content.mcl" \
      -o "$out/stage1/quality/$step" --curve "$out/stage1/quality.csv" --threads "$threads" -q > /dev/null
  done
  if [ -f "$out/stage1/quality.csv" ]; then
    "$mocha" plot -o "$out/stage1/quality-sra.svg" --y reconstruction_sra1 --y-scale 100 --y-label "reconstruction SRA top-1 %" \
      "stage 1=$out/stage1/quality.csv" > /dev/null
  fi
}
if [ $curve_only = 1 ]; then curve; exit 0; fi

# 2. Stage 1.
autocast=()
case "${STAGE1_AUTOCAST:-0}" in
  1) autocast=(--autocast) ;;
  auto) grep -qw -e avx512_bf16 -e amx_bf16 /proc/cpuinfo 2>/dev/null && autocast=(--autocast) ;;
esac
# MOCHA_RANKS > 1: data-parallel over that many local processes (--nproc), the same global batch.
ranks=${MOCHA_RANKS:-1}
batch=${STAGE1_BATCH:-16}
nproc=()
if [ "$ranks" -gt 1 ]; then
  [ $((batch % ranks)) -eq 0 ] || { say "STAGE1_BATCH ($batch) must be a multiple of MOCHA_RANKS ($ranks)"; exit 2; }
  batch=$((batch / ranks)); nproc=(--nproc "$ranks")
fi
s1=(train stage1 --data "$out/bandai2-30.mdc" -o "$out/stage1" --config cpu --batch "$batch" "${nproc[@]}"
    --steps "${STAGE1_STEPS:-16000}" --lr "${STAGE1_LR:-1e-3}" --lr-warmup "${STAGE1_WARMUP:-500}" --ema-warmup
    --checkpoint-every 250 --checkpoint-minutes "${MOCHA_CHECKPOINT_MINUTES:-0}" --stop-after-minutes "${STAGE1_STOP_MINUTES:-0}"
    --validate-every 1000 --snapshots --threads "$threads" -q "${autocast[@]}")
if [ ! -f "$out/stage1/stage1.mocha" ]; then
  resume=(); [ -f "$out/stage1/checkpoint.mck" ] && resume=(--resume)
  say "stage 1: ${s1[*]} ${resume[*]}"
  "$mocha" "${s1[@]}" "${resume[@]}"
  [ -f "$out/stage1/stage1.mocha" ] || { say "stage 1 stopped before its last step (checkpoint kept); run this again to continue"; exit 1; }
fi

# 3.
curve
[ "${STOP_AFTER_STAGE1:-0}" = 1 ] && { say "stopped after stage 1 (STOP_AFTER_STAGE1=1)"; exit 0; }

# Stage 2 of the characters CHARS (comma-separated) in folder DIR, each added to BUNDLE (a
# finished character is skipped on --resume); done only when every one of them is in BUNDLE
# (Ctrl-C stops training with exit status 0).
stage2_into() {
  local dir=$1 bundle=$2 chars=$3 label=$4; shift 4
  [ -f "$dir/done" ] && return 0
  local resume=(); [ -d "$dir" ] && resume=(--resume)
  local cmd=(train stage2 --data "$out/bandai2-30.mdc" --model "$out/stage1/stage1.mocha" --character "$chars" -o "$dir"
             --add-to "$bundle" --batch 16 --database-windows "${STAGE2_DB:-256}" --threads "$threads" -q "${nproc[@]}" "$@")
  say "$label: ${cmd[*]} ${resume[*]}"
  "$mocha" "${cmd[@]}" "${resume[@]}"
  local missing
  missing=$(comm -13 <("$mocha" characters --model "$bundle" 2>/dev/null | awk '/^  [a-z]/ {print $1}' | sort) \
                     <(tr , '\n' <<< "$chars" | sort) | tr '\n' ' ')
  [ -z "$missing" ] || { say "$label stopped before these characters were trained: $missing; run this again to continue"; exit 1; }
  touch "$dir/done"
}

# 4. Stage 2, every character.
paper=(); [ "${STAGE2_PAPER:-1}" = 1 ] && paper=(--paper)
stage2_into "$out/stage2" "$out/model.mocha" "$characters" "stage 2" --steps "${STAGE2_STEPS:-9000}" "${paper[@]}"

# 4a. The matchers of CONTINUE_CHARACTERS trained STAGE2_MORE_STEPS steps more from their own
# weights (`train stage2 --init`: no teacher forcing or KL warm-up again), into OUT/stage2-more,
# then put into the bundle in place of their first runs' (`mocha model merge`).
bundle="$out/model.mocha"
more=${STAGE2_MORE_STEPS:-0}
cont=${CONTINUE_CHARACTERS:-youthful,masculine,exhausted,normal,feminine,active}
if [ "$more" -gt 0 ] && [ -n "$cont" ]; then
  stage2_into "$out/stage2-more" "$out/stage2-more/model.mocha" "$cont" "stage 2, continued" --steps "$more" --init "$out/model.mocha" "${paper[@]}"
  [ -f "$out/model-more.mocha" ] || "$mocha" model merge "$out/model.mocha" --from "$out/stage2-more/model.mocha" --characters "$cont" -o "$out/model-more.mocha"
  bundle="$out/model-more.mocha"
fi

# 4b. The file to ship: the bundle with its networks' parameters in float16 (`mocha model pack`);
# the evaluation measures this file.
if [ ! -f "$out/model-packed.mocha" ]; then
  say "packing the bundle (float16 parameters)"
  "$mocha" model pack "$bundle" -o "$out/model-packed.mocha"
fi

cache60
# 4c. Each character's amplitude and stride gains (the output's upper body and legs moving as much
# as the character's real motion), fitted on the training split of the 60 fps cache the
# evaluation streams at.
if [ ! -f "$out/model-ship.mocha" ]; then
  say "amplitude calibration"
  "$mocha" model calibrate "$out/model-packed.mocha" --data "$out/bandai2-60.mdc" -o "$out/model-ship.mocha" --threads "$(( threads > 0 ? threads : $(nproc) ))" \
    --style-strength "ncm=${STYLE_STRENGTH:-1.3},nn=1" -q
fi
# 5. The evaluation ladder (the baseline searching the whole training split, the bundle's
# database as `mocha characterize --method nn` does, and the target's
# clips of each source's content as the paper's comparison).
if [ ! -f "$out/eval/report.md" ]; then
  say "evaluation"
  "$mocha" eval --model "$out/model-ship.mocha" --data "$out/bandai2-60.mdc" --context-points 0 --nn-database training,bundle,reference \
    --style-classifier "$classifiers/style.mcl" --content-classifier "$classifiers/content.mcl" -o "$out/eval" --threads "$threads" -q
fi
# ... and the matching rows again without foot IK, and without the amplitude gains (both on by
# default, as in `mocha characterize`).
if [ ! -f "$out/eval-no-foot-ik/report.md" ]; then
  say "evaluation with --no-foot-ik"
  "$mocha" eval --model "$out/model-ship.mocha" --data "$out/bandai2-60.mdc" --context-points 0 --rungs matching --no-foot-ik \
    --style-classifier "$classifiers/style.mcl" --content-classifier "$classifiers/content.mcl" -o "$out/eval-no-foot-ik" --threads "$threads" -q
fi
if [ ! -f "$out/eval-no-amplitude/report.md" ]; then
  say "evaluation with --amplitude off"
  "$mocha" eval --model "$out/model-ship.mocha" --data "$out/bandai2-60.mdc" --context-points 0 --rungs matching --amplitude off \
    --nn-database training,bundle,reference --style-classifier "$classifiers/style.mcl" --content-classifier "$classifiers/content.mcl" \
    -o "$out/eval-no-amplitude" --threads "$threads" -q
fi
say "recipe done: $out/model-ship.mocha (to ship), $out/eval/report.md, $out/eval-no-foot-ik/report.md, $out/eval-no-amplitude/report.md"
