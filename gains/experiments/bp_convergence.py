"""Which form of gradient descent with α = 0.001 (thesis 5.3) fits the gain: full batch or mini-batch?

    python -m gains.experiments.bp_convergence [--data gains/data/dataset.npz] [--n 70000]
                                               [--channels x] [--epochs 1000] [--sgd-epochs 300]
                                               [--out docs/figures]

For each channel, on the same first ``n`` training samples (and the first n·15/70 validation ones), the
2-16-16-1 network trained by (a) full-batch gradient descent, α = 0.001, ``--epochs`` epochs
(one step per epoch, MATLAB ``traingd``), (b) plain mini-batch SGD, α = 0.001, batches of 32,
no momentum, ``--sgd-epochs`` epochs (the shipped ABPSMC trainer), (c) Adam, α = 0.001, batches
of 4096, 100 epochs (a variant), and (d) LM (``gains.lm``, 100 epochs) for reference.  Validation
early stopping is off so the whole curves show.  Writes ``bp_convergence.png`` (validation NMSE
against epoch) and ``bp_convergence.json``; prints the final validation NMSE, epochs, optimizer
steps and time of each.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from gains import dataset
from gains.bp import BPConfig, train_bp
from gains.fit import fit_normalisation, normalised
from gains.lm import LMConfig, train_lm
from gains.train import DEFAULT_DATA


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--n", type=int, default=70_000)
    ap.add_argument("--channels", default="x")
    ap.add_argument("--epochs", type=int, default=1000, help="full-batch GD epochs")
    ap.add_argument("--sgd-epochs", type=int, default=300, help="mini-batch SGD epochs")
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if not args.data.is_file():
        print(f"error: {args.data} not found (run `quadlink train` first or pass --data)", file=sys.stderr)
        return 2
    ds = dataset.load(args.data)
    chans = args.channels.split(",")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(chans), figsize=(5 * len(chans), 4), squeeze=False)
    res: dict[str, dict[str, object]] = {}
    for ax, ch in zip(axes[0], chans, strict=True):
        cd = ds.channels[ch]
        norm = fit_normalisation(cd)
        Xtr, ytr = normalised(cd, norm, "train")
        Xva, yva = normalised(cd, norm, "val")
        Xtr, ytr = Xtr[: args.n], ytr[: args.n]
        n_val = max(1, round(args.n * 15 / 70))  # the 70/15 ratio of the split
        Xva, yva = Xva[:n_val], yva[:n_val]
        var = float(np.var(yva))
        data = (Xtr, ytr, Xva, yva)
        runs = {
            "full-batch GD α=0.001": (
                train_bp,
                BPConfig(max_epochs=args.epochs, optimizer="gd", max_fail=10**9),
            ),
            "mini-batch SGD α=0.001, batch 32 (shipped)": (
                train_bp,
                BPConfig(max_epochs=args.sgd_epochs, optimizer="sgd", batch_size=32, max_fail=10**9),
            ),
            "Adam α=0.001, batch 4096 (variant)": (
                train_bp,
                BPConfig(max_epochs=100, optimizer="adam", batch_size=4096, max_fail=10**9),
            ),
            "LM 2-16-1": (train_lm, LMConfig(max_epochs=100, max_fail=10**9)),
        }
        res[ch] = {}
        for label, (fn, cfg) in runs.items():
            _, log = fn(*data, cfg, seed=0)
            nmse = np.asarray(log.history_val) / var
            ax.semilogy(np.arange(1, len(nmse) + 1), nmse, label=label)
            steps = int(log.extra.get("steps", log.epochs))
            res[ch][label] = {
                "final_val_nmse": float(nmse[-1]),
                "epochs": log.epochs,
                "steps": steps,
                "seconds": log.seconds,
            }
            print(
                f"{ch:6s} {label:44s} epochs {log.epochs:5d}  steps {steps:8d}  "
                f"final val NMSE {nmse[-1]:.4f}  {log.seconds:.1f} s",
                flush=True,
            )
        ax.set_xscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation NMSE (MSE / var k)")
        ax.set_title(f"channel {ch}, n = {len(ytr)}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "bp_convergence.png", dpi=80)
    plt.close(fig)
    (args.out / "bp_convergence.json").write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {args.out / 'bp_convergence.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
