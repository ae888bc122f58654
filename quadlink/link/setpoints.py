"""Setpoint encoders: model-frame commands → the fields of SET_ACTUATOR_CONTROL_TARGET and
SET_ATTITUDE_TARGET (pure functions; the frame conversion is :mod:`quadlink.frames`)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from quadlink import frames  # noqa: E402
from quadlink.link.errors import LinkError  # noqa: E402

#: SET_ATTITUDE_TARGET type_mask: ignore the three body rates (attitude + thrust only).
ATTITUDE_IGNORE_RATES = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)


@dataclass(frozen=True)
class ActuatorScales:
    """The vehicle's published SET_ACTUATOR_CONTROL_TARGET scales: U = control × scale.

    u1_max [N] (thrust at control 1), u2_max, u3_max, u4_max [N·m] (roll, pitch, yaw torque at ±1).
    """

    u1_max: float
    u2_max: float
    u3_max: float
    u4_max: float

    def __post_init__(self) -> None:
        for name in ("u1_max", "u2_max", "u3_max", "u4_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise LinkError(f"vehicle published a bad actuator scale {name.upper()} = {v!r}")


def actuator_controls(u: np.ndarray, scales: ActuatorScales) -> list[float]:
    """SET_ACTUATOR_CONTROL_TARGET group-0 controls from model-frame U1..U4 [N, N·m].

    controls[0..2] = FRD roll, pitch, yaw torque / scale, clipped to [−1, 1]; controls[3] = U1 / u1_max
    clipped to [0, 1]; controls[4..7] = 0.  Non-finite inputs become 0 (no torque, no thrust).
    """
    tx, ty, tz = frames.frd_from_flu((float(u[1]), float(u[2]), float(u[3])))
    c = (tx / scales.u2_max, ty / scales.u3_max, tz / scales.u4_max, float(u[0]) / scales.u1_max)
    r, p, y, t = (v if math.isfinite(v) else 0.0 for v in c)
    return [
        min(1.0, max(-1.0, r)),
        min(1.0, max(-1.0, p)),
        min(1.0, max(-1.0, y)),
        min(1.0, max(0.0, t)),
        0.0,
        0.0,
        0.0,
        0.0,
    ]


def attitude_setpoint(
    phi_d: float, theta_d: float, psi_d: float, u1: float, max_thrust: float
) -> tuple[tuple[float, float, float, float], float]:
    """SET_ATTITUDE_TARGET quaternion (w, x, y, z; FRD in NED) and normalized thrust in [0, 1].

    Angles are the model-frame desired attitude [rad]; thrust = U1 / max_thrust [N / N] of the
    *nominal* model (``--vehicle FILE``), as a real autopilot's normalized thrust requires.
    Non-finite angles become level, a non-finite thrust zero.
    """
    angles = [a if math.isfinite(a) else 0.0 for a in (phi_d, theta_d, psi_d)]
    q = frames.ned_quat_from_model(angles[0], angles[1], angles[2])
    thrust = u1 / max_thrust if math.isfinite(u1) else 0.0
    return q, min(1.0, max(0.0, thrust))
