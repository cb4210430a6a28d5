#!/usr/bin/env bash
# models/tabletop.safetensors from scratch: 800 demonstrations of each of the 12 Table I presets
# with one random object, one or two distractors (reach, move left, move right, lift; data seed
# = the preset's place in that order, 1 to 12, kinematic arm), one model trained on them all with
# models/tabletop.train.toml (about 30 minutes on 2 cores), then its entry in models/models.json
# (500 unseen scenes of seed 2026 for each preset).
#
# Usage: scripts/train_tabletop.sh [OUT_DIR]   (re-running resumes the data and the training)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/runs/tabletop}
cargo build --release -p mmvae-lab --bin mmvae
mmvae=${CARGO_TARGET_DIR:-$root/target}/release/mmvae

presets=()
seed=0
for task in reach left right lift; do
  for scene in random 1distractor 2distractors; do
    seed=$((seed + 1))
    presets+=("$task-$scene")
    "$mmvae" data gen --preset "$task-$scene" --n 800 --seed "$seed" --arm kinematic \
      --out "$out/data/$task-$scene"
  done
done
# The folders in name order: the training set is their samples in this order, and the seeded
# train / validation split depends on it.
data=()
for dir in $(printf '%s\n' "${presets[@]}" | LC_ALL=C sort); do data+=(--data "$out/data/$dir"); done
resume=()
[ -f "$out/run/checkpoint.safetensors" ] && resume=(--resume)
RAYON_NUM_THREADS=1 "$mmvae" train --config "$root/models/tabletop.train.toml" "${data[@]}" \
  --out "$out/run" "${resume[@]}"
cp "$out/run/best.safetensors" "$root/models/tabletop.safetensors"
cd "$root"
"$mmvae" catalog models/tabletop.safetensors --recipe models/tabletop.train.toml \
  --presets "$(IFS=,; echo "${presets[*]}")" --trials 500 --seed 2026 --arm kinematic
