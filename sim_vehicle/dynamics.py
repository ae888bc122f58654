"""Rigid-body quadrotor physics: Eq. 3.39 with rotor model, ground and disturbances, fixed-step RK4.

Frames: model frame, NWU world (z up), FLU body; state in thesis order (Eq. 3.38)
``[x, ẋ, y, ẏ, z, ż, φ, φ̇, θ, θ̇, ψ, ψ̇]`` (m, m/s, rad, rad/s, Euler-angle rates).

Accelerations integrated (Eq. 3.39 with the Δ terms of Eq. 4.17-4.22 and wind drag)::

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
≤ 0 (up to ``GROUND_EPS``) the vehicle is *held*: z = 0, all velocities and angular rates zero,
roll and pitch levelled (yaw kept), and the rigid-body states do not move during that step
(rotor lag still evolves).
This is what a SITL ground model does: the vehicle sits on the ground until thrust exceeds weight,
and a fall ends in a perfectly inelastic touchdown.

The whole integration of N steps is one numba function (:func:`integrate`) so that the JIT
warm-up is a single cached compile; ``integrate.py_func`` is the same code run by the Python
interpreter (the benchmark's baseline and the consistency test's reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sim_vehicle.disturbance import LUMPED_BIAS_TAU, TURB_COEF_LEN, WindModel, lumped_coefficients
from sim_vehicle.frames import PHI, PHID, PSI, PSID, THETA, THETAD, XD, YD, ZD, X, Y, Z  # Eq. 3.38
from sim_vehicle.mixer import Mixer
from sim_vehicle.params import ConfigError, SimConfig, VehicleParams

#: Layout of the kernel's output vector: lumped Δ (6), wind (3), held flag, derivative (16).
OUT_DIST, OUT_WIND, OUT_HELD, OUT_DERIV = 0, 6, 9, 10
OUT_LEN = 26
#: Layout of the kernel's ground-contact state (kept between calls): touchdown count, then the
#: last touchdown's time [s], vertical speed [m/s], horizontal speed [m/s], tilt [rad], largest
#: tilt since the last rest [rad], hard flag; then the running min of cos(tilt) since the last rest.
G_COUNT, G_T, G_VZ, G_VH, G_TILT, G_MAX_TILT, G_HARD, G_AIR_COS = range(8)
G_LEN = 8
#: Net upward acceleration [m/s²] up to which a vehicle on the ground stays held (so that U1 = m·g
#: exactly, which may round to ±1e-15 m/s², does not creep off the ground).
GROUND_EPS = 1e-9


@njit(cache=True)
def integrate(y12, w4, n, step0, prm, A, u_in, w_cmd, lump, wind_x, turb_c, noise, gusts, gnd, out):
    """Integrate ``n`` RK4 steps of Eq. 3.39 in place; write diagnostics at the end time to ``out``.

    y12 (12,) state, w4 (4,) rotor speeds [rad/s] (both updated); step0 global index of the first
    step (time t = (step0 + i)·dt); prm (15,) see :func:`kernel_params`; A (4, 4)
    allocation; u_in (4,) applied U when the motor lag is off; w_cmd (4,) commanded speeds (lag
    target); lump (6, 10) lumped profile rows; wind_x (8,) turbulence state + held wind vector
    (updated); turb_c (24,) turbulence coefficients; noise (k, 5) unit white noise, one row per
    turbulence update in this call; gusts (k, 5) gust events; gnd (G_LEN,) ground-contact state
    (updated); out (OUT_LEN,) → Δ(t_end) (6), wind (3), held flag, derivative at the end (16).
    """
    m, g, Ix, Iy, Iz, Ir = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    tau, cd, dt = prm[6], prm[7], prm[8]
    every = int(prm[9])
    bias_tau = prm[10]
    wind_on = prm[14] > 0.0
    lag = tau > 0.0
    # constant coefficients of Eq. 3.39 (reciprocals: no divisions in the inner loop)
    inv_m, cdm = 1.0 / m, cd / m
    inv_ix, inv_iy, inv_iz = 1.0 / Ix, 1.0 / Iy, 1.0 / Iz
    a_phi, a_theta, a_psi = (Iy - Iz) / Ix, (Iz - Ix) / Iy, (Ix - Iy) / Iz
    ir_x, ir_y = Ir / Ix, Ir / Iy
    inv_tau = 1.0 / tau if lag else 0.0
    gear_speed, gear_tilt = prm[15], prm[16]
    touchdowns = 0  # in this call
    y = np.empty(16)
    ys = np.empty(16)
    kc = np.zeros(16)
    acc = np.zeros(16)
    u = np.empty(4)
    dl = np.zeros(6)
    for j in range(12):
        y[j] = y12[j]
    for j in range(4):
        y[12 + j] = w4[j]
    nsin = (lump.shape[1] - 1) // 3
    ph_s = np.empty((6, nsin))
    ph_c = np.empty((6, nsin))
    rot_s = np.empty((6, nsin))
    rot_c = np.empty((6, nsin))
    t_start = step0 * dt
    for c in range(6):
        for k in range(nsin):
            arg = lump[c, 2 + 3 * k] * t_start + lump[c, 3 + 3 * k]
            ph_s[c, k] = math.sin(arg)
            ph_c[c, k] = math.cos(arg)
            rot_s[c, k] = math.sin(0.5 * dt * lump[c, 2 + 3 * k])
            rot_c[c, k] = math.cos(0.5 * dt * lump[c, 2 + 3 * k])
    onset = math.exp(-t_start / bias_tau)
    onset_step = math.exp(-0.5 * dt / bias_tau)
    held = False
    inoise = 0
    n_eval = 1 + 4 * n
    for e in range(n_eval):
        # ---- choose the evaluation point: k1 at a step start (phase 3), or RK4 stages 2-4
        if e == 0:
            phase = 3
            i = 0
        else:
            phase = (e - 1) % 4
            i = (e - 1) // 4
        tb = (step0 + i) * dt
        if phase == 0 or phase == 1:  # stages 2 and 3 at t + dt/2 (from k1, k2)
            ts = tb + 0.5 * dt
            for j in range(16):
                ys[j] = y[j] + 0.5 * dt * kc[j]
        elif phase == 2:
            ts = tb + dt
            for j in range(16):
                ys[j] = y[j] + dt * kc[j]
        else:
            if e > 0:
                i += 1
                tb = (step0 + i) * dt
                for j in range(16):
                    y[j] += dt / 6.0 * (acc[j] + kc[j])
                if y[Z] < 0.0:
                    # ---- touchdown: the step reached the ground from the air; report the impact
                    vz = max(-y[ZD], 0.0)
                    vh = math.hypot(y[XD], y[YD])
                    tilt = math.acos(min(max(math.cos(y[PHI]) * math.cos(y[THETA]), -1.0), 1.0))
                    max_tilt = max(math.acos(min(max(gnd[G_AIR_COS], -1.0), 1.0)), tilt)
                    hard = 1.0 if (vz > gear_speed or tilt > gear_tilt) else 0.0
                    if touchdowns == 0:
                        gnd[G_VZ], gnd[G_VH], gnd[G_TILT], gnd[G_MAX_TILT], gnd[G_HARD] = (
                            vz,
                            vh,
                            tilt,
                            max_tilt,
                            hard,
                        )
                    else:  # several in one call: one report, the largest of each quantity
                        gnd[G_VZ] = max(gnd[G_VZ], vz)
                        gnd[G_VH] = max(gnd[G_VH], vh)
                        gnd[G_TILT] = max(gnd[G_TILT], tilt)
                        gnd[G_MAX_TILT] = max(gnd[G_MAX_TILT], max_tilt)
                        gnd[G_HARD] = max(gnd[G_HARD], hard)
                    touchdowns += 1
                    gnd[G_COUNT] += 1.0
                    gnd[G_T] = (step0 + i) * dt
                    y[Z] = 0.0
                    if y[ZD] < 0.0:
                        y[ZD] = 0.0
            ts = tb
            if wind_on and e < n_eval - 1 and (step0 + i) % every == 0:
                # ---- wind update, held until the next one: Dryden filters, gusts, mean wind
                tx = 0.0
                ty = 0.0
                tz = 0.0
                if turb_c[0] > 0.0:
                    n0, n1, n2, n3, n4 = (
                        noise[inoise, 0],
                        noise[inoise, 1],
                        noise[inoise, 2],
                        noise[inoise, 3],
                        noise[inoise, 4],
                    )
                    inoise += 1
                    wind_x[0] = turb_c[1] * wind_x[0] + turb_c[2] * n0
                    a1, a2 = wind_x[1], wind_x[2]
                    wind_x[1] = turb_c[4] * a1 + turb_c[5] * a2 + turb_c[8] * n1
                    wind_x[2] = turb_c[6] * a1 + turb_c[7] * a2 + turb_c[9] * n1 + turb_c[10] * n2
                    a1, a2 = wind_x[3], wind_x[4]
                    wind_x[3] = turb_c[13] * a1 + turb_c[14] * a2 + turb_c[17] * n3
                    wind_x[4] = turb_c[15] * a1 + turb_c[16] * a2 + turb_c[18] * n3 + turb_c[19] * n4
                    tu = turb_c[3] * wind_x[0]
                    tv = turb_c[11] * wind_x[1] + turb_c[12] * wind_x[2]
                    tz = turb_c[20] * wind_x[3] + turb_c[21] * wind_x[4]
                    tx = tu * turb_c[22] - tv * turb_c[23]
                    ty = tu * turb_c[23] + tv * turb_c[22]
                for gi in range(gusts.shape[0]):
                    age = ts - gusts[gi, 0]
                    if 0.0 <= age <= gusts[gi, 1]:
                        f = 0.5 * (1.0 - math.cos(2.0 * math.pi * age / gusts[gi, 1]))
                        tx += f * gusts[gi, 2]
                        ty += f * gusts[gi, 3]
                        tz += f * gusts[gi, 4]
                wind_x[5] = prm[11] + tx
                wind_x[6] = prm[12] + ty
                wind_x[7] = prm[13] + tz
            for j in range(16):
                ys[j] = y[j]
        # ---- lumped matched disturbance Δ(ts) (Eq. 4.17-4.22).  Distinct stage times advance by
        # dt/2 (stages 2 and 4); the sinusoids and the bias onset are advanced by exact rotations
        # e^{iω dt/2} / factors e^{−dt/2τ_b} from values computed with sin/exp at the call start.
        if e == 0 or phase == 0 or phase == 2:
            if e > 0:
                onset *= onset_step
                for c in range(6):
                    for k in range(nsin):
                        sk, ck = ph_s[c, k], ph_c[c, k]
                        ph_s[c, k] = sk * rot_c[c, k] + ck * rot_s[c, k]
                        ph_c[c, k] = ck * rot_c[c, k] - sk * rot_s[c, k]
            for c in range(6):
                v = lump[c, 0] * (1.0 - onset)
                for k in range(nsin):
                    v += lump[c, 1 + 3 * k] * ph_s[c, k]
                dl[c] = v
        # ---- actuators: U from the rotor states (lag) or as applied by the mixer
        if lag:
            for r in range(4):
                u[r] = 0.0
                for q in range(4):
                    u[r] += A[r, q] * ys[12 + q] * ys[12 + q]
        else:
            for r in range(4):
                u[r] = u_in[r]
        om = -ys[12] + ys[13] - ys[14] + ys[15]  # Ω_r, Eq. 3.24/3.25
        # ---- Eq. 3.39
        sph, cph = math.sin(ys[PHI]), math.cos(ys[PHI])
        sth, cth = math.sin(ys[THETA]), math.cos(ys[THETA])
        sps, cps = math.sin(ys[PSI]), math.cos(ys[PSI])
        phid, thd, psid = ys[PHID], ys[THETAD], ys[PSID]
        u1m = u[0] * inv_m
        kc[X] = ys[XD]
        kc[XD] = (cph * sth * cps + sph * sps) * u1m + dl[0] + cdm * (wind_x[5] - ys[XD])
        kc[Y] = ys[YD]
        kc[YD] = (cph * sth * sps - sph * cps) * u1m + dl[1] + cdm * (wind_x[6] - ys[YD])
        kc[Z] = ys[ZD]
        kc[ZD] = -g + cph * cth * u1m + dl[2] + cdm * (wind_x[7] - ys[ZD])
        kc[PHI] = phid
        kc[PHID] = thd * psid * a_phi - ir_x * thd * om + u[1] * inv_ix + dl[3]
        kc[THETA] = thd
        kc[THETAD] = phid * psid * a_theta - ir_y * phid * om + u[2] * inv_iy + dl[4]
        kc[PSI] = psid
        kc[PSID] = phid * thd * a_psi + u[3] * inv_iz + dl[5]
        for r in range(4):
            kc[12 + r] = (w_cmd[r] - ys[12 + r]) * inv_tau
        # ---- ground contact decided at each step start; held steps freeze the rigid body
        if phase == 3:
            held = ys[Z] <= 0.0 and kc[ZD] <= GROUND_EPS
            if held:
                y[Z] = 0.0
                for j in (XD, YD, ZD, PHID, THETAD, PSID):
                    y[j] = 0.0
                if gnd[G_HARD] > 0.0:  # beyond the landing gear: stays as it hit
                    gnd[G_AIR_COS] = cph * cth
                else:  # the gear settles it level (yaw kept)
                    y[PHI] = 0.0
                    y[THETA] = 0.0
                    gnd[G_AIR_COS] = 1.0
            else:
                gnd[G_AIR_COS] = min(gnd[G_AIR_COS], cph * cth)
        if held:
            for j in range(12):
                kc[j] = 0.0
        if phase == 3:
            for j in range(16):
                acc[j] = kc[j]
        elif phase == 2:
            pass
        else:
            for j in range(16):
                acc[j] += 2.0 * kc[j]
    for j in range(12):
        y12[j] = y[j]
    for j in range(4):
        w4[j] = y[12 + j]
    for c in range(6):
        out[OUT_DIST + c] = dl[c]
    for c in range(3):
        out[OUT_WIND + c] = wind_x[5 + c]
    out[OUT_HELD] = 1.0 if held else 0.0
    for j in range(16):
        out[OUT_DERIV + j] = kc[j]


def kernel_params(p: VehicleParams, config: SimConfig, wind: WindModel) -> np.ndarray:
    """The kernel's parameter vector
    [m, g, Ix, Iy, Iz, Ir, τ, c, dt, every, τ_b, v̄_w (3), wind_on, gear speed, gear tilt]."""
    ix, iy, iz = p.true_inertia
    tau = 0.0 if p.ideal_actuators else p.motor_tau
    drag = p.drag_coeff if wind.active else 0.0
    return np.array(
        [
            p.true_mass,
            p.g,
            ix,
            iy,
            iz,
            p.Ir,
            tau,
            drag,
            config.dt,
            float(wind.update_every),
            LUMPED_BIAS_TAU,
            *wind.mean,
            1.0 if wind.active else 0.0,
            p.gear_max_speed,
            p.gear_max_tilt,
        ]
    )


@dataclass(frozen=True, slots=True)
class Contact:
    """One touchdown: the vehicle reached the ground plane z = 0 from the air (model frame).

    count: touchdown number since the last reset (1, 2, …); t: vehicle time at the end of the
    physics step that reached the ground [s]; vertical_speed: downward speed at impact [m/s] (≥ 0);
    horizontal_speed: ground speed at impact [m/s]; tilt: angle between the thrust axis and world
    up at impact, acos(cos φ cos θ) [rad] in [0, π]; max_tilt: largest tilt since the vehicle last
    rested on the ground, impact included [rad]; flipped: max_tilt > π/2 (the thrust axis went
    below the horizon); hard: beyond the landing gear (vertical_speed > gear_max_speed or tilt >
    gear_max_tilt): the vehicle stays as it hit instead of being settled level.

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
    disturbances).  Attributes (read them after :meth:`step`):

    t [s] simulation time; state (12,) true state, NWU/FLU, thesis order (Eq. 3.38);
    rotor_speeds (4,) [rad/s] after saturation (the lagged actual speeds when motor_tau > 0);
    applied_u (4,) U1..U4 [N, N·m] actually applied; landed: True while held by the ground;
    touchdowns: number of touchdowns since reset; contact: the last :class:`Contact` (None before
    the first); airborne_max_tilt [rad]: largest tilt since the vehicle last rested on the ground.
    """

    #: The integrator (compiled); :class:`PythonVehicle` swaps in the interpreted same code.
    _kernel = staticmethod(integrate)

    def __init__(self, params: VehicleParams, config: SimConfig) -> None:
        if not isinstance(params, VehicleParams) or not isinstance(config, SimConfig):
            raise ConfigError("Vehicle needs a VehicleParams and a SimConfig")
        self.params = params
        self.config = config
        self.mixer = Mixer.from_params(params)
        self._out = np.zeros(OUT_LEN)
        self._gnd = np.zeros(G_LEN)
        self._contact: Contact | None = None
        self.reset()

    def reset(self) -> None:
        """Back to t = 0, at rest on the ground at the origin, rotors stopped; re-seed disturbances."""
        lump_seq, wind_seq = np.random.SeedSequence(self.config.seed).spawn(2)
        self._lump = lumped_coefficients(self.config, np.random.default_rng(lump_seq))
        self.wind = WindModel(self.config, np.random.default_rng(wind_seq))
        self._prm = kernel_params(self.params, self.config, self.wind)
        self._step_count = 0
        self._state = np.zeros(12)
        self.rotor_speeds = np.zeros(4)
        self.applied_u = np.zeros(4)
        self._w_cmd = np.zeros(4)
        self.saturated = False
        self._gnd[:] = 0.0
        self._gnd[G_AIR_COS] = 1.0
        self._contact = None
        self._run(0)

    # -- state access ---------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time [s] (integer step count × dt, no accumulated rounding)."""
        return self._step_count * self.config.dt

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
        self._gnd[G_HARD] = 0.0  # a placed vehicle has no impact history to rest in
        self._gnd[G_AIR_COS] = 1.0
        self._run(0)

    @property
    def landed(self) -> bool:
        """True while the ground holds the vehicle (z = 0 and net vertical acceleration ≤ 0).

        Also true for a vehicle resting where a hard touchdown left it (see :attr:`contact`)."""
        return bool(self._out[OUT_HELD] > 0.5)

    @property
    def touchdowns(self) -> int:
        """Number of touchdowns (arrivals on the ground from the air) since the last reset."""
        return int(self._gnd[G_COUNT])

    @property
    def contact(self) -> Contact | None:
        """The last touchdown (:class:`Contact`), None before the first one since the reset."""
        g = self._gnd
        n = int(g[G_COUNT])
        if n == 0:
            return None
        if self._contact is None or self._contact.count != n:
            self._contact = Contact(
                n, float(g[G_T]), float(g[G_VZ]), float(g[G_VH]), float(g[G_TILT]),
                float(g[G_MAX_TILT]), bool(g[G_HARD] > 0.0),
            )  # fmt: skip
        return self._contact

    @property
    def tilt(self) -> float:
        """Current angle between the thrust axis and world up, acos(cos φ cos θ) [rad] in [0, π]."""
        c = math.cos(self._state[PHI]) * math.cos(self._state[THETA])
        return math.acos(min(max(c, -1.0), 1.0))

    @property
    def airborne_max_tilt(self) -> float:
        """Largest tilt [rad] since the vehicle last rested on the ground, checked at every physics
        step (a flip inside one step() call is seen); the resting tilt while on the ground."""
        return math.acos(min(max(self._gnd[G_AIR_COS], -1.0), 1.0))

    def disturbance_now(self) -> np.ndarray:
        """Current total external acceleration beyond Eq. 3.39, (6,): lumped Δ plus wind drag.

        Channels x, y, z [m/s², NWU] and φ, θ, ψ [rad/s²] — what a controller sees as Δ in
        Eq. 4.17-4.22 (parameter uncertainty not included).
        """
        d = self._out[OUT_DIST : OUT_DIST + 6].copy()
        c, m = self._prm[7], self._prm[0]
        vel = self._state[[XD, YD, ZD]]
        d[:3] += c * (self._out[OUT_WIND : OUT_WIND + 3] - vel) / m
        return d

    def wind_now(self) -> np.ndarray:
        """Air velocity at the vehicle [m/s], NWU (mean + turbulence + gusts)."""
        return self._out[OUT_WIND : OUT_WIND + 3].copy()

    def acceleration(self) -> np.ndarray:
        """Current linear acceleration (ẍ, ÿ, z̈) [m/s², NWU] (zero while landed)."""
        return self._out[OUT_DERIV + 1 : OUT_DERIV + 6 : 2].copy()

    # -- stepping -------------------------------------------------------------------------------
    def step(self, u: np.ndarray, duration: float) -> None:
        """Hold U1..U4 ``u`` [N, N·m] (model frame) for ``duration`` [s]: round(duration/dt) RK4 steps.

        Raises ValueError for a non-finite or wrongly shaped ``u`` or a negative/non-finite
        duration (callers validate user input first; this is the last line of defence).
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (4,) or not np.isfinite(u).all():
            raise ValueError("u must be 4 finite numbers U1..U4")
        if not math.isfinite(duration) or duration < 0.0:
            raise ValueError(f"duration must be a finite number >= 0, got {duration!r}")
        n = int(round(duration / self.config.dt))
        mix = self.mixer.mix_ideal(u) if self.params.ideal_actuators else self.mixer.mix(u)
        self.saturated = mix.saturated
        self._w_cmd = mix.rotor_speeds
        if self._prm[6] <= 0.0:
            self.rotor_speeds = mix.rotor_speeds.copy()
            self.applied_u = mix.applied_u
        self._run(n)
        if self._prm[6] > 0.0:
            self.applied_u = self.mixer.forward(self.rotor_speeds)

    def _run(self, n: int) -> None:
        wind = self.wind
        k0 = self._step_count
        t_end = (k0 + n) * self.config.dt
        every = wind.update_every
        updates = (k0 + n - 1) // every - (k0 - 1) // every if n > 0 else 0
        s = self._state
        if wind.active:
            airspeed = math.hypot(s[XD] - wind.mean[0], s[YD] - wind.mean[1], s[ZD] - wind.mean[2])
            turb_c = wind.coefficients(s[Z], airspeed)
            gusts = wind.gusts_until(t_end)
        else:
            turb_c = _NO_TURB
            gusts = _NO_GUSTS
        noise = wind.noise(updates)
        self._kernel(
            s,
            self.rotor_speeds,
            n,
            k0,
            self._prm,
            self.mixer.allocation,
            self.applied_u,
            self._w_cmd,
            self._lump,
            wind.kernel_state,
            turb_c,
            noise,
            gusts,
            self._gnd,
            self._out,
        )
        self._step_count = k0 + n
        if wind.active:
            wind.forget_before(t_end)


class PythonVehicle(Vehicle):
    """The same vehicle integrated by the Python interpreter (``integrate.py_func``).

    Only for the benchmark baseline and the compiled-vs-interpreted consistency test.
    """

    _kernel = staticmethod(integrate.py_func)


_NO_TURB = np.zeros(TURB_COEF_LEN)
_NO_GUSTS = np.zeros((0, 5))
