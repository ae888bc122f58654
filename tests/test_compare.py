"""``quadlink compare``: statistics, fronts, variants, summary.json, both quick suites end to end,
failed runs, parameter files, Dask and MAVLink sweeps, the results page."""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from gains import compare, compare_frontsuite, compare_thesis
from gains.compare_analysis import fmt_paired, make_cells, summarize
from gains.compare_claims import CLAIMS, FAILS, HOLDS, NA, OPEN, claim_verdict
from gains.compare_fronts import Point, compare_fronts, interp_front, lowest_segments, pareto_front
from gains.compare_stats import TIE_RULE, mean_ci, paired_log_ratio, t_cdf, t_quantile
from gains.compare_variants import (
    MU_TABLE_4_3,
    Variant,
    build,
    fronts_variants,
    gain_limits,
    reference_of,
    thesis_variants,
)
from gains.scenarios import SCENARIO_NAMES, SCENARIOS, write_vehicle_file
from gains.sweep import RunResult, RunSpec, divergence, make_executor, run_one, run_sweep
from quadlink.control.api import AttitudeCommand, ControlOutput
from quadlink.control.params import get_preset
from quadlink.model import NominalModel
from quadlink.record import FlightRecord

SMC = Variant("smc", "smc", "k_scale", 1.0, "zero")
ASMC = Variant("asmc", "asmc", "zeta_scale", 1.0, "zero")

# ----------------------------------------------------------------------------------- statistics


def test_t_quantiles_match_printed_tables():
    # Student-t 97.5 % points as printed in every statistics table (e.g. Abramowitz & Stegun 26.10)
    for df, t in ((1, 12.706), (2, 4.303), (4, 2.776), (9, 2.262), (19, 2.093), (30, 2.042)):
        assert t_quantile(0.975, df) == pytest.approx(t, abs=5e-4)
    assert t_cdf(0.0, 7) == 0.5 and t_cdf(1.2, 3) + t_cdf(-1.2, 3) == pytest.approx(1.0)
    assert t_quantile(0.025, 9) == pytest.approx(-t_quantile(0.975, 9))


def test_paired_interval_by_hand():
    # d = ln(a/b) = [0.1]*5 + [0.3]*5: mean 0.2, s = 0.1*sqrt(10/9), half = t(0.975, 9)*s/sqrt(10)
    d = np.array([0.1] * 5 + [0.3] * 5)
    b = np.linspace(1.0, 2.0, 10)
    r = paired_log_ratio(b * np.exp(d), b)
    half = 2.2621571628 * 0.1 * math.sqrt(10 / 9) / math.sqrt(10)
    assert r.n == 10 and r.method == "t"
    assert (r.mean, r.lo, r.hi) == pytest.approx((0.2, 0.2 - half, 0.2 + half))
    assert r.verdict == "higher" and r.ratio == pytest.approx(math.exp(0.2))
    # three pairs d = 0.1, 0.2, 0.3: half = 4.3027*0.1/sqrt(3) = 0.2484 > 0.2 → the interval holds 0: tie
    r3 = paired_log_ratio(np.exp([0.1, 0.2, 0.3]), [1.0, 1.0, 1.0])
    assert r3.lo == pytest.approx(0.2 - 0.24841, abs=1e-5) and r3.verdict == "tie"
    low = paired_log_ratio([1.0, 2.0, 3.0, 4.0], [2.0, 4.1, 5.9, 8.0])
    assert low.verdict == "lower" and low.hi < 0


def test_tie_rules_one_pair_and_failed_pairs():
    # deterministic scenario: one exact comparison; below 1 % it is a tie, not a win
    assert paired_log_ratio([1.005], [1.0], stochastic=False).verdict == "tie"
    exact = paired_log_ratio([1.02], [1.0], stochastic=False)
    assert exact.verdict == "higher" and exact.method == "exact" and exact.lo == exact.hi
    # ten seeds all 0.1 % lower: the interval excludes 0, but below 1 % it is a tie, not a win
    tiny = paired_log_ratio(np.linspace(1.0, 2.0, 10) * 0.999, np.linspace(1.0, 2.0, 10))
    assert tiny.hi < 0 and tiny.verdict == "tie" and fmt_paired(tiny).endswith("(tie < 1 %)")
    assert paired_log_ratio(np.linspace(1.0, 2.0, 10) * 0.98, np.linspace(1.0, 2.0, 10)).verdict == "lower"
    # one seed of a stochastic scenario: no test, no verdict
    assert paired_log_ratio([1.5], [1.0]).verdict == "untested"
    # a failed run (NaN) drops its pair; nothing left → n/a
    r = paired_log_ratio([1.0, math.nan, 1.2], [1.1, 1.0, 1.3])
    assert r.n == 2
    assert paired_log_ratio([math.nan], [1.0]).verdict == "n/a"


def test_bootstrap_is_seeded_and_close_to_the_t_interval():
    rng = np.random.default_rng(3)
    d = rng.normal(0.1, 0.05, 40)
    a = mean_ci(d, "bootstrap", seed=7)
    assert a == mean_ci(d, "bootstrap", seed=7)
    t = mean_ci(d, "t")
    assert a[1] == pytest.approx(t[1], abs=0.01) and a[2] == pytest.approx(t[2], abs=0.01)
    with pytest.raises(ValueError):
        mean_ci([1.0], "t")


# ----------------------------------------------------------------------------------- fronts


def test_pareto_front_and_interpolation():
    pts = [
        Point(1, 10, "a"),
        Point(2, 5, "b"),
        Point(3, 6, "dominated"),
        Point(4, 2, "c"),
        Point(0.5, 20, "d"),
    ]
    front = pareto_front(pts + [Point(math.nan, 1), Point(-1, 1)])
    assert [p.label for p in front] == ["d", "a", "b", "c"]
    # log-log linear between (2, 5) and (4, 2): at the geometric mid cost sqrt(8), IAE sqrt(10)
    assert interp_front(front, math.sqrt(8)) == pytest.approx(math.sqrt(10))
    assert interp_front(front, 2.0) == pytest.approx(5.0)
    assert interp_front(front, 5.0) == 2.0  # above the dearest level: the best IAE reached
    assert math.isnan(interp_front(front, 0.1))  # below the cheapest level: nothing was flown that cheap


def _family(scale: float, seeds: int, noise: float, rng: np.random.Generator) -> tuple[list, dict]:
    """A synthetic family: IAE = scale * 10 / cost over costs 1..16, per-seed noise."""
    costs = [1.0, 2.0, 4.0, 8.0, 16.0]
    per = {}
    for s in range(seeds):
        eps = rng.normal(0.0, noise, len(costs))
        per[s] = pareto_front(
            [Point(c, scale * 10 / c * math.exp(e), str(c)) for c, e in zip(costs, eps, strict=True)]
        )
    mean = pareto_front([Point(c, scale * 10 / c, str(c)) for c in costs])
    return mean, per


def test_front_dominance_on_synthetic_data():
    rng = np.random.default_rng(0)
    ma, sa = _family(0.8, 10, 0.02, rng)  # A: 20 % lower IAE at every cost
    mb, sb = _family(1.0, 10, 0.02, rng)
    g = compare_fronts("a", "b", ma, mb, sa, sb)
    assert g is not None and set(g.verdicts) == {"lower"}
    assert np.allclose(g.ratio, 0.8, rtol=0.02)  # the paired estimate over the noisy seeds
    assert np.all((np.exp(g.lo) <= g.ratio) & (g.ratio <= np.exp(g.hi)))
    assert compare_frontsuite.combine(g) == "lower"
    # the same fronts within noise of each other: ties
    mc, sc = _family(1.0, 10, 0.2, rng)
    md, sd = _family(1.0, 10, 0.2, rng)
    assert "lower" not in compare_fronts("c", "d", mc, md, sc, sd).verdicts
    # compared from the larger cheapest cost up: A's front lies above a far better, dearer family's
    far = [Point(100.0, 0.01), Point(200.0, 0.005)]
    g_far = compare_fronts("a", "far", ma, far, sa, dict.fromkeys(range(10), far))
    assert g_far.cost[0] == pytest.approx(100.0) and set(g_far.verdicts) == {"higher"}
    assert compare_fronts("a", "none", ma, [], sa, {}) is None


def test_printed_ratio_is_the_paired_estimate_inside_its_interval():
    # the seed-averaged front of A lies below B's, but on every seed A's front is 20 % above B's:
    # the printed ratio is the estimate the interval is about (1.2), not the mean fronts' 0.5
    rng = np.random.default_rng(3)
    mb, sb = _family(1.0, 10, 0.02, rng)
    ma = [Point(p.cost, 0.5 * p.iae) for p in mb]
    sa = {s: [Point(p.cost, 1.2 * p.iae) for p in f] for s, f in sb.items()}
    g = compare_fronts("a", "b", ma, mb, sa, sb)
    assert np.allclose(g.ratio, 1.2) and set(g.verdicts) == {"higher"}
    assert np.all((np.exp(g.lo) <= g.ratio) & (g.ratio <= np.exp(g.hi)))
    segs = lowest_segments({"a": ma, "b": mb}, {"a": sa, "b": sb})
    assert [s.best for s in segs] == ["a"] and segs[0].verdict == "higher"  # ranked first, yet above
    assert segs[0].ci_lo <= segs[0].ratio_min <= segs[0].ratio_max <= segs[0].ci_hi
    assert segs[0].ratio_min == pytest.approx(1.2)


def test_verdicts_over_a_cost_range_say_which_way_they_go():
    from gains.compare_fronts import GridComparison, _merge_verdicts

    def overall(*vs: str) -> str:
        n = np.full(len(vs), np.nan)
        return compare_frontsuite.combine(GridComparison("a", "b", n, n, n, n, n, n, vs))

    # below at some costs and never above is not a tie (the noise scenario's online RBF)
    assert overall("lower", "lower", "tie") == "partly lower"
    assert overall("lower", "higher", "tie") == "crossing" and overall("higher", "tie") == "higher"
    assert overall("tie", "untested") == "tie" and overall("lower") == "lower"
    assert _merge_verdicts({"lower", "tie"}) == "partly lower" and _merge_verdicts({"higher"}) == "higher"
    assert _merge_verdicts({"lower", "higher", "tie"}) == "mixed"
    assert _merge_verdicts({"higher", "untested"}) == "partly higher"
    assert _merge_verdicts({"lower", "untested"}) == "partly lower"
    # a partly-lower comparison leaves a claim open, never holding
    assert claim_verdict(["lower", "partly lower"]) == OPEN


def test_crossing_fronts_and_lowest_segments():
    # A is better at low cost, B at high cost: two segments, and "A below B" is a crossing
    a = [Point(1, 10), Point(10, 5), Point(100, 4)]
    b = [Point(1, 20), Point(10, 5.5), Point(100, 1)]
    rng = np.random.default_rng(1)

    def seeds(front: list[Point]) -> dict[int, list[Point]]:
        return {s: [Point(p.cost, p.iae * math.exp(rng.normal(0, 0.01))) for p in front] for s in range(8)}

    sa, sb = seeds(a), seeds(b)
    g = compare_fronts("a", "b", a, b, sa, sb)
    assert compare_frontsuite.combine(g) == "crossing"
    # the crossings block: one row, the verdict cost by cost (below at the cheap end, above at the
    # dear end), and only the costs where A is below with A's ratio there
    entry = {**g.summary(), "verdict_overall": "crossing"}
    summary = {
        "fronts": {"sc": {"mu=zero": {"effort": {"vs_smc": {"a": entry}}, "chattering": {"vs_smc": {}}}}}
    }
    text = compare_frontsuite.crossings_table(summary)
    row = next(line for line in text.splitlines() if line.startswith("| sc |"))
    marks = row.split("`")[1]
    assert marks[0] == "L" and marks[-1] == "H" and len(marks) == len(g.cost)
    below = [r for r, v in zip(g.ratio, g.verdicts, strict=True) if v == "lower"]
    assert f"{max(below):.3g}×" in row and all(r < 1 for r in below)
    assert compare_frontsuite.crossings_table({"fronts": {}}) == "(no front below SMC's at any compared cost)"
    segs = lowest_segments({"a": a, "b": b}, {"a": sa, "b": sb})
    assert [s.best for s in segs] == ["a", "b"]
    assert (
        segs[0].verdict == "lower"
        and segs[0].lo == pytest.approx(1.0)
        and segs[-1].hi == pytest.approx(100.0)
    )


def test_claim_verdicts():
    assert claim_verdict(["lower", "lower"]) == HOLDS
    assert claim_verdict(["lower", "tie"]) == OPEN
    assert claim_verdict(["lower", "higher"]) == FAILS
    assert claim_verdict(["lower", "crossing"]) == FAILS
    assert claim_verdict(["lower", "n/a"]) == NA
    # the thesis's own Table 6.1 supports each of its IAE claims; the effort claim has no numbers
    assert [c.thesis_support() for c in CLAIMS[:-1]] == ["yes"] * (len(CLAIMS) - 1)
    assert CLAIMS[-1].thesis_support().startswith("figures only")


# ----------------------------------------------------------------------------------- variants


def _k_smc(p):
    return tuple(getattr(p, "k_smc", None) or p.smc.k)


def test_variants_take_ceilings_from_physics_not_from_smc():
    model = NominalModel()
    p = get_preset("digital")
    kmax = gain_limits(model, p, 250.0, "asmc")
    tilt = 9.81 * math.tan(math.radians(35.0))
    assert 2 * _k_smc(p)[0] < kmax[0] <= tilt + 1e-9  # far above SMC's fixed gain, within the authority
    asmc = build(ASMC, 250.0, model)
    ceilings = [law.gain.k_max for law in asmc.laws]
    assert ceilings == pytest.approx([max(k, law.gain.k_min) for k, law in zip(kmax, asmc.laws, strict=True)])
    smc1 = build(SMC, 250.0, model)
    assert [law.gain.k for law in smc1.laws] == list(_k_smc(p))  # level 1 is the preset
    smc4 = build(Variant("smc", "smc", "k_scale", 4.0, "zero"), 250.0, model)
    assert [law.gain.k for law in smc4.laws] == pytest.approx([4 * k for k in _k_smc(p)])  # the knob itself
    mu = build(Variant("asmc", "asmc", "zeta_scale", 2.0, "table4.3"), 250.0, model)
    assert [law.mu for law in mu.laws] == list(MU_TABLE_4_3)
    assert mu.laws[0].gain.zeta2 == pytest.approx(2 * asmc.laws[0].gain.zeta2)


def test_thesis_variants_fly_without_input_clamp():
    """Thesis suite: Table 4.2's SMC with the 30 rad/s filter asks for more roll torque than the
    rotors can give, and gets it (no controller clamp); the digital SMC is clamped."""
    from quadlink.control.cascade import input_limits
    from quadlink.reference import make_reference

    model = NominalModel()
    th = build(thesis_variants(("smc",), 30.0, "250Hz")[0], 250.0, model)
    assert th.phi_filter.wn == 30.0
    ref = make_reference("hover").sample(1.0)
    state = np.zeros(12)
    state[4], state[6] = ref.pos[2], 0.5  # 0.5 rad of roll error
    u2_max = input_limits(model)[1]
    assert abs(th.update(0.0, state, ref).u[1]) > 1.2 * u2_max
    assert abs(build(SMC, 250.0, model).update(0.0, state, ref).u[1]) <= u2_max + 1e-12


def test_fronts_variants_and_references():
    vs = fronts_variants(["smc", "asmc", "se3"], (0.5, 2.0), ("zero", "table4.3"))
    ids = [v.id for v in vs]
    assert "smc@k_scale=1/mu=zero" in ids  # the reference level is always flown
    assert sum(v.family == "se3" for v in vs) == 2  # no μ: flown once per level
    assert reference_of(vs[-1]).id == "smc@k_scale=1/mu=zero"
    assert (
        reference_of(Variant("asmc", "asmc", "zeta_scale", 2.0, "table4.3")).id == "smc@k_scale=1/mu=table4.3"
    )


# ----------------------------------------------------------------------------------- runs


def _result(sc: str, v: Variant, seed: int, iae: float, ok: bool = True) -> RunResult:
    axes = {a: (iae, 10 * iae, iae / 10) for a in ("x", "y", "z", "yaw")}
    inputs = {u: (2 * iae, iae, 3 * iae) for u in ("U1", "U2", "U3", "U4")}
    return RunResult(
        RunSpec(sc, v, seed, 10.0),
        ok,
        "" if ok else "crashed: impact 5 m/s",
        3.0,
        axes=axes,
        measured=axes,
        inputs=inputs,
    )


def test_failed_runs_are_listed_and_never_averaged_in():
    asmc2 = Variant("asmc", "asmc", "zeta_scale", 2.0, "zero")
    results = [_result("lumped", SMC, s, 2.0 + 0.1 * s) for s in range(4)]
    results += [_result("lumped", ASMC, s, 1.0 + 0.1 * s) for s in range(4)]
    results += [_result("lumped", asmc2, s, 0.5, ok=s != 2) for s in range(4)]
    results[-2].axes = {a: (1e9, 1e9, 1e9) for a in ("x", "y", "z", "yaw")}  # the failed run's garbage
    summary = {
        "header": {"settings": {"mu": ["zero"]}},
        "scenarios": summarize(results, compare_frontsuite.reference),
    }
    e = summary["scenarios"]["lumped"]["variants"]["asmc@zeta_scale=2/mu=zero"]
    assert e["n_runs"] == 4 and e["n_ok"] == 3 and e["failures"][0]["seed"] == 2
    assert e["per_seed"]["IAE.x"][2] is None and e["truth"]["x"]["IAE"]["max"] == 0.5
    assert e["vs_smc"]["IAE.x"]["n_pairs"] == 3
    good = summary["scenarios"]["lumped"]["variants"]["asmc@zeta_scale=1/mu=zero"]["vs_smc"]["tracking"]
    assert good["verdict"] == "lower" and good["ci95_ratio"][1] < 1
    compare_frontsuite.analyse(summary)
    fr = summary["fronts"]["lumped"]["mu=zero"]["chattering"]
    assert fr["excluded"] == {"asmc": ["asmc@zeta_scale=2/mu=zero"]}  # a failing level is no operating point
    assert [p["variant"] for p in fr["fronts"]["asmc"]] == ["asmc@zeta_scale=1/mu=zero"]


def test_divergence_detection_on_the_true_state():
    from quadlink.reference import make_reference

    ref = make_reference("hover")
    out = ControlOutput(
        np.array([10.8, 0, 0, 0]), AttitudeCommand(0.0, 0.0, 0.0, 10.8), {"gains": np.zeros(6)}
    )

    def record(bad_at: int, kind: str) -> FlightRecord:
        rec = FlightRecord()
        for i in range(50):
            st = np.zeros(12)
            st[4] = ref.sample(0.1 * i).pos[2]
            if i >= bad_at:
                if kind == "nan":
                    st[0] = np.nan
                elif kind == "far":
                    st[0] = 11.0
                else:
                    st[6] = 1.5
            measured = st.copy()
            measured[0] = 0.0  # what the controller saw looks fine: the truth decides
            rec.append(0.1 * i, measured, ref.sample(0.1 * i), out, truth=st)
        return rec

    assert divergence(record(99, "nan")) is None
    assert divergence(record(20, "nan")) == ("non-finite state or input", pytest.approx(2.0))
    assert divergence(record(30, "far"))[0].startswith("position error")
    assert divergence(record(40, "tilt"))[0].startswith("roll or pitch")


def test_a_run_that_cannot_start_is_a_failed_result():
    r = run_one(RunSpec("nominal", Variant("x", "no-such-controller"), 0, 1.0))
    assert not r.ok and "no-such-controller" in r.reason and r.outcome["status"] == "error"


def test_noise_is_not_scored_true_state_below_sigma():
    """In the noise scenario the score is the vehicle's true state: its RMSE is far below the
    telemetry noise σ (0.02 m), while the measured-state RMSE is the noise itself."""
    r = run_one(RunSpec("noise", SMC, 0, 4.0))
    assert r.ok and r.source == "truth"
    assert r.axes["z"][2] < 0.25 * 0.02 and r.measured["z"][2] == pytest.approx(0.02, rel=0.2)


# ----------------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def fronts_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fronts")
    argv = [
        "--suite",
        "fronts",
        "--quick",
        "--families",
        "smc,asmc",
        "--scenarios",
        "lumped,noise",
        "--duration",
        "3",
        "--quiet",
        "--out",
        str(out),
    ]
    return compare.main(argv), out


def test_fronts_quick_end_to_end_and_summary_schema(fronts_run):
    rc, out = fronts_run
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    h = s["header"]
    assert h["schema"] == compare.SCHEMA and h["suite"] == "fronts"
    assert len(h["git"]["commit"]) == 40 and h["versions"]["numpy"] == np.__version__
    assert (
        h["statistics"]["confidence"] == 0.95 and h["runs"] == 4 * 2 * 2
    )  # 4 variants × 2 seeds × 2 scenarios
    assert set(s["scenarios"]) == {"lumped", "noise"}
    noise = s["scenarios"]["noise"]
    assert noise["stochastic"] and noise["seeds"] == [0, 1]
    for vid, e in noise["variants"].items():
        assert e["source"] == "truth" and e["n_ok"] == e["n_runs"] == 2, vid
        for part in ("truth", "measured"):
            assert all(e[part][a]["RMSE"]["mean"] > 0 for a in ("x", "y", "z", "yaw"))
        assert all(len(v) == 2 for v in e["per_seed"].values())
        vs = e["vs_smc"]
        assert vs["reference"] == "smc@k_scale=1/mu=zero"
        assert vs["tracking"]["n_pairs"] == 2 and len(vs["tracking"]["ci95_ratio"]) == 2
    assert set(s["fronts"]["noise"]) == {"mu=zero"}  # only the flown μ choice
    assert {c["key"] for c in s["claims"]} == {c.key for c in CLAIMS}
    for f in ("summary.md", "lumped.md", "noise.md", "figures/fronts_noise_mu-zero.png"):
        assert (out / f).stat().st_size > 500, f
    text = (out / "summary.md").read_text()
    assert "RMSE x true / measured" in text and "Command: `quadlink compare --suite fronts --quick" in text


def test_render_from_a_committed_run_directory(fronts_run, tmp_path):
    _, out = fronts_run
    page = tmp_path / "results.md"
    page.write_text(
        "# intro stays\n<!-- generated:fronts-settings -->\nold\n<!-- /generated:fronts-settings -->\n"
        "discussion stays\n<!-- generated:fronts-noise -->\n<!-- /generated:fronts-noise -->\n"
    )
    before = (out / "summary.md").read_text()
    assert compare.main(["--render", str(out), "--page", str(page), "--no-plots"]) == 0
    text = page.read_text()
    assert "old" not in text and "| SMC | k_scale |" in text and "RMSE x true / measured" in text
    assert text.startswith("# intro stays") and "discussion stays" in text
    # rendering is a pure function of summary.json, but for the time of the analysis it records
    after = (out / "summary.md").read_text()
    analysed = re.compile(r"^(Analysed .*), \d{4}-\d\d-\d\d \d\d:\d\d UTC", re.M)
    assert analysed.search(before) and analysed.search(after)
    assert analysed.sub(r"\1, <date> UTC", after) == analysed.sub(r"\1, <date> UTC", before)


def _summary_of(argv: list[str], out: Path) -> dict:
    """Run ``quadlink compare ARGV --quiet --out OUT`` (it must succeed) and read its summary.json."""
    assert compare.main([*argv, "--quiet", "--out", str(out)]) == 0
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def thesis_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("thesis")
    argv = ["--suite", "thesis", "--quick", "--controllers", "smc,asmc", "--duration", "0.3", "--no-plots"]
    return _summary_of(argv, out), out


def test_render_applies_the_current_tie_rule_to_the_measured_figures(thesis_run):
    """A re-render recomputes every paired comparison from the per-seed figures: a variant 0.1 %
    below SMC on every seed (a stored verdict from an older rule says "lower") comes out a tie."""
    s = copy.deepcopy(thesis_run[0])
    s["header"]["statistics"]["tie_rule"] = "an older rule"
    sc = next(iter(s["scenarios"].values()))
    entries = sc["variants"]
    vid, e = next((k, v) for k, v in entries.items() if v["variant"]["controller"] == "asmc")
    ref = entries[e["vs_smc"]["reference"]]
    e["per_seed"]["tracking"] = [None if x is None else 0.999 * x for x in ref["per_seed"]["tracking"]]
    e["vs_smc"]["tracking"]["verdict"] = "lower"
    out = compare.reanalyse(s)
    got = out["scenarios"][next(iter(s["scenarios"]))]["variants"][vid]["vs_smc"]["tracking"]
    assert got["ratio"] == pytest.approx(0.999) and got["verdict"] == "tie"
    assert out["header"]["statistics"]["tie_rule"] == TIE_RULE


def test_the_interval_method_reaches_every_comparison(fronts_run):
    """``--ci bootstrap`` is the method of the fronts' grids and segments as well as of the paired
    comparisons with SMC: a re-analysis with the other method changes their intervals."""
    s = json.loads((fronts_run[1] / "summary.json").read_text())

    def intervals(ci: str) -> tuple[list, list, list]:
        t = copy.deepcopy(s)
        t["header"]["statistics"]["ci"] = ci
        out = compare.reanalyse(t)
        by_cost = out["fronts"]["lumped"]["mu=zero"]["chattering"]
        grid = [g["ci95_ratio"] for g in by_cost["vs_smc"].values()]
        segs = [(x["ci_lo"], x["ci_hi"]) for x in by_cost["lowest"]]
        pairs = [
            e["vs_smc"]["tracking"] for e in out["scenarios"]["lumped"]["variants"].values() if "vs_smc" in e
        ]
        return grid, segs, [(p["ci95_ratio"], p["method"]) for p in pairs]

    t_grid, t_segs, t_pairs = intervals("t")
    b_grid, b_segs, b_pairs = intervals("bootstrap")
    assert t_grid != b_grid and t_pairs != b_pairs
    assert t_segs != b_segs or all(lo is None for lo, _ in t_segs)


def test_thesis_quick_end_to_end(thesis_run):
    s, out = thesis_run
    sc = s["scenarios"][compare_thesis.SCENARIO]
    assert set(sc["variants"]) == {"smc/T=1e-4s", "asmc/T=1e-4s", "smc/250Hz", "asmc/250Hz"}
    assert sc["variants"]["asmc/250Hz"]["variant"]["law"] == "thesis"
    assert sc["disturbance_peak"][3] < compare_thesis.ETA
    assert all(set(c["timings"]) == {"T=1e-4s", "250Hz"} for c in s["claims"])
    md = (out / "summary.md").read_text()
    assert "thesis IAE/SMC" in md and "below Table 4.3's η" in md


def test_spread_among_the_adaptive_controllers(thesis_run):
    """The thesis-spread block prints the largest per-seed difference between adaptive controllers."""
    s = copy.deepcopy(thesis_run[0])
    var = s["scenarios"][compare_thesis.SCENARIO]["variants"]
    twin = copy.deepcopy(var["asmc/250Hz"])
    twin["variant"]["controller"] = "abpsmc"
    twin["per_seed"]["IAE.x"] = [1.005 * x for x in twin["per_seed"]["IAE.x"]]
    var["abpsmc/250Hz"] = twin
    rows = compare_thesis.adaptive_spread(s).splitlines()
    row_250 = next(r for r in rows if r.startswith("| 250Hz"))
    cells = [c.strip() for c in row_250.strip("|").split("|")]
    assert cells[1] == "ASMC, ABPSMC" and cells[2] == "0.5 %" and cells[3] == "0 %"
    row_t = next(r for r in rows if r.startswith("| T=1e-4s"))
    assert row_t.count("—") == len(compare_thesis.SPREAD_KEYS)  # one adaptive controller: no pair


def test_quick_fails_when_a_controller_cannot_be_built(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("QUADLINK_WEIGHTS_DIR", str(tmp_path / "no-weights"))  # the networks cannot load
    rc = compare.main(["--suite", "thesis", "--quick", "--quiet", "--out", str(tmp_path)])
    assert rc == 1 and "--quick needs every controller" in capsys.readouterr().err


def test_dry_run_prints_the_plan_and_a_measured_estimate(capsys, tmp_path):
    argv = [
        "--suite",
        "fronts",
        "--families",
        "smc",
        "--scenarios",
        "lumped",
        "--seeds",
        "3",
        "--levels",
        "1,2",
        "--mu",
        "zero",
        "--dry-run",
        "--out",
        str(tmp_path / "never"),
    ]
    assert compare.main(argv) == 0
    err = capsys.readouterr().err
    assert "plan: suite fronts, 6 runs" in err and "estimate" in err and "wall on 2 workers" in err
    assert not (tmp_path / "never").exists()


def test_estimate_arithmetic():
    specs = [RunSpec("lumped", SMC, s, 100.0, 250.0) for s in range(4)]
    est = compare.estimate(specs, {("smc", 250.0): 1e-4}, 2)
    assert est["core_s"] == pytest.approx(4 * 25_000 * 1e-4) and est["wall_s"] == pytest.approx(5.0)


@pytest.mark.parametrize(
    "argv, text",
    [
        (["--scenarios", "nominal,moon"], "unknown scenario(s) moon"),
        (["--families", "smc,pid"], "unknown family 'pid'"),
        (["--suite", "thesis", "--controllers", "smc,pid"], "not in the thesis suite"),
        (["--suite", "thesis", "--scenarios", "nominal"], "belong to --suite fronts"),
        (["--mu", "half"], "--mu: unknown half"),
        (["--params", "/no/such/file.toml"], "--params /no/such/file.toml"),
    ],
)
def test_bad_options_give_one_line_errors(argv, text, capsys, tmp_path):
    assert compare.main([*argv, "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and len(err.splitlines()) == 1


def test_render_of_a_missing_directory_is_a_one_line_error(tmp_path, capsys):
    assert compare.main(["--render", str(tmp_path / "none")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_scenarios_stable_names_and_list(capsys):
    assert SCENARIO_NAMES == (
        "nominal",
        "lumped",
        "wind-2",
        "wind-5",
        "wind-8",
        "mass+30",
        "inertia+20",
        "inertia-20",
        "noise",
        "beyond-bound",
    )
    assert compare.main(["--list"]) == 0
    text = capsys.readouterr().out
    assert all(n in text for n in SCENARIO_NAMES) and "zeta_scale" in text
    assert SCENARIOS["nominal"].seeds(5) == [0] and SCENARIOS["lumped"].seeds(3) == [0, 1, 2]


def test_vehicle_file_is_the_in_process_vehicle(tmp_path):
    """--mavlink flies exactly the in-process scenario: its TOML reads back to the same dataclasses."""
    from sim_vehicle.params import load_vehicle_file

    for name in ("mass+30", "wind-5", "noise", "beyond-bound", "thesis-lumped"):
        sc = SCENARIOS[name]
        vp, cfg = load_vehicle_file(write_vehicle_file(sc, 2, tmp_path / f"{name}.toml"))
        assert vp == sc.vehicle_params()
        assert cfg.seed == 2 and cfg.sensor_noise == sc.sensor_noise
        for k, v in sc.sim.items():
            assert getattr(cfg, k) == v


def test_dask_executor_gives_the_same_numbers_as_processes():
    """The sweep through a local Dask cluster (``distributed.Client(address).get_executor()``) and
    through the default process pool: identical results (the runs are deterministic)."""
    from distributed import LocalCluster

    specs = [RunSpec("lumped", SMC, 1, 2.0), RunSpec("noise", ASMC, 0, 2.0)]
    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster,
        make_executor(dask_address=cluster.scheduler_address) as ex,
    ):
        via_dask = run_sweep(specs, ex, quiet=True)
    with make_executor(jobs=2) as ex:
        via_pool = run_sweep(specs, ex, quiet=True)
    for a, b in zip(via_dask, via_pool, strict=True):
        assert a.ok and b.ok and a.spec == b.spec
        assert a.axes == b.axes and a.inputs == b.inputs and a.measured == b.measured


def test_dask_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("gains.sweep.DASK_CONNECT_TIMEOUT", "1s")
    argv = [
        "--dask",
        "tcp://127.0.0.1:1",
        "--scenarios",
        "nominal",
        "--families",
        "smc",
        "--levels",
        "1",
        "--mu",
        "zero",
        "--duration",
        "1",
        "--quick",
        "--quiet",
        "--out",
        str(tmp_path),
    ]
    assert compare.main(argv) == 2
    assert "cannot connect to the Dask scheduler" in capsys.readouterr().err


def test_mavlink_run_matches_in_process():
    """``--mavlink``: a real sim-vehicle --lockstep child per run; undisturbed, the lockstep flight
    gives the in-process numbers (telemetry is float32 on the wire, hence the tolerance)."""
    v = Variant("smc", "smc")
    spec = RunSpec("nominal", v, 0, 6.0)
    over_mav = run_one(RunSpec("nominal", v, 0, 6.0, mavlink=True))
    local = run_one(spec)
    assert over_mav.ok and local.ok, (over_mav.reason, local.reason)
    for axis in ("z", "yaw"):
        assert over_mav.axes[axis][0] == pytest.approx(local.axes[axis][0], rel=0.05, abs=1e-6)
    assert over_mav.inputs["U1"][1] == pytest.approx(local.inputs["U1"][1], rel=0.05)
    assert all(math.isnan(v) for v in over_mav.dist_peak)  # not visible over the wire


DROPPER = '''
import numpy as np
from quadlink.control.api import ControlOutput

class Dropper:
    """Climbs at 1.15 x hover thrust, then cuts the motors at t = 1.2 s: a crash on touchdown."""
    name = "dropper"
    outputs = frozenset({"actuator"})
    def __init__(self, model, params):
        self.u1 = 1.15 * model.hover_thrust
    def reset(self):
        pass
    def update(self, t, state, ref):
        return ControlOutput(np.array([self.u1 if t < 1.2 else 0.0, 0.0, 0.0, 0.0]), None, {})

def dropper(model, params, **kw):
    return Dropper(model, params)
'''


def test_a_crashed_mavlink_run_is_a_failure_not_data(tmp_path, monkeypatch, request):
    """``--mavlink`` end to end: a controller (a plug-in, found through real distribution metadata)
    that drops the vehicle from about a metre; the lockstep sim-vehicle child reports the crash over
    MAVLink, the flight's outcome says so, and the run is a failure: never averaged in."""
    site = tmp_path / "site"
    info = site / "qldrop-0.1.dist-info"
    info.mkdir(parents=True)
    (site / "qldrop.py").write_text(DROPPER)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: qldrop\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[quadlink.controllers]\ndropper = qldrop:dropper\n")
    monkeypatch.syspath_prepend(str(site))
    request.addfinalizer(lambda: sys.modules.pop("qldrop", None))  # the plug-in's module goes too
    r = run_one(RunSpec("nominal", Variant("dropper", "dropper"), 0, 6.0, mavlink=True))
    assert not r.ok and r.outcome["status"] == "failed", (r.outcome, r.reason)
    assert "vehicle reported: Crash: impact" in r.reason  # the vehicle's own verdict, over MAVLink
    summary = summarize([r, _result("nominal", SMC, 0, 1.0)], compare_frontsuite.reference)
    e = summary["nominal"]["variants"][r.spec.variant.id]
    assert e["n_runs"] == 1 and e["n_ok"] == 0 and "Crash: impact" in e["failures"][0]["reason"]
    assert e["per_seed"]["IAE.x"] == [None]  # its numbers are not data


def test_cells_group_by_scenario_and_variant():
    cells = make_cells(
        [_result("lumped", SMC, 0, 1.0), _result("lumped", SMC, 1, 2.0), _result("nominal", SMC, 0, 1.0)]
    )
    assert set(cells) == {"lumped", "nominal"} and cells["lumped"][SMC.id].seeds == [0, 1]


def test_results_page_has_a_marker_for_every_generated_block(fronts_run):
    """docs/results.md is rendered from the committed runs: each block a suite renders (full μ views
    included) and the cross-suite claims block has its marker on the page."""
    _, out = fronts_run
    s = json.loads((out / "summary.json").read_text())
    s["header"]["settings"]["mu"] = ["zero", "table4.3"]  # the full run's views
    compare_frontsuite.analyse(s)
    names = set(compare.render_blocks(s)) | {"claims-both"}
    names |= {f"thesis-{b}" for b in ("command", "conditions", "claims", "failures")}
    names |= {f"thesis-{k}-{tag}" for k in ("table", "effort") for tag, _, _ in compare_thesis.THESIS_TIMINGS}
    page = (Path(__file__).resolve().parents[1] / "docs" / "results.md").read_text()
    missing = [n for n in sorted(names) if f"<!-- generated:{n} -->" not in page]
    assert not missing


def test_params_file_round_trip(tmp_path, capsys):
    """``--params FILE``: a parameter file is a variant of its own; it is flown with its values and
    summary.json names it; a bad file is a one-line error naming the key, before any flight."""
    p = get_preset("digital").with_values({"smc.k": (3.0, 3.0, 10.0, 50.0, 50.0, 20.0)})
    f = tmp_path / "stiff.toml"
    f.write_text(p.to_toml())
    out = tmp_path / "out"
    argv = ["--families", "smc", "--levels", "1", "--mu", "zero", "--scenarios", "lumped", "--seeds", "2"]
    argv += ["--duration", "2", "--params", str(f), "--no-plots"]
    s = _summary_of(argv, out)
    var = s["scenarios"]["lumped"]["variants"]
    e = var["smc[stiff]"]
    assert e["variant"]["params_name"] == "stiff" and e["n_ok"] == 2
    assert e["vs_smc"]["reference"] == "smc@k_scale=1/mu=zero"
    assert (
        build(Variant("smc", "smc", params_text=f.read_text(), params_name="stiff"), 250.0).laws[0].gain.k
        == 3.0
    )
    assert s["header"]["settings"]["params"] == ["stiff"]
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "digital"\n[smc]\nkk = [1, 2, 3, 4, 5, 6]\n')
    capsys.readouterr()
    rc = compare.main([*argv, "--params", str(bad), "--quiet", "--out", str(tmp_path / "never")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "kk" in err and len(err.splitlines()) == 1


def test_truth_log_is_matched_by_vehicle_time(tmp_path):
    """Over MAVLink the score is the vehicle's truth log: each record step gets the true state of its
    telemetry millisecond (last boot); a log without a row for some step leaves the truth unknown."""
    from gains.sweep import attach_truth
    from quadlink.reference import make_reference

    ref = make_reference("hover")
    out = ControlOutput(np.array([10.8, 0, 0, 0]), None, {})
    rec = FlightRecord({"t0": 12.0})
    for k in range(5):
        rec.append(0.004 * k, np.zeros(12), ref.sample(0.004 * k), out)
    ms = np.array([5, 12000, 12004, 12008, 12012, 12016, 12020])
    boot = np.array([0, 1, 1, 1, 1, 1, 1])
    state = np.arange(7 * 12, dtype=float).reshape(7, 12)
    np.savez(tmp_path / "truth.npz", boot=boot, time_boot_ms=ms, t=ms / 1000.0, state=state)
    assert attach_truth(rec, tmp_path / "truth.npz") and rec.has_truth()
    assert rec.truth[:, 0].tolist() == [12.0, 24.0, 36.0, 48.0, 60.0]  # rows 1..5: the flight's boot
    np.savez(tmp_path / "short.npz", boot=boot[:4], time_boot_ms=ms[:4], t=ms[:4] / 1000.0, state=state[:4])
    rec2 = FlightRecord({"t0": 12.0})
    for k in range(5):
        rec2.append(0.004 * k, np.zeros(12), ref.sample(0.004 * k), out)
    assert not attach_truth(rec2, tmp_path / "short.npz") and not rec2.has_truth()
    assert not attach_truth(rec2, tmp_path / "missing.npz")


def test_render_of_both_suites_says_where_each_claim_holds(thesis_run, fronts_run, tmp_path):
    page = tmp_path / "results.md"
    page.write_text("<!-- generated:claims-both -->\n<!-- /generated:claims-both -->\n")
    assert (
        compare.main(["--render", str(thesis_run[1]), str(fronts_run[1]), "--page", str(page), "--no-plots"])
        == 0
    )
    text = page.read_text()
    assert (
        "| Thesis claim | Table 6.1 supports it | thesis conditions | fair comparison (fronts) | holds in |"
        in text
    )
    assert text.count("\n| ") == 1 + len(CLAIMS)  # the header and one row per claim
    assert "| not checkable |" in text  # the networks were not flown: nothing is said about their claims
    # the cross-suite block reads the claims as this render analyses them, not as the files on disk
    # last stored them: a summary whose stored claims are gone renders the same block
    stale = tmp_path / "fronts"
    shutil.copytree(fronts_run[1], stale)
    s = json.loads((stale / "summary.json").read_text())
    s["claims"] = []
    (stale / "summary.json").write_text(json.dumps(s))
    page.write_text("<!-- generated:claims-both -->\n<!-- /generated:claims-both -->\n")
    assert compare.main(["--render", str(thesis_run[1]), str(stale), "--page", str(page), "--no-plots"]) == 0
    assert page.read_text() == text


def test_the_header_says_when_the_networks_flown_are_not_the_shipped_ones():
    """After a retrain a re-render must not pass the old networks' figures off as the shipped ones'."""
    from gains.compare_variants import weights_file

    f = weights_file("digital", "lm")
    assert f is not None
    sha = hashlib.sha256(f.read_bytes()).hexdigest()[:12]
    header = {"weights_sha256": {"digital/lm.npz": sha}}
    assert compare._stale_text(header) == []  # flown with the shipped file
    header["weights_sha256"]["digital/lm.npz"] = "0123456789ab"
    (line,) = compare._stale_text(header)
    assert line.startswith("**Stale:**") and f"`digital/lm.npz` now {sha}" in line


def _without_wall(obj):
    """A summary without its wall-time statistics (the only figures two invocations may differ in)."""
    if isinstance(obj, dict):
        return {k: _without_wall(v) for k, v in obj.items() if k != "wall_s"}
    return [_without_wall(v) for v in obj] if isinstance(obj, list) else obj


def test_an_interrupted_sweep_resumes_from_its_kept_runs(tmp_path, capsys):
    """Each finished run is kept in DIR/runs as it arrives; --resume flies only the missing ones and
    gives the same numbers; without --resume the kept runs are never reused."""
    out = tmp_path / "out"
    argv = ["--suite", "fronts", "--families", "smc", "--scenarios", "lumped", "--levels", "1,2",
            "--mu", "zero", "--seeds", "2", "--duration", "1", "--no-plots", "--quiet", "--jobs", "1",
            "--out", str(out)]  # fmt: skip
    assert compare.main(argv) == 0
    first = json.loads((out / "summary.json").read_text())
    kept = sorted((out / "runs").glob("*.pkl"))
    assert len(kept) == first["header"]["runs"] == 4 and (out / "runs" / ".gitignore").read_text() == "*\n"
    kept[0].unlink()  # as if the sweep had been interrupted before this run finished
    capsys.readouterr()
    assert compare.main([*argv, "--resume"]) == 0
    err = capsys.readouterr().err
    assert "resuming: 3 of 4 runs" in err and "plan: suite fronts, 1 runs" in err
    again = json.loads((out / "summary.json").read_text())
    assert again["header"]["resumed"]["runs"] == 3
    cpu = again["header"]["machine"]["cpu"]  # each kept run says which host CPU flew it
    assert again["header"]["resumed"]["by_cpu"] == {
        cpu: 3
    } and f"per host CPU: {cpu} 3" in compare.header_text(again)
    assert _without_wall(again["scenarios"]) == _without_wall(first["scenarios"])
    assert "Resumed: 3 of the 4 runs" in compare.header_text(again)
    capsys.readouterr()
    assert compare.main(argv) == 2  # kept runs are never deleted or reused without being asked
    assert "holds 4 finished runs" in capsys.readouterr().err and len(list((out / "runs").glob("*.pkl"))) == 4


def test_the_run_cache_reuses_only_what_it_can_trust(tmp_path):
    from gains.sweep import RunCache, RunResult

    spec = RunSpec("lumped", SMC, 0, 1.0)
    cache = RunCache(tmp_path, "abc", {"digital/lm.npz": "111"}, cpu="Some CPU")
    cache.store(RunResult(spec, True, outcome={"status": "complete"}))
    assert cache.load(spec)[1:] == ("abc", "Some CPU")
    retrained = RunCache(tmp_path, weights={"digital/lm.npz": "222"})
    assert retrained.load(spec)[0].ok  # SMC flies no network: retraining does not touch its runs
    nn = RunSpec("lumped", Variant("almsmc", "almsmc", weights="digital"), 0, 1.0)
    cache.store(RunResult(nn, True, outcome={"status": "complete"}))
    assert cache.load(nn) is not None and retrained.load(nn) is None  # its network was retrained
    RunCache(tmp_path, "abc").store(RunResult(nn, True, outcome={"status": "complete"}))
    assert cache.load(nn) is None  # an entry that does not say which network flew is not trusted
    (tmp_path / (RunCache.key(spec) + RunCache.SUFFIX)).write_bytes(b"\x80\x09garbage")
    assert cache.load(spec) is None  # unreadable: flown again, no traceback
    other = RunSpec("lumped", SMC, 1, 1.0)
    cache.store(RunResult(other, False, "OSError: port in use", outcome={"status": "error"}))
    assert cache.load(other) is None  # a run that raised is flown again
    cache.store(RunResult(other, False, "crashed", outcome={"status": "crashed"}))
    assert cache.load(other)[0].reason == "crashed"  # a failed flight is a result
