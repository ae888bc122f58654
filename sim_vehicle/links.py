"""The vehicle's transports: ``--out`` connection strings → links the server polls and writes.

Forms (contract C3.1; the same strings pymavlink / MAVProxy users know):

* ``udp:HOST:PORT`` / ``udpout:HOST:PORT`` / ``HOST:PORT`` — send telemetry there from the vehicle's
  main UDP socket (``--bind``, else an ephemeral port) and answer whoever writes to that socket;
* ``udpin:HOST:PORT`` — a UDP socket listening on HOST:PORT, answering every sender;
* ``tcpin:HOST:PORT`` — a TCP server; every accepted connection is a peer (at most
  :data:`MAX_TCP_CLIENTS`);
* ``tcp:HOST:PORT`` — a TCP client, reconnecting every second while the server is away;
* ``serial:DEVICE:BAUD`` / ``DEVICE:BAUD`` (DEVICE starting with ``/``, e.g. a UART or the slave
  side of a pseudo-terminal) — pyserial.

A link hands the server ``(address, bytes)`` pairs; the server keeps one pymavlink parser per peer
and never resets it (datagram links: one datagram holds whole frames; byte-stream links: frames
straddle reads and the parser carries them).  Sending never blocks: a stream peer that does not
drain its buffer beyond :data:`MAX_STREAM_BACKLOG` bytes loses the oldest output (counted), as a
UART-bound autopilot drops telemetry it cannot send.
"""

from __future__ import annotations

import errno
import logging
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

#: Largest UDP payload the vehicle batches messages into (fits a 1500-byte Ethernet MTU).
UDP_BATCH_BYTES = 1400
MAX_TCP_CLIENTS = 8
#: Bytes a stream peer may have queued before its oldest output is dropped.
MAX_STREAM_BACKLOG = 1 << 16
TCP_RECONNECT_S = 1.0


class LinkSpecError(ValueError):
    """A connection string that cannot be used (one user-facing line)."""


@dataclass(frozen=True)
class LinkSpec:
    """A parsed connection string: kind ∈ {udpout, udpin, tcpin, tcp, serial}; host/port for the
    network kinds (host resolved to an IPv4 address), device/baud for serial; text as given."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    text: str = ""

    @property
    def loopback(self) -> bool:
        return self.kind == "serial" or self.host.startswith("127.")


def _host_port(body: str, text: str) -> tuple[str, int]:
    host, sep, port_s = body.rpartition(":")
    if not sep or not host:
        raise LinkSpecError(f"expected HOST:PORT in {text!r}")
    try:
        port = int(port_s)
    except ValueError:
        raise LinkSpecError(f"bad port in {text!r}") from None
    if not 0 <= port <= 65535:
        raise LinkSpecError(f"port out of range in {text!r}")
    try:
        addr = socket.gethostbyname(host)
    except OSError:
        raise LinkSpecError(f"cannot resolve host {host!r} in {text!r}") from None
    return addr, port


def parse_link(text: str) -> LinkSpec:
    """A connection string → :class:`LinkSpec`; raises :class:`LinkSpecError`."""
    prefixes = {"udp:": "udpout", "udpout:": "udpout", "udpin:": "udpin", "tcpin:": "tcpin", "tcp:": "tcp"}
    for prefix, kind in prefixes.items():
        if text.startswith(prefix):
            host, port = _host_port(text[len(prefix) :], text)
            if kind in ("udpout", "tcp") and port == 0:
                raise LinkSpecError(f"{text!r}: a destination needs a port")
            return LinkSpec(kind, host, port, text=text)
    body = text[len("serial:") :] if text.startswith("serial:") else text
    if text.startswith("serial:") or body.startswith("/"):
        device, sep, baud_s = body.rpartition(":")
        if not sep or not device:
            raise LinkSpecError(f"expected serial:DEVICE:BAUD or /dev/X:BAUD, got {text!r}")
        try:
            baud = int(baud_s)
        except ValueError:
            raise LinkSpecError(f"bad baud rate in {text!r}") from None
        if baud <= 0:
            raise LinkSpecError(f"baud rate must be > 0 in {text!r}")
        return LinkSpec("serial", device=device, baud=baud, text=text)
    if ":" in text:
        host, port = _host_port(text, text)
        if port == 0:
            raise LinkSpecError(f"{text!r}: a destination needs a port")
        return LinkSpec("udpout", host, port, text=text)
    raise LinkSpecError(
        f"unknown connection {text!r}: use udp:/udpout:/udpin:/tcpin:/tcp:HOST:PORT or [serial:]DEVICE:BAUD"
    )


class Link:
    """Base class: ``fds()`` to select on, ``poll()`` → [(address, bytes)], ``send(address, data)``.

    ``datagram`` says whether one read is one datagram (whole frames) or a piece of a byte stream.
    ``static`` lists the addresses that get telemetry without having spoken (``--out`` targets,
    connected streams); ``on_connect``/``on_disconnect`` tell the server about stream peers.
    """

    datagram = True
    name = "link"

    def __init__(self) -> None:
        self.index = 0
        self.send_errors = 0
        self.dropped_bytes = 0
        self.on_connect: Callable[[Link, Any], None] | None = None
        self.on_disconnect: Callable[[Link, Any], None] | None = None

    def static(self) -> list[Any]:
        return []

    def fds(self) -> list[Any]:
        return []

    def poll(self, now: float) -> list[tuple[Any, bytes]]:
        return []

    def send(self, address: Any, data: bytes) -> None:
        raise NotImplementedError

    def flush(self) -> None:
        """Push queued stream output (non-blocking)."""

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return self.name


class UdpLink(Link):
    """One UDP socket: bound to ``bind`` (or an ephemeral port), sending to ``outputs`` too."""

    def __init__(
        self, bind: tuple[str, int], outputs: tuple[tuple[str, int], ...] = (), name: str = "udp"
    ) -> None:
        super().__init__()
        self.name = name
        self.outputs = outputs
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        try:
            self.sock.bind(bind)
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def static(self) -> list[Any]:
        return list(self.outputs)

    def fds(self) -> list[Any]:
        return [self.sock]

    def poll(self, now: float, limit: int = 256) -> list[tuple[Any, bytes]]:
        out = []
        recv = self.sock.recvfrom
        for _ in range(limit):
            try:
                data, addr = recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable of an earlier send
                self.send_errors += 1
                continue
            out.append((addr, data))
        return out

    def send(self, address: Any, data: bytes) -> None:
        try:
            self.sock.sendto(data, address)
        except OSError:
            self.send_errors += 1

    def close(self) -> None:
        self.sock.close()

    def describe(self) -> str:
        h, p = self.local_address
        outs = ", ".join(f"{a}:{b}" for a, b in self.outputs)
        return f"{self.name} {h}:{p}" + (f" -> {outs}" if outs else "")


class _Stream:
    """One byte-stream connection: a socket or a serial port, with a bounded output buffer."""

    def __init__(self, handle: Any, write: Callable[[bytes], int | None], read: Callable[[], bytes]) -> None:
        self.handle = handle
        self._write = write
        self._read = read
        self.out = bytearray()

    def queue(self, data: bytes) -> int:
        """Queue ``data``; returns the number of old bytes dropped to respect the backlog bound."""
        self.out += data
        over = len(self.out) - MAX_STREAM_BACKLOG
        if over > 0:
            del self.out[:over]
            return over
        return 0

    def flush(self) -> None:
        while self.out:
            n = self._write(bytes(self.out))
            if not n:
                return
            del self.out[:n]


class TcpServerLink(Link):
    """``tcpin:HOST:PORT``: accepts up to MAX_TCP_CLIENTS connections, each its own peer."""

    datagram = False

    def __init__(self, host: str, port: int) -> None:
        super().__init__()
        self.name = f"tcpin {host}:{port}"
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((host, port))
            self.server.listen(MAX_TCP_CLIENTS)
        except OSError:
            self.server.close()
            raise
        self.server.setblocking(False)
        self.clients: dict[Any, _Stream] = {}

    @property
    def local_address(self) -> tuple[str, int]:
        return self.server.getsockname()

    def fds(self) -> list[Any]:
        return [self.server, *(c.handle for c in self.clients.values())]

    def poll(self, now: float) -> list[tuple[Any, bytes]]:
        while True:
            try:
                conn, addr = self.server.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if len(self.clients) >= MAX_TCP_CLIENTS:
                conn.close()
                continue
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients[addr] = _Stream(conn, _nonblocking_send(conn), _nonblocking_recv(conn))
            log.info("tcp client %s:%d connected", *addr)
            if self.on_connect is not None:
                self.on_connect(self, addr)
        out = []
        for addr, c in list(self.clients.items()):
            try:
                data = c._read()
            except OSError:
                data = b""
            if data is None:
                continue
            if not data:
                self._drop(addr)
                continue
            out.append((addr, data))
        return out

    def _drop(self, addr: Any) -> None:
        c = self.clients.pop(addr, None)
        if c is not None:
            c.handle.close()
            log.info("tcp client %s:%d disconnected", *addr)
            if self.on_disconnect is not None:
                self.on_disconnect(self, addr)

    def static(self) -> list[Any]:
        return list(self.clients)

    def send(self, address: Any, data: bytes) -> None:
        c = self.clients.get(address)
        if c is not None:
            self.dropped_bytes += c.queue(data)

    def flush(self) -> None:
        for addr, c in list(self.clients.items()):
            try:
                c.flush()
            except OSError:
                self._drop(addr)

    def close(self) -> None:
        for addr in list(self.clients):
            self._drop(addr)
        self.server.close()


class TcpClientLink(Link):
    """``tcp:HOST:PORT``: connects (and reconnects every TCP_RECONNECT_S) to a TCP server."""

    datagram = False

    def __init__(self, host: str, port: int) -> None:
        super().__init__()
        self.name = f"tcp {host}:{port}"
        self.target = (host, port)
        self.conn: _Stream | None = None
        self._next_try = 0.0
        self._pending: socket.socket | None = None

    def _try_connect(self, now: float) -> None:
        if self._pending is None:
            if now < self._next_try:
                return
            self._next_try = now + TCP_RECONNECT_S
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setblocking(False)
            err = s.connect_ex(self.target)
            if err not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
                s.close()
                return
            self._pending = s
        s = self._pending
        err = s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if err != 0:
            s.close()
            self._pending = None
            return
        try:
            s.getpeername()
        except OSError:
            if now >= self._next_try:  # still not connected after a retry period
                s.close()
                self._pending = None
            return
        self._pending = None
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = _Stream(s, _nonblocking_send(s), _nonblocking_recv(s))
        log.info("connected to tcp %s:%d", *self.target)
        if self.on_connect is not None:
            self.on_connect(self, self.target)

    def fds(self) -> list[Any]:
        return [self.conn.handle] if self.conn is not None else []

    def static(self) -> list[Any]:
        return [self.target] if self.conn is not None else []

    def poll(self, now: float) -> list[tuple[Any, bytes]]:
        if self.conn is None:
            self._try_connect(now)
            return []
        try:
            data = self.conn._read()
        except OSError:
            data = b""
        if data is None:
            return []
        if not data:
            self._disconnect()
            return []
        return [(self.target, data)]

    def _disconnect(self) -> None:
        if self.conn is not None:
            self.conn.handle.close()
            self.conn = None
            log.info("tcp %s:%d disconnected; reconnecting", *self.target)
            if self.on_disconnect is not None:
                self.on_disconnect(self, self.target)

    def send(self, address: Any, data: bytes) -> None:
        if self.conn is not None:
            self.dropped_bytes += self.conn.queue(data)

    def flush(self) -> None:
        if self.conn is not None:
            try:
                self.conn.flush()
            except OSError:
                self._disconnect()

    def close(self) -> None:
        self._disconnect()
        if self._pending is not None:
            self._pending.close()


class SerialLink(Link):
    """``serial:DEVICE:BAUD``: a UART (or a pseudo-terminal) through pyserial, one peer."""

    datagram = False

    def __init__(self, device: str, baud: int) -> None:
        super().__init__()
        import serial  # pyserial, a flight-side dependency

        self.name = f"serial {device}:{baud}"
        try:
            self.port = serial.Serial(device, baud, timeout=0, write_timeout=0, exclusive=False)
        except (serial.SerialException, ValueError) as exc:
            raise OSError(f"cannot open {device}: {exc}") from None
        self._serial_exc = serial.SerialException
        self.address = device
        self.stream = _Stream(self.port, self._write, self._read)

    def _write(self, data: bytes) -> int:
        try:
            return int(self.port.write(data) or 0)
        except self._serial_exc:
            return 0

    def _read(self) -> bytes | None:
        n = self.port.in_waiting
        return self.port.read(n) if n else None

    def static(self) -> list[Any]:
        return [self.address]

    def fds(self) -> list[Any]:
        return [self.port.fileno()]

    def poll(self, now: float) -> list[tuple[Any, bytes]]:
        try:
            data = self._read()
        except (OSError, self._serial_exc):
            return []
        return [(self.address, data)] if data else []

    def send(self, address: Any, data: bytes) -> None:
        self.dropped_bytes += self.stream.queue(data)

    def flush(self) -> None:
        try:
            self.stream.flush()
        except (OSError, self._serial_exc):
            self.send_errors += 1

    def close(self) -> None:
        self.port.close()


def _nonblocking_send(sock: socket.socket) -> Callable[[bytes], int | None]:
    def write(data: bytes) -> int:
        try:
            return sock.send(data)
        except (BlockingIOError, InterruptedError):
            return 0

    return write


def _nonblocking_recv(sock: socket.socket) -> Callable[[], bytes | None]:
    def read() -> bytes | None:
        try:
            return sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return None
        except (ConnectionResetError, ConnectionAbortedError):
            return b""

    return read


def open_links(specs: list[LinkSpec], bind: tuple[str, int] | None) -> list[Link]:
    """Open every link: the ``udpout`` targets share the main UDP socket (bound to ``bind``, else an
    ephemeral port on 127.0.0.1 when every target is loopback, on 0.0.0.0 otherwise), each other
    spec gets its own.  Raises OSError (closing what was opened)."""
    links: list[Link] = []
    try:
        outs = tuple((s.host, s.port) for s in specs if s.kind == "udpout")
        if outs or bind is not None:
            local = bind or ("127.0.0.1" if all(h.startswith("127.") for h, _ in outs) else "0.0.0.0", 0)
            links.append(UdpLink(local, outs, name="udp"))
        for s in specs:
            if s.kind == "udpin":
                links.append(UdpLink((s.host, s.port), name="udpin"))
            elif s.kind == "tcpin":
                links.append(TcpServerLink(s.host, s.port))
            elif s.kind == "tcp":
                links.append(TcpClientLink(s.host, s.port))
            elif s.kind == "serial":
                links.append(SerialLink(s.device, s.baud))
    except OSError:
        for link in links:
            link.close()
        raise
    for i, link in enumerate(links):
        link.index = i
    return links
