"""The vehicle's physics, stated plainly: the specification the compiled kernel is checked against.

Nothing in the product runs this module.  :mod:`sim_vehicle.dynamics` integrates the same model in
one compiled numba kernel, written for speed; this file writes it for a reader, one line per
equation, in plain numpy, and ``tests/test_vehicle_physics_spec.py`` checks (hypothesis: random
states, inputs, parameters, disturbance and wind settings) that the kernel's derivative and one
kernel step equal :func:`derivatives` and :func:`step` to round-off.

Frames and state: model frame, NWU world (z up), FLU body, Z-Y-X Euler angles.  The state x has 16
entries: the thesis's 12 (Eq. 3.38, ``[x, ẋ, y, ẏ, z, ż, φ, φ̇, θ, θ̇, ψ, ψ̇]``, m, m/s, rad, rad/s
Euler-angle rates) followed by the four rotor speeds W1..W4 [rad/s].

What the model contains (docs/vehicle.md "Physics"; every addition to the thesis is listed in
docs/thesis.md, "Vehicle"):

* Eq. 3.39 with the true parameters (mass·mass_scale, inertia·inertia_scale);
* the matched lumped disturbance Δ of Eq. 4.17–4.22 (profile of :mod:`sim_vehicle.disturbance`);
* linear drag against the air velocity when some wind source is on;
* the rotor model: Ω_r = −W1 + W2 − W3 + W4 (Eq. 3.24/3.25) in the gyroscopic terms; with a motor
  lag τ > 0 the speeds follow Ẇ_i = (W_cmd,i − W_i)/τ and U = A·W² (Eq. 3.19/3.23);
* wind: the Dryden filters, 1-cosine gusts and the mean wind, updated at step starts and held;
* the ground plane z = 0 (rest, touchdown, landing gear).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sim_vehicle import disturbance as dist
from sim_vehicle.frames import PHI, PHID, PSI, PSID, THETA, THETAD, XD, YD, ZD, X, Y, Z  # Eq. 3.38
from sim_vehicle.params import VehicleParams

#: Net upward acceleration [m/s²] up to which a vehicle on the ground rests (the kernel's value).
GROUND_EPS = 1e-9

#: The rotor speeds W1..W4 follow the 12 states of Eq. 3.38.
ROTORS = slice(12, 16)


# ---- rotors ------------------------------------------------------------------------------------


def thrust_and_torques(w: np.ndarray, p: VehicleParams) -> np.ndarray:
    """U1..U4 [N, N·m] produced by rotor speeds W1..W4 [rad/s], X layout."""
    f = p.b * w**2  # rotor thrusts F_i = b Ω_i² (Eq. 3.6)
    m = p.d * w**2  # rotor drag torques M_i = d Ω_i² (Eq. 3.23)
    u1 = f[0] + f[1] + f[2] + f[3]  # Eq. 3.19
    u2 = p.l / math.sqrt(2.0) * (-f[0] + f[1] + f[2] - f[3])  # Eq. 3.23, τx
    u3 = p.l / math.sqrt(2.0) * (f[0] + f[1] - f[2] - f[3])  # Eq. 3.23, τy
    u4 = -m[0] + m[1] - m[2] + m[3]  # Eq. 3.23, τz
    return np.array([u1, u2, u3, u4])


def rotor_speed_sum(w: np.ndarray) -> float:
    """Ω_r = −W1 + W2 − W3 + W4 [rad/s], the net rotor speed of the gyroscopic terms (Eq. 3.24/3.25)."""
    return float(-w[0] + w[1] - w[2] + w[3])


def motor_lag(p: VehicleParams) -> float:
    """The motor time constant τ [s] in force: 0 (no lag) with ideal actuators or motor_tau = 0."""
    return 0.0 if p.ideal_actuators else p.motor_tau


# ---- disturbances ------------------------------------------------------------------------------


def lumped_disturbance(t: float, coef: np.ndarray | None) -> np.ndarray:
    """Δ(t) (6,) for x, y, z [m/s²] and φ, θ, ψ [rad/s²], the matched terms of Eq. 4.17–4.22.

    Per channel i (rows of :func:`sim_vehicle.disturbance.lumped_coefficients`):
    Δ_i(t) = β_i (1 − e^{−t/τ_b}) + Σ_k a_ik sin(ω_ik t + ϕ_ik).  ``None`` → no disturbance.
    """
    if coef is None:
        return np.zeros(6)
    delta = coef[:, dist.LUMPED_BIAS] * (1.0 - math.exp(-t / dist.LUMPED_BIAS_TAU))
    for k in range(len(dist.LUMPED_WEIGHTS)):
        col = dist.LUMPED_STRIDE * k
        amp = coef[:, dist.LUMPED_AMP + col]
        omega = coef[:, dist.LUMPED_OMEGA + col]
        phase = coef[:, dist.LUMPED_PHASE + col]
        delta = delta + amp * np.sin(omega * t + phase)
    return delta


def drag_acceleration(v: np.ndarray, v_wind: np.ndarray | None, p: VehicleParams) -> np.ndarray:
    """Linear drag c (v_w − v)/m [m/s², NWU] of the airframe against the air velocity; zero (no
    drag at all, Eq. 3.39 exactly) when no wind source is on (``v_wind is None``)."""
    if v_wind is None:
        return np.zeros(3)
    return p.drag_coeff * (np.asarray(v_wind) - v) / p.true_mass


def wind_update(
    xw: np.ndarray, coef: np.ndarray, noise: np.ndarray, gusts: np.ndarray, t: float, mean: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One turbulence/gust update at time t [s]: (new filter state (5,), air velocity v_w (3,) NWU).

    xw = [x_u, x_v1, x_v2, x_w1, x_w2] filter states, coef the :func:`dryden_coefficients` vector,
    noise (5,) unit white noise, gusts (k, 5) rows [t_start, D, a_x, a_y, a_z], mean the mean wind.
    The filters are exact discretisations (docs/vehicle.md "Disturbances"); turbulence axes u
    along the mean flow, v to its left, w up, rotated to NWU by the heading χ.
    """
    xw = np.array(xw, dtype=float)
    turb = np.zeros(3)
    if coef[dist.TURB_ON] > 0.0:
        xw[0] = coef[dist.TURB_U_PHI] * xw[0] + coef[dist.TURB_U_NOISE] * noise[0]  # AR(1), H_u
        xw[1:3], tv = _second_order(xw[1:3], coef[dist.TURB_V : dist.TURB_V + dist.SO_LEN], noise[1:3])
        xw[3:5], tw = _second_order(xw[3:5], coef[dist.TURB_W : dist.TURB_W + dist.SO_LEN], noise[3:5])
        tu = coef[dist.TURB_U_SIGMA] * xw[0]
        c, s = coef[dist.TURB_COS], coef[dist.TURB_SIN]
        turb = np.array([tu * c - tv * s, tu * s + tv * c, tw])
    for t0, duration, ax, ay, az in gusts:  # 1-cosine gusts
        age = t - t0
        if 0.0 <= age <= duration:
            turb = turb + 0.5 * (1.0 - math.cos(2.0 * math.pi * age / duration)) * np.array([ax, ay, az])
    return xw, np.asarray(mean, dtype=float) + turb


def _second_order(x: np.ndarray, c: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, float]:
    """x ← Φ x + L n, output c1 x1 + c2 x2 (H_v, H_w of MIL-F-8785C, discretised exactly)."""
    phi = np.array([[c[dist.SO_F00], c[dist.SO_F01]], [c[dist.SO_F10], c[dist.SO_F11]]])
    chol = np.array([[c[dist.SO_L11], 0.0], [c[dist.SO_L21], c[dist.SO_L22]]])
    x = phi @ x + chol @ n
    return x, float(c[dist.SO_C1] * x[0] + c[dist.SO_C2] * x[1])


# ---- the equations of motion -------------------------------------------------------------------


def derivatives(
    t: float,
    x: np.ndarray,
    u: np.ndarray,
    p: VehicleParams,
    *,
    w_cmd: np.ndarray | None = None,
    lumped: np.ndarray | None = None,
    wind: np.ndarray | None = None,
) -> np.ndarray:
    """ẋ (16,) at time t [s] for state x (16,) (module doc).

    u: U1..U4 [N, N·m] applied (the mixer's output), used when there is no motor lag; with a lag
    U = A·W² of the rotor states and w_cmd (4,) [rad/s] is the speed the rotors follow.
    lumped: the lumped profile rows (None = no Δ); wind: air velocity v_w [m/s, NWU] held over the
    step (None = no wind source on, hence no drag).
    """
    tau = motor_lag(p)
    w = x[ROTORS]
    if tau > 0.0:
        u = thrust_and_torques(w, p)  # U follows the lagged rotor speeds (Eq. 3.19/3.23)
    u1, u2, u3, u4 = u
    omega = rotor_speed_sum(w)  # Ω_r (Eq. 3.24/3.25)
    m = p.true_mass
    ix, iy, iz = p.true_inertia
    ir, g = p.Ir, p.g
    phi, theta, psi = x[PHI], x[THETA], x[PSI]
    phid, thetad, psid = x[PHID], x[THETAD], x[PSID]
    delta = lumped_disturbance(t, lumped)  # Δx … Δψ (Eq. 4.17–4.22)
    drag = drag_acceleration(x[[XD, YD, ZD]], wind, p)
    c, s = math.cos, math.sin

    xdot = np.zeros(16)
    xdot[X] = x[XD]  # Eq. 3.39, ẋ1 = x2
    xdot[XD] = (c(phi) * s(theta) * c(psi) + s(phi) * s(psi)) * u1 / m + delta[0] + drag[0]  # ẋ2
    xdot[Y] = x[YD]  # ẋ3 = x4
    xdot[YD] = (c(phi) * s(theta) * s(psi) - s(phi) * c(psi)) * u1 / m + delta[1] + drag[1]  # ẋ4
    xdot[Z] = x[ZD]  # ẋ5 = x6
    xdot[ZD] = -g + c(phi) * c(theta) * u1 / m + delta[2] + drag[2]  # ẋ6
    xdot[PHI] = phid  # ẋ7 = x8
    xdot[PHID] = thetad * psid * (iy - iz) / ix - ir / ix * thetad * omega + u2 / ix + delta[3]  # ẋ8
    xdot[THETA] = thetad  # ẋ9 = x10
    xdot[THETAD] = phid * psid * (iz - ix) / iy - ir / iy * phid * omega + u3 / iy + delta[4]  # ẋ10
    xdot[PSI] = psid  # ẋ11 = x12
    xdot[PSID] = phid * thetad * (ix - iy) / iz + u4 / iz + delta[5]  # ẋ12
    if tau > 0.0:
        xdot[ROTORS] = (np.asarray(w_cmd) - w) / tau  # first-order motor lag
    return xdot


# ---- the ground --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ground:
    """What the ground model remembers between steps.

    broken: a touchdown beyond the landing gear happened (a resting vehicle is then no longer
    levelled, until the vehicle is reset: a broken gear does not mend);
    air_cos: the smallest cos(tilt) since the vehicle last rested (for the flip report).
    """

    broken: bool = False
    air_cos: float = 1.0


@dataclass(frozen=True)
class Touchdown:
    """One arrival on the ground (sim_vehicle.dynamics.Contact without the bookkeeping)."""

    vertical_speed: float
    horizontal_speed: float
    tilt: float
    max_tilt: float
    hard: bool


def cos_tilt(x: np.ndarray) -> float:
    """cos of the angle between the thrust axis and world up: the z component of R·e3 (Eq. 3.16)."""
    return math.cos(float(x[PHI])) * math.cos(float(x[THETA]))


def _acos(c: float) -> float:
    return math.acos(min(max(c, -1.0), 1.0))


def rests(x: np.ndarray, xdot: np.ndarray) -> bool:
    """The ground holds the vehicle: on (or below) z = 0 and the net vertical acceleration ≤ 0."""
    return bool(x[Z] <= 0.0 and xdot[ZD] <= GROUND_EPS)


def settle(x: np.ndarray, xdot: np.ndarray, ground: Ground) -> tuple[np.ndarray, np.ndarray, bool, Ground]:
    """At a step start: a resting vehicle is put on the plane, stopped, and levelled by the gear
    (yaw kept) unless a touchdown was hard (``ground.broken``); its rigid-body state then does not move during
    the step (ẋ[:12] = 0; the motor lag still runs).  Returns (x, ẋ, rests, ground)."""
    if not rests(x, xdot):
        return x, xdot, False, replace(ground, air_cos=min(ground.air_cos, cos_tilt(x)))
    x = x.copy()
    x[Z] = 0.0
    x[[XD, YD, ZD, PHID, THETAD, PSID]] = 0.0
    if not ground.broken:
        x[[PHI, THETA]] = 0.0
    xdot = xdot.copy()
    xdot[:12] = 0.0
    return x, xdot, True, replace(ground, air_cos=cos_tilt(x))


def touchdown(x: np.ndarray, ground: Ground, p: VehicleParams) -> tuple[np.ndarray, Touchdown, Ground]:
    """At a step end below the plane: the impact as it was, then z = 0 and a downward ż = 0.

    Hard when faster than gear_max_speed or more tilted than gear_max_tilt.
    """
    vz = max(-float(x[ZD]), 0.0)
    tilt = _acos(cos_tilt(x))
    hard = vz > p.gear_max_speed or tilt > p.gear_max_tilt
    report = Touchdown(vz, math.hypot(x[XD], x[YD]), tilt, max(_acos(ground.air_cos), tilt), hard)
    x = x.copy()
    x[Z] = 0.0
    x[ZD] = max(x[ZD], 0.0)
    return x, report, replace(ground, broken=ground.broken or hard)


# ---- one integration step ----------------------------------------------------------------------


def step(
    t: float,
    x: np.ndarray,
    u: np.ndarray,
    p: VehicleParams,
    dt: float,
    ground: Ground = Ground(),
    *,
    w_cmd: np.ndarray | None = None,
    lumped: np.ndarray | None = None,
    wind: np.ndarray | None = None,
) -> tuple[np.ndarray, Ground, Touchdown | None, bool]:
    """One classic RK4 step of :func:`derivatives` from t to t + dt with the ground.

    Without a motor lag the rotor speeds are w_cmd (the mixer's) throughout.  U, w_cmd and the air
    velocity are held over the step (zero-order hold); Δ is evaluated at each stage time.
    Returns (x(t + dt), ground, touchdown or None, whether the ground held the vehicle this step).
    """
    x = np.array(x, dtype=float)
    if motor_lag(p) == 0.0 and w_cmd is not None:
        x[ROTORS] = w_cmd

    def f(ts: float, xs: np.ndarray) -> np.ndarray:
        return derivatives(ts, xs, u, p, w_cmd=w_cmd, lumped=lumped, wind=wind)

    def frozen(k: np.ndarray) -> np.ndarray:
        if held:
            k = k.copy()
            k[:12] = 0.0
        return k

    x, k1, held, ground = settle(x, f(t, x), ground)
    k2 = frozen(f(t + dt / 2, x + dt / 2 * k1))
    k3 = frozen(f(t + dt / 2, x + dt / 2 * k2))
    k4 = frozen(f(t + dt, x + dt * k3))
    x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    report = None
    if x[Z] < 0.0:
        x, report, ground = touchdown(x, ground, p)
    return x, ground, report, held
