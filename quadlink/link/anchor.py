"""Where the trajectory is flown: ``--anchor origin`` (the vehicle's local origin, facing north) or
``--anchor start`` (the position and yaw the vehicle has when offboard control starts).

An :class:`Anchor` is a rotation about the vertical by ψ0 plus a shift by p0, both in the model
frame (NWU, z up).  The controller sees the state in the anchor frame,

    p_a = Rz(−ψ0)·(p − p0),   v_a = Rz(−ψ0)·v,   ψ_a = wrap(ψ − ψ0),

and φ, θ, their rates and ψ̇ are unchanged (Z-Y-X Euler angles: the yaw rotation comes first).  A
commanded attitude goes back with ψ_d + ψ0 (roll, pitch, thrust, and body torques are body-frame
quantities and need nothing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadlink import frames

ANCHORS = ("start", "origin")


@dataclass(frozen=True)
class Anchor:
    """pos0 (x, y, z) [m] and yaw0 [rad] of the anchor frame in the model frame."""

    pos0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw0: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (*self.pos0, self.yaw0)):
            raise ValueError(f"anchor must be finite, got {self.pos0}, {self.yaw0}")

    @classmethod
    def at(cls, state: np.ndarray) -> Anchor:
        """The anchor at a model state's position and yaw (Eq. 3.38 order)."""
        s = state
        return cls((float(s[0]), float(s[2]), float(s[4])), float(s[10]))

    @property
    def is_identity(self) -> bool:
        return self.pos0 == (0.0, 0.0, 0.0) and self.yaw0 == 0.0

    def to_local(self, state: np.ndarray) -> np.ndarray:
        """The model state (12,) in the anchor frame (a new array)."""
        out = np.array(state, dtype=float)
        c, s = math.cos(self.yaw0), math.sin(self.yaw0)
        x, y = state[0] - self.pos0[0], state[2] - self.pos0[1]
        out[0], out[2] = c * x + s * y, -s * x + c * y
        vx, vy = state[1], state[3]
        out[1], out[3] = c * vx + s * vy, -s * vx + c * vy
        out[4] = state[4] - self.pos0[2]
        out[10] = frames.wrap_pi(float(state[10]) - self.yaw0)
        return out

    def yaw_to_model(self, psi: float) -> float:
        """A yaw of the anchor frame as a model-frame yaw [rad]."""
        return psi + self.yaw0

    def as_dict(self) -> dict[str, float]:
        return {"x0": self.pos0[0], "y0": self.pos0[1], "z0": self.pos0[2], "yaw0": self.yaw0}
