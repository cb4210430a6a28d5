#!/usr/bin/env bash
# The test scenes of models/checksums.txt: test scene 0 of seed 1 of each preset below, as
# `mmvae scene` writes it (scene.ppm, instruction.txt, scene.json; not scene.png, the same image
# again). Rerun after a change to the simulator's scenes or camera, then regenerate the checksums
# (docs/model-format.md, "Numerics").
set -euo pipefail
cd "$(dirname "$0")/../.."
for preset in reach-fixed reach-random reach-1distractor left-2distractors; do
  cargo run -q -p mmvae-lab --bin mmvae -- scene --preset "$preset" --seed 1 --index 0 \
    -o "models/scenes/$preset"
  rm "models/scenes/$preset/scene.png"
done
