"""Tables of ``quadlink compare``: aggregation over seeds, ratios to SMC, winners, thesis Table 6.1.

Aggregation: for each (scenario, controller) and metric, the mean over the seeds whose run
finished without diverging, with the *sample standard deviation* (ddof = 1; 0 for one seed) and
min / max in the CSV.  A controller with any failed seed in a scenario is marked (its numbers are
over the finished seeds only) and cannot win that scenario.

Winner scores (lower is better; ratios to SMC when SMC finished, else to the per-metric best,
which gives the same order):

* tracking: geometric mean over x, y, z, yaw of IAE;
* effort:   geometric mean over U1..U4 of ∫U² dt (U1 about hover thrust);
* chattering: geometric mean over U1..U4 of the total variation Σ|ΔU|.

A channel on which some controller's figure is exactly 0 (x and y before the circle starts in a
short undisturbed run) is left out of that score.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gains.sweep import RunResult
from quadlink.metrics import AXES, INPUTS

AXIS_METRICS: tuple[str, ...] = ("IAE", "ITAE", "RMSE")
INPUT_METRICS: tuple[str, ...] = ("int_U2", "int_absU", "chattering")
INPUT_METRIC_LABELS = {"int_U2": "∫U² dt", "int_absU": "∫|U| dt", "chattering": "chattering Σ|ΔU|"}
LABELS = {
    "smc": "SMC",
    "asmc": "ASMC",
    "abpsmc": "ABPSMC",
    "almsmc": "ALMSMC",
    "arbfsmc": "ARBFSMC",
    "arbfsmc-online": "ARBFSMC-online",
}
AXIS_LABELS = {"x": "X", "y": "Y", "z": "Z", "yaw": "Yaw"}

#: Table 6.1 of the thesis ("Adaptive Nonlinear Gain Approximation of a Robust Nonlinear Controller
#: to Handle Uncertain Disturbances for UAV Systems Using Neural Networks", chapter 6, "Comparison
#: of SMC and NN-Based Controllers Using Error Indices"): axis → controller → (IAE, ITAE, RMSE).
#: Source data, copied from the thesis; compare divides it by the SMC row to get its ratios.
THESIS_TABLE_6_1: dict[str, dict[str, tuple[float, float, float]]] = {
    "x": {
        "smc": (4.6284, 277.4674, 0.0577),
        "abpsmc": (1.5166, 89.4698, 0.0193),
        "almsmc": (1.3525, 80.2496, 0.0170),
        "arbfsmc": (1.2893, 53.1388, 0.0390),
    },
    "y": {
        "smc": (4.2920, 264.8235, 0.0552),
        "abpsmc": (1.8697, 117.0607, 0.0242),
        "almsmc": (1.7117, 107.8144, 0.0221),
        "arbfsmc": (0.7324, 38.6584, 0.0101),
    },
    "z": {
        "smc": (0.0315, 0.1138, 0.0015),
        "abpsmc": (0.0392, 0.1611, 0.0015),
        "almsmc": (0.4137, 10.7319, 0.0056),
        "arbfsmc": (0.0034, 0.0256, 0.0002),
    },
    "yaw": {
        "smc": (0.0025, 0.0518, 0.0002),
        "abpsmc": (0.1475, 2.2409, 0.0097),
        "almsmc": (0.1284, 2.0285, 0.0087),
        "arbfsmc": (0.1812, 2.3230, 0.0122),
    },
}


def thesis_ratios() -> dict[str, dict[str, tuple[float, float, float]]]:
    """Table 6.1 divided by its SMC row: axis → controller → (IAE, ITAE, RMSE) ratios."""
    return {
        ax: {c: tuple(v / s for v, s in zip(vals, rows["smc"], strict=True)) for c, vals in rows.items()}
        for ax, rows in THESIS_TABLE_6_1.items()
    }


@dataclass(frozen=True)
class Stat:
    """mean, sample std (ddof=1; 0 for n=1), min, max over n finished seeds (NaN when n = 0)."""

    mean: float
    std: float
    lo: float
    hi: float
    n: int

    @classmethod
    def of(cls, values: list[float]) -> Stat:
        a = np.asarray(values, dtype=float)
        if a.size == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, 0)
        # identical values (a deterministic axis of a seeded scenario) have exactly zero spread
        std = float(np.std(a, ddof=1)) if a.size > 1 and np.ptp(a) > 0 else 0.0
        return cls(float(np.mean(a)), std, float(np.min(a)), float(np.max(a)), int(a.size))


@dataclass
class Cell:
    """One (scenario, controller): its runs, failures and per-metric statistics."""

    scenario: str
    controller: str
    runs: list[RunResult]
    axes: dict[str, dict[str, Stat]]
    inputs: dict[str, dict[str, Stat]]

    @property
    def n_failed(self) -> int:
        return sum(not r.ok for r in self.runs)

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    @property
    def complete(self) -> bool:
        return self.n_runs > 0 and self.n_failed == 0


def aggregate(results: Iterable[RunResult]) -> dict[str, dict[str, Cell]]:
    """scenario → controller → :class:`Cell` (insertion order of the results)."""
    groups: dict[tuple[str, str], list[RunResult]] = {}
    for r in results:
        groups.setdefault((r.spec.scenario, r.spec.controller), []).append(r)
    out: dict[str, dict[str, Cell]] = {}
    for (sc, ctrl), runs in groups.items():
        ok = [r for r in runs if r.ok]
        axes = {a: {m: Stat.of([r.axes[a][i] for r in ok]) for i, m in enumerate(AXIS_METRICS)} for a in AXES}
        inputs = {
            u: {m: Stat.of([r.inputs[u][i] for r in ok]) for i, m in enumerate(INPUT_METRICS)} for u in INPUTS
        }
        out.setdefault(sc, {})[ctrl] = Cell(sc, ctrl, runs, axes, inputs)
    return out


def fmt(v: float) -> str:
    """4 significant digits; NaN → '—'."""
    if not math.isfinite(v):
        return "—"
    return f"{v:.4g}"


def fmt_stat(s: Stat) -> str:
    if s.n == 0:
        return "FAILED"
    return fmt(s.mean) if s.n == 1 else f"{fmt(s.mean)} ± {fmt(s.std)}"


def _ratio(num: float, den: float) -> float:
    if not (math.isfinite(num) and math.isfinite(den)) or den <= 0:
        return float("nan")
    return num / den


def _label(cell: Cell) -> str:
    name = LABELS.get(cell.controller, cell.controller)
    if cell.n_failed:
        name += f" ({cell.n_failed}/{cell.n_runs} failed)"
    return name


def _md(head: list[str], rows: list[list[str]]) -> str:
    """A Markdown table; a "|" inside a cell (∫|U|, |Δ|) is escaped."""

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(head), "|" + "|".join("---" for _ in head) + "|", *(line(r) for r in rows)])


def tracking_table(cells: dict[str, Cell]) -> str:
    """Table 6.1's layout: Axis | Controller | IAE | ITAE | RMSE (mean ± sample std)."""
    rows = []
    for a in AXES:
        for i, cell in enumerate(cells.values()):
            rows.append(
                [AXIS_LABELS[a] if i == 0 else "", _label(cell)]
                + [fmt_stat(cell.axes[a][m]) for m in AXIS_METRICS]
            )
    return _md(["Axis", "Controller", *AXIS_METRICS], rows)


def tracking_ratio_table(cells: dict[str, Cell], thesis: bool = False) -> str:
    """Ratio of each controller's mean to SMC's (same layout); ``thesis`` adds Table 6.1's ratios."""
    smc = cells.get("smc")
    th = thesis_ratios()
    head = ["Axis", "Controller", *(f"{m}/SMC" for m in AXIS_METRICS)]
    if thesis:
        head += [f"thesis {m}/SMC" for m in AXIS_METRICS]
    rows = []
    for a in AXES:
        for i, cell in enumerate(cells.values()):
            row = [AXIS_LABELS[a] if i == 0 else "", _label(cell)]
            for m in AXIS_METRICS:
                den = smc.axes[a][m].mean if smc is not None else float("nan")
                row.append(fmt(_ratio(cell.axes[a][m].mean, den)))
            if thesis:
                t = th[a].get(cell.controller)
                row += [fmt(v) for v in t] if t else ["—"] * 3
            rows.append(row)
    return _md(head, rows)


def effort_table(cells: dict[str, Cell], ratios: bool = False) -> str:
    """Input | Controller | ∫U² dt | ∫|U| dt | chattering (mean ± std, or ratio to SMC)."""
    smc = cells.get("smc")
    rows = []
    for u in INPUTS:
        for i, cell in enumerate(cells.values()):
            row = [u if i == 0 else "", _label(cell)]
            for m in INPUT_METRICS:
                if ratios:
                    den = smc.inputs[u][m].mean if smc is not None else float("nan")
                    row.append(fmt(_ratio(cell.inputs[u][m].mean, den)))
                else:
                    row.append(fmt_stat(cell.inputs[u][m]))
            rows.append(row)
    suffix = "/SMC" if ratios else ""
    return _md(["Input", "Controller", *(INPUT_METRIC_LABELS[m] + suffix for m in INPUT_METRICS)], rows)


def _geomean(values: list[float]) -> float:
    v = np.asarray(values, dtype=float)
    if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v <= 0):
        return float("nan")
    return float(np.exp(np.mean(np.log(v))))


def scores(cells: dict[str, Cell]) -> dict[str, dict[str, float]]:
    """controller → {"tracking", "effort", "chattering"} score (see the module doc); NaN if it failed."""

    def metric(cell: Cell, kind: str) -> list[float]:
        if kind == "tracking":
            return [cell.axes[a]["IAE"].mean for a in AXES]
        key = "int_U2" if kind == "effort" else "chattering"
        return [cell.inputs[u][key].mean for u in INPUTS]

    out: dict[str, dict[str, float]] = {c: {} for c in cells}
    for kind in ("tracking", "effort", "chattering"):
        ok = {c: metric(cell, kind) for c, cell in cells.items() if cell.complete}
        if not ok:
            for c in cells:
                out[c][kind] = float("nan")
            continue
        arr = np.array(list(ok.values()))
        ref = np.array(ok["smc"]) if "smc" in ok else np.min(arr, axis=0)
        # a channel whose figure is 0 for some controller (e.g. x before the circle starts, no
        # disturbance) cannot form ratios and is left out of the score
        use = np.all(arr > 0, axis=0) & np.all(np.isfinite(arr), axis=0)
        for c in cells:
            if c in ok and np.any(use):
                out[c][kind] = _geomean(list(np.array(ok[c])[use] / ref[use]))
            else:
                out[c][kind] = float("nan")
    return out


def winners(cells: dict[str, Cell]) -> dict[str, str | None]:
    """kind → controller with the lowest score among those with no failed seed (None if none)."""
    sc = scores(cells)
    out: dict[str, str | None] = {}
    for kind in ("tracking", "effort", "chattering"):
        cand = {c: s[kind] for c, s in sc.items() if math.isfinite(s[kind])}
        out[kind] = min(cand, key=cand.__getitem__) if cand else None
    return out


def winners_table(agg: dict[str, dict[str, Cell]]) -> str:
    """Scenario | tracking winner (score) | effort winner | chattering winner | failed runs."""
    rows = []
    for sc, cells in agg.items():
        w, s = winners(cells), scores(cells)
        row = [sc]
        for kind in ("tracking", "effort", "chattering"):
            c = w[kind]
            row.append(f"{LABELS.get(c, c)} ({fmt(s[c][kind])})" if c else "— (all failed)")
        failed = [
            f"{LABELS.get(c, c)} {cell.n_failed}/{cell.n_runs}" for c, cell in cells.items() if cell.n_failed
        ]
        row.append(", ".join(failed) if failed else "none")
        rows.append(row)
    return _md(["Scenario", "tracking", "effort (∫U²)", "chattering", "failed runs"], rows)


def scores_table(agg: dict[str, dict[str, Cell]], kind: str) -> str:
    """Scenario × controller table of one score (geometric-mean ratio to SMC)."""
    ctrls: list[str] = []
    for cells in agg.values():
        ctrls += [c for c in cells if c not in ctrls]
    rows = []
    for sc, cells in agg.items():
        s = scores(cells)
        rows.append([sc] + [fmt(s[c][kind]) if c in s else "—" for c in ctrls])
    return _md(["Scenario", *(LABELS.get(c, c) for c in ctrls)], rows)


def failures_table(results: Iterable[RunResult]) -> str:
    rows = [
        [
            r.spec.scenario,
            LABELS.get(r.spec.controller, r.spec.controller),
            str(r.spec.seed),
            r.reason,
            fmt(r.fail_time),
        ]
        for r in results
        if not r.ok
    ]
    if not rows:
        return "No run failed."
    return _md(["Scenario", "Controller", "seed", "reason", "at t [s]"], rows)


def write_csv(results: list[RunResult], agg: dict[str, dict[str, Cell]], out_dir: Path) -> list[Path]:
    """``summary.csv`` (one row per scenario, controller, channel, metric: mean, std, min, max, n,
    failed, ratio to SMC) and ``runs.csv`` (one row per run and metric)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = out_dir / "summary.csv"
    with summary.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "scenario",
                "controller",
                "channel",
                "metric",
                "mean",
                "std",
                "min",
                "max",
                "n_ok",
                "n_failed",
                "ratio_to_smc",
            ]
        )
        for sc, cells in agg.items():
            smc = cells.get("smc")
            for c, cell in cells.items():
                blocks = [
                    (a, m, cell.axes[a][m], smc.axes[a][m] if smc else None)
                    for a in AXES
                    for m in AXIS_METRICS
                ]
                blocks += [
                    (u, m, cell.inputs[u][m], smc.inputs[u][m] if smc else None)
                    for u in INPUTS
                    for m in INPUT_METRICS
                ]
                for ch, m, st, ref in blocks:
                    ratio = _ratio(st.mean, ref.mean) if ref is not None else float("nan")
                    w.writerow(
                        [
                            sc,
                            c,
                            ch,
                            m,
                            _num(st.mean),
                            _num(st.std),
                            _num(st.lo),
                            _num(st.hi),
                            st.n,
                            cell.n_failed,
                            _num(ratio),
                        ]
                    )
    runs = out_dir / "runs.csv"
    with runs.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "scenario",
                "controller",
                "seed",
                "mode",
                "ok",
                "reason",
                "fail_time",
                "channel",
                "metric",
                "value",
                "wall_s",
            ]
        )
        for r in results:
            mode = "mavlink" if r.spec.mavlink else "in-process"
            head = [
                r.spec.scenario,
                r.spec.controller,
                r.spec.seed,
                mode,
                int(r.ok),
                r.reason,
                _num(r.fail_time),
            ]
            vals = [(a, m, r.axes[a][i]) for a in r.axes for i, m in enumerate(AXIS_METRICS)]
            vals += [(u, m, r.inputs[u][i]) for u in r.inputs for i, m in enumerate(INPUT_METRICS)]
            vals += [
                (ch, "dist_peak", v)
                for ch, v in zip(("x", "y", "z", "phi", "theta", "psi"), r.dist_peak, strict=True)
            ]
            for ch, m, v in vals or [("", "", float("nan"))]:
                w.writerow([*head, ch, m, _num(v), f"{r.wall_s:.2f}"])
    return [summary, runs]


def _num(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else "nan"
