"""The messaging module: one MAVLink 2 link to one vehicle (transport + codec + tlog + heartbeat).

:class:`MavlinkConnection` opens the transport of a connection string
(:mod:`quadlink.link.transport`), runs every received chunk through the :class:`~quadlink.link.codec.Codec`
and hands the decoded messages to whoever subscribed to their id (:meth:`MavlinkConnection.subscribe`);
messages nobody subscribed to are logged to the ``.tlog`` but never decoded.

The vehicle is the first autopilot HEARTBEAT (component 1, an autopilot type; ``sysid`` if given).
From then on its identity and — on UDP — its address are pinned: frames from other systems are
dropped (their ids are remembered), frames claiming the vehicle's identity from another address are
counted as impostors and dropped, other components of the vehicle's system are ignored.  On TCP and
serial the link itself is the vehicle's; signing is what authenticates it there.

The companion's own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, component 191,
the vehicle's system id) goes out at 1 Hz wall clock from connect to close; on ``udpout``/``tcp``
links it is also how the vehicle first hears of the companion.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from quadlink.link.codec import Codec, Frame, signing_timestamp_now  # noqa: E402
from quadlink.link.endpoint import Endpoint  # noqa: E402
from quadlink.link.errors import LinkError, NoHeartbeatError  # noqa: E402
from quadlink.link.tlog import TlogWriter  # noqa: E402
from quadlink.link.transport import Address, Transport, open_transport  # noqa: E402

log = logging.getLogger(__name__)

#: The companion computer's component id (MAV_COMP_ID_ONBOARD_COMPUTER).
COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
#: The autopilot's component id (MAV_COMP_ID_AUTOPILOT1).
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
#: The companion's HEARTBEAT period [wall s] (MAVLink heartbeat microservice: 1 Hz).
HEARTBEAT_PERIOD_S = 1.0
#: Most chunks read in one :meth:`MavlinkConnection.receive` pass (a flood cannot starve the caller).
MAX_READS_PER_PASS = 256
#: HEARTBEAT.type values that are not vehicles (ground stations, companions, routers, ...).
NOT_VEHICLES = frozenset(
    {
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_CAMERA,
        mavlink.MAV_TYPE_CHARGING_STATION,
        mavlink.MAV_TYPE_FLARM,
        mavlink.MAV_TYPE_SERVO,
        mavlink.MAV_TYPE_ODID,
        mavlink.MAV_TYPE_LOG,
        mavlink.MAV_TYPE_OSD,
        mavlink.MAV_TYPE_IMU,
        mavlink.MAV_TYPE_GPS,
        mavlink.MAV_TYPE_WINCH,
    }
)

Handler = Callable[[Any], None]


@dataclass(frozen=True)
class VehicleInfo:
    """Who answered: system and component id, MAV_TYPE and MAV_AUTOPILOT of its HEARTBEAT, and the
    address its datagrams come from (None on TCP / serial)."""

    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    address: Address | None


class LinkStats:
    """What the link dropped (besides the codec's rejections), for the flight summary."""

    __slots__ = ("impostor_frames", "other_components")

    def __init__(self) -> None:
        self.impostor_frames = 0
        self.other_components = 0


class MavlinkConnection:
    """A MAVLink 2 link to one vehicle.

    Parameters
    ----------
    endpoint : where to connect (:func:`quadlink.link.endpoint.parse_endpoint`).
    sysid : only accept this vehicle system id (None → the first autopilot heartbeat's).
    signing_key : 32-byte key: everything sent is signed, incoming frames must be validly signed.
    tlog : path of a ``.tlog`` for every frame in and out, or None.
    connect_timeout : how long a ``tcp:`` client retries the connection [s].
    """

    def __init__(
        self,
        endpoint: Endpoint,
        sysid: int | None = None,
        signing_key: bytes | None = None,
        tlog: str | Path | None = None,
        connect_timeout: float = 10.0,
    ) -> None:
        self.endpoint = endpoint
        self.mav = mavlink.MAVLink(None, srcSystem=sysid or 1, srcComponent=COMPANION_COMPID)
        if signing_key is not None:
            if len(signing_key) != 32:
                raise LinkError("signing key must be 32 bytes")
            sig = self.mav.signing
            sig.secret_key = signing_key
            sig.link_id = 0
            sig.sign_outgoing = True
            sig.timestamp = signing_timestamp_now()
        self.tlog = TlogWriter(tlog) if tlog is not None else None
        try:
            self.transport: Transport = open_transport(endpoint, connect_timeout)
        except LinkError:
            if self.tlog is not None:
                self.tlog.close()
            raise
        self.codec = Codec(self.mav, self.transport.is_stream, signing=signing_key is not None)
        self.want_sysid = sysid
        self.vehicle: VehicleInfo | None = None
        self.target_system = sysid or 1
        self.target_component = AUTOPILOT_COMPID
        self.stats = LinkStats()
        #: System ids whose frames were dropped (another vehicle or a GCS on the link).
        self.other_systems: set[int] = set()
        self._handlers: dict[int, list[Handler]] = {}
        self._hb = self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )
        self._next_hb = 0.0
        self.closed = False
        self._heartbeat_due(time.monotonic())

    # ----------------------------------------------------------------- subscriptions
    def subscribe(self, msgid: int, handler: Handler) -> None:
        """Call ``handler(msg)`` for every accepted message ``msgid`` from the vehicle."""
        self._handlers.setdefault(msgid, []).append(handler)

    def unsubscribe(self, msgid: int, handler: Handler) -> None:
        hs = self._handlers.get(msgid, [])
        if handler in hs:
            hs.remove(handler)
        if not hs:
            self._handlers.pop(msgid, None)

    # ----------------------------------------------------------------- sending
    def send(self, msg: Any) -> bool:
        """Pack (and sign) ``msg`` and send it; False if it could not go out (no peer yet)."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return self.send_raw(buf)

    def send_raw(self, buf: bytes) -> bool:
        """Send an already packed frame (logged to the tlog if it went out)."""
        if self.closed:
            return False
        ok = self.transport.write(buf)
        if ok and self.tlog is not None:
            self.tlog.write(buf)
        return ok

    def _heartbeat_due(self, now: float) -> None:
        if now >= self._next_hb and not self.closed:
            self._next_hb = now + HEARTBEAT_PERIOD_S
            self._hb.system_status = mavlink.MAV_STATE_ACTIVE
            self.send(self._hb)

    # ----------------------------------------------------------------- receiving
    def receive(self, timeout: float, wait_first: bool = False) -> int:
        """Read for up to ``timeout`` [s] wall time; returns how many vehicle messages were accepted.

        Returns as soon as something from the vehicle was accepted (after draining what is already
        queued, at most :data:`MAX_READS_PER_PASS` reads).  ``wait_first``: the caller knows nothing
        is queued yet (a lockstep answer in flight), so block in ``select`` before the first read.
        Also sends the companion heartbeat when due.
        """
        if self.closed:
            return 0
        transport = self.transport
        now = time.monotonic()
        deadline = now + max(0.0, timeout)
        if wait_first:
            transport.wait(min(deadline, self._next_hb) - now)
        got = 0
        reads = 0
        while True:
            chunk = transport.read()
            if chunk is not None:
                got += self._ingest(chunk[0], chunk[1])
                reads += 1
                if reads < MAX_READS_PER_PASS:
                    continue
            now = time.monotonic()
            self._heartbeat_due(now)
            if got or reads >= MAX_READS_PER_PASS:
                return got
            remaining = deadline - now
            if remaining <= 0:
                return 0
            transport.wait(min(remaining, max(self._next_hb - now, 0.0)))
            reads = 0

    def pump(self, seconds: float) -> None:
        """Receive and dispatch for ``seconds`` [s] of wall time."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.receive(left)

    def _ingest(self, data: bytes, addr: Address | None) -> int:
        frames = self.codec.feed(data)
        if not frames:
            return 0
        v = self.vehicle
        if v is None:
            frames = [f for f in frames if self._identify(f, addr)]
            v = self.vehicle
            if v is None:
                return 0
        if v.address is not None and addr != v.address:
            self.stats.impostor_frames += sum(1 for f in frames if f.sysid == v.sysid)
            self.other_systems.update(f.sysid for f in frames if f.sysid != v.sysid)
            return 0
        sysid, compid = v.sysid, v.compid
        accepted = frames
        for f in frames:
            if f[1] != sysid or f[2] != compid:  # another system or component: keep the vehicle's
                accepted = self._vehicle_frames(frames, sysid, compid)
                if not accepted:
                    return 0
                break
        if self.tlog is not None:
            self.tlog.write_many([f[3] for f in accepted])
        handlers = self._handlers
        decode = self.codec.decode
        for f in accepted:
            hs = handlers.get(f[0])
            if hs:
                m = decode(f)
                if m is not None:
                    for h in hs:
                        h(m)
        return len(accepted)

    def _vehicle_frames(self, frames: list[Frame], sysid: int, compid: int) -> list[Frame]:
        """The vehicle's frames of ``frames``; the others are remembered or counted."""
        accepted: list[Frame] = []
        for f in frames:
            if f.sysid == sysid and f.compid == compid:
                accepted.append(f)
            elif f.sysid != sysid:
                self.other_systems.add(f.sysid)
            else:
                self.stats.other_components += 1
        return accepted

    def _identify(self, f: Frame, addr: Address | None) -> bool:
        """Before the vehicle is known: is ``f`` its first HEARTBEAT?  Pins it if so."""
        if f.msgid != mavlink.MAVLINK_MSG_ID_HEARTBEAT or f.compid != AUTOPILOT_COMPID:
            return False
        if self.want_sysid is not None and f.sysid != self.want_sysid:
            self.other_systems.add(f.sysid)
            return False
        hb = self.codec.decode(f)
        if hb is None or hb.type in NOT_VEHICLES or hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return False
        address = None if self.transport.is_stream else addr
        self.vehicle = VehicleInfo(f.sysid, f.compid, int(hb.type), int(hb.autopilot), address)
        self.target_system, self.target_component = f.sysid, f.compid
        self.mav.srcSystem = f.sysid  # the companion belongs to the vehicle's system
        self._hb = self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )
        if address is not None:
            self.transport.peer = address
        log.info(
            "vehicle sysid %d compid %d (MAV_TYPE %d, MAV_AUTOPILOT %d)%s",
            f.sysid,
            f.compid,
            hb.type,
            hb.autopilot,
            f" at {address[0]}:{address[1]}" if address else "",
        )
        self._next_hb = 0.0  # introduce ourselves at once
        return True

    def wait_heartbeat(self, timeout: float) -> VehicleInfo:
        """Block until the vehicle is known; :class:`NoHeartbeatError` after ``timeout`` [s]."""
        deadline = time.monotonic() + timeout
        while self.vehicle is None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise NoHeartbeatError(f"no vehicle heartbeat on {self.describe()} within {timeout:g} s")
            self.receive(left)
        return self.vehicle

    def describe(self) -> str:
        """The link for messages (``udpin:127.0.0.1:14550``)."""
        return self.endpoint.url

    # ----------------------------------------------------------------- counters, close
    @property
    def bad_frames(self) -> int:
        """Frames rejected by the codec (CRC, truncated, unknown, unsigned, bad signature)."""
        return self.codec.counters.bad

    @property
    def signing_rejects(self) -> int:
        c = self.codec.counters
        return c.unsigned + c.bad_signature

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.transport.close()
            if self.tlog is not None:
                self.tlog.close()

    def __enter__(self) -> MavlinkConnection:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
