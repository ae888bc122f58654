"""Golden-trajectory regression of the vehicle physics (sim_vehicle.dynamics).

``tests/data/vehicle_golden.npz`` was recorded from the kernel as it was before its parameters got
names (the fused ``integrate`` with ``prm[0..14]`` / ``turb_c[0..23]``), by

    python tests/test_vehicle_golden.py --record

Every later version of the kernel must reproduce those trajectories: a refactor of the physics may
not change a result.  On the CPU they were recorded on they agree to round-off.  numba compiles
for the host CPU, and on another one (an AMD EPYC host against the Intel Xeon one) a last-bit
difference in ``windy_lag`` (first seen 6.9 s into the flight) grows in the closed loop to
≈ 1e-5 (state, rotor speeds, Δ) and ≈ 1e-4 (wind) by the end of its 12 s, while the other
scenarios stay identical.  Its tolerances (``ATOL``) pass that and still fail on a 0.1 % change
of the mass, which moves every scenario's state by ≈ 1e-3 and its rotor speeds by ≈ 0.2 rad/s
(a test below); the other scenarios keep round-off tolerances.

The scenarios cover every part of the kernel — lumped Δ, mean wind, Dryden turbulence, gusts,
motor lag, rotor saturation, ideal actuators, lift-off and gentle landings (touchdown below
1 m/s, small tilt) — flown by a small PD hold in closed loop, so a difference anywhere shows up in
the state.  Hard impacts are not in it: their ground behaviour changed on purpose (a crash is no
longer levelled; see tests/test_vehicle_dynamics.py).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_vehicle.dynamics import Vehicle
from sim_vehicle.params import SimConfig, VehicleParams

GOLDEN = Path(__file__).parent / "data" / "vehicle_golden.npz"
PERIOD = 0.004  # one Vehicle.step call per control period [s]
EVERY = 10  # t, state, rotor speeds, Δ and wind are kept every EVERY calls (flags at every call)
#: Per recorded array, the absolute tolerance against the golden file of the scenarios whose
#: last-bit differences between CPUs grow in closed loop (see the module doc); the others: 1e-9.
ATOL = {"state": 1e-4, "rotor_speeds": 1e-4, "disturbance": 1e-4, "wind": 1e-3}
CPU_SENSITIVE = frozenset({"windy_lag"})


def _matches(name: str, now: dict[str, np.ndarray], golden: np.lib.npyio.NpzFile) -> list[str]:
    """The recorded arrays of ``now`` that differ from the golden file beyond their tolerance."""
    bad = [k for k in ("landed", "saturated") if not np.array_equal(now[k], golden[f"{name}/{k}"])]
    if not np.allclose(now["t"], golden[f"{name}/t"], rtol=0, atol=1e-12):
        bad.append("t")
    for key in ("state", "rotor_speeds", "disturbance", "wind"):
        atol = ATOL[key] if name in CPU_SENSITIVE else 1e-9
        if not np.allclose(now[key], golden[f"{name}/{key}"], rtol=1e-9, atol=atol):
            bad.append(key)
    return bad


WINDY = dict(disturbance="thesis", wind_speed=4.0, wind_dir_deg=30.0, turbulence="moderate", gusts=True)


def _hold(s: np.ndarray, p: VehicleParams, z_ref: float, climb: float) -> np.ndarray:
    """Small-angle PD hold at (0, 0, z_ref) (model frame), climb rate ≤ ``climb``, descent ≤ 0.6 m/s."""
    ix, iy, iz = p.true_inertia
    theta_d = min(max((-0.5 * s[0] - 1.0 * s[1]) / p.g, -0.3), 0.3)
    phi_d = min(max((0.5 * s[2] + 1.0 * s[3]) / p.g, -0.3), 0.3)
    tilt = max(math.cos(s[6]) * math.cos(s[8]), 0.5)
    vz_d = min(max(1.5 * (z_ref - s[4]), -0.6), climb)
    return np.array(
        [
            p.true_mass * (p.g + 3.0 * (vz_d - s[5])) / tilt,
            ix * (150.0 * (phi_d - s[6]) - 25.0 * s[7]),
            iy * (150.0 * (theta_d - s[8]) - 25.0 * s[9]),
            iz * (-40.0 * s[10] - 12.0 * s[11]),
        ]
    )


def _scenarios() -> dict[str, tuple[VehicleParams, SimConfig, list[tuple[float, float]]]]:
    """name -> (params, config, [(duration [s], altitude reference [m], climb limit [m/s]) ...])."""
    return {
        # every disturbance, motor lag: take off, hold, descend, land gently, sit, take off again
        "windy_lag": (
            VehicleParams(motor_tau=0.02),
            SimConfig(seed=3, **WINDY),
            [(4.0, 2.0, 1.5), (5.0, -0.5, 1.5), (1.0, -0.5, 1.5), (2.0, 1.0, 1.5)],
        ),
        # lumped Δ only, rotor limits: an aggressive climb saturates the mixer
        "lumped_saturating": (
            VehicleParams(),
            SimConfig(seed=7, disturbance="thesis", disturbance_scale=2.0),
            [(2.0, 8.0, 6.0), (2.0, 3.0, 6.0)],
        ),
        # ideal actuators (the thesis's assumption), mean wind and gusts, no turbulence, 1 ms step
        "ideal_gusts": (
            VehicleParams(ideal_actuators=True, mass_scale=1.1, inertia_scale=0.9),
            SimConfig(dt=1e-3, seed=5, wind_speed=3.0, wind_dir_deg=200.0, gusts=True, gust_amplitude=3.0),
            [(3.0, 1.5, 1.5), (4.0, -0.5, 1.5)],
        ),
    }


def fly(name: str, mass_scale: float = 1.0) -> dict[str, np.ndarray]:
    """Fly scenario ``name``: landed and saturated after every call; t, state, rotor speeds, Δ and
    wind after every EVERY-th call (a small file; a difference anywhere propagates to the samples).
    ``mass_scale`` perturbs the vehicle's mass (the test that the tolerances still see a change)."""
    params, config, legs = _scenarios()[name]
    params = dataclasses.replace(params, mass=params.mass * mass_scale)
    v = Vehicle(params, config)
    keys = ("t", "state", "rotor_speeds", "disturbance", "wind", "landed", "saturated")
    rows: dict[str, list] = {k: [] for k in keys}
    for duration, z_ref, climb in legs:
        for _ in range(int(round(duration / PERIOD))):
            v.step(_hold(v.state, params, z_ref, climb), PERIOD)
            rows["t"].append(v.t)
            rows["state"].append(v.state.copy())
            rows["rotor_speeds"].append(v.rotor_speeds.copy())
            rows["disturbance"].append(v.disturbance_now())
            rows["wind"].append(v.wind_now())
            rows["landed"].append(v.landed)
            rows["saturated"].append(v.saturated)
    out = {k: np.array(val) for k, val in rows.items()}
    for k in ("t", "state", "rotor_speeds", "disturbance", "wind"):
        out[k] = out[k][EVERY - 1 :: EVERY]
    return out


def record(path: Path = GOLDEN) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"{name}/{k}": a for name in _scenarios() for k, a in fly(name).items()}
    np.savez_compressed(path, **arrays)


@pytest.mark.parametrize("name", sorted(_scenarios()))
def test_kernel_reproduces_the_golden_trajectories(name):
    assert _matches(name, fly(name), np.load(GOLDEN)) == []


@pytest.mark.parametrize("name", sorted(_scenarios()))
def test_the_tolerances_still_see_a_small_change_of_the_physics(name):
    """A 0.1 % heavier vehicle fails the comparison in every scenario (the state and rotor speeds)."""
    bad = _matches(name, fly(name, mass_scale=1.001), np.load(GOLDEN))
    assert {"state", "rotor_speeds"} <= set(bad)


def test_golden_scenarios_exercise_ground_saturation_and_wind():
    """The golden file covers what it claims (else the regression above proves little)."""
    golden = np.load(GOLDEN)
    landed = golden["windy_lag/landed"]
    assert landed[0] and not landed.all()
    assert np.any(np.diff(landed.astype(int)) == 1)  # a touchdown after flight
    assert np.any(np.diff(landed.astype(int)) == -1)  # a lift-off
    assert np.ptp(golden["windy_lag/wind"][:, 2]) > 0.1  # turbulence (vertical component)
    assert golden["lumped_saturating/state"][:, 4].max() > 5.0 and golden["lumped_saturating/saturated"].any()
    wind = golden["ideal_gusts/wind"]
    assert np.abs(wind - wind[0]).max() > 0.5 and golden["ideal_gusts/landed"][-1]  # a gust; lands


if __name__ == "__main__":
    if sys.argv[1:] == ["--record"]:
        record()
        print(f"wrote {GOLDEN}")
    else:
        print("usage: python tests/test_vehicle_golden.py --record", file=sys.stderr)
        sys.exit(2)
