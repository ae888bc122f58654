"""The flight loop's plant port over MAVLink (``PlantPort``: ``observe()`` / ``actuate(out)``).

``observe()`` waits for a fresh ATTITUDE + LOCAL_POSITION_NED pair (both stamped later than the
previous observation) and converts it to the model state (:mod:`quadlink.frames`), in the anchor
frame (:mod:`quadlink.link.anchor`).  ``actuate()`` packs one setpoint stamped with the vehicle time
of the observation it was computed from: SET_ACTUATOR_CONTROL_TARGET.time_usec or
SET_ATTITUDE_TARGET.time_boot_ms (C3.3).  Time is always the vehicle's; the wall clock only times
out (lost vehicle) and paces lockstep resends.

Guards on the way in: each stream's ``time_boot_ms`` goes through a
:class:`~quadlink.link.monitor.TimeGuard` (a spoofed far-future stamp is dropped and counted, a
reboot is reported); a sample with a non-finite field is dropped and counted, never a flight abort.

Lockstep: the vehicle advances one step per new setpoint.  When no fresh observation arrives within
:data:`RESEND_FIRST_S` wall seconds, the last setpoint is sent again with the same stamp (the vehicle
treats that as a resend: no step, it answers with the current state), backing off to
:data:`RESEND_MAX_S`, so a lost datagram in either direction costs a resend, not the flight.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from quadlink import frames  # noqa: E402
from quadlink.link.anchor import Anchor  # noqa: E402
from quadlink.link.connection import MavlinkConnection  # noqa: E402
from quadlink.link.errors import VehicleLostError  # noqa: E402
from quadlink.link.monitor import DROPPED, JUMP, REBOOT, STALE, TimeGuard  # noqa: E402
from quadlink.link.setpoints import (  # noqa: E402
    ATTITUDE_IGNORE_RATES,
    ActuatorScales,
    actuator_controls,
    attitude_setpoint,
)
from quadlink.loop import Observation  # noqa: E402
from quadlink.model import NominalModel  # noqa: E402

#: Lockstep: first resend of the last setpoint after this long without a fresh observation [wall s],
#: doubling up to RESEND_MAX_S.
RESEND_FIRST_S = 0.05
RESEND_MAX_S = 0.16


class MavlinkPort:
    """The flight loop's plant port over a :class:`MavlinkConnection`.

    Parameters
    ----------
    conn : the connection (the vehicle is known: a HEARTBEAT has arrived).
    output : ``"actuator"`` (SET_ACTUATOR_CONTROL_TARGET, needs ``scales``) or ``"attitude"``
        (SET_ATTITUDE_TARGET with normalized thrust from ``model``).
    model : nominal model (thrust normalisation; hover thrust of the hold setpoint).
    scales : the vehicle's published actuator scales (actuator output).
    lockstep : the vehicle steps once per setpoint; resend on loss (module docstring).
    lost_timeout : wall seconds without a fresh observation before :class:`VehicleLostError`.
    on_reboot : called with one line when the vehicle's clock restarts (a reboot).
    """

    def __init__(
        self,
        conn: MavlinkConnection,
        output: str,
        model: NominalModel,
        scales: ActuatorScales | None = None,
        lockstep: bool = False,
        lost_timeout: float = 0.5,
        on_reboot: Any = None,
    ) -> None:
        if output not in ("actuator", "attitude"):
            raise ValueError(f"output must be 'actuator' or 'attitude', got {output!r}")
        if output == "actuator" and scales is None:
            raise ValueError("actuator output needs the vehicle's actuator scales")
        self.conn = conn
        self.output = output
        self.model = model
        self.scales = scales
        self.lockstep = lockstep
        self.lost_timeout = lost_timeout
        self.on_reboot = on_reboot
        self.anchor = Anchor()
        self.vehicle_time = 0.0  # latest observed vehicle time [s]
        self.last_state: np.ndarray | None = None  # latest observation, model frame (not anchored)
        self.cycles = 0
        self.resends = 0
        #: Telemetry samples dropped: a non-finite field, or an impossible time stamp.
        self.nan_samples = 0
        #: Telemetry samples accepted per stream (the achieved stream rates).
        self.att_samples = 0
        self.pos_samples = 0
        #: Confirmed forward jumps of the vehicle clock (accepted after TimeGuard.confirm samples).
        self.clock_jumps = 0
        self.att_guard = TimeGuard()
        self.pos_guard = TimeGuard()
        self._att: Any = None
        self._pos: Any = None
        self._obs_ms = -1
        self._seen_ms = 0
        self._last_msg: Any = None
        # One message object per setpoint type, refilled each step (no per-step object; the packed
        # bytes are pymavlink's own pack()).
        mav, ts, tc = conn.mav, conn.target_system, conn.target_component
        self._act_msg = mav.set_actuator_control_target_encode(0, 0, ts, tc, [0.0] * 8)
        self._att_msg = mav.set_attitude_target_encode(
            0, ts, tc, ATTITUDE_IGNORE_RATES, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0
        )
        conn.subscribe(mavlink.MAVLINK_MSG_ID_ATTITUDE, self._on_attitude)
        conn.subscribe(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self._on_position)

    # ------------------------------------------------------------------ telemetry in
    def _take(self, m: Any, guard: TimeGuard, what: str) -> bool:
        ms = int(m.time_boot_ms)
        verdict = guard.check(ms, time.monotonic())
        if verdict in (STALE, DROPPED):
            return False
        if verdict == REBOOT:
            self._obs_ms = -1
            if self.on_reboot is not None:
                self.on_reboot(f"{what} time_boot_ms went back to {ms} ms")
        elif verdict == JUMP:
            self.clock_jumps += 1
        if ms > self._seen_ms or verdict == REBOOT:
            self._seen_ms = ms
        return True

    def _on_attitude(self, m: Any) -> None:
        # One test for all six: a NaN or an infinity anywhere makes the sum non-finite (and a sum
        # that overflows float32-range values cannot come from a real attitude either).
        if not math.isfinite(m.roll + m.pitch + m.yaw + m.rollspeed + m.pitchspeed + m.yawspeed):
            self.nan_samples += 1
            return
        if self._take(m, self.att_guard, "ATTITUDE"):
            self._att = m
            self.att_samples += 1

    def _on_position(self, m: Any) -> None:
        if not math.isfinite(m.x + m.y + m.z + m.vx + m.vy + m.vz):
            self.nan_samples += 1
            return
        if self._take(m, self.pos_guard, "LOCAL_POSITION_NED"):
            self._pos = m
            self.pos_samples += 1

    @property
    def dropped_stamps(self) -> int:
        """Samples dropped for an impossible time stamp (both streams)."""
        return self.att_guard.dropped + self.pos_guard.dropped

    def _fresh(self) -> bool:
        a, p = self._att, self._pos
        return (
            a is not None
            and p is not None
            and a.time_boot_ms > self._obs_ms
            and p.time_boot_ms > self._obs_ms
        )

    def observe(self) -> Observation:
        """Wait for a fresh ATTITUDE + LOCAL_POSITION_NED pair → model state (anchor frame) and time.

        Raises :class:`VehicleLostError` after ``lost_timeout`` wall seconds without one.
        """
        conn = self.conn
        now = time.monotonic()
        deadline = now + self.lost_timeout
        wait = RESEND_FIRST_S
        next_resend = now + wait if self.lockstep else math.inf
        while not self._fresh():
            now = time.monotonic()
            if now >= deadline:
                raise VehicleLostError(
                    f"vehicle lost: no fresh ATTITUDE + LOCAL_POSITION_NED for {self.lost_timeout:g} s "
                    f"(last vehicle time {self.vehicle_time:.3f} s)"
                )
            if now >= next_resend:
                if self._last_msg is not None:
                    conn.send(self._last_msg)
                    self.resends += 1
                wait = min(2.0 * wait, RESEND_MAX_S)
                next_resend = now + wait
            # In lockstep the answer to the setpoint just sent is not there yet: wait before reading.
            conn.receive(min(deadline, next_resend) - now, wait_first=self.lockstep)
        a, p = self._att, self._pos
        ms = max(a.time_boot_ms, p.time_boot_ms)
        state = frames.model_state_from_ned(
            frames.NedState(
                (p.x, p.y, p.z),
                (p.vx, p.vy, p.vz),
                a.roll,
                a.pitch,
                a.yaw,
                a.rollspeed,
                a.pitchspeed,
                a.yawspeed,
            )
        )
        self._obs_ms = ms
        self.vehicle_time = ms / 1000.0
        self.last_state = state
        self.cycles += 1
        local = state if self.anchor.is_identity else self.anchor.to_local(state)
        return Observation(t=self.vehicle_time, state=local)

    # ------------------------------------------------------------------ setpoints out
    def _stamp_ms(self) -> int:
        """Vehicle time of the observation the next setpoint answers [ms] (before the first
        observation: the newest telemetry seen)."""
        return self._obs_ms if self._obs_ms >= 0 else self._seen_ms

    def _send(self, msg: Any) -> None:
        self.conn.send(msg)
        self._last_msg = msg

    def _actuator(self, controls: list[float]) -> None:
        m = self._act_msg
        m.time_usec = self._stamp_ms() * 1000
        m.controls = controls
        self._send(m)

    def _attitude(self, q: tuple[float, float, float, float], thrust: float) -> None:
        m = self._att_msg
        m.time_boot_ms = self._stamp_ms()
        m.q = q
        m.thrust = thrust
        self._send(m)

    def actuate(self, out: Any) -> None:
        """Send one setpoint for ``out`` (a ``quadlink.control.api.ControlOutput``: ``u`` in actuator
        mode, ``attitude`` in attitude mode; a missing one is a programming error → ValueError)."""
        if self.output == "actuator":
            assert self.scales is not None
            if out.u is None:
                raise ValueError("--output actuator needs a controller that gives U1..U4")
            self._actuator(actuator_controls(out.u, self.scales))
        else:
            a = out.attitude
            if a is None:
                raise ValueError("--output attitude needs a controller that gives an attitude command")
            yaw = self.anchor.yaw_to_model(a.yaw)
            self._attitude(*attitude_setpoint(a.roll, a.pitch, yaw, float(a.thrust), self.model.max_thrust))

    def actuate_idle(self) -> None:
        """Zero thrust and torque (actuator), or level attitude at zero thrust (attitude): the
        pre-stream on the ground."""
        if self.output == "actuator":
            self._actuator([0.0] * 8)
        else:
            self._attitude(
                attitude_setpoint(0.0, 0.0, self._current_yaw(), 0.0, self.model.max_thrust)[0], 0.0
            )

    def actuate_hold(self) -> None:
        """Level attitude at the current heading and hover thrust, as SET_ATTITUDE_TARGET in either
        output mode: the safe keep-alive while the vehicle's own LAND flies it (if anyone switched
        the vehicle back to offboard, its own attitude loop would hold it level, not raw torques)."""
        m = self.model
        self._attitude(*attitude_setpoint(0.0, 0.0, self._current_yaw(), m.hover_thrust, m.max_thrust))

    def _current_yaw(self) -> float:
        return float(self.last_state[10]) if self.last_state is not None else 0.0
