"""Tables 4.2 and 4.3 verbatim in the thesis's own conditions: which halves of finding 1 hold.

``python -m gains.experiments.thesis_verbatim [--duration S] [--rows NAMES]``

Flies, in-process, the thesis trajectory in the thesis-suite conditions
(``gains.scenarios.THESIS_SUITE_SCENARIO``: ideal actuators, lumped disturbance × 0.15, seed 0,
physics RK4 at 1e-4 s) with the thesis preset (Tables 4.2/4.3, no input clamp), and prints per row
the largest |error| of x, y, z [m] and yaw [rad] after 3 s ("max e_x" ...), the fraction of control
steps at which s_4 or s_5 (roll, pitch) changes sign, the fraction outside the boundary layer
|s| > ε0, and the largest |U2| [N·m] (the rotors can give 1.98 N·m):

=========== =====================================================================================
smc-1e-4    Table 4.2 at the thesis's step 1e-4 s, command filter ω_n = 300 rad/s
asmc-1e-4   Table 4.3 (Eq. 4.71/4.79) at 1e-4 s, ω_n = 300 rad/s
smc-250     Table 4.2 at 250 Hz, ω_n = 30 rad/s
asmc-250    Table 4.3 at 250 Hz, ω_n = 30 rad/s
asmc-250-wn300  Table 4.3 at 250 Hz, ω_n = 300 rad/s
smc-1e-4-rotors Table 4.2 at 1e-4 s, ω_n = 300, with the input clamp and a vehicle with rotor limits
=========== =====================================================================================

docs/thesis.md (finding 1 and "SMC against ASMC") quotes this table; the tests in
``tests/test_inprocess_closed_loop.py`` assert its halves on shorter flights.  Rows at 1e-4 s are
400 000 control steps per 40 s of flight (minutes each).
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

import numpy as np

from gains.inprocess import simulate
from gains.scenarios import THESIS_SUITE_SCENARIO
from quadlink.control.params import get_preset
from quadlink.metrics import tracking_errors
from quadlink.record import FlightRecord


@dataclass(frozen=True)
class Row:
    name: str
    controller: str
    period: float  # control period [s]
    cmd_filter_wn: float  # [rad/s]
    ideal: bool = True  # thesis conditions: ideal actuators, no input clamp


ROWS: tuple[Row, ...] = (
    Row("smc-1e-4", "smc", 1e-4, 300.0),
    Row("asmc-1e-4", "asmc", 1e-4, 300.0),
    Row("smc-250", "smc", 0.004, 30.0),
    Row("asmc-250", "asmc", 0.004, 30.0),
    Row("asmc-250-wn300", "asmc", 0.004, 300.0),
    Row("smc-1e-4-rotors", "smc", 1e-4, 300.0, ideal=False),
)


@dataclass(frozen=True)
class Result:
    max_err: tuple[float, float, float, float]  # x, y, z [m], yaw [rad]
    flips: float  # fraction of steps where s_4 or s_5 changes sign
    outside: float  # fraction of (step, channel) with |s_4|, |s_5| > ε
    max_u2: float  # [N·m]
    held: int


def fly(row: Row, duration: float, traj: str = "thesis", seed: int = 0) -> FlightRecord:
    """One row's in-process flight (thesis preset, thesis-suite conditions)."""
    sc = THESIS_SUITE_SCENARIO
    vehicle = sc.vehicle_params()
    if not row.ideal:
        vehicle = dataclasses.replace(vehicle, ideal_actuators=False)
    params = get_preset("thesis").with_values(
        {"cmd_filter_wn": row.cmd_filter_wn, "input_clamp": not row.ideal}
    )
    return simulate(
        row.controller,
        traj,
        vehicle_params=vehicle,
        sim_config=sc.sim_config(seed),
        control_period=row.period,
        duration=duration,
        preset=params,  # type: ignore[arg-type]  # make_controller takes ControllerParams too
        log_disturbance=False,
    )


def summarise(rec: FlightRecord, eps: float = 0.003, t_from: float = 3.0) -> Result:
    sel = rec.t >= t_from
    e = np.abs(tracking_errors(rec)[sel]).max(axis=0)
    s = rec.diag("s")[sel][:, 3:5]
    flips = float(np.mean(np.any(np.sign(s[1:]) != np.sign(s[:-1]), axis=1)))
    return Result(
        (float(e[0]), float(e[1]), float(e[2]), float(e[3])),
        flips,
        float(np.mean(np.abs(s) > eps)),
        float(np.abs(rec.u[sel, 1]).max()),
        int(rec.held.sum()),
    )


def table(results: dict[str, Result]) -> str:
    head = (
        "| row | max e_x [m] | max e_y [m] | max e_z [m] | max e_ψ [rad] | s_4,5 sign flips "
        "| s_4,5 outside ε0 | max U2 [N·m] |"
    )
    lines = [head, "|" + "---|" * 8]
    for name, r in results.items():
        ex, ey, ez, eyaw = r.max_err
        lines.append(
            f"| {name} | {ex:.3g} | {ey:.3g} | {ez:.3g} | {eyaw:.3g} | {100 * r.flips:.0f} % | "
            f"{100 * r.outside:.0f} % | {r.max_u2:.3g} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m gains.experiments.thesis_verbatim", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--duration", type=float, default=40.0, help="flight time [s] (default 40)")
    ap.add_argument(
        "--rows", default=",".join(r.name for r in ROWS), help="comma-separated rows (default: all)"
    )
    args = ap.parse_args(argv)
    by_name = {r.name: r for r in ROWS}
    names = [n for n in args.rows.split(",") if n]
    bad = [n for n in names if n not in by_name]
    if bad or not (args.duration > 3.0):
        ap.error(f"unknown rows {bad}; valid: {', '.join(by_name)}" if bad else "--duration must be > 3 s")
    results = {}
    for n in names:
        results[n] = summarise(fly(by_name[n], args.duration))
        print(f"{n}: {results[n]}", flush=True)
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
