"""Validation and decoding of the two offboard setpoint messages into model-frame commands.

SET_ACTUATOR_CONTROL_TARGET (group_mlx 0):
    controls[0..2] roll, pitch, yaw torque in [−1, 1], FRD body axes; controls[3] thrust in [0, 1];
    controls[4..7] ignored.  τ_FRD = controls[0..2] · (SIM_U2_MAX, SIM_U3_MAX, SIM_U4_MAX) [N·m],
    U1 = controls[3] · SIM_U1_MAX [N]; the torque is then converted to the model (FLU) frame by
    :mod:`sim_vehicle.frames`.
SET_ATTITUDE_TARGET:
    q = (w, x, y, z) rotating FRD body vectors into LOCAL_NED; body_roll/pitch/yaw_rate [rad/s] FRD;
    thrust in [0, 1], kept normalised: the autopilot reads it as a thrust (× SIM_U1_MAX) or, in the
    ardupilot personality without GUID_OPTIONS bit 3, as a climb rate; type_mask bits 1/2/4 ignore a
    body rate, 64 ignores the thrust (the previous one is kept), 128 ignores the attitude (rate
    control); bit 32 (thrust_body) is not supported and rejected, and a message that ignores
    everything (attitude, all three rates and the thrust) commands nothing and is rejected
    (``empty_setpoint``: it must not count as a live setpoint stream).

A rejected message returns a reason string (a counter key) and changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicle import frames

#: |‖q‖ − 1| above this → rejected; within it the quaternion is normalised.
QUAT_NORM_TOL = 1e-3
#: Largest accepted commanded body rate [rad/s].
MAX_BODY_RATE = 30.0
#: Tolerance on the [0, 1] / [−1, 1] ranges (float32 rounding of the sender).
RANGE_TOL = 1e-6

MASK_ROLL_RATE_IGNORE = 1
MASK_PITCH_RATE_IGNORE = 2
MASK_YAW_RATE_IGNORE = 4
MASK_THRUST_BODY_SET = 32
MASK_THROTTLE_IGNORE = 64
MASK_ATTITUDE_IGNORE = 128
MASK_ALL_IGNORED = (
    MASK_ROLL_RATE_IGNORE
    | MASK_PITCH_RATE_IGNORE
    | MASK_YAW_RATE_IGNORE
    | MASK_THROTTLE_IGNORE
    | MASK_ATTITUDE_IGNORE
)


@dataclass(frozen=True)
class ActuatorSetpoint:
    """Direct command: u = (U1 [N], U2, U3, U4 [N·m]) in the model frame."""

    u: np.ndarray


@dataclass(frozen=True)
class AttitudeSetpoint:
    """Attitude / rate command for the inner loop, model frame.

    angles (φ, θ, ψ) [rad] (meaningless if not attitude_used); body_rates (p, q, r) FLU [rad/s];
    rate_used per axis; thrust: the normalised MAVLink thrust in [0, 1], or None (keep the previous).
    """

    angles: tuple[float, float, float]
    attitude_used: bool
    body_rates: tuple[float, float, float]
    rate_used: tuple[bool, bool, bool]
    thrust: float | None


def _in_range(v: float, lo: float, hi: float) -> bool:
    return lo - RANGE_TOL <= v <= hi + RANGE_TOL


def decode_actuator_target(
    controls: list[float], group: int, scales: tuple[float, ...]
) -> ActuatorSetpoint | str:
    """SET_ACTUATOR_CONTROL_TARGET → :class:`ActuatorSetpoint`, or the rejection reason."""
    if group != 0:
        return "unsupported_group"
    r, p, y, t = float(controls[0]), float(controls[1]), float(controls[2]), float(controls[3])
    if not (math.isfinite(r) and math.isfinite(p) and math.isfinite(y) and math.isfinite(t)):
        return "non_finite"
    lo, hi = -1.0 - RANGE_TOL, 1.0 + RANGE_TOL
    if not (lo <= r <= hi and lo <= p <= hi and lo <= y <= hi and -RANGE_TOL <= t <= hi):
        return "out_of_range"
    r = min(max(r, -1.0), 1.0)
    p = min(max(p, -1.0), 1.0)
    y = min(max(y, -1.0), 1.0)
    t = min(max(t, 0.0), 1.0)
    tx, ty, tz = frames.flu_from_frd((r * scales[1], p * scales[2], y * scales[3]))
    return ActuatorSetpoint(np.array((t * scales[0], tx, ty, tz)))


def decode_attitude_target(
    q: list[float], rates: tuple[float, float, float], thrust: float, type_mask: int
) -> AttitudeSetpoint | str:
    """SET_ATTITUDE_TARGET → :class:`AttitudeSetpoint`, or the rejection reason."""
    if type_mask & MASK_THRUST_BODY_SET:
        return "unsupported_type_mask"
    if type_mask & MASK_ALL_IGNORED == MASK_ALL_IGNORED:
        return "empty_setpoint"
    att_used = not (type_mask & MASK_ATTITUDE_IGNORE)
    rate_used = (
        not (type_mask & MASK_ROLL_RATE_IGNORE),
        not (type_mask & MASK_PITCH_RATE_IGNORE),
        not (type_mask & MASK_YAW_RATE_IGNORE),
    )
    thrust_used = not (type_mask & MASK_THROTTLE_IGNORE)
    angles = (0.0, 0.0, 0.0)
    if att_used:
        qv = [float(x) for x in q]
        if not all(math.isfinite(x) for x in qv):
            return "non_finite"
        norm = math.sqrt(sum(x * x for x in qv))
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            return "non_unit_quaternion"
        qv = [x / norm for x in qv]
        angles = frames.model_euler_from_ned_quat((qv[0], qv[1], qv[2], qv[3]))
    r = [float(x) if used else 0.0 for x, used in zip(rates, rate_used, strict=True)]
    if not all(math.isfinite(x) for x in r):
        return "non_finite"
    if any(abs(x) > MAX_BODY_RATE for x in r):
        return "out_of_range"
    thrust_n = None
    if thrust_used:
        t = float(thrust)
        if not math.isfinite(t):
            return "non_finite"
        if not _in_range(t, 0.0, 1.0):
            return "out_of_range"
        thrust_n = min(max(t, 0.0), 1.0)
    return AttitudeSetpoint(tuple(angles), att_used, frames.flu_from_frd(tuple(r)), rate_used, thrust_n)
