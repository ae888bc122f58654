"""The flight's outcome is the truth: each adversarial scenario a PX4 / ArduPilot user would worry
about, against the real ``sim-vehicle`` process and, where signals are involved, the real
``quadlink fly`` / ``quadlink demo`` processes.

What a user expects, and what is asserted:

* a stranger force-disarms the vehicle in flight (and re-arms it): the flight failed (exit 1), never
  "complete";
* a stranger changes a parameter the flight relies on (SIM_U1_MAX): either the vehicle refuses it
  (locked while armed) and the flight completes, or it takes it and the flight failed, naming it;
* another peer switches the vehicle to OFFBOARD during quadlink's LAND: either refused by the vehicle
  (not the stream owner) and the landing completes, or quadlink notices, re-commands LAND, fails the
  flight — and the vehicle lands without a crash either way;
* a 0.3 s stall of the quadlink process in actuator mode (SIGSTOP/SIGCONT) does not flip the vehicle;
* SIGTERM to ``quadlink fly`` (systemd, docker, ``timeout``): LAND, exit 143, a readable flight.npz,
  metrics.json with the outcome, a complete .tlog; a second Ctrl-C while stopping loses nothing;
* SIGTERM to ``quadlink demo`` stops its vehicle child; so does SIGKILL of the demo;
* a spoofed far-future ATTITUDE, a NaN ATTITUDE, a wrongly-signed datagram with a future signing
  timestamp: counted, dropped, the flight completes;
* lockstep through 1 % datagram loss both ways completes, one step per setpoint;
* another peer's setpoints and message intervals do not change the controller's loop.
"""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from test_fly_link import FakeVehicle
from test_fly_support import (
    ENV,
    REPO,
    Watcher,
    alive,
    children_of,
    config,
    fly_quiet,
    kill_quietly,
    needs,
    outcome,
    quadlink_fly,
    send_signal_when,
    spawn_vehicle,
    vehicle,
    wait_for,
)
from vehicle_proc import free_udp_port, stop_vehicle

from quadlink import link

ARM, SET_MODE = 400, 176  # MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE
SIM_OFFBOARD, SIM_LAND = 1, 3


def _at_height(w: Watcher, z: float, timeout: float = 90.0) -> None:
    w.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and -m.z > z, timeout, f"the vehicle at {z} m")


def _in_background(fn) -> threading.Thread:
    errors: list = []

    def run():
        try:
            fn()
        except Exception as exc:  # surfaced by the test through .errors
            errors.append(exc)

    th = threading.Thread(target=run, daemon=True)
    th.errors = errors  # type: ignore[attr-defined]
    th.start()
    return th


def test_stranger_force_disarm_is_a_failed_flight(tmp_path):
    with vehicle("--lockstep", outs=2) as v:
        w = Watcher(v.ports[1])

        def stranger():
            _at_height(w, 1.0)
            w.link.mav.command_long_send(1, 1, ARM, 0, 0, 21196, 0, 0, 0, 0, 0)  # forced disarm
            time.sleep(0.3)
            w.link.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)  # and arm again

        th = _in_background(stranger)
        try:
            res = fly_quiet(config(v.url, tmp_path, duration=6.0))
        finally:
            th.join(10)
            w.close()
    assert not th.errors, th.errors
    assert res.exit_code == 1, res.message
    assert "vehicle disarmed in flight" in res.message and "flight complete" not in res.message
    assert outcome(tmp_path)["status"] == "failed"
    assert "Disarmed" in v.output


def test_in_flight_change_of_a_parameter_the_flight_read(tmp_path):
    """PARAM_SET SIM_U1_MAX 0.001 from a stranger at 1 m (it would cut the motors)."""
    with vehicle("--lockstep", outs=2) as v:
        w = Watcher(v.ports[1])

        def stranger():
            _at_height(w, 1.0)
            w.link.mav.param_set_send(1, 1, b"SIM_U1_MAX", 0.001, 9)

        th = _in_background(stranger)
        try:
            res = fly_quiet(config(v.url, tmp_path, duration=6.0))
            echoes = [m.param_value for m in w.messages("PARAM_VALUE") if m.param_id == "SIM_U1_MAX"]
        finally:
            th.join(10)
            w.close()
    assert not th.errors, th.errors
    took_it = any(abs(x - 0.001) < 1e-6 for x in echoes)
    if took_it:  # the vehicle accepted the change: the flight must say so and end
        assert res.exit_code == 1 and "parameter SIM_U1_MAX changed by someone else" in res.message
        assert outcome(tmp_path)["status"] == "failed"
    else:  # locked while armed (PARAM_VALUE echoes the unchanged value): nothing happened
        assert res.exit_code == 0, res.message
        assert echoes and outcome(tmp_path)["status"] == "complete"


def test_another_peer_switching_to_offboard_during_land(tmp_path):
    with vehicle("--lockstep", outs=2) as v:
        w = Watcher(v.ports[1])

        def stranger():
            w.wait(
                lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == SIM_LAND and m.base_mode & 128,
                120,
                "LAND",
            )
            for _ in range(10):
                w.link.mav.command_long_send(1, 1, SET_MODE, 0, 1, SIM_OFFBOARD, 0, 0, 0, 0, 0)
                time.sleep(0.05)

        th = _in_background(stranger)
        try:
            res = fly_quiet(config(v.url, tmp_path, duration=4.0))
            time.sleep(0.5)
            descent = [m.vz for m in w.messages("LOCAL_POSITION_NED")]
            acks = [m.result for m in w.messages("COMMAND_ACK") if m.command == SET_MODE]
        finally:
            th.join(10)
            w.close()
    assert not th.errors, th.errors
    accepted = 0 in acks  # MAV_RESULT_ACCEPTED
    if accepted:
        assert res.exit_code == 1 and "left LAND" in res.message, res.message
    else:
        assert res.exit_code == 0, res.message
    assert "Crash" not in v.output and "Landed: disarmed" in v.output
    assert max(descent) < 1.5  # NED vz: never fell (the keep-alive is level attitude at hover thrust)


@needs("safety")
def test_a_0_3_s_controller_stall_in_actuator_mode_does_not_flip_the_vehicle(tmp_path):
    """Real time, actuator output, the 1 m step at 8 s: the quadlink process is stopped for 0.3 s
    during the step (SIGSTOP / SIGCONT).  The vehicle holds level at hover thrust once the actuator
    setpoints are stale; the flight continues and lands."""
    with vehicle(outs=2) as v:
        w = Watcher(v.ports[1])
        fl = quadlink_fly(
            "--connect", v.url, "--traj", "step", "--duration", "11", "--log", str(tmp_path),
            "--no-plots", "--quiet", "--timeout", "60",
        )  # fmt: skip
        try:
            w.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.x > 0.2, 90, "the step")
            fl.send_signal(signal.SIGSTOP)
            time.sleep(0.3)
            fl.send_signal(signal.SIGCONT)
            out, err = fl.communicate(timeout=120)
        finally:
            if fl.poll() is None:
                fl.kill()
            tilt = w.max_tilt()
            w.close()
    assert tilt < 0.5, f"max tilt {tilt:.2f} rad"
    assert fl.returncode == 0, err
    assert outcome(tmp_path)["status"] == "complete"


def _tlog_is_whole(path) -> int:
    """Every byte of the .tlog is a stamp + a complete MAVLink frame; returns the frame count."""
    data = path.read_bytes()
    i = n = 0
    while i < len(data):
        assert len(data) - i >= 8 + 3, f"truncated record at {i}"
        magic, length, flags = data[i + 8], data[i + 9], data[i + 10]
        assert magic in (0xFD, 0xFE), f"bad frame start at {i}"
        size = (12 + length + (13 if flags & 1 else 0)) if magic == 0xFD else 8 + length
        assert len(data) - i >= 8 + size, f"truncated frame at {i}"
        struct.unpack(">Q", data[i : i + 8])
        i += 8 + size
        n += 1
    return n


def _flight_proc(v, tmp_path, *extra):
    return quadlink_fly(
        "--connect", v.url, "--lockstep", "--traj", "hover", "--duration", "30", "--log", str(tmp_path),
        "--no-plots", "--timeout", "60", *extra,
    )  # fmt: skip


def test_sigterm_lands_and_keeps_npz_metrics_and_a_whole_tlog(tmp_path):
    with vehicle("--lockstep") as v:
        fl = _flight_proc(v, tmp_path)
        try:
            send_signal_when(fl, tmp_path / "flight.tlog", 300_000, signal.SIGTERM)
            out, err = fl.communicate(timeout=60)
        finally:
            if fl.poll() is None:
                fl.kill()
    assert fl.returncode == 143, err
    assert "interrupted: vehicle switched to LAND" in err and "Traceback" not in err
    assert "Mode LAND" in v.output
    rec = np.load(tmp_path / "flight.npz")
    assert len(rec["t"]) > 100
    assert outcome(tmp_path) == {"status": "terminated", "cause": "interrupted (SIGTERM)", "exit_code": 143}
    assert _tlog_is_whole(tmp_path / "flight.tlog") > 1000


def test_a_second_ctrl_c_while_stopping_loses_nothing(tmp_path):
    with vehicle("--lockstep") as v:
        fl = _flight_proc(v, tmp_path)
        try:
            send_signal_when(fl, tmp_path / "flight.tlog", 300_000, signal.SIGINT)
            time.sleep(0.005)
            fl.send_signal(signal.SIGINT)
            out, err = fl.communicate(timeout=60)
        finally:
            if fl.poll() is None:
                fl.kill()
    assert fl.returncode == 130, err
    assert "interrupted: vehicle switched to LAND" in err and "Traceback" not in err
    assert "Mode LAND" in v.output
    assert len(np.load(tmp_path / "flight.npz")["t"]) > 100
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["outcome"]["status"] == "interrupted"
    assert doc["meta"]["link_stats"]["signals_ignored_while_stopping"] == 1  # the second one
    _tlog_is_whole(tmp_path / "flight.tlog")


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_the_demo_vehicle_child_always_stops(tmp_path, how):
    cmd = [sys.executable, "-m", "quadlink", "demo", "--duration", "60", "--log", str(tmp_path), "--no-plots"]
    demo = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)
    kids: list[int] = []
    try:
        wait_for(
            lambda: (
                (tmp_path / "flight.tlog").exists() and (tmp_path / "flight.tlog").stat().st_size > 100_000
            ),
            120,
            "the demo flight",
        )
        kids = children_of(demo.pid)
        assert kids, "no vehicle child"
        demo.send_signal(getattr(signal, how))
        demo.communicate(timeout=60)
        wait_for(lambda: not any(alive(k) for k in kids), 20, "the vehicle child to exit")
    finally:
        if demo.poll() is None:
            demo.kill()
        for k in kids:
            kill_quietly(k)
    if how == "SIGTERM":
        assert demo.returncode == 143
        assert outcome(tmp_path)["status"] == "terminated"


def test_spoofed_future_stamp_and_nan_attitude_do_not_end_the_flight(tmp_path):
    """Real time: someone else on the link sends an ATTITUDE claiming the vehicle's identity with
    time_boot_ms = 0xFFFFFFF0, and a NaN ATTITUDE.  Both are dropped (the vehicle's address is
    pinned); the flight completes its full length."""
    with vehicle() as v:
        port = int(v.url.rsplit(":", 1)[1])

        def attacker():
            tlog = tmp_path / "flight.tlog"
            wait_for(lambda: tlog.exists() and tlog.stat().st_size > 50_000, 90, "the flight")
            a = FakeVehicle(port)  # sysid 1, compid 1: the vehicle's identity, another address
            try:
                for _ in range(40):
                    a.send(a.mav.attitude_encode(0xFFFFFFF0, 0.5, 0.5, 0.5, 0, 0, 0))
                    a.send(a.mav.attitude_encode(5000, *([float("nan")] * 6)))
                    time.sleep(0.05)
            finally:
                a.close()

        th = _in_background(attacker)
        try:
            res = fly_quiet(config(v.url, tmp_path, lockstep=False, duration=4.0))
        finally:
            th.join(10)
    assert res.exit_code == 0, res.message
    assert res.record.t[-1] > 3.9
    stats = res.record.meta["link_stats"]
    assert stats["impostor_frames"] >= 40, stats


def test_a_wrongly_signed_datagram_with_a_future_timestamp_changes_nothing(tmp_path):
    key = "quadlink outcome test"
    with vehicle("--lockstep", "--signing-key", key, outs=2) as v:
        w = Watcher(v.ports[1])
        port = int(v.url.rsplit(":", 1)[1])

        def forger():
            _at_height(w, 0.5)
            f = FakeVehicle(port, key=link.signing_key_bytes("not the key"))
            f.mav.signing.timestamp += 10**10  # a day ahead
            try:
                frames = [f.heartbeat(), *f.state(10**6, np.zeros(12))]
                f.send(*frames)
                veh_addr = w.link.vehicle_address
                if veh_addr is not None:
                    f.sock.sendto(b"".join(m.pack(f.mav) for m in frames), veh_addr)
            finally:
                f.close()

        th = _in_background(forger)
        try:
            res = fly_quiet(config(v.url, tmp_path, duration=4.0, signing_key=key))
        finally:
            th.join(10)
            w.close()
    assert not th.errors, th.errors
    assert res.exit_code == 0, res.message
    stats = res.record.meta["link_stats"]
    assert stats["bad_signature"] >= 1 and len(res.record) == 1000


@needs("lockstep_owner")
def test_lockstep_survives_one_percent_loss_both_ways(tmp_path):
    with vehicle("--lockstep", "--loss", "0.01", "--seed", "5") as v:
        res = fly_quiet(config(v.url, tmp_path, duration=8.0))
    assert res.exit_code == 0, (res.message, v.output[-1500:])
    assert len(res.record) == 2000
    np.testing.assert_allclose(np.diff(res.record.t), 0.004, atol=1e-9)  # one step per setpoint
    assert res.record.meta["link_stats"]["resends"] > 0


@needs("lockstep_owner")
def test_another_peers_setpoints_and_message_intervals_do_not_touch_the_loop(tmp_path):
    """A stranger streams zero-thrust setpoints and asks for ATTITUDE at 10 Hz and no
    LOCAL_POSITION_NED: they are not the stream owner's (rejected, never a clock step) and its
    message intervals are its own (per peer)."""
    with vehicle("--lockstep", outs=2) as v:
        w = Watcher(v.ports[1])
        stop = threading.Event()

        def stranger():
            _at_height(w, 0.3)
            w.link.mav.command_long_send(1, 1, 511, 0, 30, 100_000, 0, 0, 0, 0, 0)  # ATTITUDE 10 Hz
            w.link.mav.command_long_send(1, 1, 511, 0, 32, -1, 0, 0, 0, 0, 0)  # LOCAL_POSITION_NED off
            while not stop.is_set():
                att = w.messages("ATTITUDE")
                stamp = att[-1].time_boot_ms * 1000 if att else 0
                w.link.mav.set_actuator_control_target_send(stamp, 0, 1, 1, [0, 0, 0, 0, 0, 0, 0, 0])
                time.sleep(0.002)

        th = _in_background(stranger)
        try:
            res = fly_quiet(config(v.url, tmp_path, duration=5.0))
        finally:
            stop.set()
            th.join(10)
            w.close()
    assert not th.errors, th.errors
    assert res.exit_code == 0, res.message
    assert len(res.record) == 1250
    np.testing.assert_allclose(np.diff(res.record.t), 0.004, atol=1e-9)
    err_z = np.abs(res.record.state[:, 4] - res.record.ref[:, 2])
    assert err_z[res.record.t > 1.0].max() < 0.05


def test_a_stranger_changing_a_parameter_the_flight_set_fails_the_flight(tmp_path):
    """The parameter watch end to end: COM_OF_LOSS_T is not locked while armed, and quadlink set it
    (lockstep widens the vehicle's offboard-loss timeout) and watches it.  A stranger's PARAM_SET in
    flight ends the flight naming it, with LAND, and the vehicle lands without a crash."""
    with vehicle("--lockstep", outs=2) as v:
        w = Watcher(v.ports[1])

        def stranger():
            _at_height(w, 1.0)
            w.link.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 4.0, 9)

        th = _in_background(stranger)
        try:
            res = fly_quiet(config(v.url, tmp_path, duration=6.0))
            echoes = [m.param_value for m in w.messages("PARAM_VALUE") if m.param_id == "COM_OF_LOSS_T"]
        finally:
            th.join(10)
            w.close()
    assert not th.errors, th.errors
    assert any(abs(x - 4.0) < 1e-6 for x in echoes), echoes  # the vehicle took it (not locked)
    assert res.exit_code == 1, res.message
    assert "parameter COM_OF_LOSS_T changed by someone else" in res.message
    assert outcome(tmp_path)["status"] == "failed"
    assert "Mode LAND" in v.output and "Crash" not in v.output


@needs("safety")
def test_sigkill_of_the_controller_in_actuator_mode_lands_without_a_crash(tmp_path):
    """Real time, actuator output, the 1 m step: the quadlink process is SIGKILLed during the step
    (the issue's case crashed 0.94 s later, before COM_OF_LOSS_T).  The vehicle stops applying the
    last U1..U4 once it is stale, holds level at hover thrust, then its offboard-loss failsafe
    hovers, lands and disarms: no flip, no crash."""
    with vehicle("--param", "SIM_FS_HOVER_T=1", outs=2) as v:
        w = Watcher(v.ports[1])
        fl = quadlink_fly(
            "--connect", v.url, "--traj", "step", "--duration", "11", "--log", str(tmp_path),
            "--no-plots", "--quiet", "--timeout", "60",
        )  # fmt: skip
        try:
            w.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.x > 0.2, 90, "the step")
            fl.send_signal(signal.SIGKILL)
            fl.communicate(timeout=30)
            w.wait(lambda m: m.get_type() == "STATUSTEXT" and m.text == "Landed: disarmed", 90, "landed")
        finally:
            if fl.poll() is None:
                fl.kill()
            texts = [m.text for m in w.messages("STATUSTEXT")]
            tilt = w.max_tilt()
            w.close()
    assert fl.returncode == -signal.SIGKILL
    assert any(t.startswith("Offboard setpoint stale") for t in texts), texts
    assert not any(t.startswith("Crash") for t in texts), texts
    assert tilt < 0.5, f"max tilt {tilt:.2f} rad"


def test_a_second_vehicle_with_the_same_sysid_does_not_take_over(tmp_path):
    """Real time: mid-flight a second ``sim-vehicle`` process (system 1, component 1: the same
    identity) starts sending its telemetry to quadlink's port.  The first vehicle's address is
    pinned: the twin's frames are counted as impostors and dropped, and the flight completes."""
    with vehicle(outs=2) as v:
        port = int(v.url.rsplit(":", 1)[1])
        twin_seen = threading.Event()
        twin_procs: list = []

        def start_twin():
            tlog = tmp_path / "flight.tlog"
            wait_for(lambda: tlog.exists() and tlog.stat().st_size > 20_000, 90, "the flight")
            probe = free_udp_port()
            outs = ("--out", f"udp:127.0.0.1:{port}", "--out", f"udp:127.0.0.1:{probe}")
            twin_procs.append(spawn_vehicle(*outs))
            p = Watcher(probe)
            try:
                p.wait(lambda m: m.get_type() == "HEARTBEAT", 60, "the twin")
                twin_seen.set()
            finally:
                p.close()

        th = _in_background(start_twin)
        try:
            res = fly_quiet(config(v.url, tmp_path, lockstep=False, duration=10.0))
        finally:
            th.join(60)
            for p in twin_procs:
                stop_vehicle(p)
    assert not th.errors, th.errors
    assert res.exit_code == 0, res.message
    assert res.record.t[-1] > 9.9
    assert twin_seen.is_set()
    assert res.record.meta["link_stats"]["impostor_frames"] > 0, res.record.meta["link_stats"]


@needs("personalities")
def test_rc_take_over_to_a_hold_mode_ends_the_flight(tmp_path):
    """docs/porting.md, "RC take-over", against ``--personality px4`` (real time): at 1 m another
    peer (the pilot's mode switch, as a GCS would send it) switches the vehicle to POSCTL.  quadlink
    does not fight the pilot: the flight ends failed, "vehicle left offboard control", exit 1, and it
    stops commanding — no LAND, no setpoints: the vehicle stays in the pilot's mode."""
    with vehicle("--personality", "px4", outs=2) as v:
        w = Watcher(v.ports[1])

        def pilot():
            _at_height(w, 1.0)
            w.link.mav.command_long_send(1, 1, SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)  # POSCTL (main 3)

        th = _in_background(pilot)
        try:
            res = fly_quiet(
                config(v.url, tmp_path, lockstep=False, autopilot="px4", output="attitude", duration=8.0)
            )
            # the answer to the pilot can reach the watcher's thread after quadlink saw the new mode
            w.wait(
                lambda m: m.get_type() == "COMMAND_ACK" and m.command == SET_MODE, 10, "the mode switch's ack"
            )
            acks = [m.result for m in w.messages("COMMAND_ACK") if m.command == SET_MODE]
        finally:
            th.join(10)
            w.close()
    assert not th.errors, th.errors
    assert 0 in acks, acks  # MAV_RESULT_ACCEPTED: a hold mode is anybody's to ask for
    assert res.exit_code == 1, res.message
    assert "vehicle left offboard control" in res.message
    assert "stopped commanding, the vehicle is in POSCTL" in res.message
    assert outcome(tmp_path)["status"] == "failed"
    assert "Mode LAND" not in v.output and "Crash" not in v.output, v.output[-1500:]
