"""MAVLink session and the MAVLink plant port (companion-computer side).

:class:`MavlinkSession` is a MAVLink 2 endpoint on a UDP socket that listens (``udpin``, like
``mavutil``'s ``udpin:0.0.0.0:PORT``) and answers the address the vehicle sends from.  It encodes and
parses with pymavlink's generated ``MAVLink`` object directly on the socket (no ``mavutil`` layer in
the control cycle), signs what it sends when given a key, and writes every message in and out to a
``.tlog`` (8-byte big-endian µs timestamp + raw message, the format ``mavlogdump.py`` reads).

:class:`MavlinkPort` is the flight loop's plant port over that session: ``observe()`` waits for a
fresh ATTITUDE + LOCAL_POSITION_NED pair and converts it to the model state with
:mod:`quadlink.frames`; ``actuate()`` packs one setpoint (SET_ACTUATOR_CONTROL_TARGET or
SET_ATTITUDE_TARGET).  Time is always the vehicle's ``time_boot_ms``, never the wall clock; the wall
clock is used only for timeouts (lost vehicle, heartbeat, command acknowledgement).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import select
import socket
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from quadlink import frames  # noqa: E402
from quadlink.control.api import AttitudeCommand, ControlOutput  # noqa: E402
from quadlink.loop import Observation  # noqa: E402
from quadlink.model import NominalModel  # noqa: E402

#: Companion computer component id (MAV_COMP_ID_ONBOARD_COMPUTER), see docs/architecture.md.
COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
#: sim-vehicle's custom modes (HEARTBEAT.custom_mode), docs/architecture.md "MAVLink contract".
MODE_STANDBY, MODE_OFFBOARD, MODE_FAILSAFE_HOVER, MODE_LAND = 0, 1, 2, 3
MODE_NAMES = {
    MODE_STANDBY: "STANDBY",
    MODE_OFFBOARD: "OFFBOARD",
    MODE_FAILSAFE_HOVER: "FAILSAFE",
    MODE_LAND: "LAND",
}


@dataclass(frozen=True)
class AutopilotModes:
    """How one autopilot family numbers the two modes a flight needs (docs/porting.md).

    offboard, land: (param2, param3) of MAV_CMD_DO_SET_MODE (param1 = CUSTOM_MODE_ENABLED), i.e.
    custom main mode and sub mode; hold: the mode ``--no-land`` hands over to (hold position where it
    is); arm_first: arm before switching into the offboard mode (PX4 releases before v1.14 refuse
    OFFBOARD while disarmed).  :meth:`decode` names a HEARTBEAT
    custom_mode; :meth:`is_offboard` says whether it is the offboard mode.
    """

    name: str
    offboard: tuple[int, int]
    land: tuple[int, int]
    arm_first: bool = False
    px4_packing: bool = False
    names: tuple[tuple[int, str], ...] = ()
    hold: tuple[int, int] = (MODE_STANDBY, 0)

    def main_mode(self, custom_mode: int) -> tuple[int, int]:
        if self.px4_packing:  # PX4 px4_custom_mode: main mode in byte 2, sub mode in byte 3
            return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return custom_mode, 0

    def is_offboard(self, custom_mode: int | None) -> bool:
        return custom_mode is not None and self.main_mode(custom_mode)[0] == self.offboard[0]

    def decode(self, custom_mode: int | None) -> str:
        if custom_mode is None:
            return "?"
        main, sub = self.main_mode(custom_mode)
        return dict(self.names).get(main, f"mode {main}" + (f".{sub}" if sub else ""))


AUTOPILOTS: dict[str, AutopilotModes] = {
    # sim-vehicle: STANDBY in the air holds the position and yaw it had on entry (docs/vehicle.md).
    "sim": AutopilotModes("sim", (MODE_OFFBOARD, 0), (MODE_LAND, 0), names=tuple(MODE_NAMES.items())),
    # PX4: PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6; AUTO (4) with sub mode AUTO_LAND (6) / AUTO_LOITER (3).
    "px4": AutopilotModes(
        "px4",
        (6, 0),
        (4, 6),
        arm_first=True,
        px4_packing=True,
        names=((6, "OFFBOARD"), (4, "AUTO")),
        hold=(4, 3),
    ),
    # ArduPilot Copter: GUIDED_NOGPS = 20, LAND = 9, LOITER = 5 (needs a position estimate).
    "ardupilot": AutopilotModes(
        "ardupilot", (20, 0), (9, 0), names=((20, "GUIDED_NOGPS"), (9, "LAND"), (5, "LOITER")), hold=(5, 0)
    ),
}

#: SET_ATTITUDE_TARGET type_mask: ignore the three body rates (attitude + thrust only).
ATTITUDE_IGNORE_RATES = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)

_MAX_DATAGRAM = 65535


class LinkError(RuntimeError):
    """A link failure with a one-line, user-facing message."""


class NoHeartbeatError(LinkError):
    """No HEARTBEAT from a vehicle within the timeout."""


class VehicleLostError(LinkError):
    """Telemetry stopped (no fresh ATTITUDE + LOCAL_POSITION_NED within the lost timeout)."""


class CommandFailedError(LinkError):
    """A COMMAND_LONG was rejected or never acknowledged, or a parameter could not be read."""


def signing_key_bytes(text: str) -> bytes:
    """The 32-byte MAVLink 2 signing key for ``--signing-key TEXT``.

    64 hexadecimal digits are taken as the key itself; anything else is a passphrase: the SHA-256
    of its UTF-8 bytes exactly as given, no stripping (MAVProxy's ``signing setup``).  The vehicle
    applies the same rule (``sim_vehicle.cli.parse_signing_key``; tests/test_signing_rule.py).
    """
    if not text:
        raise ValueError("signing key must not be empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()


@dataclass(frozen=True)
class VehicleInfo:
    """Who answered: system and component id, MAV_TYPE and MAV_AUTOPILOT of its HEARTBEAT."""

    sysid: int
    compid: int
    mav_type: int
    autopilot: int


class TlogWriter:
    """Append-only MAVLink telemetry log (``.tlog``): per message 8-byte big-endian µs + raw bytes."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO | None = open(self.path, "wb", buffering=1 << 16)  # noqa: SIM115
        self._stamp = struct.Struct(">Q")
        #: The first write error (e.g. disk full); logging stops there, the flight does not.
        self.error: OSError | None = None

    def write(self, raw: bytes | bytearray) -> None:
        if self._f is not None:
            try:
                self._f.write(self._stamp.pack(int(time.time() * 1e6)) + bytes(raw))
            except OSError as exc:
                self.error = exc
                self.close()

    def close(self) -> None:
        if self._f is not None:
            f, self._f = self._f, None
            try:
                f.close()
            except OSError as exc:
                self.error = self.error or exc


class MavlinkSession:
    """A MAVLink 2 endpoint listening on ``host:port`` (UDP) for one vehicle.

    Parameters
    ----------
    port : UDP port to listen on (the vehicle sends its telemetry there).
    host : address to bind, ``"0.0.0.0"`` (all) or ``"127.0.0.1"``.
    sysid : only accept this vehicle system id (``None`` → the first one whose HEARTBEAT arrives; with
        several systems on one port give it explicitly).
    signing_key : 32-byte key; everything sent is signed, and incoming messages must carry a valid
        signature (unsigned or wrongly signed ones are dropped and counted).
    tlog : path of a ``.tlog`` that receives every message in and out, or ``None``.
    """

    def __init__(
        self,
        port: int,
        host: str = "0.0.0.0",
        sysid: int | None = None,
        signing_key: bytes | None = None,
        tlog: str | Path | None = None,
    ) -> None:
        if not 0 < int(port) < 65536:
            raise LinkError(f"UDP port must be in 1..65535, got {port}")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind((host, int(port)))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot listen on udp {host}:{port}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self.peer: tuple[str, int] | None = None
        self.target_system = sysid
        self.target_component = 1
        self.mav = mavlink.MAVLink(None, srcSystem=sysid or 1, srcComponent=COMPANION_COMPID)
        self.mav.robust_parsing = True
        if signing_key is not None:
            if len(signing_key) != 32:
                raise LinkError("signing key must be 32 bytes")
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = 0
            self.mav.signing.sign_outgoing = True
            # MAVLink 2 signing timestamp: 10 µs units since 2015-01-01 (MAVLink signing spec).
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.tlog = TlogWriter(tlog) if tlog is not None else None
        self.bad_datagrams = 0
        #: System ids whose messages were dropped (another vehicle or a stray sender on this port).
        self.other_systems: set[int] = set()
        self.last_heartbeat: Any = None
        self.last_heartbeat_wall = 0.0
        self.statustext: list[str] = []
        #: The latest EXTENDED_SYS_STATE (landed state), or None.
        self.extended_sys_state: Any = None
        self._acks: dict[int, Any] = {}
        self._params: dict[str, float] = {}
        #: Called with every accepted message, whoever receives it (the port tracks telemetry with it).
        self.listener: Callable[[Any], None] | None = None
        self._closed = False

    # ---------------------------------------------------------------- sending
    def send(self, msg: Any) -> None:
        """Pack (and sign) ``msg`` and send it to the vehicle; silently dropped before the first peer."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        if self.peer is None:
            return
        try:
            self.sock.sendto(buf, self.peer)
        except OSError:
            return  # e.g. ICMP port unreachable reported on a later send; the lost timeout handles it
        if self.tlog is not None:
            self.tlog.write(buf)

    # -------------------------------------------------------------- receiving
    def _parse(self, data: bytes) -> list[Any]:
        mav = self.mav
        # One datagram holds whole messages; never carry a truncated tail into the next datagram.
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = mav.parse_buffer(data) or []
        except (mavlink.MAVError, struct.error, ValueError, IndexError, TypeError):
            self.bad_datagrams += 1
            return []
        out = []
        for m in msgs:
            if isinstance(m, mavlink.MAVLink_bad_data):
                self.bad_datagrams += 1
                continue
            out.append(m)
        return out

    def _accept(self, m: Any) -> bool:
        src = m.get_srcSystem()
        if self.target_system is None:
            if m.get_type() != "HEARTBEAT" or m.get_srcComponent() != 1:
                return False
            self.target_system = src
            self.mav.srcSystem = src
        if src != self.target_system:
            self.other_systems.add(src)
            return False
        return m.get_srcComponent() == self.target_component

    def _dispatch(self, m: Any) -> None:
        mtype = m.get_type()
        if mtype == "HEARTBEAT":
            self.last_heartbeat = m
            self.last_heartbeat_wall = time.monotonic()
        elif mtype == "COMMAND_ACK":
            self._acks[m.command] = m
        elif mtype == "PARAM_VALUE":
            name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else str(m.param_id)
            self._params[name] = float(m.param_value)
        elif mtype == "EXTENDED_SYS_STATE":
            self.extended_sys_state = m
        elif mtype == "STATUSTEXT":
            self.statustext.append(str(m.text).rstrip("\x00"))
            del self.statustext[:-50]
        if self.listener is not None:
            self.listener(m)

    def receive(self, timeout: float) -> list[Any]:
        """Messages from the vehicle that arrive within ``timeout`` [s] wall time.

        Returns as soon as at least one datagram has been read (and drains whatever else is already
        queued); an empty list means nothing arrived.  Garbage and other systems' messages are dropped.
        """
        if self._closed:
            return []
        deadline = time.monotonic() + max(0.0, timeout)
        out: list[Any] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(_MAX_DATAGRAM)
            except BlockingIOError:
                if out:
                    return out
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return out
                select.select([self.sock], [], [], remaining)
                continue
            except (ConnectionRefusedError, ConnectionResetError):
                continue
            for m in self._parse(data):
                if not self._accept(m):
                    continue
                self.peer = addr
                if self.tlog is not None:
                    self.tlog.write(m.get_msgbuf())
                self._dispatch(m)
                out.append(m)

    def pump(self, seconds: float) -> None:
        """Receive and dispatch for ``seconds`` [s] of wall time."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.receive(left)

    # ---------------------------------------------------------- conversations
    def wait_heartbeat(self, timeout: float) -> VehicleInfo:
        """Block until a vehicle HEARTBEAT arrives; raises :class:`NoHeartbeatError` after ``timeout`` [s]."""
        deadline = time.monotonic() + timeout
        while True:
            for m in self.receive(max(0.0, deadline - time.monotonic())):
                if m.get_type() == "HEARTBEAT":
                    return VehicleInfo(m.get_srcSystem(), m.get_srcComponent(), m.type, m.autopilot)
            if time.monotonic() >= deadline:
                raise NoHeartbeatError(
                    f"no vehicle heartbeat on udp port {self.sock.getsockname()[1]} within {timeout:g} s"
                )

    def command_long(
        self,
        command: int,
        params: Iterable[float] = (),
        timeout: float = 0.5,
        retries: int = 3,
        tick: Callable[[], None] | None = None,
    ) -> int:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK; returns MAV_RESULT.

        Retries (with ``confirmation`` counting up) up to ``retries`` times; raises
        :class:`CommandFailedError` if never acknowledged.  ``tick`` is called while waiting (the flight
        keeps streaming setpoints through it).
        """
        p = [float(v) for v in params] + [0.0] * 7
        for attempt in range(retries):
            self._acks.pop(command, None)
            self.send(
                self.mav.command_long_encode(
                    self.target_system or 1, self.target_component, command, attempt, *p[:7]
                )
            )
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                if tick is not None:
                    tick()
                else:
                    self.receive(deadline - time.monotonic())
                ack = self._acks.get(command)
                if ack is not None:
                    return int(ack.result)
        raise CommandFailedError(f"vehicle did not acknowledge command {enum_name('MAV_CMD', command)}")

    def require(self, command: int, params: Iterable[float] = (), what: str = "", **kw: Any) -> None:
        """:meth:`command_long` that raises :class:`CommandFailedError` unless the result is ACCEPTED."""
        result = self.command_long(command, params, **kw)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            name = what or enum_name("MAV_CMD", command)
            raise CommandFailedError(f"vehicle rejected {name}: {enum_name('MAV_RESULT', result)}")

    def set_mode(self, custom_mode: int, sub_mode: int = 0, what: str = "", **kw: Any) -> None:
        """MAV_CMD_DO_SET_MODE: param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = custom (main)
        mode, param3 = sub mode (PX4)."""
        self.require(
            mavlink.MAV_CMD_DO_SET_MODE,
            (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, sub_mode),
            what=what or f"mode {MODE_NAMES.get(custom_mode, custom_mode)}",
            **kw,
        )

    def arm(self, arm: bool = True, **kw: Any) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM (param1 = 1 arm, 0 disarm)."""
        self.require(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0 if arm else 0.0,),
            what="arm" if arm else "disarm",
            **kw,
        )

    def set_message_interval(self, msg_id: int, rate_hz: float, **kw: Any) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ``msg_id`` at ``rate_hz`` (interval in µs; ≤ 0 Hz disables)."""
        interval = 1e6 / rate_hz if rate_hz > 0 else -1.0
        self.require(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval), **kw)

    def param_read(self, name: str, timeout: float = 0.5, retries: int = 3) -> float:
        """Read one parameter (PARAM_REQUEST_READ); raises :class:`CommandFailedError` if it never comes."""
        for _ in range(retries):
            self._params.pop(name, None)
            self.send(
                self.mav.param_request_read_encode(
                    self.target_system or 1, self.target_component, name.encode("ascii"), -1
                )
            )
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                self.receive(deadline - time.monotonic())
                if name in self._params:
                    return self._params[name]
        raise CommandFailedError(f"vehicle did not answer parameter read of {name}")

    def param_set(self, name: str, value: float, timeout: float = 0.5, retries: int = 3) -> float:
        """PARAM_SET (REAL32) and wait for the PARAM_VALUE echo; returns the value the vehicle took."""
        for _ in range(retries):
            self._params.pop(name, None)
            self.send(
                self.mav.param_set_encode(
                    self.target_system or 1,
                    self.target_component,
                    name.encode("ascii"),
                    float(value),
                    mavlink.MAV_PARAM_TYPE_REAL32,
                )
            )
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                self.receive(deadline - time.monotonic())
                if name in self._params:
                    return self._params[name]
        raise CommandFailedError(f"vehicle did not confirm parameter {name} = {value}")

    def landed_state(self, timeout: float = 0.5) -> int | None:
        """MAV_LANDED_STATE of the vehicle (EXTENDED_SYS_STATE, asked for with MAV_CMD_REQUEST_MESSAGE),
        or ``None`` if it reports none within ``timeout`` [s] or says UNDEFINED."""
        self.extended_sys_state = None
        with contextlib.suppress(CommandFailedError):  # not supported: maybe it is streamed
            self.command_long(
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,),
                timeout=timeout,
                retries=2,
            )
        deadline = time.monotonic() + timeout
        while self.extended_sys_state is None and (left := deadline - time.monotonic()) > 0:
            self.receive(left)
        m = self.extended_sys_state
        if m is None or m.landed_state == mavlink.MAV_LANDED_STATE_UNDEFINED:
            return None
        return int(m.landed_state)

    @property
    def mode(self) -> int | None:
        """Custom mode of the latest HEARTBEAT (``None`` before one arrived)."""
        return None if self.last_heartbeat is None else int(self.last_heartbeat.custom_mode)

    @property
    def armed(self) -> bool:
        hb = self.last_heartbeat
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def signing_rejects(self) -> int:
        """Incoming messages dropped for a missing or bad signature."""
        return int(self.mav.signing.reject_count + self.mav.signing.badsig_count)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.sock.close()
            if self.tlog is not None:
                self.tlog.close()

    def __enter__(self) -> MavlinkSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def enum_name(enum: str, value: int) -> str:
    """The MAVLink name of ``value`` in enum ``enum`` (e.g. ``MAV_RESULT_DENIED``)."""
    entry = mavlink.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum} {value}"


@dataclass(frozen=True)
class ActuatorScales:
    """The vehicle's published SET_ACTUATOR_CONTROL_TARGET scales: U = control × scale.

    u1_max [N] (thrust at control 1), u2_max, u3_max, u4_max [N·m] (roll, pitch, yaw torque at ±1).
    """

    u1_max: float
    u2_max: float
    u3_max: float
    u4_max: float

    def __post_init__(self) -> None:
        for name in ("u1_max", "u2_max", "u3_max", "u4_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise LinkError(f"vehicle published a bad actuator scale {name.upper()} = {v!r}")


def actuator_controls(u: np.ndarray, scales: ActuatorScales) -> list[float]:
    """SET_ACTUATOR_CONTROL_TARGET group-0 controls from model-frame U1..U4 [N, N·m].

    controls[0..2] = FRD roll, pitch, yaw torque / scale, clipped to [−1, 1]; controls[3] = U1 / u1_max
    clipped to [0, 1]; controls[4..7] = 0.  Non-finite inputs become 0 (no torque, no thrust).
    """
    tx, ty, tz = frames.frd_from_flu((float(u[1]), float(u[2]), float(u[3])))
    c = [tx / scales.u2_max, ty / scales.u3_max, tz / scales.u4_max, float(u[0]) / scales.u1_max]
    c = [v if math.isfinite(v) else 0.0 for v in c]
    return [
        min(1.0, max(-1.0, c[0])),
        min(1.0, max(-1.0, c[1])),
        min(1.0, max(-1.0, c[2])),
        min(1.0, max(0.0, c[3])),
        0.0,
        0.0,
        0.0,
        0.0,
    ]


def attitude_setpoint(
    phi_d: float, theta_d: float, psi_d: float, u1: float, max_thrust: float
) -> tuple[tuple[float, float, float, float], float]:
    """SET_ATTITUDE_TARGET quaternion (w, x, y, z; FRD in NED) and normalized thrust in [0, 1].

    Angles are the model-frame desired attitude [rad]; thrust = U1 / max_thrust of the *nominal*
    model (``--vehicle FILE``), as a real autopilot's normalized thrust requires.
    """
    angles = [a if math.isfinite(a) else 0.0 for a in (phi_d, theta_d, psi_d)]
    q = frames.ned_quat_from_model(*angles)
    thrust = u1 / max_thrust if math.isfinite(u1) else 0.0
    return q, min(1.0, max(0.0, thrust))


class MavlinkPort:
    """The flight loop's plant port over a :class:`MavlinkSession` (``PlantPort`` protocol).

    Parameters
    ----------
    session : connected session (a HEARTBEAT has arrived).
    output : ``"actuator"`` (SET_ACTUATOR_CONTROL_TARGET, needs ``scales``) or ``"attitude"``
        (SET_ATTITUDE_TARGET with normalized thrust from ``model``).
    model : nominal model (thrust normalisation in attitude mode).
    scales : the vehicle's published actuator scales (actuator mode).
    lockstep : the vehicle advances only per received setpoint; ``observe()`` then re-sends the last
        setpoint if none was sent since the previous observation (one setpoint → one step → one
        observation, so a run is deterministic).
    lost_timeout : wall seconds without a fresh observation before :class:`VehicleLostError`.
    """

    def __init__(
        self,
        session: MavlinkSession,
        output: str,
        model: NominalModel,
        scales: ActuatorScales | None = None,
        lockstep: bool = False,
        lost_timeout: float = 0.5,
    ) -> None:
        if output not in ("actuator", "attitude"):
            raise ValueError(f"output must be 'actuator' or 'attitude', got {output!r}")
        if output == "actuator" and scales is None:
            raise ValueError("actuator output needs the vehicle's actuator scales")
        self.session = session
        self.output = output
        self.model = model
        self.scales = scales
        self.lockstep = lockstep
        self.lost_timeout = lost_timeout
        self.vehicle_time = 0.0  # latest observed vehicle time [s]
        self.last_state: np.ndarray | None = None
        self.cycles = 0
        self._last_ms = -1
        self._att: Any = None
        self._pos: Any = None
        self._sent_since_observe = False
        self._last_msg: Any = None
        session.listener = self._on_message

    # ------------------------------------------------------------- observe
    def _on_message(self, m: Any) -> None:
        mtype = m.get_type()
        if mtype == "ATTITUDE":
            if self._att is None or m.time_boot_ms >= self._att.time_boot_ms:
                self._att = m
        elif mtype == "LOCAL_POSITION_NED" and (
            self._pos is None or m.time_boot_ms >= self._pos.time_boot_ms
        ):
            self._pos = m

    def poll(self, timeout: float) -> bool:
        """Receive for up to ``timeout`` [s]; True if a fresh ATTITUDE + LOCAL_POSITION_NED pair is ready."""
        self.session.receive(timeout)
        return self._fresh()

    def _fresh(self) -> bool:
        a, p = self._att, self._pos
        return (
            a is not None
            and p is not None
            and a.time_boot_ms > self._last_ms
            and p.time_boot_ms > self._last_ms
        )

    def observe(self) -> Observation:
        """Wait for a fresh ATTITUDE + LOCAL_POSITION_NED pair; the model state and vehicle time.

        Fresh means both carry a ``time_boot_ms`` later than the previous observation's (in lockstep
        they follow each setpoint with the same stamp).  Raises :class:`VehicleLostError` after
        ``lost_timeout`` wall seconds without one, or when the vehicle sends non-finite telemetry.
        """
        if self.lockstep and not self._sent_since_observe and self._last_msg is not None:
            self._send(self._last_msg)
        deadline = time.monotonic() + self.lost_timeout
        while not self._fresh():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise VehicleLostError(
                    f"vehicle lost: no fresh ATTITUDE + LOCAL_POSITION_NED for {self.lost_timeout:g} s "
                    f"(last vehicle time {self.vehicle_time:.3f} s)"
                )
            self.poll(remaining)
        a, p = self._att, self._pos
        ms = max(a.time_boot_ms, p.time_boot_ms)
        sample = frames.NedState(
            pos=(p.x, p.y, p.z),
            vel=(p.vx, p.vy, p.vz),
            roll=a.roll,
            pitch=a.pitch,
            yaw=a.yaw,
            p=a.rollspeed,
            q=a.pitchspeed,
            r=a.yawspeed,
        )
        state = frames.model_state_from_ned(sample)
        if not np.all(np.isfinite(state)):
            raise VehicleLostError(f"vehicle sent non-finite telemetry at vehicle time {ms / 1000:.3f} s")
        self._last_ms = ms
        self._sent_since_observe = False
        self.vehicle_time = ms / 1000.0
        self.last_state = state
        self.cycles += 1
        return Observation(t=self.vehicle_time, state=state)

    # ------------------------------------------------------------- actuate
    def _send(self, msg: Any) -> None:
        self.session.send(msg)
        self._last_msg = msg
        self._sent_since_observe = True

    def actuate(self, out: Any) -> None:
        """Send one setpoint for ``out`` (a ``quadlink.control.api.ControlOutput``: ``u`` in actuator
        mode, ``attitude`` in attitude mode; a missing one is a programming error → ValueError)."""
        mav = self.session.mav
        ts, tc = self.session.target_system or 1, self.session.target_component
        time_usec = max(0, int(round(self.vehicle_time * 1e6)))
        if self.output == "actuator":
            assert self.scales is not None
            if out.u is None:
                raise ValueError("--output actuator needs a controller that gives U1..U4")
            msg = mav.set_actuator_control_target_encode(
                time_usec, 0, ts, tc, actuator_controls(out.u, self.scales)
            )
        else:
            a = out.attitude
            if a is None:
                raise ValueError("--output attitude needs a controller that gives an attitude command")
            q, thrust = attitude_setpoint(a.roll, a.pitch, a.yaw, float(a.thrust), self.model.max_thrust)
            msg = mav.set_attitude_target_encode(
                time_usec // 1000, ts, tc, ATTITUDE_IGNORE_RATES, q, 0.0, 0.0, 0.0, thrust
            )
        self._send(msg)

    def actuate_idle(self) -> None:
        """Send a do-nothing setpoint (zero thrust and torque, or level attitude at zero thrust)."""
        self.actuate(_IDLE)


#: The do-nothing command: zero thrust and torque, level attitude at zero thrust.
_IDLE = ControlOutput(np.zeros(4), AttitudeCommand(0.0, 0.0, 0.0, 0.0))
