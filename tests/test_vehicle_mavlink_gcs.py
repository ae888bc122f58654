"""Opt-in: standard ground-station software against the vehicle (MAVProxy, MAVSDK native binding).

Neither is a project dependency, so these run only with ``QUADLINK_GCS_TESTS=1`` and the tools
installed (``pip install MAVProxy mavsdk``); docs/vehicle.md reports what they showed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest
from vehicle_proc import free_udp_port, start_vehicle, stop_vehicle

pytestmark = pytest.mark.skipif(
    os.environ.get("QUADLINK_GCS_TESTS") != "1", reason="set QUADLINK_GCS_TESTS=1"
)


def test_mavproxy_arms_and_shows_attitude_and_position(tmp_path):
    exe = shutil.which("mavproxy.py")
    if exe is None:
        pytest.skip("MAVProxy not installed")
    proc, port = start_vehicle()
    try:
        mp = subprocess.Popen(
            [sys.executable, exe, f"--master=udpin:127.0.0.1:{port}"],
            cwd=tmp_path,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        time.sleep(6.0)  # connect, download parameters
        for cmd in (
            "arm throttle",
            "status ATTITUDE",
            "status LOCAL_POSITION_NED",
            "status GLOBAL_POSITION_INT",
        ):
            mp.stdin.write(cmd + "\n")
            mp.stdin.flush()
            time.sleep(1.5)
        out, _ = mp.communicate("exit\n", timeout=20)
    finally:
        vehicle_out = stop_vehicle(proc)
    assert "Detected vehicle 1:1" in out
    assert "COMPONENT_ARM_DISARM: ACCEPTED" in out and "ARMED" in out
    assert "ATTITUDE {time_boot_ms" in out and "LOCAL_POSITION_NED {time_boot_ms" in out
    assert "Armed" in vehicle_out


def test_mavsdk_connects_reads_telemetry_and_arms():
    mavsdk = pytest.importorskip("mavsdk")
    if not hasattr(mavsdk, "Mavsdk"):
        pytest.skip("needs the native MAVSDK binding (mavsdk >= 4)")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    port = free_udp_port()
    proc, _ = start_vehicle(port=port)
    try:
        m = mavsdk.Mavsdk(
            mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        )
        m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = m.first_autopilot(20.0)
        assert system is not None and system.is_connected()
        tel, act = Telemetry(system), Action(system)
        time.sleep(2.0)
        att, pos = tel.attitude_euler(), tel.position()
        assert abs(att.roll_deg) < 1e-3 and abs(pos.latitude_deg - 47.397742) < 1e-6
        act.arm()
        time.sleep(1.0)
        assert tel.armed()
        act.disarm()
    finally:
        stop_vehicle(proc)
