#!/usr/bin/env bash
# Latency side by side, batch 1, on random-weight models of the reach-fixed and paper configs:
# our runtime through the C ABI (bench_c.c, pinned to core 1), then from Python: ONNX Runtime
# with 1 thread (core 1) and 2 threads (cores 0-1), and our runtime through ctypes and through
# the Python package (core 1).
# Prints each figure's line after the `uptime` it ran under (the machine is shared).
#   bench/peers/speed.sh            CALLS=10000 by default; PEERS_VENV=DIR reuses a venv;
#                                   TORCH_VENV=DIR (a venv with torch) adds PyTorch eager
#                                   RT=1 (root): the core-1 runs under real-time scheduling
#                                   (SCHED_FIFO 50, RT throttling off meanwhile), so no other
#                                   process of the machine preempts them; the host still can
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
calls=${CALLS:-10000}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export PYTHONDONTWRITEBYTECODE=1

venv=${PEERS_VENV:-$work/venv}
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$here/requirements.txt"
fi
# The Python package (release wheel, as `pip install ./python` gives a user): speed.py times it.
"$venv/bin/python" -c "import mmvae" 2>/dev/null ||
  "$venv/bin/pip" install --quiet --disable-pip-version-check "$root/python"

cargo build --quiet --release -p mmvae-ffi
cargo build --quiet -p mmvae-runtime --example synth_model
target=${CARGO_TARGET_DIR:-$root/target}
lib=$target/release
cc -std=c11 -O2 -Wall -Wextra -Werror -pedantic -Iinclude "$here/bench_c.c" \
  -L"$lib" -Wl,-rpath,"$lib" -lmmvae -lm -o "$work/bench_c"

pin=(taskset -c 1)
if [ "${RT:-0}" = 1 ]; then
  throttle=$(cat /proc/sys/kernel/sched_rt_runtime_us)
  echo -1 > /proc/sys/kernel/sched_rt_runtime_us
  trap 'echo "$throttle" > /proc/sys/kernel/sched_rt_runtime_us; rm -rf "$work"' EXIT
  pin=(chrt -f 50 taskset -c 1)
fi

models=()
for config in reach-fixed paper; do
  "$target/debug/examples/synth_model" "$here/configs/$config.json" 1 "$work/$config.safetensors"
  models+=("$work/$config.safetensors")
done

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
for m in "${models[@]}"; do
  for path in generate caption; do
    echo "uptime: $(uptime)"
    echo "$(basename "$m" .safetensors): $(taskset -c 1 "$work/bench_c" "$m" "$calls" "$path")"
    (cd "$here" && taskset -c 1 "$venv/bin/python" package_speed.py "$m" "$calls" "$path")
  done
done
cd "$here"
echo "uptime: $(uptime)"
"${pin[@]}" "$venv/bin/python" speed.py --lib "$lib/libmmvae.so" --threads 1 --calls "$calls" "${models[@]}"
echo "uptime: $(uptime)"
taskset -c 0,1 "$venv/bin/python" speed.py --lib "$lib/libmmvae.so" --threads 2 --calls "$calls" "${models[@]}"
echo "uptime: $(uptime)"
if [ -n "${TORCH_VENV:-}" ]; then
  "${pin[@]}" "$TORCH_VENV/bin/python" torch_peer.py speed --threads 1 --calls "$calls" \
    --lib "$lib/libmmvae.so" "${models[@]}"
  echo "uptime: $(uptime)"
  taskset -c 0,1 "$TORCH_VENV/bin/python" torch_peer.py speed --threads 2 --calls "$calls" "${models[@]}"
  echo "uptime: $(uptime)"
fi
