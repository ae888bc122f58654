"""Paired statistics of ``quadlink compare``: is controller A's figure lower than B's, over seeds?

Every comparison is *paired*: A and B fly the same seeds (same disturbance profile, turbulence and
telemetry noise), so the seed-to-seed spread of the scenario cancels in the per-seed differences.
The statistic is the difference of the logarithms, d_s = ln(a_s) − ln(b_s) (a ratio a/b = e^d),
because tracking and effort figures are positive and spread multiplicatively.

Methods (``method``):

* ``"t"`` (default): Student-t interval of the mean paired difference, d̄ ± t_{1−α/2, n−1}·s_d/√n
  (s_d the sample standard deviation of the d_s, ddof = 1).  The t quantile is computed here from
  the exact Student-t distribution function for integer degrees of freedom (no SciPy needed);
* ``"bootstrap"``: percentile bootstrap of d̄ (``n_boot`` resamples of the n pairs with
  replacement, numpy Generator seeded with ``seed``, so the interval is reproducible).

Verdicts (:func:`verdict`): ``"lower"`` / ``"higher"`` when the interval excludes 0, ``"tie"`` when
it contains 0.  A mean difference below ``MIN_EFFECT`` (1 %) is a tie however consistent it is over
the seeds (:func:`paired_interval`): two controllers that differ by 10⁻⁵ on every seed — the thesis
suite's networks, which learned the same constant gain — are significantly different and
practically the same, and no claim turns on such a difference.  With one pair there is no test: a
*deterministic* scenario (every seed flies the same run) compares its single pair exactly, and a
difference below ``MIN_EFFECT`` is a tie; one pair of a stochastic scenario is ``"untested"``.
No verdict is ever given on a non-finite or missing figure (``"n/a"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Confidence level of every interval.
CONFIDENCE = 0.95
#: Below this relative difference (|a/b − 1|, of the mean paired ratio) a comparison is a tie: one
#: exact (deterministic) pair, or a stochastic one whose interval excludes 0.
MIN_EFFECT = 0.01
#: The verdict rules above in one sentence (summary.json's header, the rendered pages).
TIE_RULE = (
    "a difference whose interval contains 0, or whose mean is below 1 %, is a tie; "
    "deterministic scenarios: exact, a tie below 1 %"
)
#: Bootstrap resamples.
N_BOOT = 10_000
METHODS: tuple[str, ...] = ("t", "bootstrap")
VERDICTS: tuple[str, ...] = ("lower", "higher", "tie", "untested", "n/a")


def t_cdf(x: float, df: int) -> float:
    """P(T ≤ x) of Student's t with integer ``df`` ≥ 1 degrees of freedom (exact finite series,
    Abramowitz & Stegun 26.7.3 for odd and 26.7.4 for even df)."""
    if df < 1 or int(df) != df:
        raise ValueError(f"degrees of freedom must be an integer >= 1, got {df!r}")
    if math.isnan(x):
        return math.nan
    if math.isinf(x):
        return 1.0 if x > 0 else 0.0
    theta = math.atan2(x, math.sqrt(df))
    s, c = math.sin(theta), math.cos(theta)
    if df % 2 == 1:
        term, total = c, 0.0
        if df > 1:
            total = c
            for k in range(3, df, 2):
                term *= (k - 1) / k * c * c
                total += term
        a = (2.0 / math.pi) * (theta + s * total)
    else:
        term = total = 1.0
        for k in range(2, df, 2):
            term *= (k - 1) / k * c * c
            total += term
        a = s * total
    return 0.5 * (1.0 + a)


def t_quantile(p: float, df: int) -> float:
    """x with P(T ≤ x) = p for Student's t with integer ``df`` ≥ 1 (bisection on :func:`t_cdf`,
    to 1e-12 relative)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p!r}")
    if p == 0.5:
        return 0.0
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class PairedResult:
    """A paired comparison of A against B.

    n: pairs used (finite, positive on both sides); mean: mean of d = ln a − ln b; lo, hi: its
    ``confidence`` interval (equal to ``mean`` for one exact pair, NaN when untested); ratio,
    ratio_lo, ratio_hi: the same as ratios a/b (e^d); a_mean, b_mean: arithmetic means of the
    absolute figures over the pairs; method: "t", "bootstrap", "exact" (one deterministic pair)
    or "none"; verdict: one of :data:`VERDICTS` (A "lower" than B, "higher", "tie" ...).
    """

    n: int
    mean: float
    lo: float
    hi: float
    a_mean: float
    b_mean: float
    method: str
    verdict: str
    confidence: float = CONFIDENCE

    @property
    def ratio(self) -> float:
        return math.exp(self.mean) if math.isfinite(self.mean) else math.nan

    @property
    def ratio_lo(self) -> float:
        return math.exp(self.lo) if math.isfinite(self.lo) else math.nan

    @property
    def ratio_hi(self) -> float:
        return math.exp(self.hi) if math.isfinite(self.hi) else math.nan

    def to_json(self) -> dict[str, object]:
        return {
            "n_pairs": self.n,
            "ratio": _num(self.ratio),
            "ci95_ratio": [_num(self.ratio_lo), _num(self.ratio_hi)],
            "mean_log_ratio": _num(self.mean),
            "ci95_log_ratio": [_num(self.lo), _num(self.hi)],
            "a_mean": _num(self.a_mean),
            "b_mean": _num(self.b_mean),
            "method": self.method,
            "verdict": self.verdict,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> PairedResult:
        """Back from :meth:`to_json` (null → NaN)."""

        def f(v: Any) -> float:
            return math.nan if v is None else float(v)

        lo, hi = d["ci95_log_ratio"]
        return cls(
            int(d["n_pairs"]),
            f(d["mean_log_ratio"]),
            f(lo),
            f(hi),
            f(d["a_mean"]),
            f(d["b_mean"]),
            str(d["method"]),
            str(d["verdict"]),
        )


def _num(v: float) -> float | None:
    """JSON number (None for NaN/inf, which JSON cannot hold)."""
    return float(v) if math.isfinite(v) else None


def mean_ci(
    d: Sequence[float] | np.ndarray,
    method: str = "t",
    confidence: float = CONFIDENCE,
    seed: int = 0,
    n_boot: int = N_BOOT,
) -> tuple[float, float, float]:
    """(mean, lo, hi): the ``confidence`` interval of the mean of ``d`` (≥ 2 finite values) by the
    t-interval or the seeded percentile bootstrap (module doc)."""
    x = np.asarray(d, dtype=float)
    if x.ndim != 1 or x.size < 2 or not np.all(np.isfinite(x)):
        raise ValueError("a confidence interval needs at least 2 finite values")
    if method not in METHODS:
        raise ValueError(f"unknown interval method {method!r}; valid: {', '.join(METHODS)}")
    m = float(np.mean(x))
    alpha = 1.0 - confidence
    if method == "t":
        half = t_quantile(1.0 - alpha / 2.0, x.size - 1) * float(np.std(x, ddof=1)) / math.sqrt(x.size)
        return m, m - half, m + half
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    means = x[idx].mean(axis=1)
    lo, hi = np.quantile(means, [alpha / 2.0, 1.0 - alpha / 2.0])
    return m, float(lo), float(hi)


def verdict(lo: float, hi: float) -> str:
    """ "lower" if the interval of ln(a/b) lies below 0, "higher" above, "tie" if it contains 0."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "n/a"
    if hi < 0.0:
        return "lower"
    if lo > 0.0:
        return "higher"
    return "tie"


def paired_interval(
    d: Sequence[float] | np.ndarray,
    *,
    stochastic: bool = True,
    method: str = "t",
    confidence: float = CONFIDENCE,
    seed: int = 0,
    n_boot: int = N_BOOT,
) -> tuple[float, float, float, str, str]:
    """(mean, lo, hi, method, verdict) of paired log differences ``d`` (finite values): the
    interval and verdict rules of the module doc — exact for a deterministic scenario, untested for
    one stochastic pair, n/a for none, and a tie below ``MIN_EFFECT`` in every case."""
    x = np.asarray(d, dtype=float)
    nan = math.nan
    if x.size == 0:
        return nan, nan, nan, "none", "n/a"
    m = float(x.mean())
    if not stochastic:  # every pair is the same exact comparison
        v = "tie" if abs(math.expm1(m)) < MIN_EFFECT else ("lower" if m < 0 else "higher")
        return m, m, m, "exact", v
    if x.size == 1:
        return m, nan, nan, "none", "untested"
    m, lo, hi = mean_ci(x, method, confidence, seed, n_boot)
    v = verdict(lo, hi)
    if v in ("lower", "higher") and abs(math.expm1(m)) < MIN_EFFECT:
        v = "tie"  # significant, but below the smallest difference that counts
    return m, lo, hi, method, v


def paired_log_ratio(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    *,
    stochastic: bool = True,
    method: str = "t",
    confidence: float = CONFIDENCE,
    seed: int = 0,
    n_boot: int = N_BOOT,
) -> PairedResult:
    """Compare the per-seed figures ``a`` and ``b`` (same seeds, same order; NaN marks a failed or
    missing run, whose pair is dropped).  ``stochastic``: the seeds change the run (else every pair
    is the same exact comparison and one pair is enough)."""
    aa, bb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if aa.shape != bb.shape or aa.ndim != 1:
        raise ValueError("paired figures need two 1-D sequences of the same length")
    ok = np.isfinite(aa) & np.isfinite(bb) & (aa > 0) & (bb > 0)
    aa, bb = aa[ok], bb[ok]
    d = np.log(aa) - np.log(bb)
    m, lo, hi, how, v = paired_interval(
        d, stochastic=stochastic, method=method, confidence=confidence, seed=seed, n_boot=n_boot
    )
    a_mean = float(aa.mean()) if aa.size else math.nan
    b_mean = float(bb.mean()) if bb.size else math.nan
    return PairedResult(int(aa.size), m, lo, hi, a_mean, b_mean, how, v, confidence)


def describe(r: PairedResult, what: str = "") -> str:
    """ "0.87× (95 % CI 0.81–0.93, 10 seeds, lower)" — the ratio with its interval and verdict."""
    if r.verdict == "n/a":
        return "n/a"
    head = f"{r.ratio:.3g}×{(' ' + what) if what else ''}"
    if r.method == "exact":
        return f"{head} (deterministic, {r.verdict})"
    if r.verdict == "untested":
        return f"{head} (1 seed, untested)"
    pct = round(100 * r.confidence)
    return f"{head} ({pct} % CI {r.ratio_lo:.3g}–{r.ratio_hi:.3g}, {r.n} seeds, {r.verdict})"
