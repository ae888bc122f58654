"""``--personality px4|ardupilot`` and the fault injections, against the real vehicle process: the
HEARTBEAT encodings (decoded with pymavlink's own tables), PX4's OFFBOARD pre-stream rule and
COM_OF_LOSS_T failsafe, ArduPilot's GUIDED_NOGPS with climb-rate thrust and GUID_TIMEOUT, the
estimator reports, ``--fail estimate``, ``--fail mode-confirm`` and ``--max-stream-rate``."""

from __future__ import annotations

import subprocess
import sys
import time

from pymavlink import mavutil
from vehicle_proc import REPO, exit_counters

M = mavutil.mavlink
ACCEPTED, DENIED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
PX4_OFFBOARD = mavutil.px4_map["OFFBOARD"]
ACM = {name: number for number, name in mavutil.mode_mapping_acm.items()}
LEVEL = [1.0, 0.0, 0.0, 0.0]


def px4_mode(hb) -> str:
    return mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode)


def latest(link, mtype: str):
    """The newest ``mtype`` received so far (or the next one)."""
    found = [m for _t, m in link.drain() if m.get_type() == mtype]
    return found[-1] if found else link.recv(mtype)


def stream_attitude(link, seconds: float, thrust: float, period: float = 0.02) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.mav.set_attitude_target_send(0, 1, 1, 0b111, LEVEL, 0, 0, 0, thrust)
        time.sleep(period)


def test_px4_personality(vehicle):
    _proc, link = vehicle("--personality", "px4", "--speedup", "2")
    hb = link.recv("HEARTBEAT")
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and px4_mode(hb) == "LOITER"  # AUTO.LOITER (Hold)
    est = link.recv("ESTIMATOR_STATUS", timeout=3.0)
    assert est is not None and est.flags & M.ESTIMATOR_POS_HORIZ_REL and est.flags & M.ESTIMATOR_ATTITUDE
    offboard = (M.MAV_CMD_DO_SET_MODE, CUSTOM, PX4_OFFBOARD[1], PX4_OFFBOARD[2])
    assert link.command(*offboard).result == DENIED  # no setpoints yet
    stream_attitude(link, 1.2, 0.0, period=0.6)  # below 2 Hz
    assert link.command(*offboard).result == DENIED
    stream_attitude(link, 0.3, 0.0)
    assert link.command(*offboard).result == ACCEPTED
    assert link.arm().result == ACCEPTED  # PX4 arms in OFFBOARD
    hb = link.recv("HEARTBEAT", cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert px4_mode(hb) == "OFFBOARD"
    hover = 1.1 * 9.81 / link.param("SIM_U1_MAX")
    stream_attitude(link, 1.0, hover + 0.1)
    t0 = time.monotonic()  # setpoints stop: COM_OF_LOSS_T (1 s), then COM_OBL_RC_ACT (Hold)
    hb = link.recv("HEARTBEAT", timeout=5.0, cond=lambda m: px4_mode(m) == "LOITER")
    assert hb is not None and hb.system_status == M.MAV_STATE_CRITICAL and time.monotonic() - t0 < 3.0
    land = (M.MAV_CMD_DO_SET_MODE, CUSTOM, *mavutil.px4_map["LAND"][1:])
    assert link.command(*land).result == ACCEPTED
    assert link.recv("HEARTBEAT", cond=lambda m: px4_mode(m) == "LAND") is not None
    assert {link.param(n) > 0 for n in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_LAND_SPEED")} == {True}


def test_px4_has_no_lockstep():
    r = subprocess.run(
        [sys.executable, "-m", "sim_vehicle", "--personality", "px4", "--lockstep"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
    )
    assert r.returncode == 2 and "lockstep" in r.stderr and "Traceback" not in r.stderr


def test_ardupilot_personality(vehicle):
    proc, link = vehicle("--personality", "ardupilot", "--speedup", "2")
    hb = link.recv("HEARTBEAT")
    assert (
        hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        and mavutil.mode_mapping_acm[hb.custom_mode] == "STABILIZE"
    )
    ekf = link.recv("EKF_STATUS_REPORT", timeout=3.0)
    assert ekf is not None and ekf.flags & M.EKF_POS_HORIZ_REL and not ekf.flags & M.EKF_UNINITIALIZED
    assert link.param("GUID_OPTIONS") == 0 and link.param("GUID_TIMEOUT") == 3.0
    guided = (M.MAV_CMD_DO_SET_MODE, CUSTOM, ACM["GUIDED_NOGPS"])
    assert link.command(*guided).result == ACCEPTED  # no pre-stream needed
    assert link.arm().result == ACCEPTED
    link.actuators(thrust=0.9)  # ArduPilot takes no SET_ACTUATOR_CONTROL_TARGET
    stream_attitude(link, 1.0, 0.8)  # thrust 0.8: climb at 0.6 × PILOT_SPEED_UP = 1.5 m/s
    lp = latest(link, "LOCAL_POSITION_NED")
    assert lp.z < -0.4 and abs(lp.vz + 1.5) < 0.3, lp
    stream_attitude(link, 1.0, 0.5)  # 0.5: hold altitude
    lp = latest(link, "LOCAL_POSITION_NED")
    assert abs(lp.vz) < 0.15, lp
    z_hold = lp.z
    text = link.recv("STATUSTEXT", timeout=5.0, cond=lambda m: m.text.startswith("Guided timeout"))
    assert text is not None  # GUID_TIMEOUT: level attitude, altitude held, same mode
    time.sleep(0.5)
    hb = link.recv("HEARTBEAT", timeout=2.0)
    lp = latest(link, "LOCAL_POSITION_NED")
    assert mavutil.mode_mapping_acm[hb.custom_mode] == "GUIDED_NOGPS" and abs(lp.z - z_hold) < 0.3
    assert link.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, ACM["LAND"]).result == ACCEPTED
    assert link.recv("STATUSTEXT", timeout=10.0, cond=lambda m: m.text == "Landed: disarmed") is not None
    counters = exit_counters(vehicle.stop(proc))
    assert counters["rejected"]["unsupported_setpoint"] >= 1


def test_fail_estimate_refuses_arming_and_clears_health(vehicle):
    _proc, link = vehicle("--fail", "estimate", "--speedup", "2")
    st = link.recv("SYS_STATUS", timeout=3.0)
    for bit in (M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_AHRS):
        assert st.onboard_control_sensors_present & bit and not st.onboard_control_sensors_health & bit
    assert st.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert link.recv("ESTIMATOR_STATUS", timeout=3.0).flags == 0
    ack = link.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HOME_POSITION))
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert link.arm().result == DENIED
    assert link.recv("STATUSTEXT", cond=lambda m: m.text.startswith("Preflight Fail:")) is not None


def test_fail_estimate_ardupilot_prearm(vehicle):
    _proc, link = vehicle("--fail", "estimate", "--personality", "ardupilot")
    assert link.recv("EKF_STATUS_REPORT", timeout=3.0).flags & M.EKF_UNINITIALIZED
    assert link.arm().result == DENIED
    assert link.recv("STATUSTEXT", cond=lambda m: m.text.startswith("PreArm:")) is not None


def test_healthy_vehicle_reports_home(vehicle):
    _proc, link = vehicle()
    st = link.recv("SYS_STATUS", timeout=3.0)
    assert st.onboard_control_sensors_health == st.onboard_control_sensors_present
    assert link.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HOME_POSITION)).result == ACCEPTED
    home = link.recv("HOME_POSITION")
    assert home is not None and home.latitude != 0


def test_fail_mode_confirm_acks_but_keeps_the_mode(vehicle):
    _proc, link = vehicle("--fail", "mode-confirm", "--speedup", "2")
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        link.actuators(thrust=0.0)
        time.sleep(0.01)
    assert link.set_mode(1).result == ACCEPTED
    time.sleep(1.2)
    hbs = [m for _t, m in link.drain() if m.get_type() == "HEARTBEAT"]
    assert hbs and all(m.custom_mode == 0 for m in hbs)


def test_max_stream_rate_caps_what_is_achieved(vehicle):
    _proc, link = vehicle("--max-stream-rate", "30", "--speedup", "1")
    assert link.set_rate(M.MAVLINK_MSG_ID_ATTITUDE, 250.0).result == ACCEPTED
    link.drain()
    time.sleep(1.0)
    att = [m for _t, m in link.drain() if m.get_type() == "ATTITUDE"]
    span = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
    rate = (len(att) - 1) / span
    assert 20.0 <= rate <= 32.0, rate  # asked 250 Hz, capped at 30 Hz of simulated time
    link.mav.command_long_send(
        1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0
    )
    iv = link.recv("MESSAGE_INTERVAL")
    assert iv.interval_us == 4000  # what was asked for
