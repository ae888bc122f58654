"""Position loop: virtual commands τ_x, τ_y (Eq. 4.27-4.38, ASMC 4.87-4.96).

ẍ = τ_x·U1/m + Δ_x (Eq. 4.27, with the thesis's typo U_4 read as U_1) and ẏ likewise (Eq. 4.33):
f = 0, input gain U1/m, where U1 is the altitude law's output of the same step.
"""

from __future__ import annotations

from quadlink.control.api import ChannelLaw, ChannelOutput


class PositionLaw:
    """τ_x, τ_y (dimensionless) from x, y errors.  ``u1_min`` [N] floors U1 in the division."""

    __slots__ = ("x", "y", "mass", "u1_min")

    def __init__(self, x: ChannelLaw, y: ChannelLaw, mass: float, u1_min: float) -> None:
        self.x = x
        self.y = y
        self.mass = mass
        self.u1_min = u1_min

    def reset(self) -> None:
        self.x.reset()
        self.y.reset()

    def update(
        self,
        t: float,
        dt: float,
        state_xy: tuple[float, float, float, float],
        ref_xy: tuple[float, ...],
        u1: float,
    ) -> tuple[ChannelOutput, ChannelOutput]:
        """state_xy = (x, ẋ, y, ẏ); ref_xy = (x_d, ẋ_d, ẍ_d, y_d, ẏ_d, ÿ_d); u1 = U1 [N]."""
        x, xd, y, yd = state_xy
        lo = self.u1_min
        g_in = (
            lo if lo > u1 else u1
        ) / self.mass  # max(U1, u1_min): guard of m/U1 (Eq. 4.31), docs/thesis.md
        ox = self.x.update(t, dt, x - ref_xy[0], xd - ref_xy[1], ref_xy[2], 0.0, g_in)  # Eq. 4.28-4.32
        oy = self.y.update(t, dt, y - ref_xy[3], yd - ref_xy[4], ref_xy[5], 0.0, g_in)  # Eq. 4.34-4.38
        return ox, oy
