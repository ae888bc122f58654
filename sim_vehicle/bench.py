"""Physics speed benchmark: compiled RK4 kernel vs the same code in the Python interpreter, and
the per-call cost of ``Vehicle.step`` against the bare kernel.

``python -m sim_vehicle.bench [--seconds S] [--json FILE]`` flies the same hover hold (a small PD
loop, so the vehicle stays airborne — a crashed vehicle resting on the ground would be cheaper to
simulate) on :class:`~sim_vehicle.dynamics.Vehicle` (numba) and
:class:`~sim_vehicle.dynamics.PythonVehicle` (the kernel's source run by the interpreter) in one
run, with every disturbance on (lumped profile, mean wind, moderate Dryden turbulence, gusts) and
one ``step()`` call per 4 ms control period, timing only the ``step()`` calls, so the per-call
Python overhead (validation, mixer, noise draws, dispatch) is included and the PD loop is not.  It
prints physics steps per second of both (median of several repeats), their ratio, the real-time
factor at dt = 1e-4 s (median, judged against the target ≥ 50; best and worst repeat also
printed), and the fraction of the flight spent airborne.

Per-call cost (:func:`bench_step_call`): in-process runs call ``Vehicle.step(u, 0.004)`` 25,000
times per 100 s flight.  In the thesis suite's conditions (lumped Δ × 0.15, ideal actuators, no
wind; ``gains/scenarios.py``) the hover hold is flown with, at every control period, the bare
compiled kernel timed on a copy of the same state and the same mixer output (the floor: physics
alone) and then the real ``step()`` call; the medians per call, their difference (the per-call
overhead) and their ratio are printed, with the projected cost of a 100 s flight.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from sim_vehicle.disturbance import TURB_COEF_LEN
from sim_vehicle.dynamics import PythonVehicle, Vehicle, integrate
from sim_vehicle.mixer import allocate
from sim_vehicle.params import SimConfig, VehicleParams

#: Required real-time factor of the physics at dt = 1e-4 s (issue 2).
TARGET_REALTIME_FACTOR = 50.0
CONTROL_PERIOD = 0.004


def _bench_config() -> SimConfig:
    return SimConfig(
        dt=1e-4,
        seed=1,
        disturbance="thesis",
        wind_speed=4.0,
        wind_dir_deg=45.0,
        turbulence="moderate",
        gusts=True,
    )


def _hold(s: np.ndarray, p: VehicleParams) -> np.ndarray:
    """A PD position/attitude hold at 2 m (model frame), so the benchmark vehicle stays airborne.

    Bench-only scaffolding (the real controllers live in ``quadlink``): small-angle cascade,
    ẍ ≈ gθ, ÿ ≈ −gφ (Eq. 3.39 at ψ = 0), desired angles clipped to ±0.3 rad.
    """
    ix, iy, iz = p.true_inertia
    theta_d = min(max((-0.5 * s[0] - 1.0 * s[1]) / p.g, -0.3), 0.3)
    phi_d = min(max((0.5 * s[2] + 1.0 * s[3]) / p.g, -0.3), 0.3)
    tilt = max(math.cos(s[6]) * math.cos(s[8]), 0.5)
    return np.array(
        [
            p.true_mass * (p.g + 4.0 * (2.0 - s[4]) - 3.0 * s[5]) / tilt,
            ix * (150.0 * (phi_d - s[6]) - 25.0 * s[7]),
            iy * (150.0 * (theta_d - s[8]) - 25.0 * s[9]),
            iz * (-40.0 * s[10] - 12.0 * s[11]),
        ]
    )


def _fly(vehicle: Vehicle, sim_seconds: float) -> tuple[float, float]:
    """Fly the hold for ``sim_seconds``; return (wall time spent inside ``Vehicle.step`` [s],
    fraction of control periods the vehicle was airborne)."""
    calls = max(1, int(round(sim_seconds / CONTROL_PERIOD)))
    wall = 0.0
    airborne = 0
    for _ in range(calls):
        u = _hold(vehicle.state, vehicle.params)
        t0 = time.perf_counter()
        vehicle.step(u, CONTROL_PERIOD)
        wall += time.perf_counter() - t0
        airborne += not vehicle.landed
    return wall, airborne / calls


def _rates(vehicle: Vehicle, sim_seconds: float, repeats: int, dt: float) -> tuple[list[float], float]:
    """Physics steps/s of each of ``repeats`` consecutive flights of sim_seconds/repeats each, and
    the airborne fraction over all of them."""
    chunk = sim_seconds / repeats
    steps = max(1, int(round(chunk / CONTROL_PERIOD))) * int(round(CONTROL_PERIOD / dt))  # as _fly
    rates, airborne = [], []
    for _ in range(repeats):
        wall, up = _fly(vehicle, chunk)
        rates.append(steps / wall)
        airborne.append(up)
    return rates, float(np.mean(airborne))


def bench_physics(seconds: float = 20.0, python_seconds: float | None = None) -> dict:
    """Measure physics speed; ``seconds`` of simulated flight for the compiled path.

    The compiled vehicle flies ``seconds`` in 5 repeats, the interpreted baseline
    ``python_seconds`` (default seconds/40, at least 0.6 s) in 3 repeats of the same script.
    Each side's rate is its *median* repeat (the target is judged on the median, so neither one
    lucky repeat nor one repeat disturbed by the machine's other load decides it); best and worst
    repeats and all rates are in the result too.  Returns steps per second of both, their ratio,
    the real-time factor at the physics step (median, best, worst) and the JIT warm-up time.
    """
    py_seconds = max(0.6, seconds / 40.0) if python_seconds is None else python_seconds
    for name, value in (("seconds", seconds), ("python seconds", py_seconds)):
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be > 0, got {value!r}")
    params, config = VehicleParams(), _bench_config()
    t0 = time.perf_counter()
    fast = Vehicle(params, config)
    warmup = time.perf_counter() - t0
    slow = PythonVehicle(params, config)
    fast_all, fast_up = _rates(fast, seconds, 5, config.dt)
    slow_all, _ = _rates(slow, py_seconds, 3, config.dt)
    fast_rate, slow_rate = float(np.median(fast_all)), float(np.median(slow_all))
    rtf = fast_rate * config.dt
    return {
        "dt": config.dt,
        "control_period": CONTROL_PERIOD,
        "disturbances": "thesis lumped + 4 m/s mean wind + moderate Dryden + gusts",
        "compiled_sim_seconds": seconds,
        "python_sim_seconds": py_seconds,
        "statistic": "median of repeats",
        "compiled_steps_per_s": fast_rate,
        "python_steps_per_s": slow_rate,
        "compiled_repeats_steps_per_s": fast_all,
        "python_repeats_steps_per_s": slow_all,
        "speedup": fast_rate / slow_rate,
        "us_per_step": 1e6 / fast_rate,
        "realtime_factor": rtf,
        "realtime_factor_best_repeat": max(fast_all) * config.dt,
        "realtime_factor_worst_repeat": min(fast_all) * config.dt,
        "target_realtime_factor": TARGET_REALTIME_FACTOR,
        "meets_target": rtf >= TARGET_REALTIME_FACTOR,
        "jit_warmup_s": warmup,
        "airborne_fraction": fast_up,
    }


def bench_step_call(seconds: float = 4.0) -> dict:
    """Per-call cost of ``Vehicle.step(u, CONTROL_PERIOD)`` against the bare kernel (module doc).

    ``seconds`` of simulated hover; returns the median µs per call of ``step()`` and of the kernel
    alone on the same states, their difference (overhead) and ratio, and the projected wall time
    of the ``step()`` calls of a 100 s flight.
    """
    if not math.isfinite(seconds) or seconds <= 0:
        raise ValueError(f"seconds must be > 0, got {seconds!r}")
    params = VehicleParams(ideal_actuators=True)
    config = SimConfig(dt=1e-4, seed=1, disturbance="thesis", disturbance_scale=0.15)
    v = Vehicle(params, config)
    n = int(round(CONTROL_PERIOD / config.dt))
    y, gnd, out, xw = v._y.copy(), v._gnd.copy(), v._out.copy(), v.wind.kernel_state.copy()
    w_cmd, u_mix = np.zeros(4), np.zeros(4)
    no_turb, no_events = np.zeros(TURB_COEF_LEN), np.zeros((0, 5))
    mx = v.mixer
    full, floor = [], []
    for _ in range(max(1, int(round(seconds / CONTROL_PERIOD)))):
        u = _hold(v.state, params)
        y[:], gnd[:], xw[:] = v._y, v._gnd, v.wind.kernel_state
        allocate(u, mx.allocation, mx.allocation_inv, mx.w2_max, True, w_cmd, u_mix)
        k0 = v._step_count
        t0 = time.perf_counter()
        integrate(y, n, k0, v._prm, mx.allocation, u_mix, w_cmd, v._lump, v._trig, xw, no_turb, no_events,
                  no_events, gnd, out)  # fmt: skip
        t1 = time.perf_counter()
        v.step(u, CONTROL_PERIOD)
        t2 = time.perf_counter()
        floor.append(t1 - t0)
        full.append(t2 - t1)
    if not np.array_equal(y, v._y):  # the floor did the same work
        raise RuntimeError("bare kernel and Vehicle.step diverged")
    step_us, kernel_us = 1e6 * float(np.median(full)), 1e6 * float(np.median(floor))
    calls_100s = int(round(100.0 / CONTROL_PERIOD))
    return {
        "conditions": "thesis suite: lumped x 0.15, ideal actuators, no wind",
        "control_period": CONTROL_PERIOD,
        "physics_steps_per_call": n,
        "calls": len(full),
        "statistic": "median per call",
        "step_us_per_call": step_us,
        "kernel_us_per_call": kernel_us,
        "overhead_us_per_call": step_us - kernel_us,
        "step_over_kernel": step_us / kernel_us,
        "calls_per_100s_flight": calls_100s,
        "step_s_per_100s_flight": step_us * 1e-6 * calls_100s,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_vehicle.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds for the compiled path")
    ap.add_argument(
        "--python-seconds", type=float, default=None, help="simulated seconds for the interpreted path"
    )
    ap.add_argument("--json", metavar="FILE", help="also write the numbers to FILE as JSON")
    args = ap.parse_args(argv)
    try:
        r = bench_physics(args.seconds, args.python_seconds)
        r["step_call"] = bench_step_call(min(args.seconds, 4.0))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(
        f"physics dt = {r['dt']:g} s, {r['control_period'] * 1e3:g} ms per step() call; {r['disturbances']}"
    )
    n_fast, n_slow = len(r["compiled_repeats_steps_per_s"]), len(r["python_repeats_steps_per_s"])
    print(f"medians of {n_fast} compiled and {n_slow} interpreted repeats:")
    print(f"compiled (numba) : {r['compiled_steps_per_s']:12,.0f} steps/s  ({r['us_per_step']:.2f} us/step)")
    print(f"plain Python     : {r['python_steps_per_s']:12,.0f} steps/s")
    print(f"ratio            : {r['speedup']:12.1f} x")
    verdict = "meets" if r["meets_target"] else "MISSES"
    target = r["target_realtime_factor"]
    print(f"real-time factor : {r['realtime_factor']:12.1f} x  median ({verdict} the >= {target:g} x target)")
    print(
        f"  best repeat {r['realtime_factor_best_repeat']:.1f} x, worst repeat "
        f"{r['realtime_factor_worst_repeat']:.1f} x (the target is judged on the median)"
    )
    print(f"airborne         : {100 * r['airborne_fraction']:12.1f} % of the compiled flight")
    print(f"JIT warm-up (cached load or compile): {r['jit_warmup_s']:.2f} s")
    c = r["step_call"]
    print(
        f"step() per call, {c['control_period'] * 1e3:g} ms = {c['physics_steps_per_call']} physics steps, "
        f"{c['conditions']} ({c['statistic']} of {c['calls']} calls):"
    )
    print(f"Vehicle.step     : {c['step_us_per_call']:12.2f} us")
    print(f"kernel alone     : {c['kernel_us_per_call']:12.2f} us  (same states, the floor)")
    ratio = c["step_over_kernel"]
    print(f"overhead         : {c['overhead_us_per_call']:12.2f} us  (ratio step/kernel {ratio:.2f} x)")
    print(
        f"100 s flight     : {c['calls_per_100s_flight']:,} calls, "
        f"{c['step_s_per_100s_flight']:.3f} s in step()"
    )
    if args.json:
        try:
            with open(args.json, "w") as fh:
                json.dump(r, fh, indent=2)
        except OSError as exc:
            print(f"error: cannot write {args.json}: {exc.strerror}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
