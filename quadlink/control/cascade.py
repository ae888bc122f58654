"""The SMC cascade of chapter 4: altitude → position → desired attitude → attitude.

Order within one step (docs/thesis.md, "Cascade order"):

1. altitude law (Eq. 4.46 / 4.100) with the *current* φ, θ gives U1;
2. position loop (Eq. 4.29-4.38) with that U1 gives the virtual commands τ_x, τ_y;
3. desired attitude (Eq. 4.25, 4.26) with the current ψ gives φ_d, θ_d, which the command filter
   smooths and differentiates (φ̇_d, φ̈_d, θ̇_d, θ̈_d); ψ_d and its derivatives come from the
   reference;
4. attitude laws (Eq. 4.54, 4.62, 4.70 / 4.106, 4.112, 4.118) give U2, U3, U4;
5. with ``input_clamp``, U1..U4 are saturated to what the nominal vehicle can do (``saturated``
   says so); without it (the thesis's ideal actuators) they are sent as computed.

Each of the six channels is a :class:`~quadlink.control.api.ChannelLaw` (an SMC channel with a
modulation gain, a super-twisting channel, or a law of one's own).  The controller is pure (no
I/O, no clock): time comes in as ``t`` (vehicle time), and its only state is the command filter,
the channel laws and the last good command.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from quadlink.control.altitude import AltitudeLaw
from quadlink.control.api import AttitudeCommand, ChannelLaw, Controller, ControlOutput, hold
from quadlink.control.attitude import AttitudeLaw
from quadlink.control.desired_attitude import CommandFilter, desired_attitude
from quadlink.control.position import PositionLaw
from quadlink.frames import wrap_pi
from quadlink.model import NominalModel
from quadlink.reference import RefSample

__all__ = ["CascadeController", "ControlOutput", "Controller", "Prefetch", "input_limits", "usable_inputs"]

#: Longest step [s] the controller integrates its internal states over (a stalled link must not
#: make one huge adaptation step).
MAX_DT = 0.1

#: prefetch(channels, e, ė) -> None (CascadeController); channel indices x 0, y 1, z 2, φ 3, θ 4, ψ 5
Prefetch = Callable[[tuple[int, ...], tuple[float, ...], tuple[float, ...]], None]
_STAGE_A: tuple[int, ...] = (0, 1, 2, 5)
_STAGE_B: tuple[int, ...] = (3, 4)

#: Plausibility envelope of the state and the reference (:func:`_inside`): outside it the input is
#: treated like a non-finite one (held command), so no law ever sees numbers that overflow its
#: products.  Sum of |positions| [m] and |angles| [rad] (and of the reference's 12 values):
POSITION_ENVELOPE = 1e5
#: Sum of |velocities| [m/s] and |angular rates| [rad/s]:
RATE_ENVELOPE = 1e3


def _floats(x: np.ndarray | Sequence[float]) -> list[float]:
    return x.tolist() if isinstance(x, np.ndarray) else [float(c) for c in x]


def _inside(sv: list[float], rv: list[float]) -> bool:
    """The state and reference inside the plausibility envelope (False for NaN or ±inf, which fail
    every comparison): Σ|positions| + Σ|angles| ≤ 1e5 (unwrapped yaw allowed), Σ|velocities| +
    Σ|rates| ≤ 1e3, Σ|reference| ≤ 1e5 — sums, so that one comparison per group does it."""
    x, xd, y, yd, z, zd, phi, phid, th, thd, psi, psid = sv
    return (
        abs(x) + abs(y) + abs(z) + abs(phi) + abs(th) + abs(psi) <= POSITION_ENVELOPE
        and abs(xd) + abs(yd) + abs(zd) + abs(phid) + abs(thd) + abs(psid) <= RATE_ENVELOPE
        and sum(map(abs, rv)) <= POSITION_ENVELOPE
    )


_ndarray = np.ndarray


def usable_inputs(t: float, state: np.ndarray, ref: RefSample) -> tuple[list[float], list[float]] | None:
    """(state as 12 floats, reference as 12 floats x_d, y_d, z_d, ẋ_d, ..., z̈_d, ψ_d, ψ̇_d, ψ̈_d), or
    None when the time, state or reference is malformed, non-finite or outside the envelope (the
    controller then holds its last good command)."""
    try:
        sv = state.tolist() if type(state) is _ndarray else _floats(state)
        pos, vel, acc = ref.pos, ref.vel, ref.acc
        if type(pos) is _ndarray and type(vel) is _ndarray and type(acc) is _ndarray:  # RefSample's own
            rv = pos.tolist() + vel.tolist() + acc.tolist()
        else:
            rv = [*_floats(pos), *_floats(vel), *_floats(acc)]
        rv += (float(ref.yaw), float(ref.yaw_rate), float(ref.yaw_acc))
    except (AttributeError, TypeError, ValueError):
        return None
    if len(sv) != 12 or len(rv) != 12 or not (math.isfinite(t) and _inside(sv, rv)):
        return None
    return sv, rv


def input_limits(model: NominalModel) -> tuple[float, float, float, float]:
    """Bounds of |U1..U4| the nominal vehicle can produce [N, N·m] (Eq. 3.19/3.23).

    Each rotor gives 0..F_max = max_thrust/4; two rotors at F_max and two at 0 give the largest
    torque: U2, U3 ≤ (l/√2)·2F_max, U4 ≤ (d/b)·2F_max.
    """
    f2 = model.max_thrust / 2.0
    a = model.l / math.sqrt(2.0)
    return model.max_thrust, a * f2, a * f2, model.d / model.b * f2


class CascadeController:
    """Chapter 4's cascade with six pluggable channel laws.

    model: nominal model (never the simulator's truth); laws: six
    :class:`~quadlink.control.api.ChannelLaw` objects for x, y, z, φ, θ, ψ (an SMC channel with a
    modulation gain, :class:`~quadlink.control.smc_law.SlidingModeChannel`, or any other law);
    cmd_filter_wn [rad/s]; max_tilt [rad]; u1_min_frac: floor of U1 as a fraction of m·g when the
    position loop divides by it; input_clamp: clamp U1..U4 to :func:`input_limits` (False: the
    thesis's ideal actuators, U is never clamped; the max_tilt clamp of φ_d, θ_d stays).

    prefetch: optional ``prefetch(channels, e, ė)``, called with the errors of the channels whose
    errors are known at that point of the step, before their laws run — (x, y, z, ψ) first, (φ, θ)
    after the command filter — so that a batch evaluator of the six gains (the networks' one,
    :class:`~quadlink.control.networks.StepNetworks`) evaluates each group in one pass; the laws
    compute the same errors, bit for bit.

    Diagnostics of every step (``ControlOutput.diagnostics``): ``gains``, ``s``, ``e``, ``edot``,
    ``u_l`` (6 each, channels x, y, z, φ, θ, ψ; views of one array of 36), ``phi_d_raw``,
    ``theta_d_raw`` (Eq. 4.25/4.26 before the command filter) [rad].
    """

    outputs: frozenset[str] = frozenset({"actuator", "attitude"})

    def __init__(
        self,
        model: NominalModel,
        laws: Sequence[ChannelLaw],
        *,
        cmd_filter_wn: float,
        max_tilt: float,
        u1_min_frac: float = 0.1,
        input_clamp: bool = True,
        name: str = "cascade",
        prefetch: Prefetch | None = None,
    ) -> None:
        if len(laws) != 6:
            raise ValueError("the cascade needs 6 channel laws (x, y, z, phi, theta, psi)")
        ch = list(laws)
        self.name = name
        self.model = model
        self.laws = tuple(ch)
        self.max_tilt = max_tilt
        self.input_clamp = bool(input_clamp)
        self.altitude = AltitudeLaw(ch[2], model.mass, model.g, math.cos(max_tilt) ** 2)
        self.position = PositionLaw(ch[0], ch[1], model.mass, u1_min_frac * model.hover_thrust)
        self.attitude = AttitudeLaw(ch[3], ch[4], ch[5], model)
        self.phi_filter = CommandFilter(cmd_filter_wn)
        self.theta_filter = CommandFilter(cmd_filter_wn)
        self.limits = input_limits(model)
        self.prefetch = prefetch
        self.reset()

    @property
    def gains(self) -> tuple[object, ...]:
        """The six channels' modulation gains (None for a law without one)."""
        return tuple(getattr(law, "gain", None) for law in self.laws)

    def reset(self) -> None:
        self.altitude.reset()
        self.position.reset()
        self.attitude.reset()
        self.phi_filter.reset()
        self.theta_filter.reset()
        self._t_prev: float | None = None
        self._last: ControlOutput | None = None
        self._u_prev = (self.model.hover_thrust, 0.0, 0.0, 0.0)

    def _held(self) -> ControlOutput:
        z6 = np.zeros(6)
        zeros: dict[str, float | np.ndarray] = {
            "gains": z6, "s": z6, "e": z6, "edot": z6, "u_l": z6, "phi_d_raw": 0.0, "theta_d_raw": 0.0,
        }  # fmt: skip
        return hold(self._last, self.model.hover_thrust, zeros)

    def update(self, t: float, state: np.ndarray, ref: RefSample) -> ControlOutput:
        """One step at flight time t [s] from the model-frame state (12,) and the reference sample."""
        inputs = usable_inputs(t, state, ref)
        if inputs is None:
            return self._held()
        sv, rv = inputs
        if self._t_prev is None:
            dt = 0.0
        else:  # clip(t − t_prev, 0, MAX_DT); conditionals instead of min(max()): same result, NaN too
            dt = t - self._t_prev
            dt = 0.0 if dt < 0.0 else MAX_DT if dt > MAX_DT else dt
        x, xd, y, yd, z, zd, phi, phid, th, thd, psi, psid = sv
        clamp = self.input_clamp
        u1_max, u2_max, u3_max, u4_max = self.limits
        pre = self.prefetch
        if pre is not None:  # the errors the altitude, position and yaw laws compute below
            pre(_STAGE_A, (x - rv[0], y - rv[1], z - rv[2], wrap_pi(psi - rv[9])),
                (xd - rv[3], yd - rv[4], zd - rv[5], psid - rv[10]))  # fmt: skip

        # 1. altitude (Eq. 4.46 / 4.100), current attitude
        oz = self.altitude.update(t, dt, z, zd, rv[2], rv[5], rv[8], phi, th)
        u1 = oz.u
        if clamp:
            u1 = 0.0 if u1 < 0.0 else u1_max if u1 > u1_max else u1
        sat = u1 != oz.u
        # 2. position loop (Eq. 4.29-4.38) with this step's U1
        ox, oy = self.position.update(t, dt, (x, xd, y, yd), (rv[0], rv[3], rv[6], rv[1], rv[4], rv[7]), u1)
        # 3. desired attitude (Eq. 4.25, 4.26) + command filter
        phi_raw, th_raw, tilt_clamped = desired_attitude(ox.u, oy.u, psi, self.max_tilt)
        phi_ref = self.phi_filter.update(phi_raw, dt)
        th_ref = self.theta_filter.update(th_raw, dt)
        if pre is not None:  # the roll and pitch errors the attitude laws compute below
            pre(_STAGE_B, (phi - phi_ref[0], th - th_ref[0]), (phid - phi_ref[1], thd - th_ref[1]))
        # 4. attitude (Eq. 4.54, 4.62, 4.70), Ω from the previous command (Eq. 3.24/3.25)
        omega_r = self.model.relative_rotor_speed(self._u_prev)
        o_phi, o_th, o_psi = self.attitude.update(
            t, dt, (phi, phid, th, thd, psi, psid), phi_ref, th_ref, (rv[9], rv[10], rv[11]), omega_r
        )
        # 5. saturation to the vehicle's limits (input_clamp)
        u2, u3, u4 = o_phi.u, o_th.u, o_psi.u
        if clamp:
            u2 = -u2_max if u2 < -u2_max else u2_max if u2 > u2_max else u2
            u3 = -u3_max if u3 < -u3_max else u3_max if u3 > u3_max else u3
            u4 = -u4_max if u4 < -u4_max else u4_max if u4 > u4_max else u4
            sat = sat or u2 != o_phi.u or u3 != o_th.u or u4 != o_psi.u
        if not math.isfinite(u1 + u2 + u3 + u4 + ox.k + oy.k + oz.k + o_phi.k + o_th.k + o_psi.k):
            return self._held()  # never output NaN regardless
        # one array of the channels × (u, u_l, k, s, e, ė), 36 floats channel by channel (a flat
        # tuple: numpy converts that ~2x faster than 6 named tuples); the diagnostics are strided
        # views of it, i.e. the columns of its (6, 6) form
        d = np.array(ox + oy + oz + o_phi + o_th + o_psi)
        diag: dict[str, float | np.ndarray] = {
            "gains": d[2::6], "s": d[3::6], "e": d[4::6], "edot": d[5::6], "u_l": d[1::6],
            "phi_d_raw": phi_raw, "theta_d_raw": th_raw,
        }  # fmt: skip
        out = ControlOutput(
            np.array((u1, u2, u3, u4)),
            AttitudeCommand(phi_ref[0], th_ref[0], rv[9], u1),
            diag,
            sat or tilt_clamped,
        )
        self._t_prev = t
        self._u_prev = (u1, u2, u3, u4)
        self._last = out
        return out
