"""Property tests of quadlink/frames.py: round trips and known physical cases (NED/FRD <-> NWU/FLU)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlink import frames

settings.register_profile("quadlink", deadline=None, max_examples=200)
settings.load_profile("quadlink")

finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
angle = st.floats(-math.pi + 1e-6, math.pi - 1e-6)
tilt = st.floats(-1.3, 1.3)  # keep away from the Euler singularity at ±π/2
rate = st.floats(-10.0, 10.0)


def rot_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll), body → world, the same convention in either frame pair."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def quat_rotate(q: tuple[float, float, float, float], v: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return r @ v


def thrust_dir_model(phi: float, theta: float, psi: float) -> np.ndarray:
    """R·e3 of Eq. 3.20, verbatim from the thesis (model frame, NWU)."""
    return np.array(
        [
            math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi),
            math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi),
            math.cos(phi) * math.cos(theta),
        ]
    )


states = st.tuples(finite, finite, finite, finite, finite, finite, tilt, rate, tilt, rate, angle, rate).map(
    lambda t: np.array(t, dtype=float)
)


# ---------------------------------------------------------------- round trips
@given(states)
def test_state_round_trip_model_ned_model(s):
    back = frames.model_state_from_ned(frames.ned_from_model_state(s))
    np.testing.assert_allclose(back, s, rtol=1e-9, atol=1e-9)


@given(st.tuples(finite, finite, finite))
def test_vector_reflections_are_involutions(v):
    assert frames.ned_to_model_vec(frames.model_to_ned_vec(v)) == tuple(float(c) for c in v)
    assert frames.frd_to_model_body(frames.model_to_frd_body(v)) == tuple(float(c) for c in v)


@given(angle, tilt, angle)
def test_quaternion_euler_round_trip(roll, pitch, yaw):
    q = frames.quat_from_euler(roll, pitch, yaw)
    assert abs(sum(c * c for c in q) - 1.0) < 1e-12
    r2, p2, y2 = frames.euler_from_quat(q)
    assert abs(frames.wrap_pi(r2 - roll)) < 1e-9
    assert abs(p2 - pitch) < 1e-9
    assert abs(frames.wrap_pi(y2 - yaw)) < 1e-9


@given(angle, tilt, angle)
def test_quaternion_matches_zyx_rotation_matrix(roll, pitch, yaw):
    q = frames.quat_from_euler(roll, pitch, yaw)
    for axis in np.eye(3):
        np.testing.assert_allclose(quat_rotate(q, axis), rot_zyx(roll, pitch, yaw) @ axis, atol=1e-12)


@given(tilt, tilt, rate, rate, rate)
def test_euler_rate_conversions_are_inverse(phi, theta, p, q, r):
    e = frames.euler_rates_from_body_rates(phi, theta, p, q, r)
    back = frames.body_rates_from_euler_rates(phi, theta, *e)
    np.testing.assert_allclose(
        back, (p, q, r), atol=1e-8 * (1 + abs(p) + abs(q) + abs(r)) / math.cos(theta) ** 2
    )


@given(angle)
def test_wrap_pi_range_and_equivalence(a):
    w = frames.wrap_pi(a + 4 * math.pi)
    assert -math.pi <= w < math.pi
    assert abs(math.sin(w) - math.sin(a)) < 1e-9 and abs(math.cos(w) - math.cos(a)) < 1e-9


def test_euler_from_quat_rejects_zero_and_nan():
    for bad in [(0.0, 0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0, 1.0)]:
        try:
            frames.euler_from_quat(bad)
        except ValueError:
            continue
        raise AssertionError(f"accepted {bad}")


# ------------------------------------------------------- known physical cases
@given(st.floats(0.01, 100.0))
def test_climbing_is_negative_ned_z(h):
    s = np.zeros(12)
    s[frames.Z] = h  # model z up
    s[frames.ZD] = 1.0  # climbing
    ned = frames.ned_from_model_state(s)
    assert ned.pos_ned[2] < 0 and ned.vel_ned[2] < 0
    assert frames.model_state_from_ned(ned)[frames.Z] == h


def test_north_is_north_and_east_is_negative_model_y():
    assert frames.ned_to_model_vec((3.0, 0.0, 0.0)) == (3.0, 0.0, 0.0)
    assert frames.ned_to_model_vec((0.0, 2.0, 0.0)) == (0.0, -2.0, 0.0)  # east → −y (NWU)


@given(st.floats(0.01, 1.2))
def test_positive_model_roll_is_positive_ned_roll_and_pushes_east(phi):
    s = np.zeros(12)
    s[frames.PHI] = phi
    ned = frames.ned_from_model_state(s)
    assert ned.roll == phi > 0
    # Physically: right side down (FRD roll > 0) tilts the thrust to the east (NED +y).
    thrust_ned = frames.model_to_ned_vec(tuple(thrust_dir_model(phi, 0.0, 0.0)))
    assert thrust_ned[1] > 0


@given(st.floats(0.01, 1.2))
def test_positive_model_pitch_is_nose_down_and_pushes_north(theta):
    # Model θ > 0 about +y (left), right-hand rule: nose down, NED pitch < 0, thrust tilts north.
    ned = frames.ned_from_model_state(np.array([0, 0, 0, 0, 0, 0, 0, 0, theta, 0, 0, 0], dtype=float))
    assert ned.pitch < 0
    assert thrust_dir_model(0.0, theta, 0.0)[0] > 0


def test_yaw_north_to_east_is_positive_ned_yaw():
    # Heading east: the FRD body x axis points to NED +y; MAVLink yaw is +π/2, model ψ is −π/2.
    q = frames.quat_from_euler(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(quat_rotate(q, np.array([1.0, 0, 0])), [0, 1, 0], atol=1e-12)
    phi, theta, psi = frames.euler_ned_to_model(0.0, 0.0, math.pi / 2)
    assert psi == -math.pi / 2
    nose_model = np.array([math.cos(psi), math.sin(psi), 0.0])  # FLU x axis in NWU
    np.testing.assert_allclose(frames.model_to_ned_vec(tuple(nose_model)), (0, 1, 0), atol=1e-12)


@given(tilt, tilt, angle)
def test_setpoint_quaternion_points_thrust_as_the_model_does(phi, theta, psi):
    """The SET_ATTITUDE_TARGET quaternion rotates FRD −z (thrust) onto the model's R·e3 (Eq. 3.20) in NED."""
    q = frames.attitude_model_to_ned_quat(phi, theta, psi)
    up_body_in_ned = quat_rotate(q, np.array([0.0, 0.0, -1.0]))
    expected = frames.model_to_ned_vec(tuple(thrust_dir_model(phi, theta, psi)))
    np.testing.assert_allclose(up_body_in_ned, expected, atol=1e-12)


@given(tilt, tilt, angle)
def test_model_rotation_is_the_reflected_ned_rotation(phi, theta, psi):
    """R_ned = T R_model T with T = diag(1, −1, −1) (frames.py docstring)."""
    t = np.diag([1.0, -1.0, -1.0])
    roll, pitch, yaw = frames.euler_model_to_ned(phi, theta, psi)
    np.testing.assert_allclose(rot_zyx(roll, pitch, yaw), t @ rot_zyx(phi, theta, psi) @ t, atol=1e-12)


@given(rate, rate, rate)
def test_torques_flip_like_body_rates(u2, u3, u4):
    tx, ty, tz = frames.torques_model_to_frd(u2, u3, u4)
    assert (tx, ty, tz) == (u2, -u3, -u4)
    # A positive model yaw torque (CCW seen from above, z up) is a negative FRD yaw torque (z down).
    assert frames.torques_model_to_frd(0.0, 0.0, 1.0)[2] == -1.0
    # A positive roll torque is positive in both (x axes coincide).
    assert frames.torques_model_to_frd(1.0, 0.0, 0.0)[0] == 1.0


@given(tilt, tilt, angle, rate, rate, rate)
def test_body_rates_flip_and_euler_rates_follow(phi, theta, psi, p, q, r):
    """FRD body rates → model: p same, q, r negated; the model Euler rates then match Eq. 3.4 in NED."""
    s = frames.NedSample((0, 0, 0), (0, 0, 0), *frames.euler_model_to_ned(phi, theta, psi), p, q, r)
    m = frames.model_state_from_ned(s)
    roll, pitch, yaw = frames.euler_model_to_ned(phi, theta, psi)
    rd, pd, yd = frames.euler_rates_from_body_rates(roll, pitch, p, q, r)
    np.testing.assert_allclose([m[frames.PHID], m[frames.THETAD], m[frames.PSID]], [rd, -pd, -yd], atol=1e-8)
