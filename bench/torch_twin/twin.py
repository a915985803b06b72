#!/usr/bin/env python3
"""PyTorch twin of the ppt-forecast model (lib/forecast/src/model.rs, nn.rs), for `ppt bench train`.

The same layers, widths and parameter names and shapes as candle's model, so that it loads a
`model.safetensors` written by `ppt_forecast::save_model` (or the `weights.safetensors` that
`ppt bench train` exports), the same forward pass, the same loss (winner-takes-all Smooth-L1 on
the mode nearest to the truth by summed distance, cross-entropy on that mode, the plausibility
penalty) and the same optimiser (AdamW, constant learning rate, global-norm clipping).

Modes (DIR is a folder written by `ppt_forecast::bench::write_twin_inputs`):

    twin.py probe                 prints the torch version and thread count, or why torch does not import
    twin.py check DIR             runs the first batch with the exported weights and compares the
                                  outputs, loss, gradients and the loss after one step with candle's
    twin.py bench DIR --steps N --warmup W --threads T
                                  times N training steps after W untimed ones, cycling the batches

Each mode prints one JSON object on its last line of output. Needs torch only (no numpy, no
safetensors package: the files are read here). Where torch is missing it prints
{"error": ...} and exits with status 2. CPU wheel: pip install torch --index-url
https://download.pytorch.org/whl/cpu
"""

import argparse
import json
import math
import os
import struct
import sys
import time

torch = None
nn = None
F = None


def import_torch():
    """Imports torch into the module globals, or prints why it does not import and exits 2."""
    global torch, nn, F
    try:
        import torch as _torch
        import torch.nn as _nn
        import torch.nn.functional as _F
    except Exception as e:  # ImportError, or missing shared libraries (OSError, ValueError)
        print(json.dumps({"error": f"torch does not import: {type(e).__name__}: {e}"}))
        sys.exit(2)
    torch, nn, F = _torch, _nn, _F


def read_safetensors(path):
    """Reads a safetensors file into a dict of CPU tensors (F32, F64 and U8 only)."""
    dtypes = {"F32": torch.float32, "F64": torch.float64, "U8": torch.uint8}
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    body = memoryview(data)[8 + n :]
    out = {}
    for name, e in header.items():
        if name == "__metadata__":
            continue
        start, end = e["data_offsets"]
        dtype = dtypes[e["dtype"]]
        if end == start:
            t = torch.zeros(e["shape"], dtype=dtype)
        else:
            t = torch.frombuffer(bytearray(body[start:end]), dtype=dtype).reshape(e["shape"])
        out[name] = t
    return out


# ---- the model ----------------------------------------------------------------------------------


def build_modules():
    """Defines the module classes once torch is imported."""

    class Linear(nn.Module):
        """Affine map, weight stored [in, out] as candle stores it."""

        def __init__(self, inp, out):
            super().__init__()
            self.weight = nn.Parameter(torch.empty(inp, out))
            self.bias = nn.Parameter(torch.empty(out))

        def forward(self, x):
            shape = x.shape
            y = torch.addmm(self.bias, x.reshape(-1, shape[-1]), self.weight)
            return y.reshape(*shape[:-1], self.weight.shape[1])

    class LayerNorm(nn.Module):
        """Layer normalisation over the last dimension; parameters `gain` and `bias`."""

        def __init__(self, d):
            super().__init__()
            self.gain = nn.Parameter(torch.ones(d))
            self.bias = nn.Parameter(torch.zeros(d))

        def forward(self, x):
            return F.layer_norm(x, (x.shape[-1],), self.gain, self.bias, 1e-5)

    class Mlp(nn.Module):
        """Two linear maps (`0`, `1`) with a ReLU between them."""

        def __init__(self, inp, hidden, out):
            super().__init__()
            self.add_module("0", Linear(inp, hidden))
            self.add_module("1", Linear(hidden, out))

        def l0(self):
            return getattr(self, "0")

        def l1(self):
            return getattr(self, "1")

        def hidden(self, x):
            return torch.relu(self.l0()(x))

        def forward(self, x):
            return self.l1()(self.hidden(x))

    def split_heads(x, heads):
        n, l, d = x.shape
        return x.reshape(n, l, heads, d // heads).transpose(1, 2)

    class Attention(nn.Module):
        """Multi-head attention with an additive bias [N, 1 or Lq, Lk]."""

        def __init__(self, d, heads):
            super().__init__()
            self.q, self.k, self.v, self.o = (Linear(d, d) for _ in range(4))
            self.heads = heads

        def forward(self, xq, xkv, bias):
            n, lq, d = xq.shape
            dh = d // self.heads
            q = split_heads(self.q(xq), self.heads)
            k = split_heads(self.k(xkv), self.heads)
            v = split_heads(self.v(xkv), self.heads)
            scores = q @ k.transpose(2, 3) / math.sqrt(dh)
            att = torch.softmax(scores + bias.unsqueeze(1), dim=-1)
            out = (att @ v).transpose(1, 2).reshape(n, lq, d)
            return self.o(out)

        def pair_forward(self, h, z, wk, wv, bv, bias):
            """nn.rs PairAttention::forward: the pair terms kept factored."""
            b, a, d = h.shape
            hh = self.heads
            dh = d // hh
            dz = z.shape[3]
            q, k, v = self.q(h), self.k(h), self.v(h)
            content = split_heads(q, hh) @ split_heads(k, hh).transpose(2, 3)  # [B,H,A,A]
            wk_h = wk.reshape(dz, hh, dh).transpose(0, 1)  # [H, dz, dh]
            wv_h = wv.reshape(dz, hh, dh).transpose(0, 1)
            q_heads = q.reshape(b * a, hh, dh).transpose(0, 1)  # [H, B*A, dh]
            u = (q_heads @ wk_h.transpose(1, 2)).permute(1, 2, 0)  # [B*A, dz, H]
            zz = z.reshape(b * a, a, dz)
            pair_scores = (zz @ u).reshape(b, a, a, hh).permute(0, 3, 1, 2)  # [B,H,Ai,Aj]
            scores = (content + pair_scores) / math.sqrt(dh)
            att = torch.softmax(scores + bias.reshape(b, 1, a, a), dim=-1)
            out_content = (att @ split_heads(v, hh)).transpose(1, 2)  # [B, A, H, dh]
            att_rows = att.permute(0, 2, 1, 3).reshape(b * a, hh, a)
            s = att_rows @ zz  # [B*A, H, dz]
            out_pair = (s.transpose(0, 1) @ wv_h).transpose(0, 1) + bv.reshape(hh, dh)
            out = (out_content + out_pair.reshape(b, a, hh, dh)).reshape(b, a, d)
            return self.o(out)

    class Block(nn.Module):
        """Pre-norm residual block; `ln_kv` for cross-attention only."""

        def __init__(self, d, heads, cross):
            super().__init__()
            self.ln1 = LayerNorm(d)
            if cross:
                self.ln_kv = LayerNorm(d)
            self.att = Attention(d, heads)
            self.ln2 = LayerNorm(d)
            self.ffn = Mlp(d, 2 * d, d)

        def feed_forward(self, x):
            return x + self.ffn(self.ln2(x))

    def bernstein_basis(n, f):
        """[n, F] Bernstein polynomials of degree n at s = k/F, k = 1..F, without the first."""

        def choose(n, j):
            acc = 1.0
            for i in range(j):
                acc = acc * (n - i) / (i + 1)
            return acc

        rows = []
        for j in range(1, n + 1):
            rows.append(
                [choose(n, j) * (k / f) ** j * (1.0 - k / f) ** (n - j) for k in range(1, f + 1)]
            )
        return torch.tensor(rows, dtype=torch.float32)

    class ForecastModel(nn.Module):
        """model.rs ForecastModel."""

        def __init__(self, cfg, num_classes, step_input, pair_features, pos_scale):
            super().__init__()
            d, heads, k = cfg["d_model"], cfg["heads"], cfg["modes"]
            p, f = max(cfg["past_steps"], 1), cfg["future_steps"]
            self.d, self.k, self.f, self.p, self.heads = d, k, f, p, heads
            self.num_classes, self.pos_scale = num_classes, pos_scale
            self.input = Mlp(step_input, d, d)
            self.time_embedding = nn.Parameter(torch.empty(p, d))
            self.class_embedding = Linear(num_classes, d)
            self.temporal = []
            for i in range(cfg["temporal_layers"]):
                setattr(self, f"temporal{i}", Block(d, heads, False))
                self.temporal.append(getattr(self, f"temporal{i}"))
            self.pair = Mlp(pair_features, d, 2 * d * max(cfg["social_layers"], 1))
            self.social = []
            for i in range(cfg["social_layers"]):
                setattr(self, f"social{i}", Block(d, heads, False))
                self.social.append(getattr(self, f"social{i}"))
            self.mode_queries = nn.Parameter(torch.empty(k, d))
            self.register_buffer("anchors", torch.zeros(num_classes, k * f * 2))
            self.register_buffer("class_input", torch.eye(num_classes))
            self.anchor_embedding = Linear(f * 2, d)
            self.decoder = Block(d, heads, True)
            degree = max(min(5, f), 1)
            self.traj_head = Mlp(d, 2 * d, degree * 2)
            self.register_buffer("basis", bernstein_basis(degree, f), persistent=False)
            self.logit_head = Linear(d, 1)

        def forward(self, bt):
            b, a, p = bt["past"].shape[:3]
            d, k, f = self.d, self.k, self.f
            c = self.num_classes
            given = (bt["class"].reshape(b * a, c) @ self.class_input).reshape(b, a, c)
            x = self.input(bt["past"]) + self.time_embedding
            cls = self.class_embedding(given).unsqueeze(2)
            x = (x + cls).reshape(b * a, p, d)
            for blk in self.temporal:
                n = blk.ln1(x)
                x = x + blk.att(n, n, bt["past_bias"])
                x = blk.feed_forward(x)
            h = x[:, p - 1 : p].reshape(b, a, d)
            z = self.pair.hidden(bt["pairs"])
            w1, b1 = self.pair.l1().weight, self.pair.l1().bias
            for i, blk in enumerate(self.social):
                wk = w1[:, 2 * d * i : 2 * d * i + d]
                wv = w1[:, 2 * d * i + d : 2 * d * (i + 1)]
                bv = b1[2 * d * i + d : 2 * d * (i + 1)]
                n = blk.ln1(h)
                h = h + blk.att.pair_forward(n, z, wk, wv, bv, bt["pair_bias"])
                h = blk.feed_forward(h)
            h_flat = h.reshape(b * a, 1, d)
            ctx = torch.cat([x, h_flat], 1)
            ctx_bias = torch.cat([bt["past_bias"], torch.zeros(b * a, 1, 1)], 2)
            anchor = (given.reshape(b * a, c) @ self.anchors).reshape(
                b * a, k, f * 2
            )
            anchor_emb = self.anchor_embedding(anchor / self.pos_scale)
            q = self.mode_queries.unsqueeze(0) + h_flat + anchor_emb
            dec = self.decoder
            n = dec.ln1(q)
            q = q + dec.att(n, dec.ln_kv(ctx), ctx_bias)
            q = dec.feed_forward(q)
            nb = self.basis.shape[0]
            control = (self.traj_head(q) * self.pos_scale).reshape(b * a * k, nb, 2)
            control = control.transpose(1, 2).reshape(b * a * k * 2, nb)
            residual = (control @ self.basis).reshape(b * a * k, 2, f).transpose(1, 2)
            traj = residual.reshape(b, a, k, f, 2) + anchor.reshape(b, a, k, f, 2)
            traj = traj + bt["cv"].unsqueeze(2)
            logits = self.logit_head(q).reshape(b, a, k)
            return traj, logits

    return ForecastModel


def loss_fn(traj, logits, bt, plausibility_weight):
    """model.rs ForecastModel::loss: returns (loss, number of targets)."""
    k = traj.shape[2]
    f = traj.shape[3]
    fut = bt["future"].unsqueeze(2)
    mask = bt["target_mask"]
    targets = int(bt["target_host_count"])
    with torch.no_grad():
        dist = (traj - fut).square().sum(-1).sqrt().sum(-1)  # [B, A, K]
        w = F.one_hot(dist.argmin(-1), k).to(traj.dtype) * mask.unsqueeze(-1)
    smooth = F.smooth_l1_loss(traj, fut.expand_as(traj), reduction="none", beta=1.0)
    reg = (smooth.sum(4).mean(3) * w).sum()
    ce = -(torch.log_softmax(logits, -1) * w).sum()
    dt = max(bt["dt"], 1e-6)
    start = torch.zeros(traj.shape[0], traj.shape[1], k, 1, 2)
    prev = torch.cat([start, traj[:, :, :, : f - 1]], 3)
    vel = (traj - prev) / dt

    def norm(v):
        return (v.square().sum(4) + 1e-6).sqrt()

    def excess(x, inv):
        return torch.relu(x * inv[:, :, None, None] - 1.0).square().mean(3).sum()

    implausible = excess(norm(vel), bt["inv_speed"])
    if f >= 2:
        acc = (vel[:, :, :, 1:] - vel[:, :, :, :-1]) / dt
        implausible = implausible + excess(norm(acc), bt["inv_acc"])
    loss = (reg + ce + implausible * plausibility_weight) / targets
    return loss, targets


def load_inputs(folder):
    with open(os.path.join(folder, "meta.json")) as fh:
        meta = json.load(fh)
    batches = []
    for i in range(meta["batches"]):
        t = read_safetensors(os.path.join(folder, f"batch{i:03}.safetensors"))
        t["dt"] = float(t["dt"][0])
        t["target_host_count"] = int((t["target_mask"] > 0.5).sum())
        batches.append(t)
    weights = read_safetensors(os.path.join(folder, "weights.safetensors"))
    cls = build_modules()
    b0 = batches[0]
    model = cls(
        meta["model"],
        num_classes=b0["class"].shape[-1],
        step_input=b0["past"].shape[-1],
        pair_features=b0["pairs"].shape[-1],
        pos_scale=meta["pos_scale"],
    )
    model.load_state_dict(weights, strict=True)
    return meta, model, batches


def optimiser(model, meta):
    params = [p for p in model.parameters()]
    opt = torch.optim.AdamW(
        params, lr=meta["lr"], betas=(0.9, 0.999), eps=1e-8, weight_decay=meta["weight_decay"]
    )
    return params, opt


def step(model, opt, params, bt, meta, times=None):
    """One training step as train.rs takes it; adds phase times to `times` when given."""
    t0 = time.perf_counter()
    traj, logits = model(bt)
    t1 = time.perf_counter()
    loss, n = loss_fn(traj, logits, bt, meta["plausibility_weight"])
    t2 = time.perf_counter()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    t3 = time.perf_counter()
    norm = torch.nn.utils.clip_grad_norm_(params, meta["clip_norm"])
    t4 = time.perf_counter()
    opt.step()
    t5 = time.perf_counter()
    value = loss.item()
    t6 = time.perf_counter()
    if times is not None:
        times["forward"] += t1 - t0
        times["loss"] += (t2 - t1) + (t6 - t5)
        times["backward"] += t3 - t2
        times["clip"] += t4 - t3
        times["optimizer"] += t5 - t4
    return value, n, float(norm)


def rel(a, b):
    """Largest |a - b| / max(|b|, 1) over the elements."""
    a, b = a.detach().double().flatten(), b.detach().double().flatten()
    if a.shape != b.shape:
        return float("inf")
    if a.numel() == 0:
        return 0.0
    return float(((a - b).abs() / b.abs().clamp(min=1.0)).max())


def scaled(a, b, floor):
    """Largest |a - b| over the largest |b|, that at least `floor` (for gradients: their scale
    varies per tensor, and some are zero up to rounding, such as the attention key biases, whose
    effect the softmax cancels)."""
    a, b = a.detach().double().flatten(), b.detach().double().flatten()
    if a.shape != b.shape:
        return float("inf")
    return float((a - b).abs().max() / max(float(b.abs().max()), floor, 1e-30))


def check(args):
    meta, model, batches = load_inputs(args.dir)
    ref = read_safetensors(os.path.join(args.dir, "reference.safetensors"))
    bt = batches[0]
    traj, logits = model(bt)
    loss, _ = loss_fn(traj, logits, bt, meta["plausibility_weight"])
    loss.backward()
    names = dict(model.named_parameters())
    grad_worst, grad_name, missing = 0.0, None, []
    ref_grads = {k[5:]: g for k, g in ref.items() if k.startswith("grad.")}
    # Gradients below a thousandth of the largest one are compared on that scale.
    floor = 1e-3 * max(float(g.abs().max()) for g in ref_grads.values())
    for name, g in ref_grads.items():
        p = names.get(name)
        if p is None or p.grad is None:
            missing.append(name)
            continue
        e = scaled(p.grad, g, floor)
        if e > grad_worst:
            grad_worst, grad_name = e, name
    params, opt = optimiser(model, meta)
    norm = torch.nn.utils.clip_grad_norm_(params, meta["clip_norm"])
    opt.step()
    with torch.no_grad():
        traj2, logits2 = model(bt)
        loss2, _ = loss_fn(traj2, logits2, bt, meta["plausibility_weight"])
    errors = {
        "traj": rel(traj, ref["traj"]),
        "logits": rel(logits, ref["logits"]),
        "loss": rel(loss, ref["loss"][0]),
        "grad_norm": rel(norm, ref["grad_norm"][0]),
        "grads": grad_worst,
        "loss_after_step": rel(loss2, ref["loss_after_step"][0]),
    }
    tol = args.tolerance
    ok = (
        not missing
        and all(errors[k] <= tol for k in ("traj", "logits", "loss", "grad_norm"))
        and errors["grads"] <= 10 * tol
        and errors["loss_after_step"] <= 10 * tol
    )
    print(
        json.dumps(
            {
                "ok": ok,
                "tolerance": tol,
                "errors": errors,
                "worst_grad": grad_name,
                "missing_grads": missing,
                "loss": loss.item(),
                "candle_loss": float(ref["loss"][0]),
            }
        )
    )


def bench(args):
    torch.set_num_threads(args.threads)
    meta, model, batches = load_inputs(args.dir)
    params, opt = optimiser(model, meta)
    times = dict.fromkeys(["forward", "loss", "backward", "clip", "optimizer"], 0.0)
    targets, last = 0, float("nan")
    for i in range(args.warmup + args.steps):
        bt = batches[i % len(batches)]
        timed = i >= args.warmup
        last, n, _ = step(model, opt, params, bt, meta, times if timed else None)
        if timed:
            targets += n
    seconds = sum(times.values())
    print(
        json.dumps(
            {
                "torch": torch.__version__,
                "threads": torch.get_num_threads(),
                "steps": args.steps,
                "targets": targets,
                "seconds": seconds,
                "samples_per_s": targets / max(seconds, 1e-9),
                "phases": times,
                "last_loss": last,
            }
        )
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="mode", required=True)
    sub.add_parser("probe")
    c = sub.add_parser("check")
    c.add_argument("dir")
    c.add_argument("--tolerance", type=float, default=1e-4)
    c.add_argument("--threads", type=int, default=1)
    b = sub.add_parser("bench")
    b.add_argument("dir")
    b.add_argument("--steps", type=int, default=20)
    b.add_argument("--warmup", type=int, default=3)
    b.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    import_torch()
    if args.mode == "probe":
        print(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads()}))
    elif args.mode == "check":
        torch.set_num_threads(args.threads)
        check(args)
    else:
        bench(args)


if __name__ == "__main__":
    main()
