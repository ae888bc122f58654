"""Neural-network modulation gains for the flight path (thesis chapter 5), numpy only.

Each channel (x, y, z, φ, θ, ψ; ``params.CHANNELS``) has one small network that maps the channel's
tracking error and its derivative (e [m or rad], ė [m/s or rad/s]) to the modulation gain k of the
sliding-mode law (Eq. 4.78): the networks replace the adaptive law they were trained on (``gains/``,
torch, offline).  Here they are only *evaluated*, with numpy, from the weights shipped as package
data, one directory per weight set: ``quadlink/control/weights/<set>/{bp,lm,rbf}.npz`` (loaded with
``allow_pickle=False``).  The set is ``[networks] weights`` of the controller parameters:
"digital" (trained on the digital preset's tracking-law ASMC) or "thesis" (trained on Table 4.3's
ASMC in the thesis-suite conditions); ``$QUADLINK_WEIGHTS_DIR``, when set, is the directory used
instead, whatever the set.

What the evaluators guarantee, for any input (including NaN/inf):

* Inputs are clipped to the training range [in_lo, in_hi] (per input; the 0.5/99.5 percentiles
  of the training inputs, stored with the weights) before normalisation to [-1, 1].  Outside the
  region the network was fitted on it therefore returns the value at the nearest edge of that
  region instead of an extrapolation.
* A non-finite e or ė returns ``k_max`` (the most robust gain the network knows).
* The output is de-normalised and clamped to [k_min, k_max]: k_min is the channel's η of the
  adaptive law (Eq. 4.79: k = |u_l| k̄ + η ≥ η, and section 4.3 needs η above the disturbance
  bound Δ(0)); k_max is the largest k in the training data.  So 0 < k_min ≤ k ≤ k_max always.

Classes
-------
MLP, RBF
    Plain feed-forward evaluators (batch or single input, normalised units).
NetworkGain
    A :class:`ModulationGain` (``reset()``, ``update(t, dt, e, edot, s, u_l) -> k``) wrapping
    one channel's offline-trained network.
OnlineRBFGain
    The online-adaptive RBF gain: k = η + ŵᵀφ(e, ė) with the Lyapunov-based update
    ŵ̇ = Γ(φ|s| − σ(ŵ − ŵ₀)), projected onto 0 ≤ ŵ ≤ w_max (docs/gains.md gives the argument).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from quadlink.control.params import CHANNELS, WEIGHT_SETS, ControllerParams
from quadlink.control.smc_law import SlidingModeChannel

METHODS: tuple[str, ...] = ("bp", "lm", "rbf")
FORMAT_VERSION = 1


class WeightsError(ValueError):
    """A missing, malformed or inconsistent weights file.  The message is one user-facing line."""


def weights_dir(weight_set: str = "digital") -> Path:
    """Directory of a weight set: ``$QUADLINK_WEIGHTS_DIR`` when set, else the package data
    ``quadlink/control/weights/<set>/`` (sets: :data:`~quadlink.control.params.WEIGHT_SETS`)."""
    env = os.environ.get("QUADLINK_WEIGHTS_DIR")
    if env:
        return Path(env)
    if weight_set not in WEIGHT_SETS:
        raise WeightsError(f"unknown weight set {weight_set!r}; valid: {', '.join(WEIGHT_SETS)}")
    return Path(__file__).resolve().parent / "weights" / weight_set


def default_weights_dir() -> Path:
    """The "digital" weight set's directory (:func:`weights_dir`)."""
    return weights_dir("digital")


# ----------------------------------------------------------------------------------------------
# normalisation


@dataclass(frozen=True)
class Normalisation:
    """Input/output scaling that travels with the weights (MATLAB ``mapminmax``-style to [-1, 1]).

    in_lo, in_hi: (2,) training range of (e, ė) in channel units; inputs are clipped to it.
    out_lo, out_hi: range of k in the training targets used for the output scaling.
    k_min, k_max: clamp of the returned gain (k_min = η of the channel, Eq. 4.79).
    """

    in_lo: np.ndarray
    in_hi: np.ndarray
    out_lo: float
    out_hi: float
    k_min: float
    k_max: float
    _lo: tuple[float, float] = field(init=False, repr=False, compare=False, default=(0.0, 0.0))
    _hi: tuple[float, float] = field(init=False, repr=False, compare=False, default=(0.0, 0.0))

    def __post_init__(self) -> None:
        lo = np.asarray(self.in_lo, dtype=float).reshape(2)
        hi = np.asarray(self.in_hi, dtype=float).reshape(2)
        object.__setattr__(self, "in_lo", lo)
        object.__setattr__(self, "in_hi", hi)
        object.__setattr__(self, "_lo", (float(lo[0]), float(lo[1])))
        object.__setattr__(self, "_hi", (float(hi[0]), float(hi[1])))
        vals = [*lo, *hi, self.out_lo, self.out_hi, self.k_min, self.k_max]
        if not all(math.isfinite(v) for v in vals):
            raise WeightsError("normalisation contains non-finite values")
        if np.any(hi <= lo) or not self.out_hi > self.out_lo:
            raise WeightsError("normalisation range is empty (hi <= lo)")
        if not 0.0 < self.k_min <= self.k_max:
            raise WeightsError(f"need 0 < k_min <= k_max, got {self.k_min}, {self.k_max}")

    def inputs(self, x: np.ndarray) -> np.ndarray:
        """(…, 2) raw (e, ė) → clipped, normalised to [-1, 1].  NaN stays NaN."""
        x = np.clip(np.asarray(x, dtype=float), self.in_lo, self.in_hi)
        return 2.0 * (x - self.in_lo) / (self.in_hi - self.in_lo) - 1.0

    def outputs(self, y: np.ndarray) -> np.ndarray:
        """Normalised network output → k [channel units], clamped to [k_min, k_max]."""
        k = self.out_lo + (np.asarray(y, dtype=float) + 1.0) * 0.5 * (self.out_hi - self.out_lo)
        k = np.where(np.isfinite(k), k, self.k_max)
        return np.clip(k, self.k_min, self.k_max)

    def targets(self, k: np.ndarray) -> np.ndarray:
        """k → normalised training target (inverse of :meth:`outputs` without the clamp)."""
        return 2.0 * (np.asarray(k, dtype=float) - self.out_lo) / (self.out_hi - self.out_lo) - 1.0


# ----------------------------------------------------------------------------------------------
# evaluators (normalised units)


@dataclass(frozen=True)
class MLP:
    """Feed-forward network: tanh hidden layers, linear output (MATLAB tansig/purelin).

    weights[i]: (n_out, n_in), biases[i]: (n_out,).  Shapes 2-16-16-1 (BP) or 2-16-1 (LM).
    ``__call__`` evaluates a batch of inputs; one input per channel and control step goes through
    :class:`StepNetworks`.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]

    def __call__(self, xn: np.ndarray) -> np.ndarray:
        """xn (N, 2) or (2,) normalised inputs → (N,) or scalar normalised output."""
        h = np.asarray(xn, dtype=float)
        last = len(self.weights) - 1
        for i, (W, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ W.T + b
            if i < last:
                h = np.tanh(h)
        return h[..., 0]


@dataclass(frozen=True)
class RBF:
    """Gaussian RBF network: y = Σ_j w_j exp(−|x − c_j|² / (2 width²)) + bias.

    centres (M, 2) and width in normalised input units; weights (M,).
    """

    centres: np.ndarray
    width: float
    weights: np.ndarray
    bias: float

    def features(self, xn: np.ndarray) -> np.ndarray:
        """xn (N, 2) or (2,) → φ (N, M) or (M,), each in (0, 1]."""
        xn = np.asarray(xn, dtype=float)
        d2 = np.sum((xn[..., None, :] - self.centres) ** 2, axis=-1)
        return np.exp(-0.5 * d2 / (self.width * self.width))

    def __call__(self, xn: np.ndarray) -> np.ndarray:
        return self.features(xn) @ self.weights + self.bias


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    rows, cols = sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        out[r : r + b.shape[0], c : c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


class _Plan:
    """One group of channels evaluated in one pass: block-diagonal layers and their buffers."""

    def __init__(self, nets: list[MLP | RBF]) -> None:
        self.n = len(nets)
        mlps = [net for net in nets if isinstance(net, MLP)]
        rbfs = [net for net in nets if isinstance(net, RBF)]
        if len(mlps) == len(nets):
            depth = {len(net.weights) for net in mlps}
            if len(depth) != 1:
                raise WeightsError("networks of one step group need the same number of layers")
            self.kind = "mlp"
            # layer i: [blockdiag(W_i of each net) | concatenated b_i], applied to [inputs, 1]; each
            # layer's output is written into the next input buffer, whose last entry stays 1
            self.W = []
            for i in range(depth.pop()):
                block = _block_diag([np.asarray(net.weights[i], float) for net in mlps])
                bias = np.concatenate([np.asarray(net.biases[i], float) for net in mlps])
                self.W.append(np.column_stack([block, bias]))
            self.bufs = [np.ones(w.shape[1]) for w in self.W]  # [x0, x1, x0', x1', ..., 1], [h, 1], ...
            self.outs = [b[:-1] for b in self.bufs[1:]]
            # the hidden layers as (W, its output h, the next input buffer), the output layer apart
            self.hidden = tuple(zip(self.W[:-1], self.outs, self.bufs[1:], strict=True))
            self.last = self.W[-1]
        elif len(rbfs) == len(nets):
            self.kind = "rbf"
            rows, wts, offs = [], [], [0]
            for rnet in rbfs:
                c = np.asarray(rnet.centres, dtype=float)
                a = -0.5 / (rnet.width * rnet.width)
                # −|x − c_j|²/(2w²) = a(|c_j|² − 2c_j·x + |x|²): the row [−2a c_j0, −2a c_j1, a, a|c_j|²]
                # times [x0, x1, |x|², 1]
                rows.append(
                    np.column_stack(
                        [-2 * a * c[:, 0], -2 * a * c[:, 1], np.full(len(c), a), a * (c * c).sum(1)]
                    )
                )
                wts.append(np.asarray(rnet.weights, dtype=float).reshape(1, -1))
                offs.append(offs[-1] + len(c))
            self.rows, self.wts = _block_diag(rows), _block_diag(wts)
            self.bias = np.array([float(rnet.bias) for rnet in rbfs])
            self.offsets = offs
            self.x = np.ones(4 * self.n)
            self.phi = np.zeros(offs[-1])
            self.y = np.zeros(self.n)
        else:
            raise WeightsError("networks of one step group must all be MLPs or all RBFs")

    def features(self, xs: list[float]) -> np.ndarray:
        """RBF: φ of every channel of the group, concatenated (a buffer the next call overwrites)."""
        v: list[float] = []
        for x0, x1 in zip(xs[::2], xs[1::2], strict=True):
            v += (x0, x1, x0 * x0 + x1 * x1, 1.0)
        x = self.x
        x[:] = v  # one assignment for the group
        self.rows.dot(x, out=self.phi)  # ndarray.dot: no __array_function__ dispatch
        return np.exp(self.phi, out=self.phi)

    def outputs(self, xs: list[float]) -> list[float]:
        """Normalised outputs of the group's networks for the normalised inputs xs = [x0, x1, ...]."""
        if self.kind == "rbf":
            y = self.wts.dot(self.features(xs), out=self.y)
            y += self.bias
            return y.tolist()
        x = self.bufs[0]
        x[:-1] = xs
        tanh = np.tanh
        for w, h, nxt in self.hidden:
            w.dot(x, out=h)  # ndarray.dot: no __array_function__ dispatch
            tanh(h, out=h)
            x = nxt
        out: list[float] = self.last.dot(x).tolist()
        return out


class StepNetworks:
    """The per-step evaluation of the six channels' networks (one method): each control step, the
    channels whose (e, ė) are known at the same point of the cascade are evaluated together in one
    block-diagonal pass (:meth:`prefetch`, called by the cascade), so six small networks cost about
    the numpy calls of two; a channel asked with other inputs than prefetched is evaluated alone.
    Exactly the networks of ``__call__`` (a test compares them).  Not re-entrant (buffers): one per
    controller.
    """

    def __init__(self, nets: list[tuple[MLP | RBF, Normalisation]]) -> None:
        self.nets = [n for n, _ in nets]
        self.norms = [m for _, m in nets]
        self._plans: dict[tuple[int, ...], _Plan] = {}
        # per channel (lo_e, lo_ė, hi_e, hi_ė, hi_e − lo_e, hi_ė − lo_ė) of the input normalisation
        self._scal = [(*m._lo, *m._hi, m._hi[0] - m._lo[0], m._hi[1] - m._lo[1]) for m in self.norms]
        self._cache: list[tuple[float, float, float] | None] = [None] * len(nets)  # (e, ė, y)
        self._phi: list[tuple[float, float, np.ndarray] | None] = [None] * len(nets)

    def _plan(self, idx: tuple[int, ...]) -> _Plan:
        plan = self._plans.get(idx)
        if plan is None:
            plan = self._plans[idx] = _Plan([self.nets[i] for i in idx])
        return plan

    def _inputs(self, idx: tuple[int, ...], e: tuple[float, ...], edot: tuple[float, ...]) -> list[float]:
        """Finite (e, ė) of channels idx → clipped and normalised [x0, x1, x0', x1', ...] (``mapminmax``
        to [-1, 1], :meth:`Normalisation.inputs` in scalar math: the per-step path)."""
        xs: list[float] = []
        scal = self._scal
        for i, a, b in zip(idx, e, edot, strict=True):
            lo0, lo1, hi0, hi1, w0, w1 = scal[i]
            # clip to [lo, hi] (conditionals: the result of min(max()), without two calls), normalise
            xs.append(2.0 * ((lo0 if a < lo0 else hi0 if a > hi0 else a) - lo0) / w0 - 1.0)
            xs.append(2.0 * ((lo1 if b < lo1 else hi1 if b > hi1 else b) - lo1) / w1 - 1.0)
        return xs

    def prefetch(self, idx: tuple[int, ...], e: tuple[float, ...], edot: tuple[float, ...]) -> None:
        """Evaluate channels ``idx`` at (e, ė) now; their gains then find the result.  Channels with
        a non-finite input are left out (their gain handles it)."""
        if not math.isfinite(sum(e) + sum(edot)):  # a non-finite input (or an overflowing sum): filter
            ok = [
                j
                for j, (a, b) in enumerate(zip(e, edot, strict=True))
                if math.isfinite(a) and math.isfinite(b)
            ]
            if len(ok) != len(idx):
                idx, e, edot = tuple(idx[j] for j in ok), tuple(e[j] for j in ok), tuple(edot[j] for j in ok)
            if not idx:
                return
        plan = self._plans.get(idx)
        if plan is None:
            plan = self._plan(idx)
        xs = self._inputs(idx, e, edot)
        cache = self._cache
        if plan.kind == "rbf":
            phi = plan.features(xs)
            offs = plan.offsets
            for j, i in enumerate(idx):
                self._phi[i] = (e[j], edot[j], phi[offs[j] : offs[j + 1]])
            y = plan.wts.dot(phi, out=plan.y)
            y += plan.bias
            ys = y.tolist()
        else:
            ys = plan.outputs(xs)
        for i, a, b, y in zip(idx, e, edot, ys, strict=True):
            cache[i] = (a, b, y)

    def output(self, i: int, e: float, edot: float) -> float:
        """Normalised network output of channel i at finite (e, ė) (the prefetched value if it was
        for these inputs: a network is a pure function of them)."""
        c = self._cache[i]
        if c is not None and c[0] == e and c[1] == edot:
            return c[2]
        return self._plan((i,)).outputs(self._inputs((i,), (e,), (edot,)))[0]

    def features(self, i: int, e: float, edot: float) -> np.ndarray:
        """RBF features φ of channel i at finite (e, ė) (a view of a buffer: use it before the next call)."""
        c = self._phi[i]
        if c is not None and c[0] == e and c[1] == edot:
            return c[2]
        return self._plan((i,)).features(self._inputs((i,), (e,), (edot,)))


# ----------------------------------------------------------------------------------------------
# modulation gains


class NetworkGain:
    """Modulation gain k(e, ė) of one channel from an offline-trained network (ABPSMC/ALMSMC/ARBFSMC).

    Stateless between steps; ``update`` ignores t, dt, s and u_l (the network's inputs are e, ė).
    ``scale`` > 0 multiplies the returned k (``[networks] output_scale``, the aggressiveness knob;
    1 = the network as trained).  ``step``/``index``: the :class:`StepNetworks` of the controller's
    six channels and this channel's place in it (None: a step evaluator of its own).
    """

    def __init__(
        self,
        net: MLP | RBF,
        norm: Normalisation,
        channel: str = "",
        method: str = "",
        scale: float = 1.0,
        step: StepNetworks | None = None,
        index: int = 0,
    ) -> None:
        if not (math.isfinite(scale) and scale > 0):
            raise WeightsError(f"network output scale must be > 0, got {scale!r}")
        self.net = net
        self.norm = norm
        self.channel = channel
        self.method = method
        self.scale = scale
        self.step = step if step is not None else StepNetworks([(net, norm)])
        self.index = index if step is not None else 0
        self._out = (norm.out_lo, norm.out_hi - norm.out_lo, norm.k_min, norm.k_max)

    def reset(self) -> None:
        """Nothing to reset (the offline networks have no state)."""

    def evaluate(self, e: np.ndarray, edot: np.ndarray) -> np.ndarray:
        """Vectorised k for arrays of e, ė (same shape) → array of k, each in scale·[k_min, k_max]."""
        e = np.asarray(e, dtype=float)
        edot = np.asarray(edot, dtype=float)
        x = np.stack([e, edot], axis=-1)
        bad = ~np.all(np.isfinite(x), axis=-1)
        x = np.where(np.isfinite(x), x, 0.0)
        k = self.norm.outputs(self.net(self.norm.inputs(x)))
        return self.scale * np.where(bad, self.norm.k_max, k)

    def evaluate_x(self, X: np.ndarray) -> np.ndarray:
        """k for an (N, 2) array of (e, ė) rows."""
        X = np.asarray(X, dtype=float)
        return self.evaluate(X[:, 0], X[:, 1])

    def update(self, t: float, dt: float, e: float, edot: float, s: float, u_l: float) -> float:
        """k for this step [channel units of the control law]; always finite, in scale·[k_min, k_max]."""
        c = self.step._cache[self.index]
        if c is not None and c[0] == e and c[1] == edot:  # prefetched (only finite inputs are)
            y = c[2]
        elif math.isfinite(e) and math.isfinite(edot):
            y = self.step.output(self.index, e, edot)
        else:
            return self.scale * self.norm.k_max
        # normalised output → k clamped to [k_min, k_max] (Normalisation.outputs, scalar); non-finite → k_max
        lo, span, k_min, k_max = self._out
        k = lo + (y + 1.0) * 0.5 * span
        if not math.isfinite(k):
            return self.scale * k_max
        return self.scale * (k_min if k < k_min else k_max if k > k_max else k)


@dataclass(frozen=True)
class OnlineRBFParams:
    """Online RBF adaptation (per channel).

    gamma: adaptation gain Γ [k-units per (s-unit · s)]; sigma: leakage σ [1/s] towards the offline
    weights ŵ₀ (σ-modification); w_max: projection bound on each weight [k-units]; eta: the floor
    η of k (k = η + ŵᵀφ); k_max: ceiling of k (the adaptive law's k_max, which the preset's
    discrete-time condition T·(μ + k_max/ε) < 1 was checked with).
    """

    gamma: float
    sigma: float
    w_max: float
    eta: float
    k_max: float

    def __post_init__(self) -> None:
        for name in ("gamma", "sigma", "w_max", "eta", "k_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise WeightsError(f"online RBF {name} must be finite and > 0, got {v!r}")
        if self.k_max < self.eta:
            raise WeightsError(f"online RBF needs k_max >= eta, got {self.k_max} < {self.eta}")


class OnlineRBFGain:
    """Online-adaptive RBF modulation gain of one channel (ARBFSMC-online).

    k = min(η + ŵᵀφ(e, ė), k_max)                      (RBF estimate of the gain, cf. Eq. 4.79)
    ŵ̇ = Γ (φ(e, ė) |s| − σ (ŵ − ŵ₀)),  ŵ ∈ [0, w_max]^M  (Lyapunov-based, σ-modification + projection)
    with the growth term switched off while η + ŵᵀφ ≥ k_max (projection on the gain, anti-windup)

    discretised by forward Euler with the step's dt and then projected (clipped) onto the box.
    ŵ₀ (the initial state and the leakage target) is the box-constrained least-squares fit of
    η + ŵ₀ᵀφ to the offline RBF network's k over the training region (``gains.rbf.online_warm_start``,
    stored with the weights).  Hence η ≤ k ≤ k_max always.  A non-finite e, ė, s or dt leaves ŵ unchanged and
    returns k_max.
    """

    def __init__(
        self,
        rbf: RBF,
        norm: Normalisation,
        params: OnlineRBFParams,
        w0: np.ndarray,
        channel: str = "",
        step: StepNetworks | None = None,
        index: int = 0,
    ) -> None:
        w0 = np.asarray(w0, dtype=float).reshape(-1)
        if w0.shape != (len(rbf.centres),) or not np.all(np.isfinite(w0)):
            raise WeightsError(f"online RBF {channel}: w0 must be {len(rbf.centres)} finite weights")
        self.rbf = rbf
        self.norm = norm
        self.channel = channel
        self.w0 = np.clip(w0, 0.0, params.w_max)
        self.w = self.w0.copy()
        self.step = step if step is not None else StepNetworks([(rbf, norm)])
        self.index = index if step is not None else 0
        self.params = params  # (the setter also sets _p and _leak)

    @property
    def params(self) -> OnlineRBFParams:
        """The adaptation parameters (assignable: the per-step constants follow)."""
        return self._params

    @params.setter
    def params(self, params: OnlineRBFParams) -> None:
        self._params = params
        self._p = (params.eta, params.k_max, params.w_max)
        # (dt, max(dt, 0)·Γ, 1 − that·σ, that·σ·ŵ₀) of the last dt
        self._leak: tuple[float, float, float, np.ndarray] = (math.nan, 0.0, 1.0, self.w0)

    def reset(self) -> None:
        """Back to the offline weights ŵ₀."""
        self.w = self.w0.copy()

    def update(self, t: float, dt: float, e: float, edot: float, s: float, u_l: float) -> float:
        """One adaptation step, then k [channel units]; always finite, η ≤ k ≤ k_max."""
        eta, k_max, w_max = self._p
        if not math.isfinite(e + edot + s + dt) and not (
            math.isfinite(e) and math.isfinite(edot) and math.isfinite(s) and math.isfinite(dt)
        ):  # (the sum alone could overflow with finite terms)
            return k_max
        phi = self.step.features(self.index, e, edot)
        w = self.w
        raw = eta + float(w.dot(phi))
        k = k_max if raw > k_max else raw  # min(raw, k_max)
        # ŵ ← clip(ŵ + dt·Γ(φ|s| − σ(ŵ − ŵ₀)), 0, w_max), in place:
        #   ŵ·(1 − dt·Γσ) + dt·Γσ·ŵ₀ + dt·Γ|s|·φ
        leak = self._leak
        if leak[0] != dt:
            p = self.params
            a = (0.0 if dt < 0.0 else dt) * p.gamma  # max(dt, 0)·Γ
            leak = self._leak = (dt, a, 1.0 - a * p.sigma, (a * p.sigma) * self.w0)
        _, a, decay, drift = leak
        w *= decay
        w += drift
        # Projection on the gain (anti-windup): while the estimate is at or above k_max the clip
        # discards any further growth, so only the leakage acts and ŵ cannot wind up.
        if raw < k_max:
            w += (a * abs(s)) * phi
        np.maximum(w, 0.0, out=w)  # projection onto the box
        np.minimum(w, w_max, out=w)
        return k


# ----------------------------------------------------------------------------------------------
# loading


def _get(data: np.lib.npyio.NpzFile, key: str, path: Path) -> np.ndarray:
    if key not in data.files:
        raise WeightsError(f"{path}: missing array {key!r}")
    arr = data[key]
    if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        raise WeightsError(f"{path}: array {key!r} has non-finite values")
    return arr


def _scalar(data: np.lib.npyio.NpzFile, key: str, path: Path) -> float:
    arr = _get(data, key, path)
    if arr.size != 1:
        raise WeightsError(f"{path}: array {key!r} must be a scalar")
    return float(arr.reshape(()))


def _channel(data: np.lib.npyio.NpzFile, ch: str, path: Path) -> tuple[MLP | RBF, Normalisation]:
    p = f"{ch}__"
    norm = Normalisation(
        in_lo=_get(data, p + "in_lo", path),
        in_hi=_get(data, p + "in_hi", path),
        out_lo=_scalar(data, p + "out_lo", path),
        out_hi=_scalar(data, p + "out_hi", path),
        k_min=_scalar(data, p + "k_min", path),
        k_max=_scalar(data, p + "k_max", path),
    )
    kind = str(_get(data, "kind", path).reshape(()))
    if kind == "mlp":
        n = int(_scalar(data, p + "n_layers", path))
        Ws = tuple(_get(data, f"{p}W{i}", path).astype(float) for i in range(n))
        bs = tuple(_get(data, f"{p}b{i}", path).astype(float) for i in range(n))
        n_in = 2
        for W, b in zip(Ws, bs, strict=True):
            if W.ndim != 2 or W.shape[1] != n_in or b.shape != (W.shape[0],):
                raise WeightsError(f"{path}: channel {ch}: inconsistent layer shapes")
            n_in = W.shape[0]
        if n_in != 1:
            raise WeightsError(f"{path}: channel {ch}: network must have one output")
        return MLP(Ws, bs), norm
    if kind == "rbf":
        c = _get(data, p + "centres", path).astype(float)
        w = _get(data, p + "weights", path).astype(float)
        width = _scalar(data, p + "width", path)
        if c.ndim != 2 or c.shape[1] != 2 or w.shape != (c.shape[0],) or not width > 0:
            raise WeightsError(f"{path}: channel {ch}: inconsistent RBF arrays")
        return RBF(c, width, w, _scalar(data, p + "bias", path)), norm
    raise WeightsError(f"{path}: unknown network kind {kind!r}")


def load_networks(
    method: str, path: str | Path | None = None, weight_set: str = "digital"
) -> dict[str, tuple[MLP | RBF, Normalisation]]:
    """Read ``{method}.npz`` of ``weight_set`` (or the file ``path``) → {channel: (network,
    normalisation)} for the six channels.

    Raises :class:`WeightsError` (one line) on a missing/malformed file.
    """
    if method not in METHODS:
        raise WeightsError(f"unknown network method {method!r} (choose from {', '.join(METHODS)})")
    path = Path(path) if path is not None else weights_dir(weight_set) / f"{method}.npz"
    if not path.is_file():
        raise WeightsError(
            f"weights file not found: {path} (weight set {weight_set!r} has no {method} networks; "
            f"train them with `quadlink train --method {method}`)"
        )
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise WeightsError(f"cannot read weights file {path}: {exc}") from None
    with data:
        version = int(_scalar(data, "format_version", path))
        if version != FORMAT_VERSION:
            raise WeightsError(f"{path}: format_version {version}, expected {FORMAT_VERSION}")
        return {ch: _channel(data, ch, path) for ch in CHANNELS}


def load_gains(
    method: str, path: str | Path | None = None, weight_set: str = "digital", scale: float = 1.0
) -> list[NetworkGain]:
    """The six offline network gains (order of ``CHANNELS``: x, y, z, φ, θ, ψ) of ``method``."""
    nets = load_networks(method, path, weight_set)
    step = StepNetworks(list(nets.values()))  # one step evaluator for the six channels
    return [
        NetworkGain(net, norm, ch, method, scale, step, i) for i, (ch, (net, norm)) in enumerate(nets.items())
    ]


def _online_params(
    data: np.lib.npyio.NpzFile,
    ch: str,
    norm: Normalisation,
    path: Path,
    gamma_scale: float,
    sigma: float | None,
    sigma_scale: float = 1.0,
) -> OnlineRBFParams:
    return OnlineRBFParams(
        gamma=_scalar(data, f"{ch}__online_gamma", path) * gamma_scale,
        sigma=(_scalar(data, f"{ch}__online_sigma", path) if sigma is None else sigma) * sigma_scale,
        w_max=_scalar(data, f"{ch}__online_w_max", path),
        eta=norm.k_min,
        k_max=_scalar(data, f"{ch}__online_k_max", path),
    )


def load_online_rbf_gains(
    path: str | Path | None = None,
    gamma_scale: float = 1.0,
    sigma: float | None = None,
    weight_set: str = "digital",
    sigma_scale: float = 1.0,
) -> list[OnlineRBFGain]:
    """The six online-adaptive RBF gains, warm-started from the shipped offline RBF weights.

    Γ, σ, w_max, k_max, ŵ₀ per channel come from the file (``{ch}__online_gamma``, ``__online_sigma``,
    ``__online_w_max``, ``__online_k_max``, ``__online_w0``; chosen at training time from the
    adaptive law's rates, docs/gains.md); ``gamma_scale`` multiplies Γ, ``sigma_scale`` σ, and
    ``sigma`` (if given) overrides σ.
    """
    path = Path(path) if path is not None else weights_dir(weight_set) / "rbf.npz"
    nets = load_networks("rbf", path)
    step = StepNetworks(list(nets.values()))
    with np.load(path, allow_pickle=False) as data:
        out = []
        for i, (ch, (rbf, norm)) in enumerate(nets.items()):
            if not isinstance(rbf, RBF):
                raise WeightsError(f"{path}: channel {ch} is not an RBF network")
            params = _online_params(data, ch, norm, path, gamma_scale, sigma, sigma_scale)
            w0 = _get(data, f"{ch}__online_w0", path)
            out.append(OnlineRBFGain(rbf, norm, params, w0, ch, step, i))
    return out


# ----------------------------------------------------------------------------------------------
# controllers "abpsmc", "almsmc", "arbfsmc", "arbfsmc-online" (registered in quadlink.control.factory)

#: controller name -> network method (weights file ``{method}.npz``)
CONTROLLERS: Mapping[str, str] = MappingProxyType(
    {"abpsmc": "bp", "almsmc": "lm", "arbfsmc": "rbf", "arbfsmc-online": "rbf"}
)


def _offline(
    name: str, model: Any, params: ControllerParams, weights: str | None, kw: Mapping[str, object]
) -> Any:
    from quadlink.control.factory import _no_options, cascade

    _no_options(name, kw)
    n = params.networks
    gains = load_gains(CONTROLLERS[name], weights, n.weights, n.output_scale)
    laws = [SlidingModeChannel(c, g) for c, g in zip(params.asmc.channels(), gains, strict=True)]
    return cascade(name, model, params, laws, prefetch=gains[0].step.prefetch)


def abpsmc(model: Any, params: ControllerParams, weights: str | None = None, **kw: object) -> Any:
    """ABPSMC: the cascade with the BP networks' gains (``weights``: another bp.npz file)."""
    return _offline("abpsmc", model, params, weights, kw)


def almsmc(model: Any, params: ControllerParams, weights: str | None = None, **kw: object) -> Any:
    """ALMSMC: the cascade with the Levenberg–Marquardt networks' gains."""
    return _offline("almsmc", model, params, weights, kw)


def arbfsmc(model: Any, params: ControllerParams, weights: str | None = None, **kw: object) -> Any:
    """ARBFSMC: the cascade with the offline RBF networks' gains."""
    return _offline("arbfsmc", model, params, weights, kw)


def arbfsmc_online(
    model: Any,
    params: ControllerParams,
    weights: str | None = None,
    gamma_scale: float | None = None,
    sigma: float | None = None,
    **kw: object,
) -> Any:
    """ARBFSMC-online: online-adaptive RBF gains warm-started from rbf.npz (``weights``: another
    file); ``gamma_scale`` overrides ``[networks] online_gamma_scale``, ``sigma`` the file's σ."""
    from quadlink.control.factory import _no_options, cascade

    _no_options("arbfsmc-online", kw)
    n = params.networks
    g_scale = n.online_gamma_scale if gamma_scale is None else gamma_scale
    gains = load_online_rbf_gains(weights, g_scale, sigma, n.weights, n.online_sigma_scale)
    laws = [SlidingModeChannel(c, g) for c, g in zip(params.asmc.channels(), gains, strict=True)]
    return cascade("arbfsmc-online", model, params, laws, prefetch=gains[0].step.prefetch)
