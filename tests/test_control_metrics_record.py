"""Metrics against hand values, and the flight record's .npz round trip."""

from __future__ import annotations

import numpy as np
import pytest

from quadlink.control.api import AttitudeCommand, ControlOutput
from quadlink.metrics import compute_metrics, format_metrics
from quadlink.record import FlightRecord, RecordFileError
from quadlink.reference import RefSample


def _record(n=5, dt=0.5, with_truth=False):
    rec = FlightRecord({"hover_thrust": 10.0})
    for i in range(n):
        st = np.zeros(12)
        st[0] = 1.0  # x error 1 m
        st[10] = 0.5 * (-1) ** i  # yaw error ±0.5
        ref = RefSample(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0)
        u = np.array([10.0 + (i % 2), 0.1 * i, 0.0, -0.2])
        out = ControlOutput(u, AttitudeCommand(0.0, 0.0, 0.0, u[0]), {"gains": np.full(6, i), "s": 0.1 * i})
        truth = st.copy()
        truth[0] = 0.5  # the true x error is half the measured one
        rec.append(i * dt, st, ref, out, truth if with_truth else None)
    return rec


def test_metrics_hand_values():
    m = compute_metrics(_record())
    # five samples held 0.5 s each: ∫|e_x| = 2.5, ITAE = Σ t·|e|·dt = 0.5·(0+0.5+1+1.5+2) = 2.5
    assert m.axes["x"].iae == pytest.approx(2.5) and m.axes["x"].itae == pytest.approx(2.5)
    assert m.axes["x"].rmse == pytest.approx(1.0) and m.axes["y"].iae == 0.0
    assert m.axes["yaw"].rmse == pytest.approx(0.5)
    # U1 about hover 10 N: 0,1,0,1,0 → ∫U² = 1.0, ∫|U| = 1.0, TV = 4
    assert m.inputs["U1"].energy == pytest.approx(1.0) and m.inputs["U1"].chattering == pytest.approx(4.0)
    assert m.inputs["U2"].chattering == pytest.approx(0.4) and m.inputs["U4"].effort == pytest.approx(0.5)
    assert m.duration == pytest.approx(2.5)
    text = format_metrics({"a": m, "b": m}, markdown=True)
    assert "| a | x | 2.5 | 2.5 | 1 |" in text and "chattering" in text and "∫\\|U\\|dt" in text


def test_metrics_score_the_true_state_when_the_record_has_it():
    measured, scored = compute_metrics(_record()), compute_metrics(_record(with_truth=True))
    assert measured.source == "measured" and scored.source == "truth"
    assert scored.axes["x"].iae == pytest.approx(0.5 * measured.axes["x"].iae)
    also = compute_metrics(_record(with_truth=True), source="measured")
    assert also.axes["x"].iae == pytest.approx(measured.axes["x"].iae)
    with pytest.raises(ValueError, match="no true state"):
        compute_metrics(_record(), source="truth")


def test_diagnostics_keys_are_recorded_whatever_they_are():
    rec = FlightRecord()
    ref = RefSample(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0)
    rec.append(0.0, np.zeros(12), ref, ControlOutput(None, AttitudeCommand(0.1, 0.2, 0.3, 9.0), {"i_x": 1.0}))
    rec.append(0.1, np.zeros(12), ref, ControlOutput(np.ones(4), None, {"i_x": 2.0, "w": np.arange(3.0)}))
    assert rec.diag("i_x").tolist() == [1.0, 2.0]
    assert np.isnan(rec.diag("w")[0]).all() and rec.w[1].tolist() == [0.0, 1.0, 2.0]
    assert np.isnan(rec.u[0]).all() and rec.att[0].tolist() == [0.1, 0.2, 0.3, 9.0]
    assert np.isnan(rec.att[1]).all() and not rec.has_truth()


def test_record_roundtrip(tmp_path):
    rec = _record(3000, with_truth=True)  # forces buffer growth
    rec.extra["disturbance"] = np.ones((3000, 6))
    p = tmp_path / "flight.npz"
    rec.to_npz(p)
    back = FlightRecord.from_npz(p)
    assert len(back) == 3000 and back.meta == rec.meta
    for k in ("t", "state", "truth", "ref", "u", "att", "gains", "s", "saturated"):
        assert np.array_equal(getattr(back, k), getattr(rec, k))
    assert set(back.diagnostics) == {"gains", "s"}
    assert np.array_equal(back.extra["disturbance"], rec.extra["disturbance"])
    with pytest.raises(RecordFileError, match="not found"):
        FlightRecord.from_npz(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("junk")
    with pytest.raises(RecordFileError):
        FlightRecord.from_npz(tmp_path / "junk.npz")
