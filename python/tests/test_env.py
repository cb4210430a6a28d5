"""mmvae/TableTop-v0: Gymnasium's checker, the scenes of `mmvae eval`, every preset."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mmvae
from conftest import scene


@pytest.mark.parametrize("preset", ["left-2distractors", "reach-lift-insert-close-var3"])
def test_passes_the_environment_checker(preset):
    env = gymnasium.make("mmvae/TableTop-v0", preset=preset, max_steps=5, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)


def test_first_image_is_the_one_mmvae_scene_writes():
    # models/scenes/NAME is test scene 0 of seed 1 (models/scenes/make.sh)
    for name in ("reach-fixed", "left-2distractors"):
        env = gymnasium.make("mmvae/TableTop-v0", preset=name)
        obs, info = env.reset(seed=1)
        image, text = scene(name)
        assert np.array_equal(obs["image"], image)
        assert obs["instruction"] == text and info["index"] == 0


def test_reset_replays_the_scene_stream():
    env = gymnasium.make("mmvae/TableTop-v0", preset="left-1distractor")
    first = [env.reset(seed=7)[0]["image"]] + [env.reset()[0]["image"] for _ in range(2)]
    again = [env.reset(seed=7)[0]["image"]] + [env.reset()[0]["image"] for _ in range(2)]
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not np.array_equal(first[0], first[1])
    jumped = env.reset(options={"index": 2})[0]["image"]
    assert np.array_equal(jumped, first[2])


def test_every_preset_steps_and_ends_judged():
    for preset in mmvae.presets():
        env = gymnasium.make("mmvae/TableTop-v0", preset=preset, max_steps=2, arm="kinematic")
        obs, _ = env.reset(seed=3)
        assert obs["image"].shape == (64, 64, 3)
        # the drawer tasks after reach have no words
        assert (obs["instruction"] == "") == ("var" in preset and preset != f"reach-{preset[-4:]}")
        _, reward, done, _, _ = env.step(obs["state"])
        assert not done and reward == 0.0
        obs, reward, done, _, info = env.step(obs["state"])
        assert done and set(info["verdict"]) >= {"paper", "code", "distances"}
        assert reward == float(info["verdict"]["paper"])
        assert obs["step"] == 2


def test_render_frames_and_bad_arguments():
    env = gymnasium.make("mmvae/TableTop-v0", preset="lift-random", render_mode="rgb_array",
                         render_size=96, max_steps=3)
    obs, _ = env.reset(seed=1)
    start = env.render()
    assert start.shape == (96, 96, 3) and start.dtype == np.uint8
    for _ in range(3):
        env.step(obs["state"] + np.array([0, 0, 0.04, 0], np.float32))
    end = env.render()
    assert end.shape == (96, 96, 3) and not np.array_equal(start, end)
    with pytest.raises(ValueError, match="unknown preset 'lift-3distractors'"):
        gymnasium.make("mmvae/TableTop-v0", preset="lift-3distractors")
    with pytest.raises(ValueError, match="unknown arm"):
        gymnasium.make("mmvae/TableTop-v0", arm="servo")
    with pytest.raises(ValueError, match=r"action has shape \(3,\)"):
        env.reset()
        env.step(np.zeros(3, np.float32))
