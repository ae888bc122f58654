"""Super-twisting sliding-mode channel (``stsmc``): a chattering-free second-order SMC in the same
cascade as the thesis's laws.  Not the thesis's controller (docs/thesis.md lists it as a baseline).

References: A. Levant, "Sliding order and sliding accuracy in sliding mode control", Int. J. Control
58(6):1247-1263, 1993 (the algorithm and the sufficient gain condition used here); J. A. Moreno and
M. Osorio, "Strict Lyapunov functions for the super-twisting algorithm", IEEE Trans. Automatic
Control 57(4):1035-1040, 2012 (a Lyapunov proof of finite-time convergence and robustness).

For one channel ẍ = f + g·u + Δ (Eq. 4.1) with e = x − r and the thesis's surface s = ė + βe (Eq. 4.2):

    u = (r̈ − β·ė − f + v)/g,     v = −k1·|s|^(1/2)·sign(s) + w,     ẇ = −k2·sign(s),

so that ṡ = v + Δ (ṡ = ë + βė).  With ζ = w + Δ this is the super-twisting algorithm
ṡ = −k1|s|^(1/2) sign(s) + ζ, ζ̇ = −k2 sign(s) + Δ̇: if |Δ̇| ≤ C, then k2 > C and
k1² ≥ 4C(k2 + C)/(k2 − C) give s = ṡ = 0 in finite time (Levant 1993); w converges to −Δ (the
integral term is the disturbance estimate), and the command u is continuous — the discontinuity
sits behind the integrator.  :func:`levant_gains` gives (k1, k2) from C.

Sampled-data form (control period T = dt of the step, command held).  Near s = 0 the local gain
k1/(2√|s|) of the square-root term is unbounded, so any loop delay turns it into a limit cycle: the
sampling alone gives a period-2 oscillation of amplitude ≈ (k1·T/2)², and the position channels,
which act through the command filter's lag 2/ω_n (plus T/2 of hold), oscillate at a few hertz with
the attitude swinging by degrees (measured: ``tests/test_control_laws.py::
test_super_twisting_layer_removes_the_limit_cycle``).  So inside a layer |s| < δ both
discontinuous functions are replaced by their continuous extensions, |s|^(1/2)·sign(s) → s/√δ and
sign(s) → s/δ, with √δ chosen so that the local gain a = k1/√δ meets the same criteria as the SMC
channels' boundary layer (:mod:`quadlink.control.limits`): a·T ≤ P = 0.5 (discrete) and, with a
channel lag τ (x, y: 2/ω_n; z, φ, θ, ψ: 0), a·(τ + T/2) ≤ π/4 (separation):

    √δ = k1·max(T/P, (τ + T/2)/(π/4))

It tends to the exact law as T, τ → 0.  Inside the layer the position channels become a PI law on s
whose gains do not depend on C (k1/√δ and k2/δ are fixed by the lag): what the lagged position loop
can use, whatever the disturbance bound.

    w[n] = clip(w[n−1] − T·k2·σ(s[n−1]), −w_max, w_max),   v[n] = −k1·ρ(s[n]) + w[n]
    ρ(s) = |s|^(1/2) sign(s) (|s| ≥ δ), s/√δ (|s| < δ);   σ(s) = sign(s) (|s| ≥ δ), s/δ (|s| < δ)

w uses the σ applied during the past period; the clip is an anti-windup bound (w need never exceed
the largest disturbance the channel can cancel).  Outside the layer this is Levant's algorithm.

Units: s in m/s (x, y, z) or rad/s (φ, θ, ψ); k1 [(s-units)^(1/2)/s], k2 and C [s-units/s²],
w, w_max [s-units/s] (accelerations).  ``ChannelOutput.k`` reports |w| (the law has no switching
gain; |w| is the magnitude of the disturbance it is cancelling).
"""

from __future__ import annotations

import math
from typing import Any

from quadlink.control.api import ChannelOutput
from quadlink.control.limits import DISCRETE_PRODUCT, SEPARATION_PHASE
from quadlink.control.params import ControllerParams, ParamsError
from quadlink.model import NominalModel


def levant_gains(c: float, ratio: float = 2.0) -> tuple[float, float]:
    """(k1, k2) for a disturbance-rate bound |Δ̇| ≤ C: k2 = ratio·C (ratio > 1) and the smallest k1
    of Levant's condition, k1 = sqrt(4C(k2 + C)/(k2 − C))."""
    if not (math.isfinite(c) and c > 0 and math.isfinite(ratio) and ratio > 1):
        raise ParamsError(f"levant_gains needs C > 0 and ratio > 1, got C={c!r}, ratio={ratio!r}")
    k2 = ratio * c
    return math.sqrt(4.0 * c * (k2 + c) / (k2 - c)), k2


class SuperTwistingChannel:
    """One super-twisting channel (a :class:`~quadlink.control.api.ChannelLaw`); state: w, σ(s)."""

    __slots__ = ("beta", "k1", "k2", "w_max", "lag", "w", "_sign")

    def __init__(self, beta: float, k1: float, k2: float, w_max: float, lag: float = 0.0) -> None:
        for key, v in (("beta", beta), ("k1", k1), ("k2", k2), ("w_max", w_max)):
            if not (math.isfinite(v) and v > 0):
                raise ParamsError(f"super-twisting {key} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(lag) and lag >= 0):
            raise ParamsError(f"super-twisting lag must be a finite number >= 0 [s], got {lag!r}")
        self.beta, self.k1, self.k2, self.w_max, self.lag = beta, k1, k2, w_max, lag
        self.reset()

    def reset(self) -> None:
        self.w = 0.0
        self._sign = 0.0

    def update(
        self, t: float, dt: float, e: float, edot: float, ref_acc: float, f: float, g: float
    ) -> ChannelOutput:
        """Step the channel (module docstring).  dt [s] since the previous call (0 on the first)."""
        k1 = self.k1
        if dt > 0.0:
            w = self.w - dt * self.k2 * self._sign
            self.w = min(max(w, -self.w_max), self.w_max)
        s = edot + self.beta * e  # Eq. 4.2
        root_delta = k1 * max(dt / DISCRETE_PRODUCT, (self.lag + 0.5 * dt) / SEPARATION_PHASE)  # √δ
        a = abs(s)
        if a >= root_delta * root_delta and a > 0.0:
            sign = 1.0 if s > 0.0 else -1.0
            rho = math.sqrt(a) * sign
        elif a > 0.0:  # |s| < δ (δ > 0): the continuous extensions s/√δ and s/δ
            rho = s / root_delta
            sign = rho / root_delta
        else:
            rho = sign = 0.0
        self._sign = sign
        u_l = (ref_acc - self.beta * edot - f) / g  # equivalent control (Eq. 4.10 without μ)
        v = -k1 * rho + self.w
        return ChannelOutput(u_l + v / g, u_l, abs(self.w), s, e, edot)


def stsmc(model: NominalModel, params: ControllerParams, **kw: Any) -> Any:
    """The cascade with six super-twisting channels (``[stsmc]`` of the parameters)."""
    from quadlink.control.factory import _no_options, cascade

    _no_options("stsmc", kw)
    p = params.stsmc
    lag = 2.0 / params.cmd_filter_wn  # the position channels act through the command filter
    lags = (lag, lag, 0.0, 0.0, 0.0, 0.0)
    laws = [SuperTwistingChannel(*c) for c in zip(p.beta, p.k1, p.k2, p.w_max, lags, strict=True)]
    return cascade("stsmc", model, params, laws)
