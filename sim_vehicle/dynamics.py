"""Rigid-body quadrotor physics: Eq. 3.39 with rotor model, ground and disturbances, fixed-step RK4.

Frames: model frame, NWU world (z up), FLU body; state in thesis order (Eq. 3.38)
``[x, ẋ, y, ẏ, z, ż, φ, φ̇, θ, θ̇, ψ, ψ̇]`` (m, m/s, rad, rad/s, Euler-angle rates).

The model is stated line by line in :mod:`sim_vehicle.physics_spec` (plain numpy, the
specification); this module is its compiled form, and ``tests/test_vehicle_physics_spec.py``
checks that the two agree to round-off.  Accelerations integrated (Eq. 3.39 with the Δ terms of
Eq. 4.17-4.22 and wind drag)::

    ẍ = (cφ sθ cψ + sφ sψ) U1/m + Δx + c (v_wx − ẋ)/m
    ÿ = (cφ sθ sψ − sφ cψ) U1/m + Δy + c (v_wy − ẏ)/m
    z̈ = −g + cφ cθ U1/m        + Δz + c (v_wz − ż)/m
    φ̈ = θ̇ψ̇ (Iy − Iz)/Ix − (Ir/Ix) θ̇ Ω + U2/Ix + Δφ
    θ̈ = φ̇ψ̇ (Iz − Ix)/Iy − (Ir/Iy) φ̇ Ω + U3/Iy + Δθ
    ψ̈ = φ̇θ̇ (Ix − Iy)/Iz + U4/Iz + Δψ

with Ω = Ω_r = −W1 + W2 − W3 + W4 from the rotor speeds (Eq. 3.24/3.25) and the true parameters
(mass·mass_scale, inertia·inertia_scale).  With ``motor_tau > 0`` the rotor speeds are four more
RK4 states, Ẇ_i = (W_cmd,i − W_i)/τ, and U = A·W² follows them (A of Eq. 3.19/3.23).

Ground (z = 0 plane): at the start of every step, if z ≤ 0 and the net vertical acceleration is
≤ 0 (up to ``GROUND_EPS``) the vehicle *rests*: z = 0, all velocities and angular rates zero, and
the rigid-body states do not move during that step (rotor lag still evolves).  A step that ends
below the plane is a *touchdown*: the impact (vertical and horizontal speed, tilt, largest tilt in
the air) is recorded before z and a downward ż are clamped to 0.  A touchdown the landing gear
absorbs (vertical speed ≤ gear_max_speed and tilt ≤ gear_max_tilt) is settled level (roll and
pitch zeroed while resting, yaw kept); after a harder one the vehicle rests where and how it hit,
and no later touchdown is settled level until :meth:`Vehicle.reset` (the gear counts as broken).
What the autopilot reads: :attr:`Vehicle.contact`, :attr:`Vehicle.touchdowns` (docs/vehicle.md,
"Ground").

The N-step integration of one :meth:`Vehicle.step` call is one compiled function
(:func:`integrate`) built from small compiled helpers (numba inlines them); the interpreted
:class:`PythonVehicle` runs the same Python source (the benchmark's baseline).
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass

import numpy as np
from numba import njit

from sim_vehicle.disturbance import (
    LUMPED_AMP,
    LUMPED_BIAS,
    LUMPED_BIAS_TAU,
    LUMPED_OMEGA,
    LUMPED_PHASE,
    LUMPED_STRIDE,
    SO_C1,
    SO_C2,
    SO_F00,
    SO_F01,
    SO_F10,
    SO_F11,
    SO_L11,
    SO_L21,
    SO_L22,
    TURB_COEF_LEN,
    TURB_COS,
    TURB_ON,
    TURB_SIN,
    TURB_U_NOISE,
    TURB_U_PHI,
    TURB_U_SIGMA,
    TURB_V,
    TURB_W,
    WIND_AIR,
    WIND_XU,
    WIND_XV,
    WIND_XW,
    WindModel,
    lumped_coefficients,
)
from sim_vehicle.frames import PHI, PHID, PSI, PSID, THETA, THETAD, XD, YD, ZD, X, Y, Z  # Eq. 3.38
from sim_vehicle.mixer import Mixer, allocate
from sim_vehicle.params import ConfigError, SimConfig, VehicleParams

#: Net upward acceleration [m/s²] up to which a vehicle on the ground stays held (so that U1 = m·g
#: exactly, which may round to ±1e-15 m/s², does not creep off the ground).
GROUND_EPS = 1e-9

#: Kernel parameter vector (:func:`kernel_params`), entry names: g [m/s²]; 1/m [1/kg]; c/m
#: [1/s] (0 when no wind source is on); 1/Ix, 1/Iy, 1/Iz [1/(kg·m²)]; the Eq. 3.39 inertia ratios
#: (Iy − Iz)/Ix, (Iz − Ix)/Iy, (Ix − Iy)/Iz; Ir/Ix, Ir/Iy; 1/τ [1/s] (0 = no motor lag); dt [s];
#: physics steps per wind update; τ_b [s] of the lumped bias onset; the mean wind (3, m/s NWU);
#: wind on (1/0); gear_max_speed [m/s]; gear_max_tilt [rad].
(P_G, P_INV_MASS, P_DRAG_PER_MASS, P_INV_IX, P_INV_IY, P_INV_IZ, P_A_PHI, P_A_THETA, P_A_PSI) = range(9)
(P_IR_X, P_IR_Y, P_INV_TAU, P_DT, P_WIND_EVERY, P_BIAS_TAU) = range(9, 15)
P_WIND_MEAN = 15  # three entries
P_WIND_ON, P_GEAR_SPEED, P_GEAR_TILT = 18, 19, 20
P_LEN = 21

#: Kernel output vector (diagnostics at the end time of a call): external acceleration beyond
#: Eq. 3.39 (6: lumped Δ plus wind drag), air velocity (3), rest flag, ẋ (16), applied U (4).
OUT_DIST, OUT_WIND, OUT_HELD, OUT_DERIV, OUT_U = 0, 6, 9, 10, 26
OUT_LEN = 30

#: Ground-contact state kept between calls: touchdown count; the last touchdown's time [s],
#: vertical speed [m/s], horizontal speed [m/s], tilt [rad], largest tilt since the last rest
#: [rad], hard flag; the running min of cos(tilt) since the last rest; gear broken (a hard
#: touchdown happened since the reset: the vehicle is no longer settled level).
G_COUNT, G_T, G_VZ, G_VH, G_TILT, G_MAX_TILT, G_HARD, G_AIR_COS, G_BROKEN = range(9)
G_LEN = 9

#: One vehicle's kernel arrays in one buffer (:attr:`Vehicle._buf`, passed to :func:`advance` as a
#: single argument: each array argument costs a numba call ~0.3 µs): state + rotor speeds (16),
#: output (OUT_LEN), ground-contact state (G_LEN), parameters (P_LEN), commanded rotor speeds (4),
#: the mixer's U (4), Ω_max² [rad²/s²], ideal actuators (1/0).
B_Y, B_OUT, B_GND, B_PRM = 0, 16, 16 + OUT_LEN, 16 + OUT_LEN + G_LEN
B_W_CMD = B_PRM + P_LEN
B_U_MIX = B_W_CMD + 4
B_W2_MAX, B_IDEAL = B_U_MIX + 4, B_U_MIX + 5
B_LEN = B_U_MIX + 6


# ---- lumped disturbance Δ (Eq. 4.17-4.22; profile of sim_vehicle.disturbance) -------------------
# Δ_i(t) = β_i (1 − e^{−t/τ_b}) + Σ_k a_ik sin(ω_ik t + ϕ_ik).  The RK4 stage times of a call
# advance by dt/2, so sin(ω t + ϕ) and e^{−t/τ_b} are computed once at the call start and then
# advanced by exact rotations e^{iω dt/2} (computed once per profile: :func:`lumped_trig`) and
# factors e^{−dt/2τ_b}.


@njit(cache=True, inline="always")
def lumped_start(lump, t0, ph_s, ph_c):
    """sin, cos of every sinusoid's argument at t0 [s]."""
    for c in range(6):
        for k in range(ph_s.shape[1]):
            col = LUMPED_STRIDE * k
            arg = lump[c, LUMPED_OMEGA + col] * t0 + lump[c, LUMPED_PHASE + col]
            ph_s[c, k] = math.sin(arg)
            ph_c[c, k] = math.cos(arg)


@njit(cache=True)
def lumped_rotations(lump, dt, rot_s, rot_c):
    """sin, cos of every sinusoid's half-step advance ω·dt/2."""
    for c in range(6):
        for k in range(rot_s.shape[1]):
            rot_s[c, k] = math.sin(0.5 * dt * lump[c, LUMPED_OMEGA + LUMPED_STRIDE * k])
            rot_c[c, k] = math.cos(0.5 * dt * lump[c, LUMPED_OMEGA + LUMPED_STRIDE * k])


def lumped_trig(lump: np.ndarray, dt: float) -> np.ndarray:
    """The lumped sinusoids' trigonometry for :func:`integrate`, (4, 6, k): [0], [1] sin, cos of
    the arguments (the kernel's scratch), [2], [3] sin, cos of the half-step advance ω·dt/2."""
    trig = np.zeros((4, 6, (lump.shape[1] - 1) // LUMPED_STRIDE))
    lumped_rotations(lump, dt, trig[2], trig[3])
    return trig


@njit(cache=True, inline="always")
def lumped_half_step(ph_s, ph_c, rot_s, rot_c):
    """Advance every sinusoid's (sin, cos) by dt/2 (angle addition)."""
    for c in range(6):
        for k in range(ph_s.shape[1]):
            sk, ck = ph_s[c, k], ph_c[c, k]
            ph_s[c, k] = sk * rot_c[c, k] + ck * rot_s[c, k]
            ph_c[c, k] = ck * rot_c[c, k] - sk * rot_s[c, k]


@njit(cache=True, inline="always")
def lumped_value(lump, onset, ph_s, delta):
    """Δ (6,) into ``delta`` from the sines ``ph_s`` and onset = e^{−t/τ_b}."""
    for c in range(6):
        v = lump[c, LUMPED_BIAS] * (1.0 - onset)
        for k in range(ph_s.shape[1]):
            v += lump[c, LUMPED_AMP + LUMPED_STRIDE * k] * ph_s[c, k]
        delta[c] = v


# ---- wind: Dryden turbulence, gusts, mean wind; updated at step starts and held ----------------


@njit(cache=True, inline="always")
def _second_order_step(xw, j, coef, block, n1, n2):
    """One exact step of a second-order Dryden filter (states xw[j], xw[j+1]): x ← Φ x + L n."""
    a1, a2 = xw[j], xw[j + 1]
    xw[j] = coef[block + SO_F00] * a1 + coef[block + SO_F01] * a2 + coef[block + SO_L11] * n1
    xw[j + 1] = (
        coef[block + SO_F10] * a1
        + coef[block + SO_F11] * a2
        + coef[block + SO_L21] * n1
        + coef[block + SO_L22] * n2
    )


@njit(cache=True, inline="always")
def wind_update(xw, coef, noise, row, gusts, t, prm):
    """Air velocity at time t [s] into xw[WIND_AIR:+3] (mean + turbulence + gusts); the filters use
    noise[row]; returns the next unused noise row."""
    tx = 0.0
    ty = 0.0
    tz = 0.0
    if coef[TURB_ON] > 0.0:
        xw[WIND_XU] = coef[TURB_U_PHI] * xw[WIND_XU] + coef[TURB_U_NOISE] * noise[row, 0]
        _second_order_step(xw, WIND_XV, coef, TURB_V, noise[row, 1], noise[row, 2])
        _second_order_step(xw, WIND_XW, coef, TURB_W, noise[row, 3], noise[row, 4])
        row += 1
        tu = coef[TURB_U_SIGMA] * xw[WIND_XU]
        tv = coef[TURB_V + SO_C1] * xw[WIND_XV] + coef[TURB_V + SO_C2] * xw[WIND_XV + 1]
        tz = coef[TURB_W + SO_C1] * xw[WIND_XW] + coef[TURB_W + SO_C2] * xw[WIND_XW + 1]
        tx = tu * coef[TURB_COS] - tv * coef[TURB_SIN]  # turbulence axes → NWU
        ty = tu * coef[TURB_SIN] + tv * coef[TURB_COS]
    for gi in range(gusts.shape[0]):  # rows [t_start, D, a_x, a_y, a_z]: 1-cosine pulses
        age = t - gusts[gi, 0]
        if 0.0 <= age <= gusts[gi, 1]:
            f = 0.5 * (1.0 - math.cos(2.0 * math.pi * age / gusts[gi, 1]))
            tx += f * gusts[gi, 2]
            ty += f * gusts[gi, 3]
            tz += f * gusts[gi, 4]
    xw[WIND_AIR] = prm[P_WIND_MEAN] + tx
    xw[WIND_AIR + 1] = prm[P_WIND_MEAN + 1] + ty
    xw[WIND_AIR + 2] = prm[P_WIND_MEAN + 2] + tz
    return row


# ---- equations of motion --------------------------------------------------------------------------


@njit(cache=True, inline="always")
def rotor_thrust_torques(ys, A, u):
    """U1..U4 [N, N·m] = A·W² of the rotor speeds ys[12:16] into ``u`` (Eq. 3.19/3.23); with a motor
    lag this is the U acting (without one, the mixer's U is applied as is)."""
    for r in range(4):
        u[r] = 0.0
        for q in range(4):
            u[r] += A[r, q] * ys[12 + q] * ys[12 + q]


@njit(cache=True, inline="always")
def derivative(ys, u, delta, xw, prm, w_cmd, xdot):
    """ẋ (16,) into ``xdot`` at state ``ys`` (16: Eq. 3.38 state + rotor speeds) for U ``u``.

    delta: Δ (6,); xw: wind state (air velocity at WIND_AIR); w_cmd: the speeds the rotors follow.
    Returns cos φ cos θ (vertical component of the thrust axis, for the ground model).
    """
    g, inv_m, c_m = prm[P_G], prm[P_INV_MASS], prm[P_DRAG_PER_MASS]
    inv_ix, inv_iy, inv_iz = prm[P_INV_IX], prm[P_INV_IY], prm[P_INV_IZ]
    a_phi, a_theta, a_psi = prm[P_A_PHI], prm[P_A_THETA], prm[P_A_PSI]
    ir_x, ir_y, inv_tau = prm[P_IR_X], prm[P_IR_Y], prm[P_INV_TAU]
    vw_x, vw_y, vw_z = xw[WIND_AIR], xw[WIND_AIR + 1], xw[WIND_AIR + 2]
    om = -ys[12] + ys[13] - ys[14] + ys[15]  # Ω_r, Eq. 3.24/3.25
    sph, cph = math.sin(ys[PHI]), math.cos(ys[PHI])
    sth, cth = math.sin(ys[THETA]), math.cos(ys[THETA])
    sps, cps = math.sin(ys[PSI]), math.cos(ys[PSI])
    phid, thd, psid = ys[PHID], ys[THETAD], ys[PSID]
    u1m = u[0] * inv_m
    xdot[X] = ys[XD]  # Eq. 3.39
    xdot[XD] = (cph * sth * cps + sph * sps) * u1m + delta[0] + c_m * (vw_x - ys[XD])
    xdot[Y] = ys[YD]
    xdot[YD] = (cph * sth * sps - sph * cps) * u1m + delta[1] + c_m * (vw_y - ys[YD])
    xdot[Z] = ys[ZD]
    xdot[ZD] = -g + cph * cth * u1m + delta[2] + c_m * (vw_z - ys[ZD])
    xdot[PHI] = phid
    xdot[PHID] = thd * psid * a_phi - ir_x * thd * om + u[1] * inv_ix + delta[3]
    xdot[THETA] = thd
    xdot[THETAD] = phid * psid * a_theta - ir_y * phid * om + u[2] * inv_iy + delta[4]
    xdot[PSI] = psid
    xdot[PSID] = phid * thd * a_psi + u[3] * inv_iz + delta[5]
    for r in range(4):  # motor lag Ẇ = (W_cmd − W)/τ (zero without lag)
        xdot[12 + r] = (w_cmd[r] - ys[12 + r]) * inv_tau
    return cph * cth


# ---- ground ---------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def ground_settle(y, xdot, cos_tilt, gnd):
    """At a step start: rest on the ground if z ≤ 0 and z̈ ≤ GROUND_EPS (module doc); returns
    whether it rests (then ẋ[:12] is zeroed: the rigid body does not move during the step)."""
    held = y[Z] <= 0.0 and xdot[ZD] <= GROUND_EPS
    if held:
        y[Z] = 0.0
        for j in (XD, YD, ZD, PHID, THETAD, PSID):
            y[j] = 0.0
        if gnd[G_BROKEN] > 0.0:  # after a touchdown beyond the landing gear: stays as it hit
            gnd[G_AIR_COS] = cos_tilt
        else:  # the gear settles it level (yaw kept)
            y[PHI] = 0.0
            y[THETA] = 0.0
            gnd[G_AIR_COS] = 1.0
        for j in range(12):
            xdot[j] = 0.0
    else:
        gnd[G_AIR_COS] = min(gnd[G_AIR_COS], cos_tilt)
    return held


@njit(cache=True, inline="always")
def _acos(c):
    return math.acos(min(max(c, -1.0), 1.0))


@njit(cache=True, inline="always")
def ground_touchdown(y, gnd, t, prm, first):
    """At a step end below the plane: record the impact (merged by maxima with earlier touchdowns
    of the same call unless ``first``), then clamp z and a downward ż to 0."""
    vz = max(-y[ZD], 0.0)
    vh = math.hypot(y[XD], y[YD])
    tilt = _acos(math.cos(y[PHI]) * math.cos(y[THETA]))
    max_tilt = max(_acos(gnd[G_AIR_COS]), tilt)
    hard = 1.0 if (vz > prm[P_GEAR_SPEED] or tilt > prm[P_GEAR_TILT]) else 0.0
    if first:
        gnd[G_VZ], gnd[G_VH], gnd[G_TILT], gnd[G_MAX_TILT], gnd[G_HARD] = vz, vh, tilt, max_tilt, hard
    else:  # several in one call: one report, the largest of each quantity
        gnd[G_VZ] = max(gnd[G_VZ], vz)
        gnd[G_VH] = max(gnd[G_VH], vh)
        gnd[G_TILT] = max(gnd[G_TILT], tilt)
        gnd[G_MAX_TILT] = max(gnd[G_MAX_TILT], max_tilt)
        gnd[G_HARD] = max(gnd[G_HARD], hard)
    gnd[G_BROKEN] = max(gnd[G_BROKEN], hard)  # a broken gear does not mend (until reset)
    gnd[G_COUNT] += 1.0
    gnd[G_T] = t
    y[Z] = 0.0
    if y[ZD] < 0.0:
        y[ZD] = 0.0


# ---- the integrator -------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _lumped_advance(lump, onset, onset_half_step, ph_s, ph_c, rot_s, rot_c, delta):
    """Δ half a step later into ``delta``; returns the new onset e^{−t/τ_b}."""
    onset *= onset_half_step
    lumped_half_step(ph_s, ph_c, rot_s, rot_c)
    lumped_value(lump, onset, ph_s, delta)
    return onset


@njit(cache=True, inline="always")
def _stage(y, k, h, ys):
    """RK4 stage point ys = y + h·k."""
    for j in range(16):
        ys[j] = y[j] + h * k[j]


@njit(cache=True, inline="always")
def _accumulate(acc, k, w):
    """acc += w·k (the RK4 weights)."""
    for j in range(16):
        acc[j] += w * k[j]


@njit(cache=True, inline="always")
def _freeze_rigid_body(k):
    for j in range(12):
        k[j] = 0.0


@njit(cache=True, inline="always")
def _report(y, u, delta, xw, k, held, prm, out):
    """Diagnostics at the end time into ``out`` (layout OUT_*)."""
    for c in range(6):
        out[OUT_DIST + c] = delta[c]
    for c in range(3):  # plus the wind-drag acceleration c (v_w − v)/m
        out[OUT_DIST + c] += prm[P_DRAG_PER_MASS] * (xw[WIND_AIR + c] - y[XD + 2 * c])
        out[OUT_WIND + c] = xw[WIND_AIR + c]
    out[OUT_HELD] = 1.0 if held else 0.0
    for j in range(16):
        out[OUT_DERIV + j] = k[j]
    for r in range(4):
        out[OUT_U + r] = u[r]


@njit(cache=True)
def integrate(y, n, step0, prm, A, u_mix, w_cmd, lump, trig, xw, turb, noise, gusts, gnd, out):
    """Integrate ``n`` classic RK4 steps in place; diagnostics at the end time into ``out``.

    y (16,) state + rotor speeds; step0 global index of the first step (t = (step0 + i)·dt);
    prm (P_LEN,) :func:`kernel_params`; A (4, 4) allocation; u_mix (4,) the mixer's U;
    w_cmd (4,) commanded rotor speeds; lump (6, LUMPED_COLS) lumped profile; trig its
    :func:`lumped_trig` for dt (scratch rows written); xw wind state and
    turb (TURB_COEF_LEN,) turbulence coefficients (sim_vehicle.disturbance layouts); noise (k, 5)
    unit white noise, one row per turbulence update in this call; gusts (k, 5) gust events;
    gnd (G_LEN,) ground-contact state; out (OUT_LEN,).  Everything but the inputs is updated.
    """
    dt = prm[P_DT]
    every = int(prm[P_WIND_EVERY])
    wind_on = prm[P_WIND_ON] > 0.0
    lag = prm[P_INV_TAU] > 0.0
    u = np.empty(4)  # U acting
    if not lag:  # no motor lag: the mixer's U, the rotors turn at the mixer's speeds
        for r in range(4):
            u[r] = u_mix[r]
            y[12 + r] = w_cmd[r]
    ys = np.empty(16)
    k = np.empty(16)  # derivative at the latest stage
    acc = np.empty(16)  # k1 + 2 k2 + 2 k3
    delta = np.empty(6)
    ph_s, ph_c, rot_s, rot_c = trig[0], trig[1], trig[2], trig[3]
    lumped_start(lump, step0 * dt, ph_s, ph_c)
    onset = math.exp(-step0 * dt / prm[P_BIAS_TAU])
    onset_half_step = math.exp(-0.5 * dt / prm[P_BIAS_TAU])
    lumped_value(lump, onset, ph_s, delta)
    row = 0
    held = False
    touchdowns = 0
    for i in range(n + 1):  # the start of step i; the last one is the end of the call
        if i > 0:  # end of step i − 1: combine the stages, then the ground
            for j in range(16):
                y[j] += dt / 6.0 * (acc[j] + k[j])
            if y[Z] < 0.0:
                ground_touchdown(y, gnd, (step0 + i) * dt, prm, touchdowns == 0)
                touchdowns += 1
        if wind_on and i < n and (step0 + i) % every == 0:  # held until the next update
            row = wind_update(xw, turb, noise, row, gusts, (step0 + i) * dt, prm)
        for stage in range(4 if i < n else 1):  # k1 at t, k2 and k3 at t + dt/2, k4 at t + dt
            if stage == 0:
                for j in range(16):  # (element copies: a slice assignment doubled the compile time)
                    ys[j] = y[j]
            else:
                _stage(y, k, dt if stage == 3 else 0.5 * dt, ys)
                if stage != 2:  # Δ moves on by dt/2 for k2 and k4 (k3 is at k2's time)
                    onset = _lumped_advance(lump, onset, onset_half_step, ph_s, ph_c, rot_s, rot_c, delta)
            if lag:
                rotor_thrust_torques(ys, A, u)
            cos_tilt = derivative(ys, u, delta, xw, prm, w_cmd, k)
            if stage == 0:  # the ground decides at the step start for the whole step
                held = ground_settle(y, k, cos_tilt, gnd)
                for j in range(16):
                    acc[j] = k[j]
            else:
                if held:
                    _freeze_rigid_body(k)
                if stage != 3:
                    _accumulate(acc, k, 2.0)
    _report(y, u, delta, xw, k, held, prm, out)


@njit(cache=True)
def advance(u, new_u, n, step0, buf, mix, lump, trig, xw, turb, noise, gusts):
    """One :meth:`Vehicle.step`: with ``new_u``, allocate the command ``u`` (4,) [N, N·m] to rotor
    speeds (:func:`sim_vehicle.mixer.allocate`), then :func:`integrate` ``n`` steps from step
    ``step0``; returns the allocation status (1 reduced, 0 fits, −1 non-finite ``u``: nothing is
    done).  buf (B_LEN,) the vehicle's arrays (layout B_*); mix (2, 4, 4) the allocation A and its
    inverse; the other arguments as for :func:`integrate`."""
    y, out, gnd = buf[B_Y : B_Y + 16], buf[B_OUT : B_OUT + OUT_LEN], buf[B_GND : B_GND + G_LEN]
    prm, w_cmd, u_mix = buf[B_PRM : B_PRM + P_LEN], buf[B_W_CMD : B_W_CMD + 4], buf[B_U_MIX : B_U_MIX + 4]
    status = 0
    if new_u:
        status = allocate(u, mix[0], mix[1], buf[B_W2_MAX], buf[B_IDEAL] > 0.0, w_cmd, u_mix)
        if status < 0:
            return status
    integrate(y, n, step0, prm, mix[0], u_mix, w_cmd, lump, trig, xw, turb, noise, gusts, gnd, out)
    return status


def kernel_params(p: VehicleParams, config: SimConfig, wind: WindModel) -> np.ndarray:
    """The kernel's parameter vector (P_LEN,), entries named P_* (see their comment)."""
    ix, iy, iz = p.true_inertia
    tau = 0.0 if p.ideal_actuators else p.motor_tau
    drag = p.drag_coeff if wind.active else 0.0
    m = p.true_mass
    prm = np.zeros(P_LEN)
    prm[P_G] = p.g
    prm[P_INV_MASS] = 1.0 / m
    prm[P_DRAG_PER_MASS] = drag / m
    prm[P_INV_IX], prm[P_INV_IY], prm[P_INV_IZ] = 1.0 / ix, 1.0 / iy, 1.0 / iz
    prm[P_A_PHI], prm[P_A_THETA], prm[P_A_PSI] = (iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz
    prm[P_IR_X], prm[P_IR_Y] = p.Ir / ix, p.Ir / iy
    prm[P_INV_TAU] = 1.0 / tau if tau > 0.0 else 0.0
    prm[P_DT] = config.dt
    prm[P_WIND_EVERY] = float(wind.update_every)
    prm[P_BIAS_TAU] = LUMPED_BIAS_TAU
    prm[P_WIND_MEAN : P_WIND_MEAN + 3] = wind.mean
    prm[P_WIND_ON] = 1.0 if wind.active else 0.0
    prm[P_GEAR_SPEED] = p.gear_max_speed
    prm[P_GEAR_TILT] = p.gear_max_tilt
    return prm


@dataclass(frozen=True, slots=True)
class Contact:
    """One touchdown: the vehicle reached the ground plane z = 0 from the air (model frame).

    count: touchdown number since the last reset (1, 2, …); t: vehicle time at the end of the
    physics step that reached the ground [s]; vertical_speed: downward speed at impact [m/s] (≥ 0);
    horizontal_speed: ground speed at impact [m/s]; tilt: angle between the thrust axis and world
    up at impact, acos(cos φ cos θ) [rad] in [0, π]; max_tilt: largest tilt since the vehicle last
    rested on the ground, impact included [rad]; flipped: max_tilt > π/2 (the thrust axis went
    below the horizon); hard: beyond the landing gear (vertical_speed > gear_max_speed or tilt >
    gear_max_tilt): the vehicle stays as it hit instead of being settled level, and later
    touchdowns are not settled either until :meth:`Vehicle.reset`.

    Several touchdowns within one :meth:`Vehicle.step` call give one report holding the largest of
    each quantity (hard if any was); ``count`` counts them all.  The crash *decision* (thresholds,
    disarm, messages) is the autopilot's; this is what the physics saw.
    """

    count: int
    t: float
    vertical_speed: float
    horizontal_speed: float
    tilt: float
    max_tilt: float
    hard: bool

    @property
    def flipped(self) -> bool:
        return self.max_tilt > 0.5 * math.pi


class Vehicle:
    """The simulated quadrotor: true state, actuators, ground, disturbances (model frame).

    Parameters: ``params`` true physical parameters; ``config`` simulation settings (dt, seed,
    disturbances).  Attributes (read them after :meth:`step`; arrays are views, copy to keep):

    t [s] simulation time; state (12,) true state, NWU/FLU, thesis order (Eq. 3.38);
    rotor_speeds (4,) [rad/s] after saturation (the lagged actual speeds when motor_tau > 0);
    applied_u (4,) U1..U4 [N, N·m] actually applied; saturated: the last command was reduced to
    fit the rotor limits; landed: True while held by the ground;
    touchdowns: number of touchdowns since reset; contact: the last :class:`Contact` (None before
    the first); airborne_max_tilt [rad]: largest tilt since the vehicle last rested on the ground.
    """

    #: The integrator (compiled); :class:`PythonVehicle` swaps in the interpreted same code.
    _kernel = staticmethod(advance)

    def __init__(self, params: VehicleParams, config: SimConfig) -> None:
        if not isinstance(params, VehicleParams) or not isinstance(config, SimConfig):
            raise ConfigError("Vehicle needs a VehicleParams and a SimConfig")
        self.params = params
        self.config = config
        self.mixer = Mixer.from_params(params)
        # what step() passes on each call, set up once: the kernel's arrays (views of one buffer)
        mx = self.mixer
        self._mix = np.stack([mx.allocation, mx.allocation_inv])
        self._dt = config.dt
        self._buf = b = np.zeros(B_LEN)
        b[B_W2_MAX] = mx.w2_max
        b[B_IDEAL] = 1.0 if params.ideal_actuators else 0.0
        self._y = b[B_Y : B_Y + 16]  # state (12) + rotor speeds (4), the kernel's layout
        self._out = b[B_OUT : B_OUT + OUT_LEN]
        self._state, self._rotors, self._applied = self._y[:12], self._y[12:], self._out[OUT_U : OUT_U + 4]
        self._gnd = b[B_GND : B_GND + G_LEN]
        self._prm = b[B_PRM : B_PRM + P_LEN]
        self._w_cmd = b[B_W_CMD : B_W_CMD + 4]
        self._u_mix = b[B_U_MIX : B_U_MIX + 4]
        self._contact: Contact | None = None
        self._air_cos = self._air_tilt = math.nan  # airborne_max_tilt of this G_AIR_COS
        self.reset()

    def reset(self) -> None:
        """Back to t = 0, at rest on the ground at the origin, rotors stopped; re-seed disturbances."""
        lump_seq, wind_seq = np.random.SeedSequence(self.config.seed).spawn(2)
        self._lump = lumped_coefficients(self.config, np.random.default_rng(lump_seq))
        self._trig = lumped_trig(self._lump, self._dt)
        self.wind = WindModel(self.config, np.random.default_rng(wind_seq))
        self._prm[:] = kernel_params(self.params, self.config, self.wind)
        self._step_count = 0
        self._y[:] = 0.0
        self._w_cmd[:] = 0.0
        self._u_mix[:] = 0.0
        self.saturated = False
        self._gnd[:] = 0.0
        self._gnd[G_AIR_COS] = 1.0
        self._contact = None
        self._run(0)

    # -- state access ---------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time [s] (integer step count × dt, no accumulated rounding)."""
        return self._step_count * self._dt

    @property
    def state(self) -> np.ndarray:
        """True state (12,), model frame, thesis order.  Assigning copies (tests place the vehicle)."""
        return self._state

    @state.setter
    def state(self, value: np.ndarray) -> None:
        v = np.asarray(value, dtype=float)
        if v.shape != (12,) or not np.all(np.isfinite(v)):
            raise ValueError("state must be 12 finite numbers")
        self._state[:] = v
        self._gnd[G_BROKEN] = 0.0  # a placed vehicle has no impact history to rest in
        self._gnd[G_AIR_COS] = 1.0
        self._run(0)

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Rotor speeds W1..W4 [rad/s] (4,)."""
        return self._rotors

    @property
    def applied_u(self) -> np.ndarray:
        """U1..U4 [N, N·m] actually applied at the current time (4,)."""
        return self._applied

    @property
    def landed(self) -> bool:
        """True while the ground holds the vehicle (z = 0 and net vertical acceleration ≤ 0).

        Also true for a vehicle resting where a hard touchdown left it (see :attr:`contact`)."""
        return self._out.item(OUT_HELD) > 0.5  # (item: a Python float, cheaper than numpy's)

    @property
    def touchdowns(self) -> int:
        """Number of touchdowns (arrivals on the ground from the air) since the last reset."""
        return int(self._gnd[G_COUNT])

    @property
    def contact(self) -> Contact | None:
        """The last touchdown (:class:`Contact`), None before the first one since the reset."""
        g = self._gnd
        n = int(g.item(G_COUNT))
        if n == 0:
            return None
        c = self._contact
        if c is not None and c.count == n:
            return c
        self._contact = c = Contact(
            n, float(g[G_T]), float(g[G_VZ]), float(g[G_VH]), float(g[G_TILT]),
            float(g[G_MAX_TILT]), bool(g[G_HARD] > 0.0),
        )  # fmt: skip
        return c

    @property
    def tilt(self) -> float:
        """Current angle between the thrust axis and world up, acos(cos φ cos θ) [rad] in [0, π]."""
        c = math.cos(self._y[PHI]) * math.cos(self._y[THETA])
        return math.acos(min(max(c, -1.0), 1.0))

    @property
    def airborne_max_tilt(self) -> float:
        """Largest tilt [rad] since the vehicle last rested on the ground, checked at every physics
        step (a flip inside one step() call is seen); the resting tilt while on the ground."""
        c = self._gnd.item(G_AIR_COS)
        if c != self._air_cos:  # (kept while it does not change: mostly, between calls)
            self._air_cos = c
            self._air_tilt = math.acos(min(max(c, -1.0), 1.0))
        return self._air_tilt

    def disturbance_now(self) -> np.ndarray:
        """Current total external acceleration beyond Eq. 3.39, (6,): lumped Δ plus wind drag.

        Channels x, y, z [m/s², NWU] and φ, θ, ψ [rad/s²] — what a controller sees as Δ in
        Eq. 4.17-4.22 (parameter uncertainty not included).
        """
        return self._out[OUT_DIST : OUT_DIST + 6].copy()

    def wind_now(self) -> np.ndarray:
        """Air velocity at the vehicle [m/s], NWU (mean + turbulence + gusts)."""
        return self._out[OUT_WIND : OUT_WIND + 3].copy()

    def acceleration(self) -> np.ndarray:
        """Current linear acceleration (ẍ, ÿ, z̈) [m/s², NWU] (zero while landed)."""
        return self._out[OUT_DERIV + XD : OUT_DERIV + ZD + 1 : 2].copy()

    # -- stepping -------------------------------------------------------------------------------
    def step(self, u: np.ndarray, duration: float) -> None:
        """Hold U1..U4 ``u`` [N, N·m] (model frame) for ``duration`` [s]: round(duration/dt) RK4 steps.

        Raises ValueError for a non-finite or wrongly shaped ``u`` or a negative/non-finite
        duration (callers validate user input first; this is the last line of defence).
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (4,):
            raise ValueError("u must be 4 finite numbers U1..U4")
        if not 0.0 <= duration < math.inf:
            raise ValueError(f"duration must be a finite number >= 0, got {duration!r}")
        isfinite = math.isfinite
        if not all(isfinite(x) for x in u.tolist()):  # before _run: its wind draws must not advance
            raise ValueError("u must be 4 finite numbers U1..U4")
        status = self._run(int(round(duration / self._dt)), u)
        if status < 0:  # non-finite: nothing was written (the check above makes this a safeguard)
            raise ValueError("u must be 4 finite numbers U1..U4")
        self.saturated = status > 0

    def _run(self, n: int, u: np.ndarray | None = None) -> int:
        """``n`` physics steps, after allocating the command ``u`` if given (keeping the current
        rotor commands if None); returns the allocation status (−1: nothing was done)."""
        k0 = self._step_count
        wind = self.wind
        if wind.active:
            t_end = (k0 + n) * self._dt
            every = wind.update_every
            updates = (k0 + n - 1) // every - (k0 - 1) // every if n > 0 else 0
            s = self._y
            airspeed = math.hypot(s[XD] - wind.mean[0], s[YD] - wind.mean[1], s[ZD] - wind.mean[2])
            turb = wind.coefficients(s[Z], airspeed)
            gusts = wind.gusts_until(t_end)
            noise = wind.noise(updates)
        else:
            turb, gusts, noise = _NO_TURB, _NO_EVENTS, _NO_EVENTS
        status = self._kernel(
            _NO_U if u is None else u, u is not None, n, k0, self._buf, self._mix, self._lump,
            self._trig, wind.kernel_state, turb, noise, gusts,
        )  # fmt: skip
        if status < 0:
            return status
        self._step_count = k0 + n
        if wind.active:
            wind.forget_before(t_end)
        return status


def _interpreted(*kernels) -> dict[str, types.FunctionType]:
    """The kernels' Python sources as plain functions that call each other's plain versions (the
    compiled helpers are module globals; these clones see the plain ones under the same names)."""
    env = dict(globals())
    for k in kernels:
        f = k.py_func
        env[f.__name__] = types.FunctionType(f.__code__, env, f.__name__, f.__defaults__, f.__closure__)
    return env


_PLAIN = _interpreted(
    lumped_start, lumped_half_step, lumped_value, _lumped_advance, _second_order_step, wind_update,
    rotor_thrust_torques, derivative, ground_settle, _acos, ground_touchdown, _stage, _accumulate,
    _freeze_rigid_body, _report, integrate, advance,
)  # fmt: skip


class PythonVehicle(Vehicle):
    """The same vehicle integrated by the Python interpreter (the kernel's source, uncompiled; the
    mixer's allocation stays compiled).  Only for the benchmark baseline and a consistency test."""

    _kernel = staticmethod(_PLAIN["advance"])


_NO_TURB = np.zeros(TURB_COEF_LEN)
_NO_EVENTS = np.zeros((0, 5))
_NO_U = np.zeros(4)
