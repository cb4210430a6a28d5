#!/usr/bin/env python3
"""The markdown table of a speed.sh log: one row per (config, path, implementation), wall
p50 / p99 / max and, for one-thread rows, on-CPU p50 / max (the time the thread ran: what the
host or other processes took is left out), the 1-minute load average the figure ran under, and
the ratio of its p50 to our C ABI's p50.

Usage: speed_table.py SPEED_LOG
"""

import re
import sys

FIGURE = re.compile(r"(?:(?P<model1>\S+): )?(?P<impl>\S+) (?P<path>generate|caption) "
                    r"(?:(?P<model2>\S+) )?p50_us=(?P<p50>[\d.]+) p99_us=(?P<p99>[\d.]+) "
                    r"max_us=(?P<max>[\d.]+) calls=(?P<calls>\d+)"
                    r"(?:.*? cpu_p50_us=(?P<cpu_p50>[\d.]+) cpu_max_us=(?P<cpu_max>[\d.]+))?")
LOAD = re.compile(r"load average: ([\d.]+)")


def rows(lines):
    """(config, path, impl, p50, p99, max, calls, load, cpu) per figure, load from the uptime
    before it, cpu = (on-CPU p50, max) or None."""
    load, out = "?", []
    for line in lines:
        if m := LOAD.search(line):
            load = m.group(1)
        elif m := FIGURE.search(line):
            model = m.group("model1") or m.group("model2")
            cpu = m.group("cpu_p50") and (float(m.group("cpu_p50")), float(m.group("cpu_max")))
            out.append((model, m.group("path"), m.group("impl"), float(m.group("p50")),
                        float(m.group("p99")), float(m.group("max")), int(m.group("calls")), load,
                        cpu))
    return out


def main(argv):
    if len(argv) != 2:
        sys.exit(__doc__.strip().splitlines()[-1])
    figures = rows(open(argv[1]))
    ours = {(r[0], r[1]): r[3] for r in figures if r[2] == "c-abi"}
    print("| config | path | implementation | wall p50 µs | wall p99 µs | wall max µs | wall max / p50 "
          "| on-CPU p50 µs | on-CPU max µs | on-CPU max / p50 | p50 / ours (C ABI) | load |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for model, path, impl, p50, p99, mx, calls, load, cpu in sorted(figures, key=lambda r: (r[0], r[1])):
        base = ours.get((model, path))
        ratio = f"{p50 / base:.2f}" if base else "-"
        on_cpu = f"{cpu[0]:.0f} | {cpu[1]:.0f} | {cpu[1] / cpu[0]:.2f}" if cpu else "- | - | -"
        print(f"| {model} | {path} | {impl} | {p50:.0f} | {p99:.0f} | {mx:.0f} | {mx / p50:.1f} | {on_cpu} | {ratio} | {load} |")


if __name__ == "__main__":
    main(sys.argv)
