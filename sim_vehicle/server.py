"""The vehicle's MAVLink 2 endpoint: sockets, clock, telemetry schedule, commands, setpoints.

One UDP socket (``--bind``, default an ephemeral port) sends every telemetry datagram to each output
(``--out``, default 127.0.0.1:14550) and to every peer that has sent it a valid message; any of them
may command the vehicle.  Encoding and parsing are pymavlink's (``dialects.v20.common``); every
datagram is parsed on its own, and nothing a datagram contains can stop the loop: each failure is
counted under a reason (see :class:`Counters`) and the vehicle keeps flying.

Clock.  Without ``--lockstep`` the physics follows the wall clock × ``speedup`` in inner ticks of
1 ms simulated time (the inner attitude loop's period); telemetry is scheduled in simulated time.
With ``--lockstep`` every accepted setpoint advances the physics by SIM_LOCKSTEP_DT and is answered
at once by ATTITUDE, ATTITUDE_QUATERNION and LOCAL_POSITION_NED stamped with the new time.  The
offboard-loss timeout then counts wall time; when the vehicle flies itself (armed, not OFFBOARD,
and not idling on the ground in STANDBY) and no setpoint has come for COM_OF_LOSS_T, the clock
free-runs at ``speedup`` so a failsafe can land.
HEARTBEAT is sent at 1 Hz wall clock in every mode.  See docs/vehicle.md.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import select
import signal
import socket
import sys
import time
from collections import Counter
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from sim_vehicle import frames, sensors, telemetry  # noqa: E402
from sim_vehicle.commander import FORCE_DISARM_MAGIC, Commander, Event, Mode  # noqa: E402
from sim_vehicle.commands import (  # noqa: E402
    ActuatorSetpoint,
    AttitudeSetpoint,
    decode_actuator_target,
    decode_attitude_target,
)
from sim_vehicle.impairment import ImpairmentConfig, LinkImpairment  # noqa: E402
from sim_vehicle.inner_loop import AttitudeGains, HoldGains, attitude_torques, hold_command  # noqa: E402
from sim_vehicle.param_table import ParamTable, default_specs  # noqa: E402
from sim_vehicle.params import SimConfig, VehicleParams  # noqa: E402

COMP_ID = 1
#: Inner-loop / telemetry tick in simulated seconds (rounded to a whole number of physics steps).
INNER_TICK_S = 0.001
HEARTBEAT_PERIOD_S = 1.0
#: Lockstep: re-send the last state at this wall period when no setpoint has come for a while.
IDLE_RESEND_S = 0.2
#: Max datagrams read per loop pass and max inner ticks per pass (keeps both sides responsive).
MAX_RX_PER_PASS = 256
MAX_TICKS_PER_PASS = 20
#: Longest single kernel call while the command is constant [physics steps].
MAX_CHUNK_STEPS = 200
#: If the physics falls this far behind the wall clock [wall s], re-anchor (count a clock slip).
MAX_LAG_S = 0.25
MAX_PEERS = 16
#: A peer that has not sent a valid message for this long stops getting telemetry [wall s].
PEER_TIMEOUT_S = 30.0
#: Minimum wall time between two STATUSTEXTs about the same rejection reason [s].
REJECT_TEXT_PERIOD_S = 1.0
#: Default stream rates [Hz, simulated time]; set_message_interval changes them.
DEFAULT_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 200.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 200.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 200.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 50.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
#: Sent right after each lockstep step (and at the stream rates otherwise).
STATE_STREAMS = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
)
#: How many leading params each handled command reads (those must be finite; the rest may be NaN).
COMMAND_PARAMS_USED = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: 1,  # param2 (force) is read only if finite
    mavlink.MAV_CMD_DO_SET_MODE: 2,
    mavlink.MAV_CMD_NAV_LAND: 0,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: 2,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: 1,
    mavlink.MAV_CMD_REQUEST_MESSAGE: 1,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: 0,
}
#: Messages only sent on request (MAV_CMD_REQUEST_MESSAGE).
ON_REQUEST = (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mavlink.MAVLINK_MSG_ID_HOME_POSITION)


@dataclass(frozen=True)
class ServerOptions:
    """Process-level settings (the physics ones live in VehicleParams / SimConfig).

    outputs: (host, port) telemetry destinations; bind: local (host, port) or None (ephemeral on a
    loopback or wildcard address); speedup: sim seconds per wall second; lockstep; signing_key:
    32-byte MAVLink 2 key or None; impairment per direction; seed for the link impairment;
    duration: exit after this many sim seconds (wall seconds in lockstep), None = run until signalled.
    """

    sysid: int = 1
    outputs: tuple[tuple[str, int], ...] = (("127.0.0.1", 14550),)
    bind: tuple[str, int] | None = None
    speedup: float = 1.0
    lockstep: bool = False
    signing_key: bytes | None = None
    impairment: ImpairmentConfig = field(default_factory=ImpairmentConfig)
    seed: int = 0
    duration: float | None = None
    quiet: bool = False


class Counters:
    """Received datagrams / messages and rejections by reason (printed on exit)."""

    def __init__(self) -> None:
        self.received = Counter()
        self.rejected = Counter()

    def as_dict(self) -> dict:
        return {
            "received": dict(sorted(self.received.items())),
            "rejected": dict(sorted(self.rejected.items())),
            "rejected_total": sum(self.rejected.values()),
        }


def _bad_data_reason(text: str) -> str:
    t = text.lower()
    if "crc" in t:
        return "bad_crc"
    if "prefix" in t:
        return "bad_prefix"
    if "length" in t:
        return "bad_length"
    if "incompat" in t:
        return "bad_incompat_flags"
    return "malformed"


class VehicleServer:
    """A simulated vehicle behind one MAVLink 2 UDP socket; :meth:`run` until signalled or done."""

    def __init__(self, vehicle, params: VehicleParams, config: SimConfig, options: ServerOptions) -> None:
        self.vehicle = vehicle
        self.params = params
        self.config = config
        self.opt = options
        self.counters = Counters()
        self.table = ParamTable(default_specs(params))
        self.commander = Commander(self.table)
        self._sensor_rng = np.random.default_rng([config.seed, 101])
        self._imp_in = LinkImpairment(options.impairment, np.random.default_rng([options.seed, 102]))
        self._imp_out = LinkImpairment(options.impairment, np.random.default_rng([options.seed, 103]))
        self.mav_out = mavlink.MAVLink(None, srcSystem=options.sysid, srcComponent=COMP_ID)
        self.mav_in = mavlink.MAVLink(None, srcSystem=options.sysid, srcComponent=COMP_ID)
        self.mav_in.robust_parsing = True
        if options.signing_key is not None:
            self._setup_signing(options.signing_key)
        self._steps_per_tick = max(1, round(INNER_TICK_S / config.dt))
        self._intervals = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ.items()}
        self._next_due = dict.fromkeys(self._intervals, 0.0)
        self.setpoint: ActuatorSetpoint | AttitudeSetpoint | None = None
        self._thrust_hold = 0.0
        self._meas = np.array(vehicle.state, dtype=float)
        self._meas_t = -1.0
        self._peers: list[tuple[str, int]] = list(options.outputs)
        self._static_peers = len(self._peers)
        self._peer_seen: dict[tuple[str, int], float] = {}
        self._reject_text_at: dict[str, float] = {}
        self._stop = False
        self._free_running = False
        self._last_setpoint_wall = -math.inf
        self._last_step_wall = 0.0
        self._unix0 = time.time()
        self.sock = self._open_socket()

    # ------------------------------------------------------------------ setup
    def _setup_signing(self, key: bytes) -> None:
        # MAVLink 2 signing timestamps count 10 µs since 2015-01-01 (a link-security clock, wall time).
        stamp = int((time.time() - 1420070400) * 1e5)
        for mav in (self.mav_out, self.mav_in):
            mav.signing.secret_key = key
            mav.signing.timestamp = stamp
            mav.signing.link_id = 0
        self.mav_out.signing.sign_outgoing = True
        self.mav_in.signing.allow_unsigned_callback = lambda _mav, _msgid: False

    def _open_socket(self) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        if self.opt.bind is not None:
            sock.bind(self.opt.bind)
        else:
            loopback = all(h.startswith("127.") or h == "localhost" for h, _ in self.opt.outputs)
            sock.bind(("127.0.0.1" if loopback else "0.0.0.0", 0))
        sock.setblocking(False)
        return sock

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    # ------------------------------------------------------------------ clock helpers
    def _offboard_clock(self, wall: float) -> float:
        return wall if self.opt.lockstep else self.vehicle.t

    def _mode_flags(self) -> int:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.commander.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.commander.mode == Mode.OFFBOARD:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        return base

    def _system_status(self) -> int:
        if self.commander.failsafe:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.commander.armed else mavlink.MAV_STATE_STANDBY

    # ------------------------------------------------------------------ sending
    def _pack(self, msg) -> bytes:
        buf = bytes(msg.pack(self.mav_out))
        self.mav_out.seq = (self.mav_out.seq + 1) % 256
        return buf

    def _sendto(self, buf: bytes, addr: tuple[str, int], now: float) -> None:
        for item in self._imp_out.submit(now, (buf, addr)):
            self._raw_send(*item)

    def _raw_send(self, buf: bytes, addr: tuple[str, int]) -> None:
        try:
            self.sock.sendto(buf, addr)
        except OSError:
            self.counters.received["send_errors"] += 1

    def send_all(self, msg, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        buf = self._pack(msg)
        for addr in self._peers:
            self._sendto(buf, addr, now)

    def send_one(self, msg, addr: tuple[str, int], now: float | None = None) -> None:
        self._sendto(self._pack(msg), addr, time.monotonic() if now is None else now)

    def announce(self, event: Event) -> None:
        self.send_all(telemetry.statustext(self.mav_out, event.severity, event.text))
        if not self.opt.quiet:
            print(f"sim-vehicle: {event.text}", flush=True)

    def _reject(self, reason: str, wall: float, text: bool = True) -> None:
        self.counters.rejected[reason] += 1
        if text and wall - self._reject_text_at.get(reason, -math.inf) >= REJECT_TEXT_PERIOD_S:
            self._reject_text_at[reason] = wall
            self.send_all(telemetry.statustext(self.mav_out, 4, f"Rejected: {reason}"), wall)

    # ------------------------------------------------------------------ telemetry
    def _measure(self) -> np.ndarray:
        """Sensor model applied to the true state, once per simulated instant (cached)."""
        t = self.vehicle.t
        if t != self._meas_t:
            state = np.array(self.vehicle.state, dtype=float)
            scale = self.config.sensor_noise
            self._meas = sensors.measure(state, self._sensor_rng, scale) if scale > 0 else state
            self._meas_t = t
        return self._meas

    def _build(self, msg_id: int):
        v, meas = self.vehicle, self._measure()
        t = v.t
        mo = self.mav_out
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            return telemetry.attitude(mo, t, meas)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return telemetry.attitude_quaternion(mo, t, meas)
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return telemetry.local_position_ned(mo, t, meas)
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return telemetry.global_position_int(mo, t, meas, self.config)
        if msg_id == mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            return telemetry.servo_output_raw(mo, t, v.rotor_speeds, self.params.omega_max)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            return telemetry.sys_status(mo, sum(self.counters.rejected.values()))
        if msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return telemetry.extended_sys_state(mo, v.landed, self.commander.armed, self.commander.mode)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            return telemetry.system_time(mo, t, self._unix0)
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return telemetry.heartbeat(
                mo, self._mode_flags(), int(self.commander.mode), self._system_status()
            )
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return telemetry.autopilot_version(mo, self.opt.sysid)
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return telemetry.home_position(mo, t, self.config)
        return None

    def _send_due_streams(self, now: float, skip_state: bool = False) -> None:
        t = self.vehicle.t
        for mid, interval in self._intervals.items():
            if interval <= 0.0 or (skip_state and mid in STATE_STREAMS):
                continue
            due = self._next_due[mid]
            if t + 1e-9 >= due:
                self._emit(mid, now)
                due += interval
                self._next_due[mid] = due if due > t else t + interval

    def _send_state_now(self, now: float) -> None:
        for mid in STATE_STREAMS:
            if self._intervals.get(mid, 0.0) > 0.0:
                self._emit(mid, now)

    def _emit(self, mid: int, now: float) -> None:
        """Build and send one telemetry message to all peers; a failure is counted, never raised."""
        try:
            self.send_all(self._build(mid), now)
        except Exception:
            self.counters.rejected["telemetry_error"] += 1

    # ------------------------------------------------------------------ control
    def _safe_control(self) -> np.ndarray:
        """:meth:`_control`, guarded: a non-finite command (never expected) becomes zero and is counted."""
        u = self._control()
        if not np.all(np.isfinite(u)):
            self.counters.rejected["control_fault"] += 1
            return np.zeros(4)
        return u

    def _control(self) -> np.ndarray:
        """U1..U4 [N, N·m] (model frame) for the next inner tick, from mode and setpoint."""
        c, v = self.commander, self.vehicle
        if not c.armed:
            return np.zeros(4)
        state = np.asarray(v.state)
        tab = self.table
        if c.mode == Mode.OFFBOARD and self.setpoint is not None:
            sp = self.setpoint
            if isinstance(sp, ActuatorSetpoint):
                return sp.u
            if sp.thrust is not None:
                self._thrust_hold = sp.thrust
            # Eq. 3.3/3.4: commanded body rates (FLU) -> Euler-rate feedforward
            rates_d = frames.euler_rates_from_body_rates(state[6], state[8], *sp.body_rates)
            used = (sp.attitude_used,) * 3
            tau = attitude_torques(state, sp.angles, rates_d, used, self._inertia(), self._att_gains())
            return self._saturate(self._thrust_hold, tau)
        if c.mode == Mode.OFFBOARD or (c.mode == Mode.STANDBY and v.landed):
            return np.zeros(4)
        vz_d = -tab["SIM_LAND_SPEED"] if c.mode == Mode.LAND else None
        u1, phi_d, theta_d = hold_command(
            state, c.hold_pos, vz_d, self.params.mass, self.params.g, self._hold_gains()
        )
        angles = (phi_d, theta_d, c.hold_psi)
        tau = attitude_torques(
            state, angles, (0.0, 0.0, 0.0), (True, True, True), self._inertia(), self._att_gains()
        )
        return self._saturate(u1, tau)

    def _control_is_constant(self) -> bool:
        c = self.commander
        if not c.armed:
            return True
        return c.mode == Mode.OFFBOARD and isinstance(self.setpoint, ActuatorSetpoint)

    def _inertia(self) -> tuple[float, float, float]:
        return (self.params.Ix, self.params.Iy, self.params.Iz)

    def _att_gains(self) -> AttitudeGains:
        t = self.table
        return AttitudeGains(t["ATT_KP_RP"], t["ATT_KD_RP"], t["ATT_KP_Y"], t["ATT_KD_Y"])

    def _hold_gains(self) -> HoldGains:
        t = self.table
        return HoldGains(t["POS_KP_XY"], t["POS_KD_XY"], t["POS_KP_Z"], t["POS_KD_Z"], t["POS_TILT_MAX"])

    def _scales(self) -> tuple[float, float, float, float]:
        t = self.table
        return (t["SIM_U1_MAX"], t["SIM_U2_MAX"], t["SIM_U3_MAX"], t["SIM_U4_MAX"])

    def _saturate(self, u1: float, tau: np.ndarray) -> np.ndarray:
        s = self._scales()
        return np.array(
            [
                min(max(u1, 0.0), s[0]),
                min(max(tau[0], -s[1]), s[1]),
                min(max(tau[1], -s[2]), s[2]),
                min(max(tau[2], -s[3]), s[3]),
            ]
        )

    def _advance_steps(self, n: int, wall: float) -> None:
        """Advance the physics ``n`` steps: inner ticks, failsafe logic, telemetry due in sim time.

        With a constant command (disarmed, or a direct actuator setpoint) the ``n`` steps are one
        kernel call; otherwise the inner loop runs once per tick of ``_steps_per_tick`` steps.
        """
        dt = self.config.dt
        state_streams = not self.opt.lockstep or self._free_running
        if self._control_is_constant():
            self.vehicle.step(self._safe_control(), n * dt)
            self._after_tick(wall, state_streams)
            return
        while n > 0:
            k = min(self._steps_per_tick, n)
            self.vehicle.step(self._safe_control(), k * dt)
            n -= k
            self._after_tick(wall, state_streams)

    def _steps_to_next_due(self) -> int:
        """Physics steps until the next stream is due (for chunking constant-command stretches)."""
        t, dt = self.vehicle.t, self.config.dt
        due = min((self._next_due[m] for m, iv in self._intervals.items() if iv > 0.0), default=t + 1.0)
        return max(1, math.ceil((due - t) / dt - 1e-6))

    def _after_tick(self, wall: float, state_streams: bool) -> None:
        v = self.vehicle
        for ev in self.commander.update(self._offboard_clock(wall), v.t, np.asarray(v.state), v.landed):
            self.announce(ev)
            self.send_all(self._build(mavlink.MAVLINK_MSG_ID_HEARTBEAT), wall)
        self._send_due_streams(wall, skip_state=not state_streams)

    # ------------------------------------------------------------------ receiving
    def _receive(self, now: float) -> None:
        for _ in range(MAX_RX_PER_PASS):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.counters.received["socket_errors"] += 1
                continue
            self.counters.received["datagrams"] += 1
            for item in self._imp_in.submit(now, (data, addr)):
                self.handle_datagram(*item, now)
        for item in self._imp_in.release(now):
            self.handle_datagram(*item, now)

    def _parse(self, data: bytes) -> tuple[list, int]:
        """pymavlink-parse one datagram from a clean parser state → (messages, leftover bytes)."""
        mav = self.mav_in
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        msgs = mav.parse_buffer(data) or []
        left = mav.buf_len()
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        return msgs, left

    def handle_datagram(self, data: bytes, addr: tuple[str, int], now: float) -> None:
        """Parse and act on one datagram; never raises (every failure is counted)."""
        sig = self.mav_in.signing
        before = (sig.badsig_count, sig.reject_count)
        stamps = dict(sig.stream_timestamps) if sig.secret_key is not None else None
        try:
            msgs, left = self._parse(data)
        except Exception:
            self._reject("parse_error", now, text=False)
            return
        if stamps is not None and sig.badsig_count > before[0]:
            # pymavlink records a stream's timestamp before checking the signature; a forged message
            # must not be able to move a stream's replay window (that would lock out the real sender).
            sig.stream_timestamps = stamps
        if left:
            self._reject("truncated", now, text=False)
        for msg in msgs:
            try:
                self._handle_message(msg, addr, now, before)
            except Exception:
                self._reject("handler_error", now)
            before = (sig.badsig_count, sig.reject_count)

    def _handle_message(self, msg, addr, now: float, sig_before: tuple[int, int]) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            sig = self.mav_in.signing
            if sig.badsig_count > sig_before[0]:
                reason = "bad_signature"
            elif sig.reject_count > sig_before[1]:
                reason = "unsigned"
            else:
                reason = _bad_data_reason(str(getattr(msg, "reason", "")))
            self._reject(reason, now, text=False)
            return
        if mtype.startswith("UNKNOWN"):
            self._reject("unknown_msgid", now, text=False)
            return
        self.counters.received[mtype] += 1
        if addr not in self._peers and len(self._peers) < self._static_peers + MAX_PEERS:
            self._peers.append(addr)
        self._peer_seen[addr] = now
        handler = getattr(self, "_on_" + mtype.lower(), None)
        if handler is None:
            self.counters.received["ignored"] += 1
            return
        handler(msg, addr, now)

    def _targets_us(self, msg, now: float) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.opt.sysid):
            self._reject("other_sysid", now, text=False)
            return False
        if tc not in (0, COMP_ID):
            self._reject("other_component", now, text=False)
            return False
        return True

    # ------------------------------------------------------------------ setpoints
    def _accept_setpoint(self, sp, now: float) -> None:
        self.setpoint = sp
        self.commander.setpoint_received(self._offboard_clock(now))
        self._last_setpoint_wall = now
        if self.opt.lockstep:
            self._free_running = False
            n = max(1, round(self.table["SIM_LOCKSTEP_DT"] / self.config.dt))
            self._advance_steps(n, now)
            self._send_state_now(now)
            self._last_step_wall = now

    def _on_set_actuator_control_target(self, msg, addr, now: float) -> None:
        if not self._targets_us(msg, now):
            return
        sp = decode_actuator_target(list(msg.controls), msg.group_mlx, self._scales())
        if isinstance(sp, str):
            self._reject(sp, now)
            return
        self._accept_setpoint(sp, now)

    def _on_set_attitude_target(self, msg, addr, now: float) -> None:
        if not self._targets_us(msg, now):
            return
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        sp = decode_attitude_target(list(msg.q), rates, msg.thrust, msg.type_mask, self.table["SIM_U1_MAX"])
        if isinstance(sp, str):
            self._reject(sp, now)
            return
        self._accept_setpoint(sp, now)

    # ------------------------------------------------------------------ commands
    def _ack(self, msg, addr, command: int, result: int, now: float) -> None:
        ack = self.mav_out.command_ack_encode(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.send_one(ack, addr, now)

    def _on_command_long(self, msg, addr, now: float) -> None:
        if not self._targets_us(msg, now):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, addr, now, msg.command, p)

    def _on_command_int(self, msg, addr, now: float) -> None:
        if not self._targets_us(msg, now):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg, addr, now, msg.command, p)

    def _command(self, msg, addr, now: float, cmd: int, p: tuple[float, ...]) -> None:
        acc, den = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
        # MAVLink: unused params may be NaN ("default"), so only the params a command uses are checked.
        used = COMMAND_PARAMS_USED.get(cmd, 0)
        if not all(math.isfinite(x) for x in p[:used]):
            self._reject("non_finite", now)
            self._ack(msg, addr, cmd, den, now)
            return
        v = self.vehicle
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                self._reject("out_of_range", now)
                self._ack(msg, addr, cmd, den, now)
                return
            force = math.isfinite(p[1]) and round(p[1]) == FORCE_DISARM_MAGIC
            d = self.commander.arm(p[0] == 1.0, force, v.landed)
            self._decided(d, msg, addr, cmd, now)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or p[1] != int(p[1]):
                self._reject("unsupported_mode", now)
                self._ack(msg, addr, cmd, den, now)
                return
            self._set_mode(int(p[1]), msg, addr, cmd, now)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self._set_mode(int(Mode.LAND), msg, addr, cmd, now)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, addr, cmd, self._set_interval(int(p[0]), p[1]), now)
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0])
            if mid not in self._intervals:
                self._ack(msg, addr, cmd, mavlink.MAV_RESULT_UNSUPPORTED, now)
                return
            iv = self._intervals[mid]
            self._ack(msg, addr, cmd, acc, now)
            self.send_one(
                self.mav_out.message_interval_encode(mid, int(iv * 1e6) if iv > 0 else -1), addr, now
            )
        elif cmd in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            mid = (
                int(p[0])
                if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE
                else mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            )
            reply = self._build(mid) if (mid in self._intervals or mid in ON_REQUEST or mid == 0) else None
            if reply is None:
                self._ack(msg, addr, cmd, mavlink.MAV_RESULT_UNSUPPORTED, now)
                return
            self._ack(msg, addr, cmd, acc, now)
            self.send_one(reply, addr, now)
        else:
            self.counters.rejected["unsupported_command"] += 1
            self._ack(msg, addr, cmd, mavlink.MAV_RESULT_UNSUPPORTED, now)

    def _decided(self, d, msg, addr, cmd: int, now: float) -> None:
        if not d.accepted:
            self.counters.rejected["denied_command"] += 1
        self._ack(
            msg, addr, cmd, mavlink.MAV_RESULT_ACCEPTED if d.accepted else mavlink.MAV_RESULT_DENIED, now
        )
        if d.event is not None:
            self.announce(d.event)
        if d.accepted:
            self.send_all(self._build(mavlink.MAVLINK_MSG_ID_HEARTBEAT), now)

    def _set_mode(self, mode: int, msg, addr, cmd: int, now: float) -> None:
        v = self.vehicle
        d = self.commander.set_mode(mode, self._offboard_clock(now), v.t, np.asarray(v.state))
        self._decided(d, msg, addr, cmd, now)

    def _set_interval(self, mid: int, interval_us: float) -> int:
        if mid not in self._intervals:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if interval_us == -1:
            self._intervals[mid] = 0.0
        elif interval_us == 0:
            self._intervals[mid] = 1.0 / DEFAULT_RATES_HZ[mid]
        elif interval_us >= 1000.0:
            self._intervals[mid] = interval_us * 1e-6
        else:
            return mavlink.MAV_RESULT_DENIED
        self._next_due[mid] = self.vehicle.t
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, msg, addr, now: float) -> None:
        if msg.target_system not in (0, self.opt.sysid):
            self._reject("other_sysid", now, text=False)
            return
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._reject("unsupported_mode", now)
            self._ack(msg, addr, mavlink.MAVLINK_MSG_ID_SET_MODE, mavlink.MAV_RESULT_DENIED, now)
            return
        self._set_mode(int(msg.custom_mode), msg, addr, mavlink.MAVLINK_MSG_ID_SET_MODE, now)

    # ------------------------------------------------------------------ params, timesync
    def _param_value(self, name: str):
        i = self.table.index_of(name)
        return self.mav_out.param_value_encode(
            name.encode(), self.table[name], mavlink.MAV_PARAM_TYPE_REAL32, len(self.table), i
        )

    def _on_param_request_list(self, msg, addr, now: float) -> None:
        if self._targets_us(msg, now):
            for name in self.table.names():
                self.send_one(self._param_value(name), addr, now)

    def _on_param_request_read(self, msg, addr, now: float) -> None:
        if not self._targets_us(msg, now):
            return
        pid = (
            msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        )
        name = self.table.name_at(msg.param_index) if msg.param_index >= 0 else pid.rstrip("\x00")
        if name is None or self.table.index_of(name) is None:
            self._reject("unknown_param", now)
            return
        self.send_one(self._param_value(name), addr, now)

    def _on_param_set(self, msg, addr, now: float) -> None:
        if not self._targets_us(msg, now):
            return
        pid = (
            msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        )
        name = pid.rstrip("\x00")
        if self.table.index_of(name) is None:
            self._reject("unknown_param", now)
            return
        err = self.table.set(name, float(msg.param_value))
        if err is not None:
            self._reject("bad_param_value", now, text=False)
            self.send_all(telemetry.statustext(self.mav_out, 4, f"Param rejected: {err}"[:50]), now)
        self.send_all(self._param_value(name), now)

    def _on_timesync(self, msg, addr, now: float) -> None:
        if msg.tc1 == 0:
            self.send_one(self.mav_out.timesync_encode(int(self.vehicle.t * 1e9), msg.ts1), addr, now)

    def _on_heartbeat(self, msg, addr, now: float) -> None:
        """A peer's heartbeat: it is now a known peer (done by the caller); nothing else."""

    # ------------------------------------------------------------------ main loop
    def stop(self, *_args) -> None:
        self._stop = True

    def run(self) -> Counters:
        """Serve until SIGINT/SIGTERM or ``duration``; returns the counters."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self.stop)
        opt = self.opt
        wall0 = time.monotonic()
        self._unix0 = time.time()
        anchor = (wall0, self.vehicle.t)
        next_hb = wall0
        self._last_setpoint_wall = -math.inf
        self._last_step_wall = wall0
        self._free_running = False
        next_idle = wall0
        self._measure()
        if not opt.quiet:
            h, p = self.local_address
            outs = ", ".join(f"{a}:{b}" for a, b in opt.outputs)
            clock = "lockstep" if opt.lockstep else f"speedup x{opt.speedup:g}"
            print(f"sim-vehicle: sysid {opt.sysid} on udp {h}:{p} -> {outs} ({clock})", flush=True)
        try:
            while not self._stop:
                try:
                    now = time.monotonic()
                    self._receive(now)
                    now = time.monotonic()
                    if opt.lockstep:
                        free = self._lockstep_free_run(now)
                        if free and not self._free_running:
                            anchor = (now, self.vehicle.t)
                        self._free_running = free
                        if free:
                            anchor = self._run_realtime(now, anchor)
                        else:
                            self._after_tick_wall(now)
                            if now - self._last_step_wall >= IDLE_RESEND_S and now >= next_idle:
                                self._send_state_now(now)
                                next_idle = now + IDLE_RESEND_S
                    else:
                        anchor = self._run_realtime(now, anchor)
                    if now >= next_hb:
                        self._expire_peers(now)
                        self.send_all(self._build(mavlink.MAVLINK_MSG_ID_HEARTBEAT), now)
                        next_hb += HEARTBEAT_PERIOD_S
                        if next_hb < now:
                            next_hb = now + HEARTBEAT_PERIOD_S
                    for item in self._imp_out.release(now):
                        self._raw_send(*item)
                    if opt.duration is not None:
                        elapsed = (now - wall0) if opt.lockstep else self.vehicle.t
                        if elapsed >= opt.duration:
                            break
                    self._wait(now, anchor, next_hb)
                except Exception as exc:  # an internal bug must not take the vehicle down
                    self.counters.rejected["loop_error"] += 1
                    if self.counters.rejected["loop_error"] == 1:
                        print(
                            f"sim-vehicle: internal error (continuing): {exc!r}", file=sys.stderr, flush=True
                        )
                    time.sleep(0.01)
        finally:
            self.sock.close()
        return self.counters

    def _expire_peers(self, now: float) -> None:
        """Forget peers (not ``--out`` outputs) that have been silent for PEER_TIMEOUT_S."""
        keep = self._peers[: self._static_peers]
        for addr in self._peers[self._static_peers :]:
            if now - self._peer_seen.get(addr, now) <= PEER_TIMEOUT_S:
                keep.append(addr)
            else:
                self._peer_seen.pop(addr, None)
        self._peers = keep

    def _lockstep_free_run(self, now: float) -> bool:
        """Lockstep: let the clock run on its own while the vehicle flies itself (armed, not
        OFFBOARD, no setpoint for COM_OF_LOSS_T wall s) — but not while it idles armed on the
        ground in STANDBY, where nothing needs time to pass (keeps arm-then-stream runs exact)."""
        c = self.commander
        idle_on_ground = c.mode == Mode.STANDBY and self.vehicle.landed
        return (
            c.armed
            and c.mode != Mode.OFFBOARD
            and not idle_on_ground
            and now - self._last_setpoint_wall > self.table["COM_OF_LOSS_T"]
        )

    def _after_tick_wall(self, now: float) -> None:
        v = self.vehicle
        for ev in self.commander.update(self._offboard_clock(now), v.t, np.asarray(v.state), v.landed):
            self.announce(ev)
            self.send_all(self._build(mavlink.MAVLINK_MSG_ID_HEARTBEAT), now)

    def _run_realtime(self, now: float, anchor: tuple[float, float]) -> tuple[float, float]:
        """Advance the physics to the wall clock × speedup (never ahead of it)."""
        target = anchor[1] + (now - anchor[0]) * self.opt.speedup
        dt = self.config.dt
        passes = 0
        while passes < MAX_TICKS_PER_PASS:
            behind = math.floor((target - self.vehicle.t) / dt + 1e-6)
            if 2 * behind < self._steps_per_tick:
                break
            if self._control_is_constant():
                n = min(behind, self._steps_to_next_due(), MAX_CHUNK_STEPS)
            else:
                n = self._steps_per_tick
            self._advance_steps(max(1, n), now)
            passes += 1
        if target - self.vehicle.t > MAX_LAG_S * self.opt.speedup:
            self.counters.received["clock_slips"] += 1
            return (now, self.vehicle.t)
        return anchor

    def _wait(self, now: float, anchor: tuple[float, float], next_hb: float) -> None:
        wake = next_hb
        if not self.opt.lockstep or self._free_running:
            tick = self._steps_per_tick * self.config.dt
            wake = min(wake, anchor[0] + (self.vehicle.t + tick - anchor[1]) / self.opt.speedup)
        else:
            wake = min(wake, now + 0.02)
        nr = self._imp_out.next_release()
        if nr is not None:
            wake = min(wake, nr)
        nr = self._imp_in.next_release()
        if nr is not None:
            wake = min(wake, nr)
        timeout = max(0.0, min(wake - time.monotonic(), 0.05))
        if timeout > 0:
            with contextlib.suppress(OSError, ValueError):
                select.select([self.sock], [], [], timeout)


def print_counters(counters: Counters) -> None:
    """The exit summary: one line of JSON on stdout."""
    print("sim-vehicle: counters " + json.dumps(counters.as_dict(), sort_keys=True), flush=True)
    sys.stdout.flush()
