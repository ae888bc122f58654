"""The shipped weight sets (quadlink/control/weights/<set>): complete, load without torch, match
their report (hashes, logged metrics), trained as the report says, and fly with bounded gains."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadlink.control.networks import CHANNELS, METHODS, load_gains, load_networks, load_online_rbf_gains

ROOT = Path(__file__).resolve().parents[1] / "quadlink" / "control" / "weights"
SETS = ("digital", "thesis")
#: What each set's data must have been: (preset, adaptive law, control rate [Hz], scenario).
ORIGIN = {
    "digital": ("digital", "tracking", 250.0, ""),
    "thesis": ("thesis", "thesis", 10_000.0, "thesis-lumped"),
}


def _report(s: str) -> dict:
    path = ROOT / s / "report.json"
    assert path.is_file(), f"no shipped training report at {path}"
    return json.loads(path.read_text())


@pytest.fixture(scope="module", params=SETS)
def shipped(request: pytest.FixtureRequest) -> tuple[str, Path, dict]:
    return request.param, ROOT / request.param, _report(request.param)


def test_files_are_small_complete_and_match_the_report_hashes(shipped: tuple[str, Path, dict]) -> None:
    s, d, rep = shipped
    assert rep["set"] == s
    for m in METHODS:
        f = d / f"{m}.npz"
        assert f.is_file() and f.stat().st_size < 200_000
        assert set(rep["methods"][m]["channels"]) == set(CHANNELS)
    assert (d / "report.md").is_file() and f"weight set `{s}`" in (d / "report.md").read_text()
    assert (d / "check_split.npz").stat().st_size < 400_000
    assert set(rep["files"]) == {"bp.npz", "lm.npz", "rbf.npz", "check_split.npz"}
    for name, digest in rep["files"].items():
        assert hashlib.sha256((d / name).read_bytes()).hexdigest() == digest, (
            f"{s}/{name} is not the reported file"
        )


def test_report_records_origin_and_provenance(shipped: tuple[str, Path, dict]) -> None:
    s, _, rep = shipped
    cfg = rep["dataset"]["config"]
    assert (cfg["preset"], cfg["law"], cfg["rate"], cfg["scenario"]) == ORIGIN[s]
    assert cfg["samples"] == 1_000_000 and cfg["source"] == "inprocess"
    prov = rep["provenance"]
    assert prov["command"].startswith("quadlink train") and len(prov["git_commit"]) == 40
    assert {"numpy", "torch", "pymavlink"} <= set(prov["versions"]) and prov["wall_seconds"] > 0
    if s == "thesis":
        assert cfg["input_clamp"] is False and "no controller input clamp" in rep["dataset"]["input_clamp"]


def test_every_network_records_why_it_stopped(shipped: tuple[str, Path, dict]) -> None:
    """Every network was trained at the thesis's settings (≤ 1000 epochs, 3 attempts, 1 000 000
    samples per channel) and its stop is a rule or that cap, recorded per network."""
    s, _, rep = shipped
    for m in METHODS:
        sec = rep["methods"][m]
        opts = sec["options"]
        if m != "rbf":
            assert (opts["epochs"], opts["max_attempts"]) == (1000, 3), (s, m)
        for ch, r in sec["channels"].items():
            rules = {"rbf": {"least_squares"}, "bp": {"min_grad", "max_fail", "plateau", "max_epochs"}}
            allowed = rules.get(m, {"min_grad", "max_fail", "plateau", "mu_max", "max_epochs"})
            assert r["stop_reason"] in allowed, (s, m, ch)
            if r["stop_reason"] == "max_epochs":
                assert r["epochs"] == opts["epochs"], (s, m, ch)
            assert 1 <= r["epochs"] <= opts["epochs"], (s, m, ch)
            if m != "rbf":  # RBF's history is one entry per grid size tried, of its one solve
                assert len(r["history_val"]) == r["epochs"], (s, m, ch)
            if m == "bp":
                assert (r["optimizer"], r["lr"], r["batch_size"]) == ("sgd", 1e-3, opts["bp_batch"])
                assert r["steps"] == r["epochs"] * -(-int(0.7 * 1_000_000) // r["batch_size"])
            for split in ("train", "val", "test"):
                assert r[f"rmse_{split}"] == pytest.approx(np.sqrt(r[f"mse_{split}"]))
            assert r["passed"] == (r["nmse_val"] <= rep["nmse_threshold"]), (s, m, ch)
            assert r["nmse_test"] < 1.0, f"{s} {m} {ch}: no better than the mean of k"


def test_weights_load_and_evaluate_without_torch(shipped: tuple[str, Path, dict]) -> None:
    s, d, _ = shipped
    code = (
        "import sys, json\n"
        "sys.modules['torch'] = None; sys.modules['gains'] = None\n"
        "from quadlink.control.networks import load_gains, load_online_rbf_gains\n"
        f"d = {str(d)!r}\n"
        "arg = (0.0, 1e-4, 0.05, -0.1, 0.02, 1.0)\n"
        "out = {m: [g.update(*arg) for g in load_gains(m, d + f'/{m}.npz')] for m in ('bp', 'lm', 'rbf')}\n"
        "out['online'] = [g.update(*arg) for g in load_online_rbf_gains(d + '/rbf.npz')]\n"
        "loaded = [k for k, v in sys.modules.items() if v is not None]\n"
        "assert not any(k == 'torch' or k.startswith('torch.') for k in loaded)\n"
        "print(json.dumps(out))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    for m in METHODS:
        nets = load_networks(m, d / f"{m}.npz")
        expect = [g.update(0.0, 1e-4, 0.05, -0.1, 0.02, 1.0) for g in load_gains(m, d / f"{m}.npz")]
        assert got[m] == pytest.approx(expect, rel=1e-12)
        for ch, k in zip(CHANNELS, got[m], strict=True):  # inside the network's clamp, k_min = η > 0
            norm = nets[ch][1]
            assert 0 < norm.k_min <= k <= norm.k_max
    assert len(got["online"]) == 6


def _mse(method: str, path: Path, X: dict, y: dict) -> dict:
    return {
        g.channel: float(np.mean((g.evaluate(X[g.channel][:, 0], X[g.channel][:, 1]) - y[g.channel]) ** 2))
        for g in load_gains(method, path)
    }


def test_weights_reproduce_logged_check_split_metrics(shipped: tuple[str, Path, dict]) -> None:
    _, d, rep = shipped
    with np.load(d / "check_split.npz", allow_pickle=False) as f:
        X = {ch: f[f"{ch}__X"] for ch in CHANNELS}
        y = {ch: f[f"{ch}__y"] for ch in CHANNELS}
    for m in METHODS:
        got = _mse(m, d / f"{m}.npz", X, y)
        for ch in CHANNELS:
            assert got[ch] == pytest.approx(rep["methods"][m]["check_split_mse"][ch], rel=1e-9, abs=1e-15)


def test_weights_reproduce_metrics_on_regenerated_small_dataset(shipped: tuple[str, Path, dict]) -> None:
    """Regenerate the small data set from the recorded config (seed included) — in-process flights
    of the set's own ASMC and conditions — and compare the test MSE with the logged numbers."""
    from gains import dataset

    _, d, rep = shipped
    ds = dataset.generate(dataset.config_from_meta(rep["small_regen_config"]), progress=False)
    X = {ch: ds.channels[ch].X_test for ch in CHANNELS}
    y = {ch: ds.channels[ch].y_test for ch in CHANNELS}
    for m in METHODS:
        got = _mse(m, d / f"{m}.npz", X, y)
        for ch in CHANNELS:
            assert got[ch] == pytest.approx(
                rep["methods"][m]["small_regen_test_mse"][ch], rel=1e-9, abs=1e-15
            )


@pytest.mark.parametrize("ctrl", ["abpsmc", "almsmc", "arbfsmc", "arbfsmc-online"])
def test_digital_network_controllers_fly_in_process_with_bounded_gains(ctrl: str) -> None:
    from gains.inprocess import simulate
    from quadlink.control.networks import CONTROLLERS
    from sim_vehicle.params import SimConfig

    d = ROOT / "digital"
    path = d / ("rbf.npz" if ctrl == "arbfsmc-online" else f"{CONTROLLERS[ctrl]}.npz")
    rec = simulate(
        ctrl,
        "step",
        sim_config=SimConfig(seed=3, disturbance="thesis"),
        duration=12.0,
        controller_kw={"weights": str(path)},
    )
    assert np.all(np.isfinite(rec.state)) and np.all(np.isfinite(rec.gains))
    err = np.abs(rec.state[-250:, [0, 2, 4]] - rec.ref[-250:, 0:3])
    assert np.max(err) < 0.5  # settled near the step's target
    if ctrl == "arbfsmc-online":
        gains = load_online_rbf_gains(path)
        lo = np.array([g.params.eta for g in gains])
        hi = np.array([g.params.k_max for g in gains])
    else:
        nets = load_networks(CONTROLLERS[ctrl], path)
        lo = np.array([nets[ch][1].k_min for ch in CHANNELS])
        hi = np.array([nets[ch][1].k_max for ch in CHANNELS])
    assert np.all(rec.gains >= lo - 1e-12) and np.all(rec.gains <= hi + 1e-12)


def test_thesis_network_controller_flies_the_thesis_conditions_with_gains_near_eta() -> None:
    """ALMSMC with the thesis set, thesis preset, thesis suite's vehicle, 1e-4 s (1 s of flight)."""
    from gains.inprocess import simulate
    from gains.scenarios import THESIS_SUITE_SCENARIO

    sc = THESIS_SUITE_SCENARIO

    path = ROOT / "thesis" / "lm.npz"
    rec = simulate(
        "almsmc",
        "thesis",
        vehicle_params=sc.vehicle_params(),
        sim_config=sc.sim_config(1),
        control_period=1e-4,
        duration=1.0,
        preset="thesis",
        controller_kw={"weights": str(path)},
        log_disturbance=False,
    )
    nets = load_networks("lm", path)
    lo = np.array([nets[ch][1].k_min for ch in CHANNELS])
    hi = np.array([nets[ch][1].k_max for ch in CHANNELS])
    assert np.all(np.isfinite(rec.state)) and np.all((rec.gains >= lo) & (rec.gains <= hi))
    assert np.allclose(lo, 0.9) and np.all(hi < 0.9 * 1.01)  # Table 4.3's law keeps k at η = 0.9


def test_weights_dir_override(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from quadlink.control.networks import WeightsError

    monkeypatch.setenv("QUADLINK_WEIGHTS_DIR", str(tmp_path))
    with pytest.raises(WeightsError, match="quadlink train"):
        load_gains("lm")
