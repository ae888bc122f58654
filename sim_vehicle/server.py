"""The vehicle's MAVLink 2 endpoint: links, clock, peers, telemetry schedule and message routing.

Everything the vehicle *decides* is :class:`sim_vehicle.autopilot.Autopilot` (pure logic); this
module is I/O around it: it reads the links (:mod:`sim_vehicle.links`), parses with pymavlink
(dialect ``ardupilotmega``; one parser per peer, never reset), answers commands and parameters,
hands setpoints to the autopilot, advances the physics in inner ticks of 1 ms
(:func:`sim_vehicle.autopilot.fly_ticks`) and sends telemetry.  Nothing a datagram contains can
stop the loop: each failure is counted under a reason (:class:`Counters`) and the vehicle flies on.

Peers.  Every address that sends a valid, allowed message is a peer and gets telemetry, as do the
``--out`` targets and connected stream links.  The table is bounded (:data:`MAX_PEERS` learned
peers, least-recently-seen evicted, never the stream owner; silent ones expire after
:data:`PEER_TIMEOUT_S`).  Message intervals are per peer: SET_MESSAGE_INTERVAL gives the sender a
stream profile of its own and changes nothing anybody else receives.  With SYSID_ENFORCE = 1 only
SYSID_MYGCS and the companion (the vehicle's own sysid with component 191) are heard at all.

Who may command.  Setpoints are taken from the *stream owner* only (contract C3.3,
:class:`sim_vehicle.autopilot.SetpointArbiter`); OFFBOARD asked for by anybody else is denied.

Clock.  Without ``--lockstep`` the physics follows the wall clock × ``speedup``; telemetry is due in
simulated time, and the companion-facing timers (offboard loss, setpoint staleness) run on the
simulated time the wall clock stands for, so that a stall of this process is not taken for a silent
companion.  With ``--lockstep`` (sim personality) every setpoint of the owner with a new stamp
advances the physics by SIM_LOCKSTEP_DT and is answered at once, in one datagram, by ATTITUDE and
LOCAL_POSITION_NED stamped with the new time; a resent setpoint (same stamp) is answered with the
current state and does not step.  Timers that wait for the companion count wall time then; when the
vehicle flies itself (armed, not OFFBOARD, not idle on the ground) and no setpoint has come for
COM_OF_LOSS_T, the clock free-runs at ``speedup`` so that a failsafe can land.
HEARTBEAT is sent at 1 Hz wall clock in every mode.  See docs/vehicle.md.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import select
import signal
import sys
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim_vehicle import frames, sensors, telemetry, wire  # noqa: E402
from sim_vehicle.autopilot import (  # noqa: E402
    FORCE_DISARM_MAGIC,
    INNER_TICK_S,
    Airframe,
    Autopilot,
    Decision,
    Event,
    Mode,
    SetpointArbiter,
    fly_ticks,
)
from sim_vehicle.commands import decode_actuator_target, decode_attitude_target  # noqa: E402
from sim_vehicle.impairment import ImpairmentConfig, LinkImpairment  # noqa: E402
from sim_vehicle.links import UDP_BATCH_BYTES, Link, LinkSpec, UdpLink, open_links  # noqa: E402
from sim_vehicle.param_table import ParamTable  # noqa: E402
from sim_vehicle.params import ConfigError, SimConfig, VehicleParams  # noqa: E402
from sim_vehicle.personality import PERSONALITIES, Personality  # noqa: E402
from sim_vehicle.truth_log import TruthLog  # noqa: E402

log = logging.getLogger("sim_vehicle")

COMP_ID = 1
COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
HEARTBEAT_PERIOD_S = 1.0
#: Lockstep: re-send the last state at this wall period when no setpoint has come for a while.
IDLE_RESEND_S = 0.2
#: Max datagrams read per link per loop pass and max physics calls per pass (keeps both responsive).
MAX_RX_PER_PASS = 256
MAX_TICKS_PER_PASS = 20
#: Longest single physics call while the command is constant [physics steps].
MAX_CHUNK_STEPS = 200
#: If the physics falls this far behind the wall clock [wall s], re-anchor (count a clock slip).
MAX_LAG_S = 0.25
#: Learned peers (beyond the ``--out`` targets and stream links); parsers of not-yet-peers.
MAX_PEERS = 16
MAX_PENDING_PARSERS = 64
#: A learned peer that has not sent a valid message for this long stops getting telemetry [wall s].
PEER_TIMEOUT_S = 30.0
#: Minimum wall time between two STATUSTEXTs about the same rejection reason [s].
REJECT_TEXT_PERIOD_S = 1.0
M = mavlink
#: Default stream rates [Hz, simulated time] (per peer; SET_MESSAGE_INTERVAL changes the sender's).
DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_ATTITUDE: 200.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 200.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
#: The controller's observation: sent after every lockstep step (and at the stream rates otherwise).
STATE_STREAMS = (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
#: How many leading params each handled command reads (those must be finite; the rest may be NaN).
COMMAND_PARAMS_USED = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: 1,  # param2 (force) is read only if finite
    M.MAV_CMD_DO_SET_MODE: 2,  # param3 (sub mode) is read only if finite
    M.MAV_CMD_NAV_LAND: 0,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: 2,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: 1,
    M.MAV_CMD_REQUEST_MESSAGE: 1,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: 0,
    M.MAV_CMD_GET_HOME_POSITION: 0,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: 1,
}
#: Messages only sent on request (MAV_CMD_REQUEST_MESSAGE).
ON_REQUEST = (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_HEARTBEAT)
FAULTS = ("estimate", "mode-confirm")


@dataclass(frozen=True)
class ServerOptions:
    """Process-level settings (the physics ones live in VehicleParams / SimConfig).

    links: the ``--out`` connection strings (parsed); bind: local (host, port) of the main UDP
    socket or None; speedup: sim seconds per wall second; lockstep; signing_key: 32-byte MAVLink 2
    key or None; impairment per direction (UDP links); seed for the link impairment; duration: exit
    after this many sim seconds (wall seconds in lockstep), None = until signalled; personality:
    sim | px4 | ardupilot; faults: subset of :data:`FAULTS`; max_stream_rate [Hz] or None; truth_log:
    .npz path or None; params: (name, value) pairs set at start.
    """

    sysid: int = 1
    links: tuple[LinkSpec, ...] = ()
    bind: tuple[str, int] | None = None
    speedup: float = 1.0
    lockstep: bool = False
    signing_key: bytes | None = None
    impairment: ImpairmentConfig = field(default_factory=ImpairmentConfig)
    seed: int = 0
    duration: float | None = None
    quiet: bool = False
    personality: str = "sim"
    faults: frozenset[str] = frozenset()
    max_stream_rate: float | None = None
    truth_log: str | None = None
    params: tuple[tuple[str, float], ...] = ()


class Counters:
    """Received datagrams / messages and rejections by reason (printed on exit)."""

    def __init__(self) -> None:
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()

    def as_dict(self) -> dict:
        return {
            "received": dict(sorted(self.received.items())),
            "rejected": dict(sorted(self.rejected.items())),
            "rejected_total": sum(self.rejected.values()),
            # the vehicle process's CPU time [s]: with received.lockstep_steps, its share of a lockstep loop
            "cpu_s": round(time.process_time(), 3),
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


class StreamProfile:
    """Message intervals and their schedule (simulated time), shared by the peers that use it.

    ``requested`` holds the intervals as asked [s] (0 = off), ``intervals`` what is sent (capped by
    ``--max-stream-rate``).  In lockstep the stream owner has a profile of its own, whose state
    streams follow the steps instead of their rate.
    """

    def __init__(self, requested: dict[int, float], cap_s: float) -> None:
        self.cap_s = cap_s
        self.requested = dict(requested)
        self.intervals = {m: (max(iv, cap_s) if iv > 0 else 0.0) for m, iv in requested.items()}
        self.next_due = dict.fromkeys(requested, 0.0)
        self.next_any = 0.0
        self.peers: list[Peer] = []

    def clone(self) -> StreamProfile:
        p = StreamProfile(self.requested, self.cap_s)
        p.next_due = dict(self.next_due)
        p.next_any = self.next_any
        return p

    def set_interval(self, mid: int, interval: float, t: float) -> None:
        self.requested[mid] = interval
        self.intervals[mid] = max(interval, self.cap_s) if interval > 0 else 0.0
        self.next_due[mid] = t
        self.next_any = min(self.next_any, t)

    def due(self, t: float, skip_state: bool) -> list[int]:
        """Message ids due at simulated time ``t`` (advancing their schedule).  With
        ``skip_state`` the state streams are not sent (they follow the lockstep steps) and not
        scheduled: the next check is at the next other stream's time."""
        if t + 1e-9 < self.next_any:
            return []
        out = []
        nxt = math.inf
        for mid, iv in self.intervals.items():
            if iv <= 0.0 or (skip_state and mid in STATE_STREAMS):
                continue
            d = self.next_due[mid]
            if t + 1e-9 >= d:
                out.append(mid)
                d += iv
                if d <= t:
                    d = t + iv
                self.next_due[mid] = d
            if d < nxt:
                nxt = d
        self.next_any = nxt
        return out


class Peer:
    """A MAVLink peer: a (link, address) pair with its own parser, stream profile and output queue."""

    __slots__ = ("key", "link", "address", "parser", "profile", "last_seen", "static", "out", "out_bytes")

    def __init__(self, key: tuple, link: Link, address: Any, parser: Any, static: bool) -> None:
        self.key = key
        self.link = link
        self.address = address
        self.parser = parser
        self.profile: StreamProfile | None = None
        self.last_seen = time.monotonic()
        self.static = static
        self.out: list[bytes] = []
        self.out_bytes = 0


class VehicleServer:
    """A simulated vehicle behind its MAVLink links; :meth:`run` until signalled or done."""

    def __init__(self, vehicle, params: VehicleParams, config: SimConfig, options: ServerOptions) -> None:
        self.vehicle = vehicle
        self.params = params
        self.config = config
        self.opt = options
        self.personality: Personality = PERSONALITIES[options.personality]
        self.lockstep = options.lockstep
        if self.lockstep and not self.personality.lockstep:
            raise ConfigError(
                f"--lockstep is a simulator feature; the {options.personality} personality has none"
            )
        self.counters = Counters()
        self.table = ParamTable(self.personality.specs(params, self.lockstep))
        for name, value in options.params:
            err = self.table.set(name, value)
            if err is not None:
                raise ConfigError(f"--param {name}: {err}")
        self.autopilot = Autopilot(
            Airframe(params.mass, params.g, (params.Ix, params.Iy, params.Iz)),
            self.table,
            self.personality.names,
            self.personality.behaviour,
        )
        self.autopilot.estimate_valid = "estimate" not in options.faults
        self.arbiter = SetpointArbiter()
        self._sensor_rng = np.random.default_rng([config.seed, 101])
        self._imp_in = LinkImpairment(options.impairment, np.random.default_rng([options.seed, 102]))
        self._imp_out = LinkImpairment(options.impairment, np.random.default_rng([options.seed, 103]))
        self.mav_out = mavlink.MAVLink(None, srcSystem=options.sysid, srcComponent=COMP_ID)
        self._signing = mavlink.MAVLink(None).signing  # one replay window for every peer's parser
        if options.signing_key is not None:
            self._setup_signing(options.signing_key)
        self._fast = options.signing_key is None
        self._steps_per_tick = max(1, round(INNER_TICK_S / config.dt))
        self._cap_s = 1.0 / options.max_stream_rate if options.max_stream_rate else 0.0
        self._default_rates = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ.items()}
        est = M.MAVLINK_MSG_ID_ESTIMATOR_STATUS
        if self.personality.estimator_message == "EKF_STATUS_REPORT":
            est = M.MAVLINK_MSG_ID_EKF_STATUS_REPORT
        self._default_rates[est] = 1.0
        self._profiles: list[StreamProfile] = []
        self._default_profile = self._new_profile(self._default_rates)
        self._builders = self._message_builders()
        self._handlers = self._message_handlers()
        self._boot = 0
        self._uid = (0x51AD << 48) | ((os.getpid() & 0xFFFFFF) << 16) | options.sysid
        self._meas = np.array(vehicle.state, dtype=float)
        self._ned = frames.ned_state_from_model(self._meas)
        self._meas_t = -1.0
        self._built: dict[int, bytes] = {}
        self._built_t = -1.0
        self._reject_text_at: dict[str, float] = {}
        self._stop = False
        self._free_running = False
        self._last_setpoint_wall = -math.inf
        self._last_step_wall = 0.0
        self._last_reply_t = -math.inf
        self._last_idle_tick = -math.inf
        self._anchor = (time.monotonic(), vehicle.t)
        self._status = self._status_key()
        self._unix0 = time.time()
        self.truth = TruthLog(options.truth_log) if options.truth_log else None
        self._peers: OrderedDict[tuple, Peer] = OrderedDict()
        self._pending: OrderedDict[tuple, Any] = OrderedDict()
        self.links = open_links(list(options.links), options.bind)
        for link in self.links:
            link.on_connect = self._on_connect
            link.on_disconnect = self._on_disconnect
            for address in link.static():
                self._add_peer(link, address, static=True)

    # ------------------------------------------------------------------ setup
    def _setup_signing(self, key: bytes) -> None:
        # MAVLink 2 signing timestamps count 10 µs since 2015-01-01 (a link-security clock, wall time).
        stamp = int((time.time() - 1420070400) * 1e5)
        for sig in (self.mav_out.signing, self._signing):
            sig.secret_key = key
            sig.timestamp = stamp
            sig.link_id = 0
        self.mav_out.signing.sign_outgoing = True
        self._signing.allow_unsigned_callback = lambda _mav, _msgid: False

    def _new_parser(self) -> Any:
        p = mavlink.MAVLink(None, srcSystem=self.opt.sysid, srcComponent=COMP_ID)
        p.robust_parsing = True
        p.signing = self._signing
        return p

    def _new_profile(self, rates: dict[int, float]) -> StreamProfile:
        p = StreamProfile(rates, self._cap_s)
        self._profiles.append(p)
        return p

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The main UDP socket's address (None without one)."""
        for link in self.links:
            if isinstance(link, UdpLink):
                return link.local_address
        return None

    # ------------------------------------------------------------------ peers
    def _add_peer(self, link: Link, address: Any, static: bool, parser: Any = None) -> Peer:
        key = (link.index, address)
        peer = self._peers.get(key)
        if peer is not None:
            return peer
        if not static:
            learned = [p for p in self._peers.values() if not p.static]
            if len(learned) >= MAX_PEERS:
                self._evict_one()
        peer = Peer(key, link, address, parser or self._new_parser(), static)
        self._attach(peer, self._default_profile)
        self._peers[key] = peer
        return peer

    def _evict_one(self) -> None:
        """Forget the least recently seen learned peer (never the stream owner)."""
        owner = self.arbiter.owner
        for key, p in self._peers.items():
            if not p.static and (owner is None or owner[0] != key):
                self._remove_peer(p)
                self.counters.received["peers_evicted"] += 1
                return

    def _remove_peer(self, peer: Peer) -> None:
        self._peers.pop(peer.key, None)
        self._attach(peer, None)

    def _attach(self, peer: Peer, profile: StreamProfile | None) -> None:
        old = peer.profile
        if old is not None:
            old.peers.remove(peer)
            if not old.peers and old is not self._default_profile:
                self._profiles.remove(old)
        peer.profile = profile
        if profile is not None:
            profile.peers.append(peer)

    def _own_profile(self, peer: Peer) -> StreamProfile:
        """The peer's profile, made its own first if it shares one."""
        prof = peer.profile
        assert prof is not None
        if prof is self._default_profile or len(prof.peers) > 1:
            own = prof.clone()
            self._profiles.append(own)
            self._attach(peer, own)
            prof = own
        return prof

    def _on_connect(self, link: Link, address: Any) -> None:
        self._add_peer(link, address, static=True)

    def _on_disconnect(self, link: Link, address: Any) -> None:
        peer = self._peers.get((link.index, address))
        if peer is not None:
            self._remove_peer(peer)

    def _expire_peers(self, now: float) -> None:
        for p in [p for p in self._peers.values() if not p.static and now - p.last_seen > PEER_TIMEOUT_S]:
            self._remove_peer(p)

    # ------------------------------------------------------------------ sending
    def _pack(self, msg) -> bytes:
        buf = bytes(msg.pack(self.mav_out))
        self.mav_out.seq = (self.mav_out.seq + 1) % 256
        return buf

    def send_all(self, buf: bytes) -> None:
        for p in self._peers.values():
            p.out.append(buf)

    def send_one(self, msg, peer: Peer) -> None:
        peer.out.append(self._pack(msg))

    def _flush(self, now: float) -> None:
        """Send every peer's queued messages: UDP batched into datagrams, streams written."""
        for p in self._peers.values():
            if not p.out:
                continue
            out, p.out = p.out, []
            link = p.link
            if link.datagram:
                batch = b""
                for buf in out:
                    if batch and len(batch) + len(buf) > UDP_BATCH_BYTES:
                        self._send_datagram(link, p.address, batch, now)
                        batch = b""
                    batch += buf
                if batch:
                    self._send_datagram(link, p.address, batch, now)
            else:
                link.send(p.address, b"".join(out))
        for link in self.links:
            if not link.datagram:
                link.flush()

    def _send_datagram(self, link: Link, address: Any, data: bytes, now: float) -> None:
        if not self._imp_out.config.active:
            link.send(address, data)
            return
        for lk, addr, d in self._imp_out.submit(now, (link, address, data)):
            lk.send(addr, d)

    def announce(self, event: Event) -> None:
        self.send_all(self._pack(telemetry.statustext(self.mav_out, event.severity, event.text)))
        log.info("%s", event.text)

    def _reject(self, reason: str, wall: float, text: bool = True) -> None:
        self.counters.rejected[reason] += 1
        if text and wall - self._reject_text_at.get(reason, -math.inf) >= REJECT_TEXT_PERIOD_S:
            self._reject_text_at[reason] = wall
            self.send_all(self._pack(telemetry.statustext(self.mav_out, 4, f"Rejected: {reason}")))

    # ------------------------------------------------------------------ telemetry
    def _measure(self) -> frames.NedState:
        """Sensor model applied to the true state, once per simulated instant (cached, NED)."""
        t = self.vehicle.t
        if t != self._meas_t:
            scale = self.config.sensor_noise
            state = self.vehicle.state
            self._meas = sensors.measure(state, self._sensor_rng, scale) if scale > 0 else state
            self._ned = frames.ned_state_from_model(self._meas)
            self._meas_t = t
        return self._ned

    def _message_builders(self) -> dict[int, Any]:
        v, mo, cfg = self.vehicle, self.mav_out, self.config
        ap = self.autopilot
        return {
            M.MAVLINK_MSG_ID_ATTITUDE: lambda: telemetry.attitude(mo, v.t, self._measure()),
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda: telemetry.attitude_quaternion(
                mo, v.t, self._measure()
            ),
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda: telemetry.local_position_ned(
                mo, v.t, self._measure()
            ),
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: telemetry.global_position_int(
                mo, v.t, self._measure(), cfg
            ),
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: lambda: telemetry.servo_output_raw(
                mo, v.t, v.rotor_speeds, self.params.omega_max
            ),
            M.MAVLINK_MSG_ID_SYS_STATUS: lambda: telemetry.sys_status(
                mo, sum(self.counters.rejected.values()), ap.estimate_valid
            ),
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda: telemetry.extended_sys_state(
                mo, v.landed, ap.armed, ap.mode
            ),
            M.MAVLINK_MSG_ID_SYSTEM_TIME: lambda: telemetry.system_time(mo, v.t, self._unix0),
            M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: lambda: telemetry.estimator_status(mo, v.t, ap.estimate_valid),
            M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: lambda: telemetry.ekf_status_report(mo, ap.estimate_valid),
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda: telemetry.autopilot_version(
                mo, self._uid + (self._boot << 8)
            ),
            M.MAVLINK_MSG_ID_HOME_POSITION: lambda: telemetry.home_position(mo, v.t, cfg),
        }

    def _heartbeat(self):
        ap = self.autopilot
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.mode == Mode.OFFBOARD:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.crashed:
            status = M.MAV_STATE_EMERGENCY
        elif ap.failsafe:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
        custom = self.personality.custom_mode(ap.mode, ap.mode_tag)
        return telemetry.heartbeat(self.mav_out, self.personality.mav_autopilot, base, custom, status)

    def _built_now(self, mid: int) -> bytes | None:
        """The packed message ``mid`` for the current instant (built once per instant, unless the
        link is signed: then every copy is packed afresh, because a receiver's replay check refuses
        a signed frame it has seen, or one older than the last it accepted)."""
        t = self.vehicle.t
        if t != self._built_t or not self._fast:
            self._built.clear()
            self._built_t = t
        buf = self._built.get(mid)
        if buf is None:
            try:
                buf = self._pack(self._builders[mid]())
            except Exception:
                self.counters.rejected["telemetry_error"] += 1
                return None
            self._built[mid] = buf
        return buf

    def _owner_profile(self) -> StreamProfile | None:
        owner = self.arbiter.owner
        if owner is None:
            return None
        peer = self._peers.get(owner[0])
        return None if peer is None else peer.profile

    def _send_due_streams(self, lockstep_steps: bool) -> None:
        t = self.vehicle.t
        skip = self._owner_profile() if lockstep_steps else None
        for prof in self._profiles:
            if not prof.peers:
                continue
            for mid in prof.due(t, prof is skip):
                buf = self._built_now(mid)
                if buf is not None:
                    for p in prof.peers:
                        p.out.append(buf)

    def _state_frames(self, profile: StreamProfile | None) -> bytes:
        """ATTITUDE + LOCAL_POSITION_NED (those the profile has on) of the current instant."""
        iv = profile.intervals if profile is not None else self._default_rates
        att = iv.get(M.MAVLINK_MSG_ID_ATTITUDE, 0.0) > 0.0
        pos = iv.get(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0.0) > 0.0
        if self._fast:
            return wire.state_frames(self.mav_out, telemetry.ms(self.vehicle.t), self._measure(), att, pos)
        out = b""
        if att:
            out = self._built_now(M.MAVLINK_MSG_ID_ATTITUDE) or b""
        if pos:
            out += self._built_now(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED) or b""
        return out

    def _send_state_to_all(self) -> None:
        for p in self._peers.values():
            buf = self._state_frames(p.profile)
            if buf:
                p.out.append(buf)

    # ------------------------------------------------------------------ status changes
    def _status_key(self) -> tuple:
        ap = self.autopilot
        return (ap.armed, ap.mode, ap.mode_tag, ap.failsafe, ap.crashed)

    def _sync_status(self) -> None:
        """After anything that may change arming or mode: HEARTBEAT at once, release the owner on
        disarm."""
        key = self._status_key()
        if key != self._status:
            was_armed = self._status[0]
            self._status = key
            self.send_all(self._pack(self._heartbeat()))
            if was_armed and not key[0]:
                self.arbiter.release()

    def _events(self, events: list[Event]) -> None:
        for ev in events:
            self.announce(ev)
        self._sync_status()

    # ------------------------------------------------------------------ physics
    def _advance(self, steps: int, wall: float, lockstep_step: bool) -> None:
        """``steps`` physics steps under the autopilot; telemetry due on the way (a lockstep step
        sends what is due once, at its end: the step is one instant for its peers)."""
        clock = self._offboard_clock(wall)
        ticks = self.truth is not None and not lockstep_step

        def on_tick(events: list[Event]) -> None:
            if events:
                self._events(events)
            if ticks:
                self.truth.append(self._boot, self.vehicle.t, self.vehicle.state)  # type: ignore[union-attr]
            if not lockstep_step:
                self._send_due_streams(False)

        fly_ticks(self.vehicle, self.autopilot, steps, self._steps_per_tick, clock, on_tick)
        if lockstep_step:
            self._send_due_streams(True)
            if self.truth is not None:
                self.truth.append(self._boot, self.vehicle.t, self.vehicle.state)

    def _lockstep_step(self, owner: Peer, now: float) -> None:
        self.counters.received["lockstep_steps"] += 1
        n = max(1, round(self.table["SIM_LOCKSTEP_DT"] / self.config.dt))
        self._free_running = False
        self._advance(n, now, lockstep_step=True)
        self._last_step_wall = now
        self._reply(owner, resend=False)

    def _reply(self, owner: Peer, resend: bool) -> None:
        t = self.vehicle.t
        if not resend and self._cap_s and t - self._last_reply_t < self._cap_s - 1e-9:
            return  # --max-stream-rate: a UART-bound autopilot cannot answer every step
        self._last_reply_t = t
        buf = self._state_frames(owner.profile)
        if buf:
            owner.out.append(buf)
        self._flush(time.monotonic())

    # ------------------------------------------------------------------ receiving
    def _receive(self, now: float) -> None:
        for link in self.links:
            for address, data in link.poll(now):
                self.counters.received["datagrams" if link.datagram else "reads"] += 1
                if self._imp_in.config.active and link.datagram:
                    for lk, addr, d in self._imp_in.submit(now, (link, address, data)):
                        self.handle_bytes(lk, addr, d, now)
                else:
                    self.handle_bytes(link, address, data, now)
        for lk, addr, d in self._imp_in.release(now):
            self.handle_bytes(lk, addr, d, now)

    def handle_bytes(self, link: Link, address: Any, data: bytes, now: float) -> None:
        """Parse and act on bytes from ``address`` on ``link``; never raises (failures are counted)."""
        key = (link.index, address)
        peer = self._peers.get(key)
        if peer is not None:
            parser = peer.parser
        else:
            parser = self._pending.get(key)
            if parser is None:
                parser = self._new_parser()
                self._pending[key] = parser
                if len(self._pending) > MAX_PENDING_PARSERS:
                    self._pending.popitem(last=False)
            else:
                self._pending.move_to_end(key)
        if self._fast and link.datagram and parser.buf_len() == 0:
            fast = wire.parse_setpoint(data)
            if fast is not None:
                try:
                    self._fast_setpoint(link, address, key, peer, fast, now)
                except Exception:
                    self._reject("handler_error", now)
                return
        sig = self._signing
        before = (sig.badsig_count, sig.reject_count)
        stamps = dict(sig.stream_timestamps) if sig.secret_key is not None else None
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            self._reject("parse_error", now, text=False)
            return
        if stamps is not None and sig.badsig_count > before[0]:
            # pymavlink records a stream's timestamp before checking the signature; a forged message
            # must not be able to move a stream's replay window (that would lock out the real sender).
            sig.stream_timestamps = stamps
        if link.datagram and parser.buf_len():
            self._reject("truncated", now, text=False)
        for msg in msgs:
            try:
                self._handle_message(msg, link, address, key, now, before)
            except Exception:
                self._reject("handler_error", now)
            before = (sig.badsig_count, sig.reject_count)

    def _admit(self, link: Link, address: Any, key: tuple, src: int, comp: int, now: float) -> Peer | None:
        """Allow-list check, then the sender's peer entry (created on its first valid message)."""
        enforce = self.table["SYSID_ENFORCE"] >= 0.5
        if (
            enforce
            and src != self.table["SYSID_MYGCS"]
            and not (src == self.opt.sysid and comp == COMPANION_COMPID)
        ):
            self._reject("not_allowed", now, text=False)
            return None
        peer = self._peers.get(key)
        if peer is None:
            peer = self._add_peer(link, address, static=False, parser=self._pending.pop(key, None))
        else:
            self._peers.move_to_end(key)
        peer.last_seen = now
        return peer

    def _handle_message(self, msg, link: Link, address: Any, key: tuple, now: float, sig_before) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            sig = self._signing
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
        peer = self._admit(link, address, key, msg.get_srcSystem(), msg.get_srcComponent(), now)
        if peer is None:
            return
        self.counters.received[mtype] += 1
        handler = self._handlers.get(mtype)
        if handler is None:
            self.counters.received["ignored"] += 1
            return
        handler(msg, peer, now)

    def _targets_us(self, ts: int, tc: int, now: float) -> bool:
        if ts not in (0, self.opt.sysid):
            self._reject("other_sysid", now, text=False)
            return False
        if tc not in (0, COMP_ID):
            self._reject("other_component", now, text=False)
            return False
        return True

    def _message_handlers(self) -> dict[str, Any]:
        return {
            "SET_ACTUATOR_CONTROL_TARGET": self._on_set_actuator_control_target,
            "SET_ATTITUDE_TARGET": self._on_set_attitude_target,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "TIMESYNC": self._on_timesync,
            "HEARTBEAT": lambda msg, peer, now: None,  # registers the sender as a peer (done above)
        }

    # ------------------------------------------------------------------ setpoints
    def _fast_setpoint(
        self, link: Link, address: Any, key: tuple, peer: Peer | None, fast, now: float
    ) -> None:
        msgid, src, comp, f = fast
        peer = self._admit(link, address, key, src, comp, now)
        if peer is None:
            return
        if msgid == M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
            self.counters.received["SET_ACTUATOR_CONTROL_TARGET"] += 1
            # wire order: time_usec, controls[8], group_mlx, target_system, target_component
            self._actuator_target(peer, src, comp, f[10], f[11], f[0], f[1:9], f[9], now)
        else:
            self.counters.received["SET_ATTITUDE_TARGET"] += 1
            # wire order: time_boot_ms, q[4], body rates (3), thrust, target system / component, type_mask
            self._attitude_target(peer, src, comp, f[9], f[10], f[0], f[1:5], f[5:8], f[8], f[11], now)

    def _on_set_actuator_control_target(self, msg, peer: Peer, now: float) -> None:
        self._actuator_target(
            peer,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            msg.target_system,
            msg.target_component,
            msg.time_usec,
            msg.controls,
            msg.group_mlx,
            now,
        )

    def _on_set_attitude_target(self, msg, peer: Peer, now: float) -> None:
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        self._attitude_target(
            peer,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            msg.target_system,
            msg.target_component,
            msg.time_boot_ms,
            msg.q,
            rates,
            msg.thrust,
            msg.type_mask,
            now,
        )

    def _actuator_target(self, peer, src, comp, ts, tc, time_usec, controls, group, now) -> None:
        if not self._targets_us(ts, tc, now):
            return
        if not self.personality.actuator_setpoints:
            self._reject("unsupported_setpoint", now)
            return
        sp = decode_actuator_target(controls, group, self.autopilot.current_settings().scales)
        if isinstance(sp, str):
            self._reject(sp, now)
            return
        self._accept_setpoint(peer, (peer.key, src, comp), sp, int(time_usec), now)

    def _attitude_target(
        self, peer, src, comp, ts, tc, time_boot_ms, q, rates, thrust, type_mask, now
    ) -> None:
        if not self._targets_us(ts, tc, now):
            return
        sp = decode_attitude_target(list(q), rates, thrust, type_mask)
        if isinstance(sp, str):
            self._reject(sp, now)
            return
        self._accept_setpoint(peer, (peer.key, src, comp), sp, int(time_boot_ms) * 1000, now)

    def _offboard_clock(self, wall: float) -> float:
        """The clock the companion-facing timers run on [s]: wall time in lockstep; in real time the
        simulated time the wall clock stands for (where the physics should be, not where a busy
        vehicle process has got to), so that a stall of this process, whose queued setpoints are
        read before it catches up, is not taken for a silent companion."""
        if self.lockstep:
            return wall
        anchor = self._anchor
        return anchor[1] + (wall - anchor[0]) * self.opt.speedup

    def _accept_setpoint(self, peer: Peer, owner_key: tuple, sp, stamp_us: int, now: float) -> None:
        ap = self.autopilot
        clock = self._offboard_clock(now)
        lock = self.lockstep
        previous = self.arbiter.owner
        verdict = self.arbiter.classify(
            owner_key,
            stamp_us if lock else None,
            clock,
            ap.current_settings().loss_timeout,
            telemetry.us(self.vehicle.t),
        )
        if verdict not in ("apply", "resend"):
            self._reject(verdict, now)
            return
        if previous != owner_key and lock:
            self._own_profile(peer)  # the owner's state streams follow the steps: a profile of its own
        self._last_setpoint_wall = now
        if verdict == "resend":
            ap.touch(clock)
            self.counters.received["resends"] += 1
            if lock:
                self._reply(peer, resend=True)
            return
        ap.setpoint_received(sp, clock)
        self.arbiter.applied(stamp_us if lock else None)
        if lock:
            self._lockstep_step(peer, now)

    # ------------------------------------------------------------------ commands
    def _ack(self, msg, peer: Peer, command: int, result: int) -> None:
        ack = self.mav_out.command_ack_encode(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.send_one(ack, peer)

    def _on_command_long(self, msg, peer: Peer, now: float) -> None:
        if not self._targets_us(msg.target_system, msg.target_component, now):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, peer, now, msg.command, p)

    def _on_command_int(self, msg, peer: Peer, now: float) -> None:
        if not self._targets_us(msg.target_system, msg.target_component, now):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg, peer, now, msg.command, p)

    def _command(self, msg, peer: Peer, now: float, cmd: int, p: tuple[float, ...]) -> None:
        acc, den = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED
        # MAVLink: unused params may be NaN ("default"), so only the params a command uses are checked.
        used = COMMAND_PARAMS_USED.get(cmd, 0)
        if not all(math.isfinite(x) for x in p[:used]):
            self._reject("non_finite", now)
            self._ack(msg, peer, cmd, den)
            return
        ap, v = self.autopilot, self.vehicle
        clock = self._offboard_clock(now)
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                self._reject("out_of_range", now)
                self._ack(msg, peer, cmd, den)
                return
            force = math.isfinite(p[1]) and round(p[1]) == FORCE_DISARM_MAGIC
            self._decided(ap.arm(p[0] == 1.0, force, v.landed, clock), msg, peer, cmd)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            sub = int(p[2]) if math.isfinite(p[2]) and p[2] == int(p[2]) else 0
            if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or p[1] != int(p[1]):
                self._reject("unsupported_mode", now)
                self._ack(msg, peer, cmd, den)
                return
            self._set_mode(self.personality.mode_request(int(p[1]), sub), msg, peer, cmd, now)
        elif cmd == M.MAV_CMD_NAV_LAND:
            self._set_mode((Mode.LAND, None), msg, peer, cmd, now)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, peer, cmd, self._set_interval(peer, int(p[0]), p[1]))
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0])
            prof = peer.profile
            if prof is None or mid not in prof.requested:
                self._ack(msg, peer, cmd, M.MAV_RESULT_UNSUPPORTED)
                return
            iv = prof.requested[mid]
            self._ack(msg, peer, cmd, acc)
            self.send_one(self.mav_out.message_interval_encode(mid, int(iv * 1e6) if iv > 0 else -1), peer)
        elif cmd in (
            M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            M.MAV_CMD_GET_HOME_POSITION,
        ):
            mid = {
                M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION,
            }.get(cmd, int(p[0]))
            if mid not in self._builders or not (mid in self._default_rates or mid in ON_REQUEST):
                self._ack(msg, peer, cmd, M.MAV_RESULT_UNSUPPORTED)
                return
            if mid == M.MAVLINK_MSG_ID_HOME_POSITION and not ap.estimate_valid:
                self._ack(msg, peer, cmd, M.MAV_RESULT_TEMPORARILY_REJECTED)
                return
            self._ack(msg, peer, cmd, acc)
            self.send_one(self._builders[mid](), peer)
        elif cmd == M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if p[0] != 1.0:
                self._ack(msg, peer, cmd, M.MAV_RESULT_UNSUPPORTED)
                return
            if ap.armed:
                self._decided(Decision(False, Event(4, "Reboot denied: armed")), msg, peer, cmd)
                return
            self._ack(msg, peer, cmd, acc)
            self._reboot(now)
        else:
            self.counters.rejected["unsupported_command"] += 1
            self._ack(msg, peer, cmd, M.MAV_RESULT_UNSUPPORTED)

    def _decided(self, d: Decision, msg, peer: Peer, cmd: int) -> None:
        if not d.accepted:
            self.counters.rejected["denied_command"] += 1
        self._ack(msg, peer, cmd, M.MAV_RESULT_ACCEPTED if d.accepted else M.MAV_RESULT_DENIED)
        if d.event is not None:
            self.announce(d.event)
        self._sync_status()

    def _set_mode(self, request, msg, peer: Peer, cmd: int, now: float) -> None:
        if request is None:
            self._reject("unsupported_mode", now)
            self._ack(msg, peer, cmd, M.MAV_RESULT_DENIED)
            return
        mode, tag = request
        ap, v = self.autopilot, self.vehicle
        owner = self.arbiter.owner
        if (
            mode == Mode.OFFBOARD
            and owner is not None
            and owner != (peer.key, msg.get_srcSystem(), msg.get_srcComponent())
        ):
            d = Decision(False, Event(4, "Offboard denied: not the setpoint stream owner"))
        elif "mode-confirm" in self.opt.faults:
            d = Decision(True)  # fault injection: acknowledged, but the mode does not change
        else:
            d = ap.set_mode(mode, tag, self._offboard_clock(now), v.t, v.state)
        self._decided(d, msg, peer, cmd)

    def _set_interval(self, peer: Peer, mid: int, interval_us: float) -> int:
        if mid not in self._default_rates:
            return M.MAV_RESULT_UNSUPPORTED
        if interval_us == -1:
            interval = 0.0
        elif interval_us == 0:
            interval = self._default_rates[mid]
        elif interval_us >= 1000.0:
            interval = interval_us * 1e-6
        else:
            return M.MAV_RESULT_DENIED
        self._own_profile(peer).set_interval(mid, interval, self.vehicle.t)
        return M.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, msg, peer: Peer, now: float) -> None:
        if msg.target_system not in (0, self.opt.sysid):
            self._reject("other_sysid", now, text=False)
            return
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._reject("unsupported_mode", now)
            self._ack(msg, peer, M.MAVLINK_MSG_ID_SET_MODE, M.MAV_RESULT_DENIED)
            return
        request = self.personality.mode_request_packed(int(msg.custom_mode))
        self._set_mode(request, msg, peer, M.MAVLINK_MSG_ID_SET_MODE, now)

    def _reboot(self, now: float) -> None:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN param1 = 1: state, clock, autopilot and streams restart."""
        self._flush(now)  # the ACK still carries the old boot's identity
        self.vehicle.reset()
        self.autopilot.reset()
        self.arbiter.reset()
        self._boot += 1
        self._meas_t = -1.0
        self._built_t = -1.0
        self._last_reply_t = -math.inf
        self._last_setpoint_wall = -math.inf
        self._free_running = False
        self._anchor = (now, self.vehicle.t)
        self._unix0 = time.time()
        for peer in list(self._peers.values()):
            self._attach(peer, self._default_profile)
        self._default_profile.next_due = dict.fromkeys(self._default_profile.next_due, 0.0)
        self._default_profile.next_any = 0.0
        self._status = self._status_key()
        log.info("rebooted (boot %d)", self._boot)
        self.send_all(self._pack(self._heartbeat()))
        self.announce(Event(6, "Rebooted"))

    # ------------------------------------------------------------------ params, timesync
    def _param_value(self, name: str) -> bytes:
        i = self.table.index_of(name)
        return self._pack(
            self.mav_out.param_value_encode(
                name.encode(), self.table[name], M.MAV_PARAM_TYPE_REAL32, len(self.table), i
            )
        )

    def _on_param_request_list(self, msg, peer: Peer, now: float) -> None:
        if self._targets_us(msg.target_system, msg.target_component, now):
            for name in self.table.names():
                peer.out.append(self._param_value(name))

    def _on_param_request_read(self, msg, peer: Peer, now: float) -> None:
        if not self._targets_us(msg.target_system, msg.target_component, now):
            return
        pid = (
            msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        )
        name = self.table.name_at(msg.param_index) if msg.param_index >= 0 else pid.rstrip("\x00")
        if name is None or self.table.index_of(name) is None:
            self._reject("unknown_param", now)
            return
        peer.out.append(self._param_value(name))

    def _on_param_set(self, msg, peer: Peer, now: float) -> None:
        if not self._targets_us(msg.target_system, msg.target_component, now):
            return
        pid = (
            msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        )
        name = pid.rstrip("\x00")
        if self.table.index_of(name) is None:
            self._reject("unknown_param", now)
            return
        err = self.table.set(name, float(msg.param_value), armed=self.autopilot.armed)
        if err is not None:
            self._reject("bad_param_value" if "locked" not in err else "param_locked", now, text=False)
            self.send_all(self._pack(telemetry.statustext(self.mav_out, 4, f"Param rejected: {err}"[:50])))
        self.send_all(self._param_value(name))

    def _on_timesync(self, msg, peer: Peer, now: float) -> None:
        if msg.tc1 == 0:
            self.send_one(self.mav_out.timesync_encode(int(self.vehicle.t * 1e9), msg.ts1), peer)

    # ------------------------------------------------------------------ main loop
    def stop(self, *_args) -> None:
        self._stop = True

    def run(self) -> Counters:
        """Serve until SIGINT/SIGTERM or ``duration``; returns the counters (the truth log, if any,
        is written on the way out, also after a signal)."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self.stop)
        opt = self.opt
        wall0 = time.monotonic()
        self._unix0 = time.time()
        self._anchor = (wall0, self.vehicle.t)
        next_hb = wall0
        self._last_step_wall = wall0
        next_idle = wall0
        next_expire = wall0 + 1.0
        self._measure()
        clock = "lockstep" if self.lockstep else f"speedup x{opt.speedup:g}"
        log.info(
            "sysid %d, %s personality, %s; links: %s",
            opt.sysid,
            self.personality.name,
            clock,
            "; ".join(link.describe() for link in self.links),
        )
        try:
            while not self._stop:
                try:
                    now = time.monotonic()
                    self._receive(now)
                    now = time.monotonic()
                    if self.lockstep:
                        free = self._lockstep_free_run(now)
                        if free and not self._free_running:
                            self._anchor = (now, self.vehicle.t)
                        self._free_running = free
                        if free:
                            self._run_realtime(now)
                        else:
                            self._idle_tick(now)
                            if now - self._last_step_wall >= IDLE_RESEND_S and now >= next_idle:
                                self._send_state_to_all()
                                next_idle = now + IDLE_RESEND_S
                    else:
                        self._run_realtime(now)
                    if now >= next_hb:
                        self.send_all(self._pack(self._heartbeat()))
                        next_hb += HEARTBEAT_PERIOD_S
                        if next_hb < now:
                            next_hb = now + HEARTBEAT_PERIOD_S
                    if now >= next_expire:
                        self._expire_peers(now)
                        next_expire = now + 1.0
                    self._flush(now)
                    for lk, addr, d in self._imp_out.release(now):
                        lk.send(addr, d)
                    if opt.duration is not None:
                        elapsed = (now - wall0) if self.lockstep else self.vehicle.t
                        if elapsed >= opt.duration:
                            break
                    self._wait(now, next_hb)
                except Exception as exc:  # an internal bug must not take the vehicle down
                    self.counters.rejected["loop_error"] += 1
                    if self.counters.rejected["loop_error"] == 1:
                        log.error("internal error (continuing): %r", exc)
                    time.sleep(0.01)
        finally:
            for link in self.links:
                with contextlib.suppress(OSError):
                    link.close()
            if self.truth is not None:
                try:
                    self.truth.write()
                except OSError as exc:
                    log.error("cannot write the truth log %s: %s", self.truth.path, exc.strerror or exc)
        return self.counters

    def _lockstep_free_run(self, now: float) -> bool:
        """Lockstep: let the clock run on its own while the vehicle flies itself (armed, not
        OFFBOARD, no setpoint for COM_OF_LOSS_T wall s) — but not while it idles armed on the
        ground in STANDBY, where nothing needs time to pass (keeps arm-then-stream runs exact)."""
        ap = self.autopilot
        idle_on_ground = ap.mode == Mode.STANDBY and self.vehicle.landed
        return (
            ap.armed
            and ap.mode != Mode.OFFBOARD
            and not idle_on_ground
            and now - self._last_setpoint_wall > ap.current_settings().loss_timeout
        )

    def _idle_tick(self, now: float) -> None:
        """Lockstep without steps: the autopilot's wall-clock timers still run (no physics)."""
        if now - self._last_idle_tick < 0.01:
            return
        self._last_idle_tick = now
        v = self.vehicle
        events = self.autopilot.update(v.t, now, v.state, v.landed, control=False)
        if events or self._status_key() != self._status:
            self._events(events)

    def _run_realtime(self, now: float) -> None:
        """Advance the physics to the wall clock × speedup (never ahead of it)."""
        anchor = self._anchor
        target = anchor[1] + (now - anchor[0]) * self.opt.speedup
        dt = self.config.dt
        passes = 0
        while passes < MAX_TICKS_PER_PASS:
            behind = math.floor((target - self.vehicle.t) / dt + 1e-6)
            if 2 * behind < self._steps_per_tick:
                break
            n = min(behind, self._steps_to_next_due(), MAX_CHUNK_STEPS)
            self._advance(max(1, n), now, lockstep_step=False)
            passes += 1
        if target - self.vehicle.t > MAX_LAG_S * self.opt.speedup:
            self.counters.received["clock_slips"] += 1
            self._anchor = (now, self.vehicle.t)

    def _steps_to_next_due(self) -> int:
        """Physics steps until the next stream is due (for chunking constant-command stretches)."""
        t, dt = self.vehicle.t, self.config.dt
        due = min((p.next_any for p in self._profiles if p.peers), default=t + 1.0)
        return max(1, math.ceil((due - t) / dt - 1e-6))

    def _wait(self, now: float, next_hb: float) -> None:
        wake = next_hb
        if not self.lockstep or self._free_running:
            anchor = self._anchor
            tick = self._steps_per_tick * self.config.dt
            wake = min(wake, anchor[0] + (self.vehicle.t + tick - anchor[1]) / self.opt.speedup)
        else:
            wake = min(wake, now + 0.02)
        for imp in (self._imp_out, self._imp_in):
            nr = imp.next_release()
            if nr is not None:
                wake = min(wake, nr)
        timeout = max(0.0, min(wake - time.monotonic(), 0.05))
        if timeout > 0:
            fds = [fd for link in self.links for fd in link.fds()]
            with contextlib.suppress(OSError, ValueError):
                if fds:
                    select.select(fds, [], [], timeout)
                else:
                    time.sleep(timeout)


def print_counters(counters: Counters) -> None:
    """The exit summary: one line of JSON on stdout."""
    print("sim-vehicle: counters " + json.dumps(counters.as_dict(), sort_keys=True), flush=True)
    sys.stdout.flush()
