#!/usr/bin/env python3
"""Write a variant of a model config: another mixing, optionally without one modality, with
decoder memories of N tokens (`memory=N`, both sequence decoders) or with the image encoder
FiLMed by the instruction (`film`).

Usage: config_variant.py CONFIG.json MIXING [image|language|memory=N|film] OUT.json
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
        if argv[3].startswith("memory="):
            tokens = int(argv[3].removeprefix("memory="))
            for modality in ("trajectory", "language"):
                cfg[modality]["memory_tokens"] = tokens
        elif argv[3] == "film":
            cfg["image"]["film"] = True
        elif argv[3] in ("image", "language"):
            del cfg[argv[3]]
        else:
            sys.exit(f"unknown variant {argv[3]!r}: image, language, memory=N or film")
    with open(argv[-1], "w") as f:
        json.dump(cfg, f, indent=1)


if __name__ == "__main__":
    main(sys.argv)
