"""Connection strings (``--connect URL``), the forms pymavlink, MAVProxy and MAVSDK users know.

=====================  ==========================================================================
``udpin:HOST:PORT``    listen on UDP HOST:PORT; answer the address the vehicle sends from
``udpout:HOST:PORT``   send to HOST:PORT first (quadlink's HEARTBEAT announces it), then talk
``tcp:HOST:PORT``      connect to a TCP server (SITL, mavlink-router's TCP server)
``tcpin:HOST:PORT``    accept one TCP client on HOST:PORT
``/dev/X:BAUD``        serial device at BAUD (also ``serial:/dev/X:BAUD``); needs pyserial
=====================  ==========================================================================

``--udp PORT`` is the short form of ``udpin:0.0.0.0:PORT``; without any option quadlink listens on
:data:`DEFAULT_URL` (loopback only).  Pure parsing, no I/O: :func:`parse_endpoint` gives a frozen
:class:`Endpoint` or raises :class:`~quadlink.link.errors.EndpointError` with one line.
"""

from __future__ import annotations

from dataclasses import dataclass

from quadlink.link.errors import EndpointError

#: What ``quadlink fly`` listens on when given neither ``--connect`` nor ``--udp``.
DEFAULT_URL = "udpin:127.0.0.1:14550"
#: Schemes with a HOST:PORT body.
NETWORK_SCHEMES = ("udpin", "udpout", "tcp", "tcpin")
#: Serial rates accepted (POSIX termios rates up to 4 Mbit/s; MAVLink links use 57600 .. 3000000).
BAUD_RATES = (
    9600,
    19200,
    38400,
    57600,
    115200,
    230400,
    460800,
    500000,
    576000,
    921600,
    1000000,
    1152000,
    1500000,
    2000000,
    2500000,
    3000000,
    3500000,
    4000000,
)
_WILDCARDS = ("0.0.0.0", "", "::", "*")


@dataclass(frozen=True)
class Endpoint:
    """One link end: ``scheme`` (udpin | udpout | tcp | tcpin | serial), ``host`` (the device path
    for serial), ``port`` (the baud rate for serial)."""

    scheme: str
    host: str
    port: int

    def __post_init__(self) -> None:
        if self.scheme not in (*NETWORK_SCHEMES, "serial"):
            raise EndpointError(f"unknown link scheme {self.scheme!r}")
        if self.scheme == "serial":
            if not self.host:
                raise EndpointError("serial link needs a device, e.g. /dev/ttyAMA0:921600")
            if self.port not in BAUD_RATES:
                raise EndpointError(f"unsupported baud rate {self.port} for {self.host}")
        elif not 0 < self.port < 65536:
            raise EndpointError(f"port must be in 1..65535, got {self.port}")

    @property
    def url(self) -> str:
        """The canonical connection string (``serial:`` prefix for serial devices)."""
        return f"{self.scheme}:{self.host}:{self.port}"

    @property
    def is_stream(self) -> bool:
        """A byte stream (TCP, serial): messages may straddle reads; UDP datagrams hold whole ones."""
        return self.scheme in ("tcp", "tcpin", "serial")

    @property
    def listens(self) -> bool:
        """Waits for the vehicle to reach it (udpin, tcpin)."""
        return self.scheme in ("udpin", "tcpin")

    @property
    def all_interfaces(self) -> bool:
        """Listens on every network interface (reachable from other machines)."""
        return self.listens and self.host in _WILDCARDS

    def __str__(self) -> str:
        return self.url


def _host_port(body: str, text: str) -> tuple[str, int]:
    host, sep, port_s = body.rpartition(":")
    if not sep or not host:
        raise EndpointError(f"expected HOST:PORT in {text!r}")
    try:
        port = int(port_s)
    except ValueError:
        raise EndpointError(f"bad port {port_s!r} in {text!r}") from None
    if not 0 < port < 65536:
        raise EndpointError(f"port must be in 1..65535 in {text!r}")
    return host.strip("[]"), port


def parse_endpoint(text: str) -> Endpoint:
    """``udpin:HOST:PORT`` | ``udpout:HOST:PORT`` | ``tcp:HOST:PORT`` | ``tcpin:HOST:PORT`` |
    ``[serial:]/dev/X:BAUD`` → :class:`Endpoint`; anything else → EndpointError (one line)."""
    text = text.strip()
    scheme, sep, body = text.partition(":")
    if sep and scheme in NETWORK_SCHEMES:
        host, port = _host_port(body, text)
        return Endpoint(scheme, host, port)
    if sep and scheme == "udp":
        raise EndpointError(f"say udpin: (listen) or udpout: (send first) instead of udp: in {text!r}")
    if not (sep and scheme == "serial"):
        if not text.startswith("/"):
            raise EndpointError(
                f"unknown connection string {text!r}; use udpin:HOST:PORT, udpout:HOST:PORT, "
                "tcp:HOST:PORT, tcpin:HOST:PORT or /dev/DEVICE:BAUD"
            )
        body = text
    device, sep, baud_s = body.rpartition(":")
    if not sep or not device:
        raise EndpointError(f"serial link needs DEVICE:BAUD, e.g. /dev/ttyAMA0:921600, got {text!r}")
    try:
        baud = int(baud_s)
    except ValueError:
        raise EndpointError(f"bad baud rate {baud_s!r} in {text!r}") from None
    return Endpoint("serial", device, baud)


def udp_listen(port: int) -> Endpoint:
    """``--udp PORT``: listen on every interface (``udpin:0.0.0.0:PORT``)."""
    return Endpoint("udpin", "0.0.0.0", int(port))
