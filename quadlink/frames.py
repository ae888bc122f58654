"""The one place on the companion-computer side that converts between frames.

MAVLink frames (what crosses the wire):
  * world: local NED (x north, y east, z down), metres;
  * body: FRD (x forward, y right, z down);
  * attitude: Z-Y-X Euler angles (roll φ, pitch θ, yaw ψ) of BODY_FRD relative to LOCAL_NED, or the
    equivalent quaternion (w, x, y, z), which rotates body vectors into NED as MAVLink's
    ATTITUDE_QUATERNION and SET_ATTITUDE_TARGET define it.

Thesis model frame (what the control laws use, Eq. 3.39): a right-handed z-up frame.  We pin it to
**NWU** (x north, y west, z up) with an **FLU** body (x forward, y left, z up), so that the thesis's
rotation matrix R·e3 = (cφ sθ cψ + sφ sψ, cφ sθ sψ − sφ cψ, cφ cθ) (Eq. 3.20) holds verbatim.
The two frames differ by the reflection T = diag(1, −1, −1) applied to both world and body axes,
which gives::

    x_m = x_N,   y_m = −y_E,   z_m = −z_D          (positions, velocities, accelerations)
    φ_m = φ,     θ_m = −θ,     ψ_m = −ψ             (Euler angles, and their rates)
    p_m = p,     q_m = −q,     r_m = −r             (body rates, body torques)

Model state vector, thesis order (Eq. 3.38)::

    [x, ẋ, y, ẏ, z, ż, φ, φ̇, θ, θ̇, ψ, ψ̇]

Note that the thesis's state holds Euler-angle *rates*, while MAVLink's ATTITUDE carries body rates;
Eq. 3.3/3.4 (Euler rates = T(φ, θ) · body rates) converts them.

Nothing else in ``quadlink`` flips a sign between these frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Indices into the 12-element model state (Eq. 3.38).
X, XD, Y, YD, Z, ZD, PHI, PHID, THETA, THETAD, PSI, PSID = range(12)


def wrap_pi(angle: float) -> float:
    """Wrap an angle [rad] into [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def euler_rates_from_body_rates(
    phi: float, theta: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """Euler-angle rates [rad/s] from body rates [rad/s], Eq. 3.3-3.4 (same in either frame pair).

    Singular at θ = ±π/2; ``cos θ`` is clamped away from zero (|cos θ| ≥ 1e-6).
    """
    cth = math.cos(theta)
    if abs(cth) < 1e-6:
        cth = math.copysign(1e-6, cth)
    sph, cph = math.sin(phi), math.cos(phi)
    tth = math.sin(theta) / cth
    phid = p + sph * tth * q + cph * tth * r
    thetad = cph * q - sph * r
    psid = (sph * q + cph * r) / cth
    return phid, thetad, psid


def body_rates_from_euler_rates(
    phi: float, theta: float, phid: float, thetad: float, psid: float
) -> tuple[float, float, float]:
    """Body rates [rad/s] from Euler-angle rates [rad/s]: the inverse of Eq. 3.4."""
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    p = phid - sth * psid
    q = cph * thetad + sph * cth * psid
    r = -sph * thetad + cph * cth * psid
    return p, q, r


def ned_to_model_vec(v_ned: tuple[float, float, float]) -> tuple[float, float, float]:
    """A world vector (position [m], velocity [m/s], ...) from NED to the model's NWU frame."""
    return (float(v_ned[0]), -float(v_ned[1]), -float(v_ned[2]))


def model_to_ned_vec(v_m: tuple[float, float, float]) -> tuple[float, float, float]:
    """A world vector from the model's NWU frame to NED (the reflection is its own inverse)."""
    return (float(v_m[0]), -float(v_m[1]), -float(v_m[2]))


def frd_to_model_body(v_frd: tuple[float, float, float]) -> tuple[float, float, float]:
    """A body vector (rates [rad/s], torques [N·m]) from FRD to the model's FLU body frame."""
    return (float(v_frd[0]), -float(v_frd[1]), -float(v_frd[2]))


def model_to_frd_body(v_m: tuple[float, float, float]) -> tuple[float, float, float]:
    """A body vector from the model's FLU body frame to FRD."""
    return (float(v_m[0]), -float(v_m[1]), -float(v_m[2]))


def euler_ned_to_model(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Z-Y-X Euler angles [rad] of BODY_FRD in LOCAL_NED → model (FLU in NWU) angles [rad]."""
    return (roll, -pitch, -yaw)


def euler_model_to_ned(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Model Euler angles [rad] → MAVLink (FRD in NED) roll, pitch, yaw [rad]."""
    return (phi, -theta, -psi)


def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of the Z-Y-X Euler rotation R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """Z-Y-X Euler angles (roll, pitch, yaw) [rad] of a quaternion (w, x, y, z); normalizes first."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError("quaternion has zero or non-finite norm")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@dataclass(frozen=True)
class NedSample:
    """One vehicle observation in MAVLink frames.

    Attributes: position ``pos_ned`` [m], velocity ``vel_ned`` [m/s] (LOCAL_POSITION_NED);
    ``roll, pitch, yaw`` [rad] and body rates ``p, q, r`` [rad/s] of FRD in NED (ATTITUDE).
    """

    pos_ned: tuple[float, float, float]
    vel_ned: tuple[float, float, float]
    roll: float
    pitch: float
    yaw: float
    p: float
    q: float
    r: float


def model_state_from_ned(s: NedSample) -> np.ndarray:
    """The 12-element thesis state (Eq. 3.38, NWU/FLU) from a MAVLink observation."""
    x, y, z = ned_to_model_vec(s.pos_ned)
    xd, yd, zd = ned_to_model_vec(s.vel_ned)
    phi, theta, psi = euler_ned_to_model(s.roll, s.pitch, s.yaw)
    pm, qm, rm = frd_to_model_body((s.p, s.q, s.r))
    phid, thetad, psid = euler_rates_from_body_rates(phi, theta, pm, qm, rm)
    return np.array([x, xd, y, yd, z, zd, phi, phid, theta, thetad, psi, psid], dtype=float)


def ned_from_model_state(state: np.ndarray) -> NedSample:
    """A MAVLink observation from a 12-element thesis state (inverse of :func:`model_state_from_ned`)."""
    st = [float(v) for v in state]
    phi, theta, psi = st[PHI], st[THETA], st[PSI]
    pm, qm, rm = body_rates_from_euler_rates(phi, theta, st[PHID], st[THETAD], st[PSID])
    roll, pitch, yaw = euler_model_to_ned(phi, theta, psi)
    p, q, r = model_to_frd_body((pm, qm, rm))
    return NedSample(
        pos_ned=model_to_ned_vec((st[X], st[Y], st[Z])),
        vel_ned=model_to_ned_vec((st[XD], st[YD], st[ZD])),
        roll=roll,
        pitch=pitch,
        yaw=yaw,
        p=p,
        q=q,
        r=r,
    )


def torques_model_to_frd(u2: float, u3: float, u4: float) -> tuple[float, float, float]:
    """Thesis torques U2, U3, U4 [N·m] (about FLU x, y, z) → FRD roll, pitch, yaw torques [N·m]."""
    return model_to_frd_body((u2, u3, u4))


def attitude_model_to_ned_quat(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """Desired model attitude [rad] → MAVLink SET_ATTITUDE_TARGET quaternion (w, x, y, z), FRD in NED."""
    return quat_from_euler(*euler_model_to_ned(phi, theta, psi))
