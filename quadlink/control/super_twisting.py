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

Sampled-data form (control period T, command held).  Near s = 0 the local gain k1/(2√|s|) of the
square-root term is unbounded, so any loop delay turns it into a limit cycle: the sampling alone
gives a period-2 oscillation of amplitude ≈ (k1·T/2)², and the position channels, which act through
the command filter (plus T/2 of hold), oscillate at a few hertz with the attitude swinging by
degrees (``tests/test_control_baselines.py::test_super_twisting_layer_removes_the_limit_cycle``).
So inside a boundary layer |s| < δ (``[stsmc] layer``) both discontinuous functions are replaced by
their continuous extensions, |s|^(1/2)·sign(s) → s/√δ and sign(s) → s/δ: inside it the channel is a
PI law on s with gains a = k1/√δ and k2/δ, outside it Levant's algorithm, and δ → 0 is the exact law:

    w[n] = clip(w[n−1] − T·k2·σ(s[n−1]), −w_max, w_max),   v[n] = −k1·ρ(s[n]) + w[n]
    ρ(s) = |s|^(1/2) sign(s) (|s| ≥ δ), s/√δ (|s| < δ);   σ(s) = sign(s) (|s| ≥ δ), s/δ (|s| < δ)

w uses the σ applied during the past period; the clip is an anti-windup bound (w need never exceed
the largest disturbance the channel can cancel).  :func:`layer_width` gives the δ at which a meets
the SMC channels' boundary-layer criteria (:mod:`quadlink.control.limits`): a·T ≤ 0.5 (discrete)
and, for the position channels, which act through the command filter, a ≤ a_sep (45° of phase
margin, separation); the presets use it at 250 Hz.  δ is fixed, so the aggressiveness knob
(k1 × √c, k2 × c) moves a and k2/δ too — and beyond the criteria brings the limit cycle back, the
trade-off a gain front shows.

Units: s in m/s (x, y, z) or rad/s (φ, θ, ψ); k1 [(s-units)^(1/2)/s], k2 and C [s-units/s²],
w, w_max [s-units/s] (accelerations).  ``ChannelOutput.k`` reports |w| (the law has no switching
gain; |w| is the magnitude of the disturbance it is cancelling).
"""

from __future__ import annotations

import math
from typing import Any

from quadlink.control.api import ChannelOutput
from quadlink.control.limits import DISCRETE_PRODUCT, separation_rate
from quadlink.control.params import ControllerParams, ParamsError
from quadlink.model import NominalModel

_new = tuple.__new__


def levant_gains(c: float, ratio: float = 2.0) -> tuple[float, float]:
    """(k1, k2) for a disturbance-rate bound |Δ̇| ≤ C: k2 = ratio·C (ratio > 1) and the smallest k1
    of Levant's condition, k1 = sqrt(4C(k2 + C)/(k2 − C))."""
    if not (math.isfinite(c) and c > 0 and math.isfinite(ratio) and ratio > 1):
        raise ParamsError(f"levant_gains needs C > 0 and ratio > 1, got C={c!r}, ratio={ratio!r}")
    k2 = ratio * c
    return math.sqrt(4.0 * c * (k2 + c) / (k2 - c)), k2


class SuperTwistingChannel:
    """One super-twisting channel (a :class:`~quadlink.control.api.ChannelLaw`); state: w, σ(s)."""

    __slots__ = ("beta", "k1", "k2", "w_max", "layer", "root_layer", "w", "_sign")

    def __init__(self, beta: float, k1: float, k2: float, w_max: float, layer: float = 0.0) -> None:
        for key, v in (("beta", beta), ("k1", k1), ("k2", k2), ("w_max", w_max)):
            if not (math.isfinite(v) and v > 0):
                raise ParamsError(f"super-twisting {key} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(layer) and layer >= 0):
            raise ParamsError(f"super-twisting layer must be a finite number >= 0, got {layer!r}")
        self.beta, self.k1, self.k2, self.w_max, self.layer = beta, k1, k2, w_max, layer
        self.root_layer = math.sqrt(layer)
        self.reset()

    def reset(self) -> None:
        self.w = 0.0
        self._sign = 0.0

    def update(
        self, t: float, dt: float, e: float, edot: float, ref_acc: float, f: float, g: float
    ) -> ChannelOutput:
        """Step the channel (module docstring).  dt [s] since the previous call (0 on the first)."""
        if dt > 0.0:
            w = self.w - dt * self.k2 * self._sign
            w_max = self.w_max  # > 0: clip to [−w_max, w_max] (conditionals, the result of min(max()))
            self.w = -w_max if w < -w_max else w_max if w > w_max else w
        s = edot + self.beta * e  # Eq. 4.2
        a = abs(s)
        if a >= self.layer and a > 0.0:
            sign = 1.0 if s > 0.0 else -1.0
            rho = math.sqrt(a) * sign
        elif a > 0.0:  # |s| < δ: the continuous extensions s/√δ and s/δ
            rho = s / self.root_layer
            sign = rho / self.root_layer
        else:
            rho = sign = 0.0
        self._sign = sign
        u_l = (ref_acc - self.beta * edot - f) / g  # equivalent control (Eq. 4.10 without μ)
        v = -self.k1 * rho + self.w
        return _new(ChannelOutput, (u_l + v / g, u_l, abs(self.w), s, e, edot))  # ChannelOutput(...)


def layer_width(k1: float, rate: float, cmd_filter_wn: float | None = None) -> float:
    """δ [s-units] at which the layer's local gain a = k1/√δ meets a·T ≤ 0.5 at control rate
    ``rate`` [Hz] and, for a position channel (``cmd_filter_wn`` [rad/s] given), a ≤ a_sep
    (:func:`quadlink.control.limits.separation_rate`): the larger of the two δ."""
    a_max = DISCRETE_PRODUCT * rate
    if cmd_filter_wn is not None:
        a_max = min(a_max, separation_rate(cmd_filter_wn, rate))
    return (k1 / a_max) ** 2


def stsmc(model: NominalModel, params: ControllerParams, **kw: Any) -> Any:
    """The cascade with six super-twisting channels (``[stsmc]`` of the parameters)."""
    from quadlink.control.factory import _no_options, cascade

    _no_options("stsmc", kw)
    p = params.stsmc
    laws = [SuperTwistingChannel(*c) for c in zip(p.beta, p.k1, p.k2, p.w_max, p.layer, strict=True)]
    return cascade("stsmc", model, params, laws)
