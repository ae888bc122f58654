"""The controller API: what a controller gives the flight loop, and the protocols its parts implement.

A controller is anything with ``update(t, state, ref) -> ControlOutput`` and ``reset()`` (the
:class:`Controller` protocol).  It is pure: no I/O, no clock; time comes in as ``t`` (the vehicle's
time since the start of the run, seconds) and the state as the 12-vector of Eq. 3.38 in the model
frame (NWU world, FLU body, Z-Y-X Euler angles and their rates; ``quadlink.frames``).

Its command is one of, or both:

* ``u`` — U1 [N] collective thrust, U2, U3, U4 [N·m] body torques about FLU x, y, z (the thesis's
  inputs, Eq. 3.19/3.23), flown with ``--output actuator`` (SET_ACTUATOR_CONTROL_TARGET);
* ``attitude`` — desired attitude and thrust (:class:`AttitudeCommand`), flown with
  ``--output attitude`` (SET_ATTITUDE_TARGET; the autopilot's own attitude loop makes the torques).

``diagnostics`` is a free-form mapping of named floats or arrays; the flight record stores every key
(``FlightRecord``), so a PID controller logs its integrators and a sliding-mode one its gains,
without either inventing the other's.

Inside the sliding-mode cascade two smaller protocols are the extension points: a
:class:`ChannelLaw` (one channel ẍ = f + g·u + Δ → its input u; SMC, super-twisting, ...) and a
:class:`~quadlink.control.modulation_gain.ModulationGain` (the k(t) of an SMC channel's switching
term: fixed, adaptive law, neural network).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from quadlink.control.modulation_gain import ModulationGain
from quadlink.reference import RefSample

#: The two kinds of command a controller can give (``Controller.outputs``).
OUTPUTS: frozenset[str] = frozenset({"actuator", "attitude"})


@dataclass(frozen=True, slots=True)
class AttitudeCommand:
    """Desired attitude and collective thrust.

    roll, pitch, yaw: desired φ, θ, ψ [rad], model frame (FLU body in NWU, Z-Y-X Euler angles);
    thrust: U1 [N]; body_rates: optional FLU body-rate feedforward (p, q, r) [rad/s].
    """

    roll: float
    pitch: float
    yaw: float
    thrust: float
    body_rates: tuple[float, float, float] | None = None


@dataclass(slots=True)
class ControlOutput:
    """One controller step.

    u: (4,) U1 [N], U2..U4 [N·m], model frame, or None for a controller that only commands attitude;
    attitude: :class:`AttitudeCommand`, or None for one that only commands U; diagnostics: named
    floats/arrays the record keeps (free-form); saturated: a command was clipped to a limit;
    held: the state or reference was not usable, so the last good command is repeated.
    """

    u: np.ndarray | None
    attitude: AttitudeCommand | None
    diagnostics: Mapping[str, float | np.ndarray] = field(default_factory=dict)
    saturated: bool = False
    held: bool = False


def hold(
    last: ControlOutput | None, hover_thrust: float, zero_diagnostics: Mapping[str, float | np.ndarray]
) -> ControlOutput:
    """The output of a step whose state or reference was not usable: the last good command again
    (or, before any, hover thrust U1 = ``hover_thrust`` [N] with zero torques and a level attitude),
    marked ``held`` and ``saturated``."""
    if last is not None and last.u is not None:
        return ControlOutput(last.u.copy(), last.attitude, last.diagnostics, saturated=True, held=True)
    u = np.array([hover_thrust, 0.0, 0.0, 0.0])
    return ControlOutput(u, AttitudeCommand(0.0, 0.0, 0.0, hover_thrust), zero_diagnostics, True, True)


@runtime_checkable
class Controller(Protocol):
    """What the flight loop needs from a controller.

    name: label used in logs and tables; outputs: which commands it gives ("actuator" needs ``u``,
    "attitude" needs ``attitude``).
    """

    name: str
    outputs: frozenset[str]

    def reset(self) -> None:
        """Back to the initial state (called by the loop before the first step)."""
        ...

    def update(self, t: float, state: np.ndarray, ref: RefSample) -> ControlOutput:
        """One step at flight time t [s] from the model-frame state (12,) and the reference sample."""
        ...


class ChannelOutput(NamedTuple):
    """One channel's step: input u (channel input units), its equivalent (model-based) part u_l,
    the switching gain k, the sliding variable s, the error e = x − r and its rate ė.

    A law without one of these quantities reports its nearest analogue (documented per law)."""

    u: float
    u_l: float
    k: float
    s: float
    e: float
    edot: float


@runtime_checkable
class ChannelLaw(Protocol):
    """One channel of the cascade: ẍ = f + g·u + Δ (Eq. 4.1) tracking r with e = x − r.

    ``update(t, dt, e, edot, ref_acc, f, g)``: t [s] flight time, dt [s] since the previous call
    (0 on the first), e and ė the error and its rate, r̈ the reference acceleration, f and g the
    nominal drift and input gain (g ≠ 0; the cascade guards it).  Returns :class:`ChannelOutput`.
    """

    def reset(self) -> None: ...

    def update(
        self, t: float, dt: float, e: float, edot: float, ref_acc: float, f: float, g: float
    ) -> ChannelOutput: ...


__all__ = [
    "OUTPUTS",
    "AttitudeCommand",
    "ChannelLaw",
    "ChannelOutput",
    "ControlOutput",
    "Controller",
    "ModulationGain",
    "hold",
]
