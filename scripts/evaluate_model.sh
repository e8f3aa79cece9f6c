#!/usr/bin/env bash
# Evaluates one model with the paper's protocol (drow detect + drow eval at 0.5 m and 0.3 m):
#   (i)  on the simulator's test split, per world and all worlds together;
#   (i') on the test worlds re-scanned by each sensor profile, per profile (where PROFILE_DATA exists);
#   (ii) on the real Leigh recordings ../shared/data/leigh/leigh_pos{1,2,3} (Hokuyo, persons
#        only: the honest sim-to-real figure; wheelchair/walker rows there have no labels).
#
#   scripts/evaluate_model.sh MODEL.onnx OUTDIR [SIM_DATA]
#
# SIM_DATA (argument or env, default runs/sim) is `drow sim --split` output: WORLD/test/ for
# each world (care/ office/ hall/), or a single dataset with test/. PROFILE_DATA (env, default
# SIM_DATA-profiles) is PROFILE/WORLD/test/ as scripts/train_all.sh makes it. LEIGH_DATA (env, default
# ../shared/data/leigh) is skipped with a message where absent; LEIGH_REGION (env) is the box
# of its labelled region (see below). THREADS (env, default 0 =
# all cores) is ONNX Runtime's thread count; REUSE_DETECTIONS=1 re-scores detection files
# already in OUTDIR instead of running the network again; DROW (env) the drow binary (default
# target/release/drow, built if missing).
#
# Writes into OUTDIR: SET.jsonl (detections), SET.json (drow eval --json), SET.txt (its
# table) for SET in sim-WORLD, sim-test, profile-PROFILE, leigh, leigh-region; and evaluation.json
# {"model", "name", "meta" (its drow metadata), "sets": {SET: eval JSON}} which scripts/model_card.py reads.
set -euo pipefail
usage() { echo "usage: scripts/evaluate_model.sh MODEL.onnx OUTDIR [SIM_DATA]" >&2; exit 2; }
[ $# -ge 2 ] && [ $# -le 3 ] || usage
model=$(realpath "$1")
out="$2"
cd "$(dirname "$0")/.."
sim="${3:-${SIM_DATA:-runs/sim}}"
leigh="${LEIGH_DATA:-../shared/data/leigh}"
threads="${THREADS:-0}"
[ -f "$model" ] || { echo "evaluate_model.sh: model $model does not exist" >&2; exit 1; }
if [ -z "${DROW:-}" ]; then
  DROW=target/release/drow
  [ -x "$DROW" ] || cargo build --release --bin drow
fi
mkdir -p "$out"

# The network over DATA... into NAME.jsonl (kept with REUSE_DETECTIONS=1): NAME DATA...
detect() {
  local name="$1"; shift
  if [ "${REUSE_DETECTIONS:-0}" = 1 ] && [ -s "$out/$name.jsonl" ]; then
    echo "evaluate_model.sh: re-scoring the existing $out/$name.jsonl (REUSE_DETECTIONS=1)" >&2
  else
    "$DROW" detect --model "$model" --data "$@" --out "$out/$name.jsonl" --threads "$threads"
  fi
}
# drow eval of detections against DATA... into NAME.json / NAME.txt: NAME DETECTIONS DATA...
score() {
  local name="$1" detections="$2"; shift 2
  "$DROW" eval --data "$@" --detections "$detections" --radius 0.5 --radius 0.3 --json "$out/$name.json" \
    | tee "$out/$name.txt"
}
evaluate() { detect "$@"; score "$1" "$out/$1.jsonl" "${@:2}"; }
# The detections of ALL.jsonl whose line contains PATTERN, scored against DATA...: NAME PATTERN ALL DATA...
score_part() {
  local name="$1" pattern="$2" all="$3"; shift 3
  grep -F "$pattern" "$all" > "$out/$name.jsonl" || true
  score "$name" "$out/$name.jsonl" "$@"
}
# WORLD of a WORLD/test/ folder.
world_of() { basename "$(dirname "$(realpath "$1")")"; }

# Links every WORLD/test/ sequence of its arguments into one folder VIEW as WORLD-NAME.*, so the
# network runs once and every name is unique (older datasets reused names across worlds): VIEW TEST...
link_view() {
  local view="$1"; shift
  rm -rf "$view"
  mkdir -p "$view"
  for w in "$@"; do
    local world
    world=$(world_of "$w")
    for f in "$w"/*; do ln -s "$(realpath "$f")" "$view/$world-$(basename "$f")"; done
  done
}

sets=()
worlds=()
if [ -d "$sim/test" ]; then
  worlds=("$sim/test")
else
  for d in "$sim"/*/test; do [ -d "$d" ] && worlds+=("$d"); done
fi
if [ ${#worlds[@]} -eq 0 ]; then
  echo "evaluate_model.sh: no test split under $sim (expected WORLD/test/ or test/; set SIM_DATA)" >&2
  exit 1
fi
view="$out/sim-test-data"
link_view "$view" "${worlds[@]}"
echo "== sim test split, all worlds: ${worlds[*]}"
evaluate sim-test "$view"
sets+=(sim-test)
if [ ${#worlds[@]} -gt 1 ]; then
  for w in "${worlds[@]}"; do
    world=$(world_of "$w")
    echo "== sim test split, $world"
    score_part "sim-$world" "\"sequence\":\"$world-" "$out/sim-test.jsonl" "$view/$world"-*.csv
    sets+=("sim-$world")
  done
fi

# The same test worlds scanned by each profile (scripts/train_all.sh step 1b): how one model
# serves every scanner, compared on the same scenes.
profile_data="${PROFILE_DATA:-$sim-profiles}"
profile_tests=()
for d in "$profile_data"/*/*/test; do [ -d "$d" ] && profile_tests+=("$d"); done
if [ ${#profile_tests[@]} -gt 0 ]; then
  pview="$out/profile-test-data"
  link_view "$pview" "${profile_tests[@]}"
  echo "== test worlds per sensor profile: $profile_data"
  detect profile-test "$pview"
  for d in "$profile_data"/*/; do
    profile=$(basename "$d")
    echo "== test worlds scanned by $profile"
    score_part "profile-$profile" "_$profile\"" "$out/profile-test.jsonl" "$pview"/*_"$profile".csv
    sets+=("profile-$profile")
  done
else
  echo "evaluate_model.sh: no per-profile test data under $profile_data (scripts/train_all.sh step 1b makes it): per-profile figures skipped" >&2
fi

if [ -f "$leigh/leigh_pos1.csv" ]; then
  echo "== real: $leigh/leigh_pos{1,2,3}"
  real=("$leigh/leigh_pos1" "$leigh/leigh_pos2" "$leigh/leigh_pos3")
  evaluate leigh "${real[@]}"
  sets+=(leigh)
  # Only the people inside one region of these recordings were labelled; furniture outside it
  # counts as false positives above. The same detections scored inside the region: the box
  # around every label, grown by the 0.5 m matching radius.
  region="${LEIGH_REGION:--0.9,1.6,-0.3,5.5}"
  echo "== real, labelled region only: x,x,y,y = $region"
  score leigh-region "$out/leigh.jsonl" "${real[@]}" --region="$region"
  sets+=(leigh-region)
else
  echo "evaluate_model.sh: SKIPPED the real-data evaluation: $leigh/leigh_pos1.csv is absent" >&2
fi

# The venv's Python (with the onnx package) also records the model's `drow` metadata.
py=python3; [ -x .venv/bin/python ] && py=.venv/bin/python
"$py" - "$model" "$out" "${sets[@]}" <<'EOF'
"""Collects the eval JSONs into evaluation.json and prints the summary table."""
import json, os, sys
model, out, sets = sys.argv[1], sys.argv[2], sys.argv[3:]
name = os.path.basename(model)[: -len(".onnx")] if model.endswith(".onnx") else os.path.basename(model)
evals = {s: json.load(open(os.path.join(out, s + ".json"))) for s in sets}
try:
    import onnx
    meta = json.loads({p.key: p.value for p in onnx.load(model, load_external_data=False).metadata_props}["drow"])
except Exception as err:  # no onnx package: the card falls back to the model name
    print(f"evaluate_model.sh: model metadata not recorded ({err})", file=sys.stderr)
    meta = None
json.dump({"model": model, "name": name, "meta": meta, "sets": evals}, open(os.path.join(out, "evaluation.json"), "w"), indent=2)
pct = lambda v: "-" if v is None else f"{100 * v:.1f}"
print(f"\n{name}: AUC / peak-F1 / EER in percent")
print(f"{'set':<12} {'radius':>6} {'class':<11} {'labels':>7} {'AUC':>6} {'peak-F1':>8} {'EER':>6}")
for s, e in evals.items():
    for r in e["results"]:
        for c in ("wheelchair", "walker", "person", "agnostic"):
            m = r["classes"][c]
            if m["labels"]:
                print(f"{s:<12} {r['radius']:>6} {c:<11} {m['labels']:>7} {pct(m['auc']):>6} {pct(m['peak_f1']):>8} {pct(m['eer']):>6}")
print(f"wrote {os.path.join(out, 'evaluation.json')}")
EOF
