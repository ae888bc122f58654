"""Altitude law: total thrust U1 (Eq. 4.39-4.46 SMC, 4.97-4.102 ASMC).

z̈ = −g + (cosφ·cosθ)·U1/m + Δ_z (Eq. 4.39)  →  f = −g, input gain cosφcosθ/m.
Runs first in the cascade, with the *current* attitude (φ, θ); the position loop then uses its U1.
"""

from __future__ import annotations

import math

from quadlink.control.api import ChannelLaw, ChannelOutput


class AltitudeLaw:
    """U1 [N] from the altitude error.  ``min_tilt_cos`` guards the division by cosφcosθ."""

    __slots__ = ("channel", "mass", "g", "min_tilt_cos")

    def __init__(self, channel: ChannelLaw, mass: float, g: float, min_tilt_cos: float) -> None:
        self.channel = channel
        self.mass = mass
        self.g = g
        self.min_tilt_cos = min_tilt_cos

    def reset(self) -> None:
        self.channel.reset()

    def update(
        self,
        t: float,
        dt: float,
        z: float,
        zdot: float,
        z_d: float,
        zdot_d: float,
        zddot_d: float,
        phi: float,
        theta: float,
    ) -> ChannelOutput:
        """Returns the channel output with u = U1 (unsaturated) [N]."""
        cc = math.cos(phi) * math.cos(theta)
        lo = self.min_tilt_cos
        cc = lo if lo > cc else cc  # max(cc, lo): guard of 1/(cosφcosθ), docs/thesis.md
        e3 = z - z_d  # Eq. 4.40
        e3d = zdot - zdot_d
        return self.channel.update(t, dt, e3, e3d, zddot_d, -self.g, cc / self.mass)  # Eq. 4.44-4.46
