"""Outgoing MAVLink messages built from the (measured) model state; frames via sim_vehicle.frames.

All timestamps are simulation time: ``time_boot_ms`` = floor(t · 1000), ``time_usec`` = floor(t · 1e6),
t [s] since the vehicle started.  Units follow the MAVLink definitions (see docs/vehicle.md).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim_vehicle import __version__, frames
from sim_vehicle.commander import Mode
from sim_vehicle.params import SimConfig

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


def heartbeat(mav: mavlink.MAVLink, base_mode: int, custom_mode: int, system_status: int):
    return mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base_mode, custom_mode, system_status
    )


def attitude(mav: mavlink.MAVLink, t: float, state: np.ndarray):
    tm = frames.ned_state_from_model(state)
    return mav.attitude_encode(ms(t), tm.roll, tm.pitch, tm.yaw, tm.p, tm.q, tm.r)


def attitude_quaternion(mav: mavlink.MAVLink, t: float, state: np.ndarray):
    tm = frames.ned_state_from_model(state)
    w, x, y, z = tm.quaternion()
    return mav.attitude_quaternion_encode(ms(t), w, x, y, z, tm.p, tm.q, tm.r)


def local_position_ned(mav: mavlink.MAVLink, t: float, state: np.ndarray):
    tm = frames.ned_state_from_model(state)
    return mav.local_position_ned_encode(ms(t), *tm.pos, *tm.vel)


def global_position_int(mav: mavlink.MAVLink, t: float, state: np.ndarray, cfg: SimConfig):
    """Home + local NED offset on a flat Earth: lat/lon [degE7], alt / relative_alt [mm], v [cm/s]."""
    tm = frames.ned_state_from_model(state)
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


def servo_output_raw(mav: mavlink.MAVLink, t: float, rotor_speeds: np.ndarray, omega_max: float):
    """Rotor speeds as PWM-like values: 1000 µs = stopped, 2000 µs = Ω_max (linear in speed)."""
    pwm = [int(round(1000.0 + 1000.0 * min(max(float(w) / omega_max, 0.0), 1.0))) for w in rotor_speeds[:4]]
    return mav.servo_output_raw_encode(us(t) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


def sys_status(mav: mavlink.MAVLink, rejected_total: int):
    """Sensors all present and healthy; no battery model (voltage UINT16_MAX/-1 = unknown);
    errors_comm = rejected datagrams and messages (saturating at 65535)."""
    sensors = (
        mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    )
    return mav.sys_status_encode(
        sensors, sensors, sensors, 0, 65535, -1, -1, 0, min(int(rejected_total), 65535), 0, 0, 0, 0
    )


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


def autopilot_version(mav: mavlink.MAVLink, sysid: int):
    major, minor, patch = (int(x) for x in (__version__.split(".") + ["0", "0"])[:3])
    sw = (major << 24) | (minor << 16) | (patch << 8) | 0xFF  # FIRMWARE_VERSION_TYPE_OFFICIAL
    return mav.autopilot_version_encode(
        CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x51AD_0000_0000_0000 | sysid
    )


def statustext(mav: mavlink.MAVLink, severity: int, text: str):
    return mav.statustext_encode(severity, text.encode("ascii", "replace")[:50])
