"""Nominal vehicle model used by the control laws (Table 4.1, Eq. 3.19, 3.23, 3.39).

The controller never reads the simulator's true parameters: it gets these nominal values from the
defaults (Table 4.1) or from ``--vehicle FILE`` (TOML, keys as the field names below).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the backport (a dependency there)
    import tomli as tomllib


class ModelFileError(ValueError):
    """A vehicle file that cannot be read or has bad values (message is user-facing, one line)."""


@dataclass(frozen=True)
class NominalModel:
    """Nominal quadrotor parameters, SI units (Table 4.1 defaults).

    mass [kg], g [m/s²], Ix, Iy, Iz, Ir [kg·m²], b thrust coefficient [N·s²], d drag (yaw-torque)
    coefficient [N·m·s²], l arm length [m], omega_max max rotor speed [rad/s] (used for the thrust
    normalisation in attitude mode and for saturating U1..U4 to what the vehicle can do).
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
    omega_max: float = 0.0  # 0 → default: full thrust = 2 × hover thrust

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ModelFileError(f"vehicle parameter {f.name} must be a finite number, got {v!r}")
            if f.name != "omega_max" and v <= 0:
                raise ModelFileError(f"vehicle parameter {f.name} must be positive, got {v!r}")
        if self.omega_max < 0:
            raise ModelFileError(f"vehicle parameter omega_max must be >= 0, got {self.omega_max!r}")
        if self.omega_max == 0.0:
            object.__setattr__(self, "omega_max", math.sqrt(2.0 * self.mass * self.g / (4.0 * self.b)))

    @property
    def hover_thrust(self) -> float:
        """m·g [N]."""
        return self.mass * self.g

    @property
    def max_thrust(self) -> float:
        """U1 at all rotors at omega_max, 4·b·Ω_max² [N] (Eq. 3.19)."""
        return 4.0 * self.b * self.omega_max**2

    def allocation_matrix(self) -> np.ndarray:
        """A with [U1, U2, U3, U4] = A · [Ω1², Ω2², Ω3², Ω4²] (Eq. 3.19, 3.23, X layout, model frame)."""
        b, d, a = self.b, self.d, self.l / math.sqrt(2.0)
        return np.array(
            [
                [b, b, b, b],
                [-a * b, a * b, a * b, -a * b],
                [a * b, a * b, -a * b, -a * b],
                [-d, d, -d, d],
            ]
        )

    def rotor_speeds(self, u: np.ndarray) -> np.ndarray:
        """Nominal rotor speeds [rad/s] for U1..U4, clipped to [0, omega_max] (inverse of Eq. 3.19/3.23)."""
        w2 = np.linalg.solve(self.allocation_matrix(), np.asarray(u, dtype=float))
        return np.sqrt(np.clip(w2, 0.0, self.omega_max**2))

    def relative_rotor_speed(self, u: np.ndarray) -> float:
        """Ω_r = −Ω1 + Ω2 − Ω3 + Ω4 [rad/s] of the gyroscopic term (Eq. 3.24/3.25), nominal."""
        w = self.rotor_speeds(u)
        return float(-w[0] + w[1] - w[2] + w[3])

    @classmethod
    def from_toml(cls, path: str | Path) -> NominalModel:
        """Load a vehicle file.  Unknown keys or bad values raise :class:`ModelFileError`."""
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ModelFileError(f"vehicle file not found: {p}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelFileError(f"cannot read vehicle file {p}: {exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ModelFileError(f"vehicle file {p} is not valid TOML: {exc}") from None
        table = data.get("vehicle", data)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ModelFileError(f"vehicle file {p}: unknown keys {unknown}; known: {sorted(known)}")
        return replace(cls(), **table) if table else cls()
