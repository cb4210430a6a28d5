#!/usr/bin/env bash
# A tabletop model from scratch: 800 demonstrations of each of the 12 Table I presets with one
# random object, one or two distractors (reach, move left, move right, lift; data seed = the
# preset's place in that order, 1 to 12, kinematic arm), one model trained on them all, then its
# entry in models/models.json: 500 unseen scenes of seed 2026 for each of those presets and of
# the 2- and 3-action presets, whose scenes take the same tasks in turn.
#   mvae  -> models/tabletop.safetensors        from models/tabletop.train.toml (about 30 min)
#   mopoe -> models/tabletop-mopoe.safetensors  from models/tabletop-mopoe.train.toml (about 15 min)
#   mmvae -> models/tabletop-mmvae.safetensors  from models/tabletop-mmvae.train.toml (about 25 min)
# on 2 cores. All share the demonstrations. (MMVAE needs the image encoder FiLMed by the
# instruction: docs/training.md.)
#
# Usage: scripts/train_tabletop.sh [mvae|mopoe|mmvae] [OUT_DIR]   (re-running resumes the data and the training)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
mixing=${1:-mvae}
out=${2:-$root/runs/tabletop}
case $mixing in
  mvae) name=tabletop ;;
  mopoe) name=tabletop-mopoe ;;
  mmvae) name=tabletop-mmvae ;;
  *) echo "unknown mixing '$mixing': mvae, mopoe or mmvae" >&2; exit 2 ;;
esac
cargo build --release -p mmvae-lab --bin mmvae
mmvae=${CARGO_TARGET_DIR:-$root/target}/release/mmvae

trained=()
seed=0
for task in reach left right lift; do
  for scene in random 1distractor 2distractors; do
    seed=$((seed + 1))
    trained+=("$task-$scene")
    "$mmvae" data gen --preset "$task-$scene" --n 800 --seed "$seed" --arm kinematic \
      --out "$out/data/$task-$scene"
  done
done
# The folders in name order: the training set is their samples in this order, and the seeded
# train / validation split depends on it.
data=()
for dir in $(printf '%s\n' "${trained[@]}" | LC_ALL=C sort); do data+=(--data "$out/data/$dir"); done
run=$out/run-$mixing
resume=()
[ -f "$run/checkpoint.safetensors" ] && resume=(--resume)
RAYON_NUM_THREADS=1 "$mmvae" train --config "$root/models/$name.train.toml" "${data[@]}" \
  --out "$run" "${resume[@]}"
cp "$run/best.safetensors" "$root/models/$name.safetensors"
served=("${trained[@]}")
for scene in random 1distractor 2distractors; do
  served+=("right-lift-$scene" "right-left-lift-$scene")
done
cd "$root"
"$mmvae" catalog "models/$name.safetensors" --recipe "models/$name.train.toml" \
  --presets "$(IFS=,; echo "${served[*]}")" --trials 500 --seed 2026 --arm kinematic
