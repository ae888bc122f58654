"""Pareto fronts of ``quadlink compare --suite fronts``: tracking against cost, per controller family.

A family (SMC, ASMC, ...) is flown at several aggressiveness levels; each level is a point
(cost, IAE) — cost the effort ∫U² or the chattering Σ|ΔU| (geometric means over U1..U4), IAE the
geometric mean over x, y, z, yaw.  Both are minimised, so the family's *front* is its set of
non-dominated points (no other point of the family has both a lower cost and a lower IAE).

Comparing fronts, not points: between two adjacent front points the family's IAE at a cost c is
interpolated linearly in (ln c, ln IAE) — the knob is continuous, and tracking and cost figures
spread multiplicatively.  Above its most expensive point a front keeps that point's IAE (the best
the family reached: with more budget it can still fly that level — the front is the attainment
curve "best IAE at cost ≤ c"); below its cheapest point it is undefined (NaN: no level flown that
cheap), so two families are compared from the larger of their cheapest costs up.

Statistics over seeds (:func:`compare_fronts`): each seed flies every level, so each seed has its
own front per family; at each cost of a grid over the overlap of the mean fronts, the per-seed
difference ln IAE_A(c) − ln IAE_B(c) is formed and its mean gets a paired interval
(``gains.compare_stats``).  "A dominates B at c" means the interval lies below 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from gains.compare_stats import CONFIDENCE, paired_interval

#: Grid points over the overlap of two fronts.
N_GRID = 9


@dataclass(frozen=True)
class Point:
    """One level of a family: cost and IAE (both > 0), and its label (the variant id)."""

    cost: float
    iae: float
    label: str = ""


def pareto_front(points: Sequence[Point]) -> list[Point]:
    """The non-dominated points (minimising cost and IAE), by increasing cost (IAE then decreases
    strictly).  Non-finite or non-positive points are left out."""
    ok = [p for p in points if math.isfinite(p.cost) and math.isfinite(p.iae) and p.cost > 0 and p.iae > 0]
    ok.sort(key=lambda p: (p.cost, p.iae))
    front: list[Point] = []
    best = math.inf
    for p in ok:
        if p.iae < best:
            front.append(p)
            best = p.iae
    return front


def interp_front(front: Sequence[Point], cost: float) -> float:
    """IAE of the front at ``cost``: log-log linear between adjacent points, the last point's IAE
    above the most expensive one, NaN below the cheapest (and for an empty front)."""
    if not front or not (math.isfinite(cost) and cost > 0):
        return math.nan
    c = np.log([p.cost for p in front])
    y = np.log([p.iae for p in front])
    x = math.log(cost)
    if x < c[0] - 1e-12 * max(1.0, abs(x)):
        return math.nan
    if len(front) == 1 or x >= c[-1]:
        return float(front[-1].iae)
    return float(np.exp(np.interp(x, c, y)))


def overlap(a: Sequence[Point], b: Sequence[Point]) -> tuple[float, float] | None:
    """Cost range where both fronts are defined and at least one still has points: from the larger
    cheapest cost to the larger most expensive one; None for an empty front."""
    if not a or not b:
        return None
    lo, hi = max(a[0].cost, b[0].cost), max(a[-1].cost, b[-1].cost)
    return (lo, hi)


def grid(lo: float, hi: float, n: int = N_GRID) -> np.ndarray:
    """``n`` log-spaced costs from lo to hi (one point if lo == hi)."""
    if lo == hi:
        return np.array([lo])
    return np.exp(np.linspace(math.log(lo), math.log(hi), n))


@dataclass(frozen=True)
class GridComparison:
    """Family A against B at each cost of a grid over their overlap.

    cost: the grid; ratio: the paired estimate exp(mean) — the geometric mean over seeds of
    IAE_A/IAE_B on each seed's fronts, the figure the interval is about — or, where no seed has
    both fronts, IAE_A/IAE_B of the mean fronts; mean, lo, hi: per-seed mean of ln(IAE_A/IAE_B)
    and its interval (NaN when fewer than 2 seeds have both fronts there);
    n: seeds used per grid point; verdicts: per grid point "lower" (A's front below B's), "higher",
    "tie", "untested" (no interval), "n/a".
    """

    a: str
    b: str
    cost: np.ndarray
    ratio: np.ndarray
    mean: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    n: np.ndarray
    verdicts: tuple[str, ...]

    def summary(self) -> dict[str, object]:
        """JSON-able: the grid, ratios, intervals (as ratios) and verdicts."""

        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "a": self.a,
            "b": self.b,
            "cost": [num(v) for v in self.cost],
            "ratio": [num(v) for v in self.ratio],
            "ci95_ratio": [
                [num(math.exp(lo)), num(math.exp(hi))] for lo, hi in zip(self.lo, self.hi, strict=True)
            ],
            "n_seeds": [int(v) for v in self.n],
            "verdict": list(self.verdicts),
        }


def compare_fronts(
    a: str,
    b: str,
    mean_a: Sequence[Point],
    mean_b: Sequence[Point],
    seeds_a: Mapping[int, Sequence[Point]],
    seeds_b: Mapping[int, Sequence[Point]],
    *,
    stochastic: bool = True,
    method: str = "t",
    confidence: float = CONFIDENCE,
    seed: int = 0,
    n_grid: int = N_GRID,
) -> GridComparison | None:
    """A's front against B's (see the module doc): ``mean_*`` the fronts of the seed-averaged
    points, ``seeds_*`` seed → that seed's front.  None when the mean fronts do not overlap."""
    ov = overlap(mean_a, mean_b)
    if ov is None:
        return None
    costs = grid(*ov, n_grid)
    mean_ratio = [interp_front(mean_a, c) / interp_front(mean_b, c) for c in costs]
    common = sorted(set(seeds_a) & set(seeds_b))
    means, los, his, ns, vs = [], [], [], [], []
    for c in costs:
        d = []
        for s in common:
            ya, yb = interp_front(seeds_a[s], c), interp_front(seeds_b[s], c)
            if math.isfinite(ya) and math.isfinite(yb):
                d.append(math.log(ya) - math.log(yb))
        ns.append(len(d))
        m, lo, hi, _, v = paired_interval(
            d, stochastic=stochastic, method=method, confidence=confidence, seed=seed
        )
        means.append(m)
        los.append(lo)
        his.append(hi)
        vs.append(v)
    ratio = np.array([_estimate(m, r) for m, r in zip(means, mean_ratio, strict=True)])
    return GridComparison(
        a, b, costs, ratio, np.array(means), np.array(los), np.array(his), np.array(ns), tuple(vs)
    )


def _estimate(mean_log: float, mean_front_ratio: float) -> float:
    """The ratio printed beside an interval: the paired estimate exp(mean ln ratio) when seeds gave
    one (so it lies inside its interval), else the mean fronts' ratio."""
    return math.exp(mean_log) if math.isfinite(mean_log) else mean_front_ratio


@dataclass(frozen=True)
class Segment:
    """A cost range [lo, hi] where one family's front is lowest, and by how much.

    best: the family with the lowest mean-front IAE there; runner_up: the next lowest (None when
    only one family is defined); ratio_min, ratio_max: range over the segment's grid points of
    IAE_best/IAE_runner_up, the paired estimate over seeds as in :class:`GridComparison` (so the
    mean fronts can rank ``best`` first while the paired estimate is above 1); verdict: one for
    the segment's points (:func:`_merge_verdicts`: "lower" if every interval lies below 0, "tie",
    "higher", "mixed", "partly lower", "partly higher", "untested", "n/a"); ci_lo, ci_hi: the
    widest interval (as ratios) over the points, which holds every printed estimate of a point
    with an interval.
    """

    lo: float
    hi: float
    best: str
    runner_up: str | None
    ratio_min: float
    ratio_max: float
    verdict: str
    ci_lo: float
    ci_hi: float


def _merge_verdicts(verdicts: set[str]) -> str:
    """One verdict for a segment's points: "lower" if every point is significantly lower;
    "mixed" if some are lower and some higher; "partly lower" / "partly higher" if some are lower
    (higher) and the rest ties or untested; "higher" if every point is higher; then "tie",
    "untested", "n/a"."""
    lower, higher = "lower" in verdicts, "higher" in verdicts
    if lower and higher:
        return "mixed"
    for word, present in (("lower", lower), ("higher", higher)):
        if present:
            return word if verdicts == {word} else f"partly {word}"
    if "tie" in verdicts:
        return "tie"
    return "untested" if "untested" in verdicts else "n/a"


def lowest_segments(
    means: Mapping[str, Sequence[Point]],
    seeds: Mapping[str, Mapping[int, Sequence[Point]]],
    *,
    stochastic: bool = True,
    method: str = "t",
    n_grid: int = 25,
) -> list[Segment]:
    """Over the union of all fronts' cost ranges (log grid of ``n_grid`` points), which family's
    front is lowest at each cost, merged into segments, each with its margin over the runner-up
    (paired over seeds, :func:`compare_fronts` at those costs)."""
    fronts = {f: list(p) for f, p in means.items() if p}
    if not fronts:
        return []
    lo = min(p[0].cost for p in fronts.values())
    hi = max(p[-1].cost for p in fronts.values())
    costs = grid(lo, hi, n_grid)
    rows: list[tuple[float, str, str | None, float, str, float, float]] = []
    for c in costs:
        vals = {f: interp_front(p, c) for f, p in fronts.items()}
        vals = {f: v for f, v in vals.items() if math.isfinite(v)}
        if not vals:
            continue
        order = sorted(vals, key=vals.__getitem__)
        best = order[0]
        if len(order) == 1:
            rows.append((c, best, None, math.nan, "n/a", math.nan, math.nan))
            continue
        ru = order[1]
        d = []
        for s in sorted(set(seeds.get(best, {})) & set(seeds.get(ru, {}))):
            ya, yb = interp_front(seeds[best][s], c), interp_front(seeds[ru][s], c)
            if math.isfinite(ya) and math.isfinite(yb):
                d.append(math.log(ya) - math.log(yb))
        m, lo_, hi_, _, v = paired_interval(d, stochastic=stochastic, method=method)
        ratio = _estimate(m, vals[best] / vals[ru])
        rows.append((c, best, ru, ratio, v, lo_, hi_))
    segs: list[Segment] = []
    i = 0
    while i < len(rows):
        j = i
        while j + 1 < len(rows) and rows[j + 1][1] == rows[i][1] and rows[j + 1][2] == rows[i][2]:
            j += 1
        part = rows[i : j + 1]
        verdicts = {r[4] for r in part}
        v = _merge_verdicts(verdicts)
        # the printed range: estimates of the points with an interval, when there are any (so
        # every one lies inside the printed envelope), else of all the points
        tested = [r[3] for r in part if math.isfinite(r[3]) and math.isfinite(r[5])]
        ratios = tested or [r[3] for r in part if math.isfinite(r[3])]
        cis_lo = [r[5] for r in part if math.isfinite(r[5])]
        cis_hi = [r[6] for r in part if math.isfinite(r[6])]
        segs.append(
            Segment(
                part[0][0],
                part[-1][0],
                part[0][1],
                part[0][2],
                min(ratios) if ratios else math.nan,
                max(ratios) if ratios else math.nan,
                v,
                math.exp(min(cis_lo)) if cis_lo else math.nan,
                math.exp(max(cis_hi)) if cis_hi else math.nan,
            )
        )
        i = j + 1
    return segs
