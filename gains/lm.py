"""ALMSMC trainer: 2-16-1 tanh networks, Levenberg–Marquardt written on torch (thesis 5.2, 5.4).

Like :mod:`gains.bp`, one trainer for C networks at once (batched over a leading dimension: one
pass over the data accumulates the normal equations of all six channels, one batched solve serves
them all); each network keeps its own θ, μ and stopping state.  One network is C = 1
(:func:`train_lm`).

Each epoch (Eq. 5.3-5.26, with e = d − o, Eq. 5.4, and J = ∂e/∂θ, Eq. 5.18):

    JᵀJ and Jᵀe accumulated over the training split in chunks (analytic Jacobian of the
    one-hidden-layer net), then, as MATLAB ``trainlm``:
    repeat:  Δθ = −(JᵀJ + μI)⁻¹ Jᵀe                   (Eq. 5.26, solve in float64)
             if E(θ + Δθ) < E(θ):  accept, μ ← μ·μ_dec, next epoch
             else                  μ ← μ·μ_inc;  give up (stop training) when μ > μ_max

μ starts at 0.01, μ_dec = 0.1, μ_inc = 10, μ_max = 1e10; at most 1000 epochs; stops when the
gradient norm of the mean squared error (normalised units) is below 1e-6, after 6 consecutive
epochs without a better validation error (``max_fail``), or when the best validation error improved
by less than 0.1 % over 50 epochs (``plateau``, :class:`gains.fit.ValidationStop`); the
best-validation weights are returned.

The Jacobian is analytic: for o = W₂ tanh(W₁x + b₁) + b₂ and a = W₂ ⊙ (1 − h²),
∂o/∂W₁ = a xᵀ, ∂o/∂b₁ = a, ∂o/∂W₂ = h, ∂o/∂b₂ = 1 (and J = −∂o/∂θ).  Memory is O(C × chunk × 65).
Precision: θ, the forward pass, e, Jᵀe, E (the accept test, Eq. 5.3) and the solve in float64;
the product JᵀJ (the O(N·P²) work) in float32 chunks summed in float64 (``ne_dtype``; the fit is
unchanged against float64, docs/gains.md).  A step is accepted on the float64 E, so a rounding
error in JᵀJ can only cost a retry with a larger μ, never a worse fit; it limits a zero-residual
fit to about 1e-7 of JᵀJ, far below the gain data's noise.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from gains.bp import init_mlp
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


@dataclass(frozen=True)
class LMConfig:
    """hidden: hidden units; mu: initial μ; mu_dec, mu_inc, mu_max: trainlm's adaptation;
    max_epochs; min_grad; max_fail; plateau_window, plateau_tol (gains.fit); chunk: rows per
    block; ne_dtype: "float32" | "float64" for the normal equations."""

    hidden: int = 16
    mu: float = 0.01
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    max_epochs: int = 1000
    min_grad: float = 1e-6
    max_fail: int = 6
    chunk: int = 16384
    ne_dtype: str = "float32"
    plateau_window: int = PLATEAU_WINDOW
    plateau_tol: float = PLATEAU_TOL

    def __post_init__(self) -> None:
        if self.ne_dtype not in ("float32", "float64"):
            raise ValueError(f"ne_dtype must be float32 or float64, got {self.ne_dtype!r}")
        if self.hidden < 1 or self.max_epochs < 1 or self.max_fail < 1 or self.chunk < 1:
            raise ValueError("LM hidden, max_epochs, max_fail and chunk must be >= 1")
        if not (0 < self.mu <= self.mu_max and 0 < self.mu_dec < 1 < self.mu_inc):
            raise ValueError("LM needs 0 < mu <= mu_max and 0 < mu_dec < 1 < mu_inc")


def n_params(H: int) -> int:
    return 4 * H + 1


def _unpack(theta: torch.Tensor, H: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """θ (C, P) → W1 (C, H, 2), b1 (C, H), W2 (C, H), b2 (C,)."""
    C = theta.shape[0]
    return (
        theta[:, : 2 * H].reshape(C, H, 2),
        theta[:, 2 * H : 3 * H],
        theta[:, 3 * H : 4 * H],
        theta[:, 4 * H],
    )


def _tanh_(z: torch.Tensor) -> torch.Tensor:
    """tanh z = 2σ(2z) − 1, in place: the same function to 4e-16 absolute in float64, and torch's
    float64 sigmoid kernel is vectorised where its tanh is not (about 3× faster on one thread; the
    hidden layer is most of an LM epoch's elementwise work).  Out of place when autograd is
    recording (the Jacobian test differentiates the forward pass)."""
    if z.requires_grad:
        return 2.0 * torch.sigmoid(2.0 * z) - 1.0
    return torch.sigmoid(z.mul_(2.0), out=z).mul_(2.0).sub_(1.0)


def _hidden(theta: torch.Tensor, x: torch.Tensor, H: int) -> tuple[torch.Tensor, torch.Tensor]:
    """x (C, m, 2) → (h (C, m, H), o (C, m))."""
    W1, b1, W2, b2 = _unpack(theta, H)
    h = _tanh_(torch.baddbmm(b1[:, None, :], x, W1.transpose(1, 2)))
    return h, torch.bmm(h, W2[..., None])[..., 0] + b2[:, None]


def forward(theta: torch.Tensor, x: torch.Tensor, H: int) -> torch.Tensor:
    """Network outputs o (C, m) for θ (C, P), x (C, m, 2)."""
    return _hidden(theta, x, H)[1]


def _sse(theta: torch.Tensor, x: torch.Tensor, y: torch.Tensor, H: int, chunk: int) -> torch.Tensor:
    """Eq. 5.3 E = ½ Σ e² per network (C,), float64."""
    total = torch.zeros(theta.shape[0], dtype=torch.float64)
    for i in range(0, x.shape[1], chunk):
        e = y[:, i : i + chunk] - forward(theta, x[:, i : i + chunk], H)
        total += (e * e).sum(1)
    return 0.5 * total


def jacobian(theta: torch.Tensor, x: torch.Tensor, H: int) -> tuple[torch.Tensor, torch.Tensor]:
    """→ (J = ∂e/∂θ (C, m, P), network output o (C, m)) for the rows x (C, m, 2) (analytic)."""
    W2 = _unpack(theta, H)[2]
    h, o = _hidden(theta, x, H)
    a = (1.0 - h * h) * W2[:, None, :]
    C, m = x.shape[:2]
    dW1 = (a[..., :, None] * x[..., None, :]).reshape(C, m, 2 * H)
    do = torch.cat([dW1, a, h, torch.ones(C, m, 1, dtype=x.dtype)], 2)
    return -do, o


def normal_equations(
    theta: torch.Tensor,
    x: torch.Tensor,
    y: torch.Tensor,
    H: int,
    chunk: int,
    dtype: torch.dtype = torch.float64,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """→ (JᵀJ (C, P, P), Jᵀe (C, P), E (C,)) with J = ∂e/∂θ (Eq. 5.18), accumulated in chunks.

    The forward pass, e, Jᵀe (Eq. 5.20, from the factors of J) and E (Eq. 5.3) in float64; JᵀJ
    (Eq. 5.23, the O(N·P²) part) as the product of a reused buffer ∂o/∂θ = −J in ``dtype`` with
    itself (the sign cancels); the sums over chunks in float64."""
    C, P = theta.shape
    w2 = _unpack(theta, H)[2][:, None, :]
    w2l = w2.to(dtype)
    JtJ = torch.zeros(C, P, P, dtype=torch.float64)
    Jte = torch.zeros(C, P, dtype=torch.float64)
    sse = torch.zeros(C, dtype=torch.float64)
    buf: torch.Tensor | None = None
    for i in range(0, x.shape[1], chunk):
        xb = x[:, i : i + chunk]
        m = xb.shape[1]
        if buf is None or buf.shape[1] != m:
            buf = torch.empty(C, m, P, dtype=dtype)
            buf[..., 4 * H] = 1.0  # ∂o/∂b2
        h, o = _hidden(theta, xb, H)
        e = y[:, i : i + chunk] - o  # Eq. 5.4
        sse += 0.5 * (e * e).sum(1)
        hb, ab = buf[..., 3 * H : 4 * H], buf[..., 2 * H : 3 * H]
        hb.copy_(h)  # ∂o/∂W2 = h
        torch.mul(hb, hb, out=ab)
        ab.mul_(w2l).neg_().add_(w2l)  # ∂o/∂b1 = a = W2 ⊙ (1 − h²)
        xl = xb.to(dtype)
        torch.mul(ab, xl[..., 0:1], out=buf[..., 0:H])  # ∂o/∂W1[:, 0] = a x₀
        torch.mul(ab, xl[..., 1:2], out=buf[..., H : 2 * H])  # ∂o/∂W1[:, 1] = a x₁
        JtJ += torch.bmm(buf.transpose(1, 2), buf).double()
        ae = (1.0 - h * h).mul_(w2).mul_(e[..., None])  # a·e in float64
        Jte[:, : 2 * H] -= torch.bmm(ae.transpose(1, 2), xb).reshape(C, 2 * H)  # J = −∂o/∂θ
        Jte[:, 2 * H : 3 * H] -= ae.sum(1)
        Jte[:, 3 * H : 4 * H] -= torch.bmm(h.transpose(1, 2), e[..., None])[..., 0]
        Jte[:, 4 * H] -= e.sum(1)
    # buffer columns [a·x₀ (H), a·x₁ (H), a, h, 1]; θ orders W₁ row by row (W₁[i, k] at 2i + k)
    inv = torch.cat(
        [torch.stack([torch.arange(H), torch.arange(H, 2 * H)], 1).reshape(-1), torch.arange(2 * H, P)]
    )
    return JtJ[:, inv][:, :, inv], Jte, sse


def theta_to_layers(theta: np.ndarray, H: int) -> list[np.ndarray]:
    """Flat θ (P,) → [W0 (H, 2), b0 (H,), W1 (1, H), b1 (1,)] as in networks.MLP."""
    return [
        theta[: 2 * H].reshape(H, 2).copy(),
        theta[2 * H : 3 * H].copy(),
        theta[3 * H : 4 * H].reshape(1, H).copy(),
        theta[4 * H : 4 * H + 1].copy(),
    ]


def initial_theta(H: int, seed: int) -> torch.Tensor:
    W1, b1, W2, b2 = init_mlp((2, H, 1), seed, torch.float64)
    return torch.cat([W1.reshape(-1), b1, W2.reshape(-1), b2])


def train_lm_batched(
    X: Sequence[np.ndarray],
    y: Sequence[np.ndarray],
    Xv: Sequence[np.ndarray],
    yv: Sequence[np.ndarray],
    cfg: LMConfig,
    seeds: Sequence[int],
    on_epoch: EpochCallback | None = None,
) -> list[tuple[list[np.ndarray], TrainLog]]:
    """Train C networks on normalised data (same N for all) → per network (layers, log)."""
    t0 = time.perf_counter()
    H = cfg.hidden
    C = len(seeds)
    f64 = torch.float64
    ne_dtype = torch.float32 if cfg.ne_dtype == "float32" else f64
    xa, ya, xva, yva = stack_splits(X, y, Xv, yv, C, f64)
    n = xa.shape[1]
    theta = torch.stack([initial_theta(H, int(s)) for s in seeds])
    eye = torch.eye(theta.shape[1], dtype=f64)
    mu = np.full(C, cfg.mu)
    stops = [ValidationStop(cfg.max_fail, cfg.plateau_window, cfg.plateau_tol) for _ in seeds]
    logs = [TrainLog(extra={"mu0": cfg.mu, "ne_dtype": cfg.ne_dtype}) for _ in seeds]
    best = [theta[c].clone() for c in range(C)]
    gnorm = np.full(C, np.nan)
    solves = np.zeros(C, dtype=int)
    active = list(range(C))  # row r of theta/xa/... is network active[r]
    with torch.no_grad():
        for epoch in range(1, cfg.max_epochs + 1):
            JtJ, Jte, sse_now = normal_equations(theta, xa, ya, H, cfg.chunk, ne_dtype)
            g = torch.linalg.norm(2.0 * Jte / n, dim=1).numpy()  # ∇ of the MSE (Eq. 5.19/5.20)
            reason = ["" for _ in active]
            for r, c in enumerate(active):
                gnorm[c] = g[r]
                if g[r] < cfg.min_grad:
                    reason[r] = "min_grad"
            pending = [r for r in range(len(active)) if not reason[r]]
            accepted = np.zeros(len(active), dtype=bool)
            while pending:
                idx = torch.as_tensor(pending, dtype=torch.long)
                mus = torch.as_tensor(mu[[active[r] for r in pending]], dtype=f64)
                step = -torch.linalg.solve(JtJ[idx] + mus[:, None, None] * eye, Jte[idx])  # Eq. 5.26
                trial = theta[idx] + step
                # E of the pending networks only (the others' θ did not change)
                whole = len(pending) == len(active)
                xp, yp = (xa, ya) if whole else (xa.index_select(0, idx), ya.index_select(0, idx))
                sse2 = _sse(trial, xp, yp, H, cfg.chunk)
                still: list[int] = []
                for i, r in enumerate(pending):
                    c = active[r]
                    solves[c] += 1
                    if sse2[i] < sse_now[r]:
                        theta[r] = trial[i]
                        sse_now[r] = sse2[i]
                        accepted[r] = True
                        mu[c] *= cfg.mu_dec
                    else:
                        mu[c] *= cfg.mu_inc
                        if mu[c] > cfg.mu_max:
                            reason[r] = "mu_max"
                        else:
                            still.append(r)
                pending = still
            val = (2.0 * _sse(theta, xva, yva, H, cfg.chunk) / xva.shape[1]).numpy()  # MSE
            tr = np.full(C, np.nan)
            va = np.full(C, np.nan)
            for r, c in enumerate(active):
                if not accepted[r]:  # stopped before or instead of a step: nothing new to log
                    continue
                lg = logs[c]
                lg.epochs = epoch
                lg.history_train.append(float(2.0 * sse_now[r] / n))
                lg.history_val.append(float(val[r]))
                tr[c], va[c] = lg.history_train[-1], val[r]
                improved, why = stops[c].step(float(val[r]), epoch)
                if improved:
                    best[c] = theta[r].clone()
                reason[r] = why
            if on_epoch is not None:
                on_epoch(epoch, tr, va)
            done = [r for r in range(len(active)) if reason[r]]
            for r in done:
                logs[active[r]].stop_reason = reason[r]
            if done:
                keep = [r for r in range(len(active)) if not reason[r]]
                active = [active[r] for r in keep]
                if not active:
                    break
                idx = torch.as_tensor(keep, dtype=torch.long)
                theta, xa, ya, xva, yva = (t.index_select(0, idx) for t in (theta, xa, ya, xva, yva))
    seconds = time.perf_counter() - t0
    out = []
    for c, lg in enumerate(logs):
        lg.stop_reason = lg.stop_reason or "max_epochs"
        lg.seconds = seconds  # the networks share the wall time
        lg.extra.update(
            best_epoch=stops[c].best_epoch,
            final_mu=float(mu[c]),
            final_grad_norm=float(gnorm[c]),
            solves=int(solves[c]),
        )
        out.append((theta_to_layers(best[c].numpy(), H), lg))
    log.debug("lm: %d networks in %.1f s", C, seconds)
    return out


train_lm = single_network(train_lm_batched)
