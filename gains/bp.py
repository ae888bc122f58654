"""ABPSMC trainer: 2-16-16-1 tanh network, error backpropagation with gradient descent (thesis 5.3).

Update (Eq. 5.6): θ ← θ − α g, g = ∂E/∂θ (Eq. 5.5) computed by backpropagation, α = 0.001,
E = mean squared error on the normalised data.  The thesis says "gradient descent" without a batch
size; the default here is **plain mini-batch stochastic gradient descent** (``optimizer="sgd"``):
each epoch visits the shuffled training split (seeded generator) in mini-batches of
``batch_size`` and takes one step Eq. 5.6 per mini-batch, no momentum.  At most ``max_epochs``
epochs; once per epoch the *full-batch* gradient norm ‖g‖ is computed and training stops when it
is below 1e-6, or when the validation error has not improved for 6 consecutive epochs (MATLAB
``max_fail``); the weights with the best validation error are returned.

``optimizer="gd"``: full batch (one step per epoch over the whole split, MATLAB ``traingd``);
with α = 0.001 it does not fit in 1000 epochs (docs/gains.md).  ``optimizer="adam"``: the
documented Adam variant (same network, Adam with the given lr, mini-batches).  Neither is used
silently: the log records the optimizer and batch size.

Backpropagation is written out (forward pass keeping the layer outputs, then the deltas layer by
layer, Eq. 5.5) instead of autograd: for 2-16-16-1 on mini-batches of 32 the per-step cost is
dominated by per-operation overhead, and the explicit form needs about a third of autograd's time.
``tests/test_gains_training.py`` checks it against ``torch.autograd``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from gains.fit import TrainLog, ValidationStop

OPTIMIZERS = ("sgd", "gd", "adam")


@dataclass(frozen=True)
class BPConfig:
    """hidden: hidden layer sizes; lr: α (Eq. 5.6); max_epochs; min_grad: stop when the full-batch
    ‖g‖ is below; max_fail: validation patience [epochs]; optimizer: "sgd" (thesis, mini-batch),
    "gd" (full batch) or "adam" (variant); batch_size: mini-batch size for "sgd" and "adam"."""

    hidden: tuple[int, ...] = (16, 16)
    lr: float = 1e-3
    max_epochs: int = 1000
    min_grad: float = 1e-6
    max_fail: int = 6
    optimizer: str = "sgd"
    batch_size: int = 32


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


def loss_and_grad(
    params: list[torch.Tensor], x: torch.Tensor, y: torch.Tensor
) -> tuple[float, list[torch.Tensor]]:
    """E = mean (ŷ − y)² and g = ∂E/∂θ by backpropagation (Eq. 5.5), same order as ``params``."""
    n = len(params) // 2
    acts = [x]  # layer inputs
    h = x
    for i in range(n):
        h = torch.addmm(params[2 * i + 1], h, params[2 * i].T)
        if i < n - 1:
            h = torch.tanh(h)
            acts.append(h)
    err = h[:, 0] - y
    loss = float(torch.dot(err, err)) / len(y)
    delta = (err * (2.0 / len(y)))[:, None]  # ∂E/∂(output pre-activation)
    grads: list[torch.Tensor] = [torch.empty(0)] * len(params)
    for i in range(n - 1, -1, -1):
        grads[2 * i] = delta.T @ acts[i]
        grads[2 * i + 1] = delta.sum(0)
        if i > 0:
            a = acts[i]
            delta = (delta @ params[2 * i]) * (1.0 - a * a)  # tanh' = 1 − tanh²
    return loss, grads


def _norm(grads: list[torch.Tensor]) -> float:
    return float(torch.sqrt(sum(torch.sum(g * g) for g in grads)))


def train_bp(
    Xtr: np.ndarray,
    ytr: np.ndarray,
    Xva: np.ndarray,
    yva: np.ndarray,
    cfg: BPConfig,
    seed: int,
    on_epoch: Callable[[int, float, float], None] | None = None,
) -> tuple[list[np.ndarray], TrainLog]:
    """Train on normalised data; → (parameters [W0, b0, ...] as float64 arrays, log).

    history_train[i] is the full-batch training MSE after epoch i+1 (the loss whose gradient norm
    the stopping rule tests), history_val[i] the validation MSE."""
    if cfg.optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown BP optimizer {cfg.optimizer!r} (one of {', '.join(OPTIMIZERS)})")
    if cfg.batch_size < 1:
        raise ValueError("BP batch size must be >= 1")
    t0 = time.perf_counter()
    dtype = torch.float32
    xt, yt = torch.as_tensor(Xtr, dtype=dtype), torch.as_tensor(ytr, dtype=dtype)
    xv, yv = torch.as_tensor(Xva, dtype=dtype), torch.as_tensor(yva, dtype=dtype)
    params = init_mlp((2, *cfg.hidden, 1), seed, dtype)
    opt = None
    if cfg.optimizer == "adam":
        for p in params:
            p.grad = torch.zeros_like(p)
        opt = torch.optim.Adam(params, lr=cfg.lr)
    gen = torch.Generator().manual_seed(seed + 1)
    stop = ValidationStop(cfg.max_fail)
    log = TrainLog(
        extra={
            "optimizer": cfg.optimizer,
            "lr": cfg.lr,
            "batch_size": len(xt) if cfg.optimizer == "gd" else cfg.batch_size,
        }
    )
    best = [p.clone() for p in params]
    reason = "max_epochs"
    steps = 0
    gnorm = float("nan")
    with torch.no_grad():
        for epoch in range(1, cfg.max_epochs + 1):
            if cfg.optimizer == "gd":  # Eq. 5.6 on the full batch
                train_mse, grads = loss_and_grad(params, xt, yt)
                gnorm = _norm(grads)
                for p, g in zip(params, grads, strict=True):
                    p.sub_(g, alpha=cfg.lr)
                steps += 1
            else:
                xs, ys = xt[perm := torch.randperm(len(xt), generator=gen)], yt[perm]
                for i in range(0, len(xt), cfg.batch_size):
                    _, grads = loss_and_grad(params, xs[i : i + cfg.batch_size], ys[i : i + cfg.batch_size])
                    if opt is None:  # Eq. 5.6 on one mini-batch
                        for p, g in zip(params, grads, strict=True):
                            p.sub_(g, alpha=cfg.lr)
                    else:
                        for p, g in zip(params, grads, strict=True):
                            p.grad.copy_(g)
                        opt.step()
                    steps += 1
                train_mse, grads = loss_and_grad(params, xt, yt)  # full-batch gradient: stopping test
                gnorm = _norm(grads)
            err = mlp_forward(params, xv) - yv
            val_mse = float(torch.dot(err, err)) / max(len(yv), 1)
            log.history_train.append(train_mse)
            log.history_val.append(val_mse)
            log.epochs = epoch
            improved, done = stop.step(val_mse, epoch)
            if improved:
                best = [p.clone() for p in params]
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
    log.extra["steps"] = steps
    return [p.double().numpy().copy() for p in best], log
