"""Attitude laws: torques U2, U3, U4 (Eq. 4.47-4.70 SMC, 4.103-4.120 ASMC).

Euler-angle dynamics of the nominal model (Eq. 4.20-4.22, 3.39), model frame (FLU body):

    φ̈ = θ̇ψ̇(I_y − I_z)/I_x − (I_r/I_x)·θ̇·Ω + U2/I_x
    θ̈ = φ̇ψ̇(I_z − I_x)/I_y − (I_r/I_y)·φ̇·Ω + U3/I_y
    ψ̈ = φ̇θ̇(I_x − I_y)/I_z + U4/I_z

Ω is the nominal relative rotor speed of the previous command (Eq. 3.24/3.25).  The yaw error is
wrapped to [−π, π) so a reference across ±π does not command a full turn.
"""

from __future__ import annotations

from quadlink.control.api import ChannelLaw, ChannelOutput
from quadlink.frames import wrap_pi
from quadlink.model import NominalModel


class AttitudeLaw:
    """Roll, pitch and yaw channels.  References: (angle, rate, acceleration) each."""

    __slots__ = ("roll", "pitch", "yaw", "Ix", "Iy", "Iz", "Ir", "_inv")

    def __init__(
        self,
        roll: ChannelLaw,
        pitch: ChannelLaw,
        yaw: ChannelLaw,
        model: NominalModel,
    ) -> None:
        self.roll, self.pitch, self.yaw = roll, pitch, yaw
        self.Ix, self.Iy, self.Iz, self.Ir = model.Ix, model.Iy, model.Iz, model.Ir
        self._inv = (1.0 / model.Ix, 1.0 / model.Iy, 1.0 / model.Iz)  # the input gains 1/I

    def reset(self) -> None:
        self.roll.reset()
        self.pitch.reset()
        self.yaw.reset()

    def update(
        self,
        t: float,
        dt: float,
        att: tuple[float, float, float, float, float, float],
        phi_ref: tuple[float, float, float],
        theta_ref: tuple[float, float, float],
        psi_ref: tuple[float, float, float],
        omega_r: float,
    ) -> tuple[ChannelOutput, ChannelOutput, ChannelOutput]:
        """att = (φ, φ̇, θ, θ̇, ψ, ψ̇); returns the three channels with u = U2, U3, U4 [N·m]."""
        phi, phid, th, thd, psi, psid = att
        Ix, Iy, Iz, Ir = self.Ix, self.Iy, self.Iz, self.Ir
        gx, gy, gz = self._inv
        f_phi = thd * psid * (Iy - Iz) / Ix - Ir / Ix * thd * omega_r  # Eq. 4.20
        f_th = phid * psid * (Iz - Ix) / Iy - Ir / Iy * phid * omega_r  # Eq. 4.21
        f_psi = phid * thd * (Ix - Iy) / Iz  # Eq. 4.22
        o_phi = self.roll.update(
            t, dt, phi - phi_ref[0], phid - phi_ref[1], phi_ref[2], f_phi, gx
        )  # Eq. 4.54
        o_th = self.pitch.update(
            t, dt, th - theta_ref[0], thd - theta_ref[1], theta_ref[2], f_th, gy
        )  # Eq. 4.62
        e6 = wrap_pi(psi - psi_ref[0])  # Eq. 4.64, wrapped
        o_psi = self.yaw.update(t, dt, e6, psid - psi_ref[1], psi_ref[2], f_psi, gz)  # Eq. 4.70
        return o_phi, o_th, o_psi
