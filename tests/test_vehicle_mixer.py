"""Control allocation (sim_vehicle.mixer): Eq. 3.19/3.23 round trip and saturation priorities."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle.mixer import Mixer
from sim_vehicle.params import VehicleParams

P = VehicleParams()
MIX = Mixer.from_params(P)
speeds = st.lists(st.floats(0.0, P.omega_max), min_size=4, max_size=4).map(np.array)
finite = st.floats(-1e3, 1e3, allow_nan=False)
commands = st.tuples(finite, finite, finite, finite).map(np.array)


def test_allocation_matches_eq_3_19_and_3_23():
    w = np.array([300.0, 310.0, 320.0, 330.0])
    f = P.b * w**2
    m = P.d * w**2
    a = P.l / np.sqrt(2.0)
    expected = [
        f.sum(),
        a * (-f[0] + f[1] + f[2] - f[3]),
        a * (f[0] + f[1] - f[2] - f[3]),
        -m[0] + m[1] - m[2] + m[3],
    ]
    assert np.allclose(MIX.forward(w), expected, rtol=1e-12)


@settings(max_examples=200, deadline=None)
@given(speeds)
def test_round_trip_within_limits(w):
    res = MIX.mix(MIX.forward(w))
    assert not res.saturated
    assert np.allclose(res.rotor_speeds**2, w**2, atol=1e-6 * P.omega_max**2)
    assert np.allclose(res.applied_u, MIX.forward(w))


@settings(max_examples=300, deadline=None)
@given(commands)
def test_any_command_gives_speeds_within_limits_and_consistent_u(u):
    res = MIX.mix(u)
    assert np.all(res.rotor_speeds >= 0.0) and np.all(res.rotor_speeds <= P.omega_max * (1 + 1e-12))
    assert np.allclose(res.applied_u, MIX.forward(res.rotor_speeds), rtol=1e-9, atol=1e-12)
    # torques are only ever reduced, never reversed (up to rounding, 1e-9 N·m)
    for k in (1, 2, 3):
        assert res.applied_u[k] * np.sign(u[k]) >= -1e-9
        assert abs(res.applied_u[k]) <= abs(u[k]) + 1e-9
    if 0.0 <= u[0] <= MIX.u1_max:
        assert res.applied_u[0] == pytest.approx(u[0], rel=1e-9, abs=1e-9)  # thrust has priority


def test_yaw_is_given_up_before_thrust_roll_and_pitch():
    hover = P.mass * P.g
    u = np.array([hover, 0.3, -0.2, 1.0])  # far more yaw torque than the rotors can make
    res = MIX.mix(u)
    assert res.saturated
    assert np.allclose(res.applied_u[:3], u[:3], rtol=1e-9)
    assert 0.0 < res.applied_u[3] < u[3]


def test_roll_pitch_scaled_together_when_they_do_not_fit():
    hover = P.mass * P.g
    u = np.array([hover, 20.0, 10.0, 0.0])
    res = MIX.mix(u)
    assert res.applied_u[0] == pytest.approx(hover)
    assert res.applied_u[1] / res.applied_u[2] == pytest.approx(2.0)
    assert res.applied_u[1] < 20.0


def test_thrust_is_clamped_to_the_rotor_range():
    assert MIX.mix(np.array([-5.0, 0, 0, 0])).applied_u[0] == 0.0
    top = MIX.mix(np.array([1e3, 0, 0, 0]))
    assert top.applied_u[0] == pytest.approx(4 * P.b * P.omega_max**2)
    assert np.allclose(top.rotor_speeds, P.omega_max)


def test_default_full_thrust_is_twice_hover():
    assert MIX.u1_max == pytest.approx(2.0 * P.mass * P.g)


def test_ideal_mix_applies_command_exactly():
    u = np.array([100.0, 1.0, -1.0, 0.5])
    res = MIX.mix_ideal(u)
    assert np.array_equal(res.applied_u, u) and not res.saturated
    assert np.all(res.rotor_speeds >= 0.0)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(0.0, 2.2 * P.mass * P.g),
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-0.3, 0.3),
)
def test_saturation_keeps_as_much_roll_pitch_then_yaw_as_any_feasible_scaling(u1, u2, u3, u4):
    # brute force over a grid of (β, α): none keeps more roll/pitch than the mixer, and at the
    # mixer's β none keeps more yaw
    res = MIX.mix(np.array([u1, u2, u3, u4]))
    inv = MIX.allocation_inv
    base = inv[:, 0] * min(u1, MIX.u1_max)
    rp = inv[:, 1] * u2 + inv[:, 2] * u3
    yaw = inv[:, 3] * u4
    grid = np.linspace(0.0, 1.0, 201)
    w2 = base + grid[:, None, None] * rp + grid[None, :, None] * yaw
    ok = np.all((w2 >= -1e-9) & (w2 <= MIX.w2_max * (1 + 1e-12)), axis=2)
    best_beta = grid[np.flatnonzero(ok.any(axis=1)).max()]
    beta = res.applied_u[1] / u2 if abs(u2) > 1e-3 else (res.applied_u[2] / u3 if abs(u3) > 1e-3 else 1.0)
    assert beta >= best_beta - 1e-6
    if abs(u4) > 1e-3:
        alpha = res.applied_u[3] / u4
        w2b = base + beta * rp + grid[:, None] * yaw
        feasible = np.flatnonzero(np.all((w2b >= -1e-6) & (w2b <= MIX.w2_max * (1 + 1e-9)), axis=1))
        if feasible.size:  # (at a boundary β the feasible α may fall between grid points)
            assert alpha >= grid[feasible.max()] - 1e-6
