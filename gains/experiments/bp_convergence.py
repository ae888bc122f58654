"""How the BP batch size changes the epochs (thesis 5.3: α = 0.001, batch not given), beside LM.

    python -m gains.experiments.bp_convergence [--data gains/data/digital.npz] [--n 700000]
                                               [--batches 32,256,1024] [--epochs 30]
                                               [--gd-epochs 1000] [--out docs/figures]

All six channels of the data set at once (the batched trainers), on the first ``n`` training
samples (and the first n·15/70 validation ones): the 2-16-16-1 network by mini-batch gradient
descent (Eq. 5.6 with α = 0.001 on Eq. 5.3's sum over each mini-batch — the shipped trainer) for
each batch size, ``--epochs`` epochs; by full-batch gradient descent on the mean squared error,
α = 0.001 (MATLAB ``traingd``), ``--gd-epochs``; and LM (``gains.lm``, ``--epochs``) for reference.
Validation early stopping is off so the whole curves show.  Writes ``bp_convergence.png``
(validation NMSE against epoch, one panel per channel) and ``bp_convergence.json``; prints, per
run, the final validation NMSE of each channel, the CPU seconds per epoch and whether it diverged.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from gains import dataset
from gains.bp import BPConfig, train_bp_batched
from gains.fit import fit_normalisation, normalised
from gains.lm import LMConfig, train_lm_batched
from gains.train import data_path
from quadlink.control.networks import CHANNELS


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=data_path("digital"))
    ap.add_argument("--n", type=int, default=700_000)
    ap.add_argument("--batches", default="32,256,1024")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--gd-epochs", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if not args.data.is_file():
        print(f"error: {args.data} not found (run `quadlink train` first or pass --data)", file=sys.stderr)
        return 2
    try:
        batches = [int(b) for b in args.batches.split(",")]
    except ValueError:
        print(f"error: --batches must be comma-separated integers, got {args.batches!r}", file=sys.stderr)
        return 2
    ds = dataset.load(args.data)
    n_val = max(1, round(args.n * 15 / 70))  # the 70/15 ratio of the split
    X, y, Xv, yv, var = [], [], [], [], []
    for ch in CHANNELS:
        cd = ds.channels[ch]
        norm = fit_normalisation(cd)
        a, b = normalised(cd, norm, "train")
        c, d = normalised(cd, norm, "val")
        X.append(a[: args.n])
        y.append(b[: args.n])
        Xv.append(c[:n_val])
        yv.append(d[:n_val])
        var.append(float(np.var(d[:n_val])))
    data = (X, y, Xv, yv)
    seeds = [10 * c for c in range(len(CHANNELS))]
    off = {"max_fail": 10**9, "plateau_window": 0}
    runs: dict[str, tuple] = {
        f"mini-batch GD α=0.001, batch {b}": (
            train_bp_batched,
            BPConfig(max_epochs=args.epochs, batch_size=b, **off),
        )
        for b in batches
    }
    runs["full-batch GD α=0.001 (traingd)"] = (
        train_bp_batched,
        BPConfig(max_epochs=args.gd_epochs, optimizer="gd", **off),
    )
    runs["LM 2-16-1"] = (train_lm_batched, LMConfig(max_epochs=args.epochs, **off))
    res: dict[str, dict[str, object]] = {}
    for label, (fn, cfg) in runs.items():
        c0 = time.process_time()
        out = fn(*data, cfg, seeds)
        cpu = time.process_time() - c0
        epochs = max(lg.epochs for _, lg in out)
        nmse = {
            ch: (np.asarray(lg.history_val) / v).tolist()
            for ch, (_, lg), v in zip(CHANNELS, out, var, strict=True)
        }
        res[label] = {
            "val_nmse": nmse,
            "final_val_nmse": {ch: h[-1] for ch, h in nmse.items()},
            "stop": {ch: lg.stop_reason for ch, (_, lg) in zip(CHANNELS, out, strict=True)},
            "epochs": epochs,
            "cpu_s_per_epoch": cpu / max(epochs, 1),
            "batch_size": getattr(cfg, "batch_size", None),
        }
        finals = " ".join(f"{ch} {v:.4f}" for ch, v in res[label]["final_val_nmse"].items())  # type: ignore[union-attr]
        print(
            f"{label:40s} {epochs:5d} epochs  {cpu / max(epochs, 1):7.2f} CPU s/epoch  val NMSE {finals}",
            flush=True,
        )
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 8))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    for ax, ch in zip(axes.ravel(), CHANNELS, strict=True):
        for label, r in res.items():
            h = r["val_nmse"][ch]  # type: ignore[index]
            ax.semilogy(np.arange(1, len(h) + 1), h, label=label)
        ax.set_xscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation NMSE (MSE / var k)")
        ax.set_title(f"channel {ch}, n = {len(y[0])}")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "bp_convergence.png", dpi=80)
    summary = {k: {kk: vv for kk, vv in v.items() if kk != "val_nmse"} for k, v in res.items()}
    summary["_config"] = {
        "data": str(args.data),
        "n": len(y[0]),
        "epochs": args.epochs,
        "gd_epochs": args.gd_epochs,
    }
    (args.out / "bp_convergence.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"wrote {args.out / 'bp_convergence.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
