"""``quadlink compare``: the quick CI run end to end, tables, failures, scenarios, Dask and MAVLink sweeps."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from gains import compare, compare_tables
from gains.compare_report import claim_results
from gains.scenarios import QUICK_SCENARIOS, SCENARIO_NAMES, SCENARIOS, write_vehicle_file
from gains.sweep import RunResult, RunSpec, divergence, make_executor, run_one, run_sweep
from quadlink.control.api import AttitudeCommand, ControlOutput
from quadlink.control.params import get_preset
from quadlink.record import FlightRecord
from sim_vehicle.params import load_vehicle_file

WEIGHTS = Path(__file__).resolve().parents[1] / "gains" / "weights"
ALL_WEIGHTS = all((WEIGHTS / f"{m}.npz").is_file() for m in ("bp", "lm", "rbf"))


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One real ``quadlink compare --quick`` (the CI command) into a temporary directory."""
    out = tmp_path_factory.mktemp("compare_quick")
    rc = compare.main(["--quick", "--quiet", "--out", str(out)])
    return rc, out


def test_quick_run_exits_zero_and_writes_every_file(quick):
    rc, out = quick
    assert rc == 0
    for name in ("summary.md", "claims.md", "summary.csv", "runs.csv", *(f"{s}.md" for s in QUICK_SCENARIOS)):
        assert (out / name).stat().st_size > 0, name
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    for sc in QUICK_SCENARIOS:
        if SCENARIOS[sc].main:
            for kind in ("tracking", "errors", "inputs", "path3d", "gains"):
                assert f"{sc}_{kind}.png" in figs
    assert all((out / "figures" / f).stat().st_size > 5000 for f in figs)  # not an empty canvas


def test_quick_tables_are_complete_and_finite(quick):
    _, out = quick
    rows = list(csv.DictReader((out / "summary.csv").open()))
    ctrls = {r["controller"] for r in rows}
    assert {"smc", "asmc"} <= ctrls
    assert ALL_WEIGHTS, "the network weights ship with the repo"
    assert ctrls == set(compare.DEFAULT_CONTROLLERS)  # every one of the six controllers is in the table
    assert {r["scenario"] for r in rows} == set(QUICK_SCENARIOS)
    per_cell = 4 * 3 + 4 * 3  # (x, y, z, yaw) × (IAE, ITAE, RMSE) + (U1..U4) × 3 effort metrics
    assert len(rows) == len(QUICK_SCENARIOS) * len(ctrls) * per_cell
    for r in rows:
        assert math.isfinite(float(r["mean"])) and float(r["mean"]) >= 0, r
        assert r["n_failed"] == "0"
    md = (out / "lumped.md").read_text()
    assert "| Axis | Controller | IAE | ITAE | RMSE |" in md  # Table 6.1's layout
    for c in ctrls:
        assert compare_tables.LABELS[c] in md
    summary = (out / "summary.md").read_text()
    assert "quadlink compare --quick" in summary  # names the command that made it
    assert "thesis IAE/SMC" in summary and "Winners per scenario" in summary


def test_quick_beyond_bound_really_exceeds_smc_gain(quick):
    """The ``beyond-bound`` scenario is checked on flown data: max |Δ_i| > k_SMC,i on some channel."""
    _, out = quick
    k = get_preset("digital").smc.k
    chans = ("x", "y", "z", "phi", "theta", "psi")
    peaks = {
        (r["scenario"], r["channel"]): float(r["value"])
        for r in csv.DictReader((out / "runs.csv").open())
        if r["metric"] == "dist_peak"
    }
    assert max(peaks[("beyond-bound", c)] / k[i] for i, c in enumerate(chans)) > 1.0
    assert max(peaks[("lumped", c)] / k[i] for i, c in enumerate(chans)) < 1.0
    assert all(peaks[("nominal", c)] == 0.0 for c in chans)


def _result(sc: str, ctrl: str, seed: int, iae: float, ok: bool = True) -> RunResult:
    spec = RunSpec(sc, ctrl, seed, 10.0)
    axes = {a: (iae, 10 * iae, iae / 10) for a in ("x", "y", "z", "yaw")}
    inputs = {u: (iae, iae, iae) for u in ("U1", "U2", "U3", "U4")}
    return RunResult(spec, ok, "" if ok else "position error above 10 m", 3.0, axes, inputs)


def test_aggregation_mean_std_ratio_and_failures_marked():
    results = [
        _result("lumped", "smc", 0, 2.0),
        _result("lumped", "smc", 1, 4.0),
        _result("lumped", "asmc", 0, 1.0),
        _result("lumped", "asmc", 1, 1.0),
        _result("lumped", "abpsmc", 0, 0.5),
        _result("lumped", "abpsmc", 1, 99.0, ok=False),
    ]
    agg = compare_tables.aggregate(results)
    smc = agg["lumped"]["smc"].axes["x"]["IAE"]
    assert smc.mean == 3.0 and smc.std == pytest.approx(math.sqrt(2.0)) and (smc.lo, smc.hi) == (2.0, 4.0)
    cells = agg["lumped"]
    assert cells["abpsmc"].n_failed == 1 and cells["abpsmc"].axes["x"]["IAE"].n == 1
    # the failed controller is marked in the tables and cannot win, although its one finished seed is best
    assert "ABPSMC (1/2 failed)" in compare_tables.tracking_table(cells)
    assert compare_tables.winners(cells)["tracking"] == "asmc"
    assert compare_tables.scores(cells)["asmc"]["tracking"] == pytest.approx(1.0 / 3.0)
    assert "| X | SMC | 1 | 1 | 1 |" in compare_tables.tracking_ratio_table(cells)
    problems = compare.quick_check(agg, ["lumped"], ["smc", "asmc", "abpsmc", "almsmc"])
    assert any("abpsmc" in p and "failed" in p for p in problems)
    assert any("almsmc: no run" in p for p in problems)
    assert "position error above 10 m" in compare_tables.failures_table(results)


def test_thesis_ratios_come_from_table_6_1():
    r = compare_tables.thesis_ratios()
    assert r["x"]["abpsmc"][0] == pytest.approx(1.5166 / 4.6284)
    assert r["yaw"]["smc"] == (1.0, 1.0, 1.0)
    # the thesis's own table supports each of its IAE claims (the effort claim has no numbers)
    rows = claim_results({})
    assert [row[2] for row in rows[:-1]] == ["yes"] * (len(rows) - 1)
    assert rows[-1][2].startswith("figures only")


def test_divergence_detection():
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
            rec.append(0.1 * i, st, ref.sample(0.1 * i), out)
        return rec

    assert divergence(record(99, "nan")) is None
    assert divergence(record(20, "nan")) == ("non-finite state or input", pytest.approx(2.0))
    assert divergence(record(30, "far"))[0].startswith("position error")
    assert divergence(record(40, "tilt"))[0].startswith("roll or pitch")


def test_a_crashing_run_is_a_failed_result_not_a_crash():
    r = run_one(RunSpec("nominal", "no-such-controller", 0, 1.0))
    assert not r.ok and "no-such-controller" in r.reason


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
    assert all(n in text for n in SCENARIO_NAMES)
    assert SCENARIOS["nominal"].seeds(5) == [0] and SCENARIOS["lumped"].seeds(3) == [0, 1, 2]


def test_vehicle_file_is_the_in_process_vehicle(tmp_path):
    """--mavlink flies exactly the in-process scenario: its TOML reads back to the same dataclasses."""
    for name in ("mass+30", "wind-5", "noise", "beyond-bound"):
        sc = SCENARIOS[name]
        vp, cfg = load_vehicle_file(write_vehicle_file(sc, 2, tmp_path / f"{name}.toml"))
        assert vp == sc.vehicle_params()
        assert cfg.seed == 2 and cfg.sensor_noise == sc.sensor_noise
        for k, v in sc.sim.items():
            assert getattr(cfg, k) == v


@pytest.mark.parametrize(
    "argv, text",
    [
        (["--scenarios", "nominal,moon"], "unknown scenario(s) moon"),
        (["--controllers", "smc,pid"], "unknown controller 'pid'"),
        (["--rate", "333"], "whole multiple"),
    ],
)
def test_bad_options_give_one_line_errors(argv, text, capsys, tmp_path):
    assert compare.main([*argv, "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and len(err.splitlines()) == 1


def test_dask_executor_gives_the_same_numbers_as_processes():
    """The sweep through a local Dask cluster (``distributed.Client(address).get_executor()``) and
    through the default process pool: identical results (the runs are deterministic)."""
    from distributed import LocalCluster

    specs = [RunSpec("lumped", "smc", 1, 3.0), RunSpec("noise", "asmc", 0, 3.0)]
    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster,
        make_executor(dask_address=cluster.scheduler_address) as ex,
    ):
        via_dask = run_sweep(specs, ex)
    with make_executor(jobs=2) as ex:
        via_pool = run_sweep(specs, ex)
    for a, b in zip(via_dask, via_pool, strict=True):
        assert a.ok and b.ok and a.spec == b.spec
        assert a.axes == b.axes and a.inputs == b.inputs


def test_dask_cli_on_a_local_cluster(tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        rc = compare.main(
            [
                "--dask",
                cluster.scheduler_address,
                "--scenarios",
                "lumped",
                "--controllers",
                "smc",
                "--duration",
                "2",
                "--seeds",
                "2",
                "--no-plots",
                "--quiet",
                "--out",
                str(tmp_path),
            ]
        )
    assert rc == 0
    runs = {(r["seed"], r["mode"]) for r in csv.DictReader((tmp_path / "runs.csv").open())}
    assert runs == {("0", "in-process"), ("1", "in-process")}


def test_dask_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("gains.sweep.DASK_CONNECT_TIMEOUT", "1s")
    rc = compare.main(
        [
            "--dask",
            "tcp://127.0.0.1:1",
            "--scenarios",
            "nominal",
            "--controllers",
            "smc",
            "--duration",
            "1",
            "--quiet",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 2
    assert "cannot connect to the Dask scheduler" in capsys.readouterr().err


def test_mavlink_run_matches_in_process(tmp_path):
    """``--mavlink``: a real sim-vehicle --lockstep child per run; undisturbed, the lockstep flight
    gives the in-process numbers (telemetry is float32 on the wire, hence the tolerance)."""
    spec = RunSpec("nominal", "smc", 0, 6.0)
    over_mav = run_one(RunSpec(**{**spec.__dict__, "mavlink": True}))
    local = run_one(spec)
    assert over_mav.ok and local.ok, (over_mav.reason, local.reason)
    for axis in ("z", "yaw"):
        assert over_mav.axes[axis][0] == pytest.approx(local.axes[axis][0], rel=0.05, abs=1e-6)
    assert over_mav.inputs["U1"][1] == pytest.approx(local.inputs["U1"][1], rel=0.05)
    assert all(math.isnan(v) for v in over_mav.dist_peak)  # not visible over the wire


def test_results_page_blocks_are_regenerated_text_outside_kept(tmp_path):
    page = tmp_path / "results.md"
    page.write_text(
        "# hand-written intro\n<!-- generated:winners -->\nold\n<!-- /generated:winners -->\n"
        "discussion stays\n<!-- generated:claims -->\n<!-- /generated:claims -->\n"
    )
    agg = compare_tables.aggregate([_result("lumped", "smc", 0, 2.0), _result("lumped", "asmc", 0, 1.0)])
    missing = compare.update_page(page, compare.page_blocks(agg, "Command: `x`"))
    text = page.read_text()
    assert "old" not in text and "| lumped | ASMC (0.5) |" in text
    assert text.startswith("# hand-written intro") and "discussion stays" in text
    assert "Thesis claim" in text
    assert set(missing) == {"command", "findings", "thesis-lumped"}
