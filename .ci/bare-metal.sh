#!/usr/bin/env bash
# CI: the runtime builds for the bare-metal targets without std, and the firmware of
# examples/bare-metal generates, on QEMU's AArch64 virt board (NEON) and its Cortex-M7
# mps2-an500 board (scalar), the trajectory bits models/checksums.txt holds (docs/embedded.md).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never

t0=$(date +%s)
stamp() { echo "ci bare-metal: $1 after $(( $(date +%s) - t0 )) s"; }

# Debian's qemu-system-arm holds both qemu-system-arm and qemu-system-aarch64.
if ! command -v qemu-system-aarch64 >/dev/null || ! command -v qemu-system-arm >/dev/null; then
  sudo=$([ "$(id -u)" = 0 ] || echo sudo)
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq qemu-system-arm >/dev/null
fi
rustup target add aarch64-unknown-none thumbv7em-none-eabihf
stamp "qemu and targets"

for target in aarch64-unknown-none thumbv7em-none-eabihf; do
  cargo build -p mmvae-runtime --no-default-features --target "$target"
done
stamp "no_std runtime builds"

bash examples/bare-metal/run.sh
stamp "firmware under QEMU"
