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


@pytest.mark.parametrize("thrust_ratio", [1.6, 2.0, 2.5])
def test_torque_scales_definition_and_relation_to_the_controller(thrust_ratio):
    """SIM_U2_MAX = 4 (l/√2)(F_max − F_hover) (F_hover of the nominal mass), SIM_U4_MAX = 4 (d/b)(…);
    the controller's input_limits use (l/√2)·2F_max; the two agree exactly when full thrust is
    2 × hover.  For F_max ≤ 2 F_hover the roll scale is what the mixer delivers at hover thrust."""
    from quadlink.control.cascade import input_limits
    from quadlink.model import NominalModel
    from sim_vehicle.param_table import actuator_scales

    hover_speed = np.sqrt(P.mass * P.g / (4 * P.b))
    p = VehicleParams(omega_max=float(np.sqrt(thrust_ratio) * hover_speed))
    f_max, f_hover = p.b * p.omega_max**2, p.mass * p.g / 4
    u1, u2, u3, u4 = actuator_scales(p)
    a = p.l / np.sqrt(2)
    assert u1 == pytest.approx(4 * f_max)
    assert u2 == u3 == pytest.approx(4 * a * (f_max - f_hover))
    assert u4 == pytest.approx(4 * p.d / p.b * (f_max - f_hover))
    ctl = input_limits(NominalModel(omega_max=p.omega_max))
    same = thrust_ratio == 2.0
    assert (ctl[1] == pytest.approx(u2)) is same and (ctl[3] == pytest.approx(u4)) is same
    assert ctl[1] == pytest.approx(2 * a * f_max)
    res = Mixer.from_params(p).mix(np.array([4 * f_hover, u2, 0.0, 0.0]))
    delivered = res.applied_u[1]
    if thrust_ratio <= 2.0:
        assert delivered == pytest.approx(u2, rel=1e-9)
    else:  # the lower rotors reach 0 first: the scale over-states what hover thrust leaves
        assert delivered < u2
