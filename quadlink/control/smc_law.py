"""The per-channel sliding-mode law: equivalent control plus switching part (Eq. 4.9-4.11, 4.77-4.79).

For a channel  ẍ = f + g·u + Δ  (Eq. 4.1, 4.17-4.22) tracking r with e = x − r and s = ė + βe:

    u_l = (r̈ − β·ė − μ·s − f) / g          equivalent control (Eq. 4.10 / 4.77, rearranged)
    u_n = −k·sat(s/ε) / g                  switching part (Eq. 4.11 / 4.78, sat instead of s/‖s‖)
    u   = u_l + u_n                        (Eq. 4.9)

which gives ṡ = −μ·s − k·sat(s/ε) + Δ.  k comes from the channel's :class:`ModulationGain`,
asked *after* u_l is known (the adaptive laws use |u_l|, Eq. 4.71).

The sliding surface s = ė + β·e (Eq. 4.2, per channel Eq. 4.29, 4.35, 4.42, 4.50, 4.58, 4.66) uses
the thesis's error sign e = state − reference (Eq. 4.28); β > 0 [1/s], and on s = 0 the error
decays as e^(−βt).  sat clips s/ε to [−1, 1]; it replaces s/‖s‖ everywhere, including the position
loop (Eq. 4.32, 4.38): inside the boundary layer |s| < ε the switching term is the linear gain k/ε
on s (docs/thesis.md, "Discrete-time stability").  Both are written inline in :meth:`update`
(it runs six times per control step).
"""

from __future__ import annotations

from quadlink.control.api import ChannelOutput
from quadlink.control.modulation_gain import ModulationGain
from quadlink.control.params import ChannelParams

_new = tuple.__new__  # ChannelOutput(...) without the generated __new__'s Python frame


class SlidingModeChannel:
    """One SMC channel with a pluggable modulation gain (a ``ChannelLaw``).  Pure: no I/O, state only
    in the gain."""

    __slots__ = ("beta", "mu", "eps", "gain")

    def __init__(self, params: ChannelParams, gain: ModulationGain) -> None:
        self.beta = params.beta
        self.mu = params.mu
        self.eps = params.eps
        self.gain = gain

    def reset(self) -> None:
        self.gain.reset()

    def update(
        self, t: float, dt: float, e: float, edot: float, ref_acc: float, f: float, g: float
    ) -> ChannelOutput:
        """Step the channel.

        e, edot: error and its rate; ref_acc: r̈; f, g: drift and input gain of ẍ = f + g·u
        (g ≠ 0; the callers guard it).  Returns :class:`ChannelOutput`.
        """
        beta = self.beta
        s = edot + beta * e  # Eq. 4.2
        u_l = (ref_acc - beta * edot - self.mu * s - f) / g  # Eq. 4.10 / 4.77
        k = self.gain.update(t, dt, e, edot, s, u_l)
        x = s / self.eps  # sat(s/ε): clipped to [−1, 1] (module docstring)
        x = 1.0 if x > 1.0 else -1.0 if x < -1.0 else x
        u = u_l - k * x / g  # Eq. 4.9 + 4.11
        return _new(ChannelOutput, (u, u_l, k, s, e, edot))
