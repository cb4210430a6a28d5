#!/usr/bin/env bash
# The Python package: its native module and sources laid out as an installed package, then its
# tests (pytest's exit code is this script's). The tests compare against programs `cargo test
# --workspace` has built in the same target dir: the mmvae CLI (eval, data gen), libmmvae (the
# C ABI's bits, over ctypes) and the random-model writer.
#
# The module is built by the workspace build, not by maturin: `maturin build` selects the one
# package, so cargo resolves its dependencies' features apart from the workspace's and compiles
# the runtime, the simulator and rapier a second time (about 6 minutes of a CI run). Packaging
# itself is still checked: maturin writes the source distribution `pip install ./python` builds
# from.
set -euo pipefail
cd "$(dirname "$0")/.."
target=${CARGO_TARGET_DIR:-$PWD/target}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export PYTHONDONTWRITEBYTECODE=1  # no __pycache__ left in the checkout

# After `cargo test --workspace`, the same features: only pyo3 and the module compile. An
# extension module does not link libpython (the interpreter that imports it provides it).
PYO3_BUILD_EXTENSION_MODULE=1 cargo build --quiet --workspace --lib --bins --examples

python3 -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-test.txt
"$work/venv/bin/maturin" sdist -m python/Cargo.toml -o "$work/sdist" >/dev/null

# The package as a wheel installs it: the Python sources and the module, named for the stable ABI.
mkdir -p "$work/site/mmvae"
cp python/mmvae/*.py "$work/site/mmvae/"
cp "$target/debug/lib_native.so" "$work/site/mmvae/_native.abi3.so"
# From outside the checkout, so the laid-out package is the one imported, not python/mmvae.
cd "$work"
CARGO_TARGET_DIR=$target PYTHONPATH="$work/site" "$work/venv/bin/python" -m pytest -q \
  -p no:cacheprovider "$OLDPWD/python/tests"
