"""The companion's MAVLink link layer, split as PX4 splits a driver: small library modules with one
job each, wrapped by one messaging module.

* :mod:`~quadlink.link.endpoint`   connection strings (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``, serial)
* :mod:`~quadlink.link.transport`  the byte transports, opened with pymavlink's connection classes
* :mod:`~quadlink.link.codec`      framing, CRC, signing (with the stream-timestamp fix), selective decode
* :mod:`~quadlink.link.tlog`       the ``.tlog`` of every frame in and out
* :mod:`~quadlink.link.connection` the messaging module: vehicle identification and pinning, dispatch,
  the companion's 1 Hz HEARTBEAT
* :mod:`~quadlink.link.services`   commands, parameters, message intervals, requests
* :mod:`~quadlink.link.monitor`    the vehicle's clock guard and state watch (the flight's outcome)
* :mod:`~quadlink.link.setpoints`  model-frame commands → setpoint fields
* :mod:`~quadlink.link.port`       the plant port of :func:`quadlink.loop.run`
* :mod:`~quadlink.link.anchor`, :mod:`~quadlink.link.envelope`  where the trajectory is flown, and the
  abort envelope around it

The autopilot families (sim-vehicle, PX4, ArduPilot) are :mod:`quadlink.profiles`; the flight
sequence and its gates are :mod:`quadlink.fly`.
"""

from __future__ import annotations

from quadlink.link.anchor import Anchor
from quadlink.link.codec import Codec, Frame, signing_key_bytes
from quadlink.link.connection import COMPANION_COMPID, MavlinkConnection, VehicleInfo
from quadlink.link.endpoint import DEFAULT_URL, Endpoint, parse_endpoint, udp_listen
from quadlink.link.envelope import Envelope
from quadlink.link.errors import (
    CommandFailedError,
    EndpointError,
    LinkError,
    NoHeartbeatError,
    VehicleLostError,
)
from quadlink.link.monitor import TimeGuard, VehicleMonitor
from quadlink.link.port import MavlinkPort
from quadlink.link.services import Services, enum_name
from quadlink.link.setpoints import (
    ATTITUDE_IGNORE_RATES,
    ActuatorScales,
    actuator_controls,
    attitude_setpoint,
)
from quadlink.link.tlog import TlogWriter

__all__ = [
    "ATTITUDE_IGNORE_RATES",
    "COMPANION_COMPID",
    "DEFAULT_URL",
    "ActuatorScales",
    "Anchor",
    "Codec",
    "CommandFailedError",
    "Endpoint",
    "EndpointError",
    "Envelope",
    "Frame",
    "LinkError",
    "MavlinkConnection",
    "MavlinkPort",
    "NoHeartbeatError",
    "Services",
    "TimeGuard",
    "TlogWriter",
    "VehicleInfo",
    "VehicleLostError",
    "VehicleMonitor",
    "actuator_controls",
    "attitude_setpoint",
    "enum_name",
    "parse_endpoint",
    "signing_key_bytes",
    "udp_listen",
]
