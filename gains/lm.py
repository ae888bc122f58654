"""ALMSMC trainer: 2-16-1 tanh network, Levenberg–Marquardt written on torch (thesis 5.2, 5.4).

Each epoch (Eq. 5.3-5.26, with e = d − o, Eq. 5.4, and J = ∂e/∂θ, Eq. 5.18):

    JᵀJ and Jᵀe accumulated over the training split in chunks (float64, analytic Jacobian of the
    one-hidden-layer net), then, as MATLAB ``trainlm``:
    repeat:  Δθ = −(JᵀJ + μI)⁻¹ Jᵀe                   (Eq. 5.26, Cholesky/solve in float64)
             if E(θ + Δθ) < E(θ):  accept, μ ← μ·μ_dec, next epoch
             else                  μ ← μ·μ_inc;  give up (stop training) when μ > μ_max

μ starts at 0.01, μ_dec = 0.1, μ_inc = 10, μ_max = 1e10; at most 1000 epochs; stops when the
gradient norm of the mean squared error (normalised units) is below 1e-6, or after 6 consecutive
epochs without a better validation error (``max_fail``); the best-validation weights are returned.
The Jacobian is analytic: for o = W₂ tanh(W₁x + b₁) + b₂ and a = W₂ ⊙ (1 − h²),
∂o/∂W₁ = a xᵀ, ∂o/∂b₁ = a, ∂o/∂W₂ = h, ∂o/∂b₂ = 1 (and J = −∂o/∂θ).  Memory is O(chunk × 65).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from gains.bp import init_mlp
from gains.fit import TrainLog, ValidationStop


@dataclass(frozen=True)
class LMConfig:
    """hidden: hidden units; mu: initial μ; mu_dec, mu_inc, mu_max: trainlm's adaptation;
    max_epochs; min_grad; max_fail; chunk: rows per Jacobian block."""

    hidden: int = 16
    mu: float = 0.01
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    max_epochs: int = 1000
    min_grad: float = 1e-6
    max_fail: int = 6
    chunk: int = 65536


def _unpack(theta: torch.Tensor, H: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    W1 = theta[: 2 * H].reshape(H, 2)
    b1 = theta[2 * H : 3 * H]
    W2 = theta[3 * H : 4 * H]
    b2 = theta[4 * H]
    return W1, b1, W2, b2


def _forward(theta: torch.Tensor, x: torch.Tensor, H: int) -> torch.Tensor:
    W1, b1, W2, b2 = _unpack(theta, H)
    return torch.tanh(x @ W1.T + b1) @ W2 + b2


def _sse(theta: torch.Tensor, x: torch.Tensor, y: torch.Tensor, H: int, chunk: int) -> float:
    total = 0.0
    for i in range(0, len(x), chunk):
        e = y[i : i + chunk] - _forward(theta, x[i : i + chunk], H)
        total += float(e @ e)
    return 0.5 * total  # Eq. 5.3


def _jacobian_block(theta: torch.Tensor, x: torch.Tensor, H: int) -> tuple[torch.Tensor, torch.Tensor]:
    """→ (J = ∂e/∂θ (N, P), network output o (N,)) for the rows x (analytic, see module doc)."""
    W1, b1, W2, b2 = _unpack(theta, H)
    h = torch.tanh(x @ W1.T + b1)
    a = (1.0 - h * h) * W2
    dW1 = (a[:, :, None] * x[:, None, :]).reshape(len(x), 2 * H)
    do = torch.cat([dW1, a, h, torch.ones(len(x), 1, dtype=x.dtype)], 1)
    return -do, h @ W2 + b2


def normal_equations(
    theta: torch.Tensor, x: torch.Tensor, y: torch.Tensor, H: int, chunk: int
) -> tuple[torch.Tensor, torch.Tensor, float]:
    """→ (JᵀJ (P, P), Jᵀe (P,), SSE) with J = ∂e/∂θ (Eq. 5.18), accumulated in chunks (float64)."""
    P = theta.numel()
    JtJ = torch.zeros(P, P, dtype=torch.float64)
    Jte = torch.zeros(P, dtype=torch.float64)
    sse = 0.0
    for i in range(0, len(x), chunk):
        J, o = _jacobian_block(theta, x[i : i + chunk], H)
        e = y[i : i + chunk] - o  # Eq. 5.4
        JtJ.addmm_(J.T, J)  # Eq. 5.23 (Gauss-Newton Hessian)
        Jte.addmv_(J.T, e)  # Eq. 5.20
        sse += 0.5 * float(e @ e)
    return JtJ, Jte, sse


def jacobian(theta: torch.Tensor, x: torch.Tensor, H: int) -> torch.Tensor:
    """Full J = ∂e/∂θ (N, P) for small N (tests compare it with torch.func.jacrev)."""
    return _jacobian_block(theta, x, H)[0]


def theta_to_layers(theta: np.ndarray, H: int) -> list[np.ndarray]:
    """Flat θ → [W0 (H, 2), b0 (H,), W1 (1, H), b1 (1,)] as in networks.MLP."""
    return [
        theta[: 2 * H].reshape(H, 2).copy(),
        theta[2 * H : 3 * H].copy(),
        theta[3 * H : 4 * H].reshape(1, H).copy(),
        theta[4 * H : 4 * H + 1].copy(),
    ]


def train_lm(
    Xtr: np.ndarray,
    ytr: np.ndarray,
    Xva: np.ndarray,
    yva: np.ndarray,
    cfg: LMConfig,
    seed: int,
    on_epoch: Callable[[int, float, float], None] | None = None,
) -> tuple[list[np.ndarray], TrainLog]:
    """Train on normalised data; → (layers [W0, b0, W1, b1] float64, log)."""
    t0 = time.perf_counter()
    H = cfg.hidden
    dt = torch.float64
    x, y = torch.as_tensor(Xtr, dtype=dt), torch.as_tensor(ytr, dtype=dt)
    xv, yv = torch.as_tensor(Xva, dtype=dt), torch.as_tensor(yva, dtype=dt)
    W1, b1, W2, b2 = init_mlp((2, H, 1), seed, dt)
    theta = torch.cat([W1.reshape(-1), b1, W2.reshape(-1), b2])
    P = theta.numel()
    eye = torch.eye(P, dtype=dt)
    mu = cfg.mu
    n = len(x)
    stop = ValidationStop(cfg.max_fail)
    best = theta.clone()
    log = TrainLog(extra={"mu0": cfg.mu})
    reason = "max_epochs"
    gnorm = float("nan")
    n_solves = 0
    for epoch in range(1, cfg.max_epochs + 1):
        JtJ, Jte, sse = normal_equations(theta, x, y, H, cfg.chunk)
        gnorm = float(torch.linalg.norm(2.0 * Jte / n))  # ∇ of the MSE (Eq. 5.19/5.20)
        if gnorm < cfg.min_grad:
            reason = "min_grad"
            break
        accepted = False
        while mu <= cfg.mu_max:
            step = -torch.linalg.solve(JtJ + mu * eye, Jte)  # Eq. 5.26
            n_solves += 1
            trial = theta + step
            sse2 = _sse(trial, x, y, H, cfg.chunk)
            if sse2 < sse:
                theta, accepted = trial, True
                mu *= cfg.mu_dec
                sse = sse2
                break
            mu *= cfg.mu_inc
        if not accepted:
            reason = "mu_max"
            break
        train_mse = 2.0 * sse / n
        with torch.no_grad():
            ev = yv - _forward(theta, xv, H)
            val_mse = float(ev @ ev) / max(len(yv), 1)
        log.history_train.append(train_mse)
        log.history_val.append(val_mse)
        log.epochs = epoch
        improved, done = stop.step(val_mse, epoch)
        if improved:
            best = theta.clone()
        if on_epoch is not None:
            on_epoch(epoch, train_mse, val_mse)
        if done:
            reason = "max_fail"
            break
    log.stop_reason = reason
    log.seconds = time.perf_counter() - t0
    log.extra.update(best_epoch=stop.best_epoch, final_mu=mu, final_grad_norm=gnorm, solves=n_solves)
    return theta_to_layers(best.numpy(), H), log
