"""Scenarios of ``quadlink compare``: the vehicle and environment each controller is flown against.

Every scenario flies the thesis trajectory (``quadlink.reference`` "thesis": take-off to 2 m, yaw
pulse 5-15 s, climbing 2 m circle from 20 s; 100 s) with the nominal model of Table 4.1 in the
controller; only the *vehicle* (``sim_vehicle``: true parameters, disturbances, telemetry noise)
changes.  Names are stable (they are file names in ``--out`` and keys of the CSV).

A scenario is *stochastic* when a seed changes what the vehicle does (lumped-disturbance profile,
turbulence, gusts, telemetry noise); a deterministic one is flown once whatever ``--seeds`` is,
since every seed would give the identical run.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim_vehicle.params import SimConfig, VehicleParams

#: Lumped-disturbance scale of ``beyond-bound``: Δ_x, Δ_y reach about 3 m/s², above the fixed SMC
#: gain k_x = k_y = 2 m/s² of Table 4.2 and of the digital preset; compare measures and prints the
#: ratio max|Δ_i| / k_i of each run, so the claim is checked on the flown data.
BEYOND_BOUND_SCALE = 4.0
#: Direction the mean wind blows from in the wind scenarios [deg from north] (acts on x and y).
WIND_FROM_DEG = 45.0


@dataclass(frozen=True)
class Scenario:
    """One test condition.

    name: stable identifier; title: one-line description; vehicle: overrides of
    :class:`~sim_vehicle.params.VehicleParams` (true parameters); sim: overrides of
    :class:`~sim_vehicle.params.SimConfig` (disturbance, wind); sensor_noise: telemetry-noise
    scale (``sim_vehicle.sensors``, 0 = exact); stochastic: seeds change the run; main: figures
    are drawn for it.
    """

    name: str
    title: str
    vehicle: dict[str, Any] = field(default_factory=dict)
    sim: dict[str, Any] = field(default_factory=dict)
    sensor_noise: float = 0.0
    stochastic: bool = False
    main: bool = False

    def vehicle_params(self) -> VehicleParams:
        """True vehicle parameters (Table 4.1 with this scenario's overrides; Ω_max follows the mass)."""
        return VehicleParams(**self.vehicle)

    def sim_config(self, seed: int) -> SimConfig:
        """Simulation settings for ``seed`` (physics dt 1e-4 s, RK4)."""
        return SimConfig(seed=int(seed), **self.sim)

    def seeds(self, n: int) -> list[int]:
        """The seeds flown for ``--seeds n`` (just [0] when deterministic)."""
        return list(range(n)) if self.stochastic else [0]


def _wind(speed: float) -> Scenario:
    return Scenario(
        f"wind-{speed:g}",
        f"mean wind {speed:g} m/s from {WIND_FROM_DEG:g}°, moderate Dryden turbulence, 1-cosine gusts",
        sim={"wind_speed": speed, "wind_dir_deg": WIND_FROM_DEG, "turbulence": "moderate", "gusts": True},
        stochastic=True,
    )


_ALL: tuple[Scenario, ...] = (
    Scenario("nominal", "no disturbance, exact telemetry, true vehicle = nominal model", main=True),
    Scenario(
        "lumped",
        "thesis-style lumped matched disturbance on all six channels (scale 1)",
        sim={"disturbance": "thesis"},
        stochastic=True,
        main=True,
    ),
    _wind(2.0),
    _wind(5.0),
    _wind(8.0),
    Scenario(
        "mass+30", "true mass = 1.3 × nominal (controller keeps the nominal model)", {"mass_scale": 1.3}
    ),
    Scenario("inertia+20", "true inertia = 1.2 × nominal", {"inertia_scale": 1.2}),
    Scenario("inertia-20", "true inertia = 0.8 × nominal", {"inertia_scale": 0.8}),
    Scenario(
        "noise", "telemetry noise, scale 1 (sim_vehicle.sensors.NOISE_STD)", sensor_noise=1.0, stochastic=True
    ),
    Scenario(
        "beyond-bound",
        f"lumped disturbance × {BEYOND_BOUND_SCALE:g}: |Δ_x|, |Δ_y| exceed SMC's fixed k_x = k_y",
        sim={"disturbance": "thesis", "disturbance_scale": BEYOND_BOUND_SCALE},
        stochastic=True,
        main=True,
    ),
)

#: The thesis suite's conditions (``quadlink compare --suite thesis``; the thesis-set network weights are
#: trained on ASMC flights in them): ideal actuators (the thesis assumes them), the lumped disturbance
#: scaled so that its attitude peak stays below Table 4.3's η = 0.9 rad/s² (the thesis's assumption
#: η > Δ): |Δ_φ,θ,ψ| ≤ 1.5 · scale · 3 rad/s² = 0.675 rad/s² (docs/vehicle.md, "Disturbances").
THESIS_SUITE_DISTURBANCE_SCALE = 0.15
THESIS_SUITE_SCENARIO = Scenario(
    "thesis-lumped",
    f"thesis conditions: ideal actuators, lumped disturbance × {THESIS_SUITE_DISTURBANCE_SCALE:g} "
    "(attitude peak below η = 0.9)",
    vehicle={"ideal_actuators": True},
    sim={"disturbance": "thesis", "disturbance_scale": THESIS_SUITE_DISTURBANCE_SCALE},
    stochastic=True,
    main=True,
)

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (*_ALL, THESIS_SUITE_SCENARIO)}
#: The scenarios of the default (fronts) comparison.
SCENARIO_NAMES: tuple[str, ...] = tuple(sc.name for sc in _ALL)
#: Scenarios of ``--quick``.
QUICK_SCENARIOS: tuple[str, ...] = ("nominal", "lumped", "beyond-bound")


def get_scenarios(names: list[str] | tuple[str, ...]) -> list[Scenario]:
    """Scenarios by name, in the given order; an unknown name → ValueError listing the valid ones."""
    bad = [n for n in names if n not in SCENARIOS]
    if bad:
        raise ValueError(f"unknown scenario(s) {', '.join(bad)}; valid: {', '.join(SCENARIO_NAMES)}")
    return [SCENARIOS[n] for n in names]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite {v!r} to a vehicle file")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {type(v).__name__} to a vehicle file")


#: The nominal airframe parameters both sides read (``[airframe]`` of an airframe file); every other
#: field of VehicleParams is a simulator-only deviation (``[truth]``).
AIRFRAME_KEYS: tuple[str, ...] = ("mass", "g", "Ix", "Iy", "Iz", "Ir", "b", "d", "l", "omega_max")


def _lines(table: str, values: dict[str, Any]) -> list[str]:
    return ["", f"[{table}]", *(f"{k} = {_toml_value(v)}" for k, v in values.items())]


def write_vehicle_file(scenario: Scenario, seed: int, path: str | Path) -> Path:
    """The scenario as a ``sim-vehicle --vehicle FILE`` airframe file (every field, so the MAVLink
    vehicle is exactly the in-process one; Ω_max written as computed here): ``[airframe]`` the
    nominal parameters, ``[truth]`` the simulator-only deviations, ``[sim]`` the simulation
    settings with telemetry noise as ``sensor_noise`` (the vehicle adds it to what it sends).

    A simulator that does not read airframe files yet gets the older ``[vehicle]`` + ``[sim]`` form
    (checked by reading the file back with ``sim_vehicle.params.load_vehicle_file``)."""
    from sim_vehicle.params import ConfigError, load_vehicle_file

    vp = dataclasses.asdict(scenario.vehicle_params())
    sc = dataclasses.asdict(scenario.sim_config(seed))
    sc.pop("extra", None)
    sc["sensor_noise"] = float(scenario.sensor_noise)
    head = ["# written by gains.scenarios.write_vehicle_file"]
    airframe = {k: vp[k] for k in AIRFRAME_KEYS}
    truth = {k: v for k, v in vp.items() if k not in AIRFRAME_KEYS}
    p = Path(path)
    tables = _lines("airframe", airframe) + _lines("truth", truth) + _lines("sim", sc)
    p.write_text("\n".join(head + tables) + "\n")
    try:
        load_vehicle_file(p)
    except ConfigError as exc:
        if "unknown tables" not in str(exc):
            raise
        p.write_text("\n".join(head + _lines("vehicle", vp) + _lines("sim", sc)) + "\n")
    return p
