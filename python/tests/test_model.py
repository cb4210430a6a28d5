"""mmvae.Model: the C ABI's results bit for bit, and a clear error for every bad input."""

import threading

import numpy as np
import pytest

import mmvae
from conftest import MODELS, SCENES, scene

SHIPPED = sorted(p.name for p in MODELS.glob("*.safetensors"))
SCENE_NAMES = sorted(p.name for p in SCENES.iterdir() if p.is_dir())


@pytest.fixture(scope="module")
def tabletop():
    return mmvae.Model(MODELS / "tabletop.safetensors")


@pytest.mark.parametrize("name", SHIPPED)
def test_equals_the_c_abi_bit_for_bit(name, c_abi):
    from mmvae_ctypes import Session

    ours, ref = mmvae.Model(MODELS / name), Session(c_abi, MODELS / name)
    has_language = ours.info["config"].get("language") is not None
    try:
        for scene_name in SCENE_NAMES:
            image, text = scene(scene_name)
            ids = ours.tokenize(text) if has_language else None
            traj = ours.generate(image, text if has_language else None)
            assert traj.dtype == np.float32 and traj.shape == ref.generate(image, ids).shape
            assert traj.tobytes() == ref.generate(image, ids).tobytes(), (name, scene_name)
            mu, var = ours.encode(image=image, instruction=ids)
            mu_c, var_c = ref.encode(image=image, tokens=ids)
            assert (mu.tobytes(), var.tobytes()) == (mu_c.tobytes(), var_c.tobytes())
            if has_language:
                words = ours.caption(traj[:50], image)
                assert ours.tokenize(words) == list(ref.caption(traj[:50], image))
    finally:
        ref.close()


def test_generate_rows_seeds_and_strides(tabletop):
    image, text = scene("left-2distractors")
    full = tabletop.generate(image, text)
    assert full.shape == (tabletop.info["config"]["trajectory"]["max_len"], mmvae.STEP_DIM)
    assert np.array_equal(tabletop.generate(image, text, steps=10), full[:10])
    # a sentence and its ids are one instruction; any strides give the same bits
    assert np.array_equal(tabletop.generate(image, tabletop.tokenize(text)), full)
    strided = np.ascontiguousarray(image[:, ::-1])[:, ::-1]
    assert not strided.flags.c_contiguous
    assert np.array_equal(tabletop.generate(strided, text), full)
    a = tabletop.generate(image, text, sample_seed=5)
    assert np.array_equal(a, tabletop.generate(image, text, sample_seed=5))
    assert not np.array_equal(a, full)


@pytest.mark.parametrize("call, kind, words", [
    (lambda m, i: m.generate(i[:, :, 0], "move left the apple"), mmvae.Error, "image has shape (64, 64)"),
    (lambda m, i: m.generate(i.astype(np.float32), "move left the apple"), TypeError, "dtype uint8, got float32"),
    (lambda m, i: m.generate(i.tolist(), "move left the apple"), TypeError, "numpy.ndarray of uint8, got list"),
    (lambda m, i: m.generate(i, "move up the apple"), mmvae.Error, '"up"'),
    (lambda m, i: m.generate(i, [1, 2, 99]), mmvae.Error, "99"),
    (lambda m, i: m.generate(i, [1, -2]), mmvae.Error, "-2"),
    (lambda m, i: m.generate(i, "move left the apple", steps=0), mmvae.Error, "steps: 0"),
    (lambda m, i: m.caption(np.full((10, 4), np.nan, np.float32), i), mmvae.Error, "trajectory"),
    (lambda m, i: m.caption(np.zeros((10, 3), np.float32), i), mmvae.Error, "trajectory has shape (10, 3)"),
    (lambda m, i: m.caption(np.zeros((10, 4)), i), TypeError, "float32, got float64"),
    (lambda m, i: m.encode(), mmvae.Error, "inputs"),
])
def test_bad_input_is_a_clear_error(tabletop, call, kind, words):
    image, _ = scene("left-2distractors")
    with pytest.raises(kind, match=None) as e:
        call(tabletop, image)
    assert words in str(e.value)


def test_bad_files():
    data = (MODELS / "reach-fixed.safetensors").read_bytes()
    for cut in (0, 7, 8, 100, len(data) // 2, len(data) - 1):
        with pytest.raises(mmvae.Error):
            mmvae.Model.from_bytes(data[:cut])
    with pytest.raises(FileNotFoundError, match="nope.safetensors"):
        mmvae.Model("/nonexistent/nope.safetensors")


def test_the_gil_is_released_while_it_computes(tabletop):
    image, text = scene("left-2distractors")
    ticks, done = [0], threading.Event()

    def count():
        while not done.is_set():
            ticks[0] += 1

    counter = threading.Thread(target=count)
    counter.start()
    try:
        before = ticks[0]
        tabletop.generate(image, text, scored_draws=4000)
        during = ticks[0] - before
    finally:
        done.set()
        counter.join()
    assert during > 1000, f"the counting thread ran {during} times during a long generate"


def test_threads_share_a_model(tabletop):
    image, text = scene("left-2distractors")
    want = tabletop.generate(image, text)
    results = [None] * 4

    def run(k):
        results[k] = [tabletop.generate(image, text) for _ in range(20)]

    threads = [threading.Thread(target=run, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(np.array_equal(r, want) for rs in results for r in rs)
