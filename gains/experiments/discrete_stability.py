"""Finding 1: the thesis's gains as a sampled controller.  ``python -m gains.experiments.discrete_stability``

Flies a trajectory (default ``circle``, 20 s, no disturbance; ``--traj``, ``--duration``,
``--disturbed`` for the lumped disturbance; ``--thesis-conditions`` for the thesis suite's ideal
actuators and no input clamp; physics RK4 at 1e-4 s) in-process with SMC (Table 4.2) and ASMC
(Table 4.3, Eq. 4.71/4.79 as printed) for the ``thesis`` preset at the thesis's step T = 1e-4 s with
its 300 rad/s command filter, at T = 4 ms (250 Hz) with that filter and with the 30 rad/s one, and
the ``digital`` preset at T = 4 ms.  Prints per run the max |error| per axis after 3 s, the
fraction of steps where the attitude sliding variables s_4, s_5 change sign (a discrete pole below
−1 makes s alternate), the fraction of steps with a saturated input, U2's total variation, and
the discrete-time product T·(μ_4 + k_4/ε_4) with the largest k_4 the run used — so each outcome
stands next to the bound it is (or is not) explained by: a product far below 2 cannot explain a
failure, which then comes from somewhere else (for Table 4.3's ASMC at 250 Hz: the 300 rad/s
command filter; with 30 rad/s it flies).

``--delay-periods N [N ...]`` instead flies the digital preset at T = 4 ms with each command applied
N control periods late (a loop transport delay D = N·T, i.e. a one-way latency N·T/2 each way), and
prints the delay condition (``python -m quadlink.control.stability 0.004 --delay D``) next to the
max |roll|, max |s_4|, U2's total variation and the max position error.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import deque

import numpy as np

from gains.compare_variants import Variant
from gains.inprocess import InProcessPort
from gains.scenarios import Scenario
from gains.sweep import RunSpec, fly_inprocess
from quadlink.control import get_preset, make_controller
from quadlink.control.api import ControlOutput
from quadlink.control.stability import channel_rates, max_loop_delay, stability_table
from quadlink.loop import Observation, PlantPort, run
from quadlink.metrics import compute_metrics, tracking_errors
from quadlink.reference import make_reference
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.params import SimConfig, VehicleParams

#: (preset, control period [s], command-filter ω_n [rad/s] or None for the preset's)
RUNS: tuple[tuple[str, float, float | None], ...] = (
    ("thesis", 1e-4, None),
    ("thesis", 0.004, None),
    ("thesis", 0.004, 30.0),
    ("digital", 0.004, None),
)


class DelayedPort:
    """A plant port whose commands reach the plant ``n`` control periods late (loop transport delay
    D = n·T); until the first command has come through, the first one is applied."""

    def __init__(self, inner: PlantPort, n: int) -> None:
        if n < 0:
            raise ValueError(f"delay must be >= 0 control periods, got {n}")
        self.inner = inner
        self.n = n
        self.queue: deque[ControlOutput] = deque()

    def observe(self) -> Observation:
        return self.inner.observe()

    def actuate(self, out: ControlOutput) -> None:
        if not self.queue:
            self.queue.extend([out] * self.n)
        self.queue.append(out)
        self.inner.actuate(self.queue.popleft())


def delay_runs(traj: str, duration: float, cfg: SimConfig, periods: list[int], T: float = 0.004) -> None:
    """Print the delay experiment (module doc) for each number of periods of delay."""
    p = get_preset("digital")
    print(f"digital preset, T = {T:g} s, {traj}, command delayed by N periods (D = N·T)")
    print(
        f"{'run':16s} {'D [ms]':>7s} {'max k_phi':>10s} {'a_phi·tau':>10s} {'D_max':>7s} "
        f"{'max|roll|':>10s} {'max|s4|':>9s} {'TV U2':>10s} {'max|e| xy':>10s}"
    )
    for n in periods:
        for ctrl in ("smc", "asmc"):
            port = DelayedPort(InProcessPort(Vehicle(VehicleParams(), cfg), T), n)
            rec = run(make_controller(ctrl), make_reference(traj), port, duration)
            k_phi = float(rec.gains[:, 3].max())
            ch = (p.smc if ctrl == "smc" else p.asmc)[3]
            a_phi = channel_rates((ch,), (k_phi,))[0]
            d_max = max_loop_delay(a_phi, T)
            sel = rec.t >= 3.0
            err = np.abs(tracking_errors(rec)[sel]).max(axis=0)
            tv = compute_metrics(rec, t_from=3.0).inputs["U2"].chattering
            print(
                f"{ctrl + f' N={n}':16s} {1e3 * n * T:7.3g} {k_phi:10.3g} {a_phi * (n * T + T / 2):10.3g} "
                f"{1e3 * d_max if d_max is not None else float('nan'):7.3g} "
                f"{np.abs(rec.state[sel, 6]).max():10.3g} {np.abs(rec.s[sel, 3]).max():9.3g} "
                f"{tv:10.3g} {err[:2].max():10.3g}"
            )
    print("a_phi = mu + k/eps with the largest k_phi of the run, tau = D + T/2; stable if a_phi·tau < pi/2")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--traj", default="circle", help="trajectory name (default circle)")
    ap.add_argument("--disturbed", action="store_true", help="add the thesis's lumped disturbance")
    ap.add_argument(
        "--thesis-conditions",
        action="store_true",
        help="ideal actuators on the vehicle and no input clamp in the controller (the thesis suite's)",
    )
    ap.add_argument(
        "--thesis-wn", type=float, default=None, help="command-filter ω_n of the thesis runs [rad/s]"
    )
    ap.add_argument(
        "--delay-periods",
        type=int,
        nargs="+",
        default=None,
        metavar="N",
        help="instead: digital preset with the command delayed N control periods (4 ms each)",
    )
    args = ap.parse_args(argv)
    if args.delay_periods is not None and min(args.delay_periods) < 0:
        print("error: --delay-periods must be >= 0", file=sys.stderr)
        return 2
    try:
        make_reference(args.traj)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cfg = SimConfig(dt=1e-4, disturbance="thesis" if args.disturbed else "none")
    if args.delay_periods is not None:
        delay_runs(args.traj, args.duration, cfg, args.delay_periods)
        return 0
    print(stability_table(0.004))
    print()
    cond = "ideal actuators, no input clamp" if args.thesis_conditions else "rotor limits, input clamp"
    dist = "lumped disturbance" if args.disturbed else "no disturbance"
    print(f"{args.traj}, {args.duration:g} s, {dist}, {cond}")
    print(
        f"{'run':34s} {'max|e| x':>9s} {'y':>9s} {'z':>9s} {'yaw':>9s} "
        f"{'s4,s5 flips':>12s} {'saturated':>10s} {'TV U2':>10s} {'T(mu+k/eps)':>12s}"
    )
    scenario = Scenario(
        "experiment",
        "discrete-stability experiment",
        vehicle={"ideal_actuators": True} if args.thesis_conditions else {},
        sim={"disturbance": cfg.disturbance},
    )
    for preset, period, wn in RUNS:
        wn = args.thesis_wn if preset == "thesis" and args.thesis_wn and wn is None else wn
        for ctrl in ("smc", "asmc"):
            v = Variant(
                ctrl,
                ctrl,
                preset=preset,
                law="thesis" if preset == "thesis" and ctrl == "asmc" else None,
                cmd_filter_wn=wn,
                input_clamp=not args.thesis_conditions,
                k_max="preset",
            )
            t0 = time.perf_counter()
            rec, outcome, _ = fly_inprocess(
                RunSpec("experiment", v, 0, args.duration, 1.0 / period), scenario, reference=args.traj
            )
            sel = rec.t >= 3.0
            err = np.abs(tracking_errors(rec)[sel]).max(axis=0)
            s = rec.s[sel][:, 3:5]
            flips = float(np.mean(np.sign(s[1:]) != np.sign(s[:-1])))
            tv = compute_metrics(rec).inputs["U2"].chattering
            p = get_preset(preset)
            ch = (p.smc if ctrl == "smc" else p.asmc)[3]
            prod = period * (ch.mu + float(np.nanmax(rec.gains[:, 3])) / ch.eps)
            wn_used = wn if wn is not None else p.cmd_filter_wn
            label = f"{ctrl}/{preset} T={period:g}s wn={wn_used:g}"
            end = "" if outcome.get("status") == "complete" else f"  [{outcome.get('status')}]"
            print(
                f"{label:34s} {err[0]:9.3g} {err[1]:9.3g} {err[2]:9.3g} {err[3]:9.3g} {flips:12.3f} "
                f"{rec.saturated[sel].mean():10.3f} {tv:10.3g} {prod:12.3g}"
                f"   ({time.perf_counter() - t0:.0f} s wall){end}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
