"""The Markdown table of bench/train_speed.sh from its speed.txt: samples/s of candle and torch at
one and two threads, best of the rounds (the machine's load only ever slows a run down), and the
ratios; with a baseline build's rates in the log (BASELINE_BENCH), ours against it too.
Usage: python3 train_speed_table.py speed.txt"""
import re
import sys
from collections import defaultdict

CANDLE = re.compile(r"^round \d+ candle-(\d)t +(\S+) +(\w+): +([\d.]+) samples/s")
TORCH = re.compile(r"^round \d+ torch-(\d)t +(\S+)-(mvae|mmvae|mopoe): +([\d.]+) samples/s")
BASELINE = re.compile(r"^round \d+ baseline-(\d)t +(\S+) +(\w+): +([\d.]+) samples/s")


def main(path):
    best = defaultdict(float)  # (impl, threads, recipe, mixing) -> samples/s
    for line in open(path):
        for impl, rx in (("candle", CANDLE), ("torch", TORCH), ("baseline", BASELINE)):
            m = rx.match(line)
            if m:
                threads, recipe, mixing, rate = m.groups()
                key = (impl, int(threads), recipe, mixing)
                best[key] = max(best[key], float(rate))
    rows = sorted({(p, m) for (_, _, p, m) in best}, key=lambda r: (r[0] != "cpu-small", r[1]))

    def cell(v):
        return f"{v:.1f}" if v else "-"

    def ratio(a, b):
        return f"{a / b:.2f}" if a and b else "-"

    baseline = any(impl == "baseline" for (impl, _, _, _) in best)
    head = ("| recipe, mixing | candle 1 thread | torch 1 thread | candle / torch | "
            "candle 2 threads | torch 2 threads | candle / torch | candle 2 / 1 | torch 2 / 1 |")
    if baseline:
        head += " baseline 1 thread | candle / baseline | baseline 2 threads | candle / baseline |"
    print(head)
    print("|---" + "|---:" * (head.count("|") - 2) + "|")
    for recipe, mixing in rows:
        c1, t1 = best[("candle", 1, recipe, mixing)], best[("torch", 1, recipe, mixing)]
        c2, t2 = best[("candle", 2, recipe, mixing)], best[("torch", 2, recipe, mixing)]
        row = (f"| {recipe} {mixing} | {cell(c1)} | {cell(t1)} | {ratio(c1, t1)} | {cell(c2)} | "
               f"{cell(t2)} | {ratio(c2, t2)} | {ratio(c2, c1)} | {ratio(t2, t1)} |")
        if baseline:
            b1, b2 = best[("baseline", 1, recipe, mixing)], best[("baseline", 2, recipe, mixing)]
            row += f" {cell(b1)} | {ratio(c1, b1)} | {cell(b2)} | {ratio(c2, b2)} |"
        print(row)


if __name__ == "__main__":
    main(sys.argv[1])
