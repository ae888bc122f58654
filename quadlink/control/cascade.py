"""The SMC cascade of chapter 4: altitude → position → desired attitude → attitude.

Order within one step (docs/thesis.md, "Cascade order"):

1. altitude law (Eq. 4.46 / 4.100) with the *current* φ, θ gives U1;
2. position loop (Eq. 4.29-4.38) with that U1 gives the virtual commands τ_x, τ_y;
3. desired attitude (Eq. 4.25, 4.26) with the current ψ gives φ_d, θ_d, which the command filter
   smooths and differentiates (φ̇_d, φ̈_d, θ̇_d, θ̈_d); ψ_d and its derivatives come from the
   reference;
4. attitude laws (Eq. 4.54, 4.62, 4.70 / 4.106, 4.112, 4.118) give U2, U3, U4;
5. U1..U4 are saturated to what the nominal vehicle can do (``saturated`` says so).

The controller is pure (no I/O, no clock): time comes in as ``t`` (vehicle time), and its only
state is the command filter, the modulation gains and the last good command.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from quadlink.control.altitude import AltitudeLaw
from quadlink.control.attitude import AttitudeLaw
from quadlink.control.desired_attitude import CommandFilter, desired_attitude
from quadlink.control.modulation_gain import ModulationGain
from quadlink.control.params import ChannelParams
from quadlink.control.position import PositionLaw
from quadlink.control.smc_law import SlidingModeChannel
from quadlink.model import NominalModel
from quadlink.reference import RefSample

#: Longest step [s] the controller integrates its internal states over (a stalled link must not
#: make one huge adaptation step).
MAX_DT = 0.1

#: Plausibility envelope of the state (and reference): |position| [m], |velocity| [m/s],
#: |angle| [rad] (unwrapped yaw allowed), |angular rate| [rad/s].  Outside it, the input is treated
#: like a non-finite one (held command), so no law ever sees numbers that overflow its products.
STATE_ENVELOPE = (1e5, 1e3, 1e5, 1e3, 1e5, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3)
#: The same for the reference: pos (3) [m], vel (3), acc (3), yaw [rad], yaw rate, yaw acceleration.
REF_ENVELOPE = (1e5,) * 3 + (1e3,) * 3 + (1e3,) * 3 + (1e3, 1e3, 1e4)


def _floats(x: np.ndarray | Sequence[float]) -> list[float]:
    return x.tolist() if isinstance(x, np.ndarray) else [float(c) for c in x]


def _inside(values: list[float], envelope: tuple[float, ...]) -> bool:
    """All |v| ≤ bound (False for NaN, which fails every comparison)."""
    return all(abs(v) <= b for v, b in zip(values, envelope, strict=True))


@dataclass
class ControlOutput:
    """One controller step (model frame, SI).

    u (4,): U1 [N], U2, U3, U4 [N·m] after saturation; phi_d, theta_d [rad]: the filtered desired
    roll and pitch the attitude loop tracks; psi_d [rad]; gains (6,): k of the channels x, y, z, φ,
    θ, ψ; s, e, edot, u_l (6,): sliding variable, error, error rate and equivalent control per
    channel (u_l in the channel's input units: τ dimensionless, U1 N, U2..U4 N·m); phi_d_raw,
    theta_d_raw [rad]: Eq. 4.25/4.26 before the filter; saturated: an input was clipped to the
    vehicle's limits or the tilt limit was hit; held: the state or reference was not finite, so the
    last good command (or hover thrust) is repeated and nothing was updated.
    """

    u: np.ndarray
    phi_d: float
    theta_d: float
    psi_d: float
    gains: np.ndarray
    s: np.ndarray
    e: np.ndarray
    edot: np.ndarray = field(default_factory=lambda: np.zeros(6))
    u_l: np.ndarray = field(default_factory=lambda: np.zeros(6))
    phi_d_raw: float = 0.0
    theta_d_raw: float = 0.0
    saturated: bool = False
    held: bool = False


class Controller(Protocol):
    """What the flight loop needs from a controller."""

    name: str

    def update(self, t: float, state: np.ndarray, ref: RefSample) -> ControlOutput: ...

    def reset(self) -> None: ...


def input_limits(model: NominalModel) -> tuple[float, float, float, float]:
    """Bounds of |U1..U4| the nominal vehicle can produce [N, N·m] (Eq. 3.19/3.23).

    Each rotor gives 0..F_max = max_thrust/4; two rotors at F_max and two at 0 give the largest
    torque: U2, U3 ≤ (l/√2)·2F_max, U4 ≤ (d/b)·2F_max.
    """
    f2 = model.max_thrust / 2.0
    a = model.l / math.sqrt(2.0)
    return model.max_thrust, a * f2, a * f2, model.d / model.b * f2


class CascadeController:
    """Chapter 4's cascade with six pluggable modulation gains.

    model: nominal model (never the simulator's truth); channels: (β, μ, ε) for x, y, z, φ, θ, ψ;
    gains: the six :class:`ModulationGain` objects; cmd_filter_wn [rad/s]; max_tilt [rad];
    u1_min_frac: floor of U1 as a fraction of m·g when the position loop divides by it.
    """

    def __init__(
        self,
        model: NominalModel,
        channels: Sequence[ChannelParams],
        gains: Sequence[ModulationGain],
        *,
        cmd_filter_wn: float,
        max_tilt: float,
        u1_min_frac: float = 0.1,
        name: str = "cascade",
    ) -> None:
        if len(channels) != 6 or len(gains) != 6:
            raise ValueError(
                "the cascade needs 6 channel parameter sets and 6 gains (x, y, z, phi, theta, psi)"
            )
        self.name = name
        self.model = model
        self.gains = tuple(gains)
        ch = [SlidingModeChannel(p, g) for p, g in zip(channels, gains, strict=True)]
        self.max_tilt = max_tilt
        self.altitude = AltitudeLaw(ch[2], model.mass, model.g, math.cos(max_tilt) ** 2)
        self.position = PositionLaw(ch[0], ch[1], model.mass, u1_min_frac * model.hover_thrust)
        self.attitude = AttitudeLaw(ch[3], ch[4], ch[5], model)
        self.phi_filter = CommandFilter(cmd_filter_wn)
        self.theta_filter = CommandFilter(cmd_filter_wn)
        self.limits = input_limits(model)
        self.reset()

    def reset(self) -> None:
        self.altitude.reset()
        self.position.reset()
        self.attitude.reset()
        self.phi_filter.reset()
        self.theta_filter.reset()
        self._t_prev: float | None = None
        self._last: ControlOutput | None = None
        self._u_prev = np.array([self.model.hover_thrust, 0.0, 0.0, 0.0])

    def _held(self) -> ControlOutput:
        if self._last is not None:
            last = self._last
            return ControlOutput(
                last.u.copy(), last.phi_d, last.theta_d, last.psi_d, last.gains.copy(),
                last.s.copy(), last.e.copy(), last.edot.copy(), last.u_l.copy(),
                last.phi_d_raw, last.theta_d_raw, saturated=True, held=True,
            )  # fmt: skip
        z6 = np.zeros(6)
        u = np.array([self.model.hover_thrust, 0.0, 0.0, 0.0])
        return ControlOutput(u, 0.0, 0.0, 0.0, z6.copy(), z6.copy(), z6.copy(), saturated=True, held=True)

    def update(self, t: float, state: np.ndarray, ref: RefSample) -> ControlOutput:
        """One step at flight time t [s] from the model-frame state (12,) and the reference sample."""
        st = np.asarray(state, dtype=float)
        if st.shape != (12,) or not math.isfinite(t):
            return self._held()
        sv = st.tolist()
        try:
            p, v, a = _floats(ref.pos), _floats(ref.vel), _floats(ref.acc)
            rv = [*p, *v, *a, float(ref.yaw), float(ref.yaw_rate), float(ref.yaw_acc)]
        except (AttributeError, TypeError, ValueError):
            return self._held()
        if len(rv) != 12 or not (_inside(sv, STATE_ENVELOPE) and _inside(rv, REF_ENVELOPE)):
            return self._held()
        dt = 0.0 if self._t_prev is None else min(max(t - self._t_prev, 0.0), MAX_DT)
        x, xd, y, yd, z, zd, phi, phid, th, thd, psi, psid = sv
        u1_max, u2_max, u3_max, u4_max = self.limits

        # 1. altitude (Eq. 4.46 / 4.100), current attitude
        oz = self.altitude.update(t, dt, z, zd, p[2], v[2], a[2], phi, th)
        u1 = min(max(oz.u, 0.0), u1_max)
        sat = u1 != oz.u
        # 2. position loop (Eq. 4.29-4.38) with this step's U1
        ox, oy = self.position.update(
            t,
            dt,
            (x, xd, y, yd),
            (p[0], v[0], a[0], p[1], v[1], a[1]),
            u1,
        )
        # 3. desired attitude (Eq. 4.25, 4.26) + command filter
        phi_raw, th_raw, tilt_clamped = desired_attitude(ox.u, oy.u, psi, self.max_tilt)
        phi_ref = self.phi_filter.update(phi_raw, dt)
        th_ref = self.theta_filter.update(th_raw, dt)
        # 4. attitude (Eq. 4.54, 4.62, 4.70)
        omega_r = self.model.relative_rotor_speed(self._u_prev)
        o_phi, o_th, o_psi = self.attitude.update(
            t,
            dt,
            (phi, phid, th, thd, psi, psid),
            phi_ref,
            th_ref,
            (rv[9], rv[10], rv[11]),
            omega_r,
        )
        # 5. saturation to the vehicle's limits
        u2 = min(max(o_phi.u, -u2_max), u2_max)
        u3 = min(max(o_th.u, -u3_max), u3_max)
        u4 = min(max(o_psi.u, -u4_max), u4_max)
        sat = sat or tilt_clamped or u2 != o_phi.u or u3 != o_th.u or u4 != o_psi.u
        chans = (ox, oy, oz, o_phi, o_th, o_psi)
        out = ControlOutput(
            u=np.array([u1, u2, u3, u4]),
            phi_d=phi_ref[0],
            theta_d=th_ref[0],
            psi_d=rv[9],
            gains=np.array([c.k for c in chans]),
            s=np.array([c.s for c in chans]),
            e=np.array([c.e for c in chans]),
            edot=np.array([c.edot for c in chans]),
            u_l=np.array([c.u_l for c in chans]),
            phi_d_raw=phi_raw,
            theta_d_raw=th_raw,
            saturated=bool(sat),
        )
        if not (np.isfinite(out.u).all() and np.isfinite(out.gains).all()):  # never output NaN regardless
            return self._held()
        self._t_prev = t
        self._u_prev = out.u
        self._last = out
        return out
