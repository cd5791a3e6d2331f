#!/usr/bin/env python3
"""The paper's estimator in the paper's toolkit, on exactly our windows: sbi's NPE with a
MAF density estimator and the paper's CNN as embedding net (issue #23, item 4).

Input: a `cardiotwin peer windows --run RUN --combo C --out DIR` directory (the trained
model's own standardised windows and context scalars for its run's train, validation
and test records; biomarkers in physical units). Output, in the same directory:
`samples.npy` [test cases, draws, 13] in physical units, `log_prob.npy` [test cases,
draws] (log density in physical units, for the mode), and `sbi_run.json` (settings,
epochs, seconds per epoch, validation log-probability). Score them with

    cardiotwin peer evaluate --windows DIR --ours EVAL_DIR

Architecture (the paper's, as in docs/design.md and examples/pytorch): per signal
conv1d(1→40, k3, s2) → (40→40, k3, s2) → (40→40, k3, s2) → maxpool(3) → (40→20, k3) →
(20→10, k3), ReLU, no padding, flattened and concatenated with the context scalars;
sbi's MAF with 5 transforms of hidden width 200 (sbi's MADE: two hidden layers), the
biomarkers z-scored on the training rows. Optimisation is sbi's: Adam, batch 200 by
default (`--batch`), lr 5e-4, gradient norm clipped at 5, early stopping after 20
epochs without improvement on sbi's own 10 % validation fraction of the training rows
(our validation split is kept for choosing settings, as ours is).

    python3 examples/sbi/npe_sbi.py --windows DIR --epochs 50 --threads 2 --draws 1000

Requires `pip install sbi==0.27.0` (CPU torch is enough).
"""
import argparse
import json
import os
import time

import sys

import numpy as np
import torch
import torch.nn as nn

# The paper's per-signal CNN, as the PyTorch epoch benchmark defines it.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "pytorch"))
from npe_epoch_bench import Cnn as PaperCnn  # noqa: E402


class Embedding(nn.Module):
    """Splits the flat observation into its signals and scalars; one CNN per signal."""

    def __init__(self, n_signals, window, n_scalars):
        super().__init__()
        self.n_signals, self.window, self.n_scalars = n_signals, window, n_scalars
        self.cnns = nn.ModuleList([PaperCnn() for _ in range(n_signals)])

    def forward(self, x):
        w = self.n_signals * self.window
        sig = x[:, :w].reshape(-1, self.n_signals, self.window)
        feats = [cnn(sig[:, i:i + 1, :]) for i, cnn in enumerate(self.cnns)]
        if self.n_scalars:
            feats.append(x[:, w:w + self.n_scalars])
        return torch.cat(feats, dim=1)


def load(d, split, n_scalars):
    x = np.load(os.path.join(d, f"{split}_x.npy"))
    theta = np.load(os.path.join(d, f"{split}_theta.npy"))
    flat = x.reshape(x.shape[0], -1)
    if n_scalars:
        flat = np.concatenate([flat, np.load(os.path.join(d, f"{split}_s.npy"))], axis=1)
    return torch.from_numpy(flat.astype(np.float32)), theta


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--windows", required=True, help="a `cardiotwin peer windows` directory")
    ap.add_argument("--epochs", type=int, default=50, help="most training epochs")
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--draws", type=int, default=1000, help="posterior draws per test case")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-test", type=int, default=None, help="only the first N test cases")
    a = ap.parse_args()

    from sbi.inference import NPE
    from sbi.neural_nets import posterior_nn

    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    meta = json.load(open(os.path.join(a.windows, "meta.json")))
    n_sig, n_sc = len(meta["signals"]), meta["n_scalars"]
    x_train, th_train = load(a.windows, "train", n_sc)
    x_test, th_test = load(a.windows, "test", n_sc)
    if a.max_test:
        x_test, th_test = x_test[: a.max_test], th_test[: a.max_test]
    # z-score the biomarkers on the training rows (the flow's coordinates).
    mu, sd = th_train.mean(axis=0), th_train.std(axis=0)
    sd[sd == 0] = 1.0
    z_train = torch.from_numpy(((th_train - mu) / sd).astype(np.float32))

    emb = Embedding(n_sig, (x_train.shape[1] - n_sc) // n_sig, n_sc)
    build = posterior_nn(model="maf", hidden_features=200, num_transforms=5,
                         embedding_net=emb, z_score_x="none", z_score_theta="none")
    inference = NPE(density_estimator=build, show_progress_bars=False)
    inference.append_simulations(z_train, x_train)
    t0 = time.time()
    estimator = inference.train(training_batch_size=a.batch, learning_rate=a.lr,
                                max_num_epochs=a.epochs)
    train_s = time.time() - t0
    summary = inference.summary
    posterior = inference.build_posterior(estimator)

    t0 = time.time()
    n, d = x_test.shape[0], th_test.shape[1]
    samples = np.zeros((n, a.draws, d))
    log_prob = np.zeros((n, a.draws))
    log_jac = float(np.log(sd).sum())
    with torch.no_grad():
        for i in range(n):
            xi = x_test[i:i + 1]
            z = posterior.sample((a.draws,), x=xi, show_progress_bars=False)
            # Unnormalised: the leakage correction would sample 10,000 draws per case;
            # the mode needs only the ordering of the draws' densities.
            lp = posterior.log_prob(z, x=xi, norm_posterior=False)
            samples[i] = z.numpy() * sd + mu
            log_prob[i] = lp.numpy() - log_jac
    sample_s = time.time() - t0
    np.save(os.path.join(a.windows, "samples.npy"), samples)
    np.save(os.path.join(a.windows, "log_prob.npy"), log_prob)
    durations = summary.get("epoch_durations_sec", [])
    report = {
        "sbi": __import__("sbi").__version__,
        "torch": torch.__version__,
        "threads": a.threads,
        "seed": a.seed,
        "combo": meta["combo"],
        "train_rows": int(x_train.shape[0]),
        "test_cases": n,
        "draws": a.draws,
        "batch": a.batch,
        "lr": a.lr,
        "max_epochs": a.epochs,
        "epochs": len(durations),
        "seconds_per_epoch": float(np.mean(durations)) if durations else None,
        "train_seconds": train_s,
        "sample_seconds": sample_s,
        "best_validation_log_prob": summary.get("best_validation_loss", [None])[-1],
    }
    json.dump(report, open(os.path.join(a.windows, "sbi_run.json"), "w"), indent=2)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
