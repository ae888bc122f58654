"""The ``.tlog`` telemetry log: per message an 8-byte big-endian µs wall-clock stamp + the raw frame,
the format ``mavlogdump.py`` and MAVProxy read.  Frames are written as they went over the wire (the
received bytes, the packed setpoints), never re-serialised."""

from __future__ import annotations

import struct
import time
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append-only ``.tlog``; a write error (disk full) ends the log, never the flight."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO | None = open(self.path, "wb", buffering=1 << 16)  # noqa: SIM115
        #: The first write error (e.g. disk full); logging stops there, the flight does not.
        self.error: OSError | None = None

    def write(self, raw: bytes | bytearray) -> None:
        """One frame stamped now."""
        if self._f is not None:
            self._put(_STAMP.pack(int(time.time() * 1e6)) + bytes(raw))

    def write_many(self, frames: Sequence[bytes]) -> None:
        """Several frames that arrived together (one datagram or read), one stamp."""
        if self._f is not None and frames:
            stamp = _STAMP.pack(int(time.time() * 1e6))
            self._put(stamp + stamp.join(frames))

    def _put(self, data: bytes) -> None:
        assert self._f is not None
        try:
            self._f.write(data)
        except OSError as exc:
            self.error = exc
            self.close()

    def flush(self) -> None:
        if self._f is not None:
            try:
                self._f.flush()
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
