"""The one place in ``sim_vehicle`` that converts between the model frame and MAVLink frames.

Model frame (physics, Eq. 3.39): world NWU (x north, y west, z up), body FLU; Z-Y-X Euler angles
(φ, θ, ψ) with R·e3 = (cφ sθ cψ + sφ sψ, cφ sθ sψ − sφ cψ, cφ cθ) (Eq. 3.16/3.20).
MAVLink: world local NED, body FRD, Euler angles (roll, pitch, yaw) of FRD in NED and the quaternion
(w, x, y, z) rotating FRD body vectors into NED.  The two differ by T = diag(1, −1, −1) on world and
body axes::

    x_N = x,  y_E = −y,  z_D = −z            (positions, velocities, accelerations)
    roll = φ, pitch = −θ, yaw = −ψ            (Euler angles and their rates)
    (p, q, r)_FRD = (p, −q, −r)_FLU           (body rates, body torques)

These are the same conventions as ``quadlink/frames.py`` on the companion-computer side (the two
processes share only the wire, so each converts at its own boundary; both are property-tested).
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


def ned_from_model_vec(v: tuple[float, float, float]) -> tuple[float, float, float]:
    """World vector NWU → NED (positions [m], velocities [m/s], accelerations [m/s²])."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def model_from_ned_vec(v: tuple[float, float, float]) -> tuple[float, float, float]:
    """World vector NED → NWU (the reflection is its own inverse)."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def frd_from_flu(v: tuple[float, float, float]) -> tuple[float, float, float]:
    """Body vector FLU → FRD (rates [rad/s], torques [N·m])."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def flu_from_frd(v: tuple[float, float, float]) -> tuple[float, float, float]:
    """Body vector FRD → FLU."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def ned_euler_from_model(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Model Euler angles [rad] → MAVLink roll, pitch, yaw [rad] in canonical ranges.

    roll = φ, pitch = −θ, yaw = −ψ wrapped to [−π, π).  The physics integrates the angles
    without wrapping; after a flip (|φ| > π or |θ| > π/2) the same rotation is re-expressed with
    roll ∈ [−π, π], pitch ∈ [−π/2, π/2] through the quaternion.
    """
    roll, pitch, yaw = phi, -theta, -psi
    if abs(roll) > math.pi or abs(pitch) > 0.5 * math.pi:
        roll, pitch, yaw = euler_from_quat(quat_from_euler(roll, pitch, yaw))
    return (roll, pitch, wrap_pi(yaw))


def model_euler_from_ned(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """MAVLink roll, pitch, yaw [rad] → model φ, θ, ψ [rad]."""
    return (roll, -pitch, -yaw)


def body_rates_from_euler_rates(
    phi: float, theta: float, phid: float, thetad: float, psid: float
) -> tuple[float, float, float]:
    """Body rates (p, q, r) [rad/s] from Euler-angle rates: inverse of T in Eq. 3.3/3.4.

    Holds in either frame pair (model FLU/NWU, or FRD/NED with the NED angles).
    """
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (
        phid - sth * psid,
        cph * thetad + sph * cth * psid,
        -sph * thetad + cph * cth * psid,
    )


def euler_rates_from_body_rates(
    phi: float, theta: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """Euler-angle rates [rad/s] from body rates (Eq. 3.3, 3.4); |cos θ| clamped to ≥ 1e-6."""
    cth = math.cos(theta)
    if abs(cth) < 1e-6:
        cth = math.copysign(1e-6, cth)
    sph, cph = math.sin(phi), math.cos(phi)
    tth = math.sin(theta) / cth
    return (p + sph * tth * q + cph * tth * r, cph * q - sph * r, (sph * q + cph * r) / cth)


def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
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


def euler_from_quat(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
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


def rotate_by_quat(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> np.ndarray:
    """Rotate vector ``v`` by unit quaternion ``q`` (w, x, y, z): q ⊗ v ⊗ q*."""
    w, x, y, z = q
    u = np.array([x, y, z])
    vv = np.asarray(v, dtype=float)
    return vv + 2.0 * np.cross(u, np.cross(u, vv) + w * vv)


@dataclass(frozen=True)
class NedTelemetry:
    """The vehicle state in MAVLink frames.

    pos_ned [m], vel_ned [m/s] (LOCAL_POSITION_NED); roll, pitch, yaw [rad] and body rates
    rollspeed, pitchspeed, yawspeed [rad/s] of FRD in NED (ATTITUDE); quat (w, x, y, z)
    (ATTITUDE_QUATERNION).
    """

    pos_ned: tuple[float, float, float]
    vel_ned: tuple[float, float, float]
    roll: float
    pitch: float
    yaw: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    quat: tuple[float, float, float, float]


def telemetry_from_state(state: np.ndarray) -> NedTelemetry:
    """MAVLink-frame telemetry from a 12-element model state (thesis order)."""
    s = [float(v) for v in state]
    phi, theta, psi = s[PHI], s[THETA], s[PSI]
    p, q, r = frd_from_flu(body_rates_from_euler_rates(phi, theta, s[PHID], s[THETAD], s[PSID]))
    roll, pitch, yaw = ned_euler_from_model(phi, theta, psi)
    return NedTelemetry(
        pos_ned=ned_from_model_vec((s[X], s[Y], s[Z])),
        vel_ned=ned_from_model_vec((s[XD], s[YD], s[ZD])),
        roll=roll,
        pitch=pitch,
        yaw=yaw,
        rollspeed=p,
        pitchspeed=q,
        yawspeed=r,
        quat=quat_from_euler(roll, pitch, yaw),
    )


def state_from_telemetry(tm: NedTelemetry) -> np.ndarray:
    """The inverse of :func:`telemetry_from_state` (yaw comes back wrapped to [−π, π))."""
    x, y, z = model_from_ned_vec(tm.pos_ned)
    xd, yd, zd = model_from_ned_vec(tm.vel_ned)
    phi, theta, psi = model_euler_from_ned(tm.roll, tm.pitch, tm.yaw)
    p, q, r = flu_from_frd((tm.rollspeed, tm.pitchspeed, tm.yawspeed))
    phid, thetad, psid = euler_rates_from_body_rates(phi, theta, p, q, r)
    return np.array([x, xd, y, yd, z, zd, phi, phid, theta, thetad, psi, psid])


def model_torques_from_frd(tau_x: float, tau_y: float, tau_z: float) -> tuple[float, float, float]:
    """FRD roll, pitch, yaw torques [N·m] → thesis U2, U3, U4 [N·m] (about FLU x, y, z)."""
    return flu_from_frd((tau_x, tau_y, tau_z))


def model_attitude_from_ned_quat(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """A MAVLink attitude quaternion (FRD in NED, w, x, y, z) → model φ, θ, ψ [rad]."""
    return model_euler_from_ned(*euler_from_quat(q))
