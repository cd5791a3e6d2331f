#!/usr/bin/env python3
"""Seconds per training epoch of the paper's NPE in PyTorch on the CPU, for comparison
with `cardiotwin bench train` (same architecture, batch size, optimiser and data sizes).

Architecture (docs/design.md, host/src/npe): per signal conv1d(1→40,k3,s2) → (40→40,k3,s2) →
(40→40,k3,s2) → maxpool(3) → (40→20,k3) → (20→10,k3), ReLU, no padding, features
flattened and concatenated; MAF with 5 affine MADE transforms (hidden 200,200,200, ReLU,
context into the first hidden layer unmasked, log-scale α = 3·tanh(a/3)), reverse
permutations, standard-normal base; Adam lr 1e-3 eps 1e-8, global-norm clipping 5.0.

The windows are random 1024-sample slices (a fresh offset per epoch, as the Rust
trainer does) of the dataset's signals decimated 250 → 125 Hz; the filter chain is not
reproduced because only the cost of an epoch is measured, not the loss.

    python3 npe_epoch_bench.py --dataset DIR --combo ppg+apw+bcg --epochs 3 --threads 2
"""
import argparse
import glob
import json
import os
import time

import numpy as np
import torch
import torch.nn as nn

CHANNELS = {"apw": [0], "ppg": [1], "bcg": [2]}  # bcg: head-foot component


class Cnn(nn.Module):
    def __init__(self):
        super().__init__()
        self.c = nn.ModuleList([
            nn.Conv1d(1, 40, 3, 2), nn.Conv1d(40, 40, 3, 2), nn.Conv1d(40, 40, 3, 2),
            nn.Conv1d(40, 20, 3, 1), nn.Conv1d(20, 10, 3, 1)])
        self.pool = nn.MaxPool1d(3)

    def forward(self, x):
        for i, conv in enumerate(self.c):
            if i == 3:
                x = self.pool(x)
            x = torch.relu(conv(x))
        return x.flatten(1)


class MaskedLinear(nn.Linear):
    def __init__(self, d_in, d_out, mask):
        super().__init__(d_in, d_out)
        self.register_buffer("mask", mask)

    def forward(self, x):
        return nn.functional.linear(x, self.weight * self.mask, self.bias)


def degrees_hidden(width, d):
    m = max(d, 2) - 1
    base = min(d, 2) - 1
    return torch.tensor([k % m + base for k in range(width)])


class Made(nn.Module):
    def __init__(self, d, ctx, hidden):
        super().__init__()
        din = torch.arange(1, d + 1)
        prev = degrees_hidden(hidden[0], d)
        self.inp = MaskedLinear(d, hidden[0], (prev[:, None] >= din[None, :]).float())
        self.ctx = nn.Linear(ctx, hidden[0])
        self.hid = nn.ModuleList()
        for w in hidden[1:]:
            nxt = degrees_hidden(w, d)
            self.hid.append(MaskedLinear(prev.numel(), w, (nxt[:, None] >= prev[None, :]).float()))
            prev = nxt
        dout = torch.cat([din, din])
        self.out = MaskedLinear(prev.numel(), 2 * d, (dout[:, None] > prev[None, :]).float())
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        self.d = d

    def forward(self, x, c):
        h = torch.relu(self.inp(x) + self.ctx(c))
        for layer in self.hid:
            h = torch.relu(layer(h))
        o = self.out(h)
        return o[:, : self.d], o[:, self.d:]


class Maf(nn.Module):
    def __init__(self, d, ctx, transforms=5, hidden=(200, 200, 200), bound=3.0):
        super().__init__()
        self.mades = nn.ModuleList([Made(d, ctx, list(hidden)) for _ in range(transforms)])
        self.bound = bound

    def log_prob(self, x, c):
        logdet = torch.zeros(x.shape[0])
        for t, made in enumerate(self.mades):
            if t > 0:
                x = x.flip(1)
            mu, a = made(x, c)
            alpha = self.bound * torch.tanh(a / self.bound)
            x = (x - mu) * torch.exp(-alpha)
            logdet = logdet - alpha.sum(1)
        base = -0.5 * (x ** 2).sum(1) - 0.5 * x.shape[1] * np.log(2 * np.pi)
        return base + logdet


def load(dataset, kinds):
    shards = sorted(glob.glob(os.path.join(dataset, "shard-*-signals.npy")))
    sig, theta = [], []
    for s in shards:
        st = np.load(s.replace("signals", "status"))
        ok = st == 0
        sig.append(np.load(s)[ok])
        theta.append(np.load(s.replace("signals", "biomarkers"))[ok])
    sig = np.concatenate(sig)[:, :, ::2]  # 250 → 125 Hz (timing only)
    theta = np.concatenate(theta).astype(np.float32)
    theta = (theta - theta.mean(0)) / (theta.std(0) + 1e-6)
    chans = [CHANNELS[k][0] for k in kinds]
    x = sig[:, chans, :].astype(np.float32)
    x = (x - x.mean((0, 2), keepdims=True)) / (x.std((0, 2), keepdims=True) + 1e-6)
    return torch.from_numpy(x), torch.from_numpy(theta)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--combo", default="ppg+apw+bcg")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--train-fraction", type=float, default=0.8)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    kinds = args.combo.split("+")
    x, theta = load(args.dataset, kinds)
    n = int(len(x) * args.train_fraction)
    x, theta = x[:n], theta[:n]
    cnns = nn.ModuleList([Cnn() for _ in kinds])
    with torch.no_grad():
        feat = sum(c(x[:1, i: i + 1, :1024]).shape[1] for i, c in enumerate(cnns))
    flow = Maf(theta.shape[1], feat)
    params = list(cnns.parameters()) + list(flow.parameters())
    opt = torch.optim.Adam(params, lr=1e-3, eps=1e-8)
    max_off = x.shape[2] - 1024
    times = []
    for epoch in range(args.epochs):
        t0 = time.perf_counter()
        perm = torch.randperm(n)
        offs = torch.randint(0, max_off + 1, (n,))
        for b in range(0, n, 128):
            idx = perm[b: b + 128]
            win = torch.stack([x[i, :, o: o + 1024] for i, o in zip(idx.tolist(), offs[idx].tolist())])
            ctx = torch.cat([c(win[:, i: i + 1]) for i, c in enumerate(cnns)], 1)
            loss = -flow.log_prob(theta[idx], ctx).mean()
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 5.0)
            opt.step()
        times.append(time.perf_counter() - t0)
    out = {
        "framework": f"torch {torch.__version__}",
        "threads": args.threads,
        "combo": args.combo,
        "n_train": n,
        "batch": 128,
        "params": sum(p.numel() for p in params),
        "seconds_per_epoch": times,
        "median_s_per_epoch": float(np.median(times)),
    }
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
