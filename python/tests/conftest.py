"""Paths the tests share: the repository's models and scenes, and the programs `cargo test
--workspace` builds beside them (the `mmvae` CLI, libmmvae, the synthetic-model writer), found
in CARGO_TARGET_DIR (default: the workspace's target/), debug profile first."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"
SCENES = MODELS / "scenes"
PEERS = ROOT / "bench" / "peers"
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))


def built(relative):
    for profile in ("debug", "release"):
        path = TARGET / profile / relative
        if path.exists():
            return path
    pytest.fail(f"{relative} is not built under {TARGET}: run `cargo test --workspace` first")


@pytest.fixture(scope="session")
def mmvae_cli():
    return built("mmvae")


@pytest.fixture(scope="session")
def c_abi():
    """Our runtime through the C ABI (libmmvae over ctypes): the reference for bit equality."""
    sys.path.insert(0, str(PEERS))
    from mmvae_ctypes import Library

    return Library(str(built("libmmvae.so")))


def read_ppm(path):
    """(H, W, 3) uint8 of a binary PPM (P6, maxval 255), as `mmvae scene` writes it."""
    raw = Path(path).read_bytes()
    parts = raw.split(maxsplit=4)
    assert parts[0] == b"P6" and parts[3] == b"255", path
    w, h = int(parts[1]), int(parts[2])
    return np.frombuffer(parts[4][: w * h * 3], np.uint8).reshape(h, w, 3)


def scene(name):
    """(image, instruction) of a committed test scene (models/scenes/NAME)."""
    d = SCENES / name
    return read_ppm(d / "scene.ppm"), (d / "instruction.txt").read_text().strip()


def synth_model(tmp_path, config, mixing, variant=None, seed=11):
    """A random-weight model file of bench/peers/configs/CONFIG.json with another mixing, and
    optionally without a modality ("image", "language"), with memory tokens ("memory=N") or a
    FiLMed image encoder ("film": by the words, "film_trajectory": by the trajectory)."""
    cfg = json.loads((PEERS / "configs" / f"{config}.json").read_text())
    cfg["mixing"] = mixing
    if variant and variant.startswith("memory="):
        for modality in ("trajectory", "language"):
            cfg[modality]["memory_tokens"] = int(variant.removeprefix("memory="))
    elif variant in ("film", "film_trajectory"):
        cfg["image"][variant] = True
    elif variant:
        del cfg[variant]
    name = f"{config}-{mixing}-{variant or 'all'}".replace("=", "")
    cfg_path, out = tmp_path / f"{name}.json", tmp_path / f"{name}.safetensors"
    cfg_path.write_text(json.dumps(cfg))
    subprocess.run([str(built("examples/synth_model")), str(cfg_path), str(seed), str(out)],
                   check=True, capture_output=True)
    return out
