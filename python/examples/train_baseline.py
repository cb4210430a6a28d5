#!/usr/bin/env python3
"""Train a policy of your own on our demonstrations, then score it as `mmvae eval` would.

The baseline is deliberately small and numpy-only: ridge regression from the camera image
(downsampled to 16x16, plus the instruction's words as one-hot features) to the first 70 steps
of the demonstrated trajectory. It reads a dataset folder written by `mmvae data gen` with
`mmvae.load_dataset`, and evaluates itself on unseen scenes with `mmvae.evaluate`.

    mmvae data gen --preset reach-random --n 800 --seed 1 --arm kinematic --out runs/data/reach-random
    python python/examples/train_baseline.py runs/data/reach-random --preset reach-random --trials 100
"""

import argparse

import numpy as np

import mmvae


def features(image, tokens):
    """(16*16*3 + vocabulary,) float64: the image averaged over 4x4 blocks, and word counts."""
    small = image.reshape(16, 4, 16, 4, 3).mean(axis=(1, 3)).ravel() / 255.0
    words = np.bincount(np.asarray(tokens, np.int64), minlength=len(mmvae.VOCAB))[1:]
    return np.concatenate([small, words, [1.0]])


def train(data, steps, ridge):
    x = np.stack([features(im, tok) for im, tok in zip(data["images"], data["tokens"])])
    y = data["trajectories"][:, :steps].reshape(len(x), -1).astype(np.float64)
    w = np.linalg.solve(x.T @ x + ridge * np.eye(x.shape[1]), x.T @ y)
    print(f"trained on {len(x)} demonstrations: {x.shape[1]} features -> {y.shape[1]} outputs, "
          f"training RMSE {np.sqrt(np.mean((x @ w - y) ** 2)) * 100:.2f} cm")
    return w


class Baseline:
    """At an episode's first step, predict the whole trajectory; then follow it."""

    def __init__(self, w, steps):
        self.w, self.steps, self.plan = w, steps, None

    def __call__(self, obs):
        if obs["step"] == 0:
            self.plan = (features(obs["image"], obs["tokens"]) @ self.w).reshape(self.steps, 4)
        return self.plan[min(obs["step"], self.steps - 1)].astype(np.float32)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", help="a folder written by `mmvae data gen`")
    ap.add_argument("--preset", required=True)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--arm", default="kinematic")
    ap.add_argument("--ridge", type=float, default=1e-2)
    args = ap.parse_args()
    data = mmvae.load_dataset(args.dataset)
    steps = min(mmvae.DEFAULT_STEPS, data["trajectories"].shape[1])
    w = train(data, steps, args.ridge)
    record = mmvae.evaluate(Baseline(w, steps), args.preset, trials=args.trials,
                            seed=args.seed, arm=args.arm)
    print(f"{args.preset}, {args.trials} unseen scenes of seed {args.seed}, {args.arm} arm: "
          f"{record['accuracy_paper'] * 100:.1f} % under the paper's text, "
          f"{record['accuracy_code'] * 100:.1f} % under the authors' code")


if __name__ == "__main__":
    main()
