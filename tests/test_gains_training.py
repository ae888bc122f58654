"""Trainers (BP, LM, RBF), the retrain loop and ``quadlink train`` on small synthetic data."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from gains import dataset, train
from gains.bp import BPConfig, train_bp
from gains.fit import fit_normalisation, normalised
from gains.lm import LMConfig, train_lm
from gains.rbf import RBFConfig, train_rbf
from quadlink.control.networks import CHANNELS, load_gains, load_online_rbf_gains

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def synth() -> dataset.Dataset:
    return dataset.generate(
        dataset.DataConfig(samples=3000, seed=4, source="synthetic", workers=1, flight_duration=8.0),
        progress=False,
    )


def _split(ds: dataset.Dataset, ch: str = "x"):
    cd = ds.channels[ch]
    norm = fit_normalisation(cd)
    return (*normalised(cd, norm, "train"), *normalised(cd, norm, "val"))


def test_dataset_is_reproducible_and_split_70_15_15(synth: dataset.Dataset) -> None:
    again = dataset.generate(
        dataset.DataConfig(samples=3000, seed=4, source="synthetic", workers=1, flight_duration=8.0),
        progress=False,
    )
    for ch in CHANNELS:
        a, b = synth.channels[ch], again.channels[ch]
        np.testing.assert_array_equal(a.X_train, b.X_train)
        np.testing.assert_array_equal(a.y_test, b.y_test)
        assert (len(a.y_train), len(a.y_val), len(a.y_test)) == (2100, 450, 450)
    other = dataset.generate(
        dataset.DataConfig(samples=3000, seed=5, source="synthetic", workers=1, flight_duration=8.0),
        progress=False,
    )
    assert not np.array_equal(other.channels["x"].X_train, synth.channels["x"].X_train)
    assert synth.meta["config"]["seed"] == 4 and synth.meta["n_flights"] == len(synth.meta["flights"])


def test_dataset_save_load_roundtrip(synth: dataset.Dataset, tmp_path) -> None:
    dataset.save(synth, tmp_path / "d.npz")
    back = dataset.load(tmp_path / "d.npz")
    np.testing.assert_array_equal(back.channels["psi"].X_val, synth.channels["psi"].X_val)
    assert back.meta == json.loads(json.dumps(synth.meta))


def test_bp_full_batch_gradient_descent_lowers_the_loss(synth: dataset.Dataset) -> None:
    Xtr, ytr, Xva, yva = _split(synth)
    cfg = BPConfig(max_epochs=40, max_fail=1000, optimizer="gd")
    _, log = train_bp(Xtr, ytr, Xva, yva, cfg, seed=1)
    assert log.epochs == 40 == log.extra["steps"] and log.extra["batch_size"] == len(ytr)
    assert log.history_train[-1] < log.history_train[0]
    assert all(b <= a for a, b in zip(log.history_train, log.history_train[1:], strict=False))  # GD, small lr


def test_bp_minibatch_sgd_lowers_the_loss_a_lot_and_is_seeded(synth: dataset.Dataset) -> None:
    """The shipped ABPSMC trainer: plain SGD, α = 0.001, shuffled mini-batches of 32 (default)."""
    Xtr, ytr, Xva, yva = _split(synth)
    cfg = BPConfig(max_epochs=60, max_fail=1000)
    assert (cfg.optimizer, cfg.lr, cfg.batch_size) == ("sgd", 1e-3, 32)
    w, log = train_bp(Xtr, ytr, Xva, yva, cfg, seed=1)
    assert log.extra["steps"] == 60 * -(-len(ytr) // 32)
    assert min(log.history_val) < 0.5 * log.history_val[0]
    w2, log2 = train_bp(Xtr, ytr, Xva, yva, cfg, seed=1)
    assert log2.history_val == log.history_val  # same seed → same shuffles → same numbers
    for a, b in zip(w, w2, strict=True):
        np.testing.assert_array_equal(a, b)


def test_bp_backpropagation_equals_autograd() -> None:
    from gains.bp import init_mlp, loss_and_grad, mlp_forward

    g = torch.Generator().manual_seed(3)
    x, y = torch.rand(257, 2, generator=g, dtype=torch.float64) * 2 - 1, torch.rand(257, dtype=torch.float64)
    params = [p.requires_grad_(True) for p in init_mlp((2, 16, 16, 1), 5, torch.float64)]
    loss = torch.mean((mlp_forward(params, x) - y) ** 2)
    ref = torch.autograd.grad(loss, params)
    with torch.no_grad():
        val, grads = loss_and_grad(params, x, y)
    assert val == pytest.approx(float(loss.detach()), rel=1e-12)
    for a, b in zip(grads, ref, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_bp_rejects_an_unknown_optimizer(synth: dataset.Dataset) -> None:
    with pytest.raises(ValueError, match="unknown BP optimizer"):
        train_bp(*_split(synth), BPConfig(optimizer="momentum"), seed=0)


def test_bp_adam_variant_lowers_the_loss_a_lot(synth: dataset.Dataset) -> None:
    Xtr, ytr, Xva, yva = _split(synth)
    _, log = train_bp(Xtr, ytr, Xva, yva, BPConfig(max_epochs=30, optimizer="adam", batch_size=256), seed=1)
    assert min(log.history_val) < 0.5 * log.history_val[0]


def test_lm_lowers_the_loss_and_stops_by_rule(synth: dataset.Dataset) -> None:
    Xtr, ytr, Xva, yva = _split(synth)
    layers, log = train_lm(Xtr, ytr, Xva, yva, LMConfig(max_epochs=60), seed=2)
    assert min(log.history_val) < 0.3 * log.history_val[0]
    assert log.stop_reason in ("max_epochs", "max_fail", "min_grad", "mu_max")
    assert [a.shape for a in layers] == [(16, 2), (16,), (1, 16), (1,)]
    _, log_tiny = train_lm(Xtr, ytr, Xva, yva, LMConfig(max_epochs=50, min_grad=1e9), seed=2)
    assert log_tiny.stop_reason == "min_grad" and log_tiny.epochs == 0


def test_rbf_least_squares_beats_the_mean(synth: dataset.Dataset) -> None:
    Xtr, ytr, Xva, yva = _split(synth)
    net, log = train_rbf(Xtr, ytr, Xva, yva, RBFConfig(grid_sizes=(4, 6)))
    assert log.extra["grid"] in (4, 6)
    assert min(log.history_val) < 0.5 * float(np.var(yva))


def test_train_cli_end_to_end_and_retrain_loop(synth: dataset.Dataset, tmp_path, capsys) -> None:
    data = tmp_path / "d.npz"
    dataset.save(synth, data)
    out = tmp_path / "w"
    rc = train.main(
        [
            "--method",
            "all",
            "--data",
            str(data),
            "--out",
            str(out),
            "--epochs",
            "5",
            "--workers",
            "1",
            "--nmse-threshold",
            "1e-9",
            "--max-attempts",
            "2",
        ]
    )
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    for m in ("bp", "lm", "rbf"):
        rows = rep["methods"][m]["channels"]
        assert set(rows) == set(CHANNELS)
        for r in rows.values():  # an impossible threshold: every channel retrains and says so
            assert r["passed"] is False
            assert r["attempts"] == (1 if m == "rbf" else 2)
            assert r["rmse_test"] == pytest.approx(np.sqrt(r["mse_test"]))
        assert "missed" in rep["methods"][m]["notes"][0]
        assert len(load_gains(m, out / f"{m}.npz")) == 6
    assert "MISSED" in capsys.readouterr().err
    assert len(load_online_rbf_gains(out / "rbf.npz")) == 6
    assert "| channel |" in (out / "report.md").read_text()


def test_train_cli_rejects_bad_values(tmp_path, capsys) -> None:
    assert train.main(["--samples", "3", "--out", str(tmp_path)]) == 2
    assert train.main(["--data", str(tmp_path / "missing.npz"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err


def test_online_warm_start_is_a_box_constrained_fit() -> None:
    from gains.rbf import grid_centres, online_warm_start

    c, width = grid_centres(6)
    g = np.linspace(-1, 1, 21)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    target = 0.5 + 0.4 * np.tanh(2 * grid[:, 0]) ** 2 + 0.2 * grid[:, 1] ** 2
    w0 = online_warm_start(c, width, target, grid, eta=0.2, w_max=1.0)
    assert np.all((w0 >= 0) & (w0 <= 1.0))
    phi = np.exp(-0.5 * np.sum((grid[:, None] - c[None]) ** 2, -1) / width**2)
    resid = 0.2 + phi @ w0 - target
    assert np.sqrt(np.mean(resid**2)) < 0.1 * np.std(target) + 0.01
