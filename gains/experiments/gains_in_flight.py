"""Time history of the six modulation gains in flight (as thesis Fig. 5.29), and tracking errors.

    python -m gains.experiments.gains_in_flight [--duration 100] [--dist-scale 1.0] [--out docs/figures]

Flies the ``thesis`` trajectory in-process (digital preset, 250 Hz, physics 1e-4 s, the thesis's
lumped disturbance, seed 0) with ASMC (adaptive law "tracking") and the four network controllers
(abpsmc, almsmc, arbfsmc, arbfsmc-online, shipped weights).
Writes ``gains_in_flight.png`` (k_1..k_6 against time, one panel per channel, all controllers)
and ``gains_in_flight.json`` (per controller: RMS and max position error per axis [m], RMS
channel error e of all six channels, mean k per channel), and prints the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from gains.inprocess import simulate
from quadlink.control.params import CHANNELS
from quadlink.reference import make_reference
from sim_vehicle.params import SimConfig

CONTROLLERS = ("asmc", "abpsmc", "almsmc", "arbfsmc", "arbfsmc-online")
UNITS = ("m/s²", "m/s²", "m/s²", "rad/s²", "rad/s²", "rad/s²")


def fly_all(duration: float, dist_scale: float, seed: int) -> dict[str, object]:
    ref = make_reference("thesis")
    recs = {}
    runs = [(c, c, {"law": "tracking"} if c == "asmc" else None) for c in CONTROLLERS]
    for label, c, kw in runs:
        dist = "thesis" if dist_scale > 0 else "none"
        cfg = SimConfig(disturbance=dist, disturbance_scale=max(dist_scale, 1e-9), seed=seed)
        recs[label] = simulate(
            c, ref, sim_config=cfg, duration=duration, controller_kw=kw, log_disturbance=False
        )
    return recs


def summary(rec: object) -> dict[str, list[float]]:
    pos_err = rec.state[:, [0, 2, 4]] - rec.ref[:, 0:3]
    return {
        "rms_pos_err_xyz": np.sqrt(np.mean(pos_err**2, axis=0)).tolist(),
        "max_pos_err_xyz": np.max(np.abs(pos_err), axis=0).tolist(),
        "rms_e_channels": np.sqrt(np.mean(rec.e**2, axis=0)).tolist(),
        "mean_k": np.mean(rec.gains, axis=0).tolist(),
        "finite": bool(np.all(np.isfinite(rec.state))),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument(
        "--dist-scale", type=float, default=1.0, help="scale of the thesis disturbance (0 = none)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = ap.parse_args(argv)
    if not (args.duration > 0 and args.dist_scale >= 0):
        print("error: --duration must be > 0 and --dist-scale >= 0", file=sys.stderr)
        return 2
    recs = fly_all(args.duration, args.dist_scale, args.seed)
    failed = {c: r.meta["outcome"] for c, r in recs.items() if r.meta["outcome"].get("status") != "complete"}
    if failed:  # a flight that did not complete is not data: nothing is written
        for c, o in failed.items():
            print(
                f"error: {c} did not complete ({o.get('status')}: {o.get('cause')}); nothing written",
                file=sys.stderr,
            )
        return 1
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 10))
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2, sharex=True)
    for i, ch in enumerate(CHANNELS):
        ax = axes[i % 3, i // 3]
        for c, rec in recs.items():
            ax.plot(rec.t, rec.gains[:, i], lw=0.9 if c != "asmc" else 1.6, label=c, alpha=0.85)
        ax.set_ylabel(f"K_{i + 1} ({ch}) [{UNITS[i]}]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(
        f"Modulation gains in flight, thesis trajectory, disturbance scale {args.dist_scale} (cf. Fig. 5.29)"
    )
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    png = args.out / "gains_in_flight.png"
    fig.savefig(png, dpi=80)
    res = {c: summary(r) for c, r in recs.items()}
    res["_config"] = vars(args) | {"out": str(args.out)}
    (args.out / "gains_in_flight.json").write_text(json.dumps(res, indent=1) + "\n")
    print(
        f"{'controller':16s} "
        + " ".join(f"{h:>8s}" for h in ("RMS x", "RMS y", "RMS z", "max x", "max y", "max z"))
        + "  [m]"
    )
    for c in recs:
        s = res[c]
        print(f"{c:16s} " + " ".join(f"{v:8.4f}" for v in s["rms_pos_err_xyz"] + s["max_pos_err_xyz"]))
    print(f"wrote {png} and {args.out / 'gains_in_flight.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
