#!/usr/bin/env bash
# A shipped multi-preset model from scratch: its demonstrations (kinematic arm, 800 of each
# preset it trains on, 1,600 for MoPoE's +insert and +close and for tabletop-mmvae[-mse]; data seed = the preset's
# place in its family's list, from 1), one training run of models/NAME.train.toml on them all,
# the model copied to models/NAME.safetensors, then its entry in models/models.json (500 unseen
# scenes of seed 2026 of every preset it serves, kinematic and motor-driven arm).
#
#   tabletop, tabletop-mopoe, tabletop-mmvae: the 12 Table I presets with one random object, one
#     or two distractors (reach, move left, move right, lift, in that order); they also serve the
#     2- and 3-action presets of those layouts, whose scenes take the same tasks in turn.
#     About 30, 15 and 50 minutes (tabletop-mmvae on its 1,600 demonstrations a preset).
#   tabletop-fixed, tabletop-fixed-mmvae: the four single-action presets with the object at its
#     fixed place; they also serve its 2- and 3-action presets. About 15 minutes each.
#   drawer-reach, drawer-lift, drawer-insert, drawer-close (and their -mopoe, -mmvae): one Table II
#     task (reach, +lift, +insert into the drawer, +close it) on its three variabilities,
#     Var. 3 with the robot base moving. About 5 to 10 minutes.
#   Any NAME-mse (tabletop-mse, tabletop-fixed-mmvae-mse, drawer-close-mopoe-mse, ...): NAME's
#     recipe and data with the plain squared-error loss, the paper's loss comparison.
# On 2 cores with `workers = 2`. Models of one family share the demonstrations.
#
# Usage: scripts/train_shipped.sh NAME [OUT_DIR]   (re-running resumes the data and the training)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
name=${1:?usage: scripts/train_shipped.sh NAME [OUT_DIR] (a models/NAME.train.toml)}
recipe=$root/models/$name.train.toml
[ -f "$recipe" ] || { echo "no recipe $recipe" >&2; exit 2; }

served=()
case $name in
  tabletop-fixed | tabletop-fixed-*)
    family=tabletop-fixed
    trained=(reach-fixed left-fixed right-fixed lift-fixed)
    served+=(right-lift-fixed right-left-lift-fixed)
    ;;
  tabletop | tabletop-*)
    family=tabletop
    for task in reach left right lift; do
      for scene in random 1distractor 2distractors; do trained+=("$task-$scene"); done
    done
    for scene in random 1distractor 2distractors; do
      served+=("right-lift-$scene" "right-left-lift-$scene")
    done
    # MoPoE's model serves the fixed-object presets too (100 % on each); MVAE's and MMVAE's
    # scored 62-84 % on some of them, and tabletop-fixed[-mmvae] serve those.
    if [ "${name%-mse}" = tabletop-mopoe ]; then
      for task in reach left right lift right-lift right-left-lift; do served+=("$task-fixed"); done
    fi
    ;;
  drawer-*)
    task=${name#drawer-}
    task=${task%-mse}
    task=${task%-mopoe}
    task=${task%-mmvae}
    case $task in
      reach) family=reach ;;
      lift) family=reach-lift ;;
      insert) family=reach-lift-insert ;;
      close) family=reach-lift-insert-close ;;
      *) echo "unknown drawer task '$task': reach, lift, insert or close" >&2; exit 2 ;;
    esac
    trained=("$family-var1" "$family-var2" "$family-var3")
    ;;
  *) echo "unknown model family of '$name': tabletop* or drawer-*" >&2; exit 2 ;;
esac
out=${2:-$root/runs/$family}
# 1,600 demonstrations a preset (an MSE twin's as its model's, docs/training.md): at 800 per
# variability MoPoE's +insert and +close fell short of 90 % on Var. 3 (1,600 did not help MVAE's
# or MMVAE's +close), and MMVAE's tabletop model holds its moves among distractors under the
# authors' code on 1,600.
n=800
case ${name%-mse} in drawer-close-mopoe | drawer-insert-mopoe | tabletop-mmvae) n=1600 ;; esac

cargo build --release -p mmvae-lab --bin mmvae
mmvae=${CARGO_TARGET_DIR:-$root/target}/release/mmvae

for i in "${!trained[@]}"; do
  "$mmvae" data gen --preset "${trained[$i]}" --n $n --seed $((i + 1)) --arm kinematic \
    --out "$out/data-$n/${trained[$i]}"
done
# The folders in name order: the training set is their samples in this order, and the seeded
# train / validation split depends on it.
data=()
for dir in $(printf '%s\n' "${trained[@]}" | LC_ALL=C sort); do data+=(--data "$out/data-$n/$dir"); done
run=$out/run-$name
resume=()
[ -f "$run/checkpoint.safetensors" ] && resume=(--resume)
RAYON_NUM_THREADS=1 "$mmvae" train --config "$recipe" "${data[@]}" --out "$run" "${resume[@]}"
cp "$run/best.safetensors" "$root/models/$name.safetensors"
cd "$root"
presets=("${trained[@]}" "${served[@]}")
for arm in kinematic motors; do
  "$mmvae" catalog "models/$name.safetensors" --recipe "models/$name.train.toml" \
    --presets "$(IFS=,; echo "${presets[*]}")" --trials 500 --seed 2026 --arm $arm
done
