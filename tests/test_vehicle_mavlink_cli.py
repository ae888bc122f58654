"""The ``sim-vehicle`` command line: user mistakes give one line and a non-zero exit (no traceback),
signals end it cleanly, several outputs, ``--sysid``, and the seeded link impairment."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from vehicle_proc import REPO, Link, exit_counters, free_udp_port, start_vehicle, stop_vehicle

M = mavutil.mavlink


def run_cli(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, "-m", "sim_vehicle", *args], capture_output=True, text=True, timeout=timeout, env=env
    )


@pytest.mark.parametrize(
    ("args", "content", "needle"),
    [
        (["--vehicle", "/nonexistent/quad.toml"], None, "not found"),
        (["--vehicle", "{file}"], "this is = = not toml", "not valid TOML"),
        (["--vehicle", "{file}"], "[airframe]\nmass = -1.0\n", "mass"),
        (["--vehicle", "{file}"], "[airframe]\nmasss = 1.0\n", "unknown key"),
        (["--vehicle", "{file}"], "[vehicle]\nmass = 1.0\n", "[airframe]"),
        (["--dt", "0.5"], None, "dt"),
    ],
)
def test_bad_configuration_is_one_line(tmp_path, args, content, needle):
    f = tmp_path / "quad.toml"
    if content is not None:
        f.write_text(content)
    r = run_cli(*[a.replace("{file}", str(f)) for a in args], "--duration", "0.1")
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("sim-vehicle: error:"), r.stderr
    assert "Traceback" not in r.stderr + r.stdout


@pytest.mark.parametrize(
    "args",
    [
        ["--speedup", "-1"],
        ["--loss", "1.5"],
        ["--sysid", "300"],
        ["--out", "udp:nohost.invalid:1"],
        ["--home", "1,2"],
        ["--latency", "nan"],
        ["--bogus"],
    ],
)
def test_bad_flags(args):
    r = run_cli(*args)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "error:" in r.stderr.splitlines()[-1]


def test_duration_exits_by_itself():
    t0 = time.monotonic()
    r = run_cli("--out", f"udp:127.0.0.1:{free_udp_port()}", "--lockstep", "--duration", "0.5", "--quiet")
    assert r.returncode == 0 and r.stderr == "" and time.monotonic() - t0 < 20
    assert exit_counters(r.stdout)["rejected_total"] == 0 and len(r.stdout.splitlines()) == 1


def test_sigterm_exits_cleanly_with_counters():
    port = free_udp_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    link = Link(port)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--out", f"udp:127.0.0.1:{port}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        link.wait_ready()
        proc.terminate()
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        link.close()
    assert proc.returncode == 0 and "Traceback" not in err
    assert "SYSTEM_TIME" not in exit_counters(out)["received"]


def test_two_outputs_both_get_telemetry_and_may_command(vehicle):
    gcs_port = free_udp_port()
    gcs = Link(gcs_port, sysid=255)
    try:
        _proc, link = vehicle("--out", f"udp:127.0.0.1:{gcs_port}", "--speedup", "2")
        assert gcs.recv("HEARTBEAT", timeout=5.0) is not None
        assert gcs.recv("ATTITUDE") is not None
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = gcs.recv("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack.result == M.MAV_RESULT_ACCEPTED and ack.target_system == 255
        armed = link.recv("HEARTBEAT", timeout=3.0, cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert armed is not None  # the other output sees the state change
    finally:
        gcs.close()


def test_latency_and_loss_impairment(vehicle):
    _proc, link = vehicle("--latency", "150", "--loss", "0.5", "--seed", "3")
    rtts = []
    for _ in range(24):  # some commands or acks are lost (p = 0.25 that a round trip survives)
        t0 = time.monotonic()
        ack = link.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION), timeout=0.45)
        if ack is not None:
            rtts.append(time.monotonic() - t0)
            if len(rtts) >= 2:
                break
    assert rtts and min(rtts) >= 0.29, rtts  # 150 ms each way
    link.drain()
    time.sleep(0.5)
    n = sum(1 for _t, m in link.drain() if m.get_type() == "ATTITUDE")
    assert 30 <= n <= 70, n  # 200 Hz with half of the datagrams dropped


def test_sysid_addresses_the_vehicle():
    """``--sysid 2``: every message comes from system 2; commands and setpoints for system 1 are
    rejected (counted as other_sysid, no ACK), those for system 2 (or 0, broadcast) are accepted."""
    proc, port = start_vehicle("--sysid", "2", "--speedup", "2")
    link = Link(port, sysid=2)
    try:
        hb = link.wait_ready()
        assert hb.get_srcSystem() == 2 and hb.get_srcComponent() == 1
        assert link.recv("ATTITUDE").get_srcSystem() == 2
        arm = M.MAV_CMD_COMPONENT_ARM_DISARM
        for _ in range(3):  # addressed to system 1: ignored, no ACK
            link.mav.command_long_send(1, 1, arm, 0, 1, 0, 0, 0, 0, 0, 0)
            link.mav.set_actuator_control_target_send(0, 0, 1, 1, [0, 0, 0, 0.9, 0, 0, 0, 0])
        assert link.recv("COMMAND_ACK", timeout=0.7) is None
        hb = link.recv("HEARTBEAT", timeout=2.0)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        ack = link.arm()  # addressed to system 2
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and ack.get_srcSystem() == 2
        assert link.recv("HEARTBEAT", timeout=2.0, cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        link.mav.command_long_send(0, 0, arm, 0, 0, 0, 0, 0, 0, 0, 0)  # broadcast disarm (on the ground)
        ack = link.recv("COMMAND_ACK", cond=lambda m: m.command == arm)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        counters = exit_counters(stop_vehicle(proc))
    finally:
        stop_vehicle(proc)
        link.close()
    assert counters["rejected"].get("other_sysid", 0) == 6, counters["rejected"]
    assert counters["received"].get("COMMAND_LONG", 0) == 5, counters["received"]
