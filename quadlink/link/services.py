"""MAVLink microservices the companion uses, over one :class:`~quadlink.link.connection.MavlinkConnection`:
commands (COMMAND_LONG → COMMAND_ACK with retries, the command protocol), parameters (PARAM_REQUEST_READ
/ PARAM_SET → PARAM_VALUE), message intervals (MAV_CMD_SET_MESSAGE_INTERVAL) and one-shot requests
(MAV_CMD_REQUEST_MESSAGE).

Every wait takes a ``tick``: called while waiting instead of a bare receive, so a real-time flight
keeps its setpoint stream alive (PX4 leaves OFFBOARD below 2 Hz) while an acknowledgement is pending.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from quadlink.link.connection import MavlinkConnection  # noqa: E402
from quadlink.link.errors import CommandFailedError  # noqa: E402

Tick = Callable[[], None]


def enum_name(enum: str, value: int) -> str:
    """The MAVLink name of ``value`` in enum ``enum`` (e.g. ``MAV_RESULT_DENIED``)."""
    entry = mavlink.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum} {value}"


def param_name(param_id: Any) -> str:
    """A PARAM_VALUE's ``param_id`` as text (pymavlink gives str or bytes, NUL-padded)."""
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return str(param_id).rstrip("\x00")


class Services:
    """Command, parameter and stream services of one vehicle link."""

    def __init__(self, conn: MavlinkConnection) -> None:
        self.conn = conn
        self._acks: dict[int, Any] = {}
        self._params: dict[str, float] = {}
        self._requested: dict[int, Any] = {}
        conn.subscribe(mavlink.MAVLINK_MSG_ID_COMMAND_ACK, self._on_ack)
        conn.subscribe(mavlink.MAVLINK_MSG_ID_PARAM_VALUE, self._on_param)

    def _on_ack(self, m: Any) -> None:
        self._acks[int(m.command)] = m

    def _on_param(self, m: Any) -> None:
        self._params[param_name(m.param_id)] = float(m.param_value)

    def _wait(self, done: Callable[[], bool], deadline: float, tick: Tick | None) -> bool:
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            if tick is not None:
                tick()
            else:
                self.conn.receive(left)
        return True

    # ------------------------------------------------------------------ commands
    def command(
        self,
        command: int,
        params: Iterable[float] = (),
        timeout: float = 0.5,
        retries: int = 3,
        tick: Tick | None = None,
    ) -> int:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK; returns MAV_RESULT.

        Resends (``confirmation`` counting up) up to ``retries`` times; :class:`CommandFailedError`
        if never acknowledged.  IN_PROGRESS acknowledgements extend the wait.
        """
        conn = self.conn
        p = [float(v) for v in params] + [0.0] * 7
        for attempt in range(retries):
            self._acks.pop(command, None)
            conn.send(
                conn.mav.command_long_encode(
                    conn.target_system, conn.target_component, command, attempt, *p[:7]
                )
            )
            deadline = time.monotonic() + timeout
            while self._wait(lambda: command in self._acks, deadline, tick):
                ack = self._acks[command]
                if ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
                    return int(ack.result)
                self._acks.pop(command, None)
                deadline = time.monotonic() + timeout
        raise CommandFailedError(f"vehicle did not acknowledge command {enum_name('MAV_CMD', command)}")

    def require(self, command: int, params: Iterable[float] = (), what: str = "", **kw: Any) -> None:
        """:meth:`command` that raises :class:`CommandFailedError` unless the result is ACCEPTED."""
        result = self.command(command, params, **kw)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            name = what or enum_name("MAV_CMD", command)
            raise CommandFailedError(f"vehicle rejected {name}: {enum_name('MAV_RESULT', result)}")

    def set_mode(self, base_mode: int, main: int, sub: int = 0, what: str = "", **kw: Any) -> None:
        """MAV_CMD_DO_SET_MODE: param1 base mode flags (CUSTOM_MODE_ENABLED set), param2 custom (main)
        mode, param3 custom sub mode (PX4)."""
        base = int(base_mode) | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.require(mavlink.MAV_CMD_DO_SET_MODE, (base, main, sub), what=what or f"mode {main}", **kw)

    def arm(self, arm: bool = True, force: bool = False, **kw: Any) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM (param1 = 1 arm, 0 disarm; param2 = 21196 forces)."""
        self.require(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0 if arm else 0.0, 21196.0 if force else 0.0),
            what="arm" if arm else "disarm",
            **kw,
        )

    def set_message_interval(self, msg_id: int, rate_hz: float, **kw: Any) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ``msg_id`` at ``rate_hz`` (interval µs; ≤ 0 Hz disables it)."""
        interval = 1e6 / rate_hz if rate_hz > 0 else -1.0
        self.require(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            (msg_id, interval),
            what=f"{enum_name('MAVLINK_MSG_ID', msg_id)} interval",
            **kw,
        )

    def request_message(self, msg_id: int, timeout: float = 0.5, tick: Tick | None = None) -> Any:
        """MAV_CMD_REQUEST_MESSAGE and wait for the message; None if unsupported or it never comes."""
        got: list[Any] = []

        def catch(m: Any) -> None:
            got.append(m)

        self.conn.subscribe(msg_id, catch)
        try:
            try:
                result = self.command(
                    mavlink.MAV_CMD_REQUEST_MESSAGE, (msg_id,), timeout=timeout, retries=2, tick=tick
                )
            except CommandFailedError:
                return None
            if result != mavlink.MAV_RESULT_ACCEPTED:
                return None
            self._wait(lambda: bool(got), time.monotonic() + timeout, tick)
            return got[-1] if got else None
        finally:
            self.conn.unsubscribe(msg_id, catch)

    # ------------------------------------------------------------------ parameters
    def param_read(
        self, name: str, timeout: float = 0.5, retries: int = 3, tick: Tick | None = None
    ) -> float:
        """Read one parameter (PARAM_REQUEST_READ); :class:`CommandFailedError` if it never comes."""
        conn = self.conn
        for _ in range(retries):
            self._params.pop(name, None)
            conn.send(
                conn.mav.param_request_read_encode(
                    conn.target_system, conn.target_component, name.encode("ascii"), -1
                )
            )
            if self._wait(lambda: name in self._params, time.monotonic() + timeout, tick):
                return self._params[name]
        raise CommandFailedError(f"vehicle did not answer a read of parameter {name}")

    def param_set(
        self, name: str, value: float, timeout: float = 0.5, retries: int = 3, tick: Tick | None = None
    ) -> float:
        """PARAM_SET (REAL32) and wait for the PARAM_VALUE echo; returns the value the vehicle kept."""
        conn = self.conn
        for _ in range(retries):
            self._params.pop(name, None)
            conn.send(
                conn.mav.param_set_encode(
                    conn.target_system,
                    conn.target_component,
                    name.encode("ascii"),
                    float(value),
                    mavlink.MAV_PARAM_TYPE_REAL32,
                )
            )
            if self._wait(lambda: name in self._params, time.monotonic() + timeout, tick):
                return self._params[name]
        raise CommandFailedError(f"vehicle did not confirm parameter {name} = {value:g}")

    def param_try(self, name: str, timeout: float = 0.3, tick: Tick | None = None) -> float | None:
        """The parameter's value, or None if the vehicle does not answer (it has no such parameter)."""
        try:
            v = self.param_read(name, timeout=timeout, retries=2, tick=tick)
        except CommandFailedError:
            return None
        return v if math.isfinite(v) else None
