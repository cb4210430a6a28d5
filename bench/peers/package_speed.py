#!/usr/bin/env python3
"""Latency of the Python package alone (`mmvae.Model`), as `bench_c` times the C ABI: the same
model, a seeded image and the tokens [1, 2], p50 / p99 / max and the on-CPU p50 over CALLS
timed calls after 100 warm-up calls, and no other implementation in the process between calls
(speed.py interleaves the peers, whose caches then evict each other). speed.sh runs it right
after `bench_c`, pinned to the same core, so the two lines give the Python boundary's cost.

Usage: package_speed.py MODEL CALLS generate|caption
"""

import sys

import numpy as np

import mmvae
from speed import latency, report


def main(argv):
    if len(argv) != 4 or argv[3] not in ("generate", "caption"):
        sys.exit(__doc__.strip().splitlines()[-1])
    path, calls, which = argv[1], int(argv[2]), argv[3]
    model = mmvae.Model(path)
    c = model.info["config"]
    rng = np.random.default_rng(7)
    image = rng.integers(0, 256, (c["image"]["size"],) * 2 + (c["image"]["channels"],), np.uint8)
    words = [1, 2] if c.get("language") else None
    traj = model.generate(image, words)
    call = {"generate": lambda: model.generate(image, words),
            "caption": lambda: model.caption(traj, image)}[which]
    name = path.rsplit("/", 1)[-1].removesuffix(".safetensors")
    report("python-package-1t", which, name, calls, latency(call, calls), 1)


if __name__ == "__main__":
    main(sys.argv)
