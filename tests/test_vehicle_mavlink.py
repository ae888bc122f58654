"""Integration tests: a real ``sim-vehicle`` process, real UDP on 127.0.0.1, pymavlink on this side.

Telemetry rates, physical frames (climb → NED z < 0; positive roll → roll > 0 and east velocity > 0),
the inner attitude loop behind SET_ATTITUDE_TARGET, arming, offboard rules and the setpoint-loss failsafe.
"""

from __future__ import annotations

import math
import time

from pymavlink import mavutil

M = mavutil.mavlink
ACCEPTED, DENIED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED


def quat(roll: float, pitch: float, yaw: float) -> list[float]:
    """(w, x, y, z) of FRD in NED for Z-Y-X Euler angles (computed here, independent of the vehicle)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def stream(link, seconds: float, period: float = 0.01, **controls) -> None:
    """Send SET_ACTUATOR_CONTROL_TARGET every ``period`` wall seconds for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.actuators(**controls)
        time.sleep(period)


def stream_attitude(link, seconds: float, q, thrust: float, period: float = 0.01) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.mav.set_attitude_target_send(0, 1, 1, 0b00000111, q, 0.0, 0.0, 0.0, thrust)
        time.sleep(period)


def fly_for(link, sim_seconds: float, send) -> None:
    """Call ``send()`` every 10 ms wall until the vehicle's clock has advanced ``sim_seconds``
    (robust to a loaded machine running the simulation slower than --speedup asks)."""
    t0 = latest(link, "ATTITUDE").time_boot_ms
    while True:
        send()
        time.sleep(0.01)
        if latest(link, "ATTITUDE").time_boot_ms - t0 >= 1000.0 * sim_seconds:
            return


def fly(link, sim_seconds: float, **controls) -> None:
    fly_for(link, sim_seconds, lambda: link.actuators(**controls))


def fly_attitude(link, sim_seconds: float, q, thrust: float) -> None:
    fly_for(link, sim_seconds, lambda: link.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0, 0, 0, thrust))


def latest(link, mtype: str, timeout: float = 2.0):
    """The newest ``mtype`` after draining what has arrived so far."""
    last = None
    for _t, m in link.drain():
        if m.get_type() == mtype:
            last = m
    return last or link.recv(mtype, timeout)


def slow_state_streams(link, hz: float = 50.0) -> None:
    for mid in (
        M.MAVLINK_MSG_ID_ATTITUDE,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ):
        assert link.set_rate(mid, hz).result == ACCEPTED


def test_telemetry_rates_params_and_requests(vehicle):
    _proc, link = vehicle()
    hb = link.recv("HEARTBEAT")
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == 0
    assert hb.system_status == M.MAV_STATE_STANDBY
    link.drain()
    time.sleep(1.5)
    msgs = [m for _t, m in link.drain()]
    count = {}
    for m in msgs:
        count[m.get_type()] = count.get(m.get_type(), 0) + 1
    # default 200 Hz attitude / position (sim time = wall time at speedup 1), loose bounds
    for name in ("ATTITUDE", "LOCAL_POSITION_NED"):
        assert 190 <= count.get(name, 0) <= 375, (name, count)
    for name, lo, hi in (
        ("ATTITUDE_QUATERNION", 9, 25),
        ("GLOBAL_POSITION_INT", 9, 25),
        ("SERVO_OUTPUT_RAW", 9, 25),
        ("HEARTBEAT", 1, 3),
        ("SYS_STATUS", 2, 5),
        ("EXTENDED_SYS_STATE", 2, 5),
        ("SYSTEM_TIME", 1, 3),
        ("ESTIMATOR_STATUS", 1, 3),
    ):
        assert lo <= count.get(name, 0) <= hi, (name, count)
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    dt_sim = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
    assert 1.1 < dt_sim < 1.9  # sim time tracks the wall clock at speedup 1
    # on the ground, level, at the origin
    lp = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"][-1]
    assert abs(lp.z) < 1e-6 and abs(att[-1].roll) < 1e-6
    ext = [m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE"][-1]
    assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND

    # MAV_CMD_SET_MESSAGE_INTERVAL: ATTITUDE to 20 Hz, then off
    assert link.set_rate(M.MAVLINK_MSG_ID_ATTITUDE, 20.0).result == ACCEPTED
    link.drain()
    time.sleep(1.0)
    n = sum(1 for _t, m in link.drain() if m.get_type() == "ATTITUDE")
    assert 12 <= n <= 30, n
    assert link.set_rate(M.MAVLINK_MSG_ID_ATTITUDE, 0).result == ACCEPTED  # disable
    link.drain()
    time.sleep(0.3)
    assert not any(m.get_type() == "ATTITUDE" for _t, m in link.drain())
    assert link.set_rate(999, 10.0).result == M.MAV_RESULT_UNSUPPORTED

    # MAV_CMD_REQUEST_MESSAGE: AUTOPILOT_VERSION and a streamed message
    ack = link.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert ack.result == ACCEPTED
    av = link.recv("AUTOPILOT_VERSION")
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert link.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_ATTITUDE)).result == ACCEPTED
    assert link.recv("ATTITUDE") is not None

    # TIMESYNC answered with the simulation clock
    link.mav.timesync_send(0, 123456789)
    ts = link.recv("TIMESYNC", cond=lambda m: m.ts1 == 123456789)
    assert ts is not None and ts.tc1 > 0

    # parameters: list, read, set (valid and invalid)
    link.mav.param_request_list_send(1, 1)
    names = set()
    end = time.monotonic() + 3.0
    total = None
    while time.monotonic() < end and (total is None or len(names) < total):
        m = link.recv("PARAM_VALUE", timeout=1.0)
        if m is not None:
            names.add(m.param_id)
            total = m.param_count
    assert {
        "SIM_U1_MAX",
        "SIM_U2_MAX",
        "SIM_U3_MAX",
        "SIM_U4_MAX",
        "SIM_LOCKSTEP_DT",
        "COM_OF_LOSS_T",
    } <= names
    assert len(names) == total
    assert abs(link.param("COM_OF_LOSS_T") - 1.0) < 1e-6
    link.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 2.5, M.MAV_PARAM_TYPE_REAL32)
    assert (
        abs(link.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T").param_value - 2.5) < 1e-6
    )
    link.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", float("nan"), M.MAV_PARAM_TYPE_REAL32)
    assert (
        abs(link.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T").param_value - 2.5) < 1e-6
    )


def test_climb_and_roll_are_physical(vehicle):
    """Thrust above hover climbs (NED z < 0); a positive roll torque rolls right and moves east;
    a forced disarm in the air is accepted, arming in the air is not."""
    _proc, link = vehicle("--speedup", "2", "--param", "SIM_SP_STALE_T=0.5")
    slow_state_streams(link)
    u1_max = link.param("SIM_U1_MAX")
    hover = 1.1 * 9.81 / u1_max  # Table 4.1 mass; thrust fraction that holds the weight
    assert link.arm().result == ACCEPTED
    stream(link, 0.1, thrust=0.0)
    assert link.set_mode(1).result == ACCEPTED
    fly(link, 1.0, thrust=hover + 0.1)
    lp = latest(link, "LOCAL_POSITION_NED")
    assert lp.z < -0.3 and lp.vz < -0.5, lp
    att = latest(link, "ATTITUDE")
    assert abs(att.roll) < 1e-3 and abs(att.pitch) < 1e-3
    # a short positive roll torque pulse, then coast at slightly above hover thrust
    fly(link, 0.06, thrust=hover + 0.02, roll=0.01)
    fly(link, 0.6, thrust=hover + 0.02)
    att = latest(link, "ATTITUDE")
    lp = latest(link, "LOCAL_POSITION_NED")
    assert att.roll > 0.02, att
    assert lp.vy > 0.05 and lp.y > 0.0, lp  # east
    assert abs(lp.vx) < 0.02  # a pure roll moves nothing north/south
    # forced disarm in the air stops the rotors; re-arming while falling is refused (ground only)
    assert link.arm(False, force=True).result == ACCEPTED
    assert link.arm(True).result == DENIED
    assert link.recv("STATUSTEXT", cond=lambda m: "Arming denied" in m.text) is not None


def test_attitude_target_inner_loop(vehicle):
    """SET_ATTITUDE_TARGET: the vehicle's own loop tracks roll/yaw; a non-unit quaternion is rejected."""
    proc, link = vehicle("--speedup", "2")
    slow_state_streams(link)
    hover = 1.1 * 9.81 / link.param("SIM_U1_MAX")
    assert link.arm().result == ACCEPTED
    stream_attitude(link, 0.1, quat(0, 0, 0), 0.0)
    assert link.set_mode(1).result == ACCEPTED
    fly_attitude(link, 0.8, quat(0, 0, 0), hover + 0.1)
    fly_attitude(link, 1.2, quat(0.15, -0.1, 0.5), hover + 0.05)
    att = latest(link, "ATTITUDE")
    assert abs(att.roll - 0.15) < 0.02 and abs(att.pitch + 0.1) < 0.02 and abs(att.yaw - 0.5) < 0.05, att
    lp = latest(link, "LOCAL_POSITION_NED")
    assert lp.vy > 0 and lp.vx > 0  # right roll → east; nose-down pitch → north (yaw 0.5 rad keeps both)
    # non-unit quaternion: ignored, counted, announced; attitude unchanged
    link.drain()
    stream_attitude(link, 0.2, [0.9, 0.0, 0.0, 0.0], hover)
    text = link.recv("STATUSTEXT", timeout=2.0, cond=lambda m: "non_unit_quaternion" in m.text)
    assert text is not None
    stream_attitude(link, 0.2, quat(0.15, -0.1, 0.5), hover)
    att = latest(link, "ATTITUDE")
    assert abs(att.roll - 0.15) < 0.03
    counters = __import__("vehicle_proc").exit_counters(vehicle.stop(proc))
    assert counters["rejected"].get("non_unit_quaternion", 0) >= 5


def test_arming_offboard_and_failsafe(vehicle):
    """Offboard refused without a stream, accepted with one; setpoint loss → hover, LAND, disarm."""
    # a 100 Hz wall stream is 12.5 Hz of simulated time at speedup 8: widen the staleness limit
    _proc, link = vehicle("--speedup", "8", "--param", "SIM_SP_STALE_T=0.5")
    slow_state_streams(link, 25.0)
    hover = 1.1 * 9.81 / link.param("SIM_U1_MAX")
    assert link.set_mode(1).result == DENIED  # no setpoint stream yet
    assert link.set_mode(3).result == DENIED  # LAND while disarmed
    assert link.arm().result == ACCEPTED
    hb = link.recv("HEARTBEAT", cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == M.MAV_STATE_ACTIVE
    stream(link, 0.05, thrust=0.0)
    assert link.set_mode(1).result == ACCEPTED
    fly(link, 1.2, thrust=hover + 0.1)  # climb
    fly(link, 0.4, thrust=hover - 0.05)  # slow the climb
    assert link.arm(False).result == DENIED  # disarm in the air refused (not forced)
    stream(link, 0.05, thrust=hover - 0.05)
    # the newest state received *before* the last setpoint is sent: its time <= the last setpoint's
    lp_loss = latest(link, "LOCAL_POSITION_NED")
    link.actuators(thrust=hover - 0.05)
    t_loss = time.monotonic()
    z_loss = lp_loss.z
    assert z_loss < -0.5
    seen = []  # (wall time since loss, message) until the vehicle reports it has landed and disarmed
    while time.monotonic() - t_loss < 8.0:
        m = link.recv(timeout=0.5)
        if m is None:
            continue
        seen.append((time.monotonic() - t_loss, m))
        if m.get_type() == "STATUSTEXT" and "disarmed" in m.text:
            break
    texts = [m.text for _t, m in seen if m.get_type() == "STATUSTEXT"]
    assert any("offboard setpoints lost" in t for t in texts) and "Failsafe: landing" in texts, texts
    assert texts[-1] == "Landed: disarmed", texts
    hbs = [(t, m) for t, m in seen if m.get_type() == "HEARTBEAT"]
    t_fs = next(t for t, m in hbs if m.custom_mode == 2)  # FAILSAFE_HOVER
    t_land = next(t for t, m in hbs if m.custom_mode == 3)  # then LAND
    # COM_OF_LOSS_T = 1 s of simulated time between the last setpoint and the failsafe; lp_loss is
    # older than the last setpoint by the stream period (40 ms) plus this side's read latency
    ms_fs = next(m.time_boot_ms for t, m in seen if m.get_type() == "LOCAL_POSITION_NED" and t >= t_fs)
    assert 1000 <= ms_fs - lp_loss.time_boot_ms <= 1500, (ms_fs, lp_loss.time_boot_ms)
    assert t_fs < 5.0
    assert all(m.system_status == M.MAV_STATE_CRITICAL for t, m in hbs if t_fs <= t <= t_land)
    # hovering for SIM_FS_HOVER_T: airborne, holding the height where the failsafe started (the
    # vehicle was still climbing on its last setpoint until then)
    hover_z = [m.z for t, m in seen if m.get_type() == "LOCAL_POSITION_NED" and t_fs <= t <= t_land]
    assert hover_z and hover_z[0] < z_loss
    assert max(hover_z) < -0.4 and max(abs(z - hover_z[0]) for z in hover_z) < 0.6, (hover_z, z_loss)
    lp = latest(link, "LOCAL_POSITION_NED")
    assert abs(lp.z) < 0.02
    hb = link.recv("HEARTBEAT", timeout=2.0)
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 0
    assert hb.system_status == M.MAV_STATE_STANDBY
