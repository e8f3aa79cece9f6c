#!/usr/bin/env bash
# The paper's protocol on the real DROW v2 dataset (Beyer et al., RA-L 2018; SICK S300 at leg
# height, 450 beams over 225 degrees, 5% of frames labelled), for users who have it:
#
#   scripts/train_drow_v2.sh DROW_V2_DIR [OUT_DIR] [--gpu] [--models a,b]
#
# DROW_V2_DIR holds train/ val/ test/ of .csv .wp .wc .wa .odom2 (the dataset as published).
# Per model (default drow3-t1 and drow3-lf-t5: the paper's single-scan and its best
# late-fusion T=5 network with odometry-corrected cutouts; drow3-ef-t5 also possible):
# shards from train/ (validation shards from val/), training, voting tuned on val/ (the paper
# tuned it with hyperopt on the validation set), evaluation on test/ at 0.5 m and 0.3 m.
# Results in OUT_DIR (default runs/drow-v2)/NAME/. Sizes: STEPS (CPU 2000, --gpu 40000),
# NEGATIVES (background beams per labelled frame, default all), TUNE_TRIALS=300, THREADS=0.
set -euo pipefail
usage() { echo "usage: scripts/train_drow_v2.sh DROW_V2_DIR [OUT_DIR] [--gpu] [--models a,b]" >&2; exit 2; }
[ $# -ge 1 ] || usage
data=$(realpath "$1"); shift
out=runs/drow-v2
if [ $# -gt 0 ] && [ "${1#--}" = "$1" ]; then out="$1"; shift; fi
gpu=0; models=drow3-t1,drow3-lf-t5
while [ $# -gt 0 ]; do
  case "$1" in
    --gpu) gpu=1 ;;
    --models) models="$2"; shift ;;
    *) usage ;;
  esac
  shift
done
cd "$(dirname "$0")/.."
for split in train val test; do
  ls "$data/$split"/*.csv >/dev/null 2>&1 || { echo "train_drow_v2.sh: no $data/$split/*.csv (expected train/ val/ test/)" >&2; exit 1; }
done
py=.venv/bin/python
[ -x "$py" ] || { echo "train_drow_v2.sh: $py is missing: run scripts/setup.sh --train" >&2; exit 1; }
cargo build --release --bin drow
drow=target/release/drow
threads="${THREADS:-0}"; trials="${TUNE_TRIALS:-300}"
if [ "$gpu" = 1 ]; then steps="${STEPS:-40000}"; device=cuda; else steps="${STEPS:-2000}"; device=cpu; fi
negatives=(); [ -n "${NEGATIVES:-}" ] && negatives=(--negatives-per-frame "$NEGATIVES")
mkdir -p "$out"
say() { echo "[train_drow_v2 $(date +%H:%M:%S)] $*" >&2; }

IFS=, read -r -a names <<< "$models"
for name in "${names[@]}"; do
  case "$name" in
    drow3-t1) t=1; fusion=none; flags=() ;;
    drow3-lf-t5) t=5; fusion=late; flags=(--time-steps 5 --odometry rotation) ;;
    drow3-ef-t5) t=5; fusion=early; flags=(--time-steps 5 --odometry rotation) ;;
    *) echo "train_drow_v2.sh: unknown model '$name'" >&2; exit 2 ;;
  esac
  for split in train val; do
    dir="$out/shards-t$t-$split"
    if [ ! -f "$dir/manifest.json" ]; then
      say "exporting $dir"
      "$drow" dataset export --data "$data/$split" --out "$dir" --sensor sick-s300 --seed 1 "${negatives[@]}" "${flags[@]}"
    fi
  done
  dir="$out/$name"
  say "training $name ($fusion, T=$t, $steps steps on $device)"
  "$py" scripts/train/train.py --shards "$out/shards-t$t-train" --val-shards "$out/shards-t$t-val" --out "$dir" \
    --name "$name" --fusion "$fusion" --steps "$steps" --device "$device" --seed 0
  say "tuning the voting of $name on val/"
  "$drow" tune-voting --model "$dir/$name.onnx" --data "$data/val" --sensor sick-s300 --trials "$trials" --seed 0 \
    --threads "$threads" --in-place --also "$dir/$name-int8.onnx" | tee "$dir/tune-voting.txt"
  for variant in "$name" "$name-int8"; do
    say "evaluating $variant on test/"
    ev="$dir/eval-drow-v2${variant#$name}"
    mkdir -p "$ev"
    "$drow" detect --model "$dir/$variant.onnx" --data "$data/test" --sensor sick-s300 --threads "$threads" \
      --out "$ev/test.jsonl"
    "$drow" eval --data "$data/test" --sensor sick-s300 --detections "$ev/test.jsonl" --radius 0.5 --radius 0.3 \
      --json "$ev/test.json" --plot "$ev/test.png" | tee "$ev/test.txt"
  done
done
say "done: $out"
