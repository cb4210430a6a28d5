"""Build ONNX graphs (opset 17, standard operators only) of a model file's inference paths.

`generate`: image (u8 HWC) + instruction tokens -> trajectory, and the joint's point estimate
and variance. `caption`: trajectory + image -> logits, argmax words, and the joint posterior.
The weights are read from the .safetensors file with numpy alone (no torch), and the graphs
follow docs/model-format.md step by step, so ONNX Runtime is an implementation of that page
written independently of runtime/src.

Usage: python -m mmvae.onnx MODEL.safetensors -o OUT_DIR [--check N]
(writes OUT_DIR/generate.onnx and, for a model with language, OUT_DIR/caption.onnx; `--check N`
compares ONNX Runtime with the runtime on N seeded inputs: `mmvae.parity`).
"""

import argparse
import json
import math
import struct
import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 17  # LayerNormalization is standard from opset 17
IR_VERSION = 8  # the IR of opset 17; newer onnx packages write IRs older runtimes refuse
CONFIG_KEY = "mmvae.config"
LAYER_NORM_EPS = 1e-5
MODALITIES = ("image", "trajectory", "language")  # the fixed expert order of the format


def read_model(path):
    """(config dict, {name: float32 array}) of a model file, parsed with numpy only."""
    raw = Path(path).read_bytes()
    if len(raw) < 8:
        raise ValueError(f"{path}: {len(raw)} bytes is too short for a safetensors file")
    (n,) = struct.unpack("<Q", raw[:8])
    if 8 + n > len(raw):
        raise ValueError(f"{path}: header of {n} bytes runs past the end of the file")
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    if CONFIG_KEY not in meta:
        raise ValueError(f"{path}: no `{CONFIG_KEY}` in the safetensors metadata")
    data = raw[8 + n :]
    tensors = {}
    for name, info in header.items():
        if info["dtype"] != "F32":
            raise ValueError(f"{path}: tensor {name} is {info['dtype']}, not F32")
        start, end = info["data_offsets"]
        arr = np.frombuffer(data[start:end], dtype="<f4").astype(np.float32)
        tensors[name] = arr.reshape(info["shape"])
    return json.loads(meta[CONFIG_KEY]), tensors


def positional_encoding(rows, d):
    """pe (rows, d): sin / cos of t / 10000^(2k/d), computed in float64 and rounded once."""
    t = np.arange(rows, dtype=np.float64)[:, None]
    two_k = (np.arange(d) - np.arange(d) % 2).astype(np.float64)[None, :]
    angle = t / np.power(10000.0, two_k / d)
    pe = np.where(np.arange(d) % 2 == 0, np.sin(angle), np.cos(angle))
    return pe.astype(np.float32)


def grid(side):
    """linspace(-1, 1, side) in float32, as the format's coordinate channels."""
    if side < 2:
        return np.zeros(side, np.float32)
    i = np.arange(side, dtype=np.float32)
    return np.float32(-1.0) + np.float32(2.0) * i / np.float32(side - 1)


class Graph:
    """Nodes, initialisers and fresh names of one ONNX graph under construction."""

    def __init__(self, tensors):
        self.tensors = tensors
        self.nodes, self.inits, self.used = [], [], set()
        self.count = 0

    def fresh(self, hint):
        self.count += 1
        return f"{hint}_{self.count}"

    def weight(self, name):
        """A file tensor as an initialiser under its own name (added once)."""
        if name not in self.used:
            if name not in self.tensors:
                raise KeyError(f"the model file has no tensor {name}")
            self.inits.append(numpy_helper.from_array(self.tensors[name], name))
            self.used.add(name)
        return name

    def const(self, value, hint="c"):
        name = self.fresh(hint)
        self.inits.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    def op(self, kind, *inputs, hint=None, **attrs):
        out = self.fresh(hint or kind.lower())
        self.nodes.append(helper.make_node(kind, list(inputs), [out], **attrs))
        return out

    def model(self, inputs, outputs, name):
        g = helper.make_graph(self.nodes, name, inputs, outputs, self.inits)
        m = helper.make_model(g, opset_imports=[helper.make_opsetid("", OPSET)], ir_version=IR_VERSION)
        m.producer_name = "mmvae.onnx"
        onnx.checker.check_model(m)
        return m


# --- layers -------------------------------------------------------------------------------


def linear(g, x, prefix):
    """y = x Wᵀ + b on x (rows, in)."""
    return g.op("Gemm", x, g.weight(f"{prefix}.weight"), g.weight(f"{prefix}.bias"), transB=1)


def rows_of(g, x):
    """A 1-element int64 tensor holding x's row count."""
    return g.op("Shape", x, start=0, end=1)


def first_rows(g, table, x):
    """table[:rows(x)]: the positional encodings of a dynamic-length sequence."""
    return g.op("Slice", table, g.const(np.array([0], np.int64)), rows_of(g, x),
                g.const(np.array([0], np.int64)))


def split_heads(g, x, heads, dh, perm):
    """(rows, heads·dh) -> (heads, rows, dh) for perm (1, 0, 2), (heads, dh, rows) for (1, 2, 0)."""
    r = g.op("Reshape", x, g.const(np.array([-1, heads, dh], np.int64)))
    return g.op("Transpose", r, perm=list(perm))


def attention(g, x, mem, prefix, heads):
    """o_proj(softmax(Q Kᵀ / sqrt(dh)) V), queries from x, keys and values from mem."""
    d = g.tensors[f"{prefix}.q_proj.weight"].shape[0]
    dh = d // heads
    q = split_heads(g, linear(g, x, f"{prefix}.q_proj"), heads, dh, (1, 0, 2))
    kt = split_heads(g, linear(g, mem, f"{prefix}.k_proj"), heads, dh, (1, 2, 0))
    v = split_heads(g, linear(g, mem, f"{prefix}.v_proj"), heads, dh, (1, 0, 2))
    scale = g.const(np.array(1.0 / math.sqrt(dh), np.float32))
    scores = g.op("Mul", g.op("MatMul", q, kt), scale)
    heads_out = g.op("MatMul", g.op("Softmax", scores, axis=-1), v)
    merged = g.op("Reshape", g.op("Transpose", heads_out, perm=[1, 0, 2]),
                  g.const(np.array([-1, d], np.int64)))
    return linear(g, merged, f"{prefix}.o_proj")


def add_norm(g, x, s, prefix):
    """norm(x + s), LayerNorm over the last axis."""
    return g.op("LayerNormalization", g.op("Add", x, s), g.weight(f"{prefix}.weight"),
                g.weight(f"{prefix}.bias"), axis=-1, epsilon=LAYER_NORM_EPS)


def feed_forward(g, x, prefix):
    """linear2(gelu(linear1(x))), exact (erf) GELU."""
    h = linear(g, x, f"{prefix}.linear1")
    erf = g.op("Erf", g.op("Mul", h, g.const(np.array(1 / math.sqrt(2), np.float32))))
    one, half = g.const(np.array(1, np.float32)), g.const(np.array(0.5, np.float32))
    gelu = g.op("Mul", g.op("Mul", h, half), g.op("Add", erf, one))
    return linear(g, gelu, f"{prefix}.linear2")


def encoder_layer(g, x, prefix, heads):
    x = add_norm(g, x, attention(g, x, x, f"{prefix}.self_attn", heads), f"{prefix}.norm1")
    return add_norm(g, x, feed_forward(g, x, prefix), f"{prefix}.norm2")


def decoder_layer(g, x, mem, prefix, heads):
    x = add_norm(g, x, attention(g, x, x, f"{prefix}.self_attn", heads), f"{prefix}.norm1")
    x = add_norm(g, x, attention(g, x, mem, f"{prefix}.cross_attn", heads), f"{prefix}.norm2")
    return add_norm(g, x, feed_forward(g, x, prefix), f"{prefix}.norm3")


def encoder_stack(g, x, prefix, c):
    """(mu, logvar) (1, Z): encoder layers over the rows of x (all valid), mean, heads."""
    for i in range(c["enc_layers"]):
        x = encoder_layer(g, x, f"{prefix}.layers.{i}", c["heads"])
    pooled = g.op("ReduceMean", x, axes=[0], keepdims=1)
    return linear(g, pooled, f"{prefix}.mu"), linear(g, pooled, f"{prefix}.logvar")


def decoder_stack(g, z, prefix, c):
    """(max_len, out): queries pe[:max_len], memory latent_proj(z) as memory_tokens rows, no masks."""
    mem = g.op("Reshape", linear(g, z, f"{prefix}.latent_proj"),
               g.const(np.array([-1, c["d_model"]], np.int64)))
    x = g.const(positional_encoding(c["max_len"], c["d_model"]), "pe")
    for i in range(c["dec_layers"]):
        x = decoder_layer(g, x, mem, f"{prefix}.layers.{i}", c["heads"])
    return linear(g, x, f"{prefix}.output")


# --- modalities ---------------------------------------------------------------------------


def image_encoder(g, pixels, c, film=None):
    """(mu, logvar) of pixels (size, size, channels) u8 HWC; `film` = (LAYER, mu): an expert's
    mean (1, Z) scales and shifts the hidden layer, h · (1 + s) + t, [s, t] = LAYER(mu)."""
    x = g.op("Div", g.op("Cast", pixels, to=TensorProto.FLOAT), g.const(np.array(255, np.float32)))
    x = g.op("Transpose", x, perm=[2, 0, 1])
    side = c["size"]
    if c["coord_conv"]:
        gx = np.broadcast_to(grid(side)[None, :], (side, side))
        coords = np.stack([gx, gx.T]).astype(np.float32)  # x varies along columns, y along rows
        x = g.op("Concat", x, g.const(coords, "coords"), axis=0)
    x = g.op("Unsqueeze", x, g.const(np.array([0], np.int64)))
    for i, conv in enumerate(c["enc_convs"]):
        k, s, p = conv["kernel"], conv["stride"], conv["padding"]
        x = g.op("Conv", x, g.weight(f"img_enc.convs.{i}.weight"), g.weight(f"img_enc.convs.{i}.bias"),
                 kernel_shape=[k, k], strides=[s, s], pads=[p, p, p, p])
        side = (side + 2 * p - k) // s + 1
        x = g.op("Relu", x)
    if c["enc_head"] == "flatten":
        feats = g.op("Reshape", x, g.const(np.array([1, -1], np.int64)))
    else:
        channels = c["enc_convs"][-1]["out"]
        maps = g.op("Reshape", x, g.const(np.array([channels, side * side], np.int64)))
        gx = np.broadcast_to(grid(side)[None, :], (side, side)).reshape(-1)
        gy = np.broadcast_to(grid(side)[:, None], (side, side)).reshape(-1)
        xy = g.const(np.stack([gx, gy], axis=1).astype(np.float32), "grid")  # (H·W, 2)
        keypoints = g.op("MatMul", g.op("Softmax", maps, axis=-1), xy)  # (C, 2): x_c, y_c
        feats = g.op("Reshape", keypoints, g.const(np.array([1, -1], np.int64)))
    hidden = linear(g, feats, "img_enc.fc")
    if film is not None:
        h = c["enc_hidden"]
        st = linear(g, film[1], film[0])  # (1, 2H): scale, then shift
        ends = [g.const(np.array([a], np.int64)) for a in (0, h, 2 * h)]
        axis = g.const(np.array([1], np.int64))
        scale, shift = (g.op("Slice", st, ends[i], ends[i + 1], axis) for i in (0, 1))
        one = g.const(np.array(1, np.float32))
        hidden = g.op("Add", g.op("Mul", hidden, g.op("Add", scale, one)), shift)
    hidden = g.op("Relu", hidden)
    return linear(g, hidden, "img_enc.mu"), linear(g, hidden, "img_enc.logvar")


def trajectory_encoder(g, traj, c):
    """(mu, logvar) of traj (steps, dim) in world units; every step given is valid."""
    norm = g.op("Div", g.op("Sub", traj, g.const(np.array(c["mean"], np.float32))),
                g.const(np.array(c["std"], np.float32)))
    x = linear(g, norm, "traj_enc.input")
    pe = g.const(positional_encoding(c["max_len"], c["d_model"]), "pe")
    x = g.op("Add", x, first_rows(g, pe, x))
    return encoder_stack(g, x, "traj_enc", c)


def trajectory_decoder(g, z, c):
    """(max_len, dim) in world units."""
    out = decoder_stack(g, z, "traj_dec", c)
    std, mean = (g.const(np.array(c[k], np.float32)) for k in ("std", "mean"))
    return g.op("Add", g.op("Mul", out, std), mean, hint="trajectory")


def language_encoder(g, tokens, c):
    """(mu, logvar) of tokens (words,) int64: the words only, no padding."""
    x = g.op("Gather", g.weight("lang_enc.embed.weight"), tokens, axis=0)
    pe = g.const(positional_encoding(c["max_len"], c["d_model"]), "pe")
    x = g.op("Add", x, first_rows(g, pe, x))
    return encoder_stack(g, x, "lang_enc", c)


# --- the joint posterior ------------------------------------------------------------------


def product_of_experts(g, experts, prior):
    """(mu, var): precision form, T = [1 +] Σ exp(-logvar), var = 1 / T, mu = var Σ mu exp(-logvar)."""
    precisions = [g.op("Exp", g.op("Neg", lv)) for _, lv in experts]
    weighted = [g.op("Mul", mu, p) for (mu, _), p in zip(experts, precisions)]
    if prior:
        precisions.insert(0, g.const(np.array(1, np.float32)))
    var = g.op("Div", g.const(np.array(1, np.float32)), g.op("Sum", *precisions))
    return g.op("Mul", var, g.op("Sum", *weighted)), var


def joint(g, mixing, experts):
    """(mean, var) (1, Z) of the joint's point estimate: the PoE for mvae; for the mixtures the
    component c* = argmax_c log Σ_k N(mu_c; mu_k, var_k) (docs/model-format.md)."""
    if mixing == "mvae":
        return product_of_experts(g, experts, prior=True)
    elif mixing == "mmvae":
        comps = [product_of_experts(g, [e], prior=False) for e in experts]
    elif mixing == "mopoe":
        n = len(experts)
        subsets = [[e for i, e in enumerate(experts) if s >> i & 1] for s in range(1, 1 << n)]
        comps = [product_of_experts(g, sub, prior=False) for sub in subsets]
    else:
        raise ValueError(f"unknown mixing {mixing!r}")
    mus = g.op("Concat", *[mu for mu, _ in comps], axis=0)  # (k, Z)
    vs = g.op("Concat", *[v for _, v in comps], axis=0)
    diff = g.op("Sub", g.op("Unsqueeze", mus, g.const(np.array([1], np.int64))),
                g.op("Unsqueeze", mus, g.const(np.array([0], np.int64))))  # (c, k, Z)
    terms = g.op("Add", g.op("Div", g.op("Mul", diff, diff), vs), g.op("Log", vs))
    log_n = g.op("Mul", g.const(np.array(-0.5, np.float32)),
                 g.op("ReduceSum", terms, g.const(np.array([2], np.int64)), keepdims=0))  # (c, k)
    log_p = g.op("ReduceLogSumExp", log_n, axes=[1], keepdims=0)  # (c,)
    best = g.op("ArgMax", log_p, axis=0, keepdims=1)  # (1,): the first on a tie
    return g.op("Gather", mus, best, axis=0), g.op("Gather", vs, best, axis=0)


# --- the two graphs -----------------------------------------------------------------------


def value(name, elem, shape):
    return helper.make_tensor_value_info(name, elem, shape)


def rename(g, src, dst):
    g.nodes.append(helper.make_node("Identity", [src], [dst]))


def posterior_outputs(g, cfg, experts):
    """The joint's mean and variance as graph outputs; returns the mean (the decoded z). A
    mixture's image expert that has read the trajectory (film_trajectory) is decoded alone."""
    if (cfg["mixing"] != "mvae" and (cfg.get("image") or {}).get("film_trajectory")
            and set(experts) == {"image", "trajectory"}):
        mean, var = product_of_experts(g, [experts["image"]], prior=False)
    else:
        mean, var = joint(g, cfg["mixing"], [experts[m] for m in MODALITIES if m in experts])
    rename(g, mean, "z_mean")
    rename(g, var, "z_var")
    z = cfg["latent_dim"]
    return mean, [value("z_mean", TensorProto.FLOAT, [1, z]), value("z_var", TensorProto.FLOAT, [1, z])]


def image_input(g, cfg, experts, inputs):
    """The image input and its expert, which reads the words' expert when it is there (film),
    else the trajectory's (film_trajectory)."""
    c = cfg.get("image")
    if c:
        inputs.append(value("image", TensorProto.UINT8, [c["size"], c["size"], c["channels"]]))
        words, traj = experts.get("language"), experts.get("trajectory")
        film = None
        if c.get("film") and words:
            film = ("img_enc.film", words[0])
        elif c.get("film_trajectory") and traj and not words:
            film = ("img_enc.film_trajectory", traj[0])
        experts["image"] = image_encoder(g, "image", c, film)


def build_generate(cfg, tensors):
    """image [S, S, C] u8 (+ tokens [words] int64) -> trajectory [T, dim], z_mean, z_var."""
    t = cfg.get("trajectory")
    if not t:
        raise ValueError("generate needs a trajectory modality")
    g, inputs, experts = Graph(tensors), [], {}
    if cfg.get("language"):  # first: a film image expert reads this expert's mean
        experts["language"] = language_encoder(g, "tokens", cfg["language"])
    image_input(g, cfg, experts, inputs)
    if cfg.get("language"):
        inputs.append(value("tokens", TensorProto.INT64, ["words"]))
    z, outputs = posterior_outputs(g, cfg, experts)
    rename(g, trajectory_decoder(g, z, t), "trajectory")
    outputs.insert(0, value("trajectory", TensorProto.FLOAT, [t["max_len"], t["dim"]]))
    return g.model(inputs, outputs, "mmvae_generate")


def build_caption(cfg, tensors):
    """trajectory [steps, dim] (+ image [S, S, C] u8) -> logits [L, V], words [L], z_mean, z_var."""
    t, lang = cfg.get("trajectory"), cfg.get("language")
    if not (t and lang):
        raise ValueError("caption needs trajectory and language modalities")
    g, inputs, experts = Graph(tensors), [value("trajectory", TensorProto.FLOAT, ["steps", t["dim"]])], {}
    experts["trajectory"] = trajectory_encoder(g, "trajectory", t)
    image_input(g, cfg, experts, inputs)
    z, outputs = posterior_outputs(g, cfg, experts)
    logits = decoder_stack(g, z, "lang_dec", lang)
    rename(g, logits, "logits")
    g.nodes.append(helper.make_node("ArgMax", [logits], ["words"], axis=1, keepdims=0))
    shape = [lang["max_len"], len(lang["vocab"])]
    outputs[:0] = [value("logits", TensorProto.FLOAT, shape),
                   value("words", TensorProto.INT64, [lang["max_len"]])]
    return g.model(inputs, outputs, "mmvae_caption")


def build_graphs(cfg, tensors):
    """{"generate": ModelProto, "caption": ModelProto} for the paths the model has."""
    graphs = {}
    if cfg.get("trajectory"):
        graphs["generate"] = build_generate(cfg, tensors)
        if cfg.get("language"):
            graphs["caption"] = build_caption(cfg, tensors)
    return graphs


def build_all(path):
    """(config, build_graphs) of a model file."""
    cfg, tensors = read_model(path)
    return cfg, build_graphs(cfg, tensors)


def export(path, out_dir):
    """Write OUT_DIR/{generate,caption}.onnx of a model file; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _, graphs = build_all(path)
    written = []
    for name, m in graphs.items():
        onnx.save(m, out / f"{name}.onnx")
        written.append(out / f"{name}.onnx")
    return written


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m mmvae.onnx",
                                 description="ONNX graphs of a model file's inference paths")
    ap.add_argument("model", help="model file (.safetensors)")
    ap.add_argument("-o", "--out", required=True, help="folder for generate.onnx, caption.onnx")
    ap.add_argument("--check", type=int, default=0, metavar="N",
                    help="then compare ONNX Runtime with the runtime on N seeded inputs")
    args = ap.parse_args(argv)
    try:
        for path in export(args.model, args.out):
            print(f"wrote {path} (opset {OPSET})")
    except (OSError, ValueError, KeyError) as e:
        sys.exit(f"mmvae.onnx: {args.model}: {e}")
    if args.check:
        from . import parity

        failures = parity.report(args.model, args.check, seed=7)
        for f in failures:
            print(f"mmvae.onnx: FAIL {f}", file=sys.stderr)
        sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
