"""ABPSMC trainer: 2-16-16-1 tanh networks, error backpropagation with gradient descent (thesis 5.3).

One trainer for any number of channels at once: the C networks are stacked along a leading
batch dimension and every operation is a batched matrix product (``torch.baddbmm``/``bmm``), so one
pass of the loop updates all six networks of ``quadlink train`` — the networks stay independent
(own initialisation, own shuffles, own stopping), only the arithmetic is shared.  A single network
is the case C = 1 (:func:`train_bp`).

Update (Eq. 5.6): θ ← θ − α g with α = 0.001 and g = ∂E/∂θ (Eq. 5.5) by backpropagation, where
E = ½ Σ_p e_p² is Eq. 5.3's sum of squared errors over the patterns p of the step and
e = d − o (Eq. 5.4), all on the normalised data.  The thesis does not give a batch; here
(``optimizer="sgd"``, the default) every epoch visits the shuffled training split (seeded
generator per network) in mini-batches of ``batch_size`` patterns, one step per mini-batch.
Because E is a *sum* over the mini-batch, α is a step per pattern: an epoch moves θ by about the
same distance whatever the batch size (a mini-batch step is the sum of its patterns' steps, taken
at one θ), so the batch size changes the wall time of an epoch, not how many epochs are needed, as
long as α·B stays below the stability bound of the loss curvature (docs/gains.md measures it).

Stopping, per network, checked once per epoch (MATLAB ``traingd``/``trainlm`` semantics):

* ``min_grad``: the norm of the gradient of the *mean* squared error over the whole training split
  (MATLAB's performance function) is below 1e-6.  It is estimated for free from the epoch's
  displacement (Σ of the epoch's steps = α Σ g); when that estimate is below 10 × min_grad the
  exact full-split gradient is computed and decides.
* ``max_fail``: the validation error has not improved for 6 consecutive epochs;
* ``plateau``: the best validation error improved by less than 0.1 % over the last 50 epochs
  (:class:`gains.fit.ValidationStop`);
* ``max_epochs``.  The weights with the best validation error are returned.  A network whose
  error turns non-finite stops with ``diverged`` (a batch too large for α, docs/gains.md).

``optimizer="gd"``: MATLAB ``traingd`` as the thesis's tool runs it: full batch, one step per
epoch on the gradient of the *mean* squared error, α = 0.001 — the evidence variant (it does not
fit in 1000 epochs, docs/gains.md).

Backpropagation is written out (forward pass keeping the layer outputs, then the deltas layer by
layer, Eq. 5.5), with each layer's bias folded into its weight matrix (inputs carry a constant 1),
so a step is a dozen batched kernels; ``tests/test_gains_training.py`` checks it against
``torch.autograd``.  float32 (the fit does not change against float64, docs/gains.md).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from gains.fit import (
    PLATEAU_TOL,
    PLATEAU_WINDOW,
    EpochCallback,
    TrainLog,
    ValidationStop,
    single_network,
    stack_splits,
)

log = logging.getLogger(__name__)

OPTIMIZERS = ("sgd", "gd")
#: Rows per block when a pass over a whole split is evaluated (memory O(C × CHUNK × 16)).
CHUNK = 1 << 16


@dataclass(frozen=True)
class BPConfig:
    """hidden: hidden layer sizes; lr: α (Eq. 5.6, per pattern for "sgd"); max_epochs; min_grad:
    stop when the full-split gradient norm of the MSE is below; max_fail: validation patience
    [epochs]; optimizer: "sgd" (mini-batch, Eq. 5.3 over each mini-batch) or "gd" (full batch,
    mean squared error, MATLAB traingd); batch_size: patterns per "sgd" step; plateau_window
    [epochs], plateau_tol: the plateau rule (gains.fit.ValidationStop)."""

    hidden: tuple[int, ...] = (16, 16)
    lr: float = 1e-3
    max_epochs: int = 1000
    min_grad: float = 1e-6
    max_fail: int = 6
    optimizer: str = "sgd"
    batch_size: int = 256
    plateau_window: int = PLATEAU_WINDOW
    plateau_tol: float = PLATEAU_TOL

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"unknown BP optimizer {self.optimizer!r} (one of {', '.join(OPTIMIZERS)})")
        if self.batch_size < 1 or self.max_epochs < 1 or self.max_fail < 1:
            raise ValueError("BP batch size, max_epochs and max_fail must be >= 1")
        if not (self.lr > 0 and self.min_grad >= 0):
            raise ValueError("BP learning rate must be > 0 and min_grad >= 0")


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


# ----------------------------------------------------------------------------------------------
# batched networks: [W0, b0, W1, b1, ...] with W_i (C, out, in), b_i (C, 1, out)


def stack_params(per_net: Sequence[list[torch.Tensor]]) -> list[torch.Tensor]:
    """[[W0, b0, W1, b1, ...] per network] → the same list stacked over a leading network axis."""
    out = []
    for j in range(len(per_net[0])):
        t = torch.stack([p[j] for p in per_net])
        out.append(t if j % 2 == 0 else t[:, None, :])
    return out


def unstack_params(A: list[torch.Tensor], c: int) -> list[np.ndarray]:
    """Network ``c`` of the stack → [W0, b0, W1, b1, ...] float64 arrays (networks.MLP layout)."""
    return [
        a[c].double().numpy().reshape(a.shape[1:] if j % 2 == 0 else (-1,)).copy() for j, a in enumerate(A)
    ]


def _forward(A: list[torch.Tensor], x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """x (C, B, 2) → (output (C, B, 1), layer inputs [x, h1, ...])."""
    acts = [x]
    h = x
    n = len(A) // 2
    for i in range(n):
        h = torch.baddbmm(A[2 * i + 1], h, A[2 * i].transpose(1, 2))
        if i < n - 1:
            h = torch.tanh(h)
            acts.append(h)
    return h, acts


def _backward(A: list[torch.Tensor], err: torch.Tensor, acts: list[torch.Tensor]) -> list[torch.Tensor]:
    """∂(½Σ err²)/∂θ for err = o − d (C, B, 1), same order as ``A``: backpropagation, Eq. 5.5."""
    n = len(A) // 2
    delta = err
    grads: list[torch.Tensor] = [torch.empty(0)] * len(A)
    for i in range(n - 1, -1, -1):
        grads[2 * i] = torch.bmm(delta.transpose(1, 2), acts[i])
        grads[2 * i + 1] = delta.sum(1, keepdim=True)
        if i > 0:
            h = acts[i]
            delta = torch.bmm(delta, A[2 * i])
            delta = torch.addcmul(delta, delta * h, h, value=-1.0)  # · tanh' = 1 − tanh²
    return grads


def sse_and_grad(
    A: list[torch.Tensor], x: torch.Tensor, y: torch.Tensor
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Eq. 5.3 E = ½ Σ_p (d_p − o_p)² per network (C,) and g = ∂E/∂θ (Eq. 5.5); x (C, B, 2), y (C, B)."""
    o, acts = _forward(A, x)
    err = o - y[..., None]
    return 0.5 * (err * err).sum((1, 2)), _backward(A, err, acts)


def _sgd_step(A: list[torch.Tensor], x: torch.Tensor, y: torch.Tensor, lr: float) -> torch.Tensor:
    """One step of Eq. 5.6 on the mini-batch's Eq. 5.3 → 2E = Σ err² before the step (C,)."""
    o, acts = _forward(A, x)
    err = o - y[..., None]
    for a, g in zip(A, _backward(A, err, acts), strict=True):
        a.sub_(g, alpha=lr)
    return torch.linalg.vector_norm(err, dim=(1, 2)) ** 2


def split_mse_and_grad(
    A: list[torch.Tensor], x: torch.Tensor, y: torch.Tensor
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Mean squared error over the whole split (C,) and its exact gradient, in blocks of CHUNK."""
    n = x.shape[1]
    sse = torch.zeros(x.shape[0], dtype=torch.float64)
    grads = [torch.zeros_like(a) for a in A]
    for i in range(0, n, CHUNK):
        s, g = sse_and_grad(A, x[:, i : i + CHUNK], y[:, i : i + CHUNK])
        sse += s.double()
        for acc, gi in zip(grads, g, strict=True):
            acc.add_(gi)
    return 2.0 * sse / n, [g.mul_(2.0 / n) for g in grads]  # MSE = 2 E / n


def split_mse(A: list[torch.Tensor], x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean squared error over a split (C,), forward only."""
    n = x.shape[1]
    sse = torch.zeros(x.shape[0], dtype=torch.float64)
    for i in range(0, n, CHUNK):
        err = _forward(A, x[:, i : i + CHUNK])[0][..., 0] - y[:, i : i + CHUNK]
        sse += (err.double() ** 2).sum(1)
    return sse / max(n, 1)


def _norms(grads: list[torch.Tensor]) -> np.ndarray:
    total = torch.zeros(grads[0].shape[0], dtype=torch.float64)
    for g in grads:
        total += torch.sum(g.double() ** 2, (1, 2))
    return torch.sqrt(total).numpy()


def train_bp_batched(
    X: Sequence[np.ndarray],
    y: Sequence[np.ndarray],
    Xv: Sequence[np.ndarray],
    yv: Sequence[np.ndarray],
    cfg: BPConfig,
    seeds: Sequence[int],
    on_epoch: EpochCallback | None = None,
) -> list[tuple[list[np.ndarray], TrainLog]]:
    """Train C networks on their normalised data (X[c] (N, 2), y[c] (N,), same N for all c; the
    validation splits likewise) → per network (parameters [W0, b0, ...] float64, log).

    ``on_epoch(epoch, train_mse (C,), val_mse (C,))`` after each epoch (NaN for stopped networks).
    history_train[i] is the training MSE of epoch i+1 ("sgd": the mean over the epoch of each
    mini-batch's error just before its step, as usual for SGD; "gd": the full split before the
    step), history_val[i] the validation MSE after the epoch."""
    t0 = time.perf_counter()
    C = len(seeds)
    f32 = torch.float32
    xt, yt, xv, yvt = stack_splits(X, y, Xv, yv, C, f32)
    n = xt.shape[1]
    sizes = (2, *cfg.hidden, 1)
    A = stack_params([init_mlp(sizes, int(s), f32) for s in seeds])
    gens = [torch.Generator().manual_seed(int(s) + 1) for s in seeds]
    batch = n if cfg.optimizer == "gd" else cfg.batch_size
    logs = [TrainLog(extra={"optimizer": cfg.optimizer, "lr": cfg.lr, "batch_size": batch}) for _ in seeds]
    stops = [ValidationStop(cfg.max_fail, cfg.plateau_window, cfg.plateau_tol) for _ in seeds]
    best: list[list[np.ndarray]] = [unstack_params(A, c) for c in range(C)]
    grad_norm = np.full(C, np.nan)
    steps = 0
    active = list(range(C))  # networks still training; row r of A is network active[r]
    xa, ya, xva, yva = xt, yt, xv, yvt
    with torch.no_grad():
        for epoch in range(1, cfg.max_epochs + 1):
            start = [a.clone() for a in A]
            if cfg.optimizer == "gd":  # Eq. 5.6 on the full-split mean squared error
                mse, grads = split_mse_and_grad(A, xa, ya)
                train_mse = mse.numpy()
                for a, g in zip(A, grads, strict=True):
                    a.sub_(g, alpha=cfg.lr)
                est = _norms(grads)
                steps += 1
            else:
                perms = [torch.randperm(n, generator=gens[c]) for c in active]
                xs = torch.stack([xa[r].index_select(0, p) for r, p in enumerate(perms)])
                ys = torch.stack([ya[r].index_select(0, p) for r, p in enumerate(perms)])
                sse2 = torch.zeros(len(active), dtype=torch.float64)
                for i in range(0, n, batch):
                    sse2 += _sgd_step(A, xs[:, i : i + batch], ys[:, i : i + batch], cfg.lr)
                    steps += 1
                train_mse = (sse2 / n).numpy()
                # Σ of the epoch's steps = α Σ g_b, and Σ g_b ≈ (n/2) ∇MSE near a stationary point
                est = _norms([(s0 - a) * (2.0 / (cfg.lr * n)) for s0, a in zip(start, A, strict=True)])
            val_mse = split_mse(A, xva, yva).numpy()
            tr = np.full(C, np.nan)
            va = np.full(C, np.nan)
            done_rows: list[int] = []
            if cfg.optimizer == "gd":  # the gradient of the step is the exact one (before the step)
                exact = dict(enumerate(est))
            else:
                check = [r for r in range(len(active)) if est[r] < 10.0 * cfg.min_grad]
                exact = {}
                if check:
                    g_exact = split_mse_and_grad(_rows(A, check), xa[check], ya[check])[1]
                    exact = dict(zip(check, _norms(g_exact), strict=True))
            for r, c in enumerate(active):
                lg = logs[c]
                lg.history_train.append(float(train_mse[r]))
                lg.history_val.append(float(val_mse[r]))
                lg.epochs = epoch
                tr[c], va[c] = train_mse[r], val_mse[r]
                improved, why = stops[c].step(float(val_mse[r]), epoch)
                if improved:
                    best[c] = unstack_params(A, r)
                grad_norm[c] = exact.get(r, est[r])
                if not (np.isfinite(train_mse[r]) and np.isfinite(val_mse[r])):
                    lg.stop_reason = "diverged"  # α·batch above the stability bound; best weights kept
                elif r in exact and exact[r] < cfg.min_grad:
                    lg.stop_reason = "min_grad"
                elif why:
                    lg.stop_reason = why
                if lg.stop_reason:
                    done_rows.append(r)
            if on_epoch is not None:
                on_epoch(epoch, tr, va)
            if done_rows:
                keep = [r for r in range(len(active)) if r not in done_rows]
                active = [active[r] for r in keep]
                if not active:
                    break
                A = _rows(A, keep)
                xa, ya, xva, yva = xa[keep], ya[keep], xva[keep], yva[keep]
    seconds = time.perf_counter() - t0
    for c, lg in enumerate(logs):
        lg.stop_reason = lg.stop_reason or "max_epochs"
        lg.seconds = seconds  # the networks share the wall time
        lg.extra.update(best_epoch=stops[c].best_epoch, final_grad_norm=float(grad_norm[c]))
        lg.extra["steps"] = lg.epochs * (1 if cfg.optimizer == "gd" else -(-n // batch))
    log.debug("bp: %d networks, %d steps in %.1f s", C, steps, seconds)
    return [(best[c], logs[c]) for c in range(C)]


def _rows(A: list[torch.Tensor], rows: list[int]) -> list[torch.Tensor]:
    idx = torch.as_tensor(rows, dtype=torch.long)
    return [a.index_select(0, idx) for a in A]


train_bp = single_network(train_bp_batched)
