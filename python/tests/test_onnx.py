"""ONNX export: ONNX Runtime on the exported graphs agrees with the runtime on every output,
for the shipped models and for random models of each mixing and variant; a graph with one
weight moved must fail the same check."""

import subprocess
import sys

import onnx
import pytest

from conftest import MODELS, synth_model
from mmvae import parity

VARIANTS = [
    ("reach-fixed", "mvae", None), ("reach-fixed", "mmvae", None), ("reach-fixed", "mopoe", None),
    ("reach-fixed", "mopoe", "language"), ("reach-fixed", "mmvae", "image"),
    ("reach-fixed", "mvae", "memory=4"), ("reach-fixed", "mmvae", "film"),
    ("reach-fixed", "mvae", "film"), ("reach-fixed", "mmvae", "film_trajectory"),
    ("reach-fixed", "mvae", "film_trajectory"), ("paper", "mvae", None),
]


def test_shipped_model():
    assert parity.report(MODELS / "reach-fixed.safetensors", n=30, seed=7) == []


@pytest.mark.parametrize("config, mixing, variant", VARIANTS)
def test_random_models_of_every_mixing(config, mixing, variant, tmp_path):
    path = synth_model(tmp_path, config, mixing, variant)
    assert parity.report(path, n=10 if config == "paper" else 30, seed=7) == []


def test_a_moved_weight_fails(tmp_path):
    path = synth_model(tmp_path, "reach-fixed", "mvae")
    failures = parity.report(path, n=10, seed=7, perturb="traj_dec.layers.0.linear1.weight")
    assert any("exceeds the tolerance" in f for f in failures)


def test_command_line(tmp_path):
    out = tmp_path / "graphs"
    run = subprocess.run([sys.executable, "-m", "mmvae.onnx", str(MODELS / "reach-fixed.safetensors"),
                          "-o", str(out), "--check", "5"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    for name in ("generate", "caption"):
        onnx.checker.check_model(onnx.load(out / f"{name}.onnx"))
    bad = subprocess.run([sys.executable, "-m", "mmvae.onnx", str(tmp_path / "missing.safetensors"),
                          "-o", str(out)], capture_output=True, text=True)
    assert bad.returncode != 0 and "missing.safetensors" in bad.stderr
