#!/usr/bin/env python3
"""Latency, batch 1, from Python: ONNX Runtime on the graphs of `mmvae.onnx`, our runtime
through ctypes (the same harness, so the two carry the same Python call overhead), and our
runtime through the Python package (`mmvae.Model`, PyO3: what a Python user calls).

p50 / p99 / max over CALLS timed calls after 100 warm-up calls, per model and path, and the
p50 of each call's on-CPU time (`time.thread_time_ns`: with one thread both ONNX Runtime and our
runtime work in the calling thread, so this leaves out the time other processes held the
core; with two, ONNX Runtime's second thread is not counted, hence no figure). The cost of
an empty call of each harness (ORT on a one-Identity graph; ctypes on mmvae_model_info_get) is
printed too, so it can be told apart from the work. With one thread the two implementations
take turns call by call. Pin with taskset (speed.sh does).

Usage: speed.py --lib libmmvae.so --threads N [--calls 10000] [--paths generate,caption] MODEL...
"""

import argparse
import ctypes
import time

import numpy as np
import onnxruntime as ort
from onnx import TensorProto, helper

import mmvae
from mmvae import onnx as onnx_export
from mmvae_ctypes import Library, ModelInfo, Session

WARMUP = 100


def ort_session(proto, threads):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(proto.SerializeToString(), opts, providers=["CPUExecutionProvider"])


def follow_order(n):
    """Indices 0..n-1 in an order of n(n-1) calls in which each follows every other exactly
    once, counting the wrap from the last back to the first: an Euler circuit of the complete
    directed graph on n vertices (Hierholzer). A rotation of one fixed order does not do this
    for n > 2: of three, it puts one after the same other in two turns of three."""
    if n == 1:
        return [0]
    unused = {a: [b for b in range(n) if b != a] for a in range(n)}
    stack, circuit = [0], []
    while stack:
        if unused[stack[-1]]:
            stack.append(unused[stack[-1]].pop())
        else:
            circuit.append(stack.pop())
    return circuit[::-1][:-1]  # the circuit ends where it starts


def latencies(fns, calls):
    """{name: (p50, p99, max, on-CPU p50, on-CPU max)} in µs of `calls` timed calls of each fn,
    after WARMUP untimed ones.

    The functions take turns call by call, so a change in the shared machine's load falls on
    all of them alike and their ratios stay fair, in [`follow_order`]: each follows every other
    equally often, since the one called right after another's call finds its weights evicted
    from the caches.
    """
    for _ in range(WARMUP):
        for fn in fns.values():
            fn()
    names = list(fns)
    order = [names[i] for i in follow_order(len(names))]
    lat = {name: [] for name in fns}
    cpu = {name: [] for name in fns}
    while len(lat[names[0]]) < calls:
        for name in order:
            fn = fns[name]
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            fn()
            lat[name].append(time.perf_counter_ns() - t0)
            cpu[name].append(time.thread_time_ns() - c0)
    out = {}
    for name in fns:
        v, c = np.sort(lat[name]), np.array(cpu[name])
        out[name] = (v[len(v) // 2] / 1e3, v[len(v) * 99 // 100] / 1e3, v[-1] / 1e3,
                     np.median(c) / 1e3, c.max() / 1e3)
    return out


def latency(fn, calls):
    """(p50, p99, max) in µs of one function."""
    return latencies({"fn": fn}, calls)["fn"]


def report(name, path, model, calls, stats, threads):
    p50, p99, mx, cpu, cpu_max = stats
    on_cpu = f" cpu_p50_us={cpu:.1f} cpu_max_us={cpu_max:.1f}" if threads == 1 else ""
    print(f"{name} {path} {model} p50_us={p50:.1f} p99_us={p99:.1f} max_us={mx:.1f} calls={calls}"
          f"{on_cpu}", flush=True)


def empty_ort(threads):
    g = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "empty",
                          [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                          [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", onnx_export.OPSET)],
                          ir_version=onnx_export.IR_VERSION)
    s, x = ort_session(m, threads), {"x": np.zeros(1, np.float32)}
    return lambda: s.run(None, x)


def bench_model(lib, path, args):
    cfg, tensors = onnx_export.read_model(path)
    name = path.rsplit("/", 1)[-1].removesuffix(".safetensors")
    rng = np.random.default_rng(7)
    img = cfg.get("image")
    image = rng.integers(0, 256, (img["size"], img["size"], img["channels"]), np.uint8) if img else None
    tokens = np.array([1, 2], np.int64) if cfg.get("language") else None
    feeds = {k: v for k, v in (("image", image), ("tokens", tokens)) if v is not None}
    ours, package = Session(lib, path), mmvae.Model(path)
    words = None if tokens is None else tokens.tolist()
    try:
        traj = ours.generate(image, tokens)
        runs = {
            "generate": (onnx_export.build_generate, feeds, lambda: ours.generate(image, tokens),
                         lambda: package.generate(image, words)),
            "caption": (onnx_export.build_caption,
                        {"trajectory": traj} | ({"image": image} if img else {}),
                        lambda: ours.caption(traj, image), lambda: package.caption(traj, image)),
        }
        for p in args.paths:
            build, f, call_ours, call_package = runs[p]
            s = ort_session(build(cfg, tensors), args.threads)
            fns = {f"ort-{args.threads}t": lambda: s.run(None, f)}
            if args.threads == 1:  # our runtime is single-threaded by design
                fns["ours-ctypes-1t"] = call_ours
                fns["ours-python-1t"] = call_package
            for impl, stats in latencies(fns, args.calls).items():
                report(impl, p, name, args.calls, stats, args.threads)
    finally:
        ours.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lib", required=True)
    ap.add_argument("--threads", type=int, required=True)
    ap.add_argument("--calls", type=int, default=10000)
    ap.add_argument("--paths", default="generate,caption")
    ap.add_argument("models", nargs="+")
    args = ap.parse_args()
    args.paths = args.paths.split(",")
    lib = Library(args.lib)
    print(f"onnxruntime {ort.__version__}, intra_op_num_threads={args.threads}", flush=True)
    report(f"ort-{args.threads}t", "empty-call", "-", args.calls,
           latency(empty_ort(args.threads), args.calls), args.threads)
    if args.threads == 1:
        s = Session(lib, args.models[0])
        info = ModelInfo()
        report("ours-ctypes-1t", "empty-call", "-", args.calls,
               latency(lambda: s.api.mmvae_model_info_get(s.model, ctypes.byref(info)), args.calls),
               args.threads)
        s.close()
    for path in args.models:
        bench_model(lib, path, args)


if __name__ == "__main__":
    main()
