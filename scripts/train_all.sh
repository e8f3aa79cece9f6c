#!/usr/bin/env bash
# The recipe that produced the shipped models, end to end:
#   1. simulated data: three worlds with disjoint train/ val/ test/ splits, every sensor profile;
#   2. training shards of Rust-built cutouts (drow dataset export), T=1 and T=5;
#   3. training + ONNX export (fp32 and int8) with scripts/train/train.py;
#   4. voting tuned on the validation split (drow tune-voting), written into both models;
#   5. evaluation on the test split and the real Leigh recordings (scripts/evaluate_model.sh);
#   6. the models, parity files and reports copied into models/ (with --install).
#
#   scripts/train_all.sh [--gpu] [--bf16] [--runs DIR] [--models a,b] [--install] [--skip-sim]
#
#   --gpu        train on CUDA, with longer runs (GPU_STEPS, default 20000) and bigger data
#   --bf16       train with bfloat16 autocast (train.py --precision bf16): about 2x faster on
#                CPUs with AMX or AVX-512 BF16; the models are exported in fp32 either way
#   --runs DIR   work directory (default runs/); data in DIR/sim (per-profile test data in
#                DIR/sim-profiles), shards in DIR/shards-*,
#                models in DIR/MODEL/, evaluations in DIR/MODEL/eval[-int8]/
#   --models L   comma list among drow3-t1, drow3-lf-t5, drow3-mf-t5, drow3-ef-t5 (default: drow3-t1,drow3-lf-t5);
#                each may end in -wNN (width NN/100, train.py --width) and then -kd (distilled from
#                models/BASE.onnx, train.py --teacher): drow3-lf-t5-w25-kd
#   --install    copy the results into models/ (the lead commits them)
#   --skip-sim   reuse DIR/sim, DIR/sim-profiles and the shards if they exist
#
# Every size is an environment variable (defaults = the CPU recipe of the shipped models):
#   SEQ_CARE=16 SEQ_OFFICE=6 SEQ_HALL=6 FRAMES=1500 PROFILE_FRAMES=500 LABEL_EVERY=5 NEGATIVES=200
#   STEPS=6000 (CPU, T=1) / T5_STEPS=5000 (CPU, T=5) / GPU_STEPS=20000, TUNE_TRIALS=200,
#   THREADS=0 (all cores), TUNE_T5=1 (0: keep the paper's voting for T=5 models; tuning runs
#   the T=5 network on every validation frame, ~20 minutes on 2 CPU cores)
set -euo pipefail
cd "$(dirname "$0")/.."

gpu=0; precision=fp32; runs=runs; models=drow3-t1,drow3-lf-t5; install=0; skip_sim=0
while [ $# -gt 0 ]; do
  case "$1" in
    --gpu) gpu=1 ;;
    --bf16) precision=bf16 ;;
    --runs) runs="$2"; shift ;;
    --models) models="$2"; shift ;;
    --install) install=1 ;;
    --skip-sim) skip_sim=1 ;;
    -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
    *) echo "train_all.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
  shift
done

scale=1; [ "$gpu" = 1 ] && scale="${GPU_DATA_SCALE:-2}"
seq_care=$(( ${SEQ_CARE:-16} * scale )); seq_office=$(( ${SEQ_OFFICE:-6} * scale )); seq_hall=$(( ${SEQ_HALL:-6} * scale ))
frames="${FRAMES:-1500}"; label_every="${LABEL_EVERY:-5}"; negatives="${NEGATIVES:-200}"
threads="${THREADS:-0}"; trials="${TUNE_TRIALS:-200}"
if [ "$gpu" = 1 ]; then steps="${GPU_STEPS:-20000}"; device=cuda; else steps="${STEPS:-6000}"; device=cpu; fi
py=.venv/bin/python
[ -x "$py" ] || { echo "train_all.sh: $py is missing: run scripts/setup.sh --train" >&2; exit 1; }
cargo build --release --bin drow
drow=target/release/drow
sim="$runs/sim"
say() { echo "[train_all $(date +%H:%M:%S)] $*" >&2; }

# 1. Simulated data: the care-home aisle (seed 1) has most sequences; office (2) and the open
#    hall (3) add other layouts. Labelled every LABEL_EVERY-th frame, all sensor profiles mixed.
worlds=("care care-home-aisle 1 $seq_care" "office office 2 $seq_office" "hall open-hall 3 $seq_hall")
if [ "$skip_sim" = 0 ] || [ ! -d "$sim/care" ]; then
  rm -rf "$sim"
  say "simulating into $sim"
  for w in "${worlds[@]}"; do
    read -r dir world seed sequences <<< "$w"
    "$drow" sim --out "$sim/$dir" --world "$world" --split --sequences "$sequences" --frames "$frames" --seed "$seed" \
      --profile mix --label-every "$label_every"
  done
fi
# 1b. The same test worlds re-scanned by each built-in profile (PROFILE_FRAMES scans each), so the
#     per-profile figures of the model cards compare the sensors on the same scenes.
profile_data="$runs/sim-profiles"
if [ "$skip_sim" = 0 ] || [ ! -d "$profile_data" ]; then
  rm -rf "$profile_data"
  say "re-scanning the test worlds per sensor profile into $profile_data"
  for profile in $("$drow" sensors | awk 'NR > 1 { print $1 }'); do
    for w in "${worlds[@]}"; do
      read -r dir world seed sequences <<< "$w"
      "$drow" sim --out "$profile_data/$profile/$dir" --world "$world" --split --only-split test --sequences "$sequences" \
        --frames "${PROFILE_FRAMES:-500}" --seed "$seed" --profile "$profile" --label-every "$label_every" >&2
    done
  done
fi
"$drow" sim --stats "$sim/care/train" >&2

# 2. Shards: T and cutout flags per model.
base_of() { # NAME -> the architecture without its -wNN width and -kd distillation suffixes
  local name="${1%-kd}"
  echo "${name%-w[0-9][0-9]}"
}
shards_for() { # NAME -> shard dir, exporting it first if missing
  local t=1 flags=()
  case "$(base_of "$1")" in
    drow3-t1) ;;
    drow3-lf-t5|drow3-mf-t5|drow3-ef-t5) t=5; flags=(--time-steps 5 --odometry rotation) ;;
    *) echo "train_all.sh: unknown model '$1' (drow3-t1, drow3-lf-t5, drow3-mf-t5, drow3-ef-t5)" >&2; exit 2 ;;
  esac
  local dir="$runs/shards-t$t"
  if [ "$skip_sim" = 0 ] || [ ! -f "$dir/manifest.json" ]; then
    rm -rf "$dir"
    say "exporting $dir"
    "$drow" dataset export --data "$sim" --out "$dir" --negatives-per-frame "$negatives" --seed 1 "${flags[@]}" >&2
  fi
  echo "$dir"
}

IFS=, read -r -a names <<< "$models"
for name in "${names[@]}"; do
  shards=$(shards_for "$name")
  fusion=none
  case "$name" in *-lf-*) fusion=late ;; *-mf-*) fusion=mid ;; *-ef-*) fusion=early ;; esac
  dir="$runs/$name"

  # 3. Training and export. drow3-t1 gained on every class and most on the real scans from 2000
  #    to 6000 steps; 12000 gained on the simulator only and lost on the real scans
  #    (docs/sim-to-real.md). A late-fusion T=5 step costs ~2.5x a T=1 step on the CPU (0.65-0.8 s
  #    vs 0.26 s as train.py logs them on 2 VNNI cores; 5000 steps took 64 min); drow3-lf-t5 gained
  #    on the real scans up to 5000 steps: Leigh person AUC 30.7 / 37.2 / 43.5 / 40.4 after
  #    1000 / 2500 / 5000 / 10000 (bf16). A gentler decay (to 1e-5), fewer validation cutouts.
  model_steps="$steps"; extra=()
  if [ "$fusion" != none ] && [ "$gpu" = 0 ]; then
    model_steps="${T5_STEPS:-5000}"; extra=(--lr-final 1e-5 --val-max 30000)
  fi
  if [[ "${name%-kd}" =~ -w([0-9][0-9])$ ]]; then extra+=(--width "0.${BASH_REMATCH[1]}"); fi
  if [[ "$name" == *-kd ]]; then extra+=(--teacher "models/$(base_of "$name").onnx"); fi
  say "training $name ($fusion fusion, $model_steps steps on $device)"
  "$py" scripts/train/train.py --shards "$shards" --out "$dir" --name "$name" --fusion "$fusion" \
    --steps "$model_steps" --device "$device" --precision "$precision" --seed 0 "${extra[@]}"

  # 4. Voting tuned on the validation split (fp32 outputs), copied into the int8 model.
  if [ "$fusion" = none ] || [ "${TUNE_T5:-1}" = 1 ]; then
    say "tuning the voting of $name"
    "$drow" tune-voting --model "$dir/$name.onnx" --data "$sim"/*/val --trials "$trials" --seed 0 \
      --threads "$threads" --in-place --also "$dir/$name-int8.onnx" | tee "$dir/tune-voting.txt"
  fi

  # 5. Evaluation, fp32 and int8.
  export THREADS="$threads" DROW="$drow" PROFILE_DATA="$profile_data"
  scripts/evaluate_model.sh "$dir/$name.onnx" "$dir/eval" "$sim"
  scripts/evaluate_model.sh "$dir/$name-int8.onnx" "$dir/eval-int8" "$sim"

  # 6. Into models/.
  if [ "$install" = 1 ]; then
    cp "$dir/$name.onnx" "$dir/$name-int8.onnx" "$dir/$name".parity-*.npy "$dir/$name-int8".parity-*.npy \
       "$dir/$name.report.json" models/
    cp "$dir/eval/evaluation.json" "models/$name.evaluation.json"
    cp "$dir/eval-int8/evaluation.json" "models/$name-int8.evaluation.json"
    say "installed $name into models/"
  fi
done
say "done; model cards: python3 scripts/model_card.py --report DIR/NAME.report.json --eval DIR/eval --eval-int8 DIR/eval-int8"
