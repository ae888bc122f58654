"""``quadlink compare``: the thesis's chapter 6 comparison, in two suites.

    quadlink compare [--suite fronts|thesis] [--scenarios a,b] [--families f,g | --controllers c,d]
                     [--levels 0.25,0.5,1,2,4] [--mu zero,table4.3] [--seeds N] [--duration S]
                     [--params FILE ...] [--ci t|bootstrap] [--jobs N | --dask ADDRESS] [--mavlink]
                     [--out DIR] [--quick] [--dry-run] [--no-plots] [--quiet] [--page FILE] [--list]
    quadlink compare --render DIR [DIR ...] [--page FILE]

* ``--suite fronts`` (default, ``gains.compare_frontsuite``): every controller family swept over
  its aggressiveness levels, both μ choices, every scenario, ≥ 10 seeds for stochastic ones; Pareto
  fronts of tracking against effort and chattering, compared at equal cost, paired over seeds.
* ``--suite thesis`` (``gains.compare_thesis``): Table 6.1 in the thesis's own conditions, at its
  1e-4 s step and at 250 Hz.

Every figure is on the **true** vehicle state (in-process: the vehicle's state; over MAVLink:
``sim-vehicle --truth-log``); the measured-state RMSE is kept as a labelled secondary column.  Only
outcome-checked flights are data; failed runs are listed and never averaged in.

``--out DIR`` receives ``summary.json`` (header with the git commit and package versions; per
scenario and variant the metrics, seed count, per-seed figures, failures and the 95 % CI of the
paired difference to SMC; fronts and claims), ``summary.md`` and per-scenario Markdown tables, and
the PNG figures.  Before flying, the plan line gives the number of runs and a time estimate from
short calibration flights (``--dry-run`` stops there).  ``--quick`` is the CI version of a suite:
it checks its own outputs are complete and finite and exits 1 if not.  ``--render`` re-renders the
Markdown (and ``--page``) from committed run directories without flying.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
import shlex
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from gains import compare_frontsuite as fronts
from gains import compare_thesis as thesis
from gains.compare_analysis import ci_method, md_table, recompare, summarize
from gains.compare_claims import CLAIMS, FAILS, HOLDS, NA
from gains.compare_provenance import provenance
from gains.compare_stats import CONFIDENCE, METHODS, TIE_RULE
from gains.compare_variants import (
    FAMILIES,
    FAMILY_BY_NAME,
    LEVELS,
    MU_CHOICES,
    QUICK_LEVELS,
    THESIS_CONTROLLERS,
    THESIS_TIMINGS,
    Variant,
    buildable,
    family,
    fronts_variants,
    weight_set_of,
    weights_file,
    weights_key,
)
from gains.scenarios import SCENARIO_NAMES, SCENARIOS, get_scenarios
from gains.sweep import RunCache, RunResult, RunSpec, kept_runs, make_executor, run_one, run_sweep

log = logging.getLogger(__name__)

SUITES: tuple[str, ...] = ("fronts", "thesis")
SCHEMA = "quadlink-compare/2"
#: Calibration flight length [s of flight] per control rate: long enough to time the step.
_CALIBRATION_STEPS = 2000


class UsageError(ValueError):
    """A bad option value (one line)."""


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return v


def _names(text: str) -> list[str]:
    names = list(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise argparse.ArgumentTypeError("empty list")
    return names


def _levels(text: str) -> tuple[float, ...]:
    vals = tuple(sorted({_positive_float(x) for x in _names(text)}))
    return vals


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="quadlink compare",
        description="Compare SMC, ASMC and the NN-gain SMCs (thesis chapter 6): gain fronts or Table 6.1.",
    )
    p.add_argument("--suite", choices=SUITES, default="fronts", help="fronts (default) or thesis")
    p.add_argument("--list", action="store_true", help="list scenarios, families and controllers, then exit")
    p.add_argument("--scenarios", type=_names, help="fronts: comma-separated scenarios (default: all ten)")
    p.add_argument("--families", type=_names, help="fronts: controller families (default: all buildable)")
    p.add_argument("--controllers", type=_names, help="thesis: controllers (default: all five)")
    p.add_argument(
        "--levels", type=_levels, help=f"fronts: knob levels (default {','.join(map(str, LEVELS))})"
    )
    p.add_argument("--mu", type=_names, help="fronts: μ choices (default zero,table4.3)")
    p.add_argument("--seeds", type=_positive_int, help="seeds per stochastic scenario (default 10)")
    p.add_argument(
        "--duration",
        type=_positive_float,
        help="flight time [s] (default: thesis suite the trajectory's 100 s, fronts 45 s: one lap)",
    )
    p.add_argument(
        "--params", action="append", metavar="FILE", default=[], help="a controller parameter file: a variant"
    )
    p.add_argument("--ci", choices=METHODS, default="t", help="interval method: t (default) or bootstrap")
    p.add_argument("--jobs", type=_positive_int, default=2, help="worker processes (default 2)")
    p.add_argument("--dask", metavar="ADDRESS", help="run on an existing Dask cluster (scheduler address)")
    p.add_argument("--mavlink", action="store_true", help="fly over MAVLink (a sim-vehicle process per run)")
    p.add_argument("--out", metavar="DIR", help="output directory (default compare_<suite>)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="reuse the finished runs kept in DIR/runs by an earlier (interrupted or split) run of "
        "the same plan; fly only the rest (the files are pickles: only a directory you wrote)",
    )
    p.add_argument("--quick", action="store_true", help="short CI run that checks its own outputs")
    p.add_argument("--dry-run", action="store_true", help="print the plan and the time estimate, fly nothing")
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no tables on stdout")
    p.add_argument("--render", nargs="+", metavar="DIR", help="re-render from DIR/summary.json, fly nothing")
    p.add_argument(
        "--page",
        metavar="FILE",
        help="also refresh the generated blocks (<!-- generated:NAME --> ... <!-- /generated:NAME -->) "
        "of a results page such as docs/results.md",
    )
    return p


# ----------------------------------------------------------------------------------- planning


def _list() -> str:
    lines = ["scenarios (fronts suite):"]
    for s in SCENARIOS.values():
        tag = "seeded" if s.stochastic else "deterministic"
        lines.append(f"  {s.name:<14} {s.title} [{tag}{', figures' if s.main else ''}]")
    lines.append("families (fronts suite): knob, levels " + ", ".join(f"{x:g}" for x in LEVELS))
    for f in FAMILIES:
        lines.append(f"  {f.name:<15} {f.knob:<13} {f.what}")
    lines.append(
        f"thesis suite: {', '.join(THESIS_CONTROLLERS)} at "
        + "; ".join(f"{rate:g} Hz (ω_n {wn:g})" for _, rate, wn in THESIS_TIMINGS)
    )
    return "\n".join(lines)


def _read_params(paths: list[str]) -> list[tuple[str, str]]:
    """(name, TOML text) of each ``--params`` file; a missing or unreadable file → UsageError."""
    out = []
    for p in paths:
        try:
            text = Path(p).read_text()
        except OSError as exc:
            raise UsageError(f"--params {p}: {exc.strerror or exc}") from None
        out.append((Path(p).stem, text))
    return out


def plan(args: argparse.Namespace) -> tuple[list[RunSpec], dict[str, Any]]:
    """The run list and the settings (what is flown, what could not be built and why)."""
    params = _read_params(args.params)
    if args.suite == "thesis":
        return _plan_thesis(args, params)
    return _plan_fronts(args, params)


def _plan_thesis(
    args: argparse.Namespace, params: list[tuple[str, str]]
) -> tuple[list[RunSpec], dict[str, Any]]:
    if args.scenarios or args.families or args.levels or args.mu:
        raise UsageError("--scenarios, --families, --levels and --mu belong to --suite fronts")
    ctrls = tuple(args.controllers or THESIS_CONTROLLERS)
    bad = [c for c in ctrls if c not in THESIS_CONTROLLERS]
    if bad:
        raise UsageError(
            f"--controllers: {', '.join(bad)} not in the thesis suite ({', '.join(THESIS_CONTROLLERS)})"
        )
    seeds = args.seeds or (thesis.QUICK_SEEDS if args.quick else thesis.DEFAULT_SEEDS)
    duration = args.duration or (thesis.QUICK_DURATION if args.quick else 100.0)
    specs = thesis.plan(seeds, duration, ctrls, traces=not args.no_plots)
    if params:
        name, text = params[-1]
        specs = [_with_params(s, name, text) for s in specs]
    missing = _missing(specs)
    specs = [s for s in specs if s.variant.controller not in missing]
    settings = {
        "suite": "thesis",
        "controllers": list(ctrls),
        "seeds": seeds,
        "duration": duration,
        "timings": [{"tag": t, "rate": r, "cmd_filter_wn": w} for t, r, w in THESIS_TIMINGS],
        "missing": missing,
        "params": [n for n, _ in params[-1:]],
    }
    return specs, settings


def _with_params(spec: RunSpec, name: str, text: str) -> RunSpec:
    import dataclasses

    v = dataclasses.replace(spec.variant, params_text=text, params_name=name)
    return dataclasses.replace(spec, variant=v)


def _missing(specs: list[RunSpec]) -> dict[str, str]:
    """{controller: why it cannot be built} over the distinct variants of ``specs``."""
    seen: dict[tuple[str, float], Variant] = {}
    for s in specs:
        seen.setdefault((s.variant.controller + "|" + weight_set_of(s.variant, s.rate), s.rate), s.variant)
    missing: dict[str, str] = {}
    for (_, rate), v in seen.items():
        _, why = buildable([v], rate)
        missing.update(why)
    return missing


def _plan_fronts(
    args: argparse.Namespace, params: list[tuple[str, str]]
) -> tuple[list[RunSpec], dict[str, Any]]:
    if args.controllers:
        raise UsageError("--controllers belongs to --suite thesis; the fronts suite takes --families")
    names = args.scenarios or (list(fronts.QUICK_SCENARIOS) if args.quick else list(SCENARIO_NAMES))
    try:
        get_scenarios(names)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    fams = args.families or [f.name for f in FAMILIES]
    for f in fams:
        try:
            family(f)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    mus = tuple(args.mu or (MU_CHOICES[:1] if args.quick else MU_CHOICES))
    bad = [m for m in mus if m not in MU_CHOICES]
    if bad:
        raise UsageError(f"--mu: unknown {', '.join(bad)}; valid: {', '.join(MU_CHOICES)}")
    if "smc" not in fams:
        fams = ["smc", *fams]  # the reference of every paired comparison
    levels = args.levels or (QUICK_LEVELS if args.quick else LEVELS)
    rate = 250.0
    variants = fronts_variants(fams, levels, mus)
    from quadlink.control import controller_names

    known = set(controller_names())
    absent = sorted({v.controller for v in variants} - known)  # not in this version's registry at all
    if args.families and absent:
        raise UsageError(f"{', '.join(absent)}: not a controller of this version")
    variants = [v for v in variants if v.controller in known]
    missing: dict[str, str] = {}  # registered but cannot be built here (e.g. weights not shipped)
    for f in dict.fromkeys(v.family for v in variants):
        v0 = next(v for v in variants if v.family == f)
        _, why = buildable([v0], rate)
        missing.update(why)
    if args.families and missing:  # asked for by name: every one must fly
        raise UsageError("; ".join(f"{n}: {why}" for n, why in missing.items()))
    variants = [v for v in variants if v.controller not in missing]
    for name, text in params:  # a parameter file is a variant of its own: the file's values, μ included
        for f in ("smc", "asmc"):
            fam = FAMILY_BY_NAME[f]
            v = Variant(f, fam.controller, params_text=text, params_name=name, k_max="preset")
            _, why = buildable([v], rate)
            if why:
                raise UsageError(next(iter(why.values())))
            variants.append(v)
    seeds = args.seeds or (fronts.QUICK_SEEDS if args.quick else fronts.DEFAULT_SEEDS)
    duration = args.duration or (fronts.QUICK_DURATION if args.quick else fronts.DURATION)
    specs = fronts.plan(names, variants, seeds, duration, rate, args.mavlink, traces=not args.no_plots)
    settings = {
        "suite": "fronts",
        "scenarios": names,
        "families": list(dict.fromkeys(v.family for v in variants)),
        "levels": list(levels),
        "mu": list(mus),
        "seeds": seeds,
        "duration": duration,
        "rate": rate,
        "missing": missing,
        "absent": absent,
        "params": [n for n, _ in params],
    }
    return specs, settings


# ----------------------------------------------------------------------------------- budget


def calibrate(specs: list[RunSpec]) -> dict[tuple[str, float], float]:
    """Wall seconds per control step of each distinct (controller, rate) of ``specs``, from one short
    in-process flight each in this process (after a warm-up flight that pays the JIT and imports)."""
    import dataclasses

    out: dict[tuple[str, float], float] = {}
    distinct: dict[tuple[str, float], RunSpec] = {}
    for s in specs:
        distinct.setdefault((s.variant.controller, s.rate), s)
    warm = next(iter(distinct.values()), None)
    if warm is not None:
        run_one(dataclasses.replace(warm, duration=20.0 / warm.rate, traces=False, mavlink=False))
    for key, s in distinct.items():
        n = _CALIBRATION_STEPS
        probe = dataclasses.replace(s, duration=n / s.rate, traces=False, mavlink=False)
        t0 = time.perf_counter()
        run_one(probe)
        out[key] = (time.perf_counter() - t0) / n
    return out


def estimate(
    specs: list[RunSpec], per_step: dict[tuple[str, float], float], workers: int
) -> dict[str, float]:
    """Core seconds of the plan (Σ steps × measured seconds per step) and wall seconds on ``workers``."""
    core = sum(s.duration * s.rate * per_step.get((s.variant.controller, s.rate), math.nan) for s in specs)
    if any(s.mavlink for s in specs):
        core *= 1.0  # MAVLink runs: the in-process estimate is a lower bound (see the plan line)
    return {"core_s": core, "wall_s": core / max(1, workers), "workers": workers}


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def plan_line(
    specs: list[RunSpec], settings: dict[str, Any], est: dict[str, float] | None, where: str
) -> str:
    n_sc = len({s.scenario for s in specs})
    n_var = len({s.variant.id for s in specs})
    steps = sum(s.duration * s.rate for s in specs)
    line = (
        f"plan: suite {settings['suite']}, {len(specs)} runs ({n_sc} scenarios × {n_var} variants × seeds), "
        f"{steps / 1e6:.1f} M control steps, on {where}"
    )
    if est is not None:
        line += (
            f"; estimate {_hms(est['core_s'])} core time ≈ {_hms(est['wall_s'])} wall on "
            f"{est['workers']} workers (from calibration flights measured now, load average "
            f"{os.getloadavg()[0]:.1f})"
        )
    return line


# ----------------------------------------------------------------------------------- header


def weights_sha(key: str) -> str | None:
    """First 12 hex digits of the SHA-256 of the shipped network file ``key`` ("<set>/<method>.npz",
    :func:`weights_key`), or None when it is not shipped."""
    f = weights_file(*key.removesuffix(".npz").split("/", 1))
    return None if f is None else hashlib.sha256(f.read_bytes()).hexdigest()[:12]


def weights_used(specs: list[RunSpec]) -> dict[str, str]:
    """{weight set/method: first 12 hex digits of the file's SHA-256} of the networks flown."""
    keys = {k for k in (weights_key(v) for v in {s.variant for s in specs}) if k is not None}
    return {k: sha for k in sorted(keys) if (sha := weights_sha(k)) is not None}


def json_safe(obj: Any) -> Any:
    """The summary with every non-finite float as null (JSON has no NaN) and tuples as lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return json_safe(obj.item())
    return obj


def build_summary(
    results: list[RunResult],
    settings: dict[str, Any],
    command: str,
    wall: float,
    ci: str,
    specs: list[RunSpec],
    resumed: dict[str, int] | None = None,
    prov: dict[str, Any] | None = None,
    resumed_cpus: dict[str, int] | None = None,
) -> dict[str, Any]:
    """The summary of a sweep.  resumed: {commit: runs} of the runs reused from the run cache
    (``--resume``), recorded in the header beside this run's own commit, and resumed_cpus
    {host CPU: runs} of the same runs; prov: the provenance taken when the sweep started (the
    checkout that flew it; default: now)."""
    suite = thesis if settings["suite"] == "thesis" else fronts
    header = {
        "schema": SCHEMA,
        "suite": settings["suite"],
        "command": command,
        **(prov or provenance()),
        "settings": settings,
        "weights_sha256": weights_used(specs),
        "scoring": "true vehicle state (in-process: the vehicle's state; MAVLink: the vehicle's truth log); "
        "measured-state metrics secondary",
        "statistics": {
            "method": "t-interval of the mean paired difference of log figures over seeds"
            if ci == "t"
            else "seeded percentile bootstrap (10,000 resamples) of the mean paired log difference",
            "confidence": CONFIDENCE,
            "ci": ci,
            "tie_rule": TIE_RULE,
        },
        "runs": len(results),
        "failed": sum(not r.ok for r in results),
        "wall_s": wall,
    }
    if resumed:
        header["resumed"] = {
            "runs": sum(resumed.values()),
            "by_commit": resumed,
            "by_cpu": dict(resumed_cpus or {}),
            "note": "runs reused from DIR/runs (--resume), flown by the commits listed; wall_s counts "
            "this invocation only",
        }
    vs_keys = None if settings["suite"] == "fronts" else _thesis_vs_keys()
    scen = summarize(results, suite.reference, ci, **({"vs_keys": vs_keys} if vs_keys else {}))
    summary: dict[str, Any] = {"header": header, "scenarios": scen}
    summary["failures"] = [
        {
            "scenario": r.spec.scenario,
            "variant": r.spec.variant.id,
            "seed": r.spec.seed,
            "reason": r.reason,
            "outcome": r.outcome,
            "t": r.fail_time,
        }
        for r in results
        if not r.ok
    ]
    return reanalyse(summary)


def _thesis_vs_keys() -> tuple[str, ...]:
    from gains.compare_analysis import PER_SEED_KEYS

    return tuple(k for k in PER_SEED_KEYS if "_measured" not in k)


# ----------------------------------------------------------------------------------- render


def header_text(summary: dict[str, Any]) -> str:
    h = summary["header"]
    git = h["git"]
    v = h["versions"]
    commit = (git["commit"] or "unknown")[:12] + (" (with uncommitted changes)" if git.get("dirty") else "")
    m = h["machine"]
    pkgs = ", ".join(f"{k} {val}" for k, val in v.items() if val)
    weights = ", ".join(f"`{k}` {sha}" for k, sha in h.get("weights_sha256", {}).items()) or "none"
    return "\n\n".join(
        [
            f"Command: `{h['command']}`",
            f"Generated {h['date_utc']} UTC at commit `{commit}` on {m.get('cpu', '?')} "
            f"({m['machine']}, {m['system']}, {m['cores']} cores); {h['runs']} runs "
            f"({h['failed']} failed) in {h['wall_s']:.0f} s wall. Versions: {pkgs}.",
            f"Scoring: {h['scoring']}. Statistics: {h['statistics']['method']}, "
            f"{round(100 * h['statistics']['confidence'])} %; {h['statistics']['tie_rule']}.",
            f"Network weights flown (SHA-256): {weights}.",
            *_stale_text(h),
            *_analysis_text(h),
            *_resumed_text(h),
        ]
    )


def _stale_text(h: dict[str, Any]) -> list[str]:
    """A warning when a network file flown here is not the one shipped now (retrained since, or
    gone): the figures then describe other networks than ``quadlink fly`` would fly."""
    changed = []
    for key, sha in h.get("weights_sha256", {}).items():
        now = weights_sha(key) or "missing"
        if now != sha:
            changed.append(f"`{key}` now {now}")
    if not changed:
        return []
    return [
        f"**Stale:** the network files shipped now differ from the ones flown here ({', '.join(changed)}): "
        "the network controllers' figures describe the earlier networks. Fly the suite again "
        "(`--resume` re-flies only the network controllers)."
    ]


def _analysis_text(h: dict[str, Any]) -> list[str]:
    a = h.get("analysis")
    if not a or not a.get("commit"):
        return []
    return [
        f"Analysed (paired comparisons, fronts, claims, from the per-seed figures) at commit "
        f"`{a['commit'][:12]}{' (with uncommitted changes)' if a.get('dirty') else ''}`, "
        f"{a['date_utc']} UTC (`quadlink compare --render`)."
    ]


def _resumed_text(h: dict[str, Any]) -> list[str]:
    r = h.get("resumed")
    if not r:
        return []
    by = ", ".join(f"`{(c or 'unknown')[:12]}` {n}" for c, n in r["by_commit"].items())
    cpus = ", ".join(f"{c} {n}" for c, n in r.get("by_cpu", {}).items())
    return [
        f"Resumed: {r['runs']} of the {h['runs']} runs were reused from an earlier invocation "
        f"(`--resume`; runs per commit: {by}{'; per host CPU: ' + cpus if cpus else ''}); the wall "
        "time counts this invocation only."
    ]


def render_blocks(summary: dict[str, Any]) -> dict[str, str]:
    """Every Markdown block of one suite's summary (the names of ``docs/results.md``'s markers)."""
    suite = summary["header"]["suite"]
    blocks = {f"{suite}-command": header_text(summary)}
    blocks.update(thesis.render(summary) if suite == "thesis" else fronts.render(summary))
    blocks[f"{suite}-failures"] = _failures(summary)
    return blocks


def _failures(summary: dict[str, Any]) -> str:
    rows = [
        [f["scenario"], f["variant"], str(f["seed"]), f["reason"], "—" if f["t"] is None else f"{f['t']:.3g}"]
        for f in summary.get("failures", [])
    ]
    return md_table(["Scenario", "Variant", "seed", "reason", "at t [s]"], rows) if rows else "No run failed."


def both_claims(th: dict[str, Any], fr: dict[str, Any]) -> str:
    """Which thesis claims hold in the thesis's conditions, which in the fair comparison (fronts),
    which in neither — from the two suites' summaries."""
    t_by = {c["key"]: c for c in th.get("claims", [])}
    f_by = {c["key"]: c for c in fr.get("claims", [])}
    rows = []
    for cl in CLAIMS:
        t, f = t_by.get(cl.key), f_by.get(cl.key)
        t_v = [t["timings"][tag]["verdict"] for tag, _, _ in THESIS_TIMINGS] if t else []
        in_thesis = bool(t_v) and any(v == HOLDS for v in t_v)
        f_views = f["views"] if f else {}
        f_yes = {view: [s for s, v in per.items() if v["verdict"] == HOLDS] for view, per in f_views.items()}
        f_no = {view: [s for s, v in per.items() if v["verdict"] == FAILS] for view, per in f_views.items()}
        n_sc = max((len(per) for per in f_views.values()), default=0)
        fair_any = any(f_yes.values())
        checked = any(v != NA for v in t_v) or any(
            v["verdict"] != NA for per in f_views.values() for v in per.values()
        )
        if in_thesis and fair_any:
            where = "both"
        elif in_thesis or fair_any:
            where = "thesis conditions only" if in_thesis else "fair comparison only"
        else:
            where = "neither" if checked else NA
        fair = "; ".join(
            f"{view}: {len(f_yes[view])}/{n_sc} scenarios"
            + (f" (fails in {len(f_no[view])})" if f_no[view] else "")
            for view in f_views
        )
        th_text = (
            ", ".join(f"{tag}: {v}" for (tag, _, _), v in zip(THESIS_TIMINGS, t_v, strict=True)) or "not run"
        )
        rows.append([cl.text, cl.thesis_support(), th_text, fair or "not run", where])
    return md_table(
        [
            "Thesis claim",
            "Table 6.1 supports it",
            "thesis conditions",
            "fair comparison (fronts)",
            "holds in",
        ],
        rows,
    )


def update_page(path: Path, blocks: dict[str, str]) -> list[str]:
    """Replace each ``<!-- generated:NAME -->`` ... ``<!-- /generated:NAME -->`` block of the page at
    ``path`` with ``blocks[NAME]``; the text outside the markers is left alone.  Returns the names
    of the blocks the page has no markers for."""
    text = path.read_text()
    missing = []
    for name, body in blocks.items():
        start, end = f"<!-- generated:{name} -->", f"<!-- /generated:{name} -->"
        i, j = text.find(start), text.find(end)
        if i < 0 or j < i:
            missing.append(name)
            continue
        text = text[: i + len(start)] + "\n" + body.strip() + "\n" + text[j:]
    path.write_text(text)
    return missing


def write_outputs(
    summary: dict[str, Any], out: Path, results: list[RunResult] | None, plots: bool
) -> list[Path]:
    """summary.json, summary.md (every block), per-scenario tables (fronts), figures."""
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "summary.json"]
    (out / "summary.json").write_text(json.dumps(summary, indent=1, ensure_ascii=False) + "\n")
    blocks = render_blocks(summary)
    cmd = summary["header"]["command"]
    head = f"<!-- generated by `{cmd}`; do not edit by hand -->\n\n"
    title = (
        "Table 6.1 in the thesis's conditions" if summary["header"]["suite"] == "thesis" else "Gain fronts"
    )
    body = "\n\n".join(f"## {name}\n\n{text}" for name, text in blocks.items())
    (out / "summary.md").write_text(head + f"# quadlink compare — {title}\n\n" + body + "\n")
    files.append(out / "summary.md")
    if summary["header"]["suite"] == "fronts":
        for name, sc in summary["scenarios"].items():
            p = out / f"{name}.md"
            p.write_text(
                head + f"# Scenario `{name}`\n\n{sc['title']}.\n\n" + fronts.scenario_table(sc) + "\n"
            )
            files.append(p)
    if plots:
        figs = out / "figures"
        if summary["header"]["suite"] == "fronts":
            files += fronts.plot_fronts(summary, figs)
        if results is not None:
            from gains.compare_plots import plot_scenario

            for name in summary["scenarios"]:
                files += plot_scenario(name, [r for r in results if r.spec.scenario == name], figs)
    return files


# ----------------------------------------------------------------------------------- checks


def quick_check(summary: dict[str, Any], specs: list[RunSpec], files: list[Path]) -> list[str]:
    """Problems that make a suite's outputs incomplete or non-finite (empty: all good)."""
    problems = []
    planned = {(s.scenario, s.variant.id) for s in specs}
    for sc, vid in sorted(planned):
        e = summary["scenarios"].get(sc, {}).get("variants", {}).get(vid)
        if e is None:
            problems.append(f"{sc}/{vid}: no run")
            continue
        if e["n_ok"] < e["n_runs"]:
            problems.append(f"{sc}/{vid}: {e['n_runs'] - e['n_ok']} failed ({e['failures'][0]['reason']})")
            continue
        vals = [s["mean"] for a in e["truth"].values() for s in a.values()]
        vals += [s["mean"] for u in e["inputs"].values() for s in u.values()]
        vals += [e["scores"][k]["mean"] for k in ("effort", "chattering")]
        if any(v is None for v in vals):
            problems.append(f"{sc}/{vid}: non-finite metric")
        if e.get("source") != "truth" and not any(s.mavlink for s in specs):
            problems.append(f"{sc}/{vid}: not scored on the true state")
    if summary["header"]["suite"] == "fronts" and "noise" in summary["scenarios"]:
        from sim_vehicle.sensors import NOISE_STD

        sigma = {"x": NOISE_STD[0], "y": NOISE_STD[2], "z": NOISE_STD[4]}
        for vid, e in summary["scenarios"]["noise"]["variants"].items():
            for a, s in sigma.items():
                rmse = e["truth"][a]["RMSE"]["mean"]
                if rmse is not None and not rmse < 0.5 * s:
                    problems.append(f"noise/{vid}: true-state RMSE {a} {rmse:.3g} not clearly below σ {s:g}")
    if not summary.get("claims"):
        problems.append("no claims decided")
    for f in files:
        if not f.is_file() or f.stat().st_size == 0:
            problems.append(f"{f.name}: not written")
    return problems


# ----------------------------------------------------------------------------------- main


def reanalyse(summary: dict[str, Any], prov: dict[str, Any] | None = None) -> dict[str, Any]:
    """Paired comparisons, fronts and claims computed again from the per-seed figures of a summary
    (what the runs measured), with this checkout's analysis and tie rule; the header records which
    commit analysed it (``prov``: the provenance taken before any output was written; default:
    now)."""
    suite = thesis if summary["header"]["suite"] == "thesis" else fronts
    summary = json_safe(summary)
    ci = ci_method(summary)
    recompare(summary["scenarios"], ci)
    summary["header"]["statistics"].update(ci=ci, tie_rule=TIE_RULE)
    suite.analyse(summary)
    p = prov or provenance()
    summary["header"]["analysis"] = {
        "commit": p["git"]["commit"],
        "dirty": p["git"].get("dirty"),
        "date_utc": p["date_utc"],
    }
    return json_safe(summary)


def _render(args: argparse.Namespace) -> int:
    summaries = []
    for d in args.render:
        p = Path(d) / "summary.json"
        try:
            summaries.append((Path(d), json.loads(p.read_text())))
        except (OSError, ValueError) as exc:
            print(f"quadlink compare: error: cannot read {p}: {exc}", file=sys.stderr)
            return 2
    blocks: dict[str, str] = {}
    prov = provenance()  # of the checkout that analyses, before this render rewrites its outputs
    by_suite: dict[str, dict[str, Any]] = {}
    for d, s in summaries:
        if s.get("header", {}).get("schema") != SCHEMA:
            print(f"quadlink compare: error: {d}/summary.json is not a {SCHEMA} summary", file=sys.stderr)
            return 2
        s = reanalyse(s, prov)
        write_outputs(s, d, None, plots=not args.no_plots and s["header"]["suite"] == "fronts")
        blocks.update(render_blocks(s))
        by_suite[s["header"]["suite"]] = s  # the cross-suite block reads the fresh analyses
    if set(SUITES) <= set(by_suite):
        blocks["claims-both"] = both_claims(by_suite["thesis"], by_suite["fronts"])
    return _update_page(args, blocks)


def _update_page(args: argparse.Namespace, blocks: dict[str, str]) -> int:
    if not args.page:
        return 0
    page = Path(args.page)
    try:
        missing = update_page(page, blocks)
    except OSError as exc:
        print(f"quadlink compare: error: cannot update {page}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    for name in missing:
        print(f"quadlink compare: note: {page} has no generated:{name} block", file=sys.stderr)
    return 0


def _resumed(
    specs: list[RunSpec], directory: Path, weights: dict[str, str]
) -> tuple[dict[int, RunResult], dict[str, int], dict[str, int]]:
    """The results of ``specs`` kept in the run cache ``directory`` and flown with these
    ``weights`` ({index: result}), how many each commit flew ({commit: runs}) and how many each
    host CPU flew ({cpu: runs}; "unknown" for runs kept before the cache recorded it)."""
    done: dict[int, RunResult] = {}
    commits: Counter[str] = Counter()
    cpus: Counter[str] = Counter()
    if directory.is_dir():
        cache = RunCache(directory, weights=weights)
        for i, spec in enumerate(specs):
            hit = cache.load(spec)
            if hit is not None:
                done[i] = hit[0]
                commits[hit[1] or "unknown"] += 1
                cpus[hit[2] or "unknown"] += 1
    return done, dict(commits), dict(cpus)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.list:
        print(_list())
        return 0
    if args.render:
        return _render(args)
    try:
        specs, settings = plan(args)
    except UsageError as exc:
        print(f"quadlink compare: error: {exc}", file=sys.stderr)
        return 2
    for c, why in settings["missing"].items():
        print(f"quadlink compare: note: {c} not flown ({why})", file=sys.stderr)
    if args.quick and settings["missing"]:  # the CI check must see every controller, not quietly fewer
        print(
            f"quadlink compare: error: --quick needs every controller; missing {sorted(settings['missing'])}",
            file=sys.stderr,
        )
        return 1
    if not specs:
        print("quadlink compare: error: nothing can be flown", file=sys.stderr)
        return 2
    out = Path(args.out or f"compare_{args.suite}")
    if not args.dry_run:
        try:  # before any run: an unusable --out must not cost a whole sweep
            out.mkdir(parents=True, exist_ok=True)
            probe = out / ".write-test"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            print(
                f"quadlink compare: error: cannot write to --out {out}: {exc.strerror or exc}",
                file=sys.stderr,
            )
            return 2
    prov = provenance()  # of the checkout that flies, taken before the sweep
    commit = str(prov["git"]["commit"]) + ("+dirty" if prov["git"].get("dirty") else "")
    weights = weights_used(specs)
    kept = kept_runs(out / "runs")
    if kept and not args.resume and not args.dry_run:
        print(
            f"quadlink compare: error: {out}/runs holds {len(kept)} finished runs of an earlier sweep: "
            f"add --resume to reuse them, or delete {out}/runs to fly everything again",
            file=sys.stderr,
        )
        return 2
    try:
        cache = None if args.dry_run else RunCache(out / "runs", commit, weights, prov["machine"]["cpu"])
    except OSError as exc:
        print(f"quadlink compare: error: cannot write to {out}/runs: {exc.strerror or exc}", file=sys.stderr)
        return 2
    done, resumed, resumed_cpus = _resumed(specs, out / "runs", weights) if args.resume else ({}, {}, {})
    if args.resume:
        print(
            f"quadlink compare: resuming: {len(done)} of {len(specs)} runs kept in {out}/runs",
            file=sys.stderr,
        )
    todo = [s for i, s in enumerate(specs) if i not in done]
    command = "quadlink compare" + ("" if not argv else " " + shlex.join(argv))
    where = f"Dask cluster {args.dask}" if args.dask else f"{args.jobs} worker processes"
    est = None
    if (args.dry_run or not args.quick) and todo:
        est = estimate(todo, calibrate(todo), args.jobs)
    print(plan_line(todo, settings, est, where), file=sys.stderr, flush=True)
    if args.dry_run:
        return 0
    t0 = time.perf_counter()
    try:
        with make_executor(args.jobs, args.dask) as ex:
            results = run_sweep(specs, ex, quiet=args.quiet, cache=cache, done=done)
    except RuntimeError as exc:
        print(f"quadlink compare: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"quadlink compare: interrupted; {len(kept_runs(out / 'runs'))} finished runs kept in {out}/runs "
            "(the same command with --resume flies the rest)",
            file=sys.stderr,
        )
        return 130
    wall = time.perf_counter() - t0
    summary = build_summary(results, settings, command, wall, args.ci, specs, resumed, prov, resumed_cpus)
    files = write_outputs(summary, out, results, plots=not args.no_plots)
    blocks = render_blocks(summary)
    rc = _update_page(args, blocks)
    if not args.quiet:
        print((out / "summary.md").read_text())
        print(f"wrote {out}/summary.json and {len(files) - 1} more files")
    if args.quick:
        problems = quick_check(summary, specs, files)
        if problems:
            print(
                "quadlink compare --quick: outputs incomplete:\n  " + "\n  ".join(problems[:40]),
                file=sys.stderr,
            )
            return 1
        print(f"quick check: {len(specs)} runs, every table complete and finite", file=sys.stderr)
    return rc


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
