"""Frame conversions between the thesis's model frame and MAVLink's frames (the one place that does them).

This module exists twice, as ``quadlink/frames.py`` (companion side) and ``sim_vehicle/frames.py``
(vehicle side): the two processes share nothing but the wire, so each converts at its own
boundary, as PX4 and a companion computer do.  The two files are identical (the test
``tests/test_frames.py`` checks that, and checks the conversions against
``scipy.spatial.transform.Rotation``), so they cannot drift apart.

MAVLink frames (what crosses the wire):
  * world: local NED (x north, y east, z down), metres;
  * body: FRD (x forward, y right, z down);
  * attitude: Z-Y-X Euler angles (roll, pitch, yaw) of BODY_FRD relative to LOCAL_NED, or the
    quaternion (w, x, y, z) that rotates FRD body vectors into NED (ATTITUDE_QUATERNION,
    SET_ATTITUDE_TARGET).

Thesis model frame (Eq. 3.39, z up): world **NWU** (x north, y west, z up), body **FLU** (x forward,
y left, z up), Z-Y-X Euler angles (φ, θ, ψ), so that R·e3 = (cφ sθ cψ + sφ sψ, cφ sθ sψ − sφ cψ,
cφ cθ) (Eq. 3.16/3.20) holds verbatim.  The two frames differ by the rotation Rx(π) =
diag(1, −1, −1) applied to both the world and the body axes (a proper rotation, det = +1), which
gives::

    x_m = x_N,   y_m = −y_E,   z_m = −z_D          (positions, velocities, accelerations)
    φ = roll,    θ = −pitch,   ψ = −yaw            (Euler angles, and their rates)
    p_m = p,     q_m = −q,     r_m = −r            (body rates, body torques)

Model state vector, thesis order (Eq. 3.38)::

    [x, ẋ, y, ẏ, z, ż, φ, φ̇, θ, θ̇, ψ, ψ̇]

The thesis's state holds Euler-angle *rates*, MAVLink's ATTITUDE carries body rates; Eq. 3.3/3.4
(Euler rates = T(φ, θ) · body rates) converts them.  Nothing else flips a sign between the frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

#: Indices into the 12-element model state (Eq. 3.38).
X, XD, Y, YD, Z, ZD, PHI, PHID, THETA, THETAD, PSI, PSID = range(12)

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
_Angle = TypeVar("_Angle", float, np.ndarray)


def wrap_pi(angle: _Angle) -> _Angle:
    """Wrap an angle [rad] into [−π, π) (a float, or elementwise on a numpy array)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def ned_from_model(v: Vec3) -> Vec3:
    """World vector NWU → NED (positions [m], velocities [m/s], accelerations [m/s²])."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def model_from_ned(v: Vec3) -> Vec3:
    """World vector NED → NWU (Rx(π) is its own inverse)."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def frd_from_flu(v: Vec3) -> Vec3:
    """Body vector FLU → FRD (body rates [rad/s], torques [N·m]); the model's U2, U3, U4 → FRD torques."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def flu_from_frd(v: Vec3) -> Vec3:
    """Body vector FRD → FLU (body rates, torques)."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """Quaternion (w, x, y, z) of the Z-Y-X rotation Rz(yaw)·Ry(pitch)·Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Quat) -> Vec3:
    """Z-Y-X Euler angles (roll, pitch, yaw) [rad] of a quaternion (w, x, y, z), normalised first.

    Raises ValueError for a zero or non-finite quaternion.
    """
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError("quaternion has zero or non-finite norm")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rotate_by_quat(q: Quat, v: Vec3) -> np.ndarray:
    """Rotate vector ``v`` by unit quaternion ``q`` (w, x, y, z): q ⊗ v ⊗ q*."""
    w, x, y, z = q
    u = np.array([x, y, z], dtype=float)
    vv = np.asarray(v, dtype=float)
    return vv + 2.0 * np.cross(u, np.cross(u, vv) + w * vv)


def ned_euler_from_model(phi: float, theta: float, psi: float) -> Vec3:
    """Model Euler angles (φ, θ, ψ) [rad] → MAVLink (roll, pitch, yaw) [rad] in canonical ranges.

    roll = φ, pitch = −θ, yaw = −ψ wrapped to [−π, π).  Angles that are integrated without wrapping
    (after a flip, |φ| > π or |θ| > π/2) are re-expressed as the same rotation with roll ∈ [−π, π],
    pitch ∈ [−π/2, π/2] through the quaternion.
    """
    roll, pitch, yaw = phi, -theta, -psi
    if abs(roll) > math.pi or abs(pitch) > 0.5 * math.pi:
        roll, pitch, yaw = euler_from_quat(quat_from_euler(roll, pitch, yaw))
    return (roll, pitch, wrap_pi(yaw))


def model_euler_from_ned(roll: float, pitch: float, yaw: float) -> Vec3:
    """MAVLink roll, pitch, yaw [rad] → model φ, θ, ψ [rad] (no wrapping)."""
    return (roll, -pitch, -yaw)


def ned_quat_from_model(phi: float, theta: float, psi: float) -> Quat:
    """Model attitude (φ, θ, ψ) [rad] → quaternion (w, x, y, z) rotating FRD into NED."""
    return quat_from_euler(*ned_euler_from_model(phi, theta, psi))


def model_euler_from_ned_quat(q: Quat) -> Vec3:
    """A MAVLink attitude quaternion (FRD in NED, w, x, y, z) → model φ, θ, ψ [rad]."""
    return model_euler_from_ned(*euler_from_quat(q))


def body_rates_from_euler_rates(phi: float, theta: float, phid: float, thetad: float, psid: float) -> Vec3:
    """Body rates (p, q, r) [rad/s] from Euler-angle rates: the inverse of T in Eq. 3.3/3.4.

    Holds in either frame pair (model angles with FLU rates, or NED angles with FRD rates).
    """
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (
        phid - sth * psid,
        cph * thetad + sph * cth * psid,
        -sph * thetad + cph * cth * psid,
    )


def euler_rates_from_body_rates(phi: float, theta: float, p: float, q: float, r: float) -> Vec3:
    """Euler-angle rates [rad/s] from body rates (Eq. 3.3, 3.4); |cos θ| is clamped to ≥ 1e-6."""
    cth = math.cos(theta)
    if abs(cth) < 1e-6:
        cth = math.copysign(1e-6, cth)
    sph, cph = math.sin(phi), math.cos(phi)
    tth = math.sin(theta) / cth
    return (p + sph * tth * q + cph * tth * r, cph * q - sph * r, (sph * q + cph * r) / cth)


@dataclass(frozen=True)
class NedState:
    """A vehicle state in MAVLink frames.

    pos [m], vel [m/s]: LOCAL_POSITION_NED; roll, pitch, yaw [rad]: FRD in NED (ATTITUDE);
    p, q, r [rad/s]: FRD body rates (ATTITUDE rollspeed, pitchspeed, yawspeed).
    """

    pos: Vec3
    vel: Vec3
    roll: float
    pitch: float
    yaw: float
    p: float
    q: float
    r: float

    def quaternion(self) -> Quat:
        """(w, x, y, z) of the attitude (ATTITUDE_QUATERNION)."""
        return quat_from_euler(self.roll, self.pitch, self.yaw)


def ned_state_from_model(state: np.ndarray) -> NedState:
    """MAVLink-frame state from a 12-element model state (thesis order); yaw wrapped to [−π, π)."""
    s = state.tolist() if isinstance(state, np.ndarray) else [float(v) for v in state]
    phi, theta, psi = s[PHI], s[THETA], s[PSI]
    p, q, r = frd_from_flu(body_rates_from_euler_rates(phi, theta, s[PHID], s[THETAD], s[PSID]))
    roll, pitch, yaw = ned_euler_from_model(phi, theta, psi)
    return NedState(
        pos=ned_from_model((s[X], s[Y], s[Z])),
        vel=ned_from_model((s[XD], s[YD], s[ZD])),
        roll=roll,
        pitch=pitch,
        yaw=yaw,
        p=p,
        q=q,
        r=r,
    )


def model_state_from_ned(ned: NedState) -> np.ndarray:
    """The 12-element model state (Eq. 3.38, NWU/FLU) from a MAVLink-frame state.

    Inverse of :func:`ned_state_from_model` up to the canonical range of the angles.
    """
    x, y, z = model_from_ned(ned.pos)
    xd, yd, zd = model_from_ned(ned.vel)
    phi, theta, psi = model_euler_from_ned(ned.roll, ned.pitch, ned.yaw)
    pm, qm, rm = flu_from_frd((ned.p, ned.q, ned.r))
    phid, thetad, psid = euler_rates_from_body_rates(phi, theta, pm, qm, rm)
    return np.array([x, xd, y, yd, z, zd, phi, phid, theta, thetad, psi, psid], dtype=float)
