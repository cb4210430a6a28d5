#!/usr/bin/env python3
"""The candle trainer's training model and objective in PyTorch (optional: torch is a 5 GB
install): every encoder and decoder of a model file in torch's own layers, the MVAE subset ELBOs
and the MMVAE IWAE / DReG objective of trainer/src/objective.rs with the options of the recipe's
TOML, and Adam; checked against candle's loss, parts and gradients on one fixed batch, and timed.

  torch_train.py check DIR                 # the files of `cargo run --example loss_of_batch -- DIR`
  torch_train.py speed --threads N [--steps 3] DIR [CASE...]   # CASE = RECIPE-MIXING
"""

import argparse
import math
import time
import tomllib
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mmvae import onnx as onnx_export
from torch_peer import ImageEncoder, conv, linear, transformer_layer, unit_chw

CONFIGS = Path(__file__).resolve().parents[2] / "trainer" / "configs"
LOG_SIGMA_FLOOR = -6.0  # loss.rs
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
LOG_2PI = math.log(2 * math.pi)
# Parity bounds against torch in float64 (README.md): loss and parts per value; gradients per
# tensor as max|g - g64| / (max|g64| + 1e-6 of the largest), and over all tensors as relative L2.
# The f32 sums run over up to 12,288 values per row and 400k per sigma, in different orders.
VALUE_RTOL, VALUE_ATOL = 2e-5, 1e-5
GRAD_TOL, GRAD_L2_TOL = 1e-2, 1e-2


# ---------------------------------------------------------------- model, with file names


class Loader:
    """Builds torch layers from the file's tensors and remembers which parameter (and which rows
    of torch's packed q/k/v projection) holds each file name, for the gradient comparison."""

    def __init__(self, tensors):
        self.t = {k: torch.from_numpy(v) for k, v in tensors.items()}
        self.names = {}  # file name -> (parameter, row slice or None)

    def track(self, prefix, layer):
        for p in ("weight", "bias"):
            self.names[f"{prefix}.{p}"] = (getattr(layer, p), None)
        return layer

    def linear(self, prefix):
        return self.track(prefix, linear(self.t, prefix))

    def conv(self, prefix, inp, s, transposed=False):
        return self.track(prefix, conv(self.t, prefix, inp, s, transposed))

    def embedding(self, name):
        layer = nn.Embedding.from_pretrained(self.t[name].clone(), freeze=False)
        self.names[name] = (layer.weight, None)
        return layer

    def layer(self, c, prefix, decoder):
        layer = transformer_layer(c, self.t, prefix, decoder)
        attns = [("self_attn", layer.self_attn)] + ([("cross_attn", layer.multihead_attn)] if decoder else [])
        for name, mha in attns:
            d = mha.embed_dim
            for i, p in enumerate("qkv"):
                rows = slice(i * d, (i + 1) * d)
                self.names[f"{prefix}.{name}.{p}_proj.weight"] = (mha.in_proj_weight, rows)
                self.names[f"{prefix}.{name}.{p}_proj.bias"] = (mha.in_proj_bias, rows)
            self.track(f"{prefix}.{name}.o_proj", mha.out_proj)
        norms = ("norm1", "norm2", "norm3") if decoder else ("norm1", "norm2")
        for n in ("linear1", "linear2") + norms:
            self.track(f"{prefix}.{n}", getattr(layer, n))
        return layer


class ImageDecoder(nn.Module):
    def __init__(self, c, ld):
        super().__init__()
        self.fcs = nn.ModuleList(ld.linear(f"img_dec.fcs.{j}") for j in range(len(c["dec_hidden"])))
        decs, ch = [], c["dec_channels"]
        for j, s in enumerate(c["dec_convs"]):
            decs.append(ld.conv(f"img_dec.deconvs.{j}", ch, s, True))
            ch = s["out"]
        self.deconvs = nn.ModuleList(decs)
        self.map = (c["dec_channels"], c["dec_size"])

    def forward(self, z):
        x = z
        for fc in self.fcs:
            x = torch.relu(fc(x))
        x = x.reshape(x.shape[0], self.map[0], self.map[1], self.map[1])
        for j, d in enumerate(self.deconvs):
            x = d(x)
            x = torch.relu(x) if j + 1 < len(self.deconvs) else x
        return torch.sigmoid(x)


class SeqEncoder(nn.Module):
    """Input layer + pe, encoder layers with the key-padding mask, mean over the valid steps."""

    def __init__(self, c, prefix, ld, embed):
        super().__init__()
        self.input = ld.embedding(f"{prefix}.embed.weight") if embed else ld.linear(f"{prefix}.input")
        self.layers = nn.ModuleList(ld.layer(c, f"{prefix}.layers.{i}", False) for i in range(c["enc_layers"]))
        self.mu, self.logvar = ld.linear(f"{prefix}.mu"), ld.linear(f"{prefix}.logvar")
        self.register_buffer("pe", torch.from_numpy(onnx_export.positional_encoding(c["max_len"], c["d_model"])))

    def forward(self, x, lengths):
        t = x.shape[1]
        h = self.input(x) + self.pe[:t]
        pad = torch.arange(t)[None, :] >= lengths[:, None]  # True = not attended to
        for layer in self.layers:
            h = layer(h, src_key_padding_mask=pad)
        w = (~pad).to(h.dtype) / lengths.clamp(1, t)[:, None]
        pooled = (w[:, :, None] * h).sum(1)
        return self.mu(pooled), self.logvar(pooled)


class SeqDecoder(nn.Module):
    """Queries pe[:max_len] for every row, memory latent_proj(z) as memory_tokens rows, no masks."""

    def __init__(self, c, prefix, ld):
        super().__init__()
        self.latent_proj, self.output = ld.linear(f"{prefix}.latent_proj"), ld.linear(f"{prefix}.output")
        self.layers = nn.ModuleList(ld.layer(c, f"{prefix}.layers.{i}", True) for i in range(c["dec_layers"]))
        self.register_buffer("pe", torch.from_numpy(onnx_export.positional_encoding(c["max_len"], c["d_model"])))
        self.d = c["d_model"]

    def forward(self, z):
        mem = self.latent_proj(z).reshape(z.shape[0], -1, self.d)
        x = self.pe[None].expand(z.shape[0], -1, -1)
        for layer in self.layers:
            x = layer(x, mem)
        return self.output(x)


class TrainModel(nn.Module):
    """Every encoder and decoder of one model file, modalities in the fixed order."""

    def __init__(self, cfg, tensors):
        super().__init__()
        if cfg.get("image", {}).get("film"):
            raise ValueError("torch_train.py mirrors no film model (the trainer's film_dropout draws)")
        self.cfg, ld = cfg, Loader(tensors)
        with torch.no_grad():
            self.modalities = [m for m in ("image", "trajectory", "language") if cfg.get(m)]
            if cfg.get("image"):
                self.img_enc, self.img_dec = ImageEncoder(cfg["image"], ld.conv, ld.linear), ImageDecoder(cfg["image"], ld)
            if cfg.get("trajectory"):
                c = cfg["trajectory"]
                self.traj_enc, self.traj_dec = SeqEncoder(c, "traj_enc", ld, False), SeqDecoder(c, "traj_dec", ld)
            if cfg.get("language"):
                c = cfg["language"]
                self.lang_enc, self.lang_dec = SeqEncoder(c, "lang_enc", ld, True), SeqDecoder(c, "lang_dec", ld)
        missing = set(tensors) ^ set(ld.names)
        if missing:
            raise ValueError(f"tensors not mapped to torch parameters: {sorted(missing)}")
        self.names = ld.names
        self.train()

    def experts(self, b):
        out = []
        if "image" in self.modalities:
            out.append(self.img_enc(b["images"]))
        if "trajectory" in self.modalities:
            out.append(self.traj_enc(b["traj"], b["traj_len"]))
        if "language" in self.modalities:
            out.append(self.lang_enc(b["tokens"], b["tok_len"]))
        return out

    def decode(self, m, z):
        return {"image": self.img_dec, "trajectory": self.traj_dec, "language": self.lang_dec}[m](z)

    def file_grads(self):
        """Gradient per file tensor name (zeros where no gradient reached the parameter)."""
        out = {}
        for name, (p, rows) in self.names.items():
            g = p.grad if p.grad is not None else torch.zeros_like(p)
            out[name] = g[rows] if rows is not None else g
        return out


# ---------------------------------------------------------------- objective (objective.rs)


def objective_config(recipe):
    """The [train] options of trainer/configs/RECIPE.toml with the trainer's serde defaults."""
    t = tomllib.loads((CONFIGS / f"{recipe}.toml").read_text())["train"]
    return {"recon": t["recon"], "beta": t.get("beta", 1.0), "mvae_subsets": t["mvae_subsets"],
            "mvae_cross": t.get("mvae_cross", False), "rescale_image": t.get("rescale_image", False),
            "logvar_ceiling": t.get("logvar_ceiling"), "mmvae_objective": t["mmvae_objective"],
            "k": t.get("k", 1), "lr": t["lr"], "weight_decay": t.get("weight_decay", 0.0),
            "amsgrad": t.get("amsgrad", True)}


def gaussian_recon(x, mean, kind):
    """Per-row loss (rows,): sum of squares, or the sigma-VAE NLL with one shared sigma."""
    d2 = (x - mean).flatten(1).square()
    if kind == "mse":
        return d2.sum(1)
    log_sigma = 0.5 * torch.log(d2.mean() + 1e-12)
    log_sigma = F.softplus(log_sigma - LOG_SIGMA_FLOOR) + LOG_SIGMA_FLOOR
    return (0.5 * d2 * torch.exp(-2 * log_sigma) + log_sigma + HALF_LOG_2PI).sum(1)


def token_ce(logits, tokens, lengths):
    """Per-row cross-entropy over the words and the end token; later pads masked."""
    picked = torch.log_softmax(logits, -1).gather(2, tokens[:, :, None])[:, :, 0]
    mask = torch.arange(tokens.shape[1])[None, :] <= lengths[:, None]
    return -(picked * mask).sum(1)


def target(m, b):
    return {"image": lambda: unit_chw(b["images"]), "trajectory": lambda: b["traj"]}[m]()


def recon_nll(model, m, z, b, reps, kind):
    """Per-row loss (reps * b,) against the batch's targets repeated `reps` times (one sigma)."""
    pred = model.decode(m, z)
    if m == "language":
        return token_ce(pred, b["tokens"].repeat(reps, 1), b["tok_len"].repeat(reps))
    x = target(m, b)
    return gaussian_recon(x.repeat(reps, *[1] * (x.dim() - 1)), pred, kind)


def recon_chunked(model, m, z, b, chunks, kind):
    """`chunks` stacked batches decoded at once, each its own sigma-VAE batch; summed (b,)."""
    if m == "language":
        return recon_nll(model, m, z, b, chunks, kind).reshape(chunks, -1).sum(0)
    pred, x, n = model.decode(m, z), target(m, b), b["traj_len"].shape[0]
    return torch.stack([gaussian_recon(x, pred[c * n:(c + 1) * n], kind) for c in range(chunks)]).sum(0)


def recon_weight(cfg, m, o):
    i, t = cfg.get("image"), cfg.get("trajectory")
    if o["rescale_image"] and m == "image" and i and t:
        return t["max_len"] * t["dim"] / (i["channels"] * i["size"] * i["size"])
    return 1.0


def poe(experts, prior):
    """Product of experts in precision form through log-sum-exp (mixing.rs)."""
    neg = [-lv for _, lv in experts] + ([torch.zeros_like(experts[0][1])] if prior else [])
    mus = [mu for mu, _ in experts] + ([torch.zeros_like(experts[0][0])] if prior else [])
    stacked = torch.stack(neg)
    log_t = torch.logsumexp(stacked, 0)
    return (torch.exp(stacked - log_t) * torch.stack(mus)).sum(0), -log_t


def sample(mu, lv, eps):
    return eps * torch.exp(0.5 * lv) + mu


def kl_to_standard(mu, lv):
    return 0.5 * (torch.exp(lv) + mu.square() - lv - 1).sum(-1)


def log_density(mu, lv, z):
    return -0.5 * ((z - mu).square() / torch.exp(lv) + lv + LOG_2PI).sum(-1)


def log_standard_normal(z):
    return -0.5 * (z.square() + LOG_2PI).sum(-1)


def subsets(n, kind):
    if kind == "original":
        return [list(range(n))] + [[i] for i in range(n)]
    return [[i for i in range(n) if mask >> i & 1] for mask in range(1, 1 << n)]


def mvae(model, b, o, experts, noise):
    subs = subsets(len(experts), o["mvae_subsets"])
    zs, kl = [], 0
    for s, eps in zip(subs, noise, strict=True):
        mu, lv = poe([experts[i] for i in s], True)
        zs.append(sample(mu, lv, eps))
        kl = kl + kl_to_standard(mu, lv)
    total, parts = o["beta"] * kl, {}
    for i, m in enumerate(model.modalities):
        holding = [k for k, s in enumerate(subs) if o["mvae_cross"] or i in s]
        rows = recon_chunked(model, m, torch.cat([zs[k] for k in holding]), b, len(holding), o["recon"])
        parts[m] = rows.mean()
        total = total + rows * recon_weight(model.cfg, m, o)
    parts["kl"] = kl.mean()
    return total.mean(), parts


def mmvae(model, b, o, experts, noise):
    """Stratified IWAE over the mixture, beta tempering log p(z) - log q(z); DReG as objective.rs:
    the decoders get w~ d log w, and a hook multiplies the gradient reaching the samples by
    (1 - beta) + beta w~ (the encoders' (1 - beta) w~ + beta w~^2)."""
    nm, k, (n, zdim) = len(experts), o["k"], experts[0][0].shape
    dreg = o["mmvae_objective"] == "dreg"
    z = torch.stack([sample(mu, lv, eps) for (mu, lv), eps in zip(experts, noise, strict=True)])
    rows, log_px, parts = z.reshape(nm * k * n, zdim), 0, {}
    for m in model.modalities:
        nll = recon_nll(model, m, rows, b, nm * k, o["recon"])
        parts[m] = nll.mean()
        log_px = log_px - nll * recon_weight(model.cfg, m, o)
    qs = [(mu.detach(), lv.detach()) if dreg else (mu, lv) for mu, lv in experts]
    log_q = torch.logsumexp(torch.stack([log_density(mu, lv, z) for mu, lv in qs]), 0) - math.log(nm)
    log_w = log_px.reshape(nm, k, n) + o["beta"] * (log_standard_normal(z) - log_q)
    parts["iwae"] = -(torch.logsumexp(log_w, 1) - math.log(k)).mean()
    if not dreg:
        return parts["iwae"], parts
    w = torch.softmax(log_w, 1).detach()
    if z.requires_grad:
        z.register_hook(lambda g: g * ((1 - o["beta"]) + o["beta"] * w[..., None]))
    return -(w * log_w).sum() / (nm * n), parts


def evaluate(model, b, o, noise):
    """(loss, parts) as objective::evaluate, with the encoders' log-variance ceiling."""
    experts = model.experts(b)
    loss, parts = (mvae if model.cfg["mixing"] == "mvae" else mmvae)(model, b, o, experts, noise)
    if o["logvar_ceiling"] is not None:
        c = o["logvar_ceiling"]
        parts["logvar_excess"] = sum(torch.relu(lv - c).square().sum(1).mean() for _, lv in experts)
        loss = loss + parts["logvar_excess"]
    return loss, parts


# ---------------------------------------------------------------- cases, check, speed


def load_case(stem, perturb=None):
    """(model, objective options, batch, fed noise, candle's tensors) of DIR/RECIPE-MIXING;
    `perturb` names a weight whose first value gets +1e-2 in torch only (a negative check)."""
    cfg, tensors = onnx_export.read_model(f"{stem}.model.safetensors")
    if perturb:
        tensors[perturb].flat[0] += 1e-2
    _, saved = onnx_export.read_model(f"{stem}.batch.safetensors")
    t = {k: torch.from_numpy(v) for k, v in saved.items()}
    b = {"traj_len": t["batch.traj_len"].long(), "tok_len": t["batch.tok_len"].long()}
    for key in ("images", "traj"):
        if f"batch.{key}" in t:
            b[key] = t[f"batch.{key}"]
    if "batch.tokens" in t:
        b["tokens"] = t["batch.tokens"].long()
    noise = [t[f"noise.{i}"] for i in range(sum(k.startswith("noise.") for k in t))]
    recipe = Path(stem).name.rsplit("-", 1)[0]
    return TrainModel(cfg, tensors), objective_config(recipe), b, noise, t


def cases(directory, names):
    stems = sorted(p.name.removesuffix(".model.safetensors") for p in Path(directory).glob("*.model.safetensors"))
    chosen = names or stems
    if not chosen or set(chosen) - set(stems):
        raise SystemExit(f"{directory}: no case {sorted(set(chosen) - set(stems)) or 'at all'} (have {stems})")
    return [str(Path(directory) / s) for s in chosen]


def evaluate_at(case, dtype):
    """Loss, parts and file-named gradients of torch in `dtype` on the case's batch and noise."""
    model, o, b, noise, _ = case
    model = model.to(dtype)
    b = {k: v.to(dtype) if v.is_floating_point() else v for k, v in b.items()}
    loss, parts = evaluate(model, b, o, [e.to(dtype) for e in noise])
    loss.backward()
    values = {"loss": loss.item()} | {k: v.item() for k, v in parts.items()}
    return values, {k: v.detach().double() for k, v in model.file_grads().items()}


def grad_errors(grads, ref):
    """(worst per-tensor max|g - ref| / (max|ref| + floor), its name, global relative L2 error)."""
    floor = 1e-6 * max(g.abs().max().item() for g in ref.values())
    worst = max(((grads[n] - r).abs().max().item() / (r.abs().max().item() + floor), n) for n, r in ref.items())
    num = sum((grads[n] - r).square().sum().item() for n, r in ref.items())
    return worst[0], worst[1], math.sqrt(num / sum(r.square().sum().item() for r in ref.values()))


def run_check(args):
    """torch (f32) and candle (f32) against torch in f64, on the same weights, batch and noise."""
    torch.set_num_threads(1)
    ok = True
    for stem in cases(args.dir, args.cases):
        case = load_case(stem, args.perturb)
        ref_values, ref_grads = evaluate_at(load_case(stem), torch.float64)
        t_values, t_grads = evaluate_at(case, torch.float32)
        saved = case[4]
        c_values = {k: saved[f"candle.{'loss' if k == 'loss' else 'part.' + k}"].item() for k in ref_values}
        c_grads = {n: saved.get(f"candle.grad.{n}", torch.zeros(g.shape)).double() for n, g in ref_grads.items()}
        k = f" (K = {case[1]['k']})" if case[0].cfg["mixing"] == "mmvae" else ""
        print(f"\n{Path(stem).name}{k}: {'':15} torch f64  |torch f32 - f64|  |candle - f64|")
        for name, ref in ref_values.items():
            tol = VALUE_ATOL + VALUE_RTOL * abs(ref)
            errs = [abs(v[name] - ref) for v in (t_values, c_values)]
            good = max(errs) <= tol
            ok &= good
            print(f"  {name:22} {ref:14.6f}  {errs[0]:16.2e}  {errs[1]:13.2e}  {'ok' if good else 'FAIL'}")
        for who, grads in (("torch f32", t_grads), ("candle", c_grads)):
            worst, name, rel = grad_errors(grads, ref_grads)
            good = worst <= GRAD_TOL and rel <= GRAD_L2_TOL
            ok &= good
            print(f"  gradients, {who:9} vs f64 ({len(ref_grads)} tensors): relative L2 {rel:.2e}, worst tensor "
                  f"{worst:.2e} ({name})  {'ok' if good else 'FAIL'}")
    print("\nparity", "ok" if ok else "FAILED")
    raise SystemExit(0 if ok else 1)


def run_speed(args):
    """Samples/s of full training steps (objective, backward, Adam) on the case's batch."""
    torch.set_num_threads(args.threads)
    for stem in cases(args.dir, args.cases):
        model, o, b, noise, _ = load_case(stem)
        opt = torch.optim.AdamW(model.parameters(), lr=o["lr"], weight_decay=o["weight_decay"],
                                amsgrad=o["amsgrad"])
        gen = torch.Generator().manual_seed(0)

        def step():
            opt.zero_grad(set_to_none=True)
            eps = [torch.randn(e.shape, generator=gen) for e in noise]
            evaluate(model, b, o, eps)[0].backward()
            opt.step()

        for _ in range(args.warmup):
            step()
        start = time.perf_counter()
        for _ in range(args.steps):
            step()
        secs = time.perf_counter() - start
        n = b["traj_len"].shape[0]
        k = f", K = {o['k']}" if model.cfg["mixing"] == "mmvae" else ""
        print(f"torch-{args.threads}t {Path(stem).name:>16}: {args.steps * n / secs:8.1f} samples/s "
              f"({secs * 1000 / args.steps:.0f} ms/step{k})", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check")
    c.add_argument("--perturb", metavar="TENSOR", help="add 1e-2 to its first value in torch's copy only")
    c.add_argument("dir")
    c.add_argument("cases", nargs="*")
    s = sub.add_parser("speed")
    s.add_argument("--threads", type=int, required=True)
    s.add_argument("--steps", type=int, default=3)
    s.add_argument("--warmup", type=int, default=3, help="untimed steps first, as train_speed's BENCH_WARMUP")
    s.add_argument("dir")
    s.add_argument("cases", nargs="*")
    args = ap.parse_args()
    torch.manual_seed(0)  # layer construction draws initial weights, all overwritten by the file
    run_check(args) if args.cmd == "check" else run_speed(args)


if __name__ == "__main__":
    main()
