"""``quadlink compare``: the thesis's chapter 6 comparison over many scenarios and seeds.

    quadlink compare [--scenarios a,b] [--controllers smc,asmc,...] [--seeds N] [--duration S]
                     [--preset digital|thesis] [--rate HZ] [--jobs N | --dask ADDRESS] [--mavlink]
                     [--out DIR] [--quick] [--no-plots] [--quiet] [--list]

Flies every controller on every scenario (``gains.scenarios``) and seed, in parallel through a
``concurrent.futures`` executor (``gains.sweep``), then prints and writes into ``--out``:

* ``summary.md``   settings, the exact command, scenarios (with the measured peak disturbance
  against SMC's fixed gains), winners per scenario, score tables, the thesis's Table 6.1 ratios
  beside ours, which of the thesis's claims hold here (``claims.md``), failed runs;
* ``<scenario>.md`` Table 6.1's layout (IAE, ITAE, RMSE per axis and controller, mean ± sample
  std over seeds), its ratios to SMC, the effort table (∫U², ∫|U|, chattering per input) and ratios;
* ``summary.csv`` (aggregates) and ``runs.csv`` (every run);
* ``figures/<scenario>_*.png`` for the main scenarios (``gains.compare_plots``).

``--quick`` is the CI version (30 s of flight — the circle starts at 20 s — one seed, three
scenarios); it checks that its tables are complete and finite and exits 1 if not.
"""

from __future__ import annotations

import argparse
import math
import platform
import shlex
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from gains import compare_tables as tables
from gains.compare_report import claims_markdown, findings_markdown
from gains.scenarios import QUICK_SCENARIOS, SCENARIO_NAMES, SCENARIOS, get_scenarios
from gains.sweep import ProgressBar, RunResult, RunSpec, make_executor, run_sweep
from quadlink.control.params import PRESET_NAMES, get_preset

DEFAULT_CONTROLLERS: tuple[str, ...] = ("smc", "asmc", "abpsmc", "almsmc", "arbfsmc", "arbfsmc-online")
QUICK_DURATION = 30.0
DEFAULT_SEEDS = 5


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="quadlink compare",
        description="Compare SMC, ASMC and the NN-gain SMCs (thesis chapter 6) over scenarios and seeds.",
    )
    p.add_argument("--list", action="store_true", help="list the scenarios and controllers, then exit")
    p.add_argument("--scenarios", type=_names, help="comma-separated scenario names (default: all)")
    p.add_argument("--controllers", type=_names, help="comma-separated controllers (default: all six)")
    p.add_argument(
        "--seeds", type=_positive_int, help=f"seeds per stochastic scenario (default {DEFAULT_SEEDS})"
    )
    p.add_argument(
        "--duration", type=_positive_float, help="flight time [s] (default: the trajectory's 100 s)"
    )
    p.add_argument("--preset", choices=PRESET_NAMES, default="digital", help="controller parameter set")
    p.add_argument(
        "--rate",
        type=_positive_float,
        default=250.0,
        help="control rate [Hz] (default 250; thesis preset: 10000)",
    )
    p.add_argument("--jobs", type=_positive_int, default=2, help="worker processes (default 2)")
    p.add_argument("--dask", metavar="ADDRESS", help="run on an existing Dask cluster (scheduler address)")
    p.add_argument("--mavlink", action="store_true", help="fly over MAVLink (a sim-vehicle process per run)")
    p.add_argument(
        "--out", default="compare_out", metavar="DIR", help="output directory (default compare_out)"
    )
    p.add_argument(
        "--quick", action="store_true", help=f"short CI run: {QUICK_DURATION:g} s, 1 seed, 3 scenarios"
    )
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no tables on stdout")
    p.add_argument(
        "--page",
        metavar="FILE",
        help="also refresh the generated blocks (<!-- generated:NAME --> ... <!-- /generated:NAME -->) "
        "of a results page such as docs/results.md",
    )
    return p


def available_controllers(names: list[str], preset: str) -> tuple[list[str], dict[str, str]]:
    """(names that can be built, {name: why not}) — the network ones need shipped weights."""
    from quadlink.control import make_controller

    ok, missing = [], {}
    for n in names:
        try:
            make_controller(n, preset=preset)
            ok.append(n)
        except ValueError as exc:  # unknown name, or WeightsError (a ValueError) for missing weights
            missing[n] = str(exc).splitlines()[0]
    return ok, missing


def _check_rate(rate: float) -> None:
    n = 1.0 / rate / 1e-4
    if abs(n - round(n)) > 1e-6 or round(n) < 1:
        raise UsageError(
            f"--rate {rate:g} Hz: the control period must be a whole multiple of the 1e-4 s physics step"
        )


def plan(args: argparse.Namespace) -> tuple[list[RunSpec], dict[str, str], list[str], list[str]]:
    """The run list, controllers not available (with reasons), scenarios and controllers flown."""
    scen_names = args.scenarios or (list(QUICK_SCENARIOS) if args.quick else list(SCENARIO_NAMES))
    try:
        scenarios = get_scenarios(scen_names)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    requested = args.controllers or list(DEFAULT_CONTROLLERS)
    ctrls, missing = available_controllers(requested, args.preset)
    if args.controllers and missing:  # asked for by name: every one must fly
        raise UsageError("; ".join(f"{n}: {why}" for n, why in missing.items()))
    if not ctrls:
        raise UsageError("no controller can be built")
    seeds = args.seeds or (1 if args.quick else DEFAULT_SEEDS)
    duration = args.duration or (QUICK_DURATION if args.quick else 100.0)
    _check_rate(args.rate)
    specs = [
        RunSpec(
            sc.name,
            c,
            seed,
            duration,
            args.preset,
            args.rate,
            args.mavlink,
            traces=sc.main and seed == 0 and not args.no_plots,
        )
        for sc in scenarios
        for seed in sc.seeds(seeds)
        for c in ctrls
    ]
    return specs, missing, [s.name for s in scenarios], ctrls


def _list() -> str:
    lines = ["scenarios:"]
    for s in SCENARIOS.values():
        tag = "seeded" if s.stochastic else "deterministic"
        lines.append(f"  {s.name:<14} {s.title} [{tag}{', figures' if s.main else ''}]")
    lines.append("controllers: " + ", ".join(DEFAULT_CONTROLLERS))
    lines.append(f"quick: {', '.join(QUICK_SCENARIOS)}; {QUICK_DURATION:g} s, 1 seed")
    return "\n".join(lines)


def scenario_markdown(name: str, cells: dict[str, tables.Cell], n_seeds: int) -> str:
    sc = SCENARIOS[name]
    seeds = (
        f"{n_seeds} seeds (mean ± sample standard deviation)" if sc.stochastic and n_seeds > 1 else "one run"
    )
    parts = [
        f"## Scenario `{name}`",
        f"{sc.title}. {seeds}.",
        "### Tracking (Table 6.1 layout)",
        tables.tracking_table(cells),
        "### Tracking, ratio to SMC (< 1: lower error than SMC)",
        tables.tracking_ratio_table(cells),
        "### Control effort (U1 about hover thrust m·g)",
        tables.effort_table(cells),
        "### Control effort, ratio to SMC",
        tables.effort_table(cells, ratios=True),
    ]
    return "\n\n".join(parts) + "\n"


def _disturbance_table(results: list[RunResult], preset: str) -> str:
    """Scenario | max |Δ_i| / k_SMC,i per channel (worst seed), from the recorded disturbance."""
    k = get_preset(preset).smc.k
    chans = ("x", "y", "z", "φ", "θ", "ψ")
    worst: dict[str, list[float]] = {}
    for r in results:
        if all(math.isfinite(v) for v in r.dist_peak):
            w = worst.setdefault(r.spec.scenario, [0.0] * 6)
            for i, v in enumerate(r.dist_peak):
                w[i] = max(w[i], v / k[i])
    if not worst:
        return "(not measured: the vehicle's disturbance is only visible in-process)"
    rows = [[sc] + [tables.fmt(v) for v in w] for sc, w in worst.items()]
    head = ["Scenario", *(f"{c}" for c in chans)]
    note = (
        f"Peak |Δ_i| of the vehicle's disturbance accelerations (lumped + wind drag) divided by SMC's fixed "
        f"gain k_i of the `{preset}` preset ({', '.join(f'{c} {v:g}' for c, v in zip(chans, k, strict=True))}"
        "); "
        "> 1: the disturbance exceeds the bound SMC's fixed gain is designed for."
    )
    return note + "\n\n" + tables._md(head, rows)


def _weights_line() -> str:
    """Which network weights were flown (file and the first 12 hex digits of its SHA-256)."""
    import hashlib

    from quadlink.control.networks import METHODS, default_weights_dir

    d = default_weights_dir()
    parts = []
    for m in METHODS:
        f = d / f"{m}.npz"
        if f.is_file():
            parts.append(f"`{m}.npz` {hashlib.sha256(f.read_bytes()).hexdigest()[:12]}")
    try:
        where = d.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        where = d
    return "Network weights (SHA-256): " + (", ".join(parts) if parts else "none found") + f" in `{where}`."


def summary_markdown(
    args: argparse.Namespace,
    command: str,
    results: list[RunResult],
    agg: dict[str, dict[str, tables.Cell]],
    missing: dict[str, str],
    figures: list[Path],
    wall: float,
) -> str:
    spec0 = results[0].spec
    seeds = max((r.spec.seed for r in results), default=0) + 1
    mode = (
        "over MAVLink (sim-vehicle --lockstep per run)" if spec0.mavlink else "in-process (gains.inprocess)"
    )
    lines = [
        f"<!-- generated by `{command}`; do not edit by hand -->",
        "# quadlink compare — results",
        f"Command: `{command}`",
        f"Generated {datetime.now(UTC):%Y-%m-%d %H:%M} UTC on {platform.machine()} "
        f"({platform.system()}, Python {platform.python_version()}), {len(results)} runs in "
        f"{wall:.0f} s wall.",
        f'Thesis trajectory (`quadlink.reference` "thesis"), {spec0.duration:g} s; `{spec0.preset}` preset; '
        f"control at {spec0.rate:g} Hz; physics RK4 at 1e-4 s; flown {mode}; controller model = Table 4.1. "
        f"Stochastic scenarios over seeds 0..{seeds - 1}, deterministic ones once. Spread = sample standard "
        "deviation over seeds (min and max in summary.csv).",
    ]
    lines.append(_weights_line())
    if missing:
        lines.append(
            "Not run (could not be built): "
            + "; ".join(f"{tables.LABELS.get(c, c)} — {why}" for c, why in missing.items())
        )
    lines += [
        "## Scenarios",
        tables._md(
            ["Scenario", "What the vehicle does", "runs per controller"],
            [[s, SCENARIOS[s].title, str(len(next(iter(c.values())).runs))] for s, c in agg.items()],
        ),
        "### Disturbance against SMC's fixed gain bound",
        _disturbance_table(results, spec0.preset),
        "## Winners per scenario",
        "Lowest score among controllers with no failed run; score = geometric mean over the four axes "
        "(tracking: "
        "IAE) or the four inputs (effort: ∫U² dt; chattering: Σ|ΔU|) of the ratio to SMC (SMC = 1).",
        tables.winners_table(agg),
        "### Tracking score (geometric mean of IAE/SMC over x, y, z, yaw)",
        tables.scores_table(agg, "tracking"),
        "### Effort score (geometric mean of ∫U²/SMC over U1..U4)",
        tables.scores_table(agg, "effort"),
        "### Chattering score (geometric mean of Σ|ΔU|/SMC over U1..U4)",
        tables.scores_table(agg, "chattering"),
    ]
    for sc in ("lumped", "nominal"):
        if sc in agg:
            lines += [
                f"## Beside the thesis: Table 6.1 ratios to SMC and ours (`{sc}`)",
                "The thesis's numbers are source data (`gains.compare_tables.THESIS_TABLE_6_1`); only "
                "ratios to SMC "
                "are comparable, the absolute values depend on the trajectory details and the simulator.",
                tables.tracking_ratio_table(agg[sc], thesis=True),
            ]
    lines += ["## Key findings", findings_markdown(agg, results)]
    lines += ["## The thesis's claims, checked here", claims_markdown(agg)]
    lines += ["## Failed runs", tables.failures_table(results)]
    lines += [
        "## Files",
        ", ".join(f"[{s}.md]({s}.md)" for s in agg) + ", [summary.csv](summary.csv), [runs.csv](runs.csv)",
    ]
    if figures:
        lines.append("Figures: " + ", ".join(f"[{f.name}](figures/{f.name})" for f in figures))
    return "\n\n".join(lines) + "\n"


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


def page_blocks(
    agg: dict[str, dict[str, tables.Cell]], summary_head: str, results: list[RunResult] | None = None
) -> dict[str, str]:
    """The generated parts of docs/results.md: command and settings, key findings, winners, thesis
    beside ours, claims."""
    blocks = {
        "command": summary_head,
        "findings": findings_markdown(agg, results or []),
        "winners": tables.winners_table(agg),
        "claims": claims_markdown(agg),
    }
    for sc in ("lumped", "nominal"):
        if sc in agg:
            blocks[f"thesis-{sc}"] = tables.tracking_ratio_table(agg[sc], thesis=True)
    return blocks


def quick_check(agg: dict[str, dict[str, tables.Cell]], scenarios: list[str], ctrls: list[str]) -> list[str]:
    """Problems that make the table incomplete or non-finite (empty list: all good)."""
    problems = []
    for sc in scenarios:
        for c in ctrls:
            cell = agg.get(sc, {}).get(c)
            if cell is None:
                problems.append(f"{sc}/{c}: no run")
                continue
            if not cell.complete:
                reasons = "; ".join(r.reason for r in cell.runs if not r.ok)
                problems.append(f"{sc}/{c}: failed ({reasons})")
                continue
            vals = [s.mean for a in cell.axes.values() for s in a.values()]
            vals += [s.mean for u in cell.inputs.values() for s in u.values()]
            if not all(math.isfinite(v) for v in vals):
                problems.append(f"{sc}/{c}: non-finite metric")
    return problems


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.list:
        print(_list())
        return 0
    try:
        specs, missing, scen_names, ctrls = plan(args)
    except UsageError as exc:
        print(f"quadlink compare: error: {exc}", file=sys.stderr)
        return 2
    for c, why in missing.items():
        print(f"quadlink compare: note: {c} not run ({why})", file=sys.stderr)
    if args.quick and missing:  # the CI check must see every controller, not quietly fewer
        print(
            f"quadlink compare: error: --quick needs all controllers; missing {sorted(missing)}",
            file=sys.stderr,
        )
        return 1
    out = Path(args.out)
    try:  # before any run: an unusable --out must not cost a whole sweep
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        print(f"quadlink compare: error: cannot write to --out {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    command = "quadlink compare" + ("" if not argv else " " + shlex.join(argv))
    if not args.quiet:
        where = f"Dask cluster {args.dask}" if args.dask else f"{args.jobs} worker processes"
        print(
            f"{len(specs)} runs ({len(scen_names)} scenarios × {len(ctrls)} controllers × seeds) on {where}",
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    try:
        with make_executor(args.jobs, args.dask) as ex:
            results = run_sweep(specs, ex, ProgressBar(len(specs), quiet=args.quiet))
    except RuntimeError as exc:
        print(f"quadlink compare: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quadlink compare: interrupted", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    agg = tables.aggregate(results)
    figures: list[Path] = []
    if not args.no_plots:
        from gains.compare_plots import plot_scenario

        for sc in scen_names:
            figures += plot_scenario(sc, [r for r in results if r.spec.scenario == sc], out / "figures")
    out.mkdir(parents=True, exist_ok=True)
    n_seeds = args.seeds or (1 if args.quick else DEFAULT_SEEDS)
    per_scenario = {sc: scenario_markdown(sc, agg[sc], n_seeds) for sc in scen_names if sc in agg}
    for sc, text in per_scenario.items():
        (out / f"{sc}.md").write_text(f"<!-- generated by `{command}`; do not edit by hand -->\n\n" + text)
    summary = summary_markdown(args, command, results, agg, missing, figures, wall)
    (out / "summary.md").write_text(summary)
    (out / "claims.md").write_text(
        f"<!-- generated by `{command}`; do not edit by hand -->\n\n" + claims_markdown(agg)
    )
    files = tables.write_csv(results, agg, out)
    if args.page:
        page = Path(args.page)
        head = (
            summary.split("## Scenarios")[0]
            .split("\n", 1)[1]
            .replace("# quadlink compare — results", "")
            .strip()
        )
        try:
            missing_blocks = update_page(page, page_blocks(agg, head, results))
        except OSError as exc:
            print(f"quadlink compare: error: cannot update {page}: {exc.strerror or exc}", file=sys.stderr)
            return 1
        for name in missing_blocks:
            print(f"quadlink compare: note: {page} has no generated:{name} block", file=sys.stderr)
    if not args.quiet:
        print(summary)
        for text in per_scenario.values():
            print(text)
        print(
            f"wrote {out}/summary.md, {len(per_scenario)} scenario tables, "
            f"{', '.join(f.name for f in files)}, "
            f"{len(figures)} figures"
        )
    if args.quick:
        problems = quick_check(agg, scen_names, ctrls)
        if problems:
            print("quadlink compare --quick: table incomplete:\n  " + "\n  ".join(problems), file=sys.stderr)
            return 1
        print(
            f"quick check: {len(scen_names)} scenarios × {len(ctrls)} controllers complete and finite",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
