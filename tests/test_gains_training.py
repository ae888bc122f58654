"""Trainers (BP, LM, RBF), the retrain loop and ``quadlink train`` on small synthetic data."""

from __future__ import annotations

import hashlib
import json
import logging

import numpy as np
import pytest
import torch

from gains import dataset, train
from gains.bp import BPConfig, train_bp, train_bp_batched
from gains.fit import fit_normalisation, normalised
from gains.lm import LMConfig, train_lm, train_lm_batched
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


def test_bp_minibatch_gradient_descent_lowers_the_loss_a_lot_and_is_seeded(synth: dataset.Dataset) -> None:
    """The shipped ABPSMC trainer: Eq. 5.6 with α = 0.001 on Eq. 5.3's sum over shuffled
    mini-batches of 256 patterns (default)."""
    Xtr, ytr, Xva, yva = _split(synth)
    cfg = BPConfig(max_epochs=30, max_fail=1000)
    assert (cfg.optimizer, cfg.lr, cfg.batch_size) == ("sgd", 1e-3, 256)
    w, log = train_bp(Xtr, ytr, Xva, yva, cfg, seed=1)
    assert log.extra["steps"] == 30 * -(-len(ytr) // 256)
    assert min(log.history_val) < 0.3 * log.history_val[0]
    w2, log2 = train_bp(Xtr, ytr, Xva, yva, cfg, seed=1)
    assert log2.history_val == log.history_val  # same seed → same shuffles → same numbers
    for a, b in zip(w, w2, strict=True):
        np.testing.assert_array_equal(a, b)


def test_bp_backpropagation_equals_autograd() -> None:
    """Eq. 5.3/5.5 for two stacked networks against torch.autograd of ½Σe² per network."""
    from gains.bp import init_mlp, mlp_forward, sse_and_grad, stack_params

    g = torch.Generator().manual_seed(3)
    x = torch.rand(2, 257, 2, generator=g, dtype=torch.float64) * 2 - 1
    y = torch.rand(2, 257, generator=g, dtype=torch.float64)
    nets = [[p.requires_grad_(True) for p in init_mlp((2, 16, 16, 1), s, torch.float64)] for s in (5, 6)]
    with torch.no_grad():
        sse, grads = sse_and_grad(stack_params([[p.detach() for p in n] for n in nets]), x, y)
    for c, params in enumerate(nets):
        loss = 0.5 * torch.sum((mlp_forward(params, x[c]) - y[c]) ** 2)
        ref = torch.autograd.grad(loss, params)
        assert float(sse[c]) == pytest.approx(float(loss.detach()), rel=1e-12)
        for gb, r in zip(grads, ref, strict=True):
            torch.testing.assert_close(gb[c].reshape(r.shape), r, rtol=1e-10, atol=1e-12)


def _channel_splits(ds: dataset.Dataset) -> tuple[list, list, list, list]:
    parts = [_split(ds, ch) for ch in CHANNELS[:3]]
    return tuple([p[i] for p in parts] for i in range(4))  # type: ignore[return-value]


@pytest.mark.parametrize("method", ["bp", "lm"])
def test_batched_trainer_gives_the_fit_of_each_channel_alone(synth: dataset.Dataset, method: str) -> None:
    """Three channels trained as one batched model = each trained alone (same seeds): same epochs,
    same stop, weights equal to float rounding.  (LM with float64 normal equations: a float32 JᵀJ
    moves LM's steps by its rounding, batched or not — the next test checks that it does not
    change the fit.)"""
    X, y, Xv, yv = _channel_splits(synth)
    seeds = [11, 12, 13]
    if method == "bp":
        batched = train_bp_batched(X, y, Xv, yv, BPConfig(max_epochs=8), seeds)
        alone = [train_bp(X[c], y[c], Xv[c], yv[c], BPConfig(max_epochs=8), seeds[c]) for c in range(3)]
        tol = 1e-4  # float32
    else:
        cfg = LMConfig(max_epochs=8, ne_dtype="float64")
        batched = train_lm_batched(X, y, Xv, yv, cfg, seeds)
        alone = [train_lm(X[c], y[c], Xv[c], yv[c], cfg, seeds[c]) for c in range(3)]
        tol = 1e-7
    for (wb, lb), (wa, la) in zip(batched, alone, strict=True):
        assert (lb.epochs, lb.stop_reason) == (la.epochs, la.stop_reason)
        np.testing.assert_allclose(lb.history_val, la.history_val, rtol=tol)
        for a, b in zip(wb, wa, strict=True):
            np.testing.assert_allclose(a, b, rtol=tol, atol=tol)


def test_lm_float32_normal_equations_give_the_float64_fit(synth: dataset.Dataset) -> None:
    X, y, Xv, yv = _channel_splits(synth)
    fits = {}
    for dt in ("float32", "float64"):
        res = train_lm_batched(X, y, Xv, yv, LMConfig(max_epochs=60, ne_dtype=dt), [1, 2, 3])
        fits[dt] = np.array([min(lg.history_val) for _, lg in res])
    # float32 normal equations must not cost fit: never worse than float64 by more than 2 %, and the
    # same fit to 5 % (the paths differ by round-off, and by the host's BLAS kernels: one seed came out
    # 3.5 % *better* in float32 on an AMD EPYC host, within 2 % on an Intel Xeon one)
    assert np.all(fits["float32"] <= 1.02 * fits["float64"]), fits
    np.testing.assert_allclose(fits["float32"], fits["float64"], rtol=0.05)


def test_bp_stopping_criteria_fire(synth: dataset.Dataset) -> None:
    Xtr, ytr, Xva, yva = _split(synth)
    _, log = train_bp(Xtr, ytr, Xva, yva, BPConfig(max_epochs=50, min_grad=1e9), seed=0)
    assert (log.stop_reason, log.epochs) == ("min_grad", 1)
    rng = np.random.default_rng(0)  # pure noise targets: validation cannot keep improving
    noise = rng.uniform(-1, 1, len(ytr)), rng.uniform(-1, 1, len(yva))
    _, log = train_bp(Xtr, noise[0], Xva, noise[1], BPConfig(max_epochs=200, max_fail=2), seed=0)
    assert log.stop_reason == "max_fail" and log.epochs < 200
    assert log.extra["best_epoch"] == log.epochs - 2
    _, log = train_bp(Xtr, ytr, Xva, yva, BPConfig(max_epochs=50, lr=10.0, batch_size=2048), seed=0)
    assert log.stop_reason == "diverged" and log.epochs < 50


def test_validation_stop_max_fail_and_plateau() -> None:
    from gains.fit import ValidationStop

    vs = ValidationStop(max_fail=3, plateau_window=0)
    reasons = [vs.step(v, i + 1)[1] for i, v in enumerate([5.0, 4.0, 4.5, 4.2, 4.0])]
    assert reasons == ["", "", "", "", "max_fail"] and vs.best_epoch == 2
    vs = ValidationStop(max_fail=1000, plateau_window=10, plateau_tol=1e-3)
    vals = [1.0 / (1 + i) for i in range(20)] + [0.049 * (1 - 1e-5 * i) for i in range(40)]
    out = [vs.step(v, i + 1) for i, v in enumerate(vals)]
    first = next(i for i, (_, why) in enumerate(out) if why)
    assert out[first][1] == "plateau" and first == 20 + 10  # 10 epochs after the creep began
    assert all(imp for imp, _ in out[: first + 1])  # still improving, by too little


def test_lm_lowers_the_loss_and_stopping_criteria_fire(synth: dataset.Dataset) -> None:
    Xtr, ytr, Xva, yva = _split(synth)
    layers, log = train_lm(Xtr, ytr, Xva, yva, LMConfig(max_epochs=60), seed=2)
    assert min(log.history_val) < 0.3 * log.history_val[0]
    assert log.stop_reason in ("max_epochs", "max_fail", "min_grad", "mu_max")
    assert [a.shape for a in layers] == [(16, 2), (16,), (1, 16), (1,)]
    _, log_tiny = train_lm(Xtr, ytr, Xva, yva, LMConfig(max_epochs=50, min_grad=1e9), seed=2)
    assert log_tiny.stop_reason == "min_grad" and log_tiny.epochs == 0
    # targets that the initial network already fits exactly: no step can lower E, μ climbs past μ_max
    from gains.lm import forward, initial_theta

    start = initial_theta(16, 2)[None]
    yt = forward(start, torch.as_tensor(Xtr[None]), 16)[0].numpy()
    yv = forward(start, torch.as_tensor(Xva[None]), 16)[0].numpy()
    _, log_mu = train_lm(Xtr, yt, Xva, yv, LMConfig(max_epochs=50, min_grad=0.0), seed=2)
    assert (log_mu.stop_reason, log_mu.epochs) == ("mu_max", 0)
    assert log_mu.extra["final_mu"] > 1e10 and log_mu.extra["solves"] == 13  # 0.01 · 10^13 > 1e10


def test_rbf_least_squares_beats_the_mean(synth: dataset.Dataset) -> None:
    Xtr, ytr, Xva, yva = _split(synth)
    net, log = train_rbf(Xtr, ytr, Xva, yva, RBFConfig(grid_sizes=(4, 6)))
    assert log.extra["grid"] in (4, 6)
    assert min(log.history_val) < 0.5 * float(np.var(yva))


def test_train_cli_both_sets_end_to_end_and_retrain_loop(tmp_path, caplog) -> None:
    """Synthetic flights of both sets, all methods, an impossible threshold: every channel is
    retrained and says so; the reports carry provenance, the set's data origin and file hashes."""
    out = tmp_path / "w"
    argv = ["--source", "synthetic", "--samples", "600", "--flight-duration", "0.4", "--epochs", "4"]
    argv += ["--out", str(out), "--workers", "1", "--nmse-threshold", "1e-9", "--max-attempts", "2"]
    with caplog.at_level(logging.INFO, logger="gains.train"):
        assert train.main(argv + ["--no-progress"]) == 0
    for s in ("digital", "thesis"):
        rep = json.loads((out / s / "report.json").read_text())
        assert rep["set"] == s and rep["dataset"]["config"]["preset"] == s
        prov = rep["provenance"]
        assert prov["command"].startswith("quadlink train --source synthetic")
        assert set(prov["versions"]) >= {"numpy", "torch", "pymavlink"} and prov["machine"]["cpus"] >= 1
        assert (
            prov["wall_seconds"] > 0 and len(prov["git_commit"]) in (7, 40) or prov["git_commit"] == "unknown"
        )
        for name, digest in rep["files"].items():
            assert hashlib.sha256((out / s / name).read_bytes()).hexdigest() == digest
        for m in ("bp", "lm", "rbf"):
            rows = rep["methods"][m]["channels"]
            assert set(rows) == set(CHANNELS)
            for r in rows.values():
                assert r["passed"] is False
                assert r["attempts"] == (1 if m == "rbf" else 2)
                assert r["rmse_test"] == pytest.approx(np.sqrt(r["mse_test"]))
                assert r["stop_reason"] and r["epochs"] >= 1
            assert "missed" in rep["methods"][m]["notes"][0]
            assert len(load_gains(m, out / s / f"{m}.npz")) == 6
        assert len(load_online_rbf_gains(out / s / "rbf.npz")) == 6
        md = (out / s / "report.md").read_text()
        assert f"weight set `{s}`" in md and "| channel |" in md and "git `" in md
    assert json.loads((out / "thesis" / "report.json").read_text())["dataset"]["config"]["rate"] == 10_000.0
    assert "MISSED" in caplog.text and "wall" in caplog.text


def test_train_cli_one_set_one_method_keeps_the_other_sections(synth: dataset.Dataset, tmp_path) -> None:
    data = tmp_path / "d.npz"
    dataset.save(synth, data)
    out = tmp_path / "w"
    common = ["--set", "digital", "--data", str(data), "--out", str(out), "--workers", "1", "--no-progress"]
    assert train.main(common + ["--method", "rbf"]) == 0
    assert train.main(common + ["--method", "lm", "--epochs", "3"]) == 0
    rep = json.loads((out / "digital" / "report.json").read_text())
    assert set(rep["methods"]) == {"rbf", "lm"} and set(rep["files"]) == {
        "lm.npz",
        "rbf.npz",
        "check_split.npz",
    }
    assert not (out / "thesis").exists()


def test_train_cli_rejects_bad_values(tmp_path, capsys) -> None:
    assert train.main(["--samples", "3", "--out", str(tmp_path)]) == 2
    assert (
        train.main(["--set", "digital", "--data", str(tmp_path / "missing.npz"), "--out", str(tmp_path)]) == 2
    )
    assert (
        train.main(["--data", str(tmp_path / "missing.npz"), "--out", str(tmp_path)]) == 2
    )  # two sets, one file
    assert train.main(["--bp-batch", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 4 and "Traceback" not in err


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


def test_a_run_into_another_directory_never_touches_the_data_in_the_tree(tmp_path) -> None:
    """``--out DIR`` keeps the generated data beside the weights (gains/data holds the real run's)."""
    before = {p: p.stat().st_mtime_ns for p in train.DATA_DIR.glob("*.npz")}
    argv = ["--source", "synthetic", "--samples", "300", "--flight-duration", "0.4", "--epochs", "2"]
    argv += ["--set", "digital", "--method", "rbf", "--out", str(tmp_path), "--workers", "1", "--no-progress"]
    assert train.main(argv) == 0
    assert (tmp_path / "digital" / "dataset.npz").is_file()
    assert {p: p.stat().st_mtime_ns for p in train.DATA_DIR.glob("*.npz")} == before
