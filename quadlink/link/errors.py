"""The link layer's exceptions: every one carries a one-line, user-facing message."""

from __future__ import annotations


class LinkError(RuntimeError):
    """A link failure with a one-line, user-facing message."""


class EndpointError(LinkError, ValueError):
    """A connection string that cannot be used (bad form, unknown scheme, bad port or baud)."""


class NoHeartbeatError(LinkError):
    """No HEARTBEAT from a vehicle within the timeout."""


class VehicleLostError(LinkError):
    """Telemetry stopped (no fresh ATTITUDE + LOCAL_POSITION_NED within the lost timeout)."""


class CommandFailedError(LinkError):
    """A COMMAND_LONG was rejected or never acknowledged, or a parameter could not be read."""
