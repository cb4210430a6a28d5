"""mmvae.evaluate: a model driven from Python through the environment scores what `mmvae eval`
scores on the same scenes, trial by trial."""

import json
import subprocess

import numpy as np
import pytest

import mmvae
from conftest import MODELS

TRIALS = 12


@pytest.mark.parametrize("model, preset, arm", [
    ("tabletop.safetensors", "left-2distractors", "kinematic"),
    ("reach-random.safetensors", "reach-random", "motors"),
])
def test_python_scores_what_mmvae_eval_scores(model, preset, arm, mmvae_cli, tmp_path):
    path = MODELS / model
    subprocess.run([str(mmvae_cli), "eval", str(path), "--preset", preset, "--trials", str(TRIALS),
                    "--seed", "2026", "--arm", arm, "--out", str(tmp_path)],
                   check=True, capture_output=True)
    want = json.loads((tmp_path / "eval.json").read_text())
    got = mmvae.evaluate(mmvae.ModelPolicy(path), preset, trials=TRIALS, seed=2026, arm=arm)
    for key in ("preset", "trials", "seed", "steps_executed", "arm", "accuracy_paper",
                "accuracy_code"):
        assert got[key] == want[key], key
    for ours, theirs in zip(got["per_trial"], want["per_trial"]):
        assert (ours["scene_seed"], ours["object"]) == (theirs["scene_seed"], theirs["object"])
        v, w = ours["verdict"], theirs["verdict"]
        assert (v["paper"], v["code"]) == (w["paper"], w["code"])
        for k, d in w["distances"].items():
            assert (d is None and v["distances"][k] is None) or \
                np.float32(v["distances"][k]) == np.float32(d), k
    assert [f for _, f in got["reach_curve"]] == [f for _, f in want["reach_curve"]]


def test_a_policy_that_stays_put_fails():
    record = mmvae.evaluate(lambda obs: obs["state"], "lift-random", trials=3, seed=5)
    assert record["accuracy_paper"] == 0.0 and record["accuracy_code"] == 0.0
    assert len(record["per_trial"]) == 3 and len(record["reach_curve"]) == len(mmvae.CURVE_THRESHOLDS)
