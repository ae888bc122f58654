"""The autopilot as a pure class (no sockets): modes, arming, failsafes, crash model, staleness,
auto-disarm, the stream-owner rules and the personalities' mode encodings (against pymavlink's
own tables), and the crash model against the real physics."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sim_vehicle.autopilot import Airframe, Autopilot, Mode, SetpointArbiter, fly_ticks  # noqa: E402
from sim_vehicle.commands import ActuatorSetpoint, decode_attitude_target  # noqa: E402
from sim_vehicle.dynamics import Vehicle  # noqa: E402
from sim_vehicle.param_table import ParamTable  # noqa: E402
from sim_vehicle.params import SimConfig, VehicleParams  # noqa: E402
from sim_vehicle.personality import PERSONALITIES  # noqa: E402

P = VehicleParams()
AIRFRAME = Airframe(P.mass, P.g, (P.Ix, P.Iy, P.Iz))
GROUND = np.zeros(12)
AIR = np.zeros(12)
AIR[4] = 3.0
LEVEL = decode_attitude_target([1.0, 0.0, 0.0, 0.0], (0, 0, 0), 0.5, 0b111)


def make(personality: str = "sim", **params: float) -> Autopilot:
    pers = PERSONALITIES[personality]
    table = ParamTable(pers.specs(P))
    for k, v in params.items():
        assert table.set(k, v) is None, k
    return Autopilot(AIRFRAME, table, pers.names, pers.behaviour)


class Touchdown:
    def __init__(self, count: int, vertical_speed: float, tilt: float = 0.0) -> None:
        self.count, self.vertical_speed, self.tilt, self.max_tilt = count, vertical_speed, tilt, tilt


def stream(ap: Autopilot, sp, t0: float, n: int = 3, period: float = 0.1) -> float:
    for i in range(n):
        ap.setpoint_received(sp, t0 + i * period)
    return t0 + (n - 1) * period


def test_offboard_needs_a_stream_then_failsafe_hover_land_disarm():
    ap = make()
    assert not ap.set_mode(Mode.OFFBOARD, None, 0.0, 0.0, GROUND).accepted
    ap.setpoint_received(LEVEL, 0.0)
    assert not ap.set_mode(Mode.OFFBOARD, None, 0.1, 0.1, GROUND).accepted  # one setpoint is no stream
    ap.setpoint_received(LEVEL, 0.7)
    assert not ap.set_mode(Mode.OFFBOARD, None, 0.75, 0.75, GROUND).accepted  # 0.7 s apart: < 2 Hz
    t = stream(ap, LEVEL, 0.8)
    assert ap.arm(True, False, landed=True, clock=t).accepted
    assert ap.set_mode(Mode.OFFBOARD, None, t, t, GROUND).accepted
    assert ap.update(1.0, 1.0, AIR, landed=False) == []  # took off
    assert ap.update(t + 0.95, t + 0.95, AIR, landed=False) == []  # within COM_OF_LOSS_T = 1 s
    ev = ap.update(t + 1.05, t + 1.05, AIR, landed=False)
    assert ap.mode == Mode.FAILSAFE_HOVER and ap.failsafe and "hovering" in ev[0].text
    assert ap.hold_pos == (0.0, 0.0, 3.0)
    ap.update(t + 3.9, t + 3.9, AIR, landed=False)
    assert ap.mode == Mode.FAILSAFE_HOVER
    ev = ap.update(t + 4.1, t + 4.1, AIR, landed=False)  # SIM_FS_HOVER_T = 3 s
    assert ap.mode == Mode.LAND and ap.failsafe and ev[0].text == "Failsafe: landing"
    ap.update(10.0, 10.0, GROUND, landed=True)
    ap.update(11.9, 11.9, GROUND, landed=True)
    assert ap.armed  # COM_DISARM_LAND = 2 s on the ground first
    ev = ap.update(12.0, 12.0, GROUND, landed=True)
    assert not ap.armed and ap.mode == Mode.STANDBY and not ap.failsafe and ev[0].text == "Landed: disarmed"


def test_arming_rules_and_disarm_leaves_offboard():
    ap = make()
    assert not ap.arm(True, False, landed=False, clock=0).accepted  # only on the ground
    assert ap.arm(True, False, landed=True, clock=0).accepted
    t = stream(ap, LEVEL, 0.0)
    assert ap.set_mode(Mode.OFFBOARD, None, t, t, GROUND).accepted
    ap.update(0.5, t, AIR, landed=False)
    assert not ap.arm(False, False, landed=False, clock=t).accepted  # disarm in the air needs force
    d = ap.arm(False, True, landed=False, clock=t)
    assert d.accepted and "forced" in d.event.text
    assert not ap.armed and ap.mode == Mode.STANDBY  # a forced disarm leaves OFFBOARD
    # re-armed on the ground it does not fly offboard: STANDBY on the ground idles, rotors stopped
    assert ap.arm(True, False, landed=True, clock=t).accepted
    ap.setpoint_received(ActuatorSetpoint(np.array([20.0, 0.5, 0, 0])), t)
    ap.update(1.0, t, GROUND, landed=True)
    assert ap.mode == Mode.STANDBY and not ap.u.any()
    assert not ap.set_mode(Mode.FAILSAFE_HOVER, None, t, 1.0, GROUND).accepted  # vehicle-entered only
    ap.disarm()
    assert not ap.set_mode(Mode.LAND, None, t, 1.0, GROUND).accepted  # LAND while disarmed


def test_arming_refused_without_estimate_with_each_personalitys_prefix():
    for name, prefix in (("sim", "Preflight Fail: "), ("px4", "Preflight Fail: "), ("ardupilot", "PreArm: ")):
        ap = make(name)
        ap.estimate_valid = False
        d = ap.arm(True, False, landed=True, clock=0.0)
        assert not d.accepted and d.event.text.startswith(prefix), (name, d)


def test_crash_on_hard_touchdown_and_tilted_touchdown_refuses_arming_until_reset():
    ap = make()
    assert ap.arm(True, False, landed=True, clock=0).accepted
    ap.update(0.1, 0.1, AIR, landed=False)
    assert ap.update(0.2, 0.2, GROUND, landed=True, contact=Touchdown(1, 1.0)) == []  # a landing
    assert not ap.crashed
    ev = ap.update(0.3, 0.3, GROUND, landed=True, contact=Touchdown(2, 6.0))
    assert ap.crashed and not ap.armed and ev[0].severity == 0 and ev[0].text.startswith("Crash: impact 6.0")
    assert not ap.u.any()
    assert ap.update(0.4, 0.4, GROUND, landed=True, contact=Touchdown(2, 6.0)) == []  # reported once
    d = ap.arm(True, False, landed=True, clock=0.5)
    assert not d.accepted and d.event.text.startswith("Arming denied: crashed")
    ap.reset()  # a reboot
    assert not ap.crashed and ap.arm(True, False, landed=True, clock=0.0).accepted
    ap2 = make()
    ap2.update(0.1, 0.1, GROUND, landed=True, contact=Touchdown(1, 0.5, tilt=math.radians(70)))
    assert ap2.crashed and "tilt 70" in ap2.crash_text
    ap3 = make(SIM_CRASH_SPEED=8.0)  # the threshold is a parameter
    ap3.update(0.1, 0.1, GROUND, landed=True, contact=Touchdown(1, 6.0))
    assert not ap3.crashed


def test_flip_in_the_air_is_a_crash():
    ap = make()
    assert ap.arm(True, False, landed=True, clock=0).accepted
    s = AIR.copy()
    s[6] = 1.0  # 57° roll: flying, not flipped
    assert ap.update(0.1, 0.1, s, landed=False) == [] and ap.armed
    s[6] = 1.7  # 97°: the thrust axis is below the horizon
    ev = ap.update(0.2, 0.2, s, landed=False)
    assert ap.crashed and not ap.armed and "flipped" in ev[0].text


def test_stale_actuator_setpoint_holds_level_at_hover_thrust():
    ap = make()
    assert ap.arm(True, False, landed=True, clock=0).accepted
    sp = ActuatorSetpoint(np.array([15.0, 0.8, -0.4, 0.1]))
    t = stream(ap, sp, 0.0)
    assert ap.set_mode(Mode.OFFBOARD, None, t, t, AIR).accepted
    s = AIR.copy()
    s[6], s[10] = 0.2, 0.3
    assert ap.update(t + 0.04, t + 0.04, s, landed=False) == []
    np.testing.assert_array_equal(ap.u, sp.u)  # fresh: applied as commanded
    ev = ap.update(t + 0.06, t + 0.06, s, landed=False)  # SIM_SP_STALE_T = 0.05 s
    assert ap.stale and ev[0].text.startswith("Offboard setpoint stale")
    assert ap.u[0] == pytest.approx(P.mass * P.g)  # hover thrust
    assert ap.u[1] < 0 and abs(ap.u[3]) < 1e-9  # rolls back to level, holds yaw 0.3
    assert ap.update(t + 0.07, t + 0.07, s, landed=False) == []  # announced once
    assert ap.mode == Mode.OFFBOARD  # the offboard-loss timer is still running
    ap.setpoint_received(sp, t + 0.08)
    ap.update(t + 0.08, t + 0.08, s, landed=False)
    assert not ap.stale and np.array_equal(ap.u, sp.u)
    # in lockstep the offboard clock stands still during a step: a fresh setpoint is one constant command
    assert ap.steady_for(t + 0.08) == pytest.approx(0.05)


def test_auto_disarm_after_landing_and_without_take_off():
    ap = make()
    assert ap.arm(True, False, landed=True, clock=0.0).accepted
    ap.update(0.0, 9.9, GROUND, landed=True)
    assert ap.armed
    ev = ap.update(0.0, 10.0, GROUND, landed=True)  # COM_DISARM_PRFLT = 10 s (offboard clock)
    assert not ap.armed and ev[0].text == "Auto-disarm: no take-off"
    ap = make(COM_DISARM_PRFLT=-1)
    assert ap.arm(True, False, landed=True, clock=0.0).accepted
    ap.update(0.0, 100.0, GROUND, landed=True)
    assert ap.armed  # disabled
    ap.update(1.0, 100.0, AIR, landed=False)  # took off
    ap.update(5.0, 100.0, GROUND, landed=True)
    ap.update(6.9, 100.0, GROUND, landed=True)
    assert ap.armed
    ev = ap.update(7.0, 100.0, GROUND, landed=True)  # COM_DISARM_LAND = 2 s after landing
    assert not ap.armed and ev[0].text == "Landed: disarmed"
    ap = make("ardupilot")  # DISARM_DELAY = 10 s for both
    assert ap.arm(True, False, landed=True, clock=0.0).accepted
    ap.update(0.0, 10.0, GROUND, landed=True)
    assert not ap.armed


def test_setpoint_arbiter_owner_resend_and_stamps():
    arb = SetpointArbiter()
    a, b = ("a", 1, 191), ("b", 1, 191)
    assert arb.classify(a, 0, 0.0, 1.0, 0) == "apply"  # first valid setpoint: a owns the stream
    arb.applied(0)
    assert arb.classify(b, 4000, 0.0, 1.0, 4000) == "not_stream_owner"
    assert arb.classify(a, 0, 0.01, 1.0, 4000) == "resend"  # same stamp: idempotent
    assert arb.classify(a, 8000, 0.01, 1.0, 4000) == "future_stamp"  # not computed from any observation
    assert arb.classify(a, 4000, 0.02, 1.0, 4000) == "apply"
    arb.applied(4000)
    assert arb.classify(a, 0, 0.03, 1.0, 8000) == "stale_stamp"
    assert arb.classify(b, 8000, 1.2, 1.0, 8000) == "apply"  # a silent > COM_OF_LOSS_T: released
    assert arb.owner == b
    arb.release()  # on disarm
    assert arb.owner is None and arb.classify(a, None, 1.3, 1.0, 8000) == "apply"  # real time: no stamps


def test_px4_offboard_loss_action_and_ardupilot_guided_timeout():
    for action, mode in ((5, Mode.STANDBY), (4, Mode.LAND)):
        ap = make("px4", COM_OBL_RC_ACT=action)
        assert ap.arm(True, False, landed=True, clock=0.0).accepted
        t = stream(ap, LEVEL, 0.0)
        assert ap.set_mode(Mode.OFFBOARD, None, t, t, GROUND).accepted
        ap.update(0.5, t, AIR, landed=False)
        ap.update(t + 1.1, t + 1.1, AIR, landed=False)
        assert ap.mode == mode and ap.failsafe, action
    ap = make("ardupilot")
    assert ap.arm(True, False, landed=True, clock=0.0).accepted
    assert ap.set_mode(Mode.OFFBOARD, None, 0.0, 0.0, GROUND).accepted  # GUIDED_NOGPS: no stream needed
    tilted = decode_attitude_target([math.cos(0.15), math.sin(0.15), 0, 0], (0, 0, 0), 0.5, 0b111)
    ap.setpoint_received(tilted, 0.0)
    s = AIR.copy()
    ap.update(1.0, 2.9, s, landed=False)
    assert ap.u[1] > 0  # rolls towards 0.3 rad
    ev = ap.update(1.0, 3.1, s, landed=False)  # GUID_TIMEOUT = 3 s: level, hold altitude, same mode
    assert ap.mode == Mode.OFFBOARD and "Guided timeout" in ev[0].text
    assert abs(ap.u[1]) < 1e-9 and ap.u[0] == pytest.approx(P.mass * P.g)


def test_ardupilot_thrust_is_a_climb_rate_unless_guid_options_bit_3():
    s = AIR.copy()
    s[5] = 0.0
    for thrust, sign in ((0.5, 0), (1.0, 1), (0.0, -1)):
        ap = make("ardupilot")
        assert ap.arm(True, False, landed=True, clock=0.0).accepted
        ap.set_mode(Mode.OFFBOARD, None, 0.0, 0.0, GROUND)
        ap.setpoint_received(decode_attitude_target([1, 0, 0, 0], (0, 0, 0), thrust, 0b111), 0.0)
        ap.update(1.0, 0.1, s, landed=False)
        assert np.sign(round(ap.u[0] - P.mass * P.g, 6)) == sign, thrust  # 0.5 holds altitude
    ap = make("ardupilot", GUID_OPTIONS=8)
    assert ap.arm(True, False, landed=True, clock=0.0).accepted
    ap.set_mode(Mode.OFFBOARD, None, 0.0, 0.0, GROUND)
    ap.setpoint_received(decode_attitude_target([1, 0, 0, 0], (0, 0, 0), 0.25, 0b111), 0.0)
    ap.update(1.0, 0.1, s, landed=False)
    assert ap.u[0] == pytest.approx(0.25 * ap.settings.scales[0])  # thrust as thrust


def test_mode_encodings_agree_with_pymavlink():
    px4, ardu, sim = PERSONALITIES["px4"], PERSONALITIES["ardupilot"], PERSONALITIES["sim"]
    flags = mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    for mode, name in ((Mode.OFFBOARD, "OFFBOARD"), (Mode.LAND, "LAND"), (Mode.STANDBY, "LOITER")):
        assert mavutil.interpret_px4_mode(flags, px4.custom_mode(mode, None)) == name
        base, main, sub = mavutil.px4_map[name]
        assert px4.mode_request(main, sub)[0] == mode
        assert px4.mode_request_packed(px4.custom_mode(mode, None))[0] == mode
    for mode, name in ((Mode.OFFBOARD, "GUIDED_NOGPS"), (Mode.LAND, "LAND"), (Mode.STANDBY, "STABILIZE")):
        number = ardu.custom_mode(mode, None)
        assert mavutil.mode_mapping_acm[number] == name
        assert ardu.mode_request(number)[0] == mode
    assert ardu.mode_request(mavutil.mode_mapping_byname(mavutil.mavlink.MAV_TYPE_QUADROTOR)["LOITER"]) == (
        Mode.STANDBY,
        5,
    )
    assert px4.mode_request(1) is None and ardu.mode_request(3) is None  # MANUAL, AUTO: not emulated
    assert [sim.custom_mode(m, None) for m in Mode] == [0, 1, 2, 3]
    assert {p.mav_autopilot for p in (sim, px4, ardu)} == {
        mavutil.mavlink.MAV_AUTOPILOT_GENERIC,
        mavutil.mavlink.MAV_AUTOPILOT_PX4,
        mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    }


@pytest.mark.parametrize("drop, crashed", [(0.3, False), (2.5, True)])
def test_crash_model_with_the_real_physics(drop, crashed):
    """Dropped from ``drop`` metres with the motors off: 2.4 m/s at touchdown is a landing, 7 m/s a
    crash (SIM_CRASH_SPEED = 3 m/s), whichever touchdown report the physics gives."""
    v = Vehicle(VehicleParams(), SimConfig())
    s = np.zeros(12)
    s[4] = drop
    v.state = s
    ap = make()
    events = []
    fly_ticks(v, ap, int(1.5 / v.config.dt), 10, None, events.extend)
    assert ap.crashed == crashed, [e.text for e in events]
    assert any(e.text.startswith("Crash") for e in events) == crashed
