#!/usr/bin/env bash
# The main job, end to end at small scale: generate demonstrations in the Rapier simulator,
# train the cpu-small MVAE with the sigma-VAE loss (candle), export the model file, and
# evaluate it closed-loop (runtime generates, simulator executes and judges).
#
# Usage: scripts/demo.sh [OUT_DIR]   (environment: PRESET, N, EPOCHS, TRIALS)
# Re-running resumes: finished dataset shards and the training checkpoint are kept.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/runs/demo}
preset=${PRESET:-reach-fixed}
n=${N:-300}
epochs=${EPOCHS:-3}
trials=${TRIALS:-50}

# The dev profile optimises the numeric dependencies (see Cargo.toml) and shares the test build.
cargo build -p mmvae-lab --bin mmvae
mmvae=${CARGO_TARGET_DIR:-$root/target}/debug/mmvae
mkdir -p "$out"

"$mmvae" data gen --preset "$preset" --n "$n" --seed 1 --out "$out/data"
# Batches of 16: 300 demonstrations give 17 optimiser steps an epoch instead of 5 at 64.
sed "s/^epochs = .*/epochs = $epochs/; s/^batch_size = .*/batch_size = 16/" \
  "$root/trainer/configs/cpu-small.toml" > "$out/cpu-small.toml"
resume=()
[ -f "$out/run/checkpoint.safetensors" ] && resume=(--resume)
"$mmvae" train --config "$out/cpu-small.toml" --data "$out/data" --out "$out/run" "${resume[@]}"
"$mmvae" export "$out/run" -o "$out/model.safetensors"
"$mmvae" eval "$out/model.safetensors" --preset "$preset" --trials "$trials" --seed 2 --out "$out/eval"

# Language choosing the object: the shipped tabletop model (models/models.json) on unseen scenes
# with three objects, the instruction naming the action and one of them; one line per drawn
# scene says what the instruction named, where the grasp point went and the verdicts (pictures
# in $out/distractor/episodes/).
"$mmvae" eval "$root/models/tabletop.safetensors" --preset left-2distractors \
  --trials "$trials" --seed 2 --arm kinematic --render 3 --out "$out/distractor"
