"""Autopilot profiles: what differs between the vehicles ``quadlink fly`` can fly.

One profile per family, chosen with ``--autopilot``:

* ``sim`` — ``sim-vehicle`` (its own custom modes, docs/vehicle.md): SIM_* parameters (actuator
  scales, lockstep step), lockstep detection, actuator or attitude output;
* ``px4`` — PX4 OFFBOARD (docs.px4.io, "Offboard Mode"): mode numbers from ``mavutil.px4_map``,
  ESTIMATOR_STATUS health, arm then OFFBOARD (MAVSDK's order), COM_OF_LOSS_T checked;
* ``ardupilot`` — ArduPilot Copter GUIDED_NOGPS (ardupilot.org, "Copter Commands in Guided Mode"):
  mode numbers from ``mavutil.mode_mapping_acm``, EKF_STATUS_REPORT health, GUID_OPTIONS bit 3
  required (thrust means thrust), mode then arm.

A profile owns the connection preparation (:meth:`AutopilotProfile.prepare`), the mode numbers and
their decoding, the arm/offboard order (:meth:`~AutopilotProfile.start`), hold and land, the health
gate (:meth:`~AutopilotProfile.health_problem`) and the parameter gate
(:meth:`~AutopilotProfile.check_params`).  Nothing here knows the flight sequence; that is
:mod:`quadlink.fly`.  A refused gate raises :class:`GateRefusedError` (``quadlink fly`` exit 3).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from quadlink.link import ActuatorScales, CommandFailedError, LinkError, Services, VehicleMonitor  # noqa: E402

log = logging.getLogger(__name__)

#: Wall seconds the HEARTBEAT has to confirm a mode switch or an arming.
CONFIRM_TIMEOUT_S = 2.0
#: Lockstep watchdogs [wall s]: the companion gives up after LOCKSTEP_LOST_TIMEOUT without fresh
#: telemetry, the vehicle's offboard-loss failsafe (COM_OF_LOSS_T) fires LOCKSTEP_FAILSAFE_MARGIN later.
LOCKSTEP_LOST_TIMEOUT = 2.0
LOCKSTEP_FAILSAFE_MARGIN = 3.0
#: Descent speed assumed when the vehicle does not say [m/s].
DEFAULT_LAND_SPEED = 0.7
#: PX4: the longest COM_OF_LOSS_T accepted [s] (a companion lost for longer goes unnoticed too long).
PX4_MAX_OFFBOARD_LOSS_S = 5.0
#: ArduPilot GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET.thrust is a thrust, not a climb rate.
GUID_OPTIONS_THRUST = 8
#: Hover throttle mismatch (autopilot's estimate vs the nominal model) that earns a warning.
HOVER_MISMATCH_WARN = 0.1

Tick = Callable[[], None]


class GateRefusedError(LinkError):
    """A pre-flight gate said no (one line; ``quadlink fly`` exit 3)."""


@dataclass(frozen=True)
class ModeSpec:
    """A mode as MAV_CMD_DO_SET_MODE wants it: param1 base mode flags, param2 custom (main) mode,
    param3 custom sub mode; ``name`` for messages."""

    name: str
    base_mode: int
    main: int
    sub: int = 0


@dataclass
class Context:
    """What a profile needs of the flight: the services, the monitor, the options, a tick to keep
    the setpoint stream alive while waiting (real time), and where to say things."""

    services: Services
    monitor: VehicleMonitor
    output: str
    rate: float
    lockstep: bool | None = None
    lost_timeout: float = 0.5
    hover_fraction: float = 0.5
    tick: Tick | None = None
    say: Callable[[str], None] = log.info


@dataclass
class Preparation:
    """What :meth:`AutopilotProfile.prepare` found: actuator scales (actuator output), lockstep,
    the watchdog to use [wall s], the vehicle's LAND descent speed [m/s], the parameters read
    (watched for changes during the flight)."""

    scales: ActuatorScales | None = None
    lockstep: bool = False
    lost_timeout: float = 0.5
    land_speed: float = DEFAULT_LAND_SPEED
    params: dict[str, float] = field(default_factory=dict)


class AutopilotProfile:
    """The common part; subclasses set the modes and override what differs."""

    name = ""
    outputs: tuple[str, ...] = ("attitude",)
    default_anchor = "start"
    offboard: ModeSpec
    land: ModeSpec
    hold: ModeSpec
    #: Arm before switching to the offboard mode (else: switch, then arm).
    arm_first = False
    #: The family can run in lockstep (a simulator that steps once per setpoint).
    lockstep_capable = False

    # ------------------------------------------------------------------ modes
    def custom_mode(self, spec: ModeSpec) -> int:
        """HEARTBEAT.custom_mode of ``spec``."""
        return spec.main

    def main_mode(self, custom_mode: int) -> int:
        return int(custom_mode)

    def is_offboard(self, custom_mode: int) -> bool:
        return self.main_mode(custom_mode) == self.custom_mode(self.offboard)

    def is_land(self, custom_mode: int) -> bool:
        return int(custom_mode) == self.custom_mode(self.land)

    def mode_name(self, custom_mode: int) -> str:
        return f"mode {custom_mode}"

    # ------------------------------------------------------------------ preparation and gates
    def prepare(self, ctx: Context) -> Preparation:
        """Ask for the control-loop telemetry at the control rate; read what the flight relies on."""
        self.request_streams(ctx)
        return Preparation(lost_timeout=ctx.lost_timeout)

    def request_streams(self, ctx: Context) -> None:
        for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            try:
                ctx.services.set_message_interval(msg_id, ctx.rate, tick=ctx.tick)
            except CommandFailedError as exc:
                ctx.say(f"warning: {exc} (the telemetry-rate gate will measure what arrives)")

    def check_params(self, ctx: Context, prep: Preparation) -> None:
        """The parameter gate (raise :class:`GateRefusedError`)."""

    def health_problem(self, ctx: Context) -> str | None:
        """Why the vehicle's attitude / local-position estimate is not usable yet, or None: the IMU
        and every present, enabled sensor healthy (SYS_STATUS), then the family's estimator report."""
        m = ctx.monitor
        return sys_status_problem(m.sys_status, required=SENSORS_IMU) or self.estimate_problem(m)

    def estimate_problem(self, m: VehicleMonitor) -> str | None:
        """The family's estimator report (ESTIMATOR_STATUS, EKF_STATUS_REPORT, ...)."""
        raise NotImplementedError

    def refresh_health(self, ctx: Context) -> None:
        """Ask for the messages :meth:`health_problem` reads."""
        for mid in self.health_messages:
            ctx.services.request_message(mid, timeout=0.3, tick=ctx.tick)

    health_messages: tuple[int, ...] = (mavlink.MAVLINK_MSG_ID_SYS_STATUS,)

    # ------------------------------------------------------------------ sequence pieces
    def set_mode(self, ctx: Context, spec: ModeSpec, confirm: bool = True, **kw: Any) -> None:
        """Switch to ``spec`` (COMMAND_ACK) and, if ``confirm``, wait until HEARTBEAT shows it."""
        ctx.services.set_mode(
            spec.base_mode, spec.main, spec.sub, what=f"{spec.name} mode", tick=ctx.tick, **kw
        )
        if confirm:
            want = self.custom_mode(spec)
            self._confirm(ctx, lambda: ctx.monitor.custom_mode == want, f"the switch to {spec.name}")

    def arm(self, ctx: Context) -> None:
        ctx.services.arm(True, tick=ctx.tick)
        self._confirm(ctx, lambda: ctx.monitor.armed, "arming")

    def _confirm(self, ctx: Context, ok: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + CONFIRM_TIMEOUT_S
        conn = ctx.services.conn
        while not ok():
            left = deadline - time.monotonic()
            if left <= 0:
                raise GateRefusedError(
                    f"{what} was acknowledged but not confirmed by HEARTBEAT within {CONFIRM_TIMEOUT_S:g} s "
                    f"(vehicle shows {ctx.monitor.mode}, {'armed' if ctx.monitor.armed else 'disarmed'})"
                )
            if ctx.tick is not None:
                ctx.tick()
            else:
                conn.receive(min(left, 0.05))

    def start(self, ctx: Context) -> None:
        """Arm and switch to the offboard mode, in this family's order, each confirmed by HEARTBEAT;
        a refusal quotes the vehicle's reason (its latest warning STATUSTEXT, e.g. "PreArm: ...")."""
        since = time.monotonic()
        try:
            if self.arm_first:
                self.arm(ctx)
                self.set_mode(ctx, self.offboard)
            else:
                self.set_mode(ctx, self.offboard)
                self.arm(ctx)
        except CommandFailedError as exc:
            ctx.services.conn.receive(0.05)  # the reason may follow the acknowledgement
            texts = ctx.monitor.recent_texts(since, max_severity=mavlink.MAV_SEVERITY_WARNING)
            said = f"; vehicle says {texts[-1]!r}" if texts else ""
            raise GateRefusedError(f"{exc}{said}") from None

    def land_now(self, ctx: Context, **kw: Any) -> None:
        """Hand over to the vehicle's LAND (acknowledged; the flight watches the HEARTBEAT)."""
        self.set_mode(ctx, self.land, confirm=False, **kw)

    def hold_now(self, ctx: Context) -> str:
        """Hand over to the mode that holds position (``--no-land``); returns its name."""
        self.set_mode(ctx, self.hold, confirm=False)
        return self.hold.name


# ---------------------------------------------------------------------------- sim-vehicle
#: sim-vehicle's custom modes (HEARTBEAT.custom_mode; docs/vehicle.md "Modes, arming and failsafe").
SIM_MODES = {0: "STANDBY", 1: "OFFBOARD", 2: "FAILSAFE", 3: "LAND"}
_SIM_NUMBER = {v: k for k, v in SIM_MODES.items()}
_CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _sim_mode(name: str) -> ModeSpec:
    return ModeSpec(name, _CUSTOM, _SIM_NUMBER[name])


class SimProfile(AutopilotProfile):
    """sim-vehicle: SIM_* parameters, lockstep, actuator or attitude output, STANDBY holds."""

    name = "sim"
    outputs = ("actuator", "attitude")
    default_anchor = "origin"
    lockstep_capable = True
    offboard = _sim_mode("OFFBOARD")
    land = _sim_mode("LAND")
    hold = _sim_mode("STANDBY")
    health_messages = (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS)

    def mode_name(self, custom_mode: int) -> str:
        return SIM_MODES.get(int(custom_mode), f"mode {custom_mode}")

    def prepare(self, ctx: Context) -> Preparation:
        s, tick = ctx.services, ctx.tick
        prep = Preparation(lost_timeout=ctx.lost_timeout)
        if ctx.output == "actuator":
            vals = [s.param_read(f"SIM_U{i}_MAX", tick=tick) for i in range(1, 5)]
            prep.scales = ActuatorScales(*vals)
            prep.params.update({f"SIM_U{i}_MAX": v for i, v in enumerate(vals, 1)})
        prep.lockstep = True if ctx.lockstep else self.detect_lockstep(ctx)
        if prep.lockstep:
            dt = 1.0 / ctx.rate
            got = s.param_set("SIM_LOCKSTEP_DT", dt, tick=tick)
            if abs(got - dt) > 1e-6:
                raise GateRefusedError(f"vehicle kept SIM_LOCKSTEP_DT = {got:g} s, wanted {dt:g} s")
            prep.params["SIM_LOCKSTEP_DT"] = got
            # No simulated time passes while this host is busy, so a wall-clock stall is not a link
            # loss: widen both watchdogs (ours first, the vehicle's offboard-loss one after).
            prep.lost_timeout = max(ctx.lost_timeout, LOCKSTEP_LOST_TIMEOUT)
            try:
                prep.params["COM_OF_LOSS_T"] = s.param_set(
                    "COM_OF_LOSS_T", prep.lost_timeout + LOCKSTEP_FAILSAFE_MARGIN, tick=tick
                )
            except CommandFailedError as exc:
                ctx.say(f"warning: {exc} (keeping the vehicle's offboard-loss timeout)")
        land_speed = s.param_try("SIM_LAND_SPEED", tick=tick)
        prep.land_speed = land_speed if land_speed is not None and land_speed > 0 else DEFAULT_LAND_SPEED
        self.request_streams(ctx)
        return prep

    def detect_lockstep(self, ctx: Context, window: float = 0.3) -> bool:
        """Lockstep if the vehicle says so (SIM_LOCKSTEP), else if its telemetry clock stands still."""
        v = ctx.services.param_try("SIM_LOCKSTEP", timeout=0.2)
        if v is not None:
            return v >= 0.5
        stamps: list[int] = []

        def seen(m: Any) -> None:
            stamps.append(int(m.time_boot_ms))

        conn = ctx.services.conn
        conn.subscribe(mavlink.MAVLINK_MSG_ID_ATTITUDE, seen)
        try:
            conn.pump(window)
        finally:
            conn.unsubscribe(mavlink.MAVLINK_MSG_ID_ATTITUDE, seen)
        return len(stamps) < 2 or max(stamps) == min(stamps)

    def estimate_problem(self, m: VehicleMonitor) -> str | None:
        if m.estimator_status is not None:
            return flags_problem(m.estimator_status, "ESTIMATOR_STATUS", ESTIMATOR_NEEDED)
        return None if m.home_position is not None else "no ESTIMATOR_STATUS and no HOME_POSITION yet"

    def refresh_health(self, ctx: Context) -> None:
        super().refresh_health(ctx)
        if ctx.monitor.estimator_status is None and ctx.monitor.home_position is None:
            ctx.services.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION, timeout=0.3, tick=ctx.tick)


# ---------------------------------------------------------------------------- PX4
def _px4_mode(name: str) -> ModeSpec:
    base, main, sub = mavutil.px4_map[name]
    return ModeSpec(name if name != "LAND" else "AUTO.LAND", base, main, sub)


class Px4Profile(AutopilotProfile):
    """PX4 OFFBOARD with SET_ATTITUDE_TARGET (attitude + thrust)."""

    name = "px4"
    offboard = _px4_mode("OFFBOARD")
    land = _px4_mode("LAND")
    hold = ModeSpec("AUTO.LOITER", *mavutil.px4_map["LOITER"])
    arm_first = True
    health_messages = (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS)

    def custom_mode(self, spec: ModeSpec) -> int:
        # PX4 px4_custom_mode: main mode in byte 2, sub mode in byte 3 of HEARTBEAT.custom_mode.
        return spec.main << 16 | spec.sub << 24

    def main_mode(self, custom_mode: int) -> int:
        return int(custom_mode) & 0x00FF0000

    def mode_name(self, custom_mode: int) -> str:
        return str(mavutil.interpret_px4_mode(0, int(custom_mode)))

    def prepare(self, ctx: Context) -> Preparation:
        prep = super().prepare(ctx)
        v = ctx.services.param_try("COM_OF_LOSS_T", tick=ctx.tick)
        if v is not None:
            prep.params["COM_OF_LOSS_T"] = v
        return prep

    def check_params(self, ctx: Context, prep: Preparation) -> None:
        loss = prep.params.get("COM_OF_LOSS_T")
        if loss is None:
            raise GateRefusedError("cannot read COM_OF_LOSS_T (the offboard-loss timeout): is this PX4?")
        if not 0 < loss <= PX4_MAX_OFFBOARD_LOSS_S:
            raise GateRefusedError(
                f"COM_OF_LOSS_T = {loss:g} s: set it to about --lost-timeout (0 < COM_OF_LOSS_T <= "
                f"{PX4_MAX_OFFBOARD_LOSS_S:g} s, docs/porting.md)"
            )
        _warn_hover(ctx, "MPC_THR_HOVER")

    def estimate_problem(self, m: VehicleMonitor) -> str | None:
        return flags_problem(m.estimator_status, "ESTIMATOR_STATUS", ESTIMATOR_NEEDED)


# ---------------------------------------------------------------------------- ArduPilot
_ACM_NUMBER = {v: k for k, v in mavutil.mode_mapping_acm.items()}


def _acm_mode(name: str) -> ModeSpec:
    return ModeSpec(name, _CUSTOM, _ACM_NUMBER[name])


class ArduPilotProfile(AutopilotProfile):
    """ArduPilot Copter GUIDED_NOGPS with SET_ATTITUDE_TARGET (GUID_OPTIONS bit 3: thrust)."""

    name = "ardupilot"
    offboard = _acm_mode("GUIDED_NOGPS")
    land = _acm_mode("LAND")
    hold = _acm_mode("LOITER")
    health_messages = (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT)

    def mode_name(self, custom_mode: int) -> str:
        return str(mavutil.mode_mapping_acm.get(int(custom_mode), f"mode {custom_mode}"))

    def prepare(self, ctx: Context) -> Preparation:
        prep = super().prepare(ctx)
        for name in ("GUID_OPTIONS", "GUID_TIMEOUT"):
            v = ctx.services.param_try(name, tick=ctx.tick)
            if v is not None:
                prep.params[name] = v
        return prep

    def check_params(self, ctx: Context, prep: Preparation) -> None:
        opts = prep.params.get("GUID_OPTIONS")
        if opts is None:
            raise GateRefusedError("cannot read GUID_OPTIONS: is this ArduPilot Copter?")
        if not int(opts) & GUID_OPTIONS_THRUST:
            raise GateRefusedError(
                f"GUID_OPTIONS = {int(opts)} lacks bit 3 (+{GUID_OPTIONS_THRUST}): Copter would read "
                f"SET_ATTITUDE_TARGET.thrust as a climb rate; set GUID_OPTIONS = "
                f"{int(opts) | GUID_OPTIONS_THRUST} (docs/porting.md)"
            )
        _warn_hover(ctx, "MOT_THST_HOVER")

    def estimate_problem(self, m: VehicleMonitor) -> str | None:
        if m.ekf_status is not None and int(m.ekf_status.flags) & mavlink.EKF_UNINITIALIZED:
            return "EKF_STATUS_REPORT: EKF not initialised"
        return flags_problem(m.ekf_status, "EKF_STATUS_REPORT", EKF_NEEDED)

    def hold_now(self, ctx: Context) -> str:
        try:
            return super().hold_now(ctx)
        except CommandFailedError as exc:  # LOITER needs a position estimate Copter may not have
            ctx.say(f"{exc}; landing instead")
            self.land_now(ctx)
            return self.land.name


# ---------------------------------------------------------------------------- health helpers
#: SYS_STATUS sensors that must be healthy when present and enabled.
SENSORS_IMU = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSORS_CHECKED = (
    SENSORS_IMU
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_AHRS
)
#: Estimator flags a position controller needs: attitude, velocity, relative horizontal and
#: vertical position.
ESTIMATOR_NEEDED = (
    mavlink.ESTIMATOR_ATTITUDE
    | mavlink.ESTIMATOR_VELOCITY_HORIZ
    | mavlink.ESTIMATOR_VELOCITY_VERT
    | mavlink.ESTIMATOR_POS_HORIZ_REL
    | mavlink.ESTIMATOR_POS_VERT_ABS
)
EKF_NEEDED = (
    mavlink.EKF_ATTITUDE
    | mavlink.EKF_VELOCITY_HORIZ
    | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_HORIZ_REL
    | mavlink.EKF_POS_VERT_ABS
)


def _bit_names(enum: str, bits: int) -> str:
    names = [e.name for v, e in mavlink.enums[enum].items() if v & bits and v & (v - 1) == 0]
    return ", ".join(names) or hex(bits)


def sys_status_problem(m: Any, required: int) -> str | None:
    """SYS_STATUS: ``required`` sensors present, and every checked sensor that is present and
    enabled healthy; the reason otherwise (None = fine)."""
    if m is None:
        return "no SYS_STATUS yet"
    present = int(m.onboard_control_sensors_present)
    enabled = int(m.onboard_control_sensors_enabled)
    health = int(m.onboard_control_sensors_health)
    missing = required & ~present
    if missing:
        return f"SYS_STATUS: no {_bit_names('MAV_SYS_STATUS_SENSOR', missing)}"
    bad = SENSORS_CHECKED & present & enabled & ~health
    if bad:
        return f"SYS_STATUS: unhealthy {_bit_names('MAV_SYS_STATUS_SENSOR', bad)}"
    return None


#: The flags enum of each estimator report.
_FLAG_ENUMS = {"ESTIMATOR_STATUS": "ESTIMATOR_STATUS_FLAGS", "EKF_STATUS_REPORT": "EKF_STATUS_FLAGS"}


def flags_problem(msg: Any, what: str, needed: int) -> str | None:
    """An estimator report (``what``: ESTIMATOR_STATUS or EKF_STATUS_REPORT) lacking any of the
    ``needed`` flags, or not received yet; None when all are set."""
    if msg is None:
        return f"no {what} yet"
    lacking = needed & ~int(msg.flags)
    return f"{what}: no valid {_bit_names(_FLAG_ENUMS[what], lacking)}" if lacking else None


def _warn_hover(ctx: Context, name: str) -> None:
    v = ctx.services.param_try(name, tick=ctx.tick)
    if v is not None and math.isfinite(v) and abs(v - ctx.hover_fraction) > HOVER_MISMATCH_WARN:
        ctx.say(
            f"warning: {name} = {v:.3f} but the nominal model hovers at thrust {ctx.hover_fraction:.3f} "
            "(check mass, b, omega_max of --vehicle, docs/porting.md)"
        )


PROFILES: dict[str, type[AutopilotProfile]] = {
    "sim": SimProfile,
    "px4": Px4Profile,
    "ardupilot": ArduPilotProfile,
}
PROFILE_NAMES = tuple(PROFILES)


def get_profile(name: str) -> AutopilotProfile:
    """The profile called ``name``; ValueError naming the valid ones otherwise."""
    try:
        return PROFILES[name]()
    except KeyError:
        raise ValueError(f"unknown autopilot {name!r}; valid: {', '.join(PROFILE_NAMES)}") from None
