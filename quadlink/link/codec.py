"""MAVLink framing, checking and decoding on the receive path (pure: bytes in, frames out).

:class:`Codec` splits received bytes into MAVLink 1/2 frames, checks each frame's CRC (with the
message's CRC_EXTRA, pymavlink's ``x25crc``) and, when signing is on, its signature — then hands out
:class:`Frame` s (header fields + raw bytes).  Only the frames a caller asks for are decoded
(:meth:`Codec.decode`): the flat, high-rate messages of the control loop (``FAST_MESSAGES``) straight
from pymavlink's own payload unpacker into a named tuple, everything else with pymavlink's
``MAVLink.decode``.  tests/test_fly_link.py checks both against pymavlink's parser.

On UDP every datagram is parsed on its own (a truncated tail is dropped and counted, never carried
into the next datagram); on TCP and serial the parser is streaming: an incomplete frame waits for the
next read (bounded).  Garbage resynchronises one byte after the bad start, as pymavlink's robust
parser does.

Signing (MAVLink 2 message signing): frames must carry a valid signature from the shared key;
unsigned ones are dropped and counted.  pymavlink's ``check_signature`` stores a stream's timestamp
*before* it compares the signature, so one forged frame with a future timestamp would lock the
genuine sender out for ever; :meth:`Codec._signature_ok` restores the stored timestamp when the
signature is bad (the vehicle side does the same).
"""

from __future__ import annotations

import hashlib
import os
import struct
import time
from collections import namedtuple
from typing import Any, NamedTuple

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402
from pymavlink.generator.mavcrc import mcrf4xx  # noqa: E402  (fastcrc's CRC-16/MCRF4XX, or None)

#: Messages decoded by the fast path (flat payloads of numbers; the control loop's telemetry).
FAST_MESSAGES = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
#: Longest incomplete frame kept between stream reads [bytes] (a MAVLink 2 frame is ≤ 280).
MAX_PENDING = 4096
#: MAVLink 2 signing timestamps count 10 µs since 2015-01-01 00:00 UTC (MAVLink signing spec).
SIGNING_EPOCH_UNIX = 1420070400

_V1, _V2 = mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIG_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_HEAD_V2 = struct.Struct("<BBBBBBBHB")
_HEAD_V1 = struct.Struct("<BBBBBB")
#: One CRC_EXTRA byte per message id, ready to feed the checksum.
_EXTRA_BYTES = [bytes((k,)) for k in range(256)]


def _crc_slow(body: bytes, extra: int) -> int:
    crc = mavlink.x25crc(body)
    crc.accumulate(_EXTRA_BYTES[extra])
    return int(crc.crc)


if mcrf4xx is not None:  # pymavlink's own fast path (the fastcrc package), without its wrapper object

    def _crc(body: bytes, extra: int) -> int:
        return int(mcrf4xx(_EXTRA_BYTES[extra], mcrf4xx(body, 0xFFFF)))

else:  # pragma: no cover - pymavlink without fastcrc
    _crc = _crc_slow


def signing_key_bytes(text: str) -> bytes:
    """The 32-byte MAVLink 2 signing key for ``--signing-key TEXT``.

    64 hexadecimal digits are taken as the key itself; anything else is a passphrase: the SHA-256
    of its UTF-8 bytes exactly as given, no stripping (MAVProxy's ``signing setup``).  The vehicle
    applies the same rule in its own copy (``sim_vehicle.cli.parse_signing_key``): the two processes
    share nothing but the wire, and tests/test_signing_rule.py checks that the copies agree.
    """
    if not text:
        raise ValueError("signing key must not be empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()


def signing_timestamp_now() -> int:
    """The current MAVLink 2 signing timestamp (10 µs units since 2015-01-01)."""
    return int((time.time() - SIGNING_EPOCH_UNIX) * 1e5)


class Frame(NamedTuple):
    """One checked MAVLink frame: header fields and the raw bytes (as received)."""

    msgid: int
    sysid: int
    compid: int
    raw: bytes


#: ``Frame(...)`` without the generated ``__new__`` (one C call per frame on the hot path).
_new_frame = tuple.__new__


class Counters:
    """Receive-path rejections by reason (all integers, for the flight summary and tests)."""

    __slots__ = ("garbage_bytes", "bad_crc", "truncated", "unknown", "unsigned", "bad_signature")

    def __init__(self) -> None:
        self.garbage_bytes = 0
        self.bad_crc = 0
        self.truncated = 0
        self.unknown = 0
        self.unsigned = 0
        self.bad_signature = 0

    @property
    def bad(self) -> int:
        """Rejected frames (garbage runs count once per resynchronisation)."""
        return self.bad_crc + self.truncated + self.unknown + self.unsigned + self.bad_signature

    def as_dict(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in self.__slots__}


def _fast_decoder(msgid: int) -> tuple[Any, Any, int, tuple[int, ...] | None]:
    """(named tuple maker, payload unpacker, payload size, field order) of a flat message, from
    pymavlink's tables."""
    cls = mavlink.mavlink_map[msgid]
    if sum(cls.lengths) != len(cls.lengths) or "char" in cls.fieldtypes:
        raise ValueError(f"{cls.msgname} has arrays or strings; it cannot use the fast path")
    orders = tuple(cls.orders)
    tup = namedtuple(cls.msgname, cls.fieldnames)  # type: ignore[misc]
    unpacker = cls.unpacker
    return (
        tup._make,
        unpacker.unpack_from,
        unpacker.size,
        (None if orders == tuple(range(len(orders))) else orders),
    )


class Codec:
    """Framing + CRC + signature check + selective decoding of one link's receive path.

    ``mav`` is the link's pymavlink ``MAVLink`` object (its signing state is shared with the send
    side: a valid incoming timestamp moves the outgoing one forward, as the MAVLink spec asks);
    ``stream`` selects the streaming parser (TCP, serial); ``signing`` requires valid signatures.
    """

    def __init__(self, mav: Any, stream: bool, signing: bool = False) -> None:
        self.mav = mav
        self.stream = stream
        self.signing = signing
        self.counters = Counters()
        self._pending = b""
        # Decodes frames whose signature was already checked (no second, replay-rejecting check).
        self._decoder = mavlink.MAVLink(None, 0, 0)
        self._decoder.robust_parsing = True
        self._fast = {mid: _fast_decoder(mid) for mid in FAST_MESSAGES}
        self._crc_extra = {mid: cls.crc_extra for mid, cls in mavlink.mavlink_map.items()}

    # ------------------------------------------------------------------ framing
    def feed(self, data: bytes) -> list[Frame]:
        """The checked frames in ``data`` (one datagram, or the next chunk of a stream)."""
        if self.stream and self._pending:
            data = self._pending + data
            self._pending = b""
        out: list[Frame] = []
        n = len(data)
        i = 0
        c = self.counters
        crc_extra = self._crc_extra
        while i < n:
            b = data[i]
            if b != _V2 and b != _V1:
                j2, j1 = data.find(b"\xfd", i), data.find(b"\xfe", i)
                j = j2 if j1 < 0 or (0 <= j2 < j1) else j1
                if j < 0:
                    c.garbage_bytes += n - i
                    break
                c.garbage_bytes += j - i
                i = j
                b = data[i]
            if b == _V2:
                if n - i < 10:
                    self._incomplete(data, i)
                    break
                _m, length, flags, _c, _s, sysid, compid, id_lo, id_hi = _HEAD_V2.unpack_from(data, i)
                if flags & ~_SIGNED:
                    c.bad_crc += 1
                    i += 1
                    continue
                sig = _SIG_LEN if flags else 0
                total = 12 + length + sig
                msgid = id_lo | id_hi << 16
            else:
                if n - i < 6:
                    self._incomplete(data, i)
                    break
                _m, length, _s, sysid, compid, msgid = _HEAD_V1.unpack_from(data, i)
                sig = 0
                total = 8 + length
            if n - i < total:
                self._incomplete(data, i)
                break
            extra = crc_extra.get(msgid)
            if extra is None:
                c.unknown += 1
                i += 1
                continue
            end = i + total - sig
            if _crc(data[i + 1 : end - 2], extra) != data[end - 2] | data[end - 1] << 8:
                c.bad_crc += 1
                i += 1
                continue
            raw = data[i : i + total]
            i += total
            if self.signing:
                if not sig:
                    c.unsigned += 1
                    continue
                if not self._signature_ok(raw, sysid, compid):
                    c.bad_signature += 1
                    continue
            out.append(_new_frame(Frame, (msgid, sysid, compid, raw)))
        return out

    def _incomplete(self, data: bytes, i: int) -> None:
        if self.stream and len(data) - i <= MAX_PENDING:
            self._pending = data[i:]
        else:
            self.counters.truncated += 1

    def _signature_ok(self, raw: bytes, sysid: int, compid: int) -> bool:
        sig = self.mav.signing
        key = (raw[-13], sysid, compid)
        before = sig.stream_timestamps.get(key)
        ok = bool(self.mav.check_signature(bytearray(raw), sysid, compid))
        if not ok:  # undo pymavlink's early store: a forged frame must not move the replay window
            if before is None:
                sig.stream_timestamps.pop(key, None)
            else:
                sig.stream_timestamps[key] = before
        return ok

    # ------------------------------------------------------------------ decoding
    def decode(self, frame: Frame) -> Any:
        """The message of a checked frame: a named tuple for :data:`FAST_MESSAGES`, else pymavlink's
        message object; ``None`` if pymavlink cannot decode it (counted as a bad CRC)."""
        fast = self._fast.get(frame[0])
        raw = frame[3]
        if fast is not None:
            make, unpack_from, size, orders = fast
            if raw[0] == _V2:
                head, end = 10, len(raw) - (2 + _SIG_LEN if raw[2] & _SIGNED else 2)
            else:
                head, end = 6, len(raw) - 2
            if end - head >= size:
                t = unpack_from(raw, head)
            else:  # MAVLink 2 trims trailing zero bytes of the payload: pad them back
                t = unpack_from(raw[head:end] + bytes(size - (end - head)))
            return make(t if orders is None else [t[k] for k in orders])
        try:
            return self._decoder.decode(bytearray(raw))
        except (mavlink.MAVError, struct.error, ValueError, IndexError, TypeError):
            self.counters.bad_crc += 1
            return None
