"""Watching the vehicle: its clock (:class:`TimeGuard`) and its state (:class:`VehicleMonitor`).

Pure logic, no I/O: messages in, verdicts out.  The flight asks :attr:`VehicleMonitor.failure` after
every control step; the first thing that went wrong is kept there as one line.

What counts as the flight going wrong (C3.11, and what a PX4 / ArduPilot user expects):

* the vehicle disarms while the flight is commanding it (forced disarm, a crash, a failsafe);
* its mode leaves the offboard mode while flying, or leaves LAND while landing;
* its HEARTBEAT ``system_status`` turns CRITICAL (failsafe) while flying, or EMERGENCY at any time;
* a STATUSTEXT reports a crash (severity EMERGENCY, or the text begins with "Crash");
* a parameter the companion read (actuator scales, lockstep step, ...) is changed by someone else —
  the vehicle broadcasts PARAM_VALUE on every change;
* the vehicle reboots (its ``time_boot_ms`` starts again; :class:`TimeGuard`).
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from quadlink.link.services import enum_name, param_name  # noqa: E402

# TimeGuard verdicts
ACCEPT, STALE, DROPPED, REBOOT, JUMP = "accept", "stale", "dropped", "reboot", "jump"


class TimeGuard:
    """The ``time_boot_ms`` of one telemetry stream: monotonic, and no step beyond what can be real.

    A sample is accepted if it is newer than the last accepted one by at most
    ``max(floor_s, rate_bound × wall seconds since then)`` — the vehicle's clock may run faster than
    the wall clock (a sped-up simulator) but not without bound.  Older or equal samples are stale
    (UDP reordering, duplicates).  Anything else is dropped and counted — one spoofed
    ``time_boot_ms = 0xFFFFFFF0`` must not latch the stream in the future.  Only ``confirm``
    consecutive out-of-window samples that agree with each other move the stream to a new timeline:
    backwards by more than ``reboot_s`` it is a reboot, forwards a clock jump (both reported).

    Times: ``ms`` [ms] vehicle time, ``wall`` [s] monotonic wall clock.
    """

    def __init__(
        self, floor_s: float = 2.0, rate_bound: float = 50.0, reboot_s: float = 1.0, confirm: int = 3
    ) -> None:
        self.floor_ms = floor_s * 1000.0
        self.rate_bound = rate_bound
        self.reboot_ms = reboot_s * 1000.0
        self.confirm = confirm
        self.last_ms: int | None = None
        self._last_wall = 0.0
        self._candidate: list[tuple[int, float]] = []
        #: Samples dropped as impossible (out of the window and not, or not yet, confirmed).
        self.dropped = 0
        #: Stale samples (not newer than the last accepted one).
        self.stale = 0

    def _window(self, since_wall: float) -> float:
        return max(self.floor_ms, self.rate_bound * since_wall * 1000.0)

    def check(self, ms: int, wall: float) -> str:
        """Verdict for a sample stamped ``ms`` arriving at ``wall``: ACCEPT, STALE, DROPPED, REBOOT
        (accepted as the start of a new timeline) or JUMP (accepted after a confirmed forward jump)."""
        last = self.last_ms
        if last is None:
            self._take(ms, wall)
            return ACCEPT
        d = ms - last
        if 0 < d <= self._window(wall - self._last_wall):
            self._candidate.clear()
            self._take(ms, wall)
            return ACCEPT
        if d <= 0 and -d <= self.reboot_ms:
            self.stale += 1
            return STALE
        # Out of the window: a candidate for a new timeline, or garbage.
        cand = self._candidate
        if cand and not (0 < ms - cand[-1][0] <= self._window(wall - cand[-1][1])):
            cand.clear()
        cand.append((ms, wall))
        if len(cand) < self.confirm:
            self.dropped += 1
            return DROPPED
        self.dropped -= len(cand) - 1  # those were the new timeline after all
        cand.clear()
        self._take(ms, wall)
        return REBOOT if d < 0 else JUMP

    def _take(self, ms: int, wall: float) -> None:
        self.last_ms = ms
        self._last_wall = wall

    def reset(self) -> None:
        self.last_ms = None
        self._candidate.clear()


#: Phases of a flight (what the monitor expects of the vehicle).
IDLE, STARTING, FLYING, LANDING, DONE = "idle", "starting", "flying", "landing", "done"
#: Relative tolerance for "a parameter changed" (REAL32 on the wire).
PARAM_RTOL = 1e-6


class VehicleMonitor:
    """The vehicle's state as its messages tell it, and the first sign that the flight went wrong.

    ``is_offboard(custom_mode)``, ``is_land(custom_mode)``, ``mode_name(custom_mode)`` come from the
    autopilot profile (:mod:`quadlink.profiles`).  Call :meth:`attach` to subscribe to a connection.
    """

    SUBSCRIBES = (
        mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink.MAVLINK_MSG_ID_STATUSTEXT,
        mavlink.MAVLINK_MSG_ID_PARAM_VALUE,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS,
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    )

    def __init__(
        self,
        is_offboard: Callable[[int], bool],
        is_land: Callable[[int], bool],
        mode_name: Callable[[int], str],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.is_offboard = is_offboard
        self.is_land = is_land
        self.mode_name = mode_name
        self.clock = clock
        self.phase = IDLE
        self.heartbeat: Any = None
        self.heartbeat_wall = -math.inf
        self.heartbeats = 0
        self.landed_state: int | None = None
        self.sys_status: Any = None
        self.estimator_status: Any = None
        self.ekf_status: Any = None
        self.home_position: Any = None
        #: The last STATUSTEXTs as (wall time, severity, text).
        self.texts: deque[tuple[float, int, str]] = deque(maxlen=64)
        self.crash: str | None = None
        self.watched: dict[str, float] = {}
        self.param_changes: list[tuple[str, float, float]] = []
        self.reboots = 0
        #: The first thing that went wrong (one line), or None.
        self.failure: str | None = None
        #: The mode another party (pilot, GCS, the vehicle's failsafe) took the vehicle into from offboard.
        self.taken_over: str | None = None
        self._offboard_seen = False

    def attach(self, conn: Any) -> None:
        handlers = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.on_heartbeat,
            mavlink.MAVLINK_MSG_ID_STATUSTEXT: self.on_statustext,
            mavlink.MAVLINK_MSG_ID_PARAM_VALUE: self.on_param_value,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.on_extended_sys_state,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._keep("sys_status"),
            mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._keep("estimator_status"),
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self._keep("ekf_status"),
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._keep("home_position"),
        }
        for mid, h in handlers.items():
            conn.subscribe(mid, h)

    def _keep(self, attr: str) -> Callable[[Any], None]:
        def store(m: Any) -> None:
            setattr(self, attr, m)

        return store

    # ------------------------------------------------------------------ state
    @property
    def armed(self) -> bool:
        hb = self.heartbeat
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def custom_mode(self) -> int | None:
        return None if self.heartbeat is None else int(self.heartbeat.custom_mode)

    @property
    def mode(self) -> str:
        m = self.custom_mode
        return "?" if m is None else self.mode_name(m)

    @property
    def system_status(self) -> int | None:
        return None if self.heartbeat is None else int(self.heartbeat.system_status)

    def landed_text(self) -> str:
        s = self.landed_state
        return "no landed state" if s is None else enum_name("MAV_LANDED_STATE", s)

    def recent_texts(self, since: float = -math.inf, max_severity: int = 7) -> list[str]:
        """STATUSTEXTs received since wall time ``since`` with severity ≤ ``max_severity``."""
        return [t for w, s, t in self.texts if w >= since and s <= max_severity]

    # ------------------------------------------------------------------ expectations
    def set_phase(self, phase: str) -> None:
        """IDLE (nothing expected), STARTING (arming / mode switch in progress), FLYING (armed, in the
        offboard mode once it was seen), LANDING (in LAND until disarmed), DONE."""
        self.phase = phase
        if phase == FLYING:
            self._offboard_seen = self.custom_mode is not None and self.is_offboard(self.custom_mode)

    def watch_param(self, name: str, value: float) -> None:
        """Report a change of ``name`` from ``value`` (a parameter this flight relies on)."""
        self.watched[name] = float(value)

    def fail(self, why: str) -> None:
        if self.failure is None:
            self.failure = why

    def note_reboot(self, detail: str) -> None:
        self.reboots += 1
        self.fail(f"vehicle rebooted ({detail})")

    # ------------------------------------------------------------------ handlers
    def on_heartbeat(self, m: Any) -> None:
        self.heartbeat = m
        self.heartbeat_wall = self.clock()
        self.heartbeats += 1
        status = int(m.system_status)
        if status == mavlink.MAV_STATE_EMERGENCY and self.phase != IDLE:
            self.fail(f"vehicle in emergency ({self._what()})")
        if self.phase == FLYING:
            if not self.armed:
                self.fail(f"vehicle disarmed in flight ({self._what()})")
            elif status == mavlink.MAV_STATE_CRITICAL:
                self.fail(f"vehicle failsafe ({self._what()})")
            elif self.is_offboard(int(m.custom_mode)):
                self._offboard_seen = True
            elif self._offboard_seen:
                if self.failure is None:  # another party chose this mode: the pilot, a GCS, a failsafe
                    self.taken_over = self.mode
                self.fail(f"vehicle left offboard control ({self._what()})")
        elif self.phase == LANDING and self.armed and not self.is_land(int(m.custom_mode)):
            self.fail(f"vehicle left LAND while armed ({self._what()})")

    def _what(self) -> str:
        return f"mode {self.mode}, {'armed' if self.armed else 'disarmed'}, {self.landed_text()}"

    def on_statustext(self, m: Any) -> None:
        text = m.text.decode("ascii", "replace") if isinstance(m.text, bytes) else str(m.text)
        text = text.rstrip("\x00").strip()
        sev = int(m.severity)
        self.texts.append((self.clock(), sev, text))
        if text.lower().startswith("crash") or (sev == mavlink.MAV_SEVERITY_EMERGENCY and self.phase != IDLE):
            self.crash = self.crash or text
            self.fail(f"vehicle reported: {text}")

    def on_param_value(self, m: Any) -> None:
        name = param_name(m.param_id)
        old = self.watched.get(name)
        if old is None:
            return
        new = float(m.param_value)
        if not (math.isfinite(new) and abs(new - old) <= PARAM_RTOL * max(1.0, abs(old))):
            self.param_changes.append((name, old, new))
            self.watched[name] = new
            if self.phase != IDLE:
                self.fail(f"parameter {name} changed by someone else ({old:g} -> {new:g})")

    def on_extended_sys_state(self, m: Any) -> None:
        s = int(m.landed_state)
        self.landed_state = None if s == mavlink.MAV_LANDED_STATE_UNDEFINED else s
