"""ABPSMC trainer: 2-16-16-1 tanh network, error backpropagation with gradient descent (thesis 5.3).

Update (Eq. 5.6): θ_{k+1} = θ_k − α g_k, g = ∂E/∂θ (Eq. 5.5) by backpropagation, α = 0.001,
full batch (one step per epoch over the whole training split, as MATLAB ``traingd``), E = mean
squared error on the normalised data.  At most 1000 epochs; stops when ‖g‖ < 1e-6 or when the
validation error has not improved for 6 consecutive epochs (MATLAB ``max_fail``); the weights with
the best validation error are returned.

``optimizer="adam"`` is a documented variant (same network, Adam with the given lr, mini-batches)
for when plain GD with α = 0.001 cannot fit in 1000 epochs; it is never used silently.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from gains.fit import TrainLog, ValidationStop


@dataclass(frozen=True)
class BPConfig:
    """hidden: hidden layer sizes; lr: α (Eq. 5.6); max_epochs; min_grad: stop when ‖g‖ below;
    max_fail: validation patience; optimizer: "gd" (thesis) or "adam" (variant);
    batch_size: mini-batch size for "adam" (GD is always full batch)."""

    hidden: tuple[int, ...] = (16, 16)
    lr: float = 1e-3
    max_epochs: int = 1000
    min_grad: float = 1e-6
    max_fail: int = 6
    optimizer: str = "gd"
    batch_size: int = 4096


def init_mlp(sizes: tuple[int, ...], seed: int, dtype: torch.dtype) -> list[torch.Tensor]:
    """Parameters [W0, b0, W1, b1, ...], W: (out, in), uniform ±1/sqrt(in) (torch Linear default),
    from a seeded generator."""
    g = torch.Generator().manual_seed(seed)
    params = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        bound = 1.0 / np.sqrt(n_in)
        params.append((torch.rand(n_out, n_in, generator=g, dtype=dtype) * 2 - 1) * bound)
        params.append((torch.rand(n_out, generator=g, dtype=dtype) * 2 - 1) * bound)
    return params


def mlp_forward(params: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """tanh hidden layers, linear output; x (N, 2) → (N,).  Same maths as networks.MLP."""
    h = x
    n = len(params) // 2
    for i in range(n):
        h = h @ params[2 * i].T + params[2 * i + 1]
        if i < n - 1:
            h = torch.tanh(h)
    return h[:, 0]


def train_bp(
    Xtr: np.ndarray,
    ytr: np.ndarray,
    Xva: np.ndarray,
    yva: np.ndarray,
    cfg: BPConfig,
    seed: int,
    on_epoch: Callable[[int, float, float], None] | None = None,
) -> tuple[list[np.ndarray], TrainLog]:
    """Train on normalised data; → (parameters [W0, b0, ...] as float64 arrays, log)."""
    t0 = time.perf_counter()
    dtype = torch.float32
    xt, yt = torch.as_tensor(Xtr, dtype=dtype), torch.as_tensor(ytr, dtype=dtype)
    xv, yv = torch.as_tensor(Xva, dtype=dtype), torch.as_tensor(yva, dtype=dtype)
    params = init_mlp((2, *cfg.hidden, 1), seed, dtype)
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=cfg.lr) if cfg.optimizer == "adam" else None
    if cfg.optimizer not in ("gd", "adam"):
        raise ValueError(f"unknown BP optimizer {cfg.optimizer!r}")
    gen = torch.Generator().manual_seed(seed + 1)
    stop = ValidationStop(cfg.max_fail)
    log = TrainLog(extra={"optimizer": cfg.optimizer, "lr": cfg.lr})
    best = [p.detach().clone() for p in params]
    reason = "max_epochs"
    for epoch in range(1, cfg.max_epochs + 1):
        if opt is None:  # Eq. 5.6, full batch
            loss = torch.mean((mlp_forward(params, xt) - yt) ** 2)
            grads = torch.autograd.grad(loss, params)
            gnorm = float(torch.sqrt(sum(torch.sum(g * g) for g in grads)))
            with torch.no_grad():
                for p, g in zip(params, grads, strict=True):
                    p -= cfg.lr * g
            train_mse = float(loss.detach())
        else:
            perm = torch.randperm(len(xt), generator=gen)
            total = 0.0
            for i in range(0, len(xt), cfg.batch_size):
                idx = perm[i : i + cfg.batch_size]
                opt.zero_grad()
                loss = torch.mean((mlp_forward(params, xt[idx]) - yt[idx]) ** 2)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            train_mse = total / len(xt)
            loss = torch.mean((mlp_forward(params, xt) - yt) ** 2)
            grads = torch.autograd.grad(loss, params)
            gnorm = float(torch.sqrt(sum(torch.sum(g * g) for g in grads)))
        with torch.no_grad():
            val_mse = float(torch.mean((mlp_forward(params, xv) - yv) ** 2))
        log.history_train.append(train_mse)
        log.history_val.append(val_mse)
        log.epochs = epoch
        improved, done = stop.step(val_mse, epoch)
        if improved:
            best = [p.detach().clone() for p in params]
        if on_epoch is not None:
            on_epoch(epoch, train_mse, val_mse)
        if gnorm < cfg.min_grad:
            reason = "min_grad"
            break
        if done:
            reason = "max_fail"
            break
    log.stop_reason = reason
    log.seconds = time.perf_counter() - t0
    log.extra["best_epoch"] = stop.best_epoch
    log.extra["final_grad_norm"] = gnorm
    return [p.double().numpy().copy() for p in best], log
