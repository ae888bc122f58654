"""Disturbances (sim_vehicle.disturbance): lumped profile, wind direction, Dryden, gusts, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.disturbance import (
    LUMPED_AMPLITUDE,
    TURB_COEF_LEN,
    W20,
    dryden_coefficients,
    dryden_intensity,
    lumped_coefficients,
    mean_wind_nwu,
)
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.params import SimConfig, VehicleParams
from sim_vehicle.sensors import NOISE_STD, measure

P = VehicleParams()
MG = P.mass * P.g


def lumped_trace(seed: int, scale: float = 1.0, seconds: float = 20.0, every: float = 0.05):
    v = Vehicle(P, SimConfig(disturbance="thesis", seed=seed, disturbance_scale=scale))
    out = [v.disturbance_now()]
    for _ in range(int(seconds / every)):
        v.step(np.zeros(4), every)
        out.append(v.disturbance_now())
    return np.array(out)


def test_lumped_profile_is_seeded_bounded_and_all_channels_active():
    a, b, c = lumped_trace(3), lumped_trace(3), lumped_trace(4)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.all(np.abs(a) <= 1.5 * LUMPED_AMPLITUDE + 1e-12)
    assert np.all(a.std(axis=0) > 0.05 * LUMPED_AMPLITUDE)


def test_lumped_profile_is_continuous_and_slowly_varying():
    a = lumped_trace(7, seconds=10.0, every=0.01)
    # |dΔ/dt| ≤ Σ a_k ω_k A ≤ 2π · 0.3 Hz · A: the step between 10 ms samples is tiny
    assert np.all(np.abs(np.diff(a, axis=0)) <= 2 * math.pi * 0.3 * LUMPED_AMPLITUDE * 0.01 * 1.01)


def test_lumped_scale_multiplies_and_none_is_zero():
    assert np.allclose(lumped_trace(3, scale=2.0), 2.0 * lumped_trace(3), rtol=1e-12, atol=1e-12)
    rng = np.random.default_rng(0)
    assert not lumped_coefficients(SimConfig(), rng).any()


def test_lumped_disturbance_is_matched_into_the_accelerations():
    cfg = SimConfig(disturbance="thesis", seed=2)
    v = Vehicle(P, cfg)
    s = np.zeros(12)
    s[4] = 50.0
    v.state = s
    d0 = v.disturbance_now()
    dt = 1e-4
    v.step(np.array([MG, 0, 0, 0]), dt)
    # one step from rest: velocity/rate change = Δ·dt to first order (Eq. 4.17-4.22)
    rates = v.state[[1, 3, 5, 7, 9, 11]] / dt
    assert np.allclose(rates, d0, rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize(
    "from_deg, expected", [(0.0, (-1.0, 0.0)), (90.0, (0.0, 1.0)), (180.0, (1.0, 0.0)), (270.0, (0.0, -1.0))]
)
def test_mean_wind_blows_from_the_given_direction(from_deg, expected):
    v = mean_wind_nwu(2.0, from_deg)
    assert np.allclose(v, [2 * expected[0], 2 * expected[1], 0.0], atol=1e-12)


def test_dryden_low_altitude_scales_follow_mil_f_8785c():
    it = dryden_intensity("moderate", 50 * 0.3048)
    h = 50.0
    assert it.sigma_w == pytest.approx(0.1 * 30 * 0.514444)
    assert it.sigma_u == pytest.approx(it.sigma_w / (0.177 + 0.000823 * h) ** 0.4)
    assert it.L_w == pytest.approx(h * 0.3048)
    assert it.L_u == pytest.approx(h / (0.177 + 0.000823 * h) ** 1.2 * 0.3048)
    assert dryden_intensity("light", 0.0).L_w == pytest.approx(10 * 0.3048)  # clamped to 10 ft
    assert W20["severe"] > W20["moderate"] > W20["light"]


@pytest.mark.parametrize("severity", ["light", "moderate", "severe"])
def test_discrete_dryden_filters_have_exactly_the_spec_variance(severity):
    c = dryden_coefficients(severity, 20.0, 6.0, 1e-3, 0.3)
    assert c.shape == (TURB_COEF_LEN,)
    it = dryden_intensity(severity, 20.0)
    assert c[1] ** 2 + c[2] ** 2 == pytest.approx(1.0)  # AR(1) keeps unit variance
    for j, L, sigma in ((4, it.L_v, it.sigma_v), (13, it.L_w, it.sigma_w)):
        a = 6.0 / L
        p_inf = np.diag([1 / (4 * a**3), 1 / (4 * a)])
        phi = c[j : j + 4].reshape(2, 2)
        chol = np.array([[c[j + 4], 0.0], [c[j + 5], c[j + 6]]])
        cvec = c[j + 7 : j + 9]
        assert np.allclose(phi @ p_inf @ phi.T + chol @ chol.T, p_inf, rtol=1e-9, atol=1e-15)
        assert cvec @ p_inf @ cvec == pytest.approx(sigma**2, rel=1e-9)


def test_dryden_turbulence_sample_statistics():
    # Vehicle on the ground (held), 10 m/s mean wind, 1 ms steps; 600 s of wind samples at 20 Hz.
    cfg = SimConfig(dt=1e-3, seed=9, wind_speed=10.0, wind_dir_deg=0.0, turbulence="moderate")
    v = Vehicle(P, cfg)
    samples = []
    for _ in range(12000):
        v.step(np.zeros(4), 0.05)
        samples.append(v.wind_now())
    w = np.array(samples) - mean_wind_nwu(10.0, 0.0)
    it = dryden_intensity("moderate", 0.0)
    var = w.var(axis=0)
    # wind from the north: turbulence u axis = −x, v axis = −y, w axis = z
    for k, sigma in enumerate((it.sigma_u, it.sigma_v, it.sigma_w)):
        assert 0.6 * sigma**2 < var[k] < 1.5 * sigma**2, (k, var[k], sigma**2)
    assert abs(w.mean(axis=0)[2]) < 0.2 * it.sigma_w


def test_gusts_are_one_cosine_pulses_bounded_by_the_amplitude():
    cfg = SimConfig(seed=4, gusts=True, gust_amplitude=3.0)
    v = Vehicle(P, cfg)
    mags = []
    for _ in range(1200):
        v.step(np.zeros(4), 0.05)
        mags.append(np.linalg.norm(v.wind_now()))
    mags = np.array(mags)
    assert mags.max() <= 3.0 + 1e-9
    assert mags.max() > 1.0  # at least one gust in 60 s (mean interval 8 s)
    assert np.all(np.abs(np.diff(mags)) < 3.0 * math.pi * 0.05)  # continuous (|dv/dt| ≤ πa/D)
    assert (mags == 0.0).any()  # calm between gusts


def test_sensor_noise_is_seeded_scaled_and_exact_at_zero():
    s = np.arange(12.0)
    assert np.array_equal(measure(s, np.random.default_rng(1), 0.0), s)
    a = measure(s, np.random.default_rng(1), 2.0)
    b = measure(s, np.random.default_rng(1), 2.0)
    assert np.array_equal(a, b) and not np.array_equal(a, s)
    rng = np.random.default_rng(2)
    draws = np.array([measure(s, rng, 1.0) for _ in range(4000)]) - s
    assert np.allclose(draws.std(axis=0), NOISE_STD, rtol=0.1)
    with pytest.raises(ValueError):
        measure(s, rng, -1.0)
