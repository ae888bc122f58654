"""Vehicle parameters and simulation settings: plain data, loadable from TOML.

Defaults are Table 4.1 of the thesis.  A vehicle file is a TOML document with optional tables
``[vehicle]`` (fields of :class:`VehicleParams`) and ``[sim]`` (fields of :class:`SimConfig`);
flags on the command line override the file.
"""

from __future__ import annotations

import math
import numbers
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the backport (a dependency there)
    import tomli as tomllib


class ConfigError(ValueError):
    """A bad parameter, flag or vehicle file.  The message is one user-facing line."""


def _check_type(name: str, kind: Any, v: Any) -> None:
    """A field's value must match its annotated kind (float accepts ints; bool is not a number)."""
    if kind == "bool":
        ok = isinstance(v, (bool, np.bool_))
    elif kind == "int":
        ok = isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))
    elif kind == "float":
        ok = isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
    elif kind == "str":
        ok = isinstance(v, str)
    else:
        return
    if not ok:
        what = {"bool": "true or false", "int": "an integer", "float": "a number", "str": "a string"}[kind]
        raise ConfigError(f"{name} must be {what}, got {v!r}")


def _check_fields(obj: Any, nonneg: set[str] = frozenset(), positive: set[str] = frozenset()) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        _check_type(f.name, f.type, v)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        if not math.isfinite(v):
            raise ConfigError(f"{f.name} must be finite, got {v!r}")
        if f.name in positive and v <= 0:
            raise ConfigError(f"{f.name} must be > 0, got {v!r}")
        if f.name in nonneg and v < 0:
            raise ConfigError(f"{f.name} must be >= 0, got {v!r}")


def auto_omega_max(mass: float, g: float, b: float) -> float:
    """Default rotor speed limit [rad/s]: √2 × the hover speed of the *nominal* airframe, so full
    thrust is 2 × nominal hover.  Extra payload (mass_scale > 1) does not buy stronger motors."""
    return math.sqrt(2.0) * math.sqrt(mass * g / (4.0 * b))


@dataclass(frozen=True)
class VehicleParams:
    """True physical parameters of the simulated quadrotor (SI units; Table 4.1 defaults).

    mass [kg]; g [m/s²]; Ix, Iy, Iz body inertias [kg·m²]; Ir rotor inertia [kg·m²];
    b thrust coefficient [N·s²] (F_i = b Ω_i², Eq. 3.6); d drag coefficient [N·m·s²]
    (M_i = d Ω_i², Eq. 3.23); l arm length [m] (X layout, Eq. 3.23);
    omega_max rotor speed limit [rad/s] (0 → :func:`auto_omega_max`, full thrust = 2 × nominal hover);
    full thrust 4·b·omega_max² must exceed the true weight unless ideal_actuators;
    motor_tau first-order motor lag time constant [s] (0 = off, as in the thesis);
    ideal_actuators: apply U1..U4 exactly as commanded, no rotor limits (the thesis's assumption);
    drag_coeff linear translational drag of the airframe against the air-relative velocity [N·s/m]
    (used by the wind model; 0 = none, as in the thesis);
    mass_scale, inertia_scale: parameter uncertainty, true = nominal × scale;
    gear_max_speed [m/s], gear_max_tilt [rad]: what the landing gear absorbs — a touchdown at most
    this fast and this tilted is settled level, a harder one leaves the vehicle as it hit.
    """

    mass: float = 1.1
    g: float = 9.81
    Ix: float = 7.5e-3
    Iy: float = 7.5e-3
    Iz: float = 1.3e-2
    Ir: float = 6e-5
    b: float = 3.13e-5
    d: float = 7.15e-7
    l: float = 0.26
    omega_max: float = 0.0
    motor_tau: float = 0.0
    ideal_actuators: bool = False
    drag_coeff: float = 0.25
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    gear_max_speed: float = 3.0
    gear_max_tilt: float = math.radians(60.0)

    def __post_init__(self) -> None:
        _check_fields(
            self,
            nonneg={"omega_max", "motor_tau", "drag_coeff"},
            positive={"mass", "g", "Ix", "Iy", "Iz", "Ir", "b", "d", "l", "mass_scale", "inertia_scale"}
            | {"gear_max_speed", "gear_max_tilt"},
        )
        if self.gear_max_tilt > math.pi:
            raise ConfigError(f"gear_max_tilt must be <= pi rad, got {self.gear_max_tilt!r}")
        if self.omega_max == 0.0:
            object.__setattr__(self, "omega_max", auto_omega_max(self.mass, self.g, self.b))
        self._check_derived()

    def _check_derived(self) -> None:
        """Derived quantities must be finite and positive, and (unless ideal_actuators) full thrust
        4·b·Ω_max² must exceed the true weight mass·mass_scale·g."""
        full_thrust = 4.0 * self.b * self.omega_max * self.omega_max  # (not **: that raises on overflow)
        weight = self.mass * self.mass_scale * self.g
        derived = {
            "omega_max": self.omega_max,
            "full thrust 4*b*omega_max^2": full_thrust,
            "true weight mass*mass_scale*g": weight,
            "roll torque l*b*omega_max^2": self.l * full_thrust,
            "yaw torque ratio d/b": self.d / self.b,
            "true inertia Ix*inertia_scale": self.Ix * self.inertia_scale,
            "true inertia Iy*inertia_scale": self.Iy * self.inertia_scale,
            "true inertia Iz*inertia_scale": self.Iz * self.inertia_scale,
        }
        for name, v in derived.items():
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"derived {name} = {v!r} is not finite and positive; check the parameters")
        if not self.ideal_actuators and full_thrust <= weight:
            raise ConfigError(
                f"full thrust 4*b*omega_max^2 = {full_thrust:.4g} N does not exceed the true weight "
                f"mass*mass_scale*g = {weight:.4g} N; raise omega_max or b, or set ideal_actuators"
            )

    @property
    def true_mass(self) -> float:
        return self.mass * self.mass_scale

    @property
    def true_inertia(self) -> tuple[float, float, float]:
        s = self.inertia_scale
        return (self.Ix * s, self.Iy * s, self.Iz * s)


@dataclass(frozen=True)
class SimConfig:
    """Simulation settings.

    dt physics step [s] (thesis: 1e-4, RK4); seed for every random source;
    disturbance: "none" | "thesis" (lumped matched, slowly varying, all six channels) ;
    disturbance_scale multiplies the lumped profile's amplitudes;
    wind_speed mean wind [m/s] (0 = no wind), wind_dir_deg direction the wind blows FROM [deg, from north];
    turbulence: "none" | "light" | "moderate" | "severe" (Dryden, MIL-F-8785C);
    gusts: add discrete (1-cosine) gusts; gust_amplitude [m/s];
    sensor_noise: multiplies the standard deviations of telemetry noise (0 = exact telemetry);
    home_lat, home_lon [deg], home_alt [m AMSL] for GLOBAL_POSITION_INT.
    """

    dt: float = 1e-4
    seed: int = 0
    disturbance: str = "none"
    disturbance_scale: float = 1.0
    wind_speed: float = 0.0
    wind_dir_deg: float = 0.0
    turbulence: str = "none"
    gusts: bool = False
    gust_amplitude: float = 2.0
    sensor_noise: float = 0.0
    home_lat: float = 47.397742
    home_lon: float = 8.545594
    home_alt: float = 488.0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_fields(
            self,
            nonneg={"seed", "disturbance_scale", "wind_speed", "gust_amplitude", "sensor_noise"},
            positive={"dt"},
        )
        if self.dt > 0.01:
            raise ConfigError(f"dt must be <= 0.01 s for RK4 stability, got {self.dt!r}")
        if self.disturbance not in ("none", "thesis"):
            raise ConfigError(f"disturbance must be 'none' or 'thesis', got {self.disturbance!r}")
        if self.turbulence not in ("none", "light", "moderate", "severe"):
            raise ConfigError(f"turbulence must be none|light|moderate|severe, got {self.turbulence!r}")
        if not (-90.0 <= self.home_lat <= 90.0 and -180.0 <= self.home_lon <= 180.0):
            raise ConfigError("home latitude/longitude out of range")


def load_vehicle_file(path: str | Path) -> tuple[VehicleParams, SimConfig]:
    """Read a TOML vehicle file → (VehicleParams, SimConfig).  Raises :class:`ConfigError`."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"vehicle file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read vehicle file {p}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"vehicle file {p} is not valid TOML: {exc}") from None
    unknown_tables = sorted(set(data) - {"vehicle", "sim"})
    if unknown_tables:
        raise ConfigError(f"vehicle file {p}: unknown tables {unknown_tables}; use [vehicle] and [sim]")
    return (
        _build(VehicleParams, data.get("vehicle", {}), p),
        _build(SimConfig, data.get("sim", {}), p),
    )


def _build(cls: type, table: dict[str, Any], path: Path) -> Any:
    known = {f.name for f in fields(cls) if f.name != "extra"}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"vehicle file {path}: unknown keys {unknown}; known: {sorted(known)}")
    try:
        return cls(**table)  # not replace(cls(), ...): an unset omega_max stays automatic
    except TypeError as exc:
        raise ConfigError(f"vehicle file {path}: {exc}") from None
