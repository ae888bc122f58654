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

import numpy as np

from quadlink.control.altitude import AltitudeLaw
from quadlink.control.api import AttitudeCommand, ChannelLaw, Controller, ControlOutput
from quadlink.control.attitude import AttitudeLaw
from quadlink.control.desired_attitude import CommandFilter, desired_attitude
from quadlink.control.modulation_gain import ModulationGain
from quadlink.control.params import ChannelParams
from quadlink.control.position import PositionLaw
from quadlink.control.smc_law import SlidingModeChannel
from quadlink.model import NominalModel
from quadlink.reference import RefSample

__all__ = ["CascadeController", "ControlOutput", "Controller", "input_limits"]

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
    u1_min_frac: floor of U1 as a fraction of m·g when the position loop divides by it;
    laws: six :class:`~quadlink.control.api.ChannelLaw` objects instead of SMC channels built from
    ``channels`` and ``gains`` (then those two may be empty).

    Diagnostics of every step (``ControlOutput.diagnostics``): ``gains``, ``s``, ``e``, ``edot``,
    ``u_l`` (6 each, channels x, y, z, φ, θ, ψ), ``phi_d_raw``, ``theta_d_raw`` (Eq. 4.25/4.26
    before the command filter) [rad].
    """

    outputs: frozenset[str] = frozenset({"actuator", "attitude"})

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
        laws: Sequence[ChannelLaw] | None = None,
    ) -> None:
        if laws is not None:
            if len(laws) != 6:
                raise ValueError("the cascade needs 6 channel laws (x, y, z, phi, theta, psi)")
            ch = list(laws)
        else:
            if len(channels) != 6 or len(gains) != 6:
                raise ValueError(
                    "the cascade needs 6 channel parameter sets and 6 gains (x, y, z, phi, theta, psi)"
                )
            ch = [SlidingModeChannel(p, g) for p, g in zip(channels, gains, strict=True)]
        self.name = name
        self.model = model
        self.gains = tuple(gains)
        self.laws = tuple(ch)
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
        last = self._last
        if last is not None and last.u is not None:
            return ControlOutput(last.u.copy(), last.attitude, last.diagnostics, saturated=True, held=True)
        z6 = np.zeros(6)
        hover = self.model.hover_thrust
        diag: dict[str, float | np.ndarray] = {
            "gains": z6, "s": z6, "e": z6, "edot": z6, "u_l": z6, "phi_d_raw": 0.0, "theta_d_raw": 0.0,
        }  # fmt: skip
        return ControlOutput(
            np.array([hover, 0.0, 0.0, 0.0]), AttitudeCommand(0.0, 0.0, 0.0, hover), diag, True, True
        )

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
        gains = np.array([c.k for c in chans])
        diag: dict[str, float | np.ndarray] = {
            "gains": gains,
            "s": np.array([c.s for c in chans]),
            "e": np.array([c.e for c in chans]),
            "edot": np.array([c.edot for c in chans]),
            "u_l": np.array([c.u_l for c in chans]),
            "phi_d_raw": phi_raw,
            "theta_d_raw": th_raw,
        }
        u = np.array([u1, u2, u3, u4])
        out = ControlOutput(u, AttitudeCommand(phi_ref[0], th_ref[0], rv[9], u1), diag, bool(sat))
        if not (np.isfinite(u).all() and np.isfinite(gains).all()):  # never output NaN regardless
            return self._held()
        self._t_prev = t
        self._u_prev = u
        self._last = out
        return out
