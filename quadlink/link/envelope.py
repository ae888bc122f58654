"""The in-flight abort envelope: crossing it hands the vehicle to LAND (``quadlink fly`` exit 4).

Checked on every control step, in the anchor frame (model frame NWU, z up, metres):

* ``max_pos_error`` [m]: |p − p_d| (the tracking error of the position);
* ``max_tilt`` [rad]: the angle between body z and world z, acos(cos φ · cos θ);
* ``max_alt`` [m]: height above the anchor, z;
* ``fence``: a box (x_min, x_max, y_min, y_max, z_min, z_max) [m] the position must stay in.

A limit of None is off.  :meth:`Envelope.check` returns the reason (one line) or None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Envelope:
    """Abort limits (None = off); see the module docstring for units and frame."""

    max_pos_error: float | None = None
    max_tilt: float | None = None
    max_alt: float | None = None
    fence: tuple[float, float, float, float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("max_pos_error", "max_tilt", "max_alt"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if self.max_tilt is not None and self.max_tilt >= math.pi:
            raise ValueError(f"max_tilt must be below 180 deg, got {math.degrees(self.max_tilt):g} deg")
        f = self.fence
        if f is not None:
            if len(f) != 6 or not all(math.isfinite(v) for v in f):
                raise ValueError("fence must be six finite numbers x_min,x_max,y_min,y_max,z_min,z_max")
            if not (f[0] < f[1] and f[2] < f[3] and f[4] < f[5]):
                raise ValueError(f"fence minima must be below the maxima, got {f}")

    def check(self, state: np.ndarray, ref_pos: np.ndarray) -> str | None:
        """Why the state (12,) with reference position ``ref_pos`` (3,) is outside, or None."""
        x, y, z = float(state[0]), float(state[2]), float(state[4])
        if self.max_pos_error is not None:
            err = math.sqrt((x - ref_pos[0]) ** 2 + (y - ref_pos[1]) ** 2 + (z - ref_pos[2]) ** 2)
            if not err <= self.max_pos_error:
                return f"position error {err:.2f} m > --max-pos-error {self.max_pos_error:g} m"
        if self.max_tilt is not None:
            tilt = math.acos(max(-1.0, min(1.0, math.cos(state[6]) * math.cos(state[8]))))
            if not tilt <= self.max_tilt:
                return f"tilt {math.degrees(tilt):.1f} deg > --max-tilt {math.degrees(self.max_tilt):g} deg"
        if self.max_alt is not None and not z <= self.max_alt:
            return f"altitude {z:.2f} m > --max-alt {self.max_alt:g} m"
        f = self.fence
        if f is not None and not (f[0] <= x <= f[1] and f[2] <= y <= f[3] and f[4] <= z <= f[5]):
            return (
                f"position ({x:.2f}, {y:.2f}, {z:.2f}) m outside --geofence {','.join(f'{v:g}' for v in f)}"
            )
        return None
