"""The vehicle's autopilot as a pure class: modes, arming, failsafe timers, hold, land, inner loop,
crash model and setpoint staleness (no sockets, no clock of its own).

Split as PX4 splits a module (a library class with one ``update()`` and units on every parameter,
wrapped by the module that does the I/O): :class:`Autopilot` is driven by its caller —
``sim_vehicle.server`` (MAVLink) and ``sim_vehicle.inprocess`` (one process) run exactly this code,
once per inner tick (1 ms of simulated time), through :func:`fly_ticks`.

Two clocks are passed in, both in seconds:

* ``t`` — simulated time (the vehicle's own flight: hover time, landed-disarm delay, inner loop);
* ``clock`` — the *offboard clock*, on which everything that waits for a companion is timed
  (offboard-loss timeout, setpoint staleness, pre-flight disarm, stream-owner release).  In lockstep
  it is the wall clock (simulated time only passes when setpoints arrive); in real time the
  simulated time the wall clock stands for (a busy vehicle process catching up is not a silent
  companion); in process the time of the last actuation.

Modes (internal; :mod:`sim_vehicle.personality` maps them to each autopilot family's numbers)::

  STANDBY         on the ground idle (rotors stopped when armed); in the air hold position and yaw
  OFFBOARD        setpoints from the companion drive the vehicle
  FAILSAFE_HOVER  entered by the vehicle only, when offboard setpoints stop: hold, then LAND
  LAND            descend at the land speed holding x/y; disarm once landed for the disarm delay

Safety behaviour (docs/vehicle.md has the table beside PX4's and ArduPilot's equivalents):

* crash: a touchdown faster than ``crash_speed`` or more tilted than ``crash_tilt``, or a tilt beyond
  ``flip_tilt`` at any time → motors cut, disarmed, STATUSTEXT EMERGENCY "Crash: …"; arming is then
  refused until :meth:`Autopilot.reset` (a reboot);
* disarm (forced or not) always leaves OFFBOARD for the idle mode STANDBY;
* auto-disarm: landed for ``disarm_land`` s after a flight (and in LAND), or armed without taking off
  for ``disarm_preflight`` s;
* an actuator setpoint older than ``stale_time`` is not applied: the vehicle holds level attitude at
  hover thrust while the offboard-loss timer runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Protocol

import numpy as np

from sim_vehicle.commands import ActuatorSetpoint, AttitudeSetpoint
from sim_vehicle.frames import PHI, PSI, THETA, X, Y, Z, euler_rates_from_body_rates
from sim_vehicle.inner_loop import AttitudeGains, HoldGains, attitude_torques, climb_thrust, hold_command
from sim_vehicle.param_table import ParamTable

#: Inner-loop tick in simulated seconds (rounded to a whole number of physics steps by the callers).
INNER_TICK_S = 0.001
#: Window of the "setpoints are streaming at > 2 Hz" check for the switch into OFFBOARD [s].
STREAM_WINDOW_S = 0.5
#: Force-disarm magic number (MAVLink MAV_CMD_COMPONENT_ARM_DISARM param2).
FORCE_DISARM_MAGIC = 21196

SEV_EMERGENCY, SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 0, 2, 4, 5, 6


class Mode(IntEnum):
    STANDBY = 0
    OFFBOARD = 1
    FAILSAFE_HOVER = 2
    LAND = 3


# the members as module constants for the per-tick code (a ``Mode.X`` lookup costs ~0.4 µs)
_STANDBY, _OFFBOARD, _FAILSAFE_HOVER, _LAND = Mode.STANDBY, Mode.OFFBOARD, Mode.FAILSAFE_HOVER, Mode.LAND


@dataclass(frozen=True, slots=True)
class Event:
    """Something to announce in STATUSTEXT: MAV_SEVERITY (0 emergency .. 7 debug) and text."""

    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class Decision:
    """Outcome of a command: accepted or not, and an optional announcement."""

    accepted: bool
    event: Event | None = None


@dataclass(frozen=True)
class Airframe:
    """What the autopilot knows of the airframe (nominal values): mass [kg], g [m/s²],
    inertia (Ix, Iy, Iz) [kg·m²]."""

    mass: float
    g: float
    inertia: tuple[float, float, float]

    @property
    def hover_thrust(self) -> float:
        """m·g [N]."""
        return self.mass * self.g


@dataclass(frozen=True)
class Behaviour:
    """How one autopilot family behaves where they differ (set by :mod:`sim_vehicle.personality`).

    offboard_needs_stream: OFFBOARD is refused unless setpoints stream at > 2 Hz (PX4);
    offboard_loss: what happens COM_OF_LOSS_T after the last setpoint — "hover_then_land" (sim:
    FAILSAFE_HOVER for SIM_FS_HOVER_T, then LAND), "action" (PX4 COM_OBL_RC_ACT: Land or Hold),
    "level_hold" (ArduPilot GUID_TIMEOUT: stay in the mode, level attitude, hold altitude);
    climb_rate_thrust: SET_ATTITUDE_TARGET.thrust is a climb rate unless ``thrust_is_thrust``
    (ArduPilot GUID_OPTIONS bit 3); arm_fail_prefix: "Preflight Fail: " (PX4) or "PreArm: ".
    """

    offboard_needs_stream: bool = True
    offboard_loss: str = "hover_then_land"
    climb_rate_thrust: bool = False
    arm_fail_prefix: str = "Preflight Fail: "


@dataclass(frozen=True)
class Settings:
    """The autopilot's parameters in SI units, read from the parameter table.

    loss_timeout [s] (offboard clock); hover_time [s] (FAILSAFE_HOVER before LAND); land_speed [m/s];
    stale_time [s] (offboard clock); disarm_land, disarm_preflight [s] or None (disabled), land_disarm
    [s] or None: the disarm delay once LAND has touched down (default: disarm_land); crash_speed
    [m/s]; crash_tilt, flip_tilt [rad]; attitude and hold gains; scales U1..U4 max [N, N·m];
    loss_action_land (PX4 COM_OBL_RC_ACT = Land); thrust_is_thrust; climb_up, climb_down [m/s].
    """

    loss_timeout: float
    hover_time: float
    land_speed: float
    stale_time: float
    disarm_land: float | None
    disarm_preflight: float | None
    land_disarm: float | None
    crash_speed: float
    crash_tilt: float
    flip_tilt: float
    attitude: AttitudeGains
    hold: HoldGains
    scales: tuple[float, float, float, float]
    loss_action_land: bool
    thrust_is_thrust: bool
    climb_up: float
    climb_down: float


#: Where each setting lives in a personality's table: setting → (parameter name, scale to SI).
ParamNames = dict[str, tuple[str, float]]


def read_settings(table: ParamTable, names: ParamNames) -> Settings:
    """A :class:`Settings` snapshot of ``table`` (names the table lacks take their defaults)."""

    def get(key: str, default: float) -> float:
        entry = names.get(key)
        return default if entry is None else table[entry[0]] * entry[1]

    def delay(key: str) -> float | None:
        v = get(key, 0.0)
        return v if v > 0.0 else None

    climb_up = get("climb_up", 2.5)
    down = get("climb_down", 0.0)
    t = table
    return Settings(
        loss_timeout=get("loss_timeout", 1.0),
        hover_time=get("hover_time", 3.0),
        land_speed=get("land_speed", 0.7),
        stale_time=get("stale_time", 0.05),
        disarm_land=delay("disarm_land"),
        disarm_preflight=delay("disarm_preflight"),
        land_disarm=delay("land_disarm") if "land_disarm" in names else delay("disarm_land"),
        crash_speed=get("crash_speed", 3.0),
        crash_tilt=get("crash_tilt", math.radians(60.0)),
        flip_tilt=get("flip_tilt", 0.5 * math.pi),
        attitude=AttitudeGains(t["ATT_KP_RP"], t["ATT_KD_RP"], t["ATT_KP_Y"], t["ATT_KD_Y"]),
        hold=HoldGains(t["POS_KP_XY"], t["POS_KD_XY"], t["POS_KP_Z"], t["POS_KD_Z"], t["POS_TILT_MAX"]),
        scales=(t["SIM_U1_MAX"], t["SIM_U2_MAX"], t["SIM_U3_MAX"], t["SIM_U4_MAX"]),
        loss_action_land=get("loss_action", 5.0) == 4.0,
        thrust_is_thrust=int(get("guided_options", 8.0)) & 8 != 0,
        climb_up=climb_up,
        climb_down=down if down > 0.0 else climb_up,
    )


class ContactLike(Protocol):
    """A touchdown as the physics reports it (``sim_vehicle.dynamics.Contact``: vertical speed and
    tilt at impact; ``count`` numbers the touchdowns since the physics' reset)."""

    count: int
    vertical_speed: float
    tilt: float
    max_tilt: float


def tilt_of(state: Any) -> float:
    """Angle between the body z axis and world up [rad], acos(cos φ cos θ) (model frame)."""
    c = math.cos(state[PHI]) * math.cos(state[THETA])
    return math.acos(min(max(c, -1.0), 1.0))


class Autopilot:
    """Arming, modes, failsafes, crash model and the commands of one simulated vehicle.

    ``airframe`` nominal values; ``table`` the parameter table (re-read when its ``version``
    changes); ``names`` where the settings live in it; ``behaviour`` the family's differences.
    Per inner tick the caller calls :meth:`update` (returns the announcements) and applies
    :attr:`u` — U1 [N], U2..U4 [N·m], model frame — for that tick.
    """

    def __init__(
        self, airframe: Airframe, table: ParamTable, names: ParamNames, behaviour: Behaviour
    ) -> None:
        self.airframe = airframe
        self.table = table
        self.names = names
        self.behaviour = behaviour
        self.u = np.zeros(4)
        self._settings_version = -1
        self.settings = read_settings(table, names)
        #: False with ``--fail estimate``: arming refused, health bits clear.
        self.estimate_valid = True
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Power-on state: disarmed, STANDBY, not crashed, no setpoint (a reboot calls this)."""
        self.armed = False
        self.mode = Mode.STANDBY
        #: The personality's number for the current mode when a command chose it (None = default).
        self.mode_tag: int | None = None
        self.failsafe = False
        self.crashed = False
        self.crash_text = ""
        self.mode_since = 0.0
        self.hold_pos = (0.0, 0.0, 0.0)
        self.hold_psi = 0.0
        self.setpoint: ActuatorSetpoint | AttitudeSetpoint | None = None
        self.setpoint_clock = -math.inf
        self._prev_setpoint_clock = -math.inf
        self._thrust = 0.0  # normalised thrust of the last attitude setpoint that carried one
        self.stale = False
        self._stale_psi = 0.0
        self._timed_out = False  # ArduPilot guided timeout: level, hold altitude
        self._armed_clock = 0.0
        self._took_off = False
        self._landed_since: float | None = None
        self._touchdowns = 0
        self.u[:] = 0.0

    def current_settings(self) -> Settings:
        """The settings, re-read from the table if a parameter changed since the last call."""
        if self.table.version != self._settings_version:
            self.settings = read_settings(self.table, self.names)
            self._settings_version = self.table.version
        return self.settings

    # ------------------------------------------------------------------ commands
    def stream_flowing(self, clock: float) -> bool:
        """Setpoints streaming at > 2 Hz: the last two within STREAM_WINDOW_S, the last one recent."""
        return (
            clock - self.setpoint_clock <= STREAM_WINDOW_S
            and self.setpoint_clock - self._prev_setpoint_clock <= STREAM_WINDOW_S
        )

    def setpoint_received(self, sp: ActuatorSetpoint | AttitudeSetpoint, clock: float) -> None:
        """A valid setpoint from the stream owner at offboard-clock time ``clock`` [s]."""
        self.setpoint = sp
        if isinstance(sp, AttitudeSetpoint) and sp.thrust is not None:
            self._thrust = sp.thrust
        self.touch(clock)

    def touch(self, clock: float) -> None:
        """The owner is alive (a setpoint or an idempotent resend): restart the loss timers."""
        self._prev_setpoint_clock = self.setpoint_clock
        self.setpoint_clock = clock
        self.stale = False
        self._timed_out = False

    def arm(self, arm: bool, force: bool, landed: bool, clock: float) -> Decision:
        """MAV_CMD_COMPONENT_ARM_DISARM.  Arming only on the ground, with a valid estimate, not after
        a crash and not in LAND; disarming in the air only if forced."""
        if arm:
            if self.armed:
                return Decision(True)
            prefix = self.behaviour.arm_fail_prefix
            if self.crashed:
                return Decision(False, Event(SEV_CRITICAL, "Arming denied: crashed (reboot to reset)"))
            if not self.estimate_valid:
                return Decision(False, Event(SEV_CRITICAL, prefix + "no valid position estimate"))
            if not landed:
                return Decision(False, Event(SEV_WARNING, "Arming denied: not on the ground"))
            if self.mode == Mode.LAND:
                return Decision(False, Event(SEV_WARNING, prefix + "LAND mode is not armable"))
            self.armed = True
            self._armed_clock = clock
            self._took_off = False
            self._landed_since = None
            return Decision(True, Event(SEV_INFO, "Armed"))
        if not self.armed:
            return Decision(True)
        if not landed and not force:
            return Decision(False, Event(SEV_WARNING, "Disarm denied: in air (force: param2=21196)"))
        self.disarm()
        text = "Disarmed" if landed else "Disarmed in air (forced)"
        return Decision(True, Event(SEV_INFO if landed else SEV_WARNING, text))

    def disarm(self) -> None:
        """Motors off; every mode (OFFBOARD included) falls back to the idle mode STANDBY."""
        self.armed = False
        self.failsafe = False
        self.stale = False
        if self.mode != Mode.STANDBY or self.mode_tag is not None:
            self.mode = Mode.STANDBY
            self.mode_tag = None

    def set_mode(self, mode: Mode, tag: int | None, clock: float, t: float, state: Any) -> Decision:
        """A mode request from a peer (``tag`` = the personality's number for it, for HEARTBEAT)."""
        if mode == self.mode and tag == self.mode_tag:
            return Decision(True)
        if mode == Mode.OFFBOARD:
            if self.behaviour.offboard_needs_stream and not self.stream_flowing(clock):
                return Decision(False, Event(SEV_WARNING, "Offboard denied: no setpoint stream (> 2 Hz)"))
        elif mode == Mode.LAND:
            if not self.armed:
                return Decision(False, Event(SEV_WARNING, "Land denied: disarmed"))
        elif mode == Mode.FAILSAFE_HOVER:
            return Decision(False, Event(SEV_WARNING, "FAILSAFE_HOVER is entered by the vehicle only"))
        self._enter(mode, t, state, failsafe=False, tag=tag)
        return Decision(True, Event(SEV_INFO, f"Mode {mode.name}"))

    def start_offboard(self, t: float, clock: float, state: Any) -> None:
        """Arm and enter OFFBOARD directly (the in-process port is the only commander)."""
        self.armed = True
        self._armed_clock = clock
        self._enter(Mode.OFFBOARD, t, state, failsafe=False, tag=None)

    def _enter(self, mode: Mode, t: float, state: Any, failsafe: bool, tag: int | None = None) -> None:
        self.mode = mode
        self.mode_tag = tag
        self.failsafe = failsafe
        self.mode_since = t
        self.hold_pos = (float(state[X]), float(state[Y]), float(state[Z]))
        self.hold_psi = float(state[PSI])

    # ------------------------------------------------------------------ tick
    def update(
        self,
        t: float,
        clock: float,
        state: Any,
        landed: bool,
        contact: ContactLike | None = None,
        max_tilt: float | None = None,
        control: bool = True,
    ) -> list[Event]:
        """One inner tick: crash check, failsafe and disarm timers, then :attr:`u` for the tick
        (``control`` False: the checks and timers only, while no physics step follows).

        t [s] simulated time; clock [s] offboard clock; state (12,) true model state (Eq. 3.38; the
        autopilot's estimate is exact); landed: held by the ground; contact: the physics' last
        touchdown report (a new ``count`` is a new touchdown); max_tilt [rad]: largest tilt since
        the previous call, if the physics tracks it (else the current tilt is used).
        """
        s = self.current_settings()
        events: list[Event] = []
        if not self.crashed:
            self._crash_check(state, contact, max_tilt, s, events)
        if self.armed:
            self._timers(t, clock, state, landed, s, events)
        if control:
            self._control(state, landed, clock, s, events)
        return events

    def check(
        self, state: Any, contact: ContactLike | None = None, max_tilt: float | None = None
    ) -> list[Event]:
        """The crash check alone (after a physics call, so a touchdown is reported at once)."""
        events: list[Event] = []
        if not self.crashed:
            self._crash_check(state, contact, max_tilt, self.current_settings(), events)
        return events

    def _crash_check(
        self,
        state: Any,
        contact: ContactLike | None,
        max_tilt: float | None,
        s: Settings,
        events: list[Event],
    ) -> None:
        text = ""
        if contact is not None and contact.count != self._touchdowns:
            self._touchdowns = contact.count
            if contact.vertical_speed > s.crash_speed or contact.tilt > s.crash_tilt:
                speed, tilt_deg = contact.vertical_speed, math.degrees(contact.tilt)
                text = f"Crash: impact {speed:.1f} m/s, tilt {tilt_deg:.0f} deg"
        if not text:
            # the physics' running maximum includes the current tilt; without one, the state's
            tilt = max_tilt if max_tilt is not None else tilt_of(state)
            if tilt > s.flip_tilt:
                text = f"Crash: flipped, tilt {math.degrees(tilt):.0f} deg"
        if text:
            self.crashed = True
            self.crash_text = text
            self.disarm()
            events.append(Event(SEV_EMERGENCY, text + "; disarmed"))

    def _timers(
        self, t: float, clock: float, state: Any, landed: bool, s: Settings, events: list[Event]
    ) -> None:
        mode = self.mode
        if landed:
            if self._landed_since is None:
                self._landed_since = t
        else:
            self._took_off = True
            self._landed_since = None
        # offboard loss (offboard clock)
        if mode == _OFFBOARD and clock - self.setpoint_clock > s.loss_timeout:
            loss = self.behaviour.offboard_loss
            if loss == "level_hold":
                if not self._timed_out:
                    self._timed_out = True
                    self.hold_psi = float(state[PSI])
                    events.append(Event(SEV_WARNING, "Guided timeout: level, holding altitude"))
            elif landed and not self._took_off:
                self.disarm()
                events.append(Event(SEV_CRITICAL, "Failsafe: offboard setpoints lost on ground, disarmed"))
                return
            elif loss == "hover_then_land":
                self._enter(Mode.FAILSAFE_HOVER, t, state, failsafe=True)
                events.append(Event(SEV_CRITICAL, "Failsafe: offboard setpoints lost, hovering"))
            elif s.loss_action_land:
                self._enter(Mode.LAND, t, state, failsafe=True)
                events.append(Event(SEV_CRITICAL, "Failsafe: offboard setpoints lost, landing"))
            else:
                self._enter(Mode.STANDBY, t, state, failsafe=True)
                events.append(Event(SEV_CRITICAL, "Failsafe: offboard setpoints lost, holding"))
        elif mode == _FAILSAFE_HOVER and t - self.mode_since >= s.hover_time:
            self._enter(Mode.LAND, t, state, failsafe=True)
            events.append(Event(SEV_CRITICAL, "Failsafe: landing"))
        # auto-disarm: landed (after a flight, or in LAND) for the delay; or no take-off at all
        if landed:
            in_land = self.mode == _LAND
            delay = s.land_disarm if in_land else s.disarm_land
            if delay is not None and (self._took_off or in_land):
                since = self._landed_since if self._landed_since is not None else t
                if in_land:
                    since = max(since, self.mode_since)
                if t - since >= delay:
                    self.disarm()
                    events.append(Event(SEV_INFO, "Landed: disarmed"))
                    return
        if (
            not self._took_off
            and s.disarm_preflight is not None
            and clock - self._armed_clock >= s.disarm_preflight
        ):
            self.disarm()
            events.append(Event(SEV_NOTICE, "Auto-disarm: no take-off"))

    def _control(self, state: Any, landed: bool, clock: float, s: Settings, events: list[Event]) -> None:
        u = self.u
        if not self.armed:
            u[:] = 0.0
            return
        mode = self.mode
        sp = self.setpoint
        fresh = clock - self.setpoint_clock <= s.stale_time
        if mode == _OFFBOARD and fresh and isinstance(sp, ActuatorSetpoint) and not self._timed_out:
            u[:] = sp.u  # the common case first: a fresh direct command
            return
        af = self.airframe
        if isinstance(state, np.ndarray):
            state = state.tolist()  # scalar math on Python floats (numpy scalars are much slower)
        if mode == _OFFBOARD:
            sp = self.setpoint
            if isinstance(sp, ActuatorSetpoint) and not self._timed_out:
                if not self.stale:
                    self.stale = True
                    self._stale_psi = float(state[PSI])
                    events.append(Event(SEV_WARNING, "Offboard setpoint stale: holding level"))
                tau = attitude_torques(
                    state,
                    (0.0, 0.0, self._stale_psi),
                    (0.0, 0.0, 0.0),
                    (True, True, True),
                    af.inertia,
                    s.attitude,
                )
                self._saturate(af.hover_thrust, tau, s)
                return
            if isinstance(sp, AttitudeSetpoint) and not self._timed_out:
                self._attitude(state, sp, s)
                return
            if self.behaviour.offboard_loss != "level_hold":
                u[:] = 0.0  # OFFBOARD without a setpoint (cannot be entered that way on PX4 / sim)
                return
            # ArduPilot GUIDED without (fresh) targets: level attitude, climb rate 0
            tau = attitude_torques(
                state, (0.0, 0.0, self.hold_psi), (0.0, 0.0, 0.0), (True, True, True), af.inertia, s.attitude
            )
            self._saturate(climb_thrust(state, 0.0, af.mass, af.g, s.hold.kd_z), tau, s)
            return
        if mode == _STANDBY and landed:
            u[:] = 0.0
            return
        vz_d = -s.land_speed if mode == _LAND else None
        u1, phi_d, theta_d = hold_command(state, self.hold_pos, vz_d, af.mass, af.g, s.hold)
        tau = attitude_torques(
            state,
            (phi_d, theta_d, self.hold_psi),
            (0.0, 0.0, 0.0),
            (True, True, True),
            af.inertia,
            s.attitude,
        )
        self._saturate(u1, tau, s)

    def _attitude(self, state: Any, sp: AttitudeSetpoint, s: Settings) -> None:
        af = self.airframe
        # Eq. 3.3/3.4: commanded body rates (FLU) -> Euler-rate feedforward
        rates_d = euler_rates_from_body_rates(state[PHI], state[THETA], *sp.body_rates)
        used = (sp.attitude_used,) * 3
        tau = attitude_torques(state, sp.angles, rates_d, used, af.inertia, s.attitude)
        if self.behaviour.climb_rate_thrust and not s.thrust_is_thrust:
            c = 2.0 * (self._thrust - 0.5)  # 0 → max descent, 0.5 → hold altitude, 1 → max climb
            vz_d = c * (s.climb_up if c >= 0.0 else s.climb_down)
            u1 = climb_thrust(state, vz_d, af.mass, af.g, s.hold.kd_z)
        else:
            u1 = self._thrust * s.scales[0]
        self._saturate(u1, tau, s)

    def _saturate(self, u1: float, tau: tuple[float, float, float], s: Settings) -> None:
        sc = s.scales
        u = self.u
        u[0] = min(max(u1, 0.0), sc[0])
        u[1] = min(max(tau[0], -sc[1]), sc[1])
        u[2] = min(max(tau[1], -sc[2]), sc[2])
        u[3] = min(max(tau[2], -sc[3]), sc[3])

    def steady_for(self, clock: float, landed: bool = True) -> float:
        """Offboard-clock seconds for which :attr:`u` stays constant without new input (0 = it is
        recomputed every tick): disarmed on the ground, or a fresh actuator setpoint until it goes
        stale.  (Disarmed in the air it falls: ticked, so that telemetry follows the fall.)"""
        if not self.armed:
            return math.inf if landed else 0.0
        if self.mode == _OFFBOARD and isinstance(self.setpoint, ActuatorSetpoint) and not self.stale:
            return max(0.0, self.setpoint_clock + self.settings.stale_time - clock)
        return 0.0


class SetpointArbiter:
    """Who may command the vehicle with setpoints, and which setpoints advance a lockstep clock.

    The *stream owner* is the peer (any hashable key, e.g. (address, sysid, compid)) whose setpoints
    are flowing: the first valid setpoint when there is no owner makes its sender the owner; it is
    released after ``loss_timeout`` (offboard clock) without its setpoints, on disarm and on reboot
    (:meth:`release`).  Other peers' setpoints are refused.  In lockstep a setpoint carries the
    vehicle time of the observation it was computed from (``stamp_us``): equal to the last applied
    one → a resend (idempotent: no step); older → dropped; later than the vehicle's time → dropped.
    """

    def __init__(self) -> None:
        self.release()
        self.last_stamp_us: int | None = None

    def release(self) -> None:
        self.owner: Any = None
        self._owner_seen = -math.inf

    def reset(self) -> None:
        """Reboot: no owner, no stamp history."""
        self.release()
        self.last_stamp_us = None

    def classify(self, key: Any, stamp_us: int | None, clock: float, loss_timeout: float, now_us: int) -> str:
        """ "apply", "resend", or the rejection reason ("not_stream_owner", "stale_stamp",
        "future_stamp").  ``stamp_us`` None (real time) skips the stamp rules."""
        if self.owner is not None and clock - self._owner_seen > loss_timeout:
            self.release()
        if self.owner is not None and key != self.owner:
            return "not_stream_owner"
        verdict = "apply"
        if stamp_us is not None:
            last = self.last_stamp_us
            if stamp_us > now_us:
                return "future_stamp"
            if last is not None:
                if stamp_us == last:
                    verdict = "resend"
                elif stamp_us < last:
                    return "stale_stamp"
        self.owner = key
        self._owner_seen = clock
        return verdict

    def applied(self, stamp_us: int | None) -> None:
        if stamp_us is not None:
            self.last_stamp_us = stamp_us


def fly_ticks(
    vehicle: Any,
    autopilot: Autopilot,
    steps: int,
    steps_per_tick: int,
    clock: float | None = None,
    on_tick: Callable[[list[Event]], None] | None = None,
) -> None:
    """Advance ``vehicle`` by ``steps`` physics steps under ``autopilot``, one update per inner tick
    of ``steps_per_tick`` steps; while the command stays constant (disarmed, or a fresh actuator
    setpoint) several ticks are one physics call, up to the point where it could change.

    ``clock`` is the offboard clock [s] held for the whole call (lockstep: the wall time of the
    setpoint; in process: the time of the actuation), or None when it is simulated time itself (real
    time).  ``on_tick(events)`` runs after every physics call (the server's telemetry and truth
    log) with the autopilot's announcements; after the last call the crash check runs once more, so
    a touchdown in this call is reported by its end.  Touchdowns are the physics' own reports
    (``vehicle.contact``, ``vehicle.airborne_max_tilt``, checked in every physics step), so a long
    constant-command call misses none.
    """
    dt = vehicle.config.dt
    events: list[Event] = []
    while steps > 0:
        t = vehicle.t
        now = t if clock is None else clock
        landed = vehicle.landed
        events = autopilot.update(t, now, vehicle.state, landed, vehicle.contact, vehicle.airborne_max_tilt)
        n = min(steps_per_tick, steps)
        if n < steps and not events:
            steady = autopilot.steady_for(now, landed)
            if steady > 0.0:
                if clock is not None or math.isinf(steady):
                    n = steps  # the offboard clock stands still during this call, or nothing can change
                else:
                    n = min(steps, max(n, int(steady / dt + 1e-9) // steps_per_tick * steps_per_tick))
        vehicle.step(autopilot.u, n * dt)
        steps -= n
        if steps > 0 and on_tick is not None:
            on_tick(events)
    late = autopilot.check(vehicle.state, vehicle.contact, vehicle.airborne_max_tilt)
    if late:
        events = events + late
    if on_tick is not None:
        on_tick(events)
