"""``quadlink compare --suite fronts``: does adaptation buy anything at equal cost?

Every family (``gains.compare_variants.FAMILIES``) is flown at each aggressiveness level, under
both μ choices, on every scenario and seed.  Per scenario and μ view, each family's points
(tracking IAE against effort ∫U² and against chattering Σ|ΔU|) give its Pareto front
(``gains.compare_fronts``); the fronts are compared with SMC's and with each other at equal cost,
paired over seeds, and the thesis's claims are checked on them (``gains.compare_claims``).

μ views: ``mu=zero`` and ``mu=table4.3`` (every family with the same μ), and ``asymmetric`` — the
thesis's set, SMC without μ against the adaptive families with Table 4.3's μ — a labelled variant
formed from the same runs.

A level with a failed run in any seed is not an operating point: it is left off the front
(listed as excluded, drawn as ×).  :func:`analyse` adds the fronts to a summary, :func:`render`
writes the Markdown from a summary.json, :func:`plot_fronts` the PNGs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gains.compare_analysis import AXES, ci_method, fmt, fmt_paired, md_table
from gains.compare_claims import CLAIMS, FAILS, HOLDS, LABELS, NA, OPEN, decide
from gains.compare_fronts import GridComparison, Point, compare_fronts, lowest_segments, pareto_front
from gains.compare_stats import PairedResult
from gains.compare_variants import (
    FAMILIES,
    FAMILY_BY_NAME,
    MU_CHOICES,
    REFERENCE_FAMILY,
    Variant,
    fronts_variants,
    reference_of,
)
from gains.scenarios import SCENARIOS
from gains.sweep import RunSpec

COSTS: tuple[str, ...] = ("effort", "chattering")
COST_LABELS = {
    "effort": "∫U² dt (geometric mean over U1..U4)",
    "chattering": "Σ|ΔU| (geometric mean over U1..U4)",
}
DEFAULT_SEEDS = 10
QUICK_SEEDS = 2
#: Flight time [s] of a fronts run: take-off, the 1 rad yaw pulse (5-15 s) and one full lap of the
#: climbing circle (20-45 s) — every element of the thesis trajectory once.  A budget choice: the
#: full grid (10 scenarios x 70 variants x 10 seeds of the stochastic ones, 4480 runs) must fit this
#: 2-core machine; the thesis suite flies the whole 100 s.
DURATION = 45.0
#: Quick: the circle starts at 20 s, so 25 s tracks x and y too.
QUICK_DURATION = 25.0
QUICK_SCENARIOS: tuple[str, ...] = ("nominal", "lumped", "noise")


def plan(
    scenarios: list[str],
    variants: list[Variant],
    seeds: int,
    duration: float,
    rate: float = 250.0,
    mavlink: bool = False,
    traces: bool = True,
) -> list[RunSpec]:
    """Every (scenario, variant, seed) run; traces (for the figures of the main scenarios) of seed 0
    at level 1 under μ = 0."""
    specs = []
    for name in scenarios:
        sc = SCENARIOS[name]
        for s in sc.seeds(seeds):
            for v in variants:
                tr = traces and sc.main and s == 0 and v.level == 1.0 and v.mu in ("zero", "preset")
                specs.append(RunSpec(name, v, s, duration, rate, mavlink, traces=tr))
    return specs


def reference(v: Variant) -> str:
    return reference_of(v).id


def _view_mu(view: str, family: str) -> str:
    """The μ choice a family's variants are taken from in a view."""
    fam = FAMILY_BY_NAME.get(family)
    if fam is None or not fam.uses_mu:  # plug-ins and families without μ: flown once, under μ = 0
        return MU_CHOICES[0]
    if view == "asymmetric":
        return "zero" if family == REFERENCE_FAMILY else "table4.3"
    return view.split("=", 1)[1]


def reference_entry(sc: dict[str, Any], view: str) -> dict[str, Any] | None:
    """The SMC reference (level 1) of a μ view in a scenario entry, or None when not flown."""
    mu = _view_mu(view, REFERENCE_FAMILY)
    for e in sc["variants"].values():
        v = e["variant"]
        if (
            v["family"] == REFERENCE_FAMILY
            and v["mu"] == mu
            and v["level"] == 1.0
            and not v.get("params_name")
        ):
            return e
    return None


def _per_seed(e: dict[str, Any], key: str) -> dict[int, float]:
    return {
        int(s): (np.nan if x is None else float(x))
        for s, x in zip(e["seeds"], e["per_seed"][key], strict=True)
    }


def family_points(
    sc: dict[str, Any], family: str, view: str, figure: str = "tracking", cost: str = "chattering"
) -> tuple[list[Point], dict[int, list[Point]], list[str]]:
    """(front of the seed-averaged points, seed → that seed's front, excluded variant ids) of one
    family in one μ view of a scenario entry of summary.json (:func:`level_points`)."""
    means, per_seed, excluded = level_points(sc, family, view, figure, cost)
    return pareto_front(means), {s: pareto_front(p) for s, p in per_seed.items()}, excluded


def relative_points(
    sc: dict[str, Any], e: dict[str, Any], view: str, figure: str, cost: str
) -> tuple[Point, dict[int, Point]] | None:
    """(seed-averaged point, seed → point) of one variant entry, each seed's (cost, figure) divided
    by that seed's SMC reference run's; None when the variant failed a run or nothing is left."""
    ref = reference_entry(sc, view)
    if ref is None or e["n_runs"] == 0 or e["n_ok"] < e["n_runs"]:
        return None
    rx, ry = _per_seed(ref, cost), _per_seed(ref, figure)
    xs, ys = _per_seed(e, cost), _per_seed(e, figure)
    vid = e["variant"]["id"]
    pts = {
        s: Point(xs[s] / rx[s], ys[s] / ry[s], vid)
        for s in xs
        if s in rx and all(np.isfinite([xs[s], ys[s], rx[s], ry[s]])) and min(xs[s], ys[s], rx[s], ry[s]) > 0
    }
    if not pts:
        return None
    lx = np.log([p.cost for p in pts.values()])
    ly = np.log([p.iae for p in pts.values()])
    return Point(float(np.exp(lx.mean())), float(np.exp(ly.mean())), vid), pts


def level_points(
    sc: dict[str, Any], family: str, view: str, figure: str = "tracking", cost: str = "chattering"
) -> tuple[list[Point], dict[int, list[Point]], list[str]]:
    """(seed-averaged point of every level, seed → that seed's points, excluded variant ids).

    Coordinates are *relative to the same seed's SMC reference* (level 1, same μ view): cost and
    figure of each run divided by the reference run's (:func:`relative_points`).  The seed-to-seed
    change of the scenario (a stronger disturbance costs every controller more) then cancels, the
    per-seed fronts lie on top of each other, and a front comparison at equal cost is paired by
    construction.  The seed-averaged point of a level is the geometric mean of its per-seed points.
    A level with a failed run is excluded; a seed whose reference run failed is dropped."""
    mu = _view_mu(view, family)
    means: list[Point] = []
    per_seed: dict[int, list[Point]] = {}
    excluded: list[str] = []
    for vid, e in sc["variants"].items():
        v = e["variant"]
        if v["family"] != family or v["mu"] != mu or v.get("params_name"):
            continue
        got = relative_points(sc, e, view, figure, cost)
        if got is None:
            excluded.append(vid)
            continue
        means.append(got[0])
        for s, pnt in got[1].items():
            per_seed.setdefault(s, []).append(pnt)
    return means, per_seed, excluded


def families_in(sc: dict[str, Any]) -> list[str]:
    fams = {e["variant"]["family"] for e in sc["variants"].values()}
    return [f.name for f in FAMILIES if f.name in fams] + sorted(
        fams - FAMILY_BY_NAME.keys()
    )  # plug-ins last


def combine(g: GridComparison | None) -> str:
    """One verdict for "a's front below b's" from the grid points' verdicts: "lower" (at every
    compared cost), "crossing" (lower at some, higher at others), "partly lower" (lower at some,
    a tie or untested at the rest), "higher" (higher at some, lower at none), "tie", "untested",
    "n/a"."""
    if g is None:
        return "n/a"
    vs = set(g.verdicts)
    if vs == {"lower"}:
        return "lower"
    if "lower" in vs and "higher" in vs:
        return "crossing"
    if "lower" in vs:
        return "partly lower"
    if "higher" in vs:
        return "higher"
    if "tie" in vs:
        return "tie"
    return "untested" if "untested" in vs else "n/a"


def front_comparison(
    sc: dict[str, Any],
    a: str,
    b: str,
    view: str,
    figure: str = "tracking",
    cost: str = "chattering",
    method: str = "t",
) -> GridComparison | None:
    ma, sa, _ = family_points(sc, a, view, figure, cost)
    mb, sb, _ = family_points(sc, b, view, figure, cost)
    return compare_fronts(a, b, ma, mb, sa, sb, stochastic=sc["stochastic"], method=method)


def views_of(summary: dict[str, Any]) -> list[str]:
    """The μ views the flown μ choices allow (the asymmetric one needs both)."""
    mus = summary["header"]["settings"].get("mu", list(MU_CHOICES))
    out = [f"mu={m}" for m in mus]
    return out + (["asymmetric"] if set(MU_CHOICES) <= set(mus) else [])


def analyse(summary: dict[str, Any]) -> None:
    """Add ``summary["fronts"]`` (per scenario, view and cost: each family's front, its comparison
    with SMC's, the lowest front per cost range) and ``summary["claims"]`` (the thesis's claims
    decided on the fronts, per scenario and view)."""
    method = ci_method(summary)
    fronts: dict[str, Any] = {}
    for name, sc in summary["scenarios"].items():
        fams = families_in(sc)
        by_view: dict[str, Any] = {}
        for view in views_of(summary):
            by_cost: dict[str, Any] = {}
            for cost in COSTS:
                pts = {f: family_points(sc, f, view, "tracking", cost) for f in fams}
                entry: dict[str, Any] = {
                    "fronts": {
                        f: [{"variant": p.label, "cost": p.cost, "iae": p.iae} for p in m]
                        for f, (m, _, _) in pts.items()
                    },
                    "excluded": {f: ex for f, (_, _, ex) in pts.items() if ex},
                    "vs_smc": {},
                }
                if REFERENCE_FAMILY in pts:
                    for f in fams:
                        if f == REFERENCE_FAMILY:
                            continue
                        g = compare_fronts(
                            f,
                            REFERENCE_FAMILY,
                            pts[f][0],
                            pts[REFERENCE_FAMILY][0],
                            pts[f][1],
                            pts[REFERENCE_FAMILY][1],
                            stochastic=sc["stochastic"],
                            method=method,
                        )
                        if g is not None:
                            entry["vs_smc"][f] = {**g.summary(), "verdict_overall": combine(g)}
                segs = lowest_segments(
                    {f: p[0] for f, p in pts.items()},
                    {f: p[1] for f, p in pts.items()},
                    stochastic=sc["stochastic"],
                    method=method,
                )
                entry["lowest"] = [s.__dict__ for s in segs]
                by_cost[cost] = entry
            by_view[view] = by_cost
        fronts[name] = by_view
    summary["fronts"] = fronts
    claims = []
    for cl in CLAIMS:
        row: dict[str, Any] = {**cl.header(), "views": {}}
        for view in views_of(summary):
            per_sc = {}
            for name, sc in summary["scenarios"].items():

                def cmp(a: str, b: str, fig: str, sc: dict[str, Any] = sc, view: str = view) -> str:
                    if fig in COSTS:  # "less effort / chattering at equal tracking"
                        return combine(front_comparison(sc, a, b, view, "tracking", fig, method))
                    return combine(front_comparison(sc, a, b, view, fig, "chattering", method))

                verdict, counts = decide(cl, cmp)
                per_sc[name] = {"verdict": verdict, "counts": counts}
            row["views"][view] = per_sc
        claims.append(row)
    summary["claims"] = claims


# ----------------------------------------------------------------------------------- render


def _label(family: str) -> str:
    return LABELS.get(family, FAMILY_BY_NAME[family].label if family in FAMILY_BY_NAME else family)


def settings_text(summary: dict[str, Any]) -> str:
    h = summary["header"]["settings"]
    rows = [
        [f.label, f.knob, f.what, ", ".join(f"{x:g}" for x in h["levels"]), "yes" if f.uses_mu else "no"]
        for f in FAMILIES
        if f.name in h["families"]
    ]
    missing = h.get("missing", {})
    text = md_table(["Family", "knob", "what the knob does", "levels", "μ choices"], rows)
    if h.get("absent"):
        text += f"\n\nNot controllers of the version that ran: {', '.join(h['absent'])}."
    if missing:
        text += "\n\nNot flown (could not be built here): " + "; ".join(
            f"{k} — {v}" for k, v in missing.items()
        )
    return text


def _interval(lo: float | None, hi: float | None) -> str:
    if lo is None or hi is None:
        return ""
    return f" (95 % CI {fmt(lo, 3)}–{fmt(hi, 3)})"


def _range(lo: float | None, hi: float | None) -> str:
    """ "0.95–1.02", or "0.95" when both ends print the same."""
    a, b = fmt(lo, 3), fmt(hi, 3)
    return a if a == b else f"{a}–{b}"


#: How :func:`dominance_text` words a segment's verdict (``compare_fronts._merge_verdicts``).
SEGMENT_WORDS = {
    "lower": "significantly lower",
    "tie": "a tie",
    "higher": "higher on the seeds' own fronts: first only on the seed-averaged ones",
    "mixed": "lower at some costs and higher at others on the seeds' own fronts",
    "partly lower": "significantly lower at some of its costs, a tie at the rest",
    "partly higher": "higher on the seeds' own fronts at some of its costs, a tie at the rest",
    "untested": "untested (1 seed)",
}
#: The same for a deterministic scenario (one exact pair per cost: the seeds' fronts are the
#: seed-averaged ones, so "higher", "mixed" and "partly higher" cannot occur).
EXACT_WORDS = {
    **SEGMENT_WORDS,
    "lower": "lower, exact",
    "tie": "a tie (< 1 %), exact",
    "partly lower": "lower at some of its costs, a tie at the rest",
}
#: Segment verdicts that come with an interval.
TESTED = ("lower", "tie", "higher", "mixed", "partly lower", "partly higher")


def dominance_text(summary: dict[str, Any], view: str = "mu=zero") -> str:
    """Per scenario and cost, in words: which family's front is lowest over which cost range, and
    by how much against the runner-up (paired over seeds)."""
    lines = []
    for name, by_view in summary.get("fronts", {}).items():
        parts = []
        for cost in COSTS:
            segs = by_view[view][cost]["lowest"]
            if not segs:
                parts.append(f"at equal {cost}: no front")
                continue
            words = []
            for s in segs:
                span = f"{_range(s['lo'], s['hi'])}× SMC's {cost}"
                if s["runner_up"] is None:
                    words.append(f"{_label(s['best'])} alone at {span}")
                    continue
                r_lo, r_hi = s["ratio_min"], s["ratio_max"]
                ratio = _range(r_lo, r_hi)
                ci = _interval(s["ci_lo"], s["ci_hi"]) if s["verdict"] in TESTED else ""
                words_of = SEGMENT_WORDS
                if not summary["scenarios"].get(name, {}).get("stochastic", True):
                    ci = ""  # every seed flies the same run: one exact pair, no interval
                    words_of = EXACT_WORDS
                how = words_of.get(s["verdict"], s["verdict"])
                other = _label(s["runner_up"])
                words.append(f"{_label(s['best'])} lowest at {span} ({ratio}× {other}'s IAE{ci}: {how})")
            parts.append(f"at equal {cost}: " + "; ".join(words))
        lines.append(f"* `{name}` — " + ". ".join(parts) + ".")
    return "\n".join(lines) if lines else "(no fronts)"


def vs_smc_table(summary: dict[str, Any], view: str = "mu=zero", cost: str = "chattering") -> str:
    """Scenario × family: IAE of the family's front over SMC's at equal cost (range over the
    overlap) and the overall verdict."""
    fams: list[str] = []
    for by_view in summary.get("fronts", {}).values():
        for f in by_view[view][cost]["vs_smc"]:
            if f not in fams:
                fams.append(f)
    rows = []
    for name, by_view in summary.get("fronts", {}).items():
        e = by_view[view][cost]["vs_smc"]
        row = [name]
        for f in fams:
            g = e.get(f)
            if g is None:
                row.append("no overlap")
                continue
            r = [x for x in g["ratio"] if x is not None]
            span = _range(min(r), max(r)) if r else "—"
            row.append(f"{span} ({g['verdict_overall']})")
        rows.append(row)
    return md_table(["Scenario", *(_label(f) for f in fams)], rows)


#: One letter per compared cost in :func:`crossings_table`.
_MARK = {"lower": "L", "higher": "H", "tie": "t", "untested": "u", "n/a": "-"}


def _lower_runs(g: dict[str, Any]) -> list[tuple[list[float], list[float]]]:
    """(costs, ratios) of each run of consecutive grid points where a front comparison is "lower"."""
    runs: list[tuple[list[float], list[float]]] = []
    prev = False
    for c, r, v in zip(g["cost"], g["ratio"], g["verdict"], strict=True):
        low = v == "lower" and c is not None and r is not None
        if low and not prev:
            runs.append(([], []))
        if low:
            runs[-1][0].append(c)
            runs[-1][1].append(r)
        prev = low
    return runs


def crossings_table(summary: dict[str, Any], view: str = "mu=zero") -> str:
    """Every front that is below SMC's at some compared costs and not at all (``crossing``,
    ``partly lower``): the verdict at each compared cost and where, and by how much, it is below."""
    rows = []
    for name, by_view in summary.get("fronts", {}).items():
        for cost in COSTS:
            for f, g in by_view[view][cost]["vs_smc"].items():
                if g["verdict_overall"] not in ("crossing", "partly lower"):
                    continue
                runs = _lower_runs(g)
                marks = "".join(_MARK.get(v, "?") for v in g["verdict"])
                rows.append(
                    [
                        name,
                        _label(f),
                        cost,
                        g["verdict_overall"],
                        f"`{marks}`",
                        "; ".join(f"{_range(min(c), max(c))}×" for c, _ in runs) or "—",
                        "; ".join(f"{_range(min(r), max(r))}×" for _, r in runs) or "—",
                    ]
                )
    if not rows:
        return "(no front below SMC's at any compared cost)"
    note = (
        "Per compared cost, cheapest first (the grid over the fronts' overlap): L = the family's "
        "front below SMC's (significantly over seeds; exact in the deterministic scenarios nominal, "
        "mass and inertia), H = above, t = a tie, u = untested. The last two columns: the costs "
        "(relative to SMC's level 1) where it is below, one range per stretch of L, and its IAE "
        "there as a ratio to SMC's (the paired estimate)."
    )
    head = ["Scenario", "Family", "at equal", "overall", "verdict per cost", "below SMC's front at"]
    head += ["IAE/SMC there"]
    return md_table(head, rows) + "\n\n" + note


def verdict_counts(per: dict[str, Any]) -> str:
    """ "holds in 3 of 10 (a, b, c); fails in d; not resolved in e" from scenario → verdict."""
    by: dict[str, list[str]] = {}
    for s, v in per.items():
        by.setdefault(v["verdict"], []).append(s)
    if not per or len(by.get(NA, [])) == len(per):
        return NA
    yes = by.get(HOLDS, [])
    text = f"holds in {len(yes)} of {len(per)}" + (f" ({', '.join(yes)})" if yes else "")
    for verdict, words in ((FAILS, "fails in"), (OPEN, "not resolved in"), (NA, "not checkable in")):
        if by.get(verdict):
            text += f"; {words} {', '.join(by[verdict])}"
    return text


def claims_table(summary: dict[str, Any]) -> str:
    """Claim × view: in how many scenarios it holds on the fronts (and where it does not)."""
    rows = []
    views = views_of(summary)
    for c in summary.get("claims", []):
        row = [c["text"], c["thesis_table_6_1"]]
        for view in views:
            row.append(verdict_counts(c["views"].get(view, {})))
        rows.append(row)
    note = (
        "Fair version of each claim: the controller's *front* lies below the other's at equal "
        "chattering Σ|ΔU| (per-axis IAE fronts for the x/y, z and yaw claims; the effort claim at "
        "equal tracking, on both the effort and the chattering front), at every compared cost with a "
        "95 % paired interval over seeds excluding 1 and a difference of at least 1 %. Fronts that "
        "cross, or lie above, make it fail."
    )
    return md_table(["Thesis claim", "Table 6.1 supports it", *views], rows) + "\n\n" + note


def noise_table(summary: dict[str, Any], sigma: tuple[float, ...]) -> str:
    """The ``noise`` scenario: true-state RMSE against the measured-state RMSE and the noise σ, per
    family at level 1, μ = 0 (the true state is what is scored)."""
    sc = summary["scenarios"].get("noise")
    if sc is None:
        return "(noise scenario not flown)"
    rows = []
    for e in sc["variants"].values():
        v = e["variant"]
        if v["level"] != 1.0 or v["mu"] != "zero":
            continue
        row = [_label(v["family"])]
        for a, s in zip(AXES, sigma, strict=True):
            t, m = e["truth"][a]["RMSE"]["mean"], e["measured"][a]["RMSE"]["mean"]
            row.append(f"{fmt(t, 3)} / {fmt(m, 3)}")
            row.append(fmt(s, 3))
        rows.append(row)
    head = ["Family (level 1, μ = 0)"]
    for a in AXES:
        head += [f"RMSE {a} true / measured", f"σ {a}"]
    return md_table(head, rows)


def scenario_table(sc: dict[str, Any]) -> str:
    """Every variant of a scenario: scores (mean ± std, true state), ratios to SMC with CI, failures."""
    rows = []
    for vid, e in sc["variants"].items():
        row = [vid, f"{e['n_ok']}/{e['n_runs']}"]
        for s in ("tracking", "effort", "chattering"):
            st = e["scores"][s]
            row.append("FAILED" if st["n"] == 0 else f"{fmt(st['mean'])} ± {fmt(st['std'] or 0.0, 2)}")
        is_ref = e.get("vs_smc", {}).get("reference") == vid
        for s in ("tracking", "effort", "chattering"):
            p = e.get("vs_smc", {}).get(s)
            row.append("1 (reference)" if is_ref else fmt_paired(PairedResult.from_json(p) if p else None))
        rows.append(row)
    head = ["Variant", "ok/runs", "tracking IAE", "effort ∫U²", "chattering Σ|ΔU|"]
    head += ["tracking/SMC [95 % CI]", "effort/SMC", "chattering/SMC"]
    return md_table(head, rows)


def render(summary: dict[str, Any]) -> dict[str, str]:
    from sim_vehicle.sensors import NOISE_STD

    sigma = (float(NOISE_STD[0]), float(NOISE_STD[2]), float(NOISE_STD[4]), float(NOISE_STD[10]))
    views = views_of(summary)
    blocks = {"fronts-settings": settings_text(summary)}
    for view, name in (("mu=zero", ""), ("mu=table4.3", "-mu"), ("asymmetric", "-asym")):
        if view in views:
            blocks[f"fronts-dominance{name}"] = dominance_text(summary, view)
            blocks[f"fronts-vs-smc{name}"] = vs_smc_table(summary, view, "chattering")
            blocks[f"fronts-vs-smc-effort{name}"] = vs_smc_table(summary, view, "effort")
    if "mu=zero" in views:
        blocks["fronts-crossings"] = crossings_table(summary, "mu=zero")
    blocks["fronts-claims"] = claims_table(summary)
    blocks["fronts-noise"] = noise_table(summary, sigma)
    return blocks


# ----------------------------------------------------------------------------------- figures

_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*")


def plot_fronts(summary: dict[str, Any], out_dir: Path) -> list[Path]:
    """``figures/fronts_<scenario>_<view>.png``: tracking IAE against effort and against chattering,
    relative to SMC at level 1 (:func:`level_points`), every family's levels, its front as a line."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FormatStrFormatter

    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for name, sc in summary["scenarios"].items():
        fams = families_in(sc)
        for view in views_of(summary):
            fig = Figure(figsize=(11, 4.6))
            FigureCanvasAgg(fig)
            axes = fig.subplots(1, 2)
            for ax, cost in zip(axes, COSTS, strict=True):
                for i, f in enumerate(fams):
                    means, _, excluded = level_points(sc, f, view, "tracking", cost)
                    front = pareto_front(means)
                    color, marker = f"C{i % 10}", _MARKERS[i % len(_MARKERS)]
                    levels = {vid: e["variant"]["level"] for vid, e in sc["variants"].items()}
                    for pnt in means:
                        ax.scatter([pnt.cost], [pnt.iae], color=color, marker=marker, s=22)
                        ax.annotate(
                            f"{levels[pnt.label]:g}",
                            (pnt.cost, pnt.iae),
                            fontsize=6,
                            color=color,
                            xytext=(3, 3),
                            textcoords="offset points",
                        )
                    if front:
                        ax.plot(
                            [p.cost for p in front],
                            [p.iae for p in front],
                            color=color,
                            lw=1.2,
                            marker=marker,
                            ms=4,
                            label=_label(f) + (f" ({len(excluded)} excluded)" if excluded else ""),
                        )
                for e in sc["variants"].values():  # --params variants: stars
                    if e["variant"].get("params_name"):
                        got = relative_points(sc, e, view, "tracking", cost)
                        if got is not None:
                            ax.scatter(
                                [got[0].cost],
                                [got[0].iae],
                                marker="*",
                                s=80,
                                color="k",
                                label=f"{e['variant']['id']} (--params)",
                            )
                ax.set_xscale("log")
                ax.set_yscale("log")
                for axis in (ax.xaxis, ax.yaxis):
                    axis.set_major_formatter(FormatStrFormatter("%.4g"))
                    axis.set_minor_formatter(FormatStrFormatter("%.4g"))
                ax.tick_params(which="minor", labelsize=6)
                ax.set_xlabel(f"{COST_LABELS[cost]} / SMC's")
                ax.set_ylabel("IAE (geometric mean over x, y, z, yaw) / SMC's")
                ax.grid(True, which="both", alpha=0.3)
            if axes[0].get_legend_handles_labels()[0]:
                axes[0].legend(fontsize=8, loc="best")
            fig.suptitle(
                f"Fronts — scenario {name}, {view}\nper seed relative to SMC at level 1, geometric mean "
                "over seeds; numbers: knob level; levels with a failed run excluded",
                fontsize=10,
            )
            fig.tight_layout()
            path = out_dir / f"fronts_{name}_{view.replace('=', '-')}.png"
            fig.savefig(path, dpi=110)
            files.append(path)
    return files


__all__ = ["analyse", "fronts_variants", "plan", "plot_fronts", "reference", "render"]
