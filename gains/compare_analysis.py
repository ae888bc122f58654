"""Aggregation of ``quadlink compare`` runs: cells, per-seed figures, scores and paired tests.

A *cell* is one (scenario, variant) with its runs over seeds.  Figures are read per run by key
(:func:`run_value`):

* ``IAE.x``, ``ITAE.y``, ``RMSE.yaw`` ... on the true vehicle state (the primary metric);
* ``RMSE_measured.x`` ... on the state the controller saw (secondary, labelled);
* ``int_U2.U1``, ``int_absU.U3``, ``chattering.U4`` ... per input (U1 about hover thrust);
* scores, geometric means: ``tracking`` (IAE over x, y, z, yaw), ``tracking_xy`` (IAE over x, y),
  ``effort`` (∫U² over U1..U4), ``chattering`` (Σ|ΔU| over U1..U4).  The geometric mean makes a
  ratio of scores the geometric mean of the per-axis (per-input) ratios, whatever the units.

Only complete, outcome-checked runs give figures; a failed run's figure is NaN and its seed drops
out of every paired test (and is listed as a failure).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gains.compare_stats import PairedResult, paired_log_ratio
from gains.compare_variants import Variant
from gains.scenarios import SCENARIOS
from gains.sweep import AXIS_METRICS, INPUT_METRICS, RunResult

AXES: tuple[str, ...] = ("x", "y", "z", "yaw")
INPUTS: tuple[str, ...] = ("U1", "U2", "U3", "U4")
SCORES: tuple[str, ...] = ("tracking", "tracking_xy", "effort", "chattering")
_SCORE_PARTS = {
    "tracking": [f"IAE.{a}" for a in AXES],
    "tracking_xy": ["IAE.x", "IAE.y"],
    "effort": [f"int_U2.{u}" for u in INPUTS],
    "chattering": [f"chattering.{u}" for u in INPUTS],
}
SCORE_LABELS = {
    "tracking": "IAE (geometric mean over x, y, z, yaw)",
    "tracking_xy": "IAE (geometric mean over x, y)",
    "effort": "∫U² dt (geometric mean over U1..U4)",
    "chattering": "Σ|ΔU| (geometric mean over U1..U4)",
}


def run_value(r: RunResult, key: str) -> float:
    """The figure ``key`` (module doc) of one run; NaN for a failed run or an unknown figure."""
    if not r.ok:
        return math.nan
    if key in _SCORE_PARTS:
        vals = [run_value(r, k) for k in _SCORE_PARTS[key]]
        if not all(math.isfinite(v) and v > 0 for v in vals):
            return math.nan
        return float(math.exp(sum(math.log(v) for v in vals) / len(vals)))
    metric, _, chan = key.partition(".")
    if metric.endswith("_measured"):
        m = metric[: -len("_measured")]
        t = r.measured.get(chan)
        return float(t[AXIS_METRICS.index(m)]) if t is not None and m in AXIS_METRICS else math.nan
    if metric in AXIS_METRICS:
        t = r.axes.get(chan)
        return float(t[AXIS_METRICS.index(metric)]) if t is not None else math.nan
    if metric in INPUT_METRICS:
        t = r.inputs.get(chan)
        return float(t[INPUT_METRICS.index(metric)]) if t is not None else math.nan
    return math.nan


@dataclass
class Cell:
    """One (scenario, variant): its runs, by seed."""

    scenario: str
    variant: Variant
    runs: dict[int, RunResult] = field(default_factory=dict)

    @property
    def seeds(self) -> list[int]:
        return sorted(self.runs)

    @property
    def failures(self) -> list[RunResult]:
        return [self.runs[s] for s in self.seeds if not self.runs[s].ok]

    @property
    def n_ok(self) -> int:
        return sum(r.ok for r in self.runs.values())

    @property
    def complete(self) -> bool:
        return bool(self.runs) and self.n_ok == len(self.runs)

    def values(self, key: str, seeds: list[int] | None = None) -> np.ndarray:
        """Per-seed figure (NaN for failed or missing seeds), over ``seeds`` (default: the cell's)."""
        seeds = self.seeds if seeds is None else seeds
        return np.array([run_value(self.runs[s], key) if s in self.runs else math.nan for s in seeds])

    def stat(self, key: str) -> Stat:
        return Stat.of(self.values(key))


@dataclass(frozen=True)
class Stat:
    """Over the finished seeds: mean, sample std (ddof = 1; 0 for one value), min, max, n."""

    mean: float
    std: float
    lo: float
    hi: float
    n: int

    @classmethod
    def of(cls, values: Iterable[float]) -> Stat:
        a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
        if a.size == 0:
            nan = math.nan
            return cls(nan, nan, nan, nan, 0)
        std = float(np.std(a, ddof=1)) if a.size > 1 and np.ptp(a) > 0 else 0.0
        return cls(float(a.mean()), std, float(a.min()), float(a.max()), int(a.size))

    def to_json(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "mean": num(self.mean),
            "std": num(self.std),
            "min": num(self.lo),
            "max": num(self.hi),
            "n": self.n,
        }


Cells = dict[str, dict[str, Cell]]


def make_cells(results: Iterable[RunResult]) -> Cells:
    """scenario → variant id → :class:`Cell` (insertion order of the results)."""
    out: Cells = {}
    for r in results:
        by = out.setdefault(r.spec.scenario, {})
        cell = by.get(r.spec.variant.id)
        if cell is None:
            cell = by[r.spec.variant.id] = Cell(r.spec.scenario, r.spec.variant)
        cell.runs[r.spec.seed] = r
    return out


#: Figures kept per seed in summary.json (everything the tables, fronts and claims are computed from).
PER_SEED_KEYS: tuple[str, ...] = (
    *SCORES,
    *(f"{m}.{a}" for m in ("IAE", "ITAE", "RMSE", "RMSE_measured") for a in AXES),
    *(f"{m}.{u}" for m in ("int_U2", "chattering") for u in INPUTS),
)
#: Figures whose paired comparison with the SMC reference is stored per variant.
VS_SMC_KEYS: tuple[str, ...] = (*SCORES, *(f"IAE.{a}" for a in AXES))


def _num(v: float, digits: int = 7) -> float | None:
    return float(f"{v:.{digits}g}") if math.isfinite(v) else None


def cell_json(cell: Cell) -> dict[str, Any]:
    """The summary.json entry of a cell: settings, seeds, failures, true-state and measured-state
    metrics (mean, std, min, max, n over the finished seeds), scores, and the per-seed figures of
    :data:`PER_SEED_KEYS` (null for a failed seed) that every comparison is computed from."""
    r0 = next(iter(cell.runs.values()), None)
    return {
        "variant": cell.variant.describe(),
        "seeds": cell.seeds,
        "n_runs": len(cell.runs),
        "n_ok": cell.n_ok,
        "source": r0.source if r0 is not None else None,
        "failures": [
            {"seed": r.spec.seed, "reason": r.reason, "t": _num(r.fail_time)} for r in cell.failures
        ],
        "truth": {a: {m: cell.stat(f"{m}.{a}").to_json() for m in AXIS_METRICS} for a in AXES},
        "measured": {a: {m: cell.stat(f"{m}_measured.{a}").to_json() for m in AXIS_METRICS} for a in AXES},
        "inputs": {u: {m: cell.stat(f"{m}.{u}").to_json() for m in INPUT_METRICS} for u in INPUTS},
        "scores": {s: cell.stat(s).to_json() for s in SCORES},
        "per_seed": {k: [_num(v) for v in cell.values(k)] for k in PER_SEED_KEYS},
        "wall_s": Stat.of(r.wall_s for r in cell.runs.values()).to_json(),
    }


def seed_values(entry: dict[str, Any], key: str, seeds: list[int]) -> np.ndarray:
    """Per-seed figure ``key`` of a summary.json variant entry over ``seeds`` (NaN where missing)."""
    by = dict(zip(entry["seeds"], entry["per_seed"].get(key, [None] * len(entry["seeds"])), strict=True))
    return np.array([math.nan if by.get(s) is None else float(by[s]) for s in seeds])


def paired_entries(
    a: dict[str, Any], b: dict[str, Any], key: str, stochastic: bool, method: str = "t"
) -> PairedResult:
    """Paired comparison of figure ``key`` between two summary.json variant entries (common seeds)."""
    seeds = sorted(set(a["seeds"]) & set(b["seeds"]))
    return paired_log_ratio(
        seed_values(a, key, seeds), seed_values(b, key, seeds), stochastic=stochastic, method=method
    )


def vs_reference(
    entries: dict[str, Any], vid: str, ref_id: str, stochastic: bool, method: str, keys: Iterable[str]
) -> dict[str, Any]:
    """The ``vs_smc`` part of variant ``vid``'s entry: the paired comparison of each figure of
    ``keys`` with the entry ``ref_id`` (its SMC reference), from their per-seed figures."""
    a, b = entries[vid], entries[ref_id]
    return {"reference": ref_id, **{k: paired_entries(a, b, k, stochastic, method).to_json() for k in keys}}


def ci_method(summary: dict[str, Any]) -> str:
    """The interval method (``--ci``: "t" or "bootstrap") a summary's paired comparisons use: its
    header's ``statistics.ci``, or for a summary written before that key, read off the method text."""
    stats = summary["header"].get("statistics", {})
    if stats.get("ci"):
        return str(stats["ci"])
    return "t" if str(stats.get("method", "t-interval")).startswith("t-interval") else "bootstrap"


def recompare(scenarios: dict[str, Any], method: str) -> None:
    """Every variant's ``vs_smc`` of a summary's ``scenarios`` computed again (same reference, same
    figures) with this checkout's statistics: a re-render applies the current tie rule to the
    per-seed figures the runs measured."""
    for sc in scenarios.values():
        entries = sc["variants"]
        for vid, e in entries.items():
            vs = e.get("vs_smc")
            if vs and vs.get("reference") in entries:
                keys = [k for k in vs if k != "reference"]
                e["vs_smc"] = vs_reference(entries, vid, vs["reference"], sc["stochastic"], method, keys)


def summarize(
    results: list[RunResult], reference: Any, method: str = "t", vs_keys: tuple[str, ...] = VS_SMC_KEYS
) -> dict[str, Any]:
    """The ``scenarios`` part of summary.json: per scenario its settings, the measured disturbance
    peaks and per variant :func:`cell_json` plus ``vs_smc`` — the paired comparison of each figure
    of ``vs_keys`` with the variant's SMC reference (``reference(variant) -> variant id``)."""
    cells = make_cells(results)
    out: dict[str, Any] = {}
    for sc, by in cells.items():
        scen = SCENARIOS[sc]
        entries = {vid: cell_json(c) for vid, c in by.items()}
        for vid, c in by.items():
            ref_id = reference(c.variant)
            if ref_id is not None and ref_id in entries:
                entries[vid]["vs_smc"] = vs_reference(entries, vid, ref_id, scen.stochastic, method, vs_keys)
        out[sc] = {
            "title": scen.title,
            "stochastic": scen.stochastic,
            "seeds": sorted({s for c in by.values() for s in c.runs}),
            "disturbance_peak": [_num(v) for v in disturbance_peaks(by)],
            "variants": entries,
        }
    return out


def disturbance_peaks(cells: dict[str, Cell]) -> tuple[float, ...]:
    """Per channel, the largest peak |Δ_i| over every run of a scenario (NaN if not measured)."""
    peaks = [
        r.dist_peak for c in cells.values() for r in c.runs.values() if all(map(math.isfinite, r.dist_peak))
    ]
    if not peaks:
        return (math.nan,) * 6
    return tuple(float(v) for v in np.max(np.array(peaks), axis=0))


def fmt(v: float | None, digits: int = 4) -> str:
    """``digits`` significant digits; NaN or None (JSON null) → '—'."""
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:.{digits}g}"


def fmt_stat(s: Stat) -> str:
    if s.n == 0:
        return "FAILED"
    return fmt(s.mean) if s.n == 1 or s.std == 0 else f"{fmt(s.mean)} ± {fmt(s.std, 2)}"


def fmt_paired(p: PairedResult | None) -> str:
    """``0.87 [0.81, 0.93]`` (ratio and 95 % CI); "(tie)" when the interval contains 1, "(tie < 1 %)"
    for a difference below 1 % (exact, or whose interval excludes 1), "(1 seed)" when untested."""
    if p is None or p.verdict == "n/a":
        return "—"
    if p.method == "exact":
        return f"{fmt(p.ratio, 3)}{' (tie < 1 %)' if p.verdict == 'tie' else ''}"
    if p.verdict == "untested":
        return f"{fmt(p.ratio, 3)} (1 seed)"
    tie = ""
    if p.verdict == "tie":
        tie = " (tie)" if p.ratio_lo <= 1.0 <= p.ratio_hi else " (tie < 1 %)"
    return f"{fmt(p.ratio, 3)} [{fmt(p.ratio_lo, 3)}, {fmt(p.ratio_hi, 3)}]{tie}"


def md_table(head: list[str], rows: list[list[str]]) -> str:
    """A Markdown table; a "|" inside a cell (∫|U|, |Δ|) is escaped."""

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(head), "|" + "|".join("---" for _ in head) + "|", *(line(r) for r in rows)])


def failures_table(results: Iterable[RunResult]) -> str:
    rows = [
        [r.spec.scenario, r.spec.variant.id, str(r.spec.seed), r.reason, fmt(r.fail_time)]
        for r in results
        if not r.ok
    ]
    if not rows:
        return "No run failed."
    return md_table(["Scenario", "Variant", "seed", "reason", "at t [s]"], rows)
