"""Seeded disturbances acting on the vehicle (model frame: NWU world, z up).

Two independent sources, both switched by :class:`~sim_vehicle.params.SimConfig`:

**Lumped matched disturbance** (``disturbance = "thesis"``): the Δ terms of Eq. 4.17-4.22,
accelerations added to ẍ, ÿ, z̈ [m/s²] and φ̈, θ̈, ψ̈ [rad/s²].  The thesis only says the
disturbance is time varying, continuous, slowly varying and matched (Ch. 3.2); the profile chosen
here is, per channel i::

    Δ_i(t) = s · A_i · ( β_i (1 − e^{−t/τ_b}) + Σ_{k=1..3} a_k sin(ω_ik t + ϕ_ik) )

with s = ``disturbance_scale``, A = (0.6, 0.6, 0.6 m/s², 3, 3, 3 rad/s²)
(:data:`LUMPED_AMPLITUDE`), weights a = (0.5, 0.3, 0.2), frequencies ω_ik/2π drawn uniformly
from [0.02, 0.3] Hz, phases ϕ_ik uniform, bias β_i uniform in [−0.5, 0.5] rising with τ_b = 10 s, all
drawn from ``seed``.  Hence |Δ_i| ≤ 1.5 · s · A_i and Δ is smooth (C∞).  The kernel evaluates
it as a function of time at every RK4 stage, so it is continuous inside a control period.

**Wind** (``wind_speed``, ``turbulence``, ``gusts``): air velocity v_w [m/s, NWU] =
mean wind + Dryden turbulence + 1-cosine gusts, acting through the airframe's linear drag
F = −c (v − v_w) (c = ``VehicleParams.drag_coeff``).  The drag term is only applied when some wind
source is on, so that with wind off the plant is exactly Eq. 3.39 (plus Δ).

* Mean wind blows FROM ``wind_dir_deg`` (0 = from north, 90 = from east):
  v_NED = −W (cos χ, sin χ, 0), i.e. v_NWU = (−W cos χ, +W sin χ, 0).
* Dryden turbulence, MIL-F-8785C low altitude (h < 1000 ft), turbulence axes aligned with the mean
  wind (u along the flow, v to its left, w up).  W20 = 15 / 30 / 45 kt (light / moderate / severe);
  σ_w = 0.1 W20, σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4, L_w = h, L_u = L_v =
  h / (0.177 + 0.000823 h)^1.2 (h, L in ft; h clamped to [10, 1000] ft).  Shaping filters
  H_u = σ_u √(2L_u/πV) / (1 + (L_u/V) s) and H_{v,w} = σ √(L/πV) (1 + √3 (L/V) s) / (1 + (L/V) s)²
  are discretised exactly (zero-order-hold state transition, noise covariance from the stationary
  covariance P∞ − Φ P∞ Φᵀ), so the discrete process has exactly the spec variances σ².  V is the
  air-relative speed max(|v − v_mean|, 1 m/s).
* Gusts: full 1-cosine pulses v = a (1 − cos(2π τ / D)) / 2 for τ ∈ [0, D], D ∈ [1, 3] s,
  |a| = ``gust_amplitude`` · U[0.5, 1], random horizontal direction, exponential inter-arrival
  times with mean :data:`GUST_MEAN_INTERVAL`.

Update rate: the turbulence filter and the gust value are updated every :data:`WIND_UPDATE_PERIOD`
(1 ms, or every physics step if dt is longer) inside the numba kernel and held in between; the
white noise for those updates is drawn (seeded) before each ``Vehicle.step`` call; the filter
coefficients (which depend on altitude and airspeed) are evaluated at the start of each call and
recomputed when altitude or airspeed changed by more than 0.25 m or 2 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicle.params import SimConfig

#: Lumped-disturbance amplitude per channel (x, y, z [m/s²], φ, θ, ψ [rad/s²]), before
#: ``disturbance_scale``; the peak is at most 1.5 × these.
LUMPED_AMPLITUDE = np.array([0.6, 0.6, 0.6, 3.0, 3.0, 3.0])
#: Weights of the three sinusoids of each channel.
LUMPED_WEIGHTS = np.array([0.5, 0.3, 0.2])
#: Frequency band of the sinusoids [Hz].
LUMPED_FREQ_BAND = (0.02, 0.3)
#: Time constant of the bias onset [s].
LUMPED_BIAS_TAU = 10.0

#: Turbulence / gust update period [s].
WIND_UPDATE_PERIOD = 1e-3
#: Mean time between gusts [s].
GUST_MEAN_INTERVAL = 8.0
#: W20 (wind speed at 20 ft) per turbulence intensity [m/s] (15, 30, 45 kt; MIL-F-8785C).
W20 = {"light": 15 * 0.514444, "moderate": 30 * 0.514444, "severe": 45 * 0.514444}

_FT = 0.3048

# ---- Array layouts shared with the physics kernel (sim_vehicle.dynamics reads them by these names;
# a layout change edits both files, so numba's per-file cache of the kernel is invalidated too).

#: Lumped row (one per channel x, y, z, φ, θ, ψ): the bias β·A at LUMPED_BIAS, then per sinusoid k
#: the amplitude a_k·A, the angular frequency ω [rad/s] and the phase ϕ [rad] at
#: LUMPED_AMP + LUMPED_STRIDE·k, LUMPED_OMEGA + LUMPED_STRIDE·k, LUMPED_PHASE + LUMPED_STRIDE·k.
LUMPED_BIAS, LUMPED_AMP, LUMPED_OMEGA, LUMPED_PHASE, LUMPED_STRIDE = 0, 1, 2, 3, 3
#: Number of columns of a lumped row.
LUMPED_COLS = 1 + LUMPED_STRIDE * len(LUMPED_WEIGHTS)

#: Turbulence coefficient vector (:func:`dryden_coefficients`): on flag, the u filter (AR(1)
#: factor, noise gain, σ_u), the v and w second-order filter blocks (each SO_LEN long, starting at
#: TURB_V / TURB_W), and cos χ, sin χ of the mean-flow heading (turbulence axes → NWU).
TURB_ON, TURB_U_PHI, TURB_U_NOISE, TURB_U_SIGMA = 0, 1, 2, 3
TURB_V, TURB_W, TURB_COS, TURB_SIN = 4, 13, 22, 23
#: Length of the turbulence coefficient vector.
TURB_COEF_LEN = 24
#: Second-order filter block (:func:`_second_order_discrete`): state transition Φ (2×2, row major),
#: noise Cholesky factor (l11, l21, l22), output row (c1, c2).
SO_F00, SO_F01, SO_F10, SO_F11, SO_L11, SO_L21, SO_L22, SO_C1, SO_C2 = range(9)
SO_LEN = 9

#: Wind state kept by the kernel between calls (:attr:`WindModel.kernel_state`): the u filter state,
#: the v and w filter states (2 each), then the held air velocity v_w (3, m/s NWU).
WIND_XU, WIND_XV, WIND_XW, WIND_AIR = 0, 1, 3, 5
WIND_STATE_LEN = 8


def lumped_coefficients(config: SimConfig, rng: np.random.Generator) -> np.ndarray:
    """(6, LUMPED_COLS) rows [bias, a1, ω1, ϕ1, a2, ω2, ϕ2, a3, ω3, ϕ3] of the lumped profile.

    All zeros when ``config.disturbance == "none"`` (the kernel then adds nothing).
    """
    coef = np.zeros((6, LUMPED_COLS))
    if config.disturbance != "thesis":
        return coef
    scale = config.disturbance_scale * LUMPED_AMPLITUDE
    lo, hi = LUMPED_FREQ_BAND
    for i in range(6):
        coef[i, LUMPED_BIAS] = scale[i] * rng.uniform(-0.5, 0.5)
        for k, wk in enumerate(LUMPED_WEIGHTS):
            col = LUMPED_STRIDE * k
            coef[i, LUMPED_AMP + col] = scale[i] * wk
            coef[i, LUMPED_OMEGA + col] = 2.0 * math.pi * rng.uniform(lo, hi)
            coef[i, LUMPED_PHASE + col] = rng.uniform(0.0, 2.0 * math.pi)
    return coef


def mean_wind_nwu(speed: float, from_deg: float) -> np.ndarray:
    """Mean wind velocity [m/s] in NWU for a wind of ``speed`` blowing FROM ``from_deg`` (deg from north)."""
    chi = math.radians(from_deg)
    return np.array([-speed * math.cos(chi), speed * math.sin(chi), 0.0])


@dataclass(frozen=True)
class DrydenIntensity:
    """MIL-F-8785C low-altitude turbulence scales: σ_u, σ_v, σ_w [m/s]; L_u, L_v, L_w [m]."""

    sigma_u: float
    sigma_v: float
    sigma_w: float
    L_u: float
    L_v: float
    L_w: float


def dryden_intensity(severity: str, altitude_m: float) -> DrydenIntensity:
    """Turbulence intensities and scale lengths at ``altitude_m`` (clamped to 10..1000 ft)."""
    h = min(max(altitude_m / _FT, 10.0), 1000.0)
    sigma_w = 0.1 * W20[severity]
    base = 0.177 + 0.000823 * h
    sigma_uv = sigma_w / base**0.4
    L_uv = h / base**1.2 * _FT
    return DrydenIntensity(sigma_uv, sigma_uv, sigma_w, L_uv, L_uv, h * _FT)


def _second_order_discrete(T: float, dt: float, sigma: float) -> tuple[float, ...]:
    """Exact discretisation of σ·√(L/πV)(1 + √3 T s)/(1 + T s)² (T = L/V) with variance σ².

    Controllable canonical form x1' = x2, x2' = −a² x1 − 2a x2 + n, a = 1/T, y = a² x1 + √3 a x2.
    For unit-intensity n the stationary covariance is P∞ = diag(1/(4a³), 1/(4a)), so var(y) = a
    and y is scaled by σ/√a.  Φ = e^{A dt} = e^{−a dt} [[1 + a dt, dt], [−a² dt, 1 − a dt]];
    the step noise covariance is Q = P∞ − Φ P∞ Φᵀ (exact), factored as L Lᵀ.
    Returns (Φ00, Φ01, Φ10, Φ11, l11, l21, l22, c1, c2) with y = c1 x1 + c2 x2.
    """
    a = 1.0 / T
    e = math.exp(-a * dt)
    f00, f01, f10, f11 = e * (1.0 + a * dt), e * dt, -e * a * a * dt, e * (1.0 - a * dt)
    p1, p2 = 1.0 / (4.0 * a**3), 1.0 / (4.0 * a)
    q00 = p1 - (f00 * f00 * p1 + f01 * f01 * p2)
    q01 = -(f00 * f10 * p1 + f01 * f11 * p2)
    q11 = p2 - (f10 * f10 * p1 + f11 * f11 * p2)
    l11 = math.sqrt(max(q00, 0.0))
    l21 = q01 / l11 if l11 > 0.0 else 0.0
    l22 = math.sqrt(max(q11 - l21 * l21, 0.0))
    k = sigma / math.sqrt(a)
    return f00, f01, f10, f11, l11, l21, l22, a * a * k, math.sqrt(3.0) * a * k


def dryden_coefficients(
    severity: str, altitude_m: float, airspeed: float, dt: float, heading_rad: float
) -> np.ndarray:
    """Kernel coefficient vector (TURB_COEF_LEN,) for one turbulence update period ``dt`` [s].

    Layout (names TURB_*, SO_*): [on, a_u, q_u, σ_u, Φv(4), Lv(3: l11, l21, l22), cv(2), Φw(4),
    Lw(3), cw(2), cos χ, sin χ] where χ is the direction the mean flow goes TO in NWU (turbulence u
    axis); u is the AR(1) x ← a_u x + q_u n with a_u = e^{−V dt/L_u}, q_u = √(1 − a_u²) (exact for
    H_u), scaled by σ_u.
    ``severity == "none"`` → all zeros (no turbulence).
    """
    if severity == "none":
        return np.zeros(TURB_COEF_LEN)
    it = dryden_intensity(severity, altitude_m)
    v = max(airspeed, 1.0)
    a_u = math.exp(-v * dt / it.L_u)
    return np.array(
        [
            1.0,
            a_u,
            math.sqrt(1.0 - a_u * a_u),
            it.sigma_u,
            *_second_order_discrete(it.L_v / v, dt, it.sigma_v),
            *_second_order_discrete(it.L_w / v, dt, it.sigma_w),
            math.cos(heading_rad),
            math.sin(heading_rad),
        ]
    )


class WindModel:
    """Mean wind, Dryden turbulence and gusts for one vehicle (seeded; see the module doc).

    Owns its own ``np.random.Generator``.  The kernel-side state (turbulence filter state and the
    currently held wind vector) lives in :attr:`kernel_state`.
    """

    def __init__(self, config: SimConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.mean = mean_wind_nwu(config.wind_speed, config.wind_dir_deg)
        chi = math.radians(config.wind_dir_deg)
        #: Direction the mean flow goes TO, in NWU [rad] (turbulence u axis), defined even for W = 0.
        self.heading = math.atan2(math.sin(chi), -math.cos(chi))
        self.active = config.wind_speed > 0.0 or config.turbulence != "none" or config.gusts
        self.update_period = max(WIND_UPDATE_PERIOD, config.dt)
        self.update_every = max(1, int(round(self.update_period / config.dt)))
        #: [x_u, x_v1, x_v2, x_w1, x_w2, vw_x, vw_y, vw_z]: filter state + held wind [m/s, NWU]
        #: (layout WIND_*).
        self.kernel_state = np.zeros(WIND_STATE_LEN)
        self.kernel_state[WIND_AIR : WIND_AIR + 3] = self.mean
        if config.turbulence != "none":
            # start the filters in their stationary distribution (no turn-on transient)
            it = dryden_intensity(config.turbulence, 0.0)
            v = max(config.wind_speed, 1.0)
            self.kernel_state[WIND_XU] = rng.standard_normal()
            for j, L in ((WIND_XV, it.L_v), (WIND_XW, it.L_w)):
                a = v / L
                self.kernel_state[j] = rng.standard_normal() / math.sqrt(4.0 * a**3)
                self.kernel_state[j + 1] = rng.standard_normal() / math.sqrt(4.0 * a)
        self._coef_key: tuple[float, float] | None = None
        self._coef = np.zeros(TURB_COEF_LEN)
        self._gusts: list[tuple[float, float, float, float, float]] = []
        self._gust_array = _NO_GUSTS
        self._t_forget = 0.0
        self._next_gust = self._draw_interval() if config.gusts else math.inf

    def _draw_interval(self) -> float:
        return float(self.rng.exponential(GUST_MEAN_INTERVAL))

    def noise(self, count: int) -> np.ndarray:
        """(count, 5) unit white noise for ``count`` turbulence updates (u: 1, v: 2, w: 2 columns)."""
        if self.config.turbulence == "none" or count == 0:
            return _NO_NOISE
        return self.rng.standard_normal((count, 5))

    def coefficients(self, altitude_m: float, airspeed: float) -> np.ndarray:
        """Turbulence coefficients for the current altitude [m] and air-relative speed [m/s].

        Recomputed only when the altitude moved by more than 0.25 m or the airspeed (floored at
        1 m/s) by more than 2 % since the last computation; otherwise the last vector is reused.
        """
        v = max(airspeed, 1.0)
        key = self._coef_key
        if key is None or abs(altitude_m - key[0]) > 0.25 or abs(v - key[1]) > 0.02 * key[1]:
            self._coef = dryden_coefficients(
                self.config.turbulence, altitude_m, v, self.update_period, self.heading
            )
            self._coef_key = (altitude_m, v)
        return self._coef

    def gusts_until(self, t_end: float) -> np.ndarray:
        """(k, 5) gust events [t_start, D, a_x, a_y, a_z] that may act before ``t_end`` [s]."""
        if not self.config.gusts:
            return _NO_GUSTS
        if self._next_gust > t_end:
            return self._gust_array
        while self._next_gust <= t_end:
            duration = float(self.rng.uniform(1.0, 3.0))
            amp = self.config.gust_amplitude * float(self.rng.uniform(0.5, 1.0))
            az = float(self.rng.uniform(0.0, 2.0 * math.pi))
            self._gusts.append((self._next_gust, duration, amp * math.cos(az), amp * math.sin(az), 0.0))
            self._next_gust += duration + self._draw_interval()
        self._gusts = [g for g in self._gusts if g[0] + g[1] >= self._t_forget]
        self._gust_array = np.array(self._gusts, dtype=float).reshape(-1, 5)
        return self._gust_array

    def forget_before(self, t: float) -> None:
        """Gusts that ended before ``t`` [s] are dropped at the next scheduling."""
        self._t_forget = t


_NO_NOISE = np.zeros((0, 5))
_NO_GUSTS = np.zeros((0, 5))
