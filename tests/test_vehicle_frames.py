"""Vehicle-side frame conversion (sim_vehicle.frames): property tests against the physics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle import frames
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.params import SimConfig, VehicleParams

angle = st.floats(-math.pi + 1e-3, math.pi - 1e-3)
tilt = st.floats(-1.4, 1.4)  # away from the Euler singularity at |θ| = π/2
rate = st.floats(-5.0, 5.0)
val = st.floats(-100.0, 100.0)
P = VehicleParams()


def thrust_dir_model(phi: float, theta: float, psi: float) -> np.ndarray:
    """R·e3 of Eq. 3.16 (model frame)."""
    cf, sf, ct, st_, cp, sp = (
        math.cos(phi),
        math.sin(phi),
        math.cos(theta),
        math.sin(theta),
        math.cos(psi),
        math.sin(psi),
    )
    return np.array([cf * st_ * cp + sf * sp, cf * st_ * sp - sf * cp, cf * ct])


@settings(max_examples=300, deadline=None)
@given(st.tuples(val, val, val, val, val, val, angle, rate, tilt, rate, angle, rate))
def test_state_round_trip_through_mavlink_frames(s):
    s = np.array(s)
    back = frames.state_from_telemetry(frames.telemetry_from_state(s))
    assert np.allclose(back[:10], s[:10], atol=1e-9)
    assert abs(frames.wrap_pi(back[10] - s[10])) < 1e-9
    assert back[11] == pytest.approx(s[11], abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(angle, tilt, angle)
def test_quaternion_matches_euler_and_thrust_axis(phi, theta, psi):
    tm = frames.telemetry_from_state(np.array([0, 0, 0, 0, 0, 0, phi, 0, theta, 0, psi, 0.0]))
    q = tm.quat
    assert sum(c * c for c in q) == pytest.approx(1.0)
    r, p, y = frames.euler_from_quat(q)
    assert abs(frames.wrap_pi(r - tm.roll)) < 1e-9 and p == pytest.approx(tm.pitch, abs=1e-9)
    assert abs(frames.wrap_pi(y - tm.yaw)) < 1e-9
    # the thrust axis: −z_FRD rotated into NED must be Eq. 3.16's R·e3 reflected into NED
    up_ned = -frames.rotate_by_quat(q, (0.0, 0.0, 1.0))
    assert np.allclose(up_ned, frames.ned_from_model_vec(thrust_dir_model(phi, theta, psi)), atol=1e-9)
    assert frames.model_attitude_from_ned_quat(q) == pytest.approx((phi, theta, psi), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(angle, tilt, rate, rate, rate)
def test_body_rates_and_euler_rates_are_inverse(phi, theta, p, q, r):
    e = frames.euler_rates_from_body_rates(phi, theta, p, q, r)
    assert frames.body_rates_from_euler_rates(phi, theta, *e) == pytest.approx((p, q, r), abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(val, val, val)
def test_vector_and_torque_reflections(a, b, c):
    assert frames.model_from_ned_vec(frames.ned_from_model_vec((a, b, c))) == (a, b, c)
    assert frames.flu_from_frd(frames.frd_from_flu((a, b, c))) == (a, b, c)
    assert frames.model_torques_from_frd(a, b, c) == (a, -b, -c)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.01, 20.0))
def test_climbing_is_negative_ned_z(vz):
    tm = frames.telemetry_from_state(np.array([0, 0, 0, 0, 5.0, vz, 0, 0, 0, 0, 0, 0]))
    assert tm.vel_ned[2] == -vz < 0 and tm.pos_ned[2] == -5.0


@settings(max_examples=25, deadline=None)
@given(st.floats(0.02, 1.0), st.floats(0.5, 1.5))
def test_positive_roll_with_thrust_accelerates_east(phi, thrust_ratio):
    v = Vehicle(P, SimConfig())
    s = np.zeros(12)
    s[4], s[6] = 10.0, phi
    v.state = s
    u = np.array([thrust_ratio * P.mass * P.g, 0.0, 0.0, 0.0])
    v.step(u, 0.0)
    tm = frames.telemetry_from_state(v.state)
    acc_ned = frames.ned_from_model_vec(tuple(v.acceleration()))
    assert tm.roll == phi
    assert acc_ned[1] > 0.0  # east
    assert acc_ned[1] == pytest.approx(math.sin(phi) * thrust_ratio * P.g, rel=1e-9)


def test_positive_pitch_nose_up_in_ned_accelerates_backwards():
    # NED pitch +0.2 (nose up) = model θ = −0.2 → thrust tilts aft → −north acceleration
    phi, theta, psi = frames.model_euler_from_ned(0.0, 0.2, 0.0)
    v = Vehicle(P, SimConfig())
    s = np.zeros(12)
    s[4], s[6], s[8], s[10] = 10.0, phi, theta, psi
    v.state = s
    v.step(np.array([P.mass * P.g, 0, 0, 0]), 0.0)
    assert frames.ned_from_model_vec(tuple(v.acceleration()))[0] < 0.0


@settings(max_examples=200, deadline=None)
@given(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0))
def test_any_attitude_is_reported_in_canonical_ranges_as_the_same_rotation(phi, theta, psi):
    roll, pitch, yaw = frames.ned_euler_from_model(phi, theta, psi)
    assert -math.pi <= roll <= math.pi and -math.pi / 2 <= pitch <= math.pi / 2 and -math.pi <= yaw < math.pi
    q_raw = np.array(frames.quat_from_euler(phi, -theta, -psi))
    q_out = np.array(frames.quat_from_euler(roll, pitch, yaw))
    assert abs(abs(q_raw @ q_out) - 1.0) < 1e-9  # same rotation (q and −q)


def test_yaw_is_wrapped_and_bad_quaternions_rejected():
    tm = frames.telemetry_from_state(np.array([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 3 * math.pi, 0.0]))
    assert -math.pi <= tm.yaw < math.pi
    for bad in ((0, 0, 0, 0), (math.nan, 0, 0, 1), (math.inf, 0, 0, 0)):
        with pytest.raises(ValueError):
            frames.euler_from_quat(bad)
