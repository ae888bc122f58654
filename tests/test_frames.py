"""Frames on both sides (quadlink/frames.py, sim_vehicle/frames.py): identical modules, inverse of each
other across the wire, checked against scipy's Rotation as the oracle, and against the physics.

The two modules are the same file (each process converts at its own boundary, docs/architecture.md);
every property test runs on both.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import quadlink.frames as qframes
import sim_vehicle.frames as vframes
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.params import SimConfig, VehicleParams

settings.register_profile("frames", deadline=None, max_examples=200)
settings.load_profile("frames")

BOTH = pytest.mark.parametrize("frames", [qframes, vframes], ids=["quadlink", "sim_vehicle"])
finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
angle = st.floats(-math.pi + 1e-6, math.pi - 1e-6)
tilt = st.floats(-1.3, 1.3)  # away from the Euler singularity at |θ| = π/2
rate = st.floats(-10.0, 10.0)
states = st.tuples(finite, finite, finite, finite, finite, finite, tilt, rate, tilt, rate, angle, rate).map(
    lambda t: np.array(t, dtype=float)
)
RX_PI = np.diag([1.0, -1.0, -1.0])  # world and body change of axes between NWU/FLU and NED/FRD


def thrust_dir_model(phi: float, theta: float, psi: float) -> np.ndarray:
    """R·e3 of Eq. 3.16/3.20, verbatim from the thesis (model frame, NWU)."""
    cf, sf, ct, s_t, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                               math.cos(psi), math.sin(psi))  # fmt: skip
    return np.array([cf * s_t * cp + sf * sp, cf * s_t * sp - sf * cp, cf * ct])


def scipy_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(w, x, y, z) of Rz(yaw)·Ry(pitch)·Rx(roll) from scipy (intrinsic Z-Y-X)."""
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return np.array([w, x, y, z])


def same_rotation(q1, q2) -> bool:
    return abs(abs(float(np.dot(q1, q2))) - 1.0) < 1e-9


# ------------------------------------------------------------------------ the two modules
def test_the_two_modules_are_the_same_file():
    root = Path(__file__).resolve().parents[1]
    assert (root / "quadlink" / "frames.py").read_text() == (root / "sim_vehicle" / "frames.py").read_text()


@given(states)
def test_vehicle_telemetry_is_read_back_exactly_by_the_companion(s):
    """What sim_vehicle puts on the wire (NED/FRD), quadlink turns back into the same model state."""
    back = qframes.model_state_from_ned(vframes.ned_state_from_model(s))
    np.testing.assert_allclose(back[:10], s[:10], rtol=1e-9, atol=1e-9)
    assert abs(qframes.wrap_pi(back[10] - s[10])) < 1e-9
    assert back[11] == pytest.approx(s[11], abs=1e-8)


@given(tilt, tilt, angle)
def test_companion_setpoint_quaternion_is_read_back_by_the_vehicle(phi, theta, psi):
    got = vframes.model_euler_from_ned_quat(qframes.ned_quat_from_model(phi, theta, psi))
    assert got[:2] == pytest.approx((phi, theta), abs=1e-9)
    assert abs(qframes.wrap_pi(got[2] - psi)) < 1e-9


@given(rate, rate, rate)
def test_companion_torques_are_read_back_by_the_vehicle(u2, u3, u4):
    assert vframes.flu_from_frd(qframes.frd_from_flu((u2, u3, u4))) == (u2, u3, u4)


# ------------------------------------------------------------------------ scipy as the oracle
@BOTH
@given(angle, tilt, angle)
def test_quaternion_matches_scipy(frames, roll, pitch, yaw):
    q = np.array(frames.quat_from_euler(roll, pitch, yaw))
    assert same_rotation(q, scipy_quat(roll, pitch, yaw))
    r2, p2, y2 = frames.euler_from_quat(tuple(q))
    assert abs(frames.wrap_pi(r2 - roll)) < 1e-9 and abs(p2 - pitch) < 1e-9
    assert abs(frames.wrap_pi(y2 - yaw)) < 1e-9


@BOTH
@given(tilt, tilt, angle)
def test_model_rotation_is_rx_pi_conjugate_of_the_ned_rotation(frames, phi, theta, psi):
    """R_ned = Rx(π)·R_model·Rx(π) (the docstring's change of axes), with scipy's matrices."""
    roll, pitch, yaw = frames.ned_euler_from_model(phi, theta, psi)
    r_ned = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    r_model = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    np.testing.assert_allclose(r_ned, RX_PI @ r_model @ RX_PI, atol=1e-12)
    assert np.linalg.det(RX_PI) == 1.0  # a rotation, not a reflection


@BOTH
@given(tilt, tilt, angle)
def test_setpoint_quaternion_points_thrust_as_the_model_does(frames, phi, theta, psi):
    """The quaternion rotates FRD −z (thrust) onto the model's R·e3 (Eq. 3.20) seen in NED."""
    q = frames.ned_quat_from_model(phi, theta, psi)
    up_in_ned = frames.rotate_by_quat(q, (0.0, 0.0, -1.0))
    np.testing.assert_allclose(up_in_ned, frames.ned_from_model(tuple(thrust_dir_model(phi, theta, psi))),
                               atol=1e-12)  # fmt: skip
    xyzw = Rotation.from_quat([q[1], q[2], q[3], q[0]]).apply([0.0, 0.0, -1.0])
    np.testing.assert_allclose(up_in_ned, xyzw, atol=1e-12)


@BOTH
@given(tilt, tilt, rate, rate, rate)
def test_euler_rates_match_the_angular_velocity_of_scipy(frames, phi, theta, p, q, r):
    """Eq. 3.3/3.4: integrating the Euler rates for a tiny step gives the rotation of ω = (p, q, r)."""
    psi, h = 0.3, 1e-6
    e = frames.euler_rates_from_body_rates(phi, theta, p, q, r)
    r0 = Rotation.from_euler("ZYX", [psi, theta, phi])
    r1 = Rotation.from_euler("ZYX", [psi + h * e[2], theta + h * e[1], phi + h * e[0]])
    omega_body = (r0.inv() * r1).as_rotvec() / h
    np.testing.assert_allclose(omega_body, (p, q, r), atol=1e-4 * (1 + abs(p) + abs(q) + abs(r)))
    back = frames.body_rates_from_euler_rates(phi, theta, *e)
    np.testing.assert_allclose(
        back, (p, q, r), atol=1e-8 * (1 + abs(p) + abs(q) + abs(r)) / math.cos(theta) ** 2
    )


# ------------------------------------------------------------------------ round trips, ranges
@BOTH
@given(states)
def test_state_round_trip(frames, s):
    back = frames.model_state_from_ned(frames.ned_state_from_model(s))
    np.testing.assert_allclose(back[:10], s[:10], rtol=1e-9, atol=1e-9)
    assert abs(frames.wrap_pi(back[10] - s[10])) < 1e-9


@BOTH
@given(st.tuples(finite, finite, finite))
def test_axis_changes_are_involutions(frames, v):
    f = tuple(float(c) for c in v)
    assert frames.model_from_ned(frames.ned_from_model(v)) == f
    assert frames.flu_from_frd(frames.frd_from_flu(v)) == f
    assert frames.frd_from_flu(v) == (f[0], -f[1], -f[2])


@BOTH
@given(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0))
def test_any_attitude_is_reported_in_canonical_ranges_as_the_same_rotation(frames, phi, theta, psi):
    roll, pitch, yaw = frames.ned_euler_from_model(phi, theta, psi)
    assert -math.pi <= roll <= math.pi and -math.pi / 2 <= pitch <= math.pi / 2 and -math.pi <= yaw < math.pi
    assert same_rotation(scipy_quat(phi, -theta, -psi), scipy_quat(roll, pitch, yaw))


@BOTH
@given(angle)
def test_wrap_pi_range_and_equivalence(frames, a):
    w = frames.wrap_pi(a + 4 * math.pi)
    assert -math.pi <= w < math.pi
    assert abs(math.sin(w) - math.sin(a)) < 1e-9 and abs(math.cos(w) - math.cos(a)) < 1e-9
    arr = frames.wrap_pi(np.array([a, a + 2 * math.pi]))
    assert arr.shape == (2,) and np.all((-math.pi <= arr) & (arr < math.pi))


@BOTH
def test_bad_quaternions_are_rejected(frames):
    for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (math.inf, 0.0, 0.0, 0.0)):
        with pytest.raises(ValueError):
            frames.euler_from_quat(bad)


# ------------------------------------------------------------------------ known physical cases
@BOTH
@given(st.floats(0.01, 100.0))
def test_climbing_is_negative_ned_z(frames, h):
    s = np.zeros(12)
    s[frames.Z], s[frames.ZD] = h, 1.0  # model z up, climbing
    ned = frames.ned_state_from_model(s)
    assert ned.pos[2] == -h < 0 and ned.vel[2] < 0


@BOTH
def test_north_east_and_heading(frames):
    assert frames.model_from_ned((3.0, 0.0, 0.0)) == (3.0, 0.0, 0.0)
    assert frames.model_from_ned((0.0, 2.0, 0.0)) == (0.0, -2.0, 0.0)  # east → −y (NWU)
    # Heading east: MAVLink yaw +π/2, model ψ = −π/2; the FLU nose points to NED +y.
    psi = frames.model_euler_from_ned(0.0, 0.0, math.pi / 2)[2]
    assert psi == -math.pi / 2
    nose = frames.ned_from_model((math.cos(psi), math.sin(psi), 0.0))
    np.testing.assert_allclose(nose, (0, 1, 0), atol=1e-12)
    # A positive model yaw torque (CCW seen from above, z up) is a negative FRD yaw torque.
    assert frames.frd_from_flu((0.0, 0.0, 1.0))[2] == -1.0


P = VehicleParams()


@settings(max_examples=25)
@given(st.floats(0.02, 1.0), st.floats(0.5, 1.5))
def test_positive_roll_with_thrust_accelerates_east(phi, thrust_ratio):
    v = Vehicle(P, SimConfig())
    s = np.zeros(12)
    s[4], s[6] = 10.0, phi
    v.state = s
    v.step(np.array([thrust_ratio * P.mass * P.g, 0.0, 0.0, 0.0]), 0.0)
    ned = vframes.ned_state_from_model(v.state)
    acc_ned = vframes.ned_from_model(tuple(v.acceleration()))
    assert ned.roll == phi
    assert acc_ned[1] == pytest.approx(math.sin(phi) * thrust_ratio * P.g, rel=1e-9) and acc_ned[1] > 0


def test_positive_ned_pitch_is_nose_up_and_accelerates_backwards():
    phi, theta, psi = vframes.model_euler_from_ned(0.0, 0.2, 0.0)  # nose up = model θ < 0
    v = Vehicle(P, SimConfig())
    s = np.zeros(12)
    s[4], s[6], s[8], s[10] = 10.0, phi, theta, psi
    v.state = s
    v.step(np.array([P.mass * P.g, 0, 0, 0]), 0.0)
    assert vframes.ned_from_model(tuple(v.acceleration()))[0] < 0.0
