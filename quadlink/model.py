"""Nominal vehicle model used by the control laws (Table 4.1, Eq. 3.19, 3.23, 3.39).

The controller never reads the simulator's true parameters: it gets these nominal values from the
defaults (Table 4.1) or from the ``[airframe]`` table of ``--vehicle FILE`` (an airframe file,
``examples/airframes/*.toml``; keys as the field names below).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from quadlink._toml import read_toml

#: Tables of an airframe file that only the simulator reads (contract: examples/airframes/*.toml).
IGNORED_TABLES: tuple[str, ...] = ("truth", "sim")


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
    _alloc_inv: tuple[float, ...] = field(init=False, repr=False, compare=False, default=())  # A⁻¹ row-major
    _top: float = field(init=False, repr=False, compare=False, default=0.0)  # Ω_max²

    def __post_init__(self) -> None:
        for f in fields(self):
            if not f.init:
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ModelFileError(f"vehicle parameter {f.name} must be a finite number, got {v!r}")
            if f.name != "omega_max" and v <= 0:
                raise ModelFileError(f"vehicle parameter {f.name} must be positive, got {v!r}")
        if self.omega_max < 0:
            raise ModelFileError(f"vehicle parameter omega_max must be >= 0, got {self.omega_max!r}")
        if self.omega_max == 0.0:
            object.__setattr__(self, "omega_max", math.sqrt(2.0 * self.mass * self.g / (4.0 * self.b)))
        inv = np.linalg.inv(self.allocation_matrix())  # A⁻¹ once (relative_rotor_speed runs every step)
        object.__setattr__(self, "_alloc_inv", tuple(float(v) for v in inv.ravel()))
        object.__setattr__(self, "_top", self.omega_max * self.omega_max)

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

    def rotor_speeds(self, u: np.ndarray | Sequence[float]) -> np.ndarray:
        """Nominal rotor speeds [rad/s] for U1..U4, clipped to [0, omega_max] (inverse of Eq. 3.19/3.23)."""
        return np.array(self._speeds(*(float(v) for v in u)))

    def relative_rotor_speed(self, u: np.ndarray | Sequence[float]) -> float:
        """Ω_r = −Ω1 + Ω2 − Ω3 + Ω4 [rad/s] of the gyroscopic term (Eq. 3.24/3.25), nominal."""
        w1, w2, w3, w4 = self._speeds(*(u.tolist() if isinstance(u, np.ndarray) else u))
        return -w1 + w2 - w3 + w4

    def _speeds(self, u1: float, u2: float, u3: float, u4: float) -> tuple[float, float, float, float]:
        """Ω_i = sqrt(clip((A⁻¹U)_i, 0, Ω_max²)) with A⁻¹ precomputed (scalar math: one control step)."""
        top = self._top
        a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33 = self._alloc_inv
        v1 = a00 * u1 + a01 * u2 + a02 * u3 + a03 * u4
        v2 = a10 * u1 + a11 * u2 + a12 * u3 + a13 * u4
        v3 = a20 * u1 + a21 * u2 + a22 * u3 + a23 * u4
        v4 = a30 * u1 + a31 * u2 + a32 * u3 + a33 * u4
        # min(max(v, 0), Ω_max²) as conditionals (same result, NaN included: it passes through)
        sqrt = math.sqrt
        return (
            sqrt(0.0 if v1 < 0.0 else top if v1 > top else v1),
            sqrt(0.0 if v2 < 0.0 else top if v2 > top else v2),
            sqrt(0.0 if v3 < 0.0 else top if v3 > top else v3),
            sqrt(0.0 if v4 < 0.0 else top if v4 > top else v4),
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> NominalModel:
        """Read the ``[airframe]`` table of an airframe file (``examples/airframes/*.toml``).

        ``[truth]`` and ``[sim]`` (the simulator's own tables) are ignored; a file with the old
        ``[vehicle]`` table, without ``[airframe]``, with another table or with an unknown key in
        ``[airframe]`` raises :class:`ModelFileError` (one line).
        """
        data = read_toml(path, "vehicle file", ModelFileError)
        if "vehicle" in data:
            raise ModelFileError(
                f"vehicle file {path}: the [vehicle] table is the old format; put the nominal "
                "parameters in [airframe] (simulator-only deviations in [truth], settings in [sim])"
            )
        other = sorted(set(data) - {"airframe", *IGNORED_TABLES})
        if other:
            raise ModelFileError(
                f"vehicle file {path}: unknown key or table {other[0]!r}; "
                "known tables: [airframe], [truth], [sim]"
            )
        table = data.get("airframe")
        if not isinstance(table, dict):
            raise ModelFileError(f"vehicle file {path}: no [airframe] table (the nominal parameters)")
        known = {f.name for f in fields(cls) if f.init}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ModelFileError(
                f"vehicle file {path}: unknown key [airframe] {unknown[0]}; known: {', '.join(sorted(known))}"
            )
        try:
            return cls(**table)
        except ModelFileError as exc:
            raise ModelFileError(f"vehicle file {path}: {exc}") from None
