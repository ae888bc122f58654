"""The vehicle's MAVLink-visible parameters (PARAM_REQUEST_LIST / READ / SET).

Each parameter is a REAL32 with a default, an allowed closed range, a unit and a few flags: it may be
integer-valued, restricted to a set of choices, read-only over MAVLink, or locked while the vehicle
is armed.  Values are kept exactly as float32 (what PARAM_VALUE carries), so what a companion reads
is bit for bit what the vehicle uses, and the range check is float32-safe: a documented maximum such
as SIM_LOCKSTEP_DT = 0.1 (float32 0.10000000149…) is accepted and stored as that float32.

The table is plain data; the vehicle owns one instance and reads values from it when it needs them
(the autopilot caches its gains and re-reads them when :attr:`ParamTable.version` changes), so a
PARAM_SET takes effect at the next control tick.  Which parameters exist (and their names) is the
personality's choice (:mod:`sim_vehicle.personality`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from sim_vehicle.params import VehicleParams

_F32 = struct.Struct("<f")


def f32(value: float) -> float:
    """``value`` rounded to the nearest float32 (inf for values beyond its range)."""
    if not math.isfinite(value):
        return value
    if abs(value) >= 3.4028235677973366e38:
        return math.copysign(math.inf, value)
    return _F32.unpack(_F32.pack(value))[0]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (<= 16 chars), default, [lo, hi] range, unit, one-line description.

    integer: the value must be a whole number; choices: the allowed values (None = the range);
    read_only: PARAM_SET always refused (a value the vehicle reports, e.g. SIM_LOCKSTEP);
    locked_armed: PARAM_SET refused while armed (actuator scales, lockstep step).
    """

    name: str
    default: float
    lo: float
    hi: float
    unit: str
    description: str
    integer: bool = False
    choices: tuple[float, ...] | None = None
    read_only: bool = False
    locked_armed: bool = False

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16:
            raise ValueError(f"parameter name {self.name!r} must have 1..16 characters")
        if not (self.lo <= self.default <= self.hi):
            raise ValueError(f"{self.name}: default {self.default} outside [{self.lo}, {self.hi}]")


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


class ParamTable:
    """Name → float32 value store with range checking, in a fixed order (the MAVLink param_index).

    ``armed`` is a callable the owner sets so that parameters marked ``locked_armed`` are refused
    while the vehicle is armed.  ``version`` counts accepted changes (caches compare it).
    """

    def __init__(self, specs: list[ParamSpec]) -> None:
        self._specs = list(specs)
        self._index = {s.name: i for i, s in enumerate(self._specs)}
        if len(self._index) != len(self._specs):
            raise ValueError("duplicate parameter names")
        self._values = [f32(float(s.default)) for s in self._specs]
        self.version = 0

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def get(self, name: str, default: float) -> float:
        i = self._index.get(name)
        return default if i is None else self._values[i]

    def names(self) -> list[str]:
        return [s.name for s in self._specs]

    def spec(self, name: str) -> ParamSpec:
        return self._specs[self._index[name]]

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def name_at(self, index: int) -> str | None:
        return self._specs[index].name if 0 <= index < len(self._specs) else None

    def set(self, name: str, value: float, armed: bool = False) -> str | None:
        """Set ``name``; return None on success or a one-line reason (value unchanged).

        The range is checked in float32 (the wire type): lo and hi are themselves rounded to
        float32, and an accepted value is stored as its float32.
        """
        i = self._index.get(name)
        if i is None:
            return f"unknown parameter {name!r}"
        s = self._specs[i]
        if not math.isfinite(value):
            return f"{name}: value must be finite"
        if s.read_only:
            return f"{name} is read-only"
        if s.locked_armed and armed:
            return f"{name} is locked while armed"
        v = f32(float(value))
        if not (f32(s.lo) <= v <= f32(s.hi)):
            return f"{name}: {value:g} outside [{s.lo:g}, {s.hi:g}]"
        if s.integer and v != round(v):
            return f"{name}: {value:g} is not a whole number"
        if s.choices is not None and not any(v == f32(c) for c in s.choices):
            return f"{name}: {value:g} not one of {', '.join(f'{c:g}' for c in s.choices)}"
        if self._values[i] != v:
            self._values[i] = v
            self.version += 1
        return None

    def force(self, name: str, value: float) -> None:
        """Set a value from inside the vehicle (read-only ones included), bypassing the checks."""
        self._values[self._index[name]] = f32(float(value))
        self.version += 1


def markdown_table(specs: list[ParamSpec]) -> str:
    """A parameter set as a Markdown table (docs/vehicle.md is generated from this)."""
    rows = ["| name | default | range | unit | meaning |", "|---|---|---|---|---|"]
    for s in specs:
        rng = ", ".join(f"{c:g}" for c in s.choices) if s.choices else f"[{s.lo:g}, {s.hi:g}]"
        flags = []
        if s.read_only:
            flags.append("read-only")
        if s.locked_armed:
            flags.append("locked while armed")
        note = f" ({', '.join(flags)})" if flags else ""
        rows.append(f"| `{s.name}` | {s.default:.6g} | {rng} | {s.unit} | {s.description}{note} |")
    return "\n".join(rows)
