"""The one closed-loop runner, shared by MAVLink flight and in-process runs.

``run(controller, reference, port, duration)`` repeats: observe → reference → controller → record →
actuate, on the *vehicle's* clock (the observation's time), never the wall clock.  Flight time
τ = t_obs − t_obs(first observation), so a vehicle whose clock does not start at 0 flies the
trajectory from its beginning.

A plant port is anything with ``observe() -> Observation`` and ``actuate(ControlOutput)``:
``quadlink.link.MavlinkPort`` over MAVLink, ``sim_vehicle.inprocess.InProcessPort`` in one process.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from quadlink.control.api import Controller, ControlOutput
from quadlink.record import FlightRecord
from quadlink.reference import RefSample


@dataclass(frozen=True)
class Observation:
    """t [s] vehicle time; state (12,) what the controller sees (measured), model frame (NWU/FLU,
    thesis order, Eq. 3.38); truth (12,) the true state when the port knows it (in-process), else None.
    """

    t: float
    state: np.ndarray
    truth: np.ndarray | None = None


class ObservationLike(Protocol):
    """What ``observe()`` returns (structural: ``sim_vehicle`` cannot import this module)."""

    @property
    def t(self) -> float: ...
    @property
    def state(self) -> np.ndarray: ...
    @property
    def truth(self) -> np.ndarray | None: ...


class PlantPort(Protocol):
    def observe(self) -> ObservationLike: ...

    def actuate(self, out: ControlOutput) -> None: ...


class Reference(Protocol):
    duration: float

    def sample(self, t: float) -> RefSample: ...


#: on_step(tau, observation, ref_sample, output) -> False to stop early (anything else continues)
StepHook = Callable[[float, ObservationLike, RefSample, ControlOutput], Any]


def run(
    controller: Controller,
    reference: Reference,
    port: PlantPort,
    duration: float | None = None,
    record: FlightRecord | None = None,
    on_step: StepHook | None = None,
) -> FlightRecord:
    """Fly ``reference`` for ``duration`` [s] of vehicle time (default: the reference's).

    Each step is recorded in ``record`` (a new one if None) *before* its command is sent, so a
    caller that passed its own record keeps everything up to an exception (Ctrl-C, lost link).
    Returns the record.  ``on_step`` returning False ends the run after that step's command.
    """
    duration = reference.duration if duration is None else float(duration)
    rec = record if record is not None else FlightRecord()
    rec.meta.setdefault("controller", getattr(controller, "name", type(controller).__name__))
    rec.meta.setdefault("duration", duration)
    controller.reset()
    obs = port.observe()
    t0 = obs.t
    rec.meta.setdefault("t0", t0)
    sample, update, append = reference.sample, controller.update, rec.append  # bound once, not per step
    actuate, observe = port.actuate, port.observe
    end = duration - 1e-9
    while True:
        tau = obs.t - t0
        if tau >= end:
            break
        ref = sample(tau)
        out = update(tau, obs.state, ref)
        append(tau, obs.state, ref, out, getattr(obs, "truth", None))
        actuate(out)
        if on_step is not None and on_step(tau, obs, ref, out) is False:
            break
        obs = observe()
    return rec
