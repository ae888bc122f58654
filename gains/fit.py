"""Shared pieces of the three trainers: per-channel data, normalisation, metrics, stopping rule.

All trainers work in normalised units (inputs and target mapped to [-1, 1] by
:class:`quadlink.control.networks.Normalisation`, which is saved with the weights) and report
errors in the gain's own units after the flight-side clamp, i.e. on exactly what flies.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadlink.control.networks import Normalisation

IN_PERCENTILES = (0.5, 99.5)  # training range of (e, ė): inputs outside are clipped


@dataclass
class ChannelData:
    """One channel's samples.  X_*: (N, 2) raw (e, ė) [m, m/s or rad, rad/s]; y_*: (N,) target k.

    eta: the adaptive law's floor η of this channel (k_min of the clamp, Eq. 4.79).
    """

    channel: str
    X_train: np.ndarray
    y_train: np.ndarray
    X_val: np.ndarray
    y_val: np.ndarray
    X_test: np.ndarray
    y_test: np.ndarray
    eta: float

    def split(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return getattr(self, f"X_{name}"), getattr(self, f"y_{name}")


def fit_normalisation(cd: ChannelData) -> Normalisation:
    """Normalisation from the training split only: input range = 0.5/99.5 percentiles of (e, ė)
    (so a few outliers do not squeeze the bulk of the data), output range = min/max of k,
    k_min = η, k_max = max training k."""
    lo = np.percentile(cd.X_train, IN_PERCENTILES[0], axis=0)
    hi = np.percentile(cd.X_train, IN_PERCENTILES[1], axis=0)
    span = np.maximum(hi - lo, 1e-9)
    hi = lo + span
    y_lo, y_hi = float(np.min(cd.y_train)), float(np.max(cd.y_train))
    if y_hi - y_lo < 1e-12:
        y_hi = y_lo + 1e-12
    k_min = float(cd.eta) if cd.eta > 0 else max(y_lo, 1e-9)
    return Normalisation(lo, hi, y_lo, y_hi, k_min, max(y_hi, k_min))


def normalised(cd: ChannelData, norm: Normalisation, name: str) -> tuple[np.ndarray, np.ndarray]:
    X, y = cd.split(name)
    return norm.inputs(X), norm.targets(y)


def metrics(predict_k: Callable[[np.ndarray], np.ndarray], cd: ChannelData) -> dict[str, float]:
    """MSE, RMSE [k units²/k units] and NMSE (MSE / variance of the target) on train/val/test,
    for ``predict_k`` mapping raw (N, 2) inputs to k (clamped, as in flight)."""
    out: dict[str, float] = {}
    for name in ("train", "val", "test"):
        X, y = cd.split(name)
        err = predict_k(X) - y
        mse = float(np.mean(err * err)) if len(y) else float("nan")
        var = float(np.var(y)) if len(y) else float("nan")
        out[f"mse_{name}"] = mse
        out[f"rmse_{name}"] = float(np.sqrt(mse))
        out[f"nmse_{name}"] = mse / var if var > 0 else float("nan")
    return out


def binned_floor(cd: ChannelData, norm: Normalisation, bins: int = 48) -> float:
    """Test MSE of a nonparametric reference: the mean training k in each cell of a bins×bins grid
    over the normalised (e, ė).  k of the adaptive law depends on its history (k̄, |u_l|), not
    only on (e, ė); this estimate of E[k | e, ė] shows how much of the error no function of
    (e, ė) can remove.  Reported next to the networks' errors; not used for training."""

    def cell(X: np.ndarray) -> np.ndarray:
        xn = norm.inputs(X)
        ij = np.clip(((xn + 1.0) * 0.5 * bins).astype(int), 0, bins - 1)
        return ij[:, 0] * bins + ij[:, 1]

    c_tr = cell(cd.X_train)
    sums = np.bincount(c_tr, weights=cd.y_train, minlength=bins * bins)
    cnt = np.bincount(c_tr, minlength=bins * bins)
    mean = np.where(cnt > 0, sums / np.maximum(cnt, 1), float(np.mean(cd.y_train)))
    err = mean[cell(cd.X_test)] - cd.y_test
    return float(np.mean(err * err))


#: ``on_epoch(epoch, train_mse (C,), val_mse (C,))`` of the batched trainers (NaN: stopped network).
EpochCallback = Callable[[int, np.ndarray, np.ndarray], None]


def stack_splits(
    X: Sequence[np.ndarray],
    y: Sequence[np.ndarray],
    Xv: Sequence[np.ndarray],
    yv: Sequence[np.ndarray],
    n_nets: int,
    dtype: Any,
) -> tuple[Any, Any, Any, Any]:
    """C networks' training and validation splits (same N each) → torch tensors (C, N, 2), (C, N),
    (C, Nv, 2), (C, Nv) of ``dtype``; one-line ValueError for mismatched or empty splits."""
    import torch

    if not (len(X) == len(y) == len(Xv) == len(yv) == n_nets) or n_nets == 0:
        raise ValueError("need one training and one validation split per seed")
    out = tuple(torch.as_tensor(np.stack(a), dtype=dtype) for a in (X, y, Xv, yv))
    if out[0].shape[1] == 0 or out[2].shape[1] == 0:
        raise ValueError("empty training or validation split")
    return out  # type: ignore[return-value]


def single_network(batched: Callable[..., list[tuple[Any, TrainLog]]]) -> Callable[..., tuple[Any, TrainLog]]:
    """The one-network form of a batched trainer: ``f(Xtr, ytr, Xva, yva, cfg, seed, on_epoch=None)
    → (parameters, log)``, the batched code with C = 1 (``on_epoch(epoch, train, val)`` floats)."""

    def one(
        Xtr: np.ndarray,
        ytr: np.ndarray,
        Xva: np.ndarray,
        yva: np.ndarray,
        cfg: Any,
        seed: int,
        on_epoch: Callable[[int, float, float], None] | None = None,
    ) -> tuple[Any, TrainLog]:
        cb = None if on_epoch is None else (lambda e, tr, va: on_epoch(e, float(tr[0]), float(va[0])))
        return batched([Xtr], [ytr], [Xva], [yva], cfg, [seed], cb)[0]

    one.__doc__ = f"One network: :func:`{batched.__name__}` with C = 1 (the same code path)."
    return one


@dataclass
class TrainLog:
    """What a trainer did: epochs run, wall time [s], why it stopped, loss history (normalised MSE)."""

    epochs: int = 0
    seconds: float = 0.0
    stop_reason: str = ""
    history_train: list[float] = field(default_factory=list)
    history_val: list[float] = field(default_factory=list)
    extra: dict[str, float | str] = field(default_factory=dict)


#: The plateau rule of :class:`ValidationStop`: stop when the best validation error has improved by
#: less than PLATEAU_TOL (relative) over the last PLATEAU_WINDOW epochs.
PLATEAU_WINDOW = 50
PLATEAU_TOL = 1e-3


class ValidationStop:
    """Early stopping on the validation error, checked once per epoch.

    * ``max_fail`` (MATLAB's validation checks): ``max_fail`` consecutive epochs whose validation
      error does not improve on the best so far;
    * ``plateau``: the best validation error has improved by less than ``plateau_tol`` (relative)
      over the last ``plateau_window`` epochs — at that rate another 1000 epochs would gain less
      than 1000/window × tol (2 % with the defaults).  A safety net for fits whose validation
      error creeps down too slowly for ``max_fail`` to fire; ``plateau_window=0`` turns it off.

    The best-validation parameters are the ones kept (the trainers' job)."""

    def __init__(
        self, max_fail: int = 6, plateau_window: int = PLATEAU_WINDOW, plateau_tol: float = PLATEAU_TOL
    ) -> None:
        self.max_fail = max_fail
        self.window = plateau_window
        self.tol = plateau_tol
        self.best = float("inf")
        self.fails = 0
        self.best_epoch = 0
        self.best_history: list[float] = []

    def step(self, val: float, epoch: int) -> tuple[bool, str]:
        """→ (improved, reason to stop: "" | "max_fail" | "plateau")."""
        improved = val < self.best
        if improved:
            self.best, self.fails, self.best_epoch = val, 0, epoch
        else:
            self.fails += 1
        self.best_history.append(self.best)
        if self.fails >= self.max_fail:
            return improved, "max_fail"
        w = self.window
        if w and len(self.best_history) > w:
            old = self.best_history[-1 - w]
            if old - self.best < self.tol * old:
                return improved, "plateau"
        return improved, ""
