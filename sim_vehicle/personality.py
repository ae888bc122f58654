"""Autopilot personalities: how the simulated vehicle presents itself over MAVLink.

``sim-vehicle --personality sim|px4|ardupilot`` (default ``sim``).  A personality fixes what a
companion computer sees of an autopilot family — the HEARTBEAT ``autopilot`` field and the
``custom_mode`` encoding, the mode numbers it accepts, the parameter set (names, units, defaults),
which setpoint messages it takes and how it reads them, its arming-failure prefix and its estimator
report — and the behaviours where the families differ (:class:`sim_vehicle.autopilot.Behaviour`).
The flight itself (physics, inner loop, hold, land, crash model) is the same code for all three.
Mode numbers come from pymavlink (``mavutil.px4_map``, ``mavutil.mode_mapping_acm``); the
emulated behaviours and their PX4 / ArduPilot documentation pages are listed in docs/vehicle.md.

* ``sim``: MAV_AUTOPILOT_GENERIC, custom_mode = the internal mode number (0 STANDBY, 1 OFFBOARD,
  2 FAILSAFE_HOVER, 3 LAND), SIM_* parameters, lockstep available, ESTIMATOR_STATUS.
* ``px4``: MAV_AUTOPILOT_PX4, custom_mode = main << 16 | sub << 24 (OFFBOARD 6; AUTO 4 with LAND 6,
  LOITER 3; POSCTL 3), OFFBOARD only after > 2 Hz of setpoints, COM_OF_LOSS_T then
  COM_OBL_RC_ACT (Land or Hold), "Preflight Fail:" texts, ESTIMATOR_STATUS; no lockstep.
* ``ardupilot``: MAV_AUTOPILOT_ARDUPILOTMEGA, Copter mode numbers (GUIDED_NOGPS 20, GUIDED 4,
  LAND 9, LOITER 5, STABILIZE 0), SET_ATTITUDE_TARGET only (thrust = climb rate unless GUID_OPTIONS
  bit 3), GUID_TIMEOUT, DISARM_DELAY, "PreArm:" texts, EKF_STATUS_REPORT; no lockstep.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim_vehicle.autopilot import Behaviour, Mode, ParamNames  # noqa: E402
from sim_vehicle.param_table import ParamSpec, actuator_scales  # noqa: E402
from sim_vehicle.params import VehicleParams  # noqa: E402

#: PX4 main / sub mode numbers, from pymavlink's table (base_mode, main, sub).
PX4_OFFBOARD = mavutil.px4_map["OFFBOARD"][1]
PX4_AUTO, PX4_LOITER = mavutil.px4_map["LOITER"][1:]
PX4_LAND = mavutil.px4_map["LAND"][2]
PX4_POSCTL = mavutil.px4_map["POSCTL"][1]
#: ArduCopter mode numbers, from pymavlink's table.
ACM = {name: number for number, name in mavutil.mode_mapping_acm.items()}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode: main mode in byte 2, sub mode in byte 3."""
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


def _common_specs(params: VehicleParams) -> list[ParamSpec]:
    """Parameters every personality has: actuator scales, staleness, crash model, inner loop, hold
    gains (non-zero minimums: a zero gain would leave LAND or the hold without authority) and the
    sysid allow-list (ArduPilot's SYSID_MYGCS / SYSID_ENFORCE)."""
    u1, u2, u3, u4 = actuator_scales(params)
    return [
        ParamSpec(
            "SIM_U1_MAX", u1, 1e-3, 1e4, "N", "thrust at controls[3] = 1 / thrust = 1", locked_armed=True
        ),
        ParamSpec("SIM_U2_MAX", u2, 1e-5, 1e3, "N.m", "roll torque at controls[0] = 1", locked_armed=True),
        ParamSpec("SIM_U3_MAX", u3, 1e-5, 1e3, "N.m", "pitch torque at controls[1] = 1", locked_armed=True),
        ParamSpec("SIM_U4_MAX", u4, 1e-5, 1e3, "N.m", "yaw torque at controls[2] = 1", locked_armed=True),
        ParamSpec("SIM_SP_STALE_T", 0.05, 0.004, 5.0, "s", "actuator setpoint age before holding level"),
        ParamSpec("SIM_CRASH_SPEED", 3.0, 0.5, 50.0, "m/s", "touchdown speed above which it crashed"),
        ParamSpec(
            "SIM_CRASH_TILT", math.radians(60.0), 0.1, math.pi, "rad", "touchdown tilt above which it crashed"
        ),
        ParamSpec(
            "SIM_FLIP_TILT", 0.5 * math.pi, 0.5, math.pi, "rad", "tilt (any time) above which it crashed"
        ),
        ParamSpec("ATT_KP_RP", 144.0, 1.0, 1e4, "1/s^2", "inner loop roll/pitch angle gain"),
        ParamSpec("ATT_KD_RP", 24.0, 0.5, 1e3, "1/s", "inner loop roll/pitch rate gain"),
        ParamSpec("ATT_KP_Y", 25.0, 0.5, 1e4, "1/s^2", "inner loop yaw angle gain"),
        ParamSpec("ATT_KD_Y", 10.0, 0.2, 1e3, "1/s", "inner loop yaw rate gain"),
        ParamSpec("POS_KP_XY", 1.2, 0.05, 100.0, "1/s^2", "position hold horizontal gain"),
        ParamSpec("POS_KD_XY", 2.2, 0.1, 100.0, "1/s", "position hold horizontal damping"),
        ParamSpec("POS_KP_Z", 2.0, 0.05, 100.0, "1/s^2", "position hold vertical gain"),
        ParamSpec("POS_KD_Z", 3.0, 0.2, 100.0, "1/s", "position hold vertical damping (and LAND)"),
        ParamSpec("POS_TILT_MAX", 0.35, 0.05, 1.2, "rad", "tilt limit of position hold / land"),
        ParamSpec(
            "SYSID_MYGCS", 255.0, 1.0, 255.0, "", "system id allowed to command (SYSID_ENFORCE)", integer=True
        ),
        ParamSpec("SYSID_ENFORCE", 0.0, 0.0, 1.0, "", "1: only SYSID_MYGCS and the companion", integer=True),
    ]


_CRASH_NAMES: ParamNames = {
    "stale_time": ("SIM_SP_STALE_T", 1.0),
    "crash_speed": ("SIM_CRASH_SPEED", 1.0),
    "crash_tilt": ("SIM_CRASH_TILT", 1.0),
    "flip_tilt": ("SIM_FLIP_TILT", 1.0),
}


@dataclass(frozen=True)
class Personality:
    """One autopilot family as seen over MAVLink (see the module docstring)."""

    name: str
    mav_autopilot: int
    behaviour: Behaviour
    #: Where the autopilot's settings live in this family's parameter table.
    names: ParamNames
    lockstep: bool
    actuator_setpoints: bool
    #: "ESTIMATOR_STATUS" (PX4, sim) or "EKF_STATUS_REPORT" (ArduPilot).
    estimator_message: str

    # -------------------------------------------------------------- parameters
    def specs(self, params: VehicleParams, lockstep: bool = False) -> list[ParamSpec]:
        common = _common_specs(params)
        if self.name == "sim":
            own = [
                ParamSpec(
                    "SIM_LOCKSTEP",
                    1.0 if lockstep else 0.0,
                    0.0,
                    1.0,
                    "",
                    "1: lockstep clock",
                    read_only=True,
                ),
                ParamSpec(
                    "SIM_LOCKSTEP_DT",
                    0.004,
                    1e-3,
                    0.1,
                    "s",
                    "physics advance per setpoint in lockstep",
                    locked_armed=True,
                ),
                ParamSpec("COM_OF_LOSS_T", 1.0, 0.05, 60.0, "s", "offboard setpoint loss timeout"),
                ParamSpec("SIM_FS_HOVER_T", 3.0, 0.0, 600.0, "s", "failsafe hover time before LAND"),
                ParamSpec("SIM_LAND_SPEED", 0.7, 0.1, 3.0, "m/s", "descent speed in LAND"),
                ParamSpec(
                    "COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "auto-disarm delay after landing (<= 0: off)"
                ),
                ParamSpec(
                    "COM_DISARM_PRFLT", 10.0, -1.0, 1000.0, "s", "auto-disarm if no take-off (<= 0: off)"
                ),
            ]
        elif self.name == "px4":
            own = [
                ParamSpec("COM_OF_LOSS_T", 1.0, 0.05, 60.0, "s", "offboard setpoint loss timeout"),
                ParamSpec(
                    "COM_OBL_RC_ACT", 5.0, 4.0, 5.0, "", "offboard loss action: 4 Land, 5 Hold", integer=True
                ),
                ParamSpec("MPC_LAND_SPEED", 0.7, 0.1, 3.0, "m/s", "descent speed in LAND"),
                ParamSpec(
                    "COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "auto-disarm delay after landing (<= 0: off)"
                ),
                ParamSpec(
                    "COM_DISARM_PRFLT", 10.0, -1.0, 1000.0, "s", "auto-disarm if no take-off (<= 0: off)"
                ),
            ]
        else:
            own = [
                ParamSpec(
                    "GUID_OPTIONS",
                    0.0,
                    0.0,
                    255.0,
                    "",
                    "bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust, not climb rate",
                    integer=True,
                    locked_armed=True,
                ),
                ParamSpec(
                    "GUID_TIMEOUT", 3.0, 0.1, 5.0, "s", "guided target timeout: then level, hold altitude"
                ),
                ParamSpec(
                    "DISARM_DELAY",
                    10.0,
                    0.0,
                    127.0,
                    "s",
                    "auto-disarm delay on the ground (0: off)",
                    integer=True,
                ),
                ParamSpec("LAND_SPEED", 50.0, 30.0, 200.0, "cm/s", "descent speed in LAND"),
                ParamSpec(
                    "SIM_LAND_DISARM",
                    1.0,
                    0.1,
                    10.0,
                    "s",
                    "LAND disarms this long after touchdown (land detector)",
                ),
                ParamSpec(
                    "PILOT_SPEED_UP", 250.0, 50.0, 500.0, "cm/s", "climb rate at thrust 1 (climb-rate thrust)"
                ),
                ParamSpec(
                    "PILOT_SPEED_DN", 0.0, 0.0, 500.0, "cm/s", "descent rate at thrust 0 (0: PILOT_SPEED_UP)"
                ),
            ]
        return own + common

    # -------------------------------------------------------------- modes
    def custom_mode(self, mode: Mode, tag: int | None) -> int:
        """HEARTBEAT custom_mode for the internal ``mode`` (``tag``: the number a peer chose)."""
        if tag is not None:
            return tag
        if self.name == "sim":
            return int(mode)
        if self.name == "px4":
            if mode == Mode.OFFBOARD:
                return px4_custom_mode(PX4_OFFBOARD)
            if mode == Mode.LAND:
                return px4_custom_mode(PX4_AUTO, PX4_LAND)
            return px4_custom_mode(PX4_AUTO, PX4_LOITER)  # STANDBY (Hold) and the failsafe hold
        if mode == Mode.OFFBOARD:
            return ACM["GUIDED_NOGPS"]
        if mode == Mode.LAND:
            return ACM["LAND"]
        if mode == Mode.FAILSAFE_HOVER:
            return ACM["LOITER"]
        return ACM["STABILIZE"]

    def mode_request(self, main: int, sub: int = 0) -> tuple[Mode, int | None] | None:
        """The internal mode (and tag) a DO_SET_MODE (param2 = main / custom mode, param3 = sub
        mode) asks for, or None if this family has no such mode."""
        if self.name == "sim":
            return (Mode(main), None) if main in (0, 1, 2, 3) and sub == 0 else None
        if self.name == "px4":
            if main == PX4_OFFBOARD:
                return Mode.OFFBOARD, None
            if main == PX4_AUTO and sub == PX4_LAND:
                return Mode.LAND, None
            if main == PX4_AUTO and sub == PX4_LOITER:
                return Mode.STANDBY, None
            if main == PX4_POSCTL and sub == 0:
                return Mode.STANDBY, px4_custom_mode(PX4_POSCTL)
            return None
        if main in (ACM["GUIDED_NOGPS"], ACM["GUIDED"]):
            return Mode.OFFBOARD, (None if main == ACM["GUIDED_NOGPS"] else main)
        if main == ACM["LAND"]:
            return Mode.LAND, None
        if main in (ACM["STABILIZE"], ACM["LOITER"]):
            return Mode.STANDBY, (None if main == ACM["STABILIZE"] else main)
        return None

    def mode_request_packed(self, custom_mode: int) -> tuple[Mode, int | None] | None:
        """The same for a SET_MODE message, whose custom_mode is HEARTBEAT-encoded."""
        if self.name == "px4":
            return self.mode_request((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
        return self.mode_request(custom_mode)

    def mode_name(self, custom_mode: int) -> str:
        if self.name == "px4":
            return mavutil.interpret_px4_mode(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)
        if self.name == "ardupilot":
            return mavutil.mode_mapping_acm.get(custom_mode, str(custom_mode))
        return Mode(custom_mode).name if custom_mode in (0, 1, 2, 3) else str(custom_mode)


PERSONALITIES: dict[str, Personality] = {
    "sim": Personality(
        name="sim",
        mav_autopilot=mavlink.MAV_AUTOPILOT_GENERIC,
        behaviour=Behaviour(offboard_needs_stream=True, offboard_loss="hover_then_land"),
        names={
            "loss_timeout": ("COM_OF_LOSS_T", 1.0),
            "hover_time": ("SIM_FS_HOVER_T", 1.0),
            "land_speed": ("SIM_LAND_SPEED", 1.0),
            "disarm_land": ("COM_DISARM_LAND", 1.0),
            "disarm_preflight": ("COM_DISARM_PRFLT", 1.0),
            **_CRASH_NAMES,
        },
        lockstep=True,
        actuator_setpoints=True,
        estimator_message="ESTIMATOR_STATUS",
    ),
    "px4": Personality(
        name="px4",
        mav_autopilot=mavlink.MAV_AUTOPILOT_PX4,
        behaviour=Behaviour(offboard_needs_stream=True, offboard_loss="action"),
        names={
            "loss_timeout": ("COM_OF_LOSS_T", 1.0),
            "loss_action": ("COM_OBL_RC_ACT", 1.0),
            "land_speed": ("MPC_LAND_SPEED", 1.0),
            "disarm_land": ("COM_DISARM_LAND", 1.0),
            "disarm_preflight": ("COM_DISARM_PRFLT", 1.0),
            **_CRASH_NAMES,
        },
        lockstep=False,
        actuator_setpoints=True,
        estimator_message="ESTIMATOR_STATUS",
    ),
    "ardupilot": Personality(
        name="ardupilot",
        mav_autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        behaviour=Behaviour(
            offboard_needs_stream=False,
            offboard_loss="level_hold",
            climb_rate_thrust=True,
            arm_fail_prefix="PreArm: ",
        ),
        names={
            "loss_timeout": ("GUID_TIMEOUT", 1.0),
            "land_speed": ("LAND_SPEED", 0.01),
            "disarm_land": ("DISARM_DELAY", 1.0),
            "disarm_preflight": ("DISARM_DELAY", 1.0),
            "land_disarm": ("SIM_LAND_DISARM", 1.0),
            "guided_options": ("GUID_OPTIONS", 1.0),
            "climb_up": ("PILOT_SPEED_UP", 0.01),
            "climb_down": ("PILOT_SPEED_DN", 0.01),
            **_CRASH_NAMES,
        },
        lockstep=False,
        actuator_setpoints=False,
        estimator_message="EKF_STATUS_REPORT",
    ),
}


def main(argv: list[str] | None = None) -> int:
    """``python -m sim_vehicle.personality [sim|px4|ardupilot]``: the parameter tables of
    docs/vehicle.md (defaults for the Table 4.1 airframe)."""
    import sys

    from sim_vehicle.param_table import markdown_table

    names = (argv if argv is not None else sys.argv[1:]) or list(PERSONALITIES)
    for name in names:
        if name not in PERSONALITIES:
            print(f"unknown personality {name!r}; one of {', '.join(PERSONALITIES)}", file=sys.stderr)
            return 2
        print(f"#### `--personality {name}`\n")
        print(markdown_table(PERSONALITIES[name].specs(VehicleParams(), lockstep=name == "sim")))
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
