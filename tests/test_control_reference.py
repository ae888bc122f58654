"""Reference trajectories: analytic derivatives, the thesis scenario's shape, bad names."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadlink.reference import REFERENCE_NAMES, make_reference, prefilter_ramp, prefilter_step


def _fd_check(ref, t, h=1e-5):
    a, b, c = ref.sample(t - h), ref.sample(t), ref.sample(t + h)
    assert np.allclose((c.pos - a.pos) / (2 * h), b.vel, atol=1e-5)
    assert np.allclose((c.vel - a.vel) / (2 * h), b.acc, atol=1e-4)
    assert (c.yaw - a.yaw) / (2 * h) == pytest.approx(b.yaw_rate, abs=1e-5)
    assert (c.yaw_rate - a.yaw_rate) / (2 * h) == pytest.approx(b.yaw_acc, abs=1e-4)


@pytest.mark.parametrize("name", REFERENCE_NAMES)
def test_analytic_derivatives(name):
    ref = make_reference(name)
    rng = np.random.default_rng(1)
    for t in rng.uniform(0.01, ref.duration, 40):
        if any(abs(t - k) < 1e-3 for k in (0, 5, 6, 8, 15, 20)):  # acceleration jumps at step starts
            continue
        _fd_check(ref, t)


def test_prefilter_closed_forms():
    y, yd, ydd = prefilter_step(0.0, 2.0)
    assert (y, yd, ydd) == (0.0, 0.0, 0.0)
    y, yd, _ = prefilter_step(50.0, 2.0)
    assert y == pytest.approx(1.0) and yd == pytest.approx(0.0, abs=1e-12)
    y, yd, ydd = prefilter_ramp(50.0, 1.0)
    assert y == pytest.approx(50.0 - 2.0) and yd == pytest.approx(1.0) and ydd == pytest.approx(0, abs=1e-12)


def test_thesis_scenario_shape():
    ref = make_reference("thesis")
    assert ref.duration == 100.0
    assert ref.sample(4.9).yaw == 0.0 and ref.sample(14.9).yaw == pytest.approx(1.0, abs=1e-3)
    assert ref.sample(25.0).yaw == pytest.approx(0.0, abs=1e-3)
    s19, s21 = ref.sample(19.9), ref.sample(21.0)
    assert s19.pos[0] == 0.0 and s19.pos[1] == 0.0 and s19.pos[2] == pytest.approx(2.0, abs=1e-3)  # hovering
    assert s21.pos[0] > 0.0 and s21.pos[1] < 0.0  # x rises first, y falls first
    assert ref.sample(100.0).pos[2] > ref.sample(30.0).pos[2] + 3.0  # a climb: a helix
    # a circle of radius 2 about (0, −2) once the phase ramp has settled
    for t in (40.0, 60.0, 90.0):
        p = ref.sample(t).pos
        assert math.hypot(p[0], p[1] + 2.0) == pytest.approx(2.0, abs=1e-9)


def test_bad_names_and_parameters():
    with pytest.raises(
        ValueError, match="unknown trajectory 'spiral'; valid: thesis, hover, circle, figure8, step"
    ):
        make_reference("spiral")
    with pytest.raises(ValueError, match="bad parameter"):
        make_reference("hover", radius=3)
    with pytest.raises(ValueError, match="finite"):
        make_reference("circle", radius=float("nan"))
    with pytest.raises(ValueError, match="duration must be > 0"):
        make_reference("hover", duration=0)
    assert make_reference("hover", duration=5).duration == 5
