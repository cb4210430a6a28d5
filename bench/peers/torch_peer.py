#!/usr/bin/env python3
"""PyTorch eager peer (optional: torch is a 5 GB install): the model file loaded into torch's own
layers (nn.Conv2d, nn.TransformerEncoderLayer / nn.TransformerDecoderLayer with key-padding
masks, nn.Linear), compared with ONNX Runtime and our runtime, and timed.

  torch_peer.py parity --lib libmmvae.so [--inputs 100] MODEL...
  torch_peer.py speed --threads N [--calls 10000] [--lib libmmvae.so] MODEL...
"""

import argparse

import numpy as np
import torch
from torch import nn

from mmvae import onnx as onnx_export
from mmvae import parity
from mmvae_ctypes import Library, Session
from speed import latencies, report


def load_linear(layer, t, prefix):
    layer.weight.copy_(t[f"{prefix}.weight"])
    layer.bias.copy_(t[f"{prefix}.bias"])


def load_attention(mha, t, prefix):
    """torch packs q, k, v into one in_proj; the file keeps them apart."""
    mha.in_proj_weight.copy_(torch.cat([t[f"{prefix}.{p}_proj.weight"] for p in "qkv"]))
    mha.in_proj_bias.copy_(torch.cat([t[f"{prefix}.{p}_proj.bias"] for p in "qkv"]))
    load_linear(mha.out_proj, t, f"{prefix}.o_proj")


def transformer_layer(c, t, prefix, decoder):
    kind = nn.TransformerDecoderLayer if decoder else nn.TransformerEncoderLayer
    layer = kind(c["d_model"], c["heads"], c["ff"], dropout=0.0, activation="gelu",
                 layer_norm_eps=onnx_export.LAYER_NORM_EPS, batch_first=True, norm_first=False)
    load_attention(layer.self_attn, t, f"{prefix}.self_attn")
    if decoder:
        load_attention(layer.multihead_attn, t, f"{prefix}.cross_attn")
    for name in ("linear1", "linear2") + (("norm1", "norm2", "norm3") if decoder else ("norm1", "norm2")):
        load_linear(getattr(layer, name), t, f"{prefix}.{name}")
    return layer


def linear(t, prefix):
    out, inp = t[f"{prefix}.weight"].shape
    layer = nn.Linear(inp, out)
    load_linear(layer, t, prefix)
    return layer


class SeqEncoder(nn.Module):
    """Encoder stack over a padded (1, max_len, d) batch with its key-padding mask, mean, heads."""

    def __init__(self, c, t, prefix):
        super().__init__()
        self.layers = nn.ModuleList(transformer_layer(c, t, f"{prefix}.layers.{i}", False)
                                    for i in range(c["enc_layers"]))
        self.mu, self.logvar = linear(t, f"{prefix}.mu"), linear(t, f"{prefix}.logvar")
        self.pe = torch.from_numpy(onnx_export.positional_encoding(c["max_len"], c["d_model"]))

    def forward(self, x, n):
        padded = torch.zeros(1, self.pe.shape[0], x.shape[-1])
        padded[0, :n] = x + self.pe[:n]
        pad = torch.arange(self.pe.shape[0])[None, :] >= n  # True = not attended to
        for layer in self.layers:
            padded = layer(padded, src_key_padding_mask=pad)
        pooled = padded[0, :n].mean(0, keepdim=True)
        return self.mu(pooled), self.logvar(pooled)


class SeqDecoder(nn.Module):
    """Queries pe[:max_len], memory latent_proj(z) as memory_tokens rows, no masks."""

    def __init__(self, c, t, prefix):
        super().__init__()
        self.latent_proj, self.output = linear(t, f"{prefix}.latent_proj"), linear(t, f"{prefix}.output")
        self.layers = nn.ModuleList(transformer_layer(c, t, f"{prefix}.layers.{i}", True)
                                    for i in range(c["dec_layers"]))
        self.pe = torch.from_numpy(onnx_export.positional_encoding(c["max_len"], c["d_model"]))
        self.d = c["d_model"]

    def forward(self, z):
        mem, x = self.latent_proj(z).reshape(1, -1, self.d), self.pe[None]
        for layer in self.layers:
            x = layer(x, mem)
        return self.output(x[0])


def conv(t, prefix, inp, s, transposed=False):
    """The file's convolution `prefix` (spec `s`: out, kernel, stride, padding) as a torch layer."""
    kind = nn.ConvTranspose2d if transposed else nn.Conv2d
    layer = kind(inp, s["out"], s["kernel"], s["stride"], s["padding"])
    load_linear(layer, t, prefix)
    return layer


def unit_chw(images):
    """(b, s, s, 3) pixel values 0..255 -> (b, 3, s, s) in [0, 1] (image.rs `to_chw_unit`)."""
    return images.permute(0, 3, 1, 2) * (1.0 / 255.0)


def spatial_softmax(x):
    """(b, c, h, w) -> (b, 2c): expected x, y of each channel's softmax map, x0, y0, x1, ..."""
    b, c, side, _ = x.shape
    p = torch.softmax(x.flatten(2), -1).reshape(b, c, side, side)
    g = torch.from_numpy(onnx_export.grid(side)).to(x.dtype)
    return torch.stack([(p * g[None, None, None, :]).sum((2, 3)),
                        (p * g[None, None, :, None]).sum((2, 3))], 2).reshape(b, 2 * c)


class ImageEncoder(nn.Module):
    """Batched (b, s, s, 3) pixels -> (mean, logvar); layers from `make_conv(prefix, inp, spec)`
    and `make_linear(prefix)`, so torch_train.py can track which parameter holds which name."""

    def __init__(self, c, make_conv, make_linear):
        super().__init__()
        self.c, convs, ch = c, [], c["channels"] + (2 if c["coord_conv"] else 0)
        for i, s in enumerate(c["enc_convs"]):
            convs.append(make_conv(f"img_enc.convs.{i}", ch, s))
            ch = s["out"]
        self.convs = nn.ModuleList(convs)
        self.fc, self.mu, self.logvar = (make_linear(f"img_enc.{p}") for p in ("fc", "mu", "logvar"))
        self.film = make_linear("img_enc.film") if c.get("film") else None
        g = torch.from_numpy(onnx_export.grid(c["size"]))
        self.register_buffer("coords", torch.stack(torch.meshgrid(g, g, indexing="xy"))[None])

    def forward(self, images, words_mu=None):
        """`words_mu` (b, Z), the words' expert mean, FiLMs the hidden layer of a film encoder."""
        x = unit_chw(images)
        if self.c["coord_conv"]:
            x = torch.cat([x, self.coords.expand(x.shape[0], -1, -1, -1)], 1)
        for layer in self.convs:
            x = torch.relu(layer(x))
        feats = x.flatten(1) if self.c["enc_head"] == "flatten" else spatial_softmax(x)
        h = self.fc(feats)
        if self.film is not None and words_mu is not None:
            scale, shift = self.film(words_mu).chunk(2, -1)
            h = h * (1 + scale) + shift
        h = torch.relu(h)
        return self.mu(h), self.logvar(h)


def joint(mixing, experts):
    """(mean, var) (B, Z) of the joint's point estimate: the PoE for mvae; for the mixtures the
    component c* = argmax_c log Σ_k N(mu_c; mu_k, var_k) (docs/model-format.md)."""
    def poe(sub, prior):
        precision = sum(torch.exp(-lv) for _, lv in sub) + (1.0 if prior else 0.0)
        var = 1 / precision
        return var * sum(mu * torch.exp(-lv) for mu, lv in sub), var

    if mixing == "mvae":
        return poe(experts, True)
    elif mixing == "mmvae":
        comps = [poe([e], False) for e in experts]
    else:
        n = len(experts)
        comps = [poe([e for i, e in enumerate(experts) if s >> i & 1], False) for s in range(1, 1 << n)]
    mus, vs = (torch.stack([c[i] for c in comps], 1) for i in (0, 1))  # (B, k, Z)
    diff = mus[:, :, None] - mus[:, None]  # (B, c, k, Z)
    log_n = -0.5 * (diff * diff / vs[:, None] + vs[:, None].log()).sum(-1)
    best = torch.logsumexp(log_n, 2).argmax(1)  # the first on a tie
    idx = best[:, None, None].expand(-1, 1, mus.shape[2])
    return mus.gather(1, idx)[:, 0], vs.gather(1, idx)[:, 0]


class TorchModel(nn.Module):
    """generate and caption of one model file, in torch."""

    def __init__(self, path):
        super().__init__()
        cfg, arrays = onnx_export.read_model(path)
        t = {k: torch.from_numpy(v) for k, v in arrays.items()}
        self.cfg = cfg
        with torch.no_grad():
            if cfg.get("image"):
                self.img = ImageEncoder(cfg["image"], lambda p, i, s: conv(t, p, i, s),
                                        lambda p: linear(t, p))
            if cfg.get("trajectory"):
                c = cfg["trajectory"]
                self.traj_in = linear(t, "traj_enc.input")
                self.traj_enc, self.traj_dec = SeqEncoder(c, t, "traj_enc"), SeqDecoder(c, t, "traj_dec")
                self.mean, self.std = torch.tensor(c["mean"]), torch.tensor(c["std"])
            if cfg.get("language"):
                self.embed = t["lang_enc.embed.weight"]
                self.lang_enc = SeqEncoder(cfg["language"], t, "lang_enc")
                self.lang_dec = SeqDecoder(cfg["language"], t, "lang_dec")
        self.eval()

    def posterior(self, image=None, traj=None, tokens=None):
        experts, words = [], None
        if tokens is not None and self.cfg.get("language"):
            words = self.lang_enc(self.embed[tokens], tokens.shape[0])
        if image is not None and self.cfg.get("image"):
            experts.append(self.img(image[None], None if words is None else words[0]))
        if traj is not None:
            experts.append(self.traj_enc(self.traj_in((traj - self.mean) / self.std), traj.shape[0]))
        if words is not None:
            experts.append(words)
        return joint(self.cfg["mixing"], experts)

    def generate(self, image, tokens):
        z, var = self.posterior(image=image, tokens=tokens)
        return self.traj_dec(z) * self.std + self.mean, z, var

    def caption(self, traj, image):
        z, var = self.posterior(image=image, traj=traj)
        logits = self.lang_dec(z)
        return logits, logits.argmax(-1), z, var


def as_torch(x):
    return {k: torch.from_numpy(v) for k, v in x.items()}


def run_parity(args):
    """Torch against ORT (as parity.py does for ours) and against our runtime, same inputs."""
    from mmvae_ctypes import Library, Session
    lib = Library(args.lib)
    for path in args.models:
        cfg, tensors = onnx_export.read_model(path)
        gen = parity.ort_session(onnx_export.build_generate(cfg, tensors))
        cap = parity.ort_session(onnx_export.build_caption(cfg, tensors)) if cfg.get("language") else None
        tm, ours = TorchModel(path), Session(lib, path)
        worst = {}
        same_words = 0
        for i, x in enumerate(parity.seeded_inputs(cfg, args.seed, args.inputs)):
            tx = as_torch(x)
            feeds = {k: v for k, v in x.items() if k in ("image", "tokens")}
            with torch.inference_mode():
                traj, zm, _ = tm.generate(tx.get("image"), tx.get("tokens"))
            ref = gen.run(["trajectory", "z_mean"], feeds)
            for name, a, b in [("torch-vs-ort trajectory", traj.numpy(), ref[0]),
                               ("torch-vs-ort z_mean", zm.numpy(), ref[1]),
                               ("ours-vs-torch trajectory", ours.generate(x.get("image"), x.get("tokens")),
                                traj.numpy()),
                               ("ours-vs-torch z_mean", ours.encode(x.get("image"), None, x.get("tokens"))[0],
                                zm.numpy()[0])]:
                worst.setdefault(name, parity.Worst()).add(a, b, f"input {i}")
            if cap:
                with torch.inference_mode():
                    _, words, _, _ = tm.caption(tx["trajectory"], tx.get("image"))
                same_words += np.array_equal(parity.caption_words(words.numpy()),
                                             ours.caption(x["trajectory"], x.get("image")))
        ours.close()
        print(f"\n{path}")
        for name, w in worst.items():
            print(f"  {name:26} max abs {w.abs:9.3e}  max rel {w.rel:9.3e}  worst/tol {w.ratio:7.3f}")
        if cap:
            print(f"  caption words, ours = torch: {same_words}/{args.inputs}")


def run_speed(args):
    """torch's latency per model and path; with --lib and one thread, our runtime (ctypes)
    takes turns with torch call by call, as speed.py does with ONNX Runtime."""
    torch.set_num_threads(args.threads)
    lib = Library(args.lib) if args.lib and args.threads == 1 else None
    rng = np.random.default_rng(7)
    for path in args.models:
        tm = TorchModel(path)
        name = path.rsplit("/", 1)[-1].removesuffix(".safetensors")
        image_np = rng.integers(0, 256, (64, 64, 3), np.uint8)
        tokens_np = np.array([1, 2], np.int64)
        image, tokens = torch.from_numpy(image_np), torch.from_numpy(tokens_np)
        ours = Session(lib, path) if lib else None
        try:
            with torch.inference_mode():
                traj = tm.generate(image, tokens)[0]
                traj_np = traj.numpy().copy()
                runs = {
                    "generate": (lambda: tm.generate(image, tokens),
                                 lambda: ours.generate(image_np, tokens_np)),
                    "caption": (lambda: tm.caption(traj, image),
                                lambda: ours.caption(traj_np, image_np)),
                }
                for p, (call_torch, call_ours) in runs.items():
                    fns = {f"torch-{args.threads}t": call_torch}
                    if ours:
                        fns["ours-ctypes-1t"] = call_ours
                    for impl, stats in latencies(fns, args.calls).items():
                        report(impl, p, name, args.calls, stats, args.threads)
        finally:
            if ours:
                ours.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("parity")
    p.add_argument("--lib", required=True)
    p.add_argument("--inputs", type=int, default=100)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("models", nargs="+")
    s = sub.add_parser("speed")
    s.add_argument("--threads", type=int, required=True)
    s.add_argument("--lib", help="libmmvae.so: with --threads 1, time our runtime in turns with torch")
    s.add_argument("--calls", type=int, default=10000)
    s.add_argument("models", nargs="+")
    args = ap.parse_args()
    torch.manual_seed(0)  # layer construction draws initial weights, all overwritten by the file
    run_parity(args) if args.cmd == "parity" else run_speed(args)


if __name__ == "__main__":
    main()
