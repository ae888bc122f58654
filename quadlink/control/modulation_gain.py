"""Modulation gains k_i(t) of the switching terms: the one part the five controllers differ in.

Every channel of the cascade (x, y, z, φ, θ, ψ) asks its :class:`ModulationGain` for k once per
control step, handing it the channel's signals.  SMC uses :class:`FixedGain` (Table 4.2), ASMC the
adaptive laws below, and chapter 5's networks (``quadlink.control.networks``) implement the same
protocol.

Units: k has the units of the channel's second derivative (m/s² for x, y, z; rad/s² for φ, θ, ψ):
the switching term is −k·sat(s/ε) in acceleration, divided by the input gain of the channel
(m/U1, m/cosφcosθ, I_x, I_y, I_z) to give the input (Eq. 4.32, 4.45, 4.53, 4.61, 4.69).

Determinism: each law's k is a function only of its parameters and the sequence of
(t, dt, e, ė, s, u_l) it has been given since :meth:`reset`, all of which the flight record logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


@runtime_checkable
class ModulationGain(Protocol):
    """A channel's modulation gain k ≥ 0."""

    def reset(self) -> None:
        """Return to the initial state (before the first step of a flight)."""
        ...

    def update(self, t: float, dt: float, e: float, edot: float, s: float, u_l: float) -> float:
        """Advance by ``dt`` [s] (time since the previous call; 0 on the first) and return k ≥ 0.

        t [s] flight time; e, edot: channel tracking error and its rate; s = ė + βe the sliding
        variable; u_l the channel's equivalent control in its input's units (τ_x,l, τ_y,l
        dimensionless; U1l [N]; U2l..U4l [N·m]) — Eq. 4.31, 4.37, 4.44, 4.52, 4.60, 4.68.
        """
        ...


@dataclass
class FixedGain:
    """Constant gain k (SMC, Table 4.2: k > ‖Δ‖)."""

    k: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.k) and self.k >= 0.0):
            raise ValueError(f"fixed gain must be finite and >= 0, got {self.k!r}")

    def reset(self) -> None:
        pass

    def update(self, t: float, dt: float, e: float, edot: float, s: float, u_l: float) -> float:
        return self.k


def _leak_step(kbar: float, dt: float, zeta1: float, drive: float) -> float:
    """Exact zero-order-hold step of k̄' = −ζ1·k̄ + drive over dt (stable for every dt ≥ 0)."""
    if dt <= 0.0:
        return kbar
    if zeta1 <= 0.0:
        new = kbar + dt * drive
        return new if math.isfinite(new) else kbar
    a = math.exp(-zeta1 * dt)
    new = kbar * a + (1.0 - a) * drive / zeta1
    return new if math.isfinite(new) else kbar  # a non-finite drive never corrupts the state


@dataclass
class ThesisAdaptiveGain:
    """The thesis's adaptive law (Eq. 4.71 and 4.79, per channel Eq. 4.90/4.91 ... 4.119/4.120).

        k̄' = −ζ1·k̄ + ζ2·ε0·|u_l|·|s|,     k = |u_l|·k̄ + η.

    Table 4.3: ζ1 = 200, ζ2 = 100, η = 0.9, ε0 = 0.003.  Integrated exactly over each step for a
    held input (so the law is a deterministic function of the logged e, ė, s, u_l and t).
    With these values the steady-state k − η = (ζ2 ε0/ζ1)·u_l²·|s| = 1.5e-3·u_l²·|s| is tiny
    (see docs/thesis.md and ``python -m gains.experiments.adaptive_gain``).
    """

    zeta1: float = 200.0
    zeta2: float = 100.0
    eta: float = 0.9
    eps0: float = 0.003
    kbar: float = 0.0

    def reset(self) -> None:
        self.kbar = 0.0

    def update(self, t: float, dt: float, e: float, edot: float, s: float, u_l: float) -> float:
        a_ul = abs(u_l)
        self.kbar = _leak_step(self.kbar, dt, self.zeta1, self.zeta2 * self.eps0 * a_ul * abs(s))  # Eq. 4.71
        return a_ul * self.kbar + self.eta  # Eq. 4.79


@dataclass
class TrackingAdaptiveGain:
    """Leakage adaptive law retuned so that k follows the disturbance magnitude (preset "tracking").

        k̄' = −ζ1·k̄ + ζ2·|s|,     k = clip(k_min + k̄, k_min, k_max).

    This is Eq. 4.71/4.79 with the factor ε0·|u_l| dropped (it made the drive vanish) and ζ1, ζ2
    retuned; the leakage (σ-modification) form is the classical one of adaptive SMC, e.g.
    Plestan, Shtessel, Brégeault, Poznyak, "New methodologies for adaptive sliding mode control",
    Int. J. Control 83(9):1907-1919, 2010 (their law k' = κ|s|sign(|s|−ε_a) is an integrator, not a
    function of the current (e, ė); the leakage keeps k a low-pass image of |s|, which a static
    network k(e, ė) can learn — chapter 5).  Inside the boundary layer, a steady disturbance Δ
    gives |s| ≈ ε|Δ|/k, hence k(k − k_min) ≈ (ζ2/ζ1)·ε·|Δ|: k rises and falls with |Δ|.
    ``k_max`` bounds k for the discrete-time stability condition T·(μ + k_max/ε) < 1.
    """

    k_min: float
    zeta1: float
    zeta2: float
    k_max: float
    kbar: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.k_min <= self.k_max) or self.zeta1 < 0.0 or self.zeta2 < 0.0:
            raise ValueError("tracking gain needs 0 <= k_min <= k_max and zeta1, zeta2 >= 0")

    def reset(self) -> None:
        self.kbar = 0.0

    def update(self, t: float, dt: float, e: float, edot: float, s: float, u_l: float) -> float:
        kb = _leak_step(self.kbar, dt, self.zeta1, self.zeta2 * abs(s))
        top = self.k_max - self.k_min
        self.kbar = 0.0 if kb < 0.0 else top if kb > top else kb  # clip(kb, 0, k_max − k_min)
        return self.k_min + self.kbar
