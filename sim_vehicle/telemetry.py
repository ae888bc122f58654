"""Outgoing MAVLink messages built from the (measured) model state; frames via sim_vehicle.frames.

All timestamps are simulation time: ``time_boot_ms`` = floor(t · 1000), ``time_usec`` = floor(t · 1e6),
t [s] since the vehicle (re)booted.  Units follow the MAVLink definitions (see docs/vehicle.md).
State messages take a :class:`~sim_vehicle.frames.NedState` (converted once per simulated instant
by the caller).  Dialect: ``ardupilotmega`` (a superset of common, for EKF_STATUS_REPORT).
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim_vehicle import __version__  # noqa: E402
from sim_vehicle.autopilot import Mode  # noqa: E402
from sim_vehicle.frames import NedState  # noqa: E402
from sim_vehicle.params import SimConfig  # noqa: E402

#: Mean Earth radius for the flat-Earth home projection of GLOBAL_POSITION_INT [m].
EARTH_RADIUS_M = 6371000.0
#: AUTOPILOT_VERSION capabilities we implement.
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)


def ms(t: float) -> int:
    return int(math.floor(t * 1000.0 + 1e-9)) & 0xFFFFFFFF


def us(t: float) -> int:
    return int(math.floor(t * 1e6 + 1e-6))


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


def _i32(v: float) -> int:
    return int(max(-(2**31), min(2**31 - 1, round(v))))


def heartbeat(mav: mavlink.MAVLink, autopilot: int, base_mode: int, custom_mode: int, system_status: int):
    return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, autopilot, base_mode, custom_mode, system_status)


def attitude(mav: mavlink.MAVLink, t: float, tm: NedState):
    return mav.attitude_encode(ms(t), tm.roll, tm.pitch, tm.yaw, tm.p, tm.q, tm.r)


def attitude_quaternion(mav: mavlink.MAVLink, t: float, tm: NedState):
    w, x, y, z = tm.quaternion()
    return mav.attitude_quaternion_encode(ms(t), w, x, y, z, tm.p, tm.q, tm.r)


def local_position_ned(mav: mavlink.MAVLink, t: float, tm: NedState):
    return mav.local_position_ned_encode(ms(t), *tm.pos, *tm.vel)


def global_position_int(mav: mavlink.MAVLink, t: float, tm: NedState, cfg: SimConfig):
    """Home + local NED offset on a flat Earth: lat/lon [degE7], alt / relative_alt [mm], v [cm/s]."""
    n, e, d = tm.pos
    lat = cfg.home_lat + math.degrees(n / EARTH_RADIUS_M)
    coslat = max(math.cos(math.radians(cfg.home_lat)), 1e-6)
    lon = cfg.home_lon + math.degrees(e / (EARTH_RADIUS_M * coslat))
    lat_i = int(max(-900000000, min(900000000, round(lat * 1e7))))
    lon_i = int(round(((lon + 180.0) % 360.0 - 180.0) * 1e7))
    hdg = int(round(math.degrees(tm.yaw) * 100.0)) % 36000
    vn, ve, vd = tm.vel
    return mav.global_position_int_encode(
        ms(t),
        lat_i,
        lon_i,
        _i32((cfg.home_alt - d) * 1000.0),
        _i32(-d * 1000.0),
        _i16(vn * 100.0),
        _i16(ve * 100.0),
        _i16(vd * 100.0),
        hdg,
    )


def home_position(mav: mavlink.MAVLink, t: float, cfg: SimConfig):
    return mav.home_position_encode(
        int(round(cfg.home_lat * 1e7)),
        int(round(cfg.home_lon * 1e7)),
        int(round(cfg.home_alt * 1000.0)),
        0.0,
        0.0,
        0.0,
        (1.0, 0.0, 0.0, 0.0),
        0.0,
        0.0,
        0.0,
        us(t),
    )


def servo_output_raw(mav: mavlink.MAVLink, t: float, rotor_speeds, omega_max: float):
    """Rotor speeds as PWM-like values: 1000 µs = stopped, 2000 µs = Ω_max (linear in speed)."""
    pwm = [int(round(1000.0 + 1000.0 * min(max(float(w) / omega_max, 0.0), 1.0))) for w in rotor_speeds[:4]]
    return mav.servo_output_raw_encode(us(t) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


#: SYS_STATUS sensors the vehicle has (all present and enabled).
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
#: Health bits cleared while the estimate is not valid (``--fail estimate``).
ESTIMATE_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
)


def sys_status(mav: mavlink.MAVLink, rejected_total: int, estimate_valid: bool):
    """Sensors present / enabled / healthy (GPS, AHRS and magnetometer unhealthy while the estimate
    is not valid); no battery model (voltage UINT16_MAX, current and remaining −1 = unknown);
    errors_comm = rejected datagrams and messages (saturating at 65535)."""
    health = SENSORS if estimate_valid else SENSORS & ~ESTIMATE_SENSORS
    return mav.sys_status_encode(
        SENSORS, SENSORS, health, 0, 65535, -1, -1, 0, min(int(rejected_total), 65535), 0, 0, 0, 0
    )


#: ESTIMATOR_STATUS / EKF_STATUS_REPORT flags of a good attitude, velocity and position estimate.
ESTIMATOR_GOOD = (
    mavlink.ESTIMATOR_ATTITUDE
    | mavlink.ESTIMATOR_VELOCITY_HORIZ
    | mavlink.ESTIMATOR_VELOCITY_VERT
    | mavlink.ESTIMATOR_POS_HORIZ_REL
    | mavlink.ESTIMATOR_POS_HORIZ_ABS
    | mavlink.ESTIMATOR_POS_VERT_ABS
    | mavlink.ESTIMATOR_PRED_POS_HORIZ_REL
    | mavlink.ESTIMATOR_PRED_POS_HORIZ_ABS
)
EKF_GOOD = (
    mavlink.EKF_ATTITUDE
    | mavlink.EKF_VELOCITY_HORIZ
    | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_HORIZ_REL
    | mavlink.EKF_POS_HORIZ_ABS
    | mavlink.EKF_POS_VERT_ABS
    | mavlink.EKF_PRED_POS_HORIZ_REL
    | mavlink.EKF_PRED_POS_HORIZ_ABS
)


def estimator_status(mav: mavlink.MAVLink, t: float, valid: bool):
    """PX4's estimator report: flags of a good solution (0 while not valid); test ratios 0.1."""
    ratio = 0.1 if valid else 1.0
    flags = ESTIMATOR_GOOD if valid else 0
    return mav.estimator_status_encode(us(t), flags, ratio, ratio, ratio, ratio, 0.0, 0.0, 0.02, 0.02)


def ekf_status_report(mav: mavlink.MAVLink, valid: bool):
    """ArduPilot's EKF report: flags of a good solution (EKF_UNINITIALIZED while not valid);
    normalised innovation variances 0.1 (1 when not valid)."""
    v = 0.1 if valid else 1.0
    return mav.ekf_status_report_encode(EKF_GOOD if valid else mavlink.EKF_UNINITIALIZED, v, v, v, v, 0.0)


def extended_sys_state(mav: mavlink.MAVLink, landed: bool, armed: bool, mode: Mode):
    if landed:
        state = mavlink.MAV_LANDED_STATE_ON_GROUND
    elif mode == Mode.LAND:
        state = mavlink.MAV_LANDED_STATE_LANDING
    else:
        state = mavlink.MAV_LANDED_STATE_IN_AIR
    return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, state)


def system_time(mav: mavlink.MAVLink, t: float, unix0: float):
    """time_unix_usec = wall clock at process start + simulated time; time_boot_ms = sim time."""
    return mav.system_time_encode(int((unix0 + t) * 1e6), ms(t))


def autopilot_version(mav: mavlink.MAVLink, uid: int):
    """Capabilities, flight_sw_version = the package version; ``uid`` tells vehicles (and boots) apart."""
    major, minor, patch = (int(x) for x in (__version__.split(".") + ["0", "0"])[:3])
    sw = (major << 24) | (minor << 16) | (patch << 8) | 0xFF  # FIRMWARE_VERSION_TYPE_OFFICIAL
    return mav.autopilot_version_encode(CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid)


def statustext(mav: mavlink.MAVLink, severity: int, text: str):
    return mav.statustext_encode(severity, text.encode("ascii", "replace")[:50])
