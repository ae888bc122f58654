"""The vehicle's MAVLink-visible parameters (PARAM_REQUEST_LIST / READ / SET).

Each parameter is a REAL32 with a default, an allowed closed range and a unit.  The table is plain data;
the server owns one instance and reads values from it every time it needs them, so a PARAM_SET takes
effect at the next control tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_vehicle.params import VehicleParams


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (<= 16 chars), default, [lo, hi] range, unit and a one-line description."""

    name: str
    default: float
    lo: float
    hi: float
    unit: str
    description: str


def actuator_scales(params: VehicleParams) -> tuple[float, float, float, float]:
    """Default SIM_U1_MAX..SIM_U4_MAX from the nominal airframe (X layout, Eq. 3.19 / 3.23).

    U1_MAX = 4 b Ω_max² [N] (full collective thrust).  The torque scales are the authority available
    around hover without saturating a rotor: each rotor may move by ΔF = F_max − F_hover, so
    U2_MAX = U3_MAX = 4 (l/√2) ΔF [N·m] (Eq. 3.23, two rotors up, two down) and
    U4_MAX = 4 (d/b) ΔF [N·m] (rotor drag torque M_i = (d/b) F_i, Eq. 3.23).
    """
    f_max = params.b * params.omega_max**2
    f_hover = params.mass * params.g / 4.0
    delta = max(f_max - f_hover, 0.05 * f_max)
    return (
        4.0 * f_max,
        4.0 * params.l / math.sqrt(2.0) * delta,
        4.0 * params.l / math.sqrt(2.0) * delta,
        4.0 * params.d / params.b * delta,
    )


def default_specs(params: VehicleParams) -> list[ParamSpec]:
    """The parameter set of a vehicle with nominal airframe ``params``."""
    u1, u2, u3, u4 = actuator_scales(params)
    return [
        ParamSpec("SIM_U1_MAX", u1, 1e-3, 1e4, "N", "thrust at controls[3] = 1 / thrust = 1"),
        ParamSpec("SIM_U2_MAX", u2, 1e-5, 1e3, "N.m", "roll torque at controls[0] = 1"),
        ParamSpec("SIM_U3_MAX", u3, 1e-5, 1e3, "N.m", "pitch torque at controls[1] = 1"),
        ParamSpec("SIM_U4_MAX", u4, 1e-5, 1e3, "N.m", "yaw torque at controls[2] = 1"),
        ParamSpec("SIM_LOCKSTEP_DT", 0.004, 1e-3, 0.1, "s", "physics advance per setpoint in --lockstep"),
        ParamSpec("COM_OF_LOSS_T", 1.0, 0.05, 60.0, "s", "offboard setpoint loss timeout"),
        ParamSpec("SIM_FS_HOVER_T", 3.0, 0.0, 600.0, "s", "failsafe hover time before LAND"),
        ParamSpec("SIM_LAND_SPEED", 0.7, 0.1, 3.0, "m/s", "descent speed in LAND"),
        ParamSpec("ATT_KP_RP", 144.0, 0.0, 1e4, "1/s^2", "inner loop roll/pitch angle gain"),
        ParamSpec("ATT_KD_RP", 24.0, 0.0, 1e3, "1/s", "inner loop roll/pitch rate gain"),
        ParamSpec("ATT_KP_Y", 25.0, 0.0, 1e4, "1/s^2", "inner loop yaw angle gain"),
        ParamSpec("ATT_KD_Y", 10.0, 0.0, 1e3, "1/s", "inner loop yaw rate gain"),
        ParamSpec("POS_KP_XY", 1.2, 0.0, 100.0, "1/s^2", "position hold horizontal gain"),
        ParamSpec("POS_KD_XY", 2.2, 0.0, 100.0, "1/s", "position hold horizontal damping"),
        ParamSpec("POS_KP_Z", 2.0, 0.0, 100.0, "1/s^2", "position hold vertical gain"),
        ParamSpec("POS_KD_Z", 3.0, 0.0, 100.0, "1/s", "position hold vertical damping"),
        ParamSpec("POS_TILT_MAX", 0.35, 0.01, 1.2, "rad", "tilt limit of position hold / land"),
    ]


class ParamTable:
    """Name → value store with range checking, in a fixed order (the MAVLink param_index)."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self._specs = list(specs)
        self._index = {s.name: i for i, s in enumerate(self._specs)}
        self._values = [float(s.default) for s in self._specs]

    def __len__(self) -> int:
        return len(self._specs)

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def names(self) -> list[str]:
        return [s.name for s in self._specs]

    def spec(self, name: str) -> ParamSpec:
        return self._specs[self._index[name]]

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def name_at(self, index: int) -> str | None:
        return self._specs[index].name if 0 <= index < len(self._specs) else None

    def set(self, name: str, value: float) -> str | None:
        """Set ``name``; return None on success or a one-line reason (value unchanged)."""
        i = self._index.get(name)
        if i is None:
            return f"unknown parameter {name!r}"
        s = self._specs[i]
        if not math.isfinite(value):
            return f"{name}: value must be finite"
        if not (s.lo <= value <= s.hi):
            return f"{name}: {value:g} outside [{s.lo:g}, {s.hi:g}]"
        self._values[i] = float(value)
        return None


def markdown_table(params: VehicleParams | None = None) -> str:
    """The parameter set as a Markdown table (docs/vehicle.md is generated from this)."""
    rows = ["| name | default | range | unit | meaning |", "|---|---|---|---|---|"]
    for s in default_specs(params or VehicleParams()):
        rows.append(f"| `{s.name}` | {s.default:.6g} | [{s.lo:g}, {s.hi:g}] | {s.unit} | {s.description} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
