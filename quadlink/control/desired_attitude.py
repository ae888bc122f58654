"""Desired roll and pitch from the position loop's virtual commands (Eq. 4.23-4.26), and the
command filter that gives their first and second derivatives.

Frames: model frame (NWU world, FLU body, Z-Y-X Euler angles), radians.
"""

from __future__ import annotations

import math


def virtual_commands(phi: float, theta: float, psi: float) -> tuple[float, float]:
    """τ_xx, τ_yy of an attitude (Eq. 4.23, 4.24): the x and y components of R·e3."""
    cph, sph = math.cos(phi), math.sin(phi)
    sth = math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return cph * sth * cps + sph * sps, cph * sth * sps - sph * cps


def desired_attitude(tau_x: float, tau_y: float, psi: float, max_tilt: float) -> tuple[float, float, bool]:
    """φ_d, θ_d [rad] from the virtual commands τ_x, τ_y and the yaw ψ [rad] (Eq. 4.25, 4.26).

    The arcsin arguments are clamped to ±sin(max_tilt), so |φ_d|, |θ_d| ≤ max_tilt and the arcsin
    is always defined (the thesis leaves its domain open).  Returns (φ_d, θ_d, clamped).
    Non-finite inputs give (0, 0, True).
    """
    lim = math.sin(max_tilt)
    sps, cps = math.sin(psi), math.cos(psi)
    a = sps * tau_x - cps * tau_y  # Eq. 4.25 argument
    if not math.isfinite(a):
        return 0.0, 0.0, True
    clamped = abs(a) > lim
    nlim = -lim
    a = nlim if nlim > a else a  # min(max(a, −lim), lim) as conditionals: the same result, two calls less
    a = lim if lim < a else a
    phi_d = math.asin(a)
    b = (cps * tau_x + sps * tau_y) / math.cos(phi_d)  # Eq. 4.26 argument; cos φ_d ≥ cos(max_tilt) > 0
    if not math.isfinite(b):
        return phi_d, 0.0, True
    if abs(b) > lim:
        clamped = True
        b = nlim if nlim > b else b  # min(max(b, −lim), lim)
        b = lim if lim < b else b
    return phi_d, math.asin(b), clamped


class CommandFilter:
    """Critically damped second-order command filter, ÿ = ω²(u − y) − 2ω·ẏ.

    Gives the filtered command y and its exact derivatives ẏ, ÿ from the filter's own states,
    which is how φ̇_d, φ̈_d, θ̇_d, θ̈_d of Eq. 4.52/4.60 are obtained (the thesis does not say).
    Each step holds u over dt and propagates the states with the closed-form solution
    y − u = (d0 + (v0 + ω d0)·τ)·e^(−ωτ), so it is exact and unconditionally stable for any dt.
    ω [rad/s]; the group delay at low frequency is 2/ω.
    """

    __slots__ = ("wn", "y", "v", "_init")

    def __init__(self, wn: float) -> None:
        if not (wn > 0 and math.isfinite(wn)):
            raise ValueError(f"command filter natural frequency must be > 0, got {wn!r}")
        self.wn = wn
        self.reset()

    def reset(self) -> None:
        self.y = 0.0
        self.v = 0.0
        self._init = False

    def update(self, u: float, dt: float) -> tuple[float, float, float]:
        """Hold u over dt [s], return (y, ẏ, ÿ) at the end of the step.  First call: y = u, ẏ = 0."""
        w = self.wn
        if not self._init:
            self.y, self.v, self._init = u, 0.0, True
        elif dt > 0.0:
            d0 = self.y - u
            c = self.v + w * d0
            ex = math.exp(-w * dt)
            self.y = u + (d0 + c * dt) * ex
            self.v = (self.v - w * c * dt) * ex
        acc = w * w * (u - self.y) - 2.0 * w * self.v
        return self.y, self.v, acc
