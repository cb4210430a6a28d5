#!/usr/bin/env bash
# Training throughput of the candle trainer beside PyTorch eager in one sitting, then the wall time
# of `mmvae train` on the reach + 1 distractor cell of lab/grids/grid-distractors.toml.
#
# Usage: TORCH_VENV=/work/venv-torch bench/train_speed.sh [OUT_DIR]
#   (environment: STEPS (default 5), WARMUP untimed steps before them (default 3), ROUNDS
#    (default 2), E2E=0 skips the `mmvae train` run,
#    WORKERS_E2E (default 2), BASELINE_BENCH: another build's `train_speed` binary, timed after ours
#    in every round, whose rates the table sets beside ours)
# Needs a venv with torch and bench/peers/requirements.txt (bench/peers/README.md). The candle
# figures are `train_speed` (bench/benches): samples/s of whole optimiser steps (noise,
# objective, backward, Adam) on a 32-sample synthetic batch; "threads" is the data-parallel
# worker count, each worker's kernels on one thread (RAYON_NUM_THREADS=1), pinned to as many
# cores. torch runs the same models, objectives and batch (`torch_train.py speed`) with
# torch.set_num_threads. Rounds alternate candle and torch so that a change in the machine's
# load hits both.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/runs/train-speed}
steps=${STEPS:-5}
warmup=${WARMUP:-3}
rounds=${ROUNDS:-2}
venv=${TORCH_VENV:?set TORCH_VENV to a venv with torch (bench/peers/README.md)}
target=${CARGO_TARGET_DIR:-$root/target}
mkdir -p "$out"

cargo build --release -p mmvae-lab --bin mmvae
cargo build --release -p mmvae-bench --example loss_of_batch
bench=$(cargo bench -p mmvae-bench --bench train_speed --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "train_speed" and m.get("executable"):
        print(m["executable"])')

# The seeded models and batches both sides train on, and the check that they compute the same
# loss and gradients (exit 1 on any difference past the bounds of bench/peers/README.md).
"$target/release/examples/loss_of_batch" "$out/cases" > "$out/loss_of_batch.txt"
(cd "$root/bench/peers" && "$venv/bin/python" torch_train.py check "$out/cases") | tee "$out/check.txt"

cpus() { [ "$1" = 1 ] && echo 1 || echo "0-$(($1 - 1))"; }
: > "$out/speed.txt"
for round in $(seq "$rounds"); do
  for threads in 1 2; do
    for recipe in cpu-small paper; do
      RAYON_NUM_THREADS=1 BENCH_WORKERS=$threads BENCH_STEPS=$steps BENCH_WARMUP=$warmup BENCH_RECIPES=$recipe \
        taskset -c "$(cpus "$threads")" "$bench" | sed "s/^/round $round candle-${threads}t /" |
        tee -a "$out/speed.txt"
      if [ -n "${BASELINE_BENCH:-}" ]; then
        RAYON_NUM_THREADS=1 BENCH_WORKERS=$threads BENCH_STEPS=$steps BENCH_WARMUP=$warmup BENCH_RECIPES=$recipe \
          taskset -c "$(cpus "$threads")" "$BASELINE_BENCH" | sed "s/^/round $round baseline-${threads}t /" |
          tee -a "$out/speed.txt"
      fi
    done
    (cd "$root/bench/peers" && taskset -c "$(cpus "$threads")" "$venv/bin/python" torch_train.py \
      speed --threads "$threads" --steps "$steps" --warmup "$warmup" "$out/cases") | sed "s/^/round $round /" |
      tee -a "$out/speed.txt"
  done
done
python3 "$root/bench/train_speed_table.py" "$out/speed.txt" | tee "$out/table.md"

[ "${E2E:-1}" = 0 ] && exit 0
# `mmvae train` on the grid cell: its data (600 demonstrations, seed 1, kinematic arm) and its
# config (cpu-small, 40 epochs in batches of 16, the [train] keys of lab/grids/grid-distractors.toml),
# with WORKERS_E2E workers.
workers=${WORKERS_E2E:-2}
"$target/release/mmvae" data gen --preset reach-1distractor --n 600 --seed 1 --arm kinematic \
  --out "$out/e2e-data"
sed "s/^epochs = .*/epochs = 40/; s/^batch_size = .*/batch_size = 16/; s/^k = 4$/k = 4\n\
test_path_weight = 16.0\nlr_warmup_epochs = 2.0\nobject_positions_weight = 256.0\nworkers = $workers/" "$root/trainer/configs/cpu-small.toml" > "$out/e2e.toml"
rm -rf "$out/e2e-run"
start=$(date +%s.%N)
RAYON_NUM_THREADS=1 taskset -c "$(cpus "$workers")" "$target/release/mmvae" train \
  --config "$out/e2e.toml" --data "$out/e2e-data" --out "$out/e2e-run" 2> "$out/e2e.log"
echo "mmvae train, reach-1distractor cell, $workers workers: $(python3 -c "import time; print(f'{time.time() - $start:.0f}')") s" |
  tee "$out/e2e.txt"
