"""`quadlink fly` over every kind of link (contract C3.1): UDP listening and sending first, TCP client
and server, and a pseudo-terminal "serial" cable — each a short lockstep flight against the real
``sim-vehicle`` process, to the end of the trajectory and through LAND to disarm; and quadlink's own
HEARTBEAT (C3.2) as a plain MAVLink listener sees it."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from test_fly_support import (
    SHORT,
    PtyCable,
    config,
    fly_quiet,
    free_tcp_port,
    needs,
    spawn_vehicle,
    tlog_messages,
)
from vehicle_proc import free_udp_port, stop_vehicle

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from quadlink import link  # noqa: E402


def test_quadlink_heartbeat_is_seen_by_a_listener():
    """``--connect udpout:`` to a plain pymavlink listener: quadlink announces itself with a 1 Hz
    HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, component 191) before any vehicle
    answered — how a udpout/tcp peer makes itself known."""
    port = free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
    conn = link.MavlinkConnection(link.parse_endpoint(f"udpout:127.0.0.1:{port}"))
    try:
        seen = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.6:
            conn.receive(0.05)  # the companion's heartbeat goes out from its receive loop
            m = listener.recv_match(type="HEARTBEAT", blocking=False)
            if m is not None:
                seen.append((time.monotonic() - t0, m))
        assert 2 <= len(seen) <= 4, [t for t, _ in seen]  # 1 Hz: at ~0, 1, 2 s
        m = seen[0][1]
        assert (m.type, m.autopilot) == (
            mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
            mavutil.mavlink.MAV_AUTOPILOT_INVALID,
        )
        assert m.get_srcComponent() == 191
        gaps = np.diff([t for t, _ in seen])
        assert np.all((gaps > 0.8) & (gaps < 1.4)), gaps
    finally:
        conn.close()
        listener.close()


def _fly_over(vehicle_out: str, connect: str, tmp_path, **kw):
    proc = spawn_vehicle("--lockstep", "--quiet", "--out", vehicle_out)
    try:
        res = fly_quiet(config(connect, tmp_path, **kw))
    finally:
        vehicle_out_text = stop_vehicle(proc)
    assert res.exit_code == 0, (res.message, vehicle_out_text[-2000:])
    assert res.outcome.status == "complete" and len(res.record) == round(SHORT["duration"] * 250)
    assert res.record.state[-1, 4] > 1.0  # it took off
    np.testing.assert_allclose(np.diff(res.record.t), 0.004, atol=1e-9)
    types = {m.get_type() for m in tlog_messages(tmp_path / "flight.tlog")}
    assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "SET_ACTUATOR_CONTROL_TARGET"} <= types
    return res, vehicle_out_text


#: vehicle --out, quadlink --connect (PORT is a free port): the vehicle listens and quadlink sends
#: first (udpout); the vehicle is a TCP server (tcp); quadlink is the TCP server (tcpin)
NETWORK_LINKS = {
    "udpout": ("udpin:127.0.0.1:PORT", "udpout:127.0.0.1:PORT", free_udp_port),
    "tcp": ("tcpin:127.0.0.1:PORT", "tcp:127.0.0.1:PORT", free_tcp_port),
    "tcpin": ("tcp:127.0.0.1:PORT", "tcpin:127.0.0.1:PORT", free_tcp_port),
}


@needs("out_forms")
@pytest.mark.parametrize("kind", list(NETWORK_LINKS))
def test_fly_over_udpout_tcp_and_tcpin(tmp_path, kind):
    vehicle_out, connect, free = NETWORK_LINKS[kind]
    port = str(free())
    _fly_over(vehicle_out.replace("PORT", port), connect.replace("PORT", port), tmp_path)


@needs("out_forms")
def test_fly_over_a_pseudo_terminal_serial_link(tmp_path):
    """Both ends open a serial device (the slaves of two pty pairs; the test relays the bytes), the
    streaming parser on both sides carries frames across reads."""
    pytest.importorskip("serial")
    cable = PtyCable()
    try:
        res, _ = _fly_over(f"serial:{cable.b}:115200", f"{cable.a}:115200", tmp_path)
    finally:
        cable.close()
    assert cable.bytes > 100_000 and res.bad_datagrams == 0


def test_serial_device_missing_is_one_line(tmp_path):
    pytest.importorskip("serial")
    res = fly_quiet(config("/dev/quadlink-no-such-tty:57600", tmp_path, timeout=1.0))
    assert res.exit_code == 1 and "cannot open /dev/quadlink-no-such-tty" in res.message
    assert "\n" not in res.message


def test_tcp_nobody_listening_is_one_line(tmp_path):
    res = fly_quiet(config(f"tcp:127.0.0.1:{free_tcp_port()}", tmp_path, timeout=0.5))
    assert res.exit_code == 1 and "cannot connect to tcp:127.0.0.1:" in res.message
