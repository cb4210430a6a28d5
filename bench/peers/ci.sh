#!/usr/bin/env bash
# CI parity step: ONNX Runtime against our runtime (C ABI) on the shipped model and on random
# models of each mixing, with and without a modality; then once with a perturbed weight, which
# must fail (a check that cannot fail would pass that too). Exits non-zero on any mismatch.
# Needs python3 with venv; installs the pinned wheels of requirements.txt into a temporary venv.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

python3 -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet --disable-pip-version-check -r "$here/requirements.txt"
py="$work/venv/bin/python"
export PYTHONDONTWRITEBYTECODE=1  # no __pycache__ left in the checkout

# The dev-profile library and generator (the numeric crates are optimised even in dev).
cargo build --quiet -p mmvae-ffi
cargo build --quiet -p mmvae-runtime --example synth_model
target=${CARGO_TARGET_DIR:-$root/target}/debug

models=("$root/models/reach-fixed.safetensors")
# name config mixing [variant: dropped modality, memory=N or film]
while read -r name config mixing drop; do
  python3 "$here/config_variant.py" "$here/configs/$config.json" "$mixing" $drop "$work/$name.json"
  "$target/examples/synth_model" "$work/$name.json" 11 "$work/$name.safetensors"
  models+=("$work/$name.safetensors")
done <<'LIST'
small-mvae reach-fixed mvae
small-mmvae reach-fixed mmvae
small-mopoe reach-fixed mopoe
small-mopoe-no-language reach-fixed mopoe language
small-mmvae-no-image reach-fixed mmvae image
small-mvae-memory4 reach-fixed mvae memory=4
small-mmvae-film reach-fixed mmvae film
small-mvae-film reach-fixed mvae film
paper-mvae paper mvae
LIST

# The speed programs build and run (a few calls: timing is speed.sh's job, not CI's).
cc -std=c11 -O2 -Wall -Wextra -Werror -pedantic -I"$root/include" "$here/bench_c.c" \
  -L"$target" -Wl,-rpath,"$target" -lmmvae -lm -o "$work/bench_c"
"$work/bench_c" "$work/small-mvae.safetensors" 5 generate
"$work/bench_c" "$work/small-mvae.safetensors" 5 caption

cd "$here"
"$py" speed.py --lib "$target/libmmvae.so" --threads 1 --calls 5 "$work/small-mvae.safetensors"
"$py" parity.py --lib "$target/libmmvae.so" "${models[@]}"

# The same check on a graph whose decoder weight moved by 1e-3 must fail.
if "$py" parity.py --lib "$target/libmmvae.so" --inputs 10 \
    --perturb traj_dec.layers.0.linear1.weight "$work/small-mvae.safetensors" >"$work/perturbed.log" 2>&1; then
  cat "$work/perturbed.log"
  echo "peers: parity passed on a perturbed graph: the check cannot fail" >&2
  exit 1
fi
grep -q "exceeds the tolerance" "$work/perturbed.log"
echo "peers: the perturbed graph was refused, as it must be"
