"""The shipped weights (gains/weights): load without torch, reproduce the logged metrics, fly."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadlink.control.networks import (
    CHANNELS,
    METHODS,
    default_weights_dir,
    load_gains,
    load_online_rbf_gains,
)

WEIGHTS = default_weights_dir()
REPORT = WEIGHTS / "report.json"


@pytest.fixture(scope="module")
def report() -> dict:
    assert REPORT.is_file(), f"no shipped training report at {REPORT}"
    return json.loads(REPORT.read_text())


def test_shipped_files_are_small_and_complete(report: dict) -> None:
    for m in METHODS:
        f = WEIGHTS / f"{m}.npz"
        assert f.is_file() and f.stat().st_size < 200_000
        assert set(report["methods"][m]["channels"]) == set(CHANNELS)
    assert (WEIGHTS / "report.md").is_file()
    assert (WEIGHTS / "check_split.npz").stat().st_size < 400_000


def test_weights_load_and_evaluate_without_torch() -> None:
    code = (
        "import sys, json\n"
        "sys.modules['torch'] = None; sys.modules['gains'] = None\n"
        "import numpy as np\n"
        "from quadlink.control.networks import load_gains, load_online_rbf_gains\n"
        "out = {}\n"
        "for m in ('bp', 'lm', 'rbf'):\n"
        "    out[m] = [g.update(0.0, 0.004, 0.05, -0.1, 0.02, 1.0) for g in load_gains(m)]\n"
        "out['online'] = [g.update(0.0, 0.004, 0.05, -0.1, 0.02, 1.0) for g in load_online_rbf_gains()]\n"
        "live = [k for k, v in sys.modules.items() if v is not None]\n"
        "assert not any(k == 'torch' or k.startswith('torch.') for k in live)\n"
        "print(json.dumps(out))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    for m in METHODS:
        expect = [g.update(0.0, 0.004, 0.05, -0.1, 0.02, 1.0) for g in load_gains(m)]
        assert got[m] == pytest.approx(expect, rel=1e-12)
        assert all(k > 0 for k in got[m])
    assert len(got["online"]) == 6


def _mse(method: str, X: dict, y: dict) -> dict:
    return {
        g.channel: float(np.mean((g.evaluate(X[g.channel][:, 0], X[g.channel][:, 1]) - y[g.channel]) ** 2))
        for g in load_gains(method)
    }


def test_shipped_weights_reproduce_logged_check_split_metrics(report: dict) -> None:
    with np.load(WEIGHTS / "check_split.npz", allow_pickle=False) as d:
        X = {ch: d[f"{ch}__X"] for ch in CHANNELS}
        y = {ch: d[f"{ch}__y"] for ch in CHANNELS}
    for m in METHODS:
        got = _mse(m, X, y)
        for ch in CHANNELS:
            assert got[ch] == pytest.approx(report["methods"][m]["check_split_mse"][ch], rel=1e-9, abs=1e-15)


def test_shipped_weights_reproduce_metrics_on_regenerated_small_dataset(report: dict) -> None:
    """Regenerate the small data set from the recorded config (seed included), in-process flights,
    and compare the shipped weights' test MSE with the numbers the training run logged."""
    from gains import dataset

    cfg = dict(report["small_regen_config"])
    cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}
    ds = dataset.generate(dataset.DataConfig(**cfg), progress=False)
    X = {ch: ds.channels[ch].X_test for ch in CHANNELS}
    y = {ch: ds.channels[ch].y_test for ch in CHANNELS}
    for m in METHODS:
        got = _mse(m, X, y)
        for ch in CHANNELS:
            assert got[ch] == pytest.approx(
                report["methods"][m]["small_regen_test_mse"][ch], rel=1e-9, abs=1e-15
            )


def test_report_metrics_are_consistent(report: dict) -> None:
    for m in METHODS:
        for ch, r in report["methods"][m]["channels"].items():
            for split in ("train", "val", "test"):
                assert r[f"rmse_{split}"] == pytest.approx(np.sqrt(r[f"mse_{split}"]))
                assert np.isfinite(r[f"mse_{split}"]) and r[f"mse_{split}"] >= 0
            assert r["passed"] == (r["nmse_val"] <= report["nmse_threshold"]), (m, ch)


def test_shipped_bp_is_the_minibatch_sgd_trainer_its_report_describes(report: dict) -> None:
    """ABPSMC ships the thesis-faithful trainer (plain mini-batch SGD, α = 0.001), and its section
    of the report records the command, the settings and the epochs each channel ran."""
    sec = report["methods"]["bp"]
    opts = sec["options"]
    assert opts["bp_optimizer"] == "sgd" and "Adam" not in sec["description"]
    assert sec["command"].startswith("quadlink train") and "--method bp" in sec["command"]
    for ch, r in sec["channels"].items():
        assert (r["optimizer"], r["lr"], r["batch_size"]) == ("sgd", 1e-3, opts["bp_batch"]), ch
        assert 1 <= r["epochs"] <= opts["epochs"] and len(r["history_val"]) == r["epochs"], ch
        assert r["stop_reason"] in ("max_epochs", "max_fail", "min_grad"), ch
        assert r["steps"] == r["epochs"] * -(
            -int(0.7 * report["dataset"]["config"]["samples"]) // r["batch_size"]
        )
        assert r["nmse_test"] < 1.0, f"{ch}: the shipped BP network is no better than the mean of k"


@pytest.mark.parametrize("ctrl", ["abpsmc", "almsmc", "arbfsmc", "arbfsmc-online"])
def test_network_controllers_fly_in_process_with_bounded_gains(ctrl: str) -> None:
    from gains.inprocess import simulate
    from quadlink.control.networks import CONTROLLERS, load_networks
    from sim_vehicle.params import SimConfig

    rec = simulate(ctrl, "step", sim_config=SimConfig(seed=3, disturbance="thesis"), duration=12.0)
    assert np.all(np.isfinite(rec.state)) and np.all(np.isfinite(rec.gains))
    err = np.abs(rec.state[-250:, [0, 2, 4]] - rec.ref[-250:, 0:3])
    assert np.max(err) < 0.5  # settled near the step's target
    if ctrl == "arbfsmc-online":
        gains = load_online_rbf_gains()
        lo = np.array([g.params.eta for g in gains])
        hi = np.array([g.params.k_max for g in gains])
    else:
        nets = load_networks(CONTROLLERS[ctrl])
        lo = np.array([nets[ch][1].k_min for ch in CHANNELS])
        hi = np.array([nets[ch][1].k_max for ch in CHANNELS])
    assert np.all(rec.gains >= lo - 1e-12) and np.all(rec.gains <= hi + 1e-12)


def test_weights_dir_override(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from quadlink.control.networks import WeightsError

    monkeypatch.setenv("QUADLINK_WEIGHTS_DIR", str(tmp_path))
    with pytest.raises(WeightsError, match="quadlink train"):
        load_gains("lm")
