#!/usr/bin/env python3
"""Write a variant of a model config: another mixing, optionally without one modality.

Usage: config_variant.py CONFIG.json MIXING [image|language] OUT.json
"""

import json
import sys


def main(argv):
    if len(argv) not in (4, 5):
        sys.exit(__doc__.strip().splitlines()[-1])
    cfg = json.load(open(argv[1]))
    if argv[2] not in ("mvae", "mmvae", "mopoe"):
        sys.exit(f"unknown mixing {argv[2]!r}: use mvae, mmvae or mopoe")
    cfg["mixing"] = argv[2]
    if len(argv) == 5:
        if argv[3] not in ("image", "language"):
            sys.exit(f"cannot drop {argv[3]!r}: only image or language")
        del cfg[argv[3]]
    with open(argv[-1], "w") as f:
        json.dump(cfg, f, indent=1)


if __name__ == "__main__":
    main(sys.argv)
