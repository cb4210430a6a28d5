#!/usr/bin/env bash
# Build the firmware for each board, run it under QEMU (the runners of .cargo/config.toml) and
# check that the checksum it prints is the one models/checksums.txt holds for its model, scene
# and output. Exits non-zero when a run fails or a checksum differs.
# Needs qemu-system-aarch64 and qemu-system-arm, and the two targets (`.ci/bare-metal.sh`
# installs them).
set -euo pipefail
cd "$(dirname "$0")"
file=../../models/checksums.txt
status=0
for target in aarch64-unknown-none thumbv7em-none-eabihf; do
  cargo build --release --target "$target"
  # a firmware that hangs (a fault with no handler) is stopped, not waited for
  if ! out=$(timeout 300 cargo run -q --release --target "$target"); then
    echo "$out"
    echo "bare-metal: the firmware failed on $target" >&2
    exit 1
  fi
  echo "$out"
  line=$(sed -n 's/^checksum: //p' <<<"$out")
  if [ -n "$line" ] && grep -qxF "$line" "$file"; then
    echo "bare-metal: $target gives the checksum of $file"
  else
    echo "bare-metal: $target printed \"$line\", which $file does not hold" >&2
    status=1
  fi
done
exit $status
