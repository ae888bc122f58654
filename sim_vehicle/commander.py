"""Flight modes, arming and the offboard failsafe: the vehicle's commander (pure logic, no I/O).

Modes (HEARTBEAT custom_mode, docs/architecture.md "MAVLink contract"):
  0 STANDBY         on the ground (rotors idle when armed) or, in the air, hold position
  1 OFFBOARD        setpoints from the companion computer drive the vehicle
  2 FAILSAFE_HOVER  entered only by the vehicle when offboard setpoints stop; holds position
  3 LAND            descend at SIM_LAND_SPEED holding x/y; disarms on touchdown

Offboard rules (like PX4): the switch into OFFBOARD needs a setpoint stream already flowing
(>= 2 valid setpoints during the last 0.5 s of the offboard clock); if setpoints then stop for
longer than COM_OF_LOSS_T the vehicle enters FAILSAFE_HOVER, after SIM_FS_HOVER_T it lands, and on
the ground it disarms.  The *offboard clock* is simulation time, except in lockstep, where it is
the wall clock (the simulation only advances when setpoints arrive).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from sim_vehicle.param_table import ParamTable

#: Window and count of the "stream is flowing" check for the switch into OFFBOARD.
STREAM_WINDOW_S = 0.5
STREAM_MIN_COUNT = 2
#: Force-disarm magic number (MAVLink MAV_CMD_COMPONENT_ARM_DISARM param2).
FORCE_DISARM_MAGIC = 21196
#: Time in LAND before a touchdown counts (lets a LAND started on the ground settle) [s].
LAND_SETTLE_S = 0.3


class Mode(IntEnum):
    STANDBY = 0
    OFFBOARD = 1
    FAILSAFE_HOVER = 2
    LAND = 3


@dataclass(frozen=True)
class Event:
    """Something to announce in STATUSTEXT: MAV_SEVERITY (0 emergency .. 7 debug) and text."""

    severity: int
    text: str


@dataclass(frozen=True)
class Decision:
    """Outcome of a command: accepted or not, and an optional announcement."""

    accepted: bool
    event: Event | None = None


SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6


class Commander:
    """Arming state, flight mode, hold target and failsafe timers of one vehicle."""

    def __init__(self, table: ParamTable) -> None:
        self._table = table
        self.reset()

    def reset(self) -> None:
        self.armed = False
        self.mode = Mode.STANDBY
        self.failsafe = False
        self.mode_since = 0.0
        self.hold_pos = (0.0, 0.0, 0.0)
        self.hold_psi = 0.0
        self.last_setpoint = -math.inf
        self._sp_times: deque[float] = deque(maxlen=STREAM_MIN_COUNT)

    # -- inputs --------------------------------------------------------------------------------
    def setpoint_received(self, clock: float) -> None:
        """A valid setpoint arrived at offboard-clock time ``clock`` [s]."""
        self.last_setpoint = clock
        self._sp_times.append(clock)

    def stream_flowing(self, clock: float) -> bool:
        """>= STREAM_MIN_COUNT setpoints within the last STREAM_WINDOW_S of the offboard clock."""
        return len(self._sp_times) == STREAM_MIN_COUNT and clock - self._sp_times[0] <= STREAM_WINDOW_S

    def arm(self, arm: bool, force: bool, landed: bool) -> Decision:
        """MAV_CMD_COMPONENT_ARM_DISARM.  Arming only on the ground; disarm in the air only if forced."""
        if arm:
            if self.armed:
                return Decision(True)
            if not landed:
                return Decision(False, Event(SEV_WARNING, "Arming denied: not on the ground"))
            self.armed = True
            return Decision(True, Event(SEV_INFO, "Armed"))
        if not self.armed:
            return Decision(True)
        if not landed and not force:
            return Decision(False, Event(SEV_WARNING, "Disarm denied: in air (force: param2=21196)"))
        self._disarm()
        return Decision(
            True,
            Event(
                SEV_WARNING if not landed else SEV_INFO, "Disarmed" + ("" if landed else " in air (forced)")
            ),
        )

    def set_mode(self, mode: int, clock: float, sim_t: float, state: np.ndarray) -> Decision:
        """A mode request (custom_mode number)."""
        if mode == self.mode:
            return Decision(True)
        if mode == Mode.OFFBOARD:
            if not self.stream_flowing(clock):
                return Decision(False, Event(SEV_WARNING, "Offboard denied: no setpoint stream"))
            self._enter(Mode.OFFBOARD, sim_t, state, failsafe=False)
            return Decision(True, Event(SEV_INFO, "Mode OFFBOARD"))
        if mode == Mode.STANDBY:
            self._enter(Mode.STANDBY, sim_t, state, failsafe=False)
            return Decision(True, Event(SEV_INFO, "Mode STANDBY"))
        if mode == Mode.LAND:
            if not self.armed:
                return Decision(False, Event(SEV_WARNING, "Land denied: disarmed"))
            self._enter(Mode.LAND, sim_t, state, failsafe=False)
            return Decision(True, Event(SEV_INFO, "Mode LAND"))
        if mode == Mode.FAILSAFE_HOVER:
            return Decision(False, Event(SEV_WARNING, "FAILSAFE_HOVER is entered by the vehicle only"))
        return Decision(False, Event(SEV_WARNING, f"Unknown mode {mode}"))

    def update(self, clock: float, sim_t: float, state: np.ndarray, landed: bool) -> list[Event]:
        """Advance the failsafe / land logic; returns the announcements to make."""
        events: list[Event] = []
        if self.mode == Mode.OFFBOARD and clock - self.last_setpoint > self._table["COM_OF_LOSS_T"]:
            if self.armed and not landed:
                self._enter(Mode.FAILSAFE_HOVER, sim_t, state, failsafe=True)
                events.append(Event(SEV_CRITICAL, "Failsafe: offboard setpoints lost, hovering"))
            elif self.armed:
                self._enter(Mode.LAND, sim_t, state, failsafe=True)
                events.append(Event(SEV_CRITICAL, "Failsafe: offboard setpoints lost on ground, landing"))
            else:
                self._enter(Mode.STANDBY, sim_t, state, failsafe=False)
                events.append(Event(SEV_NOTICE, "Offboard setpoints lost while disarmed: STANDBY"))
        elif self.mode == Mode.FAILSAFE_HOVER and sim_t - self.mode_since >= self._table["SIM_FS_HOVER_T"]:
            self._enter(Mode.LAND, sim_t, state, failsafe=True)
            events.append(Event(SEV_CRITICAL, "Failsafe: landing"))
        elif self.mode == Mode.LAND and self.armed and landed and sim_t - self.mode_since >= LAND_SETTLE_S:
            self._disarm()
            events.append(Event(SEV_INFO, "Landed: disarmed"))
        return events

    # -- helpers -------------------------------------------------------------------------------
    def _enter(self, mode: Mode, sim_t: float, state: np.ndarray, failsafe: bool) -> None:
        self.mode = mode
        self.failsafe = failsafe
        self.mode_since = sim_t
        self.hold_pos = (float(state[0]), float(state[2]), float(state[4]))
        self.hold_psi = float(state[10])

    def _disarm(self) -> None:
        self.armed = False
        self.failsafe = False
        if self.mode in (Mode.LAND, Mode.FAILSAFE_HOVER):
            self.mode = Mode.STANDBY
