"""The vehicle's safety behaviour against the real ``sim-vehicle`` process (raw pymavlink peers):
crash → refusal to arm → reboot; disarm leaves OFFBOARD; actuator-setpoint staleness; auto-disarm;
locked and float32-safe parameters; who may command (stream owner, resends, allow-list); per-peer
message intervals; a bounded peer table; the truth log."""

from __future__ import annotations

import signal
import time

import numpy as np
from pymavlink import mavutil
from vehicle_proc import Peer, exit_counters

M = mavutil.mavlink
ACCEPTED, DENIED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED


def _hover(link) -> float:
    return 1.1 * 9.81 / link.param("SIM_U1_MAX")


def _take_off(link, steps: int, thrust: float) -> None:
    """Lockstep: arm, pre-stream, OFFBOARD, then ``steps`` steps at ``thrust``."""
    assert link.arm().result == ACCEPTED
    for _ in range(5):
        assert link.step(0.0) is not None
    assert link.set_mode(1).result == ACCEPTED
    for _ in range(steps):
        assert link.step(thrust) is not None


def test_crash_refuses_arming_until_reboot(vehicle):
    """Forced disarm at ~2.5 m: the vehicle leaves OFFBOARD, falls, crashes (EMERGENCY), refuses to
    arm; MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN restarts it (clock too) and it arms again."""
    proc, link = vehicle("--lockstep")
    hover = _hover(link)
    _take_off(link, 300, hover + 0.12)
    lp = link.step(hover)
    assert lp.z < -1.5
    assert link.arm(False, force=True).result == ACCEPTED
    hb = link.recv("HEARTBEAT", cond=lambda m: not m.base_mode & ARMED)
    assert hb.custom_mode == 0  # a forced disarm leaves OFFBOARD (STANDBY)
    crash = None
    for _ in range(600):  # the companion's setpoints still step the clock; the motors are off
        link.step(hover + 0.2)
        msgs = link.skipped + [m for _t, m in link.drain()]
        link.skipped = []
        crash = next((m for m in msgs if m.get_type() == "STATUSTEXT" and m.text.startswith("Crash")), None)
        if crash:
            break
    assert crash is not None and crash.severity == M.MAV_SEVERITY_EMERGENCY, crash
    hb = link.recv("HEARTBEAT", timeout=3.0)
    assert hb.system_status == M.MAV_STATE_EMERGENCY and not hb.base_mode & ARMED
    assert link.arm().result == DENIED
    assert link.recv("STATUSTEXT", cond=lambda m: m.text.startswith("Arming denied: crashed")) is not None
    assert link.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0).result == ACCEPTED
    hb = link.recv("HEARTBEAT", timeout=3.0, cond=lambda m: m.system_status == M.MAV_STATE_STANDBY)
    assert hb is not None
    lp = link.recv("LOCAL_POSITION_NED", timeout=3.0, cond=lambda m: m.time_boot_ms < 100)
    assert lp is not None and abs(lp.z) < 1e-6  # rebooted: clock and state restart
    link.last_ms = 0
    assert link.arm().result == ACCEPTED
    assert link.step(0.0).time_boot_ms == 4  # the clock restarted at 0; a stamp of 0 steps it
    counters = exit_counters(vehicle.stop(proc))
    assert counters["rejected"].get("loop_error", 0) == 0


def test_stale_actuator_setpoint_holds_level(vehicle):
    """A controller that stops for 0.3 s while commanding a roll torque: after SIM_SP_STALE_T the
    vehicle holds level at hover thrust (no flip), and says so."""
    _proc, link = vehicle("--speedup", "1")
    hover = _hover(link)
    assert link.arm().result == ACCEPTED
    end = time.monotonic() + 0.15
    while time.monotonic() < end:
        link.actuators(thrust=0.0)
        time.sleep(0.005)
    assert link.set_mode(1).result == ACCEPTED
    end = time.monotonic() + 1.0
    while time.monotonic() < end:  # climb
        link.actuators(thrust=hover + 0.15)
        time.sleep(0.004)
    link.drain()
    for _ in range(5):  # 20 ms of a strong roll torque, then silence
        link.actuators(roll=0.15, thrust=hover)
        time.sleep(0.004)
    time.sleep(0.3)
    msgs = [m for _t, m in link.drain()]
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert any(t.startswith("Offboard setpoint stale") for t in texts), texts
    rolls = [abs(m.roll) for m in msgs if m.get_type() == "ATTITUDE"]
    assert rolls and max(rolls) < 0.6, max(rolls)  # 0.3 s of that torque would be 1.8 rad
    assert abs(rolls[-1]) < 0.1 and not any(t.startswith("Crash") for t in texts)
    assert link.set_mode(3).result == ACCEPTED  # LAND


def test_auto_disarm_without_take_off_and_after_landing(vehicle):
    _proc, link = vehicle("--lockstep", "--param", "COM_DISARM_PRFLT=1", "--param", "COM_DISARM_LAND=0.5")
    hover = _hover(link)
    assert link.arm().result == ACCEPTED
    t0 = time.monotonic()
    text = link.recv("STATUSTEXT", timeout=5.0, cond=lambda m: m.text == "Auto-disarm: no take-off")
    assert text is not None and 0.8 < time.monotonic() - t0 < 4.0  # offboard clock: wall time in lockstep
    assert not link.recv("HEARTBEAT", timeout=2.0).base_mode & ARMED
    _take_off(link, 150, hover + 0.1)
    landed = None
    for _ in range(2000):  # sink gently, then sit with zero thrust: 0.5 s after touchdown it disarms
        lp = link.step(hover - 0.03 if (landed is None) else 0.0)
        if landed is None and abs(lp.z) < 1e-6:
            landed = lp.time_boot_ms
        texts = link.texts()
        if "Landed: disarmed" in texts:
            break
    else:
        raise AssertionError("no auto-disarm after landing")
    assert landed is not None and 500 <= lp.time_boot_ms - landed <= 520
    assert not any(t.startswith("Crash") for t in texts)


def test_locked_and_float32_safe_parameters(vehicle):
    _proc, link = vehicle("--lockstep")
    u1 = link.param("SIM_U1_MAX")
    assert link.set_param("SIM_LOCKSTEP_DT", 0.1) == np.float32(0.1)  # the documented maxima
    assert link.set_param("POS_TILT_MAX", 1.2) == np.float32(1.2)
    assert link.set_param("SIM_LOCKSTEP_DT", 0.004) == np.float32(0.004)
    assert link.set_param("POS_KD_Z", 0.0) == np.float32(3.0)  # a zero LAND gain is refused
    assert link.arm().result == ACCEPTED
    link.drain()
    link.mav.param_set_send(1, 1, b"SIM_U1_MAX", 5.0, M.MAV_PARAM_TYPE_REAL32)  # locked while armed
    text = link.recv("STATUSTEXT", cond=lambda m: "locked while armed" in m.text)
    echo = link.recv("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_U1_MAX")
    assert text is not None and echo.param_value == np.float32(u1)
    assert link.set_param("SIM_LOCKSTEP_DT", 0.01) == np.float32(0.004)
    assert link.set_param("COM_OF_LOSS_T", 2.0) == np.float32(2.0)  # not every parameter is locked
    assert link.arm(False).result == ACCEPTED
    assert link.set_param("SIM_U1_MAX", 20.0) == np.float32(20.0)


def test_only_the_stream_owner_advances_the_clock_and_resends_are_idempotent(vehicle):
    proc, link = vehicle("--lockstep")
    hover = _hover(link)
    _take_off(link, 50, hover + 0.1)
    stranger = Peer(link.vehicle_address, sysid=1, compid=191)  # same ids, another address
    t = link.last_ms
    for _ in range(50):
        stranger.send(
            stranger.mav.set_actuator_control_target_encode(t * 1000, 0, 1, 1, [0, 0, 0, 1.0, 0, 0, 0, 0])
        )
    stranger.send(stranger.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 1, 0, 0, 0, 0, 0))
    ack = stranger.recv("COMMAND_ACK")
    assert ack is not None and ack.result == DENIED  # OFFBOARD from a non-owner
    assert link.step(hover).time_boot_ms == t + 4  # exactly one step: the stranger advanced nothing
    # resend: the same datagram three times → the current state, no step
    t = link.last_ms
    raw = link.mav.set_actuator_control_target_encode(t * 1000, 0, 1, 1, [0, 0, 0, hover, 0, 0, 0, 0])
    assert link.step(hover).time_boot_ms == t + 4
    for _ in range(3):
        link.conn.write(raw.pack(link.mav))
        lp = link.recv("LOCAL_POSITION_NED", timeout=3.0)
        assert lp.time_boot_ms == t + 4
    link.mav.set_actuator_control_target_send((t - 4) * 1000, 0, 1, 1, [0, 0, 0, hover, 0, 0, 0, 0])
    assert (
        link.recv("LOCAL_POSITION_NED", 0.5, cond=lambda m: m.time_boot_ms > t + 4) is None
    )  # older: dropped
    assert link.step(hover).time_boot_ms == t + 8
    counters = exit_counters(vehicle.stop(proc))
    stranger.close()
    assert counters["rejected"]["not_stream_owner"] >= 50
    assert counters["received"]["resends"] >= 3 and counters["rejected"]["stale_stamp"] >= 1


def test_message_intervals_are_per_peer(vehicle):
    _proc, link = vehicle("--speedup", "1")
    other = Peer(link.vehicle_address)
    other.heartbeat()
    other.send(other.mav.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, -1, 0, 0, 0, 0, 0))
    ack = other.recv("COMMAND_ACK")
    assert ack is not None and ack.result == ACCEPTED
    other.messages(0.2)
    got_other = [m for m in other.messages(1.0) if m.get_type() == "ATTITUDE"]
    link.drain()
    time.sleep(1.0)
    got_link = [m for _t, m in link.drain() if m.get_type() == "ATTITUDE"]
    other.close()
    assert not got_other  # the sender turned its own ATTITUDE stream off ...
    assert len(got_link) > 100  # ... and nobody else's (200 Hz default)


def test_one_shot_senders_do_not_starve_a_gcs(vehicle):
    proc, link = vehicle("--speedup", "1")
    strangers = [Peer(link.vehicle_address, sysid=200 + i) for i in range(17)]
    for s in strangers:
        s.heartbeat()
    time.sleep(0.2)
    gcs = Peer(link.vehicle_address, sysid=255)
    gcs.heartbeat()
    assert gcs.recv("ATTITUDE", timeout=2.0) is not None
    assert link.recv("ATTITUDE", timeout=2.0) is not None  # the --out target keeps its telemetry
    for s in [*strangers, gcs]:
        s.close()
    counters = exit_counters(vehicle.stop(proc))
    assert counters["received"]["peers_evicted"] >= 2


def test_sysid_allow_list(vehicle):
    proc, link = vehicle("--speedup", "1", "--param", "SYSID_ENFORCE=1", "--param", "SYSID_MYGCS=250")
    stranger = Peer(link.vehicle_address, sysid=42)
    stranger.send(
        stranger.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    )
    assert stranger.recv("COMMAND_ACK", timeout=1.0) is None  # not heard at all
    assert stranger.recv("ATTITUDE", timeout=0.5) is None  # and not a peer: no telemetry
    gcs = Peer(link.vehicle_address, sysid=250)
    gcs.send(gcs.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    ack = gcs.recv("COMMAND_ACK")
    assert ack is not None and ack.result == ACCEPTED
    assert link.arm(False).result == ACCEPTED  # the companion (own sysid, component 191) always
    for p in (stranger, gcs):
        p.close()
    assert exit_counters(vehicle.stop(proc))["rejected"]["not_allowed"] >= 1


def test_truth_log_written_on_sigterm(vehicle, tmp_path):
    path = tmp_path / "truth.npz"
    proc, link = vehicle("--lockstep", "--truth-log", str(path))
    hover = _hover(link)
    _take_off(link, 95, hover + 0.1)
    proc.send_signal(signal.SIGTERM)
    proc.wait(10)
    out = vehicle.stop(proc)
    assert proc.returncode == 0 and "counters" in out
    log = np.load(path)
    assert log["time_boot_ms"].dtype == np.int64 and log["state"].shape == (100, 12)
    np.testing.assert_array_equal(log["time_boot_ms"], 4 * np.arange(1, 101))
    np.testing.assert_allclose(log["t"], log["time_boot_ms"] / 1000.0)
    assert log["state"][-1, 4] > 0.05 and np.all(log["boot"] == 0)


def test_a_setpoint_that_ignores_every_field_is_not_a_live_stream(vehicle):
    """SET_ATTITUDE_TARGET with attitude, all body rates and thrust ignored commands nothing: the real
    process refuses it (``empty_setpoint``), so a stream of them neither earns OFFBOARD nor makes its
    sender the stream owner; a real setpoint stream afterwards does."""
    proc, link = vehicle("--speedup", "1")
    assert link.arm().result == ACCEPTED
    ignore_all = 0b11000111  # body roll/pitch/yaw rate, thrust, attitude
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        link.mav.set_attitude_target_send(0, 1, 1, ignore_all, [1, 0, 0, 0], 0, 0, 0, 0.5)
        time.sleep(0.01)
    assert link.set_mode(1).result != ACCEPTED  # no setpoint stream yet
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        link.mav.set_attitude_target_send(0, 1, 1, 0b00000111, [1, 0, 0, 0], 0, 0, 0, 0.0)
        time.sleep(0.01)
    assert link.set_mode(1).result == ACCEPTED
    assert link.arm(False, force=True).result == ACCEPTED
    assert exit_counters(vehicle.stop(proc))["rejected"]["empty_setpoint"] >= 20
