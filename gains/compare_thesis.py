"""``quadlink compare --suite thesis``: Table 6.1 in the thesis's own conditions.

SMC (Table 4.2), ASMC (Table 4.3, Eq. 4.71/4.79 as printed), ABPSMC, ALMSMC and ARBFSMC on the
thesis weight set (networks trained on *this* ASMC), with the thesis's assumptions: ideal
actuators on the vehicle and no input clamp in the controller, the lumped disturbance of
``gains.scenarios.THESIS_SUITE_SCENARIO`` (attitude peak below η; the measured peak is reported),
at the thesis's step (control every 1e-4 s, command filter ω_n = 300 rad/s) and at 250 Hz with
ω_n = 30 rad/s.  Every figure is on the true vehicle state, over ≥ 10 seeds, paired with SMC.

:func:`analyse` adds the claims to a summary; :func:`render` turns a summary.json into the
Markdown blocks (so a committed run directory can be re-rendered without flying).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from gains.compare_analysis import (
    AXES,
    INPUTS,
    ci_method,
    fmt,
    fmt_paired,
    md_table,
    paired_entries,
    seed_values,
)
from gains.compare_claims import CLAIMS, LABELS, TABLE_METRICS, counts_text, decide, thesis_ratio
from gains.compare_stats import PairedResult
from gains.compare_variants import THESIS_CONTROLLERS, THESIS_TIMINGS, Variant, thesis_variants
from gains.scenarios import THESIS_SUITE_SCENARIO
from gains.sweep import RunSpec

SCENARIO = THESIS_SUITE_SCENARIO.name
#: Table 4.3's η [rad/s²] (the thesis's assumption η > Δ on the attitude channels).
ETA = 0.9
DEFAULT_SEEDS = 10
QUICK_SEEDS = 2
#: Quick: the take-off only (the check is that every table is complete and finite).
QUICK_DURATION = 2.0


def plan(
    seeds: int, duration: float, controllers: tuple[str, ...] = THESIS_CONTROLLERS, traces: bool = True
) -> list[RunSpec]:
    """Every (timing, controller, seed) run of the suite."""
    specs = []
    for tag, rate, wn in THESIS_TIMINGS:
        for v in thesis_variants(controllers, wn, tag):
            specs += [RunSpec(SCENARIO, v, s, duration, rate, traces=traces and s == 0) for s in range(seeds)]
    return specs


def reference(v: Variant) -> str:
    """The SMC variant of the same timing."""
    return f"smc/{v.tag}"


def _vid(controller: str, tag: str) -> str:
    return f"{controller}/{tag}"


def analyse(summary: dict[str, Any]) -> None:
    """Add ``summary["claims"]``: per claim and timing, the verdict and its comparisons' verdicts."""
    sc = summary["scenarios"].get(SCENARIO)
    method = ci_method(summary)
    claims = []
    for cl in CLAIMS:
        row: dict[str, Any] = {**cl.header(), "timings": {}}
        for tag, _, _ in THESIS_TIMINGS:
            if sc is None:
                row["timings"][tag] = {"verdict": "not checkable", "counts": {}}
                continue
            var = sc["variants"]

            def compare(a: str, b: str, fig: str, tag: str = tag, var: dict[str, Any] = var) -> str:
                ea, eb = var.get(_vid(a, tag)), var.get(_vid(b, tag))
                if ea is None or eb is None:
                    return "n/a"
                return paired_entries(ea, eb, fig, sc["stochastic"], method).verdict

            verdict, counts = decide(cl, compare)
            row["timings"][tag] = {"verdict": verdict, "counts": counts}
        claims.append(row)
    summary["claims"] = claims


def _pair(entry: dict[str, Any] | None, key: str) -> PairedResult | None:
    if entry is None or "vs_smc" not in entry or key not in entry["vs_smc"]:
        return None
    return PairedResult.from_json(entry["vs_smc"][key])


def _abs(entry: dict[str, Any], part: str, ch: str, m: str) -> str:
    s = entry[part][ch][m]
    if s["n"] == 0:
        return "FAILED"
    mean, std = s["mean"], s["std"] or 0.0
    return fmt(mean) if s["n"] == 1 or std == 0 else f"{fmt(mean)} ± {fmt(std, 2)}"


def _label(entry: dict[str, Any]) -> str:
    c = entry["variant"]["controller"]
    name = LABELS.get(c, c)
    failed = entry["n_runs"] - entry["n_ok"]
    return name + (f" ({failed}/{entry['n_runs']} failed)" if failed else "")


def _grouped(
    summary: dict[str, Any], tag: str, groups: tuple[str, ...]
) -> Iterator[tuple[str, bool, str, dict[str, Any]]]:
    """(group, first row of the group?, controller, entry) for each group (axis or input) and each
    flown controller of one timing, in Table 6.1's order."""
    var = summary["scenarios"][SCENARIO]["variants"]
    for g in groups:
        flown = [(c, var[_vid(c, tag)]) for c in THESIS_CONTROLLERS if _vid(c, tag) in var]
        for i, (c, e) in enumerate(flown):
            yield g, i == 0, c, e


def table_6_1(summary: dict[str, Any], tag: str) -> str:
    """Table 6.1's layout for one timing: per axis and controller the absolute IAE, ITAE, RMSE
    (mean ± sample std over seeds, true state), each ratio to SMC with its 95 % paired CI, and the
    thesis's ratio beside it."""
    rows = []
    for a, first, c, e in _grouped(summary, tag, AXES):
        row = [("Yaw" if a == "yaw" else a.upper()) if first else "", _label(e)]
        for m in TABLE_METRICS:
            th = thesis_ratio(a, c, m)
            ratio = "1 (reference)" if c == "smc" else fmt_paired(_pair(e, f"{m}.{a}"))
            row += [_abs(e, "truth", a, m), ratio, fmt(th, 3) if th else "—"]
        rows.append(row)
    head = ["Axis", "Controller"]
    for m in TABLE_METRICS:
        head += [m, f"{m}/SMC [95 % CI]", f"thesis {m}/SMC"]
    return md_table(head, rows)


def effort_table(summary: dict[str, Any], tag: str) -> str:
    """Per input and controller: ∫U² dt and Σ|ΔU| (absolute, and ratio to SMC with its paired CI)."""
    rows = []
    for u, first, c, e in _grouped(summary, tag, INPUTS):
        row = [u if first else "", _label(e)]
        for m in ("int_U2", "chattering"):
            ratio = "1 (reference)" if c == "smc" else fmt_paired(_pair(e, f"{m}.{u}"))
            row += [_abs(e, "inputs", u, m), ratio]
        rows.append(row)
    return md_table(
        ["Input", "Controller", "∫U² dt", "∫U²/SMC [95 % CI]", "Σ|ΔU|", "Σ|ΔU|/SMC [95 % CI]"], rows
    )


def conditions(summary: dict[str, Any]) -> str:
    """The suite's conditions, and the measured disturbance peak per channel against η."""
    sc = summary["scenarios"].get(SCENARIO)
    if sc is None:
        return "(no run of the thesis scenario)"
    peak = [math.nan if v is None else v for v in sc["disturbance_peak"]]
    att = max(peak[3:6]) if all(map(math.isfinite, peak[3:6])) else math.nan
    chans = ("x", "y", "z", "φ", "θ", "ψ")
    timings = "; ".join(
        f"`{tag}`: control at {rate:g} Hz, command filter ω_n = {wn:g} rad/s"
        for tag, rate, wn in THESIS_TIMINGS
    )
    below = "below" if att < ETA else "NOT below"
    lines = [
        f"Scenario `{SCENARIO}`: {sc['title']}; seeds {_seed_range(sc['seeds'])}. {timings}.",
        "Controllers: SMC (Table 4.2, μ = 0), ASMC (Table 4.3 with Eq. 4.71/4.79 as printed), ABPSMC, "
        "ALMSMC, ARBFSMC (the `thesis` weight set, trained on that ASMC); no input clamp in the "
        "controller, ideal actuators on the vehicle. Every figure is on the true vehicle state.",
        "Measured peak |Δ_i| of the vehicle's disturbance over all runs (x, y, z [m/s²]; φ, θ, ψ "
        "[rad/s²]): "
        + ", ".join(f"{c} {fmt(v, 3)}" for c, v in zip(chans, peak, strict=True))
        + f". Attitude peak {fmt(att, 3)} rad/s² is {below} Table 4.3's η = {ETA:g} rad/s².",
    ]
    return "\n\n".join(lines)


#: The per-seed figures whose spread among the adaptive controllers :func:`adaptive_spread` prints.
SPREAD_KEYS: tuple[tuple[str, str], ...] = (
    *((f"IAE.{a}", f"IAE {a}") for a in AXES),
    ("effort", "∫U²"),
    ("chattering", "Σ|ΔU|"),
)


def adaptive_spread(summary: dict[str, Any]) -> str:
    """Per timing and figure, the largest per-seed relative difference |a/b − 1| between any two of
    the adaptive controllers (ASMC and the three networks trained on it): how far apart the
    controllers are that Table 6.1 ranks against each other."""
    sc = summary["scenarios"].get(SCENARIO)
    if sc is None:
        return "(no run of the thesis scenario)"
    adaptive = [c for c in THESIS_CONTROLLERS if c != "smc"]
    rows = []
    for tag, _, _ in THESIS_TIMINGS:
        entries = [sc["variants"][_vid(c, tag)] for c in adaptive if _vid(c, tag) in sc["variants"]]
        row = [
            tag,
            ", ".join(LABELS.get(e["variant"]["controller"], e["variant"]["controller"]) for e in entries),
        ]
        for key, _ in SPREAD_KEYS:
            worst = math.nan
            for i, a in enumerate(entries):
                for b in entries[i + 1 :]:
                    seeds = sorted(set(a["seeds"]) & set(b["seeds"]))
                    ra, rb = seed_values(a, key, seeds), seed_values(b, key, seeds)
                    ok = np.isfinite(ra) & np.isfinite(rb) & (rb > 0)
                    if ok.any():
                        d = float(np.max(np.abs(ra[ok] / rb[ok] - 1.0)))
                        worst = d if not math.isfinite(worst) else max(worst, d)
            row.append("—" if not math.isfinite(worst) else f"{100 * worst:.2g} %")
        rows.append(row)
    note = (
        "Largest difference on any seed between any two of the controllers listed, |a/b − 1| of the "
        "per-seed figure (the same seeds): below 1 % the comparisons between them are ties "
        "whatever the interval says."
    )
    return md_table(["Timing", "controllers", *(lbl for _, lbl in SPREAD_KEYS)], rows) + "\n\n" + note


def _seed_range(seeds: list[int]) -> str:
    if not seeds:
        return "none"
    return f"{seeds[0]}..{seeds[-1]} ({len(seeds)})" if len(seeds) > 1 else str(seeds[0])


def claims_table(summary: dict[str, Any]) -> str:
    """Claim | where | Table 6.1 supports it | verdict per timing (with its comparisons' verdicts)."""
    rows = []
    for c in summary.get("claims", []):
        row = [c["text"], c["where"], c["thesis_table_6_1"]]
        for tag, _, _ in THESIS_TIMINGS:
            t = c["timings"].get(tag, {"verdict": "not checkable", "counts": {}})
            detail = counts_text(t["counts"])
            row.append(t["verdict"] + (f" ({detail})" if detail else ""))
        rows.append(row)
    head = [
        "Thesis claim",
        "Where",
        "Table 6.1 supports it",
        *(f"here, {tag}" for tag, _, _ in THESIS_TIMINGS),
    ]
    note = (
        "A claim holds when every comparison it needs (e.g. ABPSMC's x IAE below SMC's) has a 95 % "
        "paired interval over seeds entirely in the claimed direction and a difference of at least "
        "1 %; it does not hold when one is so the other way; ties (an interval containing 1, or a "
        "difference below 1 %) leave it not resolved."
    )
    return md_table(head, rows) + "\n\n" + note


def render(summary: dict[str, Any]) -> dict[str, str]:
    """The suite's Markdown blocks from a summary.json: conditions, Table 6.1 and effort per timing,
    the spread among the adaptive controllers, claims."""
    blocks = {"thesis-conditions": conditions(summary)}
    if SCENARIO in summary["scenarios"]:
        for tag, _, _ in THESIS_TIMINGS:
            blocks[f"thesis-table-{tag}"] = table_6_1(summary, tag)
            blocks[f"thesis-effort-{tag}"] = effort_table(summary, tag)
    blocks["thesis-spread"] = adaptive_spread(summary)
    blocks["thesis-claims"] = claims_table(summary)
    return blocks
