"""The vehicle's own low-level controllers, as an autopilot runs them (no I/O, model frame NWU/FLU).

* :func:`attitude_torques` — the inner attitude / rate loop behind SET_ATTITUDE_TARGET, the position hold
  and LAND: a PD law on the Euler-angle error with Euler-rate feedforward, scaled by the nominal
  inertia so the gains are in 1/s² and 1/s:

      τ_i = I_i · (Kp · e_i + Kd · (η̇_d,i − η̇_i)),  e = wrap(η_d − η),  η = (φ, θ, ψ)

  With ωn = √Kp and ζ = Kd / (2√Kp) the default roll/pitch gains (144, 24) give ωn = 12 rad/s, ζ = 1;
  yaw (25, 10) gives ωn = 5 rad/s, ζ = 1.  On an axis whose angle is not commanded only the rate term
  acts (a rate loop).  It runs once per inner tick (1 ms of simulated time by default), far inside the
  stability limit of these bandwidths.
* :func:`climb_thrust` — the vertical channel alone: thrust for a commanded climb rate at the
  current tilt (ArduPilot reads SET_ATTITUDE_TARGET.thrust as a climb rate unless told otherwise).
* :func:`hold_command` — position hold (FAILSAFE_HOVER, STANDBY in the air) and LAND (vertical speed
  instead of height): PD accelerations turned into thrust and desired roll/pitch by inverting the
  translational rows of Eq. 3.39.

Both use the nominal airframe (what an autopilot knows), not the true, perturbed one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicle.frames import PHI, PHID, PSI, PSID, THETA, THETAD, XD, YD, ZD, X, Y, Z, wrap_pi


@dataclass(frozen=True)
class AttitudeGains:
    """Inner-loop gains: kp_* [1/s²] on the angle error, kd_* [1/s] on the rate error."""

    kp_rp: float = 144.0
    kd_rp: float = 24.0
    kp_y: float = 25.0
    kd_y: float = 10.0


@dataclass(frozen=True)
class HoldGains:
    """Position-hold gains [1/s², 1/s] and the tilt limit [rad]."""

    kp_xy: float = 1.2
    kd_xy: float = 2.2
    kp_z: float = 2.0
    kd_z: float = 3.0
    tilt_max: float = 0.35


def attitude_torques(
    state: np.ndarray,
    angles_d: tuple[float, float, float],
    rates_d: tuple[float, float, float],
    angle_used: tuple[bool, bool, bool],
    inertia: tuple[float, float, float],
    gains: AttitudeGains,
) -> tuple[float, float, float]:
    """Torques (U2, U3, U4) [N·m], model frame, that track ``angles_d`` (φ, θ, ψ) [rad].

    ``rates_d`` are Euler-rate feedforwards (φ̇, θ̇, ψ̇) [rad/s]; ``angle_used[i]`` False turns axis i
    into a pure rate loop.  ``state`` is the 12-vector of Eq. 3.38.
    """
    kp_rp, kd_rp = gains.kp_rp, gains.kd_rp
    acc_phi = kd_rp * (rates_d[0] - state[PHID])
    acc_theta = kd_rp * (rates_d[1] - state[THETAD])
    acc_psi = gains.kd_y * (rates_d[2] - state[PSID])
    if angle_used[0]:
        acc_phi += kp_rp * wrap_pi(angles_d[0] - state[PHI])
    if angle_used[1]:
        acc_theta += kp_rp * wrap_pi(angles_d[1] - state[THETA])
    if angle_used[2]:
        acc_psi += gains.kp_y * wrap_pi(angles_d[2] - state[PSI])
    return (inertia[0] * acc_phi, inertia[1] * acc_theta, inertia[2] * acc_psi)


def climb_thrust(state: np.ndarray, vz_d: float, mass: float, g: float, kd_z: float) -> float:
    """Thrust U1 [N] that tracks the vertical speed ``vz_d`` [m/s, model z up] at the current tilt.

    z̈_d = Kd_z (vz_d − ż) turned into thrust by inverting z̈ = cφ cθ U1/m − g (Eq. 3.39); the
    vertical acceleration is floored at −0.8 g and the tilt factor at cos = 0.1, as in
    :func:`hold_command` (ArduPilot's climb-rate reading of SET_ATTITUDE_TARGET.thrust).
    """
    gz = max(g + kd_z * (vz_d - state[ZD]), 0.2 * g)
    return mass * gz / max(math.cos(state[PHI]) * math.cos(state[THETA]), 0.1)


def hold_command(
    state: np.ndarray,
    pos_d: tuple[float, float, float],
    vz_d: float | None,
    mass: float,
    g: float,
    gains: HoldGains,
) -> tuple[float, float, float]:
    """Thrust U1 [N] and desired (φ_d, θ_d) [rad] that hold the model-frame position ``pos_d`` [m].

    If ``vz_d`` [m/s, model z up] is given the vertical channel tracks that speed instead of pos_d[2].
    Inverts ẍ = (cφ sθ cψ + sφ sψ) U1/m, ÿ = (cφ sθ sψ − sφ cψ) U1/m, z̈ = cφ cθ U1/m − g (Eq. 3.39).
    """
    ax = gains.kp_xy * (pos_d[0] - state[X]) - gains.kd_xy * state[XD]
    ay = gains.kp_xy * (pos_d[1] - state[Y]) - gains.kd_xy * state[YD]
    if vz_d is None:
        az = gains.kp_z * (pos_d[2] - state[Z]) - gains.kd_z * state[ZD]
    else:
        az = gains.kd_z * (vz_d - state[ZD])
    gz = max(g + az, 0.2 * g)
    psi = state[PSI]
    c, s = math.cos(psi), math.sin(psi)
    theta_d = math.atan2(ax * c + ay * s, gz)
    phi_d = math.atan2((ax * s - ay * c) * math.cos(theta_d), gz)
    lim = gains.tilt_max
    theta_d = min(max(theta_d, -lim), lim)
    phi_d = min(max(phi_d, -lim), lim)
    u1 = mass * gz / max(math.cos(phi_d) * math.cos(theta_d), 0.1)
    return u1, phi_d, theta_d
