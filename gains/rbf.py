"""ARBFSMC trainer: Gaussian radial-basis-function network, fixed centres, least-squares weights.

Design (documented in docs/gains.md):

* Centres: a regular n×n grid over the normalised input square [-1, 1]² (inputs are clipped to
  the training range, i.e. to that square, both in training and in flight), so the whole region
  the network may be asked about is covered evenly.
* Width: σ_rbf = grid spacing 2/(n − 1), neighbouring Gaussians cross at exp(−1/2) ≈ 0.61,
  which gives a smooth interpolant without ill-conditioning.
* Output weights w and bias b: linear least squares on the training split (exact optimum for
  fixed centres and width), normal equations ΦᵀΦ accumulated in chunks in float64 with a tiny
  ridge term λ = 1e-8 · tr(ΦᵀΦ)/M for conditioning; no gradient refinement.
* n is chosen from ``grid_sizes`` by the validation error (model selection on the validation
  split; the test split is never looked at).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from gains.fit import TrainLog


@dataclass(frozen=True)
class RBFConfig:
    """grid_sizes: candidate n (n×n centres); ridge: λ relative to tr(ΦᵀΦ)/M; chunk: rows per block."""

    grid_sizes: tuple[int, ...] = (6, 8, 10, 12)
    ridge: float = 1e-8
    chunk: int = 65536


def grid_centres(n: int) -> tuple[np.ndarray, float]:
    """n×n grid over [-1, 1]² → (centres (n², 2), width = spacing)."""
    g = np.linspace(-1.0, 1.0, n)
    c = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    return c, 2.0 / (n - 1)


def _features(x: torch.Tensor, c: torch.Tensor, width: float) -> torch.Tensor:
    d2 = torch.cdist(x, c) ** 2
    phi = torch.exp(-0.5 * d2 / (width * width))
    return torch.cat([phi, torch.ones(len(x), 1, dtype=x.dtype)], 1)  # last column: bias


def fit_weights(
    x: np.ndarray, y: np.ndarray, centres: np.ndarray, width: float, cfg: RBFConfig
) -> np.ndarray:
    """Least-squares [w (M,), b] for fixed centres/width on normalised data."""
    xt, yt = torch.as_tensor(x, dtype=torch.float64), torch.as_tensor(y, dtype=torch.float64)
    c = torch.as_tensor(centres, dtype=torch.float64)
    M = len(centres) + 1
    A = torch.zeros(M, M, dtype=torch.float64)
    r = torch.zeros(M, dtype=torch.float64)
    for i in range(0, len(xt), cfg.chunk):
        phi = _features(xt[i : i + cfg.chunk], c, width)
        A.addmm_(phi.T, phi)
        r.addmv_(phi.T, yt[i : i + cfg.chunk])
    lam = cfg.ridge * float(torch.trace(A)) / M
    return torch.linalg.solve(A + lam * torch.eye(M, dtype=torch.float64), r).numpy()


def predict(x: np.ndarray, centres: np.ndarray, width: float, wb: np.ndarray) -> np.ndarray:
    xt = torch.as_tensor(x, dtype=torch.float64)
    out = _features(xt, torch.as_tensor(centres, dtype=torch.float64), width) @ torch.as_tensor(wb)
    return out.numpy()


def train_rbf(
    Xtr: np.ndarray, ytr: np.ndarray, Xva: np.ndarray, yva: np.ndarray, cfg: RBFConfig
) -> tuple[dict[str, np.ndarray | float], TrainLog]:
    """→ ({centres, width, weights, bias}, log) on normalised data; n chosen by validation MSE."""
    t0 = time.perf_counter()
    log = TrainLog()
    best: dict[str, np.ndarray | float] = {}
    best_val = float("inf")
    for n in cfg.grid_sizes:
        c, width = grid_centres(n)
        wb = fit_weights(Xtr, ytr, c, width, cfg)
        tr = float(np.mean((predict(Xtr, c, width, wb) - ytr) ** 2))
        va = float(np.mean((predict(Xva, c, width, wb) - yva) ** 2))
        log.history_train.append(tr)
        log.history_val.append(va)
        log.extra[f"val_mse_n{n}"] = va
        if va < best_val:
            best_val = va
            best = {"centres": c, "width": width, "weights": wb[:-1].copy(), "bias": float(wb[-1])}
            log.extra["grid"] = n
    log.epochs = 1  # one least-squares solve per candidate grid
    log.stop_reason = "least_squares"
    log.seconds = time.perf_counter() - t0
    return best, log


def online_warm_start(
    centres: np.ndarray,
    width: float,
    k_target: np.ndarray,
    grid: np.ndarray,
    eta: float,
    w_max: float,
    iters: int = 3000,
) -> np.ndarray:
    """ŵ₀ = argmin ‖η + Φŵ − k_target‖² subject to 0 ≤ ŵ ≤ w_max (projected gradient, step 1/L).

    grid (G, 2): normalised points covering the training region; k_target (G,): the offline
    network's k there.  The online gain starts from, and leaks back to, this ŵ₀.
    """
    torch.set_num_threads(1)  # a 144 × 144 problem: threads only contend
    A = torch.exp(-0.5 * torch.cdist(torch.as_tensor(grid), torch.as_tensor(centres)) ** 2 / (width * width))
    b = torch.as_tensor(k_target, dtype=torch.float64) - eta
    Q, r = A.T @ A, A.T @ b  # ∇ ½‖Aŵ − b‖² = Qŵ − r: the iteration works on M × M, not G × M
    L = float(torch.linalg.eigvalsh(Q)[-1])
    w = torch.clamp(torch.linalg.lstsq(A, b[:, None]).solution[:, 0], 0.0, w_max)
    for _ in range(iters):
        w = torch.clamp(w - (Q @ w - r) / L, 0.0, w_max)
    return w.numpy()
