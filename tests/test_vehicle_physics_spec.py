"""The compiled physics kernel (sim_vehicle.dynamics) against its plain-numpy specification
(sim_vehicle.physics_spec): random states, inputs, parameters, disturbance and wind settings.

Both are called on the same inputs: the kernel's derivative (Eq. 3.39 + Δ + drag + rotor lag), its
lumped Δ and wind update, and one whole kernel step (``integrate`` with n = 1: wind update, RK4
stages, ground rest, touchdown, the next step's rest) against :func:`physics_spec.step`.  They must
agree to round-off; a sign, a missing term, a swapped index or a changed ground rule fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from sim_vehicle import dynamics as kern
from sim_vehicle import physics_spec as spec
from sim_vehicle.disturbance import (
    LUMPED_BIAS_TAU,
    LUMPED_WEIGHTS,
    WIND_AIR,
    WIND_STATE_LEN,
    WindModel,
    dryden_coefficients,
    lumped_coefficients,
)
from sim_vehicle.frames import PHI, PSI, THETA, ZD, Z
from sim_vehicle.mixer import Mixer
from sim_vehicle.params import SimConfig, VehicleParams

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def airframes(draw) -> VehicleParams:
    """Random but valid true parameters (any motor lag, ideal or limited actuators)."""
    return VehicleParams(
        mass=draw(finite(0.05, 5.0)),
        g=draw(finite(1.0, 12.0)),
        Ix=draw(finite(1e-4, 0.1)),
        Iy=draw(finite(1e-4, 0.1)),
        Iz=draw(finite(1e-4, 0.2)),
        Ir=draw(finite(1e-7, 1e-3)),
        b=draw(finite(1e-7, 1e-4)),
        d=draw(finite(1e-9, 1e-5)),
        l=draw(finite(0.03, 0.6)),
        motor_tau=draw(st.sampled_from([0.0, 0.003, 0.02, 0.1])),
        ideal_actuators=draw(st.booleans()),
        drag_coeff=draw(finite(0.0, 1.0)),
        mass_scale=draw(finite(0.7, 1.3)),
        inertia_scale=draw(finite(0.7, 1.3)),
        gear_max_speed=draw(finite(0.5, 5.0)),
        gear_max_tilt=draw(finite(0.1, 1.5)),
    )


@st.composite
def states(draw, z_lo: float = -0.02, z_hi: float = 50.0) -> np.ndarray:
    """(16,): Eq. 3.38 state (any attitude, fast rates) + rotor speeds."""
    rigid = [draw(finite(-20.0, 20.0)) for _ in range(12)]
    x = np.array(rigid + [draw(finite(0.0, 1500.0)) for _ in range(4)])
    x[Z] = draw(finite(z_lo, z_hi))
    for j in (PHI, THETA, PSI):
        x[j] = draw(finite(-math.pi, math.pi))
    return x


def inputs(draw) -> np.ndarray:
    return np.array([draw(finite(0.0, 60.0))] + [draw(finite(-2.0, 2.0)) for _ in range(3)])


def lumped(draw) -> np.ndarray | None:
    if not draw(st.booleans()):
        return None
    cfg = SimConfig(disturbance="thesis", disturbance_scale=draw(finite(0.0, 3.0)))
    return lumped_coefficients(cfg, np.random.default_rng(draw(st.integers(0, 2**32 - 1))))


def kernel_setup(p: VehicleParams, dt: float, wind_on: bool, mean: np.ndarray | None = None):
    """prm, allocation and a wind state for the kernel, wind source on or off."""
    cfg = SimConfig(dt=dt, wind_speed=1.0 if wind_on else 0.0)
    wind = WindModel(cfg, np.random.default_rng(0))
    if mean is not None:
        wind.mean = mean
    return kern.kernel_params(p, cfg, wind), Mixer.from_params(p).allocation, wind.update_every


def kernel_delta(coef: np.ndarray | None, t: float, dt: float) -> np.ndarray:
    """Δ(t) by the kernel's own routines."""
    coef = np.zeros((6, 10)) if coef is None else coef
    nsin = len(LUMPED_WEIGHTS)
    ph_s, ph_c = np.empty((6, nsin)), np.empty((6, nsin))
    kern.lumped_start(coef, t, ph_s, ph_c)
    delta = np.empty(6)
    kern.lumped_value(coef, math.exp(-t / LUMPED_BIAS_TAU), ph_s, delta)
    return delta


def assert_close(a, b, what: str, tol: float = 1e-11) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(1.0, float(np.max(np.abs(b))))
    assert np.allclose(a, b, rtol=tol, atol=tol * scale), f"{what}: {a} != {b}"


# ---- the derivative ------------------------------------------------------------------------------


@SETTINGS
@given(data=st.data(), p=airframes(), x=states())
def test_kernel_derivative_is_the_specification(data, p, x):
    draw = data.draw
    u_mix = inputs(draw)
    w_cmd = np.array([draw(finite(0.0, 1500.0)) for _ in range(4)])
    coef = lumped(draw)
    wind = np.array([draw(finite(-15.0, 15.0)) for _ in range(3)]) if draw(st.booleans()) else None
    t = draw(finite(0.0, 200.0))
    prm, A, _ = kernel_setup(p, 1e-4, wind is not None)
    xw = np.zeros(WIND_STATE_LEN)
    if wind is not None:
        xw[WIND_AIR : WIND_AIR + 3] = wind
    delta = kernel_delta(coef, t, 1e-4)
    assert_close(delta, spec.lumped_disturbance(t, coef), "lumped Δ")
    u = u_mix.copy()
    if spec.motor_lag(p) > 0.0:
        kern.rotor_thrust_torques(x, A, u)
    xdot = np.empty(16)
    cos_tilt = kern.derivative(x, u, delta, xw, prm, w_cmd, xdot)
    expected = spec.derivatives(t, x, u_mix, p, w_cmd=w_cmd, lumped=coef, wind=wind)
    assert_close(xdot, expected, "ẋ")
    assert cos_tilt == pytest.approx(spec.cos_tilt(x), abs=1e-15)


@SETTINGS
@given(p=airframes(), w=st.lists(finite(0.0, 2000.0), min_size=4, max_size=4))
def test_allocation_matrix_is_eq_3_19_and_3_23(p, w):
    w = np.array(w)
    assert_close(Mixer.from_params(p).forward(w), spec.thrust_and_torques(w, p), "U = A·W²", tol=1e-12)


# ---- one whole kernel step -----------------------------------------------------------------------


@st.composite
def wind_settings(draw):
    """(turbulence coefficients, noise row, gusts, mean) or None (no wind source on)."""
    if not draw(st.booleans()):
        return None
    severity = draw(st.sampled_from(["none", "light", "moderate", "severe"]))
    turb = dryden_coefficients(
        severity, draw(finite(0.0, 300.0)), draw(finite(0.0, 30.0)), 1e-3, draw(finite(-math.pi, math.pi))
    )
    noise = np.array([[draw(finite(-4.0, 4.0)) for _ in range(5)]])
    gusts = np.array(
        [
            [draw(finite(-3.0, 3.0)), draw(finite(1.0, 3.0)), *(draw(finite(-5.0, 5.0)) for _ in range(3))]
            for _ in range(draw(st.integers(0, 2)))
        ]
    ).reshape(-1, 5)
    mean = np.array([draw(finite(-10.0, 10.0)), draw(finite(-10.0, 10.0)), 0.0])
    return turb, noise, gusts, mean


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), p=airframes(), x=states(z_lo=-0.01, z_hi=0.05), wind=wind_settings())
def test_one_kernel_step_is_one_specification_step(data, p, x, wind):
    """Near the ground (z ∈ [−0.01, 0.05] m, any velocity): rests, lift-offs and touchdowns occur."""
    draw = data.draw
    u_mix = inputs(draw)
    w_cmd = np.array([draw(finite(0.0, 1500.0)) for _ in range(4)])
    coef = lumped(draw)
    dt = draw(st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3]))
    step0 = draw(st.integers(0, 100_000))
    broken = draw(st.booleans())
    air_cos = draw(finite(-1.0, 1.0))
    t0 = step0 * dt
    if wind is None:
        turb, noise, gusts, mean = np.zeros(24), np.zeros((0, 5)), np.zeros((0, 5)), np.zeros(3)
    else:
        turb, noise, gusts, mean = wind
    prm, A, every = kernel_setup(p, dt, wind is not None, mean)
    xw = np.zeros(WIND_STATE_LEN)
    xw[:5] = [draw(finite(-3.0, 3.0)) for _ in range(5)]
    xw[WIND_AIR : WIND_AIR + 3] = [draw(finite(-10.0, 10.0)) for _ in range(3)]
    gnd = np.zeros(kern.G_LEN)
    gnd[kern.G_BROKEN], gnd[kern.G_AIR_COS] = float(broken), air_cos

    # the specification: wind update at the step start when due, the step, the next step's rest
    air = xw[WIND_AIR : WIND_AIR + 3].copy()
    filters = xw[:5].copy()
    if wind is not None and step0 % every == 0:
        filters, air = spec.wind_update(xw[:5], turb, noise[0], gusts, t0, mean)
    v_wind = air if wind is not None else None
    x1, ground, touch, held = spec.step(
        t0, x, u_mix, p, dt, spec.Ground(broken, air_cos), w_cmd=w_cmd, lumped=coef, wind=v_wind
    )
    x_end, k_end, rests_end, ground_end = spec.settle(
        x1, spec.derivatives(t0 + dt, x1, u_mix, p, w_cmd=w_cmd, lumped=coef, wind=v_wind), ground
    )

    y, out = x.copy(), np.zeros(kern.OUT_LEN)
    lump = coef if coef is not None else np.zeros((6, 10))
    kern.integrate(y, 1, step0, prm, A, u_mix, w_cmd, lump, kern.lumped_trig(lump, dt),
                   xw, turb, noise, gusts, gnd, out)  # fmt: skip

    assert_close(y, x_end, "state after one step")
    assert_close(out[kern.OUT_DERIV : kern.OUT_DERIV + 16], k_end, "ẋ at the end")
    assert bool(out[kern.OUT_HELD]) == rests_end
    assert_close(xw[:5], filters, "turbulence filter state")
    assert_close(xw[WIND_AIR : WIND_AIR + 3], air, "air velocity")
    assert gnd[kern.G_BROKEN] == float(ground_end.broken)
    assert gnd[kern.G_AIR_COS] == pytest.approx(ground_end.air_cos, abs=1e-12)
    assert int(gnd[kern.G_COUNT]) == (touch is not None)
    if touch is not None:
        assert gnd[kern.G_T] == pytest.approx(t0 + dt, abs=1e-12)
        reported = gnd[[kern.G_VZ, kern.G_VH, kern.G_TILT, kern.G_MAX_TILT]]
        expected = [touch.vertical_speed, touch.horizontal_speed, touch.tilt, touch.max_tilt]
        assert_close(reported, expected, "impact")
        assert gnd[kern.G_HARD] == float(touch.hard)
    event("touchdown, hard" if touch is not None and touch.hard else "touchdown" if touch else "no touchdown")
    event("rests during the step" if held else "moves during the step")


def test_step_scenarios_cover_rest_touchdown_and_hard_impacts():
    """The random search above reaches every ground branch: check one of each explicitly."""
    p = VehicleParams()
    for vz, hard in ((-0.5, False), (-6.0, True)):  # gentle and hard touchdown within one step
        x = np.zeros(16)
        x[Z], x[ZD], x[PHI] = 1e-5, vz, 0.2
        x1, ground, touch, held = spec.step(0.0, x, np.zeros(4), p, 1e-4, w_cmd=np.zeros(4))
        assert touch is not None and touch.hard is hard and not held and x1[Z] == 0.0
        x_rest, _, rests, _ = spec.settle(x1, spec.derivatives(1e-4, x1, np.zeros(4), p), ground)
        assert rests and x_rest[ZD] == 0.0 and bool(x_rest[PHI] == 0.2) is hard
