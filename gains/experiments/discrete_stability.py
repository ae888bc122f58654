"""Finding 1: the thesis's gains as a sampled controller.  ``python -m gains.experiments.discrete_stability``

Flies a trajectory (default ``circle``, 20 s, no disturbance; ``--traj``, ``--duration``,
``--disturbed`` for the lumped disturbance; physics RK4 at 1e-4 s) in-process with SMC
and ASMC for: the ``thesis`` preset at the thesis's step T = 1e-4 s and at T = 4 ms (250 Hz), and
the ``digital`` preset at T = 4 ms.  Prints per run the max |error| per axis after 3 s, the fraction
of steps where the attitude sliding variables s_4, s_5 change sign (a discrete pole below −1 makes
s alternate), the fraction of steps with a saturated input and U2's total variation.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from gains.inprocess import simulate
from quadlink.control.stability import stability_table
from quadlink.metrics import compute_metrics, tracking_errors
from quadlink.reference import make_reference
from sim_vehicle.params import SimConfig

RUNS = (("thesis", 1e-4), ("thesis", 0.004), ("digital", 0.004))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--traj", default="circle", help="trajectory name (default circle)")
    ap.add_argument("--disturbed", action="store_true", help="add the thesis's lumped disturbance")
    ap.add_argument(
        "--thesis-wn", type=float, default=None, help="command-filter ω_n of the thesis runs [rad/s]"
    )
    args = ap.parse_args(argv)
    try:
        make_reference(args.traj)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cfg = SimConfig(dt=1e-4, disturbance="thesis" if args.disturbed else "none")
    print(stability_table(0.004))
    print()
    print(
        f"{'run':28s} {'max|e| x':>9s} {'y':>9s} {'z':>9s} {'yaw':>9s} "
        f"{'s4,s5 flips':>12s} {'saturated':>10s} {'TV U2':>10s}"
    )
    for preset, period in RUNS:
        kw = {"cmd_filter_wn": args.thesis_wn} if preset == "thesis" and args.thesis_wn else {}
        for ctrl in ("smc", "asmc"):
            t0 = time.perf_counter()
            rec = simulate(ctrl, args.traj, sim_config=cfg, control_period=period,
                           duration=args.duration, preset=preset, controller_kw=kw)  # fmt: skip
            sel = rec.t >= 3.0
            err = np.abs(tracking_errors(rec)[sel]).max(axis=0)
            s = rec.s[sel][:, 3:5]
            flips = float(np.mean(np.sign(s[1:]) != np.sign(s[:-1])))
            tv = compute_metrics(rec).inputs["U2"].chattering
            label = f"{ctrl}/{preset} T={period:g}s"
            print(
                f"{label:28s} {err[0]:9.3g} {err[1]:9.3g} {err[2]:9.3g} {err[3]:9.3g} {flips:12.3f} "
                f"{rec.saturated[sel].mean():10.3f} {tv:10.3g}   ({time.perf_counter() - t0:.0f} s wall)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
