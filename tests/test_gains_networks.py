"""Flight-side network evaluators (quadlink.control.networks) against the torch trainers' maths."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from gains import bp, lm, rbf
from quadlink.control.networks import (
    MLP,
    RBF,
    NetworkGain,
    Normalisation,
    OnlineRBFGain,
    OnlineRBFParams,
    WeightsError,
    load_gains,
    load_networks,
)

torch.set_num_threads(1)


def _norm() -> Normalisation:
    return Normalisation(np.array([-0.5, -2.0]), np.array([0.5, 2.0]), 0.2, 2.0, 0.2, 2.0)


def _mlp(seed: int, sizes: tuple[int, ...]) -> tuple[MLP, list[torch.Tensor]]:
    params = bp.init_mlp(sizes, seed, torch.float64)
    params = [p * 3.0 for p in params]  # larger weights: exercise tanh saturation too
    return MLP(tuple(p.numpy() for p in params[0::2]), tuple(p.numpy() for p in params[1::2])), params


@pytest.mark.parametrize("sizes", [(2, 16, 16, 1), (2, 16, 1)])
def test_numpy_mlp_equals_torch_forward(sizes: tuple[int, ...]) -> None:
    net, params = _mlp(3, sizes)
    x = np.random.default_rng(0).uniform(-1.5, 1.5, size=(500, 2))
    ref = bp.mlp_forward(params, torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(net(x), ref, rtol=0, atol=1e-6)
    # single-sample path used in flight
    np.testing.assert_allclose([net(xi) for xi in x[:20]], ref[:20], atol=1e-6)


def test_numpy_mlp_equals_lm_forward() -> None:
    net, params = _mlp(5, (2, 16, 1))
    theta = torch.cat([params[0].reshape(-1), params[1], params[2].reshape(-1), params[3]])
    x = np.random.default_rng(1).uniform(-1, 1, size=(300, 2))
    np.testing.assert_allclose(
        net(x), lm.forward(theta[None], torch.as_tensor(x)[None], 16)[0].numpy(), atol=1e-6
    )
    layers = lm.theta_to_layers(theta.numpy(), 16)
    np.testing.assert_allclose(MLP(tuple(layers[0::2]), tuple(layers[1::2]))(x), net(x), atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_lm_analytic_jacobian_and_normal_equations_match_autodiff(dtype: torch.dtype) -> None:
    """Two networks at once (batched); the normal equations from the blocked buffer equal JᵀJ and
    Jᵀe of the autodiff Jacobian, whatever the chunking; float32 JᵀJ to float32 precision."""
    thetas = []
    for seed in (7, 8):
        _, params = _mlp(seed, (2, 16, 1))
        thetas.append(torch.cat([params[0].reshape(-1), params[1], params[2].reshape(-1), params[3]]))
    theta = torch.stack(thetas)
    x = torch.as_tensor(np.random.default_rng(2).uniform(-1, 1, size=(2, 40, 2)))
    y = torch.as_tensor(np.random.default_rng(3).uniform(-1, 1, size=(2, 40)))
    J, o = lm.jacobian(theta, x, 16)
    rtol = 1e-10 if dtype == torch.float64 else 1e-5
    JtJ, Jte, sse = lm.normal_equations(theta, x, y, 16, chunk=7, dtype=dtype)
    for c in range(2):
        J_auto = torch.func.jacrev(lambda th, c=c: y[c] - lm.forward(th[None], x[c : c + 1], 16)[0])(theta[c])
        torch.testing.assert_close(J[c], J_auto, rtol=1e-10, atol=1e-12)
        e = y[c] - o[c]
        torch.testing.assert_close(JtJ[c], J_auto.T @ J_auto, rtol=rtol, atol=rtol)
        torch.testing.assert_close(Jte[c], J_auto.T @ e, rtol=1e-10, atol=1e-12)
        assert float(sse[c]) == pytest.approx(0.5 * float(e @ e), rel=1e-12)


def test_numpy_rbf_equals_trainer_prediction() -> None:
    c, width = rbf.grid_centres(7)
    wb = np.random.default_rng(3).normal(size=len(c) + 1)
    x = np.random.default_rng(4).uniform(-1, 1, size=(200, 2))
    net = RBF(c, width, wb[:-1], float(wb[-1]))
    np.testing.assert_allclose(net(x), rbf.predict(x, c, width, wb), atol=1e-10)


EXTREME = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e6, max_value=1e6),
)


@settings(max_examples=200, deadline=None)
@given(e=EXTREME, edot=EXTREME)
def test_network_gain_positive_and_bounded(e: float, edot: float) -> None:
    norm = _norm()
    for net in (_mlp(11, (2, 16, 16, 1))[0], _mlp(12, (2, 16, 1))[0]):
        g = NetworkGain(net, norm)
        k = g.update(0.0, 0.004, e, edot, 0.0, 0.0)
        assert math.isfinite(k) and norm.k_min <= k <= norm.k_max
        kv = g.evaluate(np.array([e]), np.array([edot]))
        assert np.all(np.isfinite(kv)) and np.all((kv >= norm.k_min) & (kv <= norm.k_max))
    if not (math.isfinite(e) and math.isfinite(edot)):
        assert k == norm.k_max  # documented: non-finite input → k_max


def test_inputs_clipped_to_training_range() -> None:
    g = NetworkGain(_mlp(13, (2, 16, 1))[0], _norm())
    edge = g.update(0, 0, 0.5, 2.0, 0, 0)
    assert g.update(0, 0, 50.0, 1e4, 0, 0) == edge  # outside the region: value at its edge
    assert g.update(0, 0, -0.5, 0.0, 0, 0) == g.update(0, 0, -7.0, 0.0, 0, 0)


def _online(gamma: float = 5.0, sigma: float = 1.0) -> OnlineRBFGain:
    c, width = rbf.grid_centres(6)
    net = RBF(c, width, np.full(len(c), -0.3), -0.2)
    params = OnlineRBFParams(gamma=gamma, sigma=sigma, w_max=1.8, eta=0.2, k_max=2.0)
    return OnlineRBFGain(net, _norm(), params, np.full(len(c), 0.05))


def test_online_rbf_adapts_up_with_s_and_leaks_back() -> None:
    g = _online()
    k0 = g.update(0.0, 0.0, 0.1, 0.0, 0.0, 0.0)
    for i in range(500):
        k = g.update(i * 0.004, 0.004, 0.1, 0.0, 0.5, 1.0)
    assert k > k0 + 0.1  # large |s| raises the gain where the error is
    for i in range(5000):
        k_back = g.update(i * 0.004, 0.004, 0.1, 0.0, 0.0, 1.0)
    assert abs(k_back - k0) < 0.02  # σ-modification: back to the offline weights when s = 0
    g.reset()
    assert g.update(0.0, 0.0, 0.1, 0.0, 0.0, 0.0) == pytest.approx(k0)


@settings(max_examples=60, deadline=None)
@given(
    s=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e9, 1e9)),
    e=st.floats(allow_nan=True, allow_infinity=True),
    dt=st.one_of(st.just(0.004), st.floats(-1.0, 10.0), st.just(float("nan"))),
)
def test_online_rbf_weights_and_gain_stay_bounded(s: float, e: float, dt: float) -> None:
    g = _online(gamma=1e6)
    for _ in range(20):
        k = g.update(0.0, dt, e, 0.3, s, 1.0)
        assert math.isfinite(k) and 0.2 <= k <= 2.0
    assert np.all((g.w >= 0.0) & (g.w <= 1.8))


def test_online_params_rejected_when_invalid() -> None:
    with pytest.raises(WeightsError):
        OnlineRBFParams(gamma=float("nan"), sigma=1.0, w_max=1.0, eta=0.2, k_max=2.0)
    with pytest.raises(WeightsError):
        OnlineRBFParams(gamma=1.0, sigma=1.0, w_max=1.0, eta=3.0, k_max=2.0)


def test_bad_weights_files_give_one_line_errors(tmp_path) -> None:
    with pytest.raises(WeightsError, match="not found"):
        load_gains("lm", tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(WeightsError, match="cannot read"):
        load_networks("lm", bad)
    partial = tmp_path / "partial.npz"
    np.savez(partial, format_version=np.int64(1), kind=np.str_("mlp"))
    with pytest.raises(WeightsError, match="missing array"):
        load_networks("bp", partial)
    with pytest.raises(WeightsError, match="unknown network method"):
        load_networks("svm")
    with pytest.raises(WeightsError):
        Normalisation(np.array([0.0, 0.0]), np.array([0.0, 1.0]), 0.0, 1.0, 0.1, 1.0)


def test_single_sample_path_equals_batch_path() -> None:
    norm = _norm()
    x = np.random.default_rng(9).uniform(-1.0, 1.0, size=(100, 2)) * np.array([0.8, 3.0])
    c, width = rbf.grid_centres(6)
    nets = [_mlp(21, (2, 16, 16, 1))[0], _mlp(22, (2, 16, 1))[0], RBF(c, width, np.linspace(-1, 1, 36), 0.1)]
    for net in nets:
        g = NetworkGain(net, norm)
        per_step = [g.update(0.0, 0.004, a, b, 0.0, 0.0) for a, b in x]
        np.testing.assert_allclose(per_step, g.evaluate_x(x), rtol=0, atol=1e-12)
