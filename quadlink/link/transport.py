"""Byte transports for a connection string: UDP (listen or send first), TCP (client or server), serial.

Each is opened with pymavlink's own connection classes (``mavutil.mavlink_connection``: ``mavudp``,
``mavtcp``, ``mavtcpin``, ``mavserial``), which know the socket options, the serial set-up and the
connection-string forms; quadlink then reads and writes the underlying socket or serial port itself,
because it needs what those classes hide: the address every datagram came from (the vehicle's
address is pinned after its first heartbeat) and raw bytes for its own parser (one datagram at a time
on UDP, a streaming parser on TCP and serial).

A transport is non-blocking: :meth:`Transport.read` returns one chunk or ``None``;
:meth:`Transport.wait` blocks in ``select`` until something may be read.
"""

from __future__ import annotations

import contextlib
import errno
import io
import logging
import os
import select
import socket
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from quadlink.link.endpoint import Endpoint  # noqa: E402
from quadlink.link.errors import LinkError  # noqa: E402

log = logging.getLogger(__name__)

Address = tuple[str, int]
#: Largest UDP datagram read at once [bytes].
MAX_DATAGRAM = 65535
#: Largest chunk read from a byte stream at once [bytes].
MAX_CHUNK = 1 << 16
#: Kernel receive buffer asked for on UDP sockets [bytes] (the vehicle streams in bursts).
UDP_RCVBUF = 1 << 20


class Transport:
    """Common interface: ``read() -> (bytes, address | None) | None``, ``write(bytes)``,
    ``wait(timeout)``, ``close()``; ``is_stream`` for TCP and serial."""

    is_stream = False

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        #: Where :meth:`write` sends (UDP); None until known (udpin before the vehicle spoke).
        self.peer: Address | None = None
        self.closed = False

    def fileno(self) -> int | None:
        raise NotImplementedError

    def read(self) -> tuple[bytes, Address | None] | None:
        raise NotImplementedError

    def write(self, data: bytes) -> bool:
        """Send ``data``; False if it could not be sent now (no peer yet, socket error)."""
        raise NotImplementedError

    def wait(self, timeout: float) -> None:
        """Block up to ``timeout`` [s] until data may be readable."""
        fd = self.fileno()
        if timeout <= 0:
            return
        if fd is None:
            time.sleep(min(timeout, 0.01))
            return
        with contextlib.suppress(OSError, ValueError):
            select.select([fd], [], [], timeout)

    def close(self) -> None:
        self.closed = True

    def describe(self) -> str:
        return self.endpoint.url


def _pymavlink(url: str, **kw: Any) -> Any:
    """``mavutil.mavlink_connection(url)`` with its progress prints sent to the log instead of stdout."""
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            return mavutil.mavlink_connection(url, **kw)
    finally:
        for line in buf.getvalue().splitlines():
            log.debug("pymavlink: %s", line)


class UdpTransport(Transport):
    """``udpin``: listen, send to the pinned peer; ``udpout``: send to HOST:PORT, read every reply."""

    def __init__(self, endpoint: Endpoint) -> None:
        super().__init__(endpoint)
        listen = endpoint.scheme == "udpin"
        try:
            conn = _pymavlink(f"{endpoint.scheme}:{endpoint.host}:{endpoint.port}", input=listen)
        except OSError as exc:
            raise LinkError(f"cannot open {endpoint.url}: {exc.strerror or exc}") from None
        self._conn = conn
        self.sock: socket.socket = conn.port
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
        self.sock.setblocking(False)
        if not listen:
            try:
                self.peer = (socket.gethostbyname(endpoint.host), endpoint.port)
            except OSError:
                conn.close()
                raise LinkError(f"cannot resolve host {endpoint.host!r} of {endpoint.url}") from None
            # Bind now (ephemeral port) so replies can arrive before the first send.
            self.sock.bind(("127.0.0.1" if self.peer[0].startswith("127.") else "0.0.0.0", 0))

    def fileno(self) -> int | None:
        return None if self.closed else self.sock.fileno()

    def read(self) -> tuple[bytes, Address | None] | None:
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError as exc:  # ICMP port unreachable of an earlier send, or a closed socket
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET, errno.EHOSTUNREACH):
                    continue
                if self.closed:
                    return None
                raise LinkError(f"{self.endpoint.url}: {exc.strerror or exc}") from None
            return data, addr

    def write(self, data: bytes) -> bool:
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            return False  # e.g. ICMP unreachable reported on a later send; the lost timeout handles it
        return True

    def local_address(self) -> Address:
        return self.sock.getsockname()

    def close(self) -> None:
        if not self.closed:
            super().close()
            self._conn.close()


class TcpTransport(Transport):
    """``tcp``: connect (retrying until ``connect_timeout``); ``tcpin``: accept one client."""

    is_stream = True

    def __init__(self, endpoint: Endpoint, connect_timeout: float = 10.0) -> None:
        super().__init__(endpoint)
        self._listen: socket.socket | None = None
        self._conn: Any = None
        self.sock: socket.socket | None = None
        if endpoint.scheme == "tcpin":
            try:
                self._conn = _pymavlink(f"tcpin:{endpoint.host}:{endpoint.port}")
            except OSError as exc:
                raise LinkError(f"cannot listen on {endpoint.url}: {exc.strerror or exc}") from None
            self._listen = self._conn.listen
        else:
            deadline = time.monotonic() + connect_timeout
            while True:
                try:
                    self._conn = _pymavlink(f"tcp:{endpoint.host}:{endpoint.port}", retries=0)
                    break
                except OSError as exc:
                    if time.monotonic() >= deadline:
                        raise LinkError(f"cannot connect to {endpoint.url}: {exc.strerror or exc}") from None
                    time.sleep(0.2)
            self.sock = self._conn.port
        if self.sock is not None:
            self.sock.setblocking(False)

    def fileno(self) -> int | None:
        if self.closed:
            return None
        if self.sock is not None:
            return self.sock.fileno()
        return self._listen.fileno() if self._listen is not None else None

    def _accept(self) -> bool:
        assert self._listen is not None
        try:
            sock, addr = self._listen.accept()
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return False
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock
        log.info("tcp client %s:%d connected on %s", addr[0], addr[1], self.endpoint.url)
        return True

    def read(self) -> tuple[bytes, Address | None] | None:
        if self.sock is None and (self._listen is None or not self._accept()):
            return None
        assert self.sock is not None
        try:
            data = self.sock.recv(MAX_CHUNK)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:
            self._disconnected(exc.strerror or str(exc))
            return None
        if not data:
            self._disconnected("closed by the peer")
            return None
        return data, None

    def _disconnected(self, why: str) -> None:
        if self._listen is not None:  # server: wait for the next client
            log.warning("tcp client on %s disconnected (%s)", self.endpoint.url, why)
            if self.sock is not None:
                self.sock.close()
            self.sock = None
            return None
        raise LinkError(f"{self.endpoint.url}: connection {why}")

    def write(self, data: bytes) -> bool:
        if self.sock is None:
            return False
        try:
            self.sock.sendall(data)
        except (BlockingIOError, InterruptedError):
            return False  # the kernel buffer is full: drop (like a saturated UART), never block
        except OSError:
            return False
        return True

    def close(self) -> None:
        if not self.closed:
            super().close()
            if self.sock is not None and self._listen is not None:
                self.sock.close()
            self._conn.close()


class SerialTransport(Transport):
    """A serial device (``/dev/ttyAMA0:921600``) through pyserial (pymavlink's ``mavserial``)."""

    is_stream = True

    def __init__(self, endpoint: Endpoint) -> None:
        super().__init__(endpoint)
        try:
            import serial  # noqa: F401  (pyserial: only serial links need it)
        except ModuleNotFoundError:
            raise LinkError(f"{endpoint.url}: serial links need pyserial (pip install pyserial)") from None
        try:
            self._conn = _pymavlink(endpoint.host, baud=endpoint.port)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {endpoint.host}: {getattr(exc, 'strerror', None) or exc}") from None
        self.port = self._conn.port

    def fileno(self) -> int | None:
        return None if self.closed else self._conn.fd

    def read(self) -> tuple[bytes, Address | None] | None:
        try:
            waiting = self.port.in_waiting
            data = self.port.read(max(1, min(waiting, MAX_CHUNK)))
        except OSError as exc:
            raise LinkError(f"{self.endpoint.host}: {exc}") from None
        except Exception as exc:  # pyserial's SerialException (device unplugged)
            raise LinkError(f"{self.endpoint.host}: {exc}") from None
        return (bytes(data), None) if data else None

    def write(self, data: bytes) -> bool:
        try:
            self.port.write(data)
        except Exception:  # SerialException / OSError: the lost timeout reports it
            return False
        return True

    def close(self) -> None:
        if not self.closed:
            super().close()
            self._conn.close()


def open_transport(endpoint: Endpoint, connect_timeout: float = 10.0) -> Transport:
    """The transport for ``endpoint``; :class:`LinkError` (one line) if it cannot be opened."""
    if endpoint.scheme in ("udpin", "udpout"):
        return UdpTransport(endpoint)
    if endpoint.scheme in ("tcp", "tcpin"):
        return TcpTransport(endpoint, connect_timeout)
    return SerialTransport(endpoint)
