"""mmvae.load_dataset: a dataset folder of `mmvae data gen` as numpy arrays."""

import subprocess

import numpy as np
import pytest

import mmvae


@pytest.fixture(scope="module")
def dataset(mmvae_cli, tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "left-1distractor"
    subprocess.run([str(mmvae_cli), "data", "gen", "--preset", "left-1distractor", "--n", "6",
                    "--seed", "3", "--arm", "kinematic", "--out", str(out)],
                   check=True, capture_output=True)
    return out


def test_arrays_and_facts(dataset):
    d = mmvae.load_dataset(dataset)
    n, t = 6, d["meta"]["max_traj_len"]
    assert d["images"].shape == (n, 64, 64, 3) and d["images"].dtype == np.uint8
    assert d["trajectories"].shape == (n, t, mmvae.STEP_DIM)
    assert d["trajectories"].dtype == np.float32
    assert d["tokens"].shape == (n, d["meta"]["max_sentence_len"])
    assert d["meta"]["preset"] == "left-1distractor" and len(d["scenes"]) == n
    for i in range(n):
        length = d["lengths"][i]
        assert 0 < length <= t
        # padded with the last step
        assert np.array_equal(d["trajectories"][i, length:],
                              np.repeat(d["trajectories"][i, length - 1:length], t - length, 0))
        words = d["instructions"][i].split()
        assert [mmvae.VOCAB[k] for k in d["tokens"][i] if k] == words
        assert words[:2] == ["move", "left"]
        target = d["scenes"][i]["objects"][d["scenes"][i]["target"]]
        assert words[3] == target["kind"].lower()


def test_bad_folders_name_the_file(dataset, tmp_path):
    with pytest.raises(mmvae.Error, match="dataset.json"):
        mmvae.load_dataset(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    for f in dataset.iterdir():
        (broken / f.name).write_bytes(f.read_bytes())
    shard = sorted(p for p in broken.iterdir() if p.name != "dataset.json")[0]
    shard.write_bytes(shard.read_bytes()[:100])
    with pytest.raises(mmvae.Error, match=shard.name):
        mmvae.load_dataset(broken)
