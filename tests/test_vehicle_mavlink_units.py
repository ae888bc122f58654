"""Unit tests of the vehicle's MAVLink-side logic without sockets: setpoint decoding (ranges,
quaternions, frames), the inner loops in closed loop with the real physics, the impairment model
and the parameter table (the autopilot itself: tests/test_vehicle_mavlink_autopilot.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.commands import (
    ActuatorSetpoint,
    AttitudeSetpoint,
    decode_actuator_target,
    decode_attitude_target,
)
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.impairment import ImpairmentConfig, LinkImpairment
from sim_vehicle.inner_loop import AttitudeGains, HoldGains, attitude_torques, hold_command
from sim_vehicle.param_table import ParamTable, actuator_scales, f32
from sim_vehicle.params import SimConfig, VehicleParams
from sim_vehicle.personality import PERSONALITIES

P = VehicleParams()
SCALES = actuator_scales(P)
STATE0 = np.zeros(12)


def table() -> ParamTable:
    return ParamTable(PERSONALITIES["sim"].specs(P))


def test_actuator_target_scaling_and_frames():
    sp = decode_actuator_target([0.5, 0.25, -0.5, 0.6, 0, 0, 0, 0], 0, SCALES)
    assert isinstance(sp, ActuatorSetpoint)
    # FRD → FLU: roll unchanged, pitch and yaw change sign (docs/architecture.md)
    np.testing.assert_allclose(sp.u, [0.6 * SCALES[0], 0.5 * SCALES[1], -0.25 * SCALES[2], 0.5 * SCALES[3]])
    assert decode_actuator_target([math.nan, 0, 0, 0.5], 0, SCALES) == "non_finite"
    assert decode_actuator_target([0, 0, 0, 1.5], 0, SCALES) == "out_of_range"
    assert decode_actuator_target([0, 0, 0, -0.1], 0, SCALES) == "out_of_range"
    assert decode_actuator_target([1.2, 0, 0, 0.5], 0, SCALES) == "out_of_range"
    assert decode_actuator_target([0, 0, 0, 0.5], 1, SCALES) == "unsupported_group"
    # the torque scales are the authority about hover of Eq. 3.23 (two rotors up, two down)
    f_max, f_hover = P.b * P.omega_max**2, P.mass * P.g / 4
    assert SCALES[0] == pytest.approx(4 * f_max)
    assert SCALES[1] == pytest.approx(4 * P.l / math.sqrt(2) * (f_max - f_hover))


def _q(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def test_attitude_target_decoding():
    sp = decode_attitude_target(_q(0.1, 0.2, 0.3), (0.5, 0.6, 0.7), 0.4, 0)
    assert isinstance(sp, AttitudeSetpoint)
    np.testing.assert_allclose(sp.angles, (0.1, -0.2, -0.3), atol=1e-12)  # model φ, θ, ψ
    np.testing.assert_allclose(sp.body_rates, (0.5, -0.6, -0.7))
    assert sp.thrust == pytest.approx(0.4) and sp.attitude_used and all(sp.rate_used)  # kept normalised
    q = [x * 1.0005 for x in _q(0.1, 0, 0)]  # within tolerance: normalised
    assert isinstance(decode_attitude_target(q, (0, 0, 0), 0.4, 0), AttitudeSetpoint)
    q = [x * 1.01 for x in _q(0.1, 0, 0)]
    assert decode_attitude_target(q, (0, 0, 0), 0.4, 0) == "non_unit_quaternion"
    assert decode_attitude_target([math.inf, 0, 0, 0], (0, 0, 0), 0.4, 0) == "non_finite"
    assert decode_attitude_target(_q(0, 0, 0), (0, 0, 0), 1.2, 0) == "out_of_range"
    assert decode_attitude_target(_q(0, 0, 0), (99, 0, 0), 0.5, 0) == "out_of_range"
    assert decode_attitude_target(_q(0, 0, 0), (0, 0, 0), 0.5, 32) == "unsupported_type_mask"
    # ignored fields may hold anything (even NaN)
    sp = decode_attitude_target([math.nan] * 4, (math.nan, 0.2, math.nan), math.nan, 128 | 64 | 1 | 4)
    assert isinstance(sp, AttitudeSetpoint) and not sp.attitude_used and sp.thrust is None
    assert sp.rate_used == (False, True, False) and sp.body_rates == (0.0, -0.2, -0.0)
    # a setpoint that ignores every field commands nothing: not a live stream
    assert (
        decode_attitude_target([math.nan] * 4, (0, 0, 0), math.nan, 128 | 64 | 1 | 2 | 4) == "empty_setpoint"
    )


def _fly(vehicle: Vehicle, seconds: float, law) -> None:
    for _ in range(int(round(seconds / 1e-3))):
        vehicle.step(law(vehicle.state), 1e-3)


@pytest.mark.parametrize("motor_tau", [0.0, 0.02])
def test_position_hold_recovers_from_a_tilted_start(motor_tau):
    """The failsafe hold (1 kHz inner tick, real physics) levels a 0.4 rad roll, 0.3 rad pitch start
    and settles on its hold point; also with a 20 ms motor lag."""
    params = VehicleParams(motor_tau=motor_tau)
    v = Vehicle(params, SimConfig())
    s = np.zeros(12)
    s[4], s[6], s[8], s[7] = 3.0, 0.4, -0.3, 1.0
    v.state = s
    hold = (0.0, 0.0, 3.0)
    ag, hg, scales = AttitudeGains(), HoldGains(), actuator_scales(params)

    def law(st):
        u1, phi_d, theta_d = hold_command(st, hold, None, params.mass, params.g, hg)
        tau = attitude_torques(st, (phi_d, theta_d, 0.0), (0, 0, 0), (True,) * 3, (P.Ix, P.Iy, P.Iz), ag)
        return np.array([min(u1, scales[0]), *np.clip(tau, -np.array(scales[1:]), np.array(scales[1:]))])

    _fly(v, 8.0, law)
    st = v.state
    assert not v.landed and st[4] > 2.0
    assert math.dist((st[0], st[2], st[4]), hold) < 0.05
    assert max(abs(st[6]), abs(st[8])) < 0.01 and max(abs(st[1]), abs(st[3]), abs(st[5])) < 0.02


def test_attitude_loop_tracks_step():
    """Roll/pitch/yaw steps: ωn = 12 rad/s, ζ = 1 → within 2 % after ~0.6 s; yaw (ωn = 5) after 1.5 s."""
    v = Vehicle(VehicleParams(ideal_actuators=True), SimConfig())
    s = np.zeros(12)
    s[4] = 5.0
    v.state = s
    target = (0.2, -0.15, 0.6)
    hover = P.mass * P.g

    def law(st):
        tau = attitude_torques(st, target, (0, 0, 0), (True,) * 3, (P.Ix, P.Iy, P.Iz), AttitudeGains())
        return np.array([hover / (math.cos(st[6]) * math.cos(st[8])), *tau])

    _fly(v, 0.6, law)
    assert abs(v.state[6] - 0.2) < 0.004 and abs(v.state[8] + 0.15) < 0.003
    _fly(v, 1.0, law)
    assert abs(v.state[10] - 0.6) < 0.012


def test_impairment_is_seeded():
    cfg = ImpairmentConfig(loss=0.3, latency_ms=10.0, jitter_ms=5.0)

    def run(seed):
        imp = LinkImpairment(cfg, np.random.default_rng(seed))
        out = []
        for i in range(2000):
            out += imp.submit(i * 1e-3, i)
            out += imp.release(i * 1e-3)
        return out + imp.release(10.0), imp.dropped

    a, da = run(5)
    b, db = run(5)
    c, _ = run(6)
    assert a == b and da == db and a != c
    assert 0.25 < da / 2000 < 0.35 and len(a) + da == 2000
    passthrough = LinkImpairment(ImpairmentConfig(), np.random.default_rng(0))
    assert passthrough.submit(0.0, "x") == ["x"]


def test_param_table_validation():
    t = table()
    assert t.set("COM_OF_LOSS_T", 2.0) is None and t["COM_OF_LOSS_T"] == 2.0
    assert "finite" in t.set("COM_OF_LOSS_T", math.nan)
    assert "outside" in t.set("SIM_U1_MAX", -1.0)
    assert "unknown" in t.set("NOPE", 1.0)
    assert t["COM_OF_LOSS_T"] == 2.0 and len(t.names()) == len(set(t.names())) == len(t)
    assert all(len(n) <= 16 for n in t.names())
    # values are float32 (what PARAM_VALUE carries) and the documented maxima are settable as float32
    assert t.set("SIM_LOCKSTEP_DT", f32(0.1)) is None and t["SIM_LOCKSTEP_DT"] == f32(0.1)
    assert t.set("POS_TILT_MAX", f32(1.2)) is None and t["POS_TILT_MAX"] == f32(1.2)
    assert "outside" in t.set("POS_TILT_MAX", 1.2001)
    # gains that LAND and the hold need have non-zero minimums
    for name in (
        "POS_KD_Z",
        "POS_KP_Z",
        "POS_KP_XY",
        "POS_KD_XY",
        "ATT_KP_RP",
        "ATT_KD_RP",
        "ATT_KP_Y",
        "ATT_KD_Y",
    ):
        assert "outside" in t.set(name, 0.0), name
        assert t.spec(name).lo > 0
    # actuator scales and the lockstep step are locked while armed; read-only values always
    assert "locked" in t.set("SIM_U1_MAX", 10.0, armed=True) and t["SIM_U1_MAX"] == f32(SCALES[0])
    assert "locked" in t.set("SIM_LOCKSTEP_DT", 0.01, armed=True)
    assert t.set("COM_OF_LOSS_T", 3.0, armed=True) is None
    assert "read-only" in t.set("SIM_LOCKSTEP", 1.0)
    assert "whole number" in t.set("SYSID_MYGCS", 2.5)
