"""Finding 2: does the modulation gain follow the disturbance?  Plots k against the disturbance.

    python -m gains.experiments.adaptive_gain [--duration 40] [--out docs/figures]

Flies the ``thesis`` trajectory in-process (digital cascade, 250 Hz control, physics RK4 at
1e-4 s, lumped disturbance, seed 0) with ASMC three times:

* ``thesis``: Eq. 4.71/4.79 with Table 4.3's ζ1, ζ2, η, ε0, at a disturbance scale of 0.2 (at full
  scale this law cannot hold the vehicle: |Δ_φ| reaches 4.5 rad/s² > η = 0.9 and k does not rise);
* ``tracking``: the adapting preset at the same scale 0.2;
* ``tracking-full``: the adapting preset at the full scale 1.0.

Writes docs/figures/adaptive_gain_<run>.png (k_i(t) with |Δ_i(t)| per channel, and k_i against
|Δ_i|) and prints per channel: k range, (k_max − k_min)/k_min and the correlation of k with |Δ|.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gains.inprocess import simulate
from quadlink.control.params import CHANNELS
from quadlink.reference import make_reference
from sim_vehicle.params import SimConfig

RUNS = {
    "thesis": {"law": "thesis", "scale": 0.2},
    "tracking": {"law": "tracking", "scale": 0.2},
    "tracking-full": {"law": "tracking", "scale": 1.0},
}
UNITS = ("m/s²", "m/s²", "m/s²", "rad/s²", "rad/s²", "rad/s²")


def gain_stats(k: np.ndarray, dist: np.ndarray) -> list[dict[str, float]]:
    """Per channel: k min/max/mean, relative range (max − min)/min, corr(k, |Δ|)."""
    out = []
    for i in range(k.shape[1]):
        ki, di = k[:, i], np.abs(dist[:, i])
        corr = float(np.corrcoef(ki, di)[0, 1]) if ki.std() > 0 and di.std() > 0 else float("nan")
        out.append(
            {"min": float(ki.min()), "max": float(ki.max()), "mean": float(ki.mean()),
             "rel_range": float((ki.max() - ki.min()) / ki.min()), "corr": corr}
        )  # fmt: skip
    return out


def plot(label: str, t: np.ndarray, k: np.ndarray, dist: np.ndarray, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 14))
    FigureCanvasAgg(fig)
    axes = fig.subplots(6, 2, gridspec_kw={"width_ratios": [3, 1]})
    for i, ch in enumerate(CHANNELS):
        a, b = axes[i]
        a.plot(t, k[:, i], "b-", lw=1.0, label=f"k_{i + 1} ({ch})")
        a.set_ylabel(f"k_{i + 1} [{UNITS[i]}]", color="b")
        a.set_ylim(0.0, 1.15 * float(k[:, i].max()))  # from zero, so a flat gain looks flat
        a.ticklabel_format(axis="y", useOffset=False)
        a2 = a.twinx()
        a2.plot(t, np.abs(dist[:, i]), "r-", lw=0.6, alpha=0.7)
        a2.set_ylabel(f"|Δ_{ch}| [{UNITS[i]}]", color="r")
        b.plot(np.abs(dist[:, i]), k[:, i], ",", alpha=0.3)
        b.set_ylim(0.0, 1.15 * float(k[:, i].max()))
        b.set_xlabel(f"|Δ_{ch}|")
        b.set_ylabel("k")
    axes[-1][0].set_xlabel("t [s]")
    run = RUNS[label]
    fig.suptitle(
        f"ASMC modulation gain vs lumped disturbance — law '{run['law']}', disturbance scale {run['scale']}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=40.0, help="flight time [s] (default 40)")
    ap.add_argument("--out", default="docs/figures", help="directory for the PNGs")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not args.duration > 0:
        print("error: --duration must be > 0", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ref = make_reference("thesis")
    for label, run in RUNS.items():
        cfg = SimConfig(dt=1e-4, disturbance="thesis", disturbance_scale=run["scale"], seed=args.seed)
        rec = simulate("asmc", ref, sim_config=cfg, control_period=0.004, duration=args.duration,
                       controller_kw={"law": run["law"]})  # fmt: skip
        t, k, dist = rec.t, rec.gains, rec.extra["disturbance"]
        path = out / f"adaptive_gain_{label}.png"
        plot(label, t, k, dist, path)
        pos_err = np.abs(rec.state[:, [0, 2, 4]] - rec.ref[:, 0:3]).max(axis=0)
        print(f"run '{label}' (law {run['law']}, disturbance scale {run['scale']}): wrote {path}")
        print(f"  max |position error| x, y, z = {np.array2string(pos_err, precision=3)} m")
        print(
            f"  {'channel':8s} {'k min':>10s} {'k max':>10s} {'k mean':>10s} "
            f"{'(max-min)/min':>14s} {'corr(k,|Δ|)':>12s}"
        )
        for ch, s in zip(CHANNELS, gain_stats(k, dist), strict=True):
            print(
                f"  {ch:8s} {s['min']:10.5g} {s['max']:10.5g} {s['mean']:10.5g} "
                f"{s['rel_range']:14.3e} {s['corr']:12.3f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
