"""Parity: ONNX Runtime on the graphs of `mmvae.onnx` against the runtime (`mmvae.Model`,
which gives the C ABI's bits).

On the same seeded inputs, every output is compared: the generated trajectory and both joint
posteriors (mean, variance) elementwise under |ours - ort| <= ATOL + RTOL·|ort|, and the
caption's words exactly. `python -m mmvae.onnx MODEL -o DIR --check N` runs it on N inputs.
"""

import numpy as np

from . import onnx as export
from ._native import Model

# Tolerance: relative 1e-5 (the issue's), with an absolute floor for values near zero, where a
# relative bound means nothing: 1e-6 is 1 µm in trajectory metres and 1e-6 of a latent whose
# scale is 1. Different summation orders in f32 give differences of a few 1e-7 relative.
RTOL = 1e-5
ATOL = 1e-6
PERTURBATION = 1e-3


def seeded_inputs(cfg, seed, n):
    """n dicts of image (S, S, C) u8, tokens (words,), trajectory (steps, dim): one generator."""
    rng = np.random.default_rng(seed)
    img, traj, lang = cfg.get("image"), cfg.get("trajectory"), cfg.get("language")
    out = []
    for _ in range(n):
        x = {}
        if img:
            x["image"] = rng.integers(0, 256, (img["size"], img["size"], img["channels"]), np.uint8)
        if lang:
            words = int(rng.integers(1, lang["max_len"] + 1))
            x["tokens"] = rng.integers(1, len(lang["vocab"]), words).astype(np.int64)
        if traj:
            steps = int(rng.integers(1, traj["max_len"] + 1))
            mean, std = np.array(traj["mean"]), np.array(traj["std"])
            x["trajectory"] = (mean + std * rng.standard_normal((steps, traj["dim"]))).astype(np.float32)
        out.append(x)
    return out


class Worst:
    """Running max abs / max rel difference of one output and its worst tolerance ratio."""

    def __init__(self):
        self.abs = self.rel = self.ratio = 0.0
        self.where = None

    def add(self, ours, ref, where):
        diff = np.abs(ours.astype(np.float64) - ref.astype(np.float64))
        bound = ATOL + RTOL * np.abs(ref.astype(np.float64))
        ratio = diff / bound
        big = np.abs(ref) > ATOL / RTOL  # where the relative bound dominates
        self.abs = max(self.abs, float(diff.max()))
        if big.any():
            self.rel = max(self.rel, float((diff[big] / np.abs(ref[big])).max()))
        i = int(np.argmax(ratio))
        if ratio.flat[i] > self.ratio:
            self.ratio = float(ratio.flat[i])
            index = tuple(int(v) for v in np.unravel_index(i, ref.shape))
            self.where = f"{where}, element {index}: ours {float(ours.flat[i])!r}, " \
                         f"ort {float(ref.flat[i])!r}"


def caption_words(ids):
    """Word ids up to the first <pad> (0), as the runtime returns them."""
    ids = list(ids)
    return np.array(ids[: ids.index(0)] if 0 in ids else ids, np.int64)


def ort_session(proto):
    """An ONNX Runtime session of a graph on one thread."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(proto.SerializeToString(), opts, providers=["CPUExecutionProvider"])


def check(path, n=100, seed=7, perturb=None):
    """({output: Worst}, caption mismatches, smallest top-2 logit gap) over n seeded inputs.
    `perturb=NAME` adds 1e-3 to the first value of tensor NAME in the ONNX graphs only, so a
    check that cannot fail is noticed (the tests do it)."""
    cfg, tensors = export.read_model(path)
    if perturb:
        tensors[perturb] = tensors[perturb].copy()
        tensors[perturb].flat[0] += PERTURBATION
    sessions = {k: ort_session(v) for k, v in export.build_graphs(cfg, tensors).items()}
    ours = Model(path)
    vocab = cfg["language"]["vocab"] if cfg.get("language") else []
    worst = {}
    bad_words, margin = 0, np.inf
    for i, x in enumerate(seeded_inputs(cfg, seed, n)):
        img, tok, traj = x.get("image"), x.get("tokens"), x.get("trajectory")
        feeds = {k: v for k, v in x.items() if k in ("image", "tokens")}
        t_ort, zm, zv = sessions["generate"].run(["trajectory", "z_mean", "z_var"], feeds)
        mu, var = ours.encode(image=img, instruction=tok)
        for name, a, b in [("generate.trajectory", ours.generate(img, tok), t_ort),
                           ("generate.z_mean", mu, zm[0]), ("generate.z_var", var, zv[0])]:
            worst.setdefault(name, Worst()).add(a, b, f"input {i}")
        if "caption" in sessions:
            feeds = {"trajectory": traj} | ({"image": img} if img is not None else {})
            logits, words, zm, zv = sessions["caption"].run(["logits", "words", "z_mean", "z_var"], feeds)
            mu, var = ours.encode(image=img, trajectory=traj)
            for name, a, b in [("caption.z_mean", mu, zm[0]), ("caption.z_var", var, zv[0])]:
                worst.setdefault(name, Worst()).add(a, b, f"input {i}")
            theirs = " ".join(vocab[k] for k in caption_words(words))
            bad_words += ours.caption(traj, img) != theirs
            top2 = np.sort(logits, axis=1)[:, -2:]
            margin = min(margin, float((top2[:, 1] - top2[:, 0]).min()))
    return worst, bad_words, margin


def report(path, n, seed, perturb=None):
    """Print the table of `check` and return the list of failures (empty: parity holds)."""
    worst, bad_words, margin = check(path, n, seed, perturb)
    failures = []
    print(f"{path}: tolerance |ours - ort| <= {ATOL:g} + {RTOL:g}·|ort|, {n} inputs, seed {seed}")
    print(f"  {'output':22} {'max abs':>10} {'max rel':>10} {'worst/tol':>10}")
    for name, w in worst.items():
        print(f"  {name:22} {w.abs:10.3e} {w.rel:10.3e} {w.ratio:10.3f}")
        if w.ratio > 1:
            failures.append(f"{path}: {name} exceeds the tolerance at {w.where}")
    if np.isfinite(margin):
        print(f"  caption.words: {n - bad_words}/{n} identical "
              f"(smallest top-2 logit gap in ORT: {margin:.3e})")
        if bad_words:
            failures.append(f"{path}: {bad_words} captions differ")
    return failures
