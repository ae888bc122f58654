"""Each network's k(e, ė) surface next to the adaptive law it learned (docs/gains.md).

    python -m gains.experiments.gain_surfaces [--set digital|thesis] [--data FILE] [--out docs/figures]

The adaptive law's k is not a function of (e, ė) alone (it low-pass filters |s| over time), so
its "surface" is the mean target k in each cell of a 48×48 grid over the training range of the
data set (cells with fewer than 5 samples blank).  Next to it: the set's shipped BP, LM and RBF
networks (``quadlink/control/weights/<set>``) evaluated by the flight-side numpy code on the same
grid.  Writes ``gain_surfaces.png`` (digital) or ``gain_surfaces_thesis.png``; prints per channel
and method the RMS difference between network and binned law over the populated cells.  The data
default to the set's ``gains/data/<set>.npz``; if that is missing a 200 000-sample data set of
the set is regenerated with seed 0.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gains import dataset
from gains.train import DEFAULT_OUT, data_path
from quadlink.control.networks import CHANNELS, METHODS, load_gains

UNITS = ("m", "m", "m", "rad", "rad", "rad")
BINS = 48


def binned_law(X: np.ndarray, y: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean k per cell (BINS×BINS over [lo, hi]) and the sample count; NaN where count < 5."""
    ij = np.clip(((np.clip(X, lo, hi) - lo) / (hi - lo) * BINS).astype(int), 0, BINS - 1)
    cell = ij[:, 0] * BINS + ij[:, 1]
    s = np.bincount(cell, weights=y, minlength=BINS * BINS)
    n = np.bincount(cell, minlength=BINS * BINS)
    mean = np.where(n >= 5, s / np.maximum(n, 1), np.nan)
    return mean.reshape(BINS, BINS), n.reshape(BINS, BINS)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=tuple(dataset.SETS), default="digital")
    ap.add_argument("--data", type=Path, default=None, help="data set (default gains/data/<set>.npz)")
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = ap.parse_args(argv)
    data = args.data or data_path(args.set)
    if data.is_file():
        ds = dataset.load(data)
    else:
        print(f"{data} not found: regenerating 200000 samples/channel (seed 0)", file=sys.stderr)
        ds = dataset.generate(dataset.set_config(args.set, samples=200_000, seed=0))
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    gains = {m: load_gains(m, DEFAULT_OUT / args.set / f"{m}.npz") for m in METHODS}
    fig = Figure(figsize=(14, 19), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(6, 4)
    print(f"{'channel':8s} " + " ".join(f"{'RMS ' + m + '-law':>12s}" for m in METHODS))
    for i, ch in enumerate(CHANNELS):
        cd = ds.channels[ch]
        norm = gains["lm"][i].norm
        lo, hi = norm.in_lo, norm.in_hi
        law, _ = binned_law(cd.X_train, cd.y_train, lo, hi)
        centres = [lo[j] + (np.arange(BINS) + 0.5) / BINS * (hi[j] - lo[j]) for j in range(2)]
        E, ED = np.meshgrid(centres[0], centres[1], indexing="ij")
        surfaces = {"adaptive law (binned data)": law}
        for m in METHODS:
            surfaces[f"{m.upper()} network"] = gains[m][i].evaluate(E, ED)
        vmin = np.nanmin([np.nanmin(v) for v in surfaces.values()])
        vmax = np.nanmax([np.nanmax(v) for v in surfaces.values()])
        rms = []
        for m in METHODS:
            d = surfaces[f"{m.upper()} network"] - law
            rms.append(float(np.sqrt(np.nanmean(d * d))))
        print(f"{ch:8s} " + " ".join(f"{r:12.4g}" for r in rms))
        for j, (title, z) in enumerate(surfaces.items()):
            ax = axes[i, j]
            im = ax.pcolormesh(E, ED, z, vmin=vmin, vmax=vmax, shading="auto", cmap="viridis")
            ax.set_title(f"{ch}: {title}", fontsize=9)
            ax.set_xlabel(f"e [{UNITS[i]}]", fontsize=8)
            ax.set_ylabel(f"ė [{UNITS[i]}/s]", fontsize=8)
            ax.tick_params(labelsize=7)
        fig.colorbar(im, ax=axes[i, :].tolist(), shrink=0.9, label="k")
    fig.suptitle(
        f"Modulation gain k(e, ė), set {args.set}: adaptive law (mean target per cell) vs the networks"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / ("gain_surfaces.png" if args.set == "digital" else f"gain_surfaces_{args.set}.png")
    fig.savefig(path, dpi=70)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
