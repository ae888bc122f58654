"""MAVLink 2 framing for the lockstep hot path, derived from pymavlink's generated message classes.

Per lockstep step the vehicle parses one setpoint and sends ATTITUDE + LOCAL_POSITION_NED.
pymavlink builds a message object and parses byte by byte (≈ 45 µs to parse a setpoint, ≈ 15 µs
to pack a message on this machine), which is most of the vehicle's share of the loop.  This module
does exactly the same framing with one ``struct`` call per frame, using pymavlink's own wire
formats, CRC extras and CRC function (fastcrc's when pymavlink uses it) — so nothing here is
hand-typed MAVLink — and only for unsigned frames: with signing on, and for every other message,
the server uses pymavlink.  tests/test_vehicle_mavlink_wire.py checks the bytes against pymavlink's.
"""

from __future__ import annotations

import os
import struct
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
#: pymavlink's CRC-16/MCRF4XX: fastcrc's function when pymavlink found it, else its own class.
_mcrf4xx = getattr(mavlink, "mcrf4xx", None)
MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2


def _crc(buf: bytes) -> int:
    if _mcrf4xx is not None:
        return int(_mcrf4xx(buf, 0xFFFF))
    return int(mavlink.x25crc(buf).crc)


_ATTITUDE = mavlink.MAVLink_attitude_message
_LOCAL_POSITION = mavlink.MAVLink_local_position_ned_message
#: Setpoints the fast parser handles: msgid → (message class, payload length).
SETPOINTS: dict[int, Any] = {
    cls.id: cls
    for cls in (
        mavlink.MAVLink_set_actuator_control_target_message,
        mavlink.MAVLink_set_attitude_target_message,
    )
}


def _frame(mav: Any, cls: Any, payload: bytes) -> bytes:
    """One unsigned MAVLink 2 frame from ``mav``'s identity and sequence (advanced), as
    ``MAVLink_message._pack`` builds it: trailing zero bytes of the payload stripped (≥ 1 kept)."""
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    msgid = cls.id
    head = _HEADER.pack(
        MAGIC_V2, plen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msgid & 0xFFFF, msgid >> 16
    )
    mav.seq = (mav.seq + 1) % 256
    body = head[1:] + payload[:plen]
    return head[:1] + body + _CRC.pack(_crc(body + bytes((cls.crc_extra,))))


def state_frames(
    mav: Any, time_boot_ms: int, ned: Any, attitude: bool = True, position: bool = True
) -> bytes:
    """ATTITUDE and/or LOCAL_POSITION_NED of the :class:`~sim_vehicle.frames.NedState` ``ned``,
    stamped ``time_boot_ms``, as one byte string (one datagram)."""
    out = b""
    if attitude:
        out = _frame(
            mav,
            _ATTITUDE,
            _ATTITUDE.unpacker.pack(time_boot_ms, ned.roll, ned.pitch, ned.yaw, ned.p, ned.q, ned.r),
        )
    if position:
        (x, y, z), (vx, vy, vz) = ned.pos, ned.vel
        out += _frame(mav, _LOCAL_POSITION, _LOCAL_POSITION.unpacker.pack(time_boot_ms, x, y, z, vx, vy, vz))
    return out


def parse_setpoint(data: bytes) -> tuple[int, int, int, tuple[Any, ...]] | None:
    """If ``data`` is exactly one valid unsigned MAVLink 2 setpoint frame (see :data:`SETPOINTS`):
    (msgid, source system, source component, payload fields in wire order); else None (the caller
    then parses it with pymavlink, which also counts whatever is wrong with it)."""
    n = len(data)
    if n < 12 or data[0] != MAGIC_V2 or data[2] != 0:
        return None
    plen = data[1]
    if n != plen + 12:
        return None
    cls = SETPOINTS.get(data[7] | data[8] << 8 | data[9] << 16)
    if cls is None:
        return None
    size = cls.unpacker.size
    if plen > size or plen == 0:
        return None
    if _crc(data[1 : 10 + plen] + bytes((cls.crc_extra,))) != _CRC.unpack_from(data, 10 + plen)[0]:
        return None
    payload = data[10 : 10 + plen]
    if plen < size:
        payload += bytes(size - plen)
    return cls.id, data[5], data[6], cls.unpacker.unpack(payload)
