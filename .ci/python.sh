#!/usr/bin/env bash
# The Python package: its wheel built by maturin into a fresh venv, then its tests (pytest's
# exit code is this script's). The tests compare against programs `cargo test --workspace`
# has built in the same target dir: the mmvae CLI (eval, data gen), libmmvae (the C ABI's
# bits, over ctypes) and the random-model writer.
set -euo pipefail
cd "$(dirname "$0")/.."
target=${CARGO_TARGET_DIR:-$PWD/target}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export PYTHONDONTWRITEBYTECODE=1  # no __pycache__ left in the checkout

cargo build --quiet -p mmvae-ffi -p mmvae-lab --bin mmvae
cargo build --quiet -p mmvae-runtime --example synth_model

python3 -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-test.txt
# The dev profile (the numeric crates optimised, as in the tests): a release wheel is what
# `pip install ./python` gives a user, and takes minutes longer to build.
"$work/venv/bin/maturin" build --quiet --profile dev -m python/Cargo.toml -o "$work/wheel"
"$work/venv/bin/pip" install --quiet --disable-pip-version-check "$work"/wheel/*.whl
# From outside the checkout, so the installed package is the one imported, not python/mmvae.
cd "$work"
CARGO_TARGET_DIR=$target "$work/venv/bin/python" -m pytest -q -p no:cacheprovider \
  "$OLDPWD/python/tests"
