"""``quadlink bench``: the tlog analysis on known messages, the raw floor, and a real quick run."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from gains import bench  # noqa: E402
from quadlink.link import TlogWriter  # noqa: E402


def _messages(rtt_s: float, period_s: float, n: int) -> list[tuple[float, object]]:
    """A scripted lockstep exchange: setpoint at k·period, telemetry rtt later (3 messages)."""
    comp = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for k in range(n):
        t = 100.0 + k * period_s
        thrust = 0.0 if k < 5 else 0.5  # the first five are idle (on the ground): not flight cycles
        sp = comp.set_actuator_control_target_encode(k, 0, 1, 1, [0, 0, 0, thrust, 0, 0, 0, 0])
        sp.pack(comp)
        out.append((t, sp))
        ms = 4 * (k + 1)
        for j, m in enumerate(
            (
                veh.attitude_encode(ms, 0, 0, 0, 0, 0, 0),
                veh.attitude_quaternion_encode(ms, 1, 0, 0, 0, 0, 0, 0, [0, 0, 0, 0]),
                veh.local_position_ned_encode(ms, 0, 0, 0, 0, 0, 0),
            )
        ):
            m.pack(veh)
            out.append((t + rtt_s + j * 1e-5, m))
    return out


def test_loop_stats_on_a_known_exchange():
    s = bench.loop_stats(_messages(rtt_s=300e-6, period_s=1e-3, n=105))
    assert s["cycles"] == 100  # idle setpoints excluded
    assert s["cycles_per_s"] == pytest.approx(1000.0, rel=1e-6)
    # fresh observation = ATTITUDE and LOCAL_POSITION_NED both newer: complete at the third message
    assert s["rtt_us"]["p50"] == pytest.approx(320.0, abs=0.5)
    assert s["rtt_samples"] == 100


def test_read_tlog_round_trip(tmp_path):
    msgs = _messages(200e-6, 2e-3, 20)
    w = TlogWriter(tmp_path / "f.tlog")
    w.write(msgs[0][1].get_msgbuf())
    w.close()
    back = bench.read_tlog(tmp_path / "f.tlog")
    assert len(back) == 1 and back[0][1].get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    with pytest.raises(RuntimeError, match="flight setpoints"):
        bench.loop_stats(back)


def test_raw_floor_is_measured():
    r = bench.raw_pack_parse(200)
    assert r["cycles_per_s"] > 100 and 0 < r["cycle_us"]["p50"] <= r["cycle_us"]["p99"]


def test_udp_ping_pong_floor_is_measured_between_two_processes():
    r = bench.udp_ping_pong(200)
    assert r["cycles"] == 200 and r["cycles_per_s"] > 10


def test_batched_nets_baseline_computes_what_the_six_gains_compute():
    from quadlink.control.networks import load_gains

    e = np.array([0.05, -0.2, 0.01, 0.3, -0.05, 0.1])
    ed = np.array([-0.1, 0.4, 0.0, -2.0, 0.5, 0.02])
    ks = bench.batched_bp(e, ed)()
    ref = [g.update(0.0, 0.004, a, b, 0.0, 1.0) for g, a, b in zip(load_gains("bp"), e, ed, strict=True)]
    assert ks == pytest.approx(ref, rel=1e-12, abs=1e-12)


def test_lm_anchor_jacobian_is_the_true_jacobian():
    """The anchor times a real LM epoch: its closed-form Jacobian equals finite differences."""
    rng = np.random.default_rng(0)
    X, y = rng.uniform(-1, 1, (50, 2)), rng.normal(size=50)
    H = 4
    W0, b0, W1, b1 = rng.normal(size=(H, 2)), rng.normal(size=H), rng.normal(size=H), 0.3
    theta = np.concatenate([W0.ravel(), b0, W1, [b1]])

    def out(th: np.ndarray) -> np.ndarray:
        w0, bb0 = th[: 2 * H].reshape(H, 2), th[2 * H : 3 * H]
        return np.tanh(X @ w0.T + bb0) @ th[3 * H : 4 * H] + th[-1]

    num = np.stack([(out(theta + d) - out(theta - d)) / 2e-6 for d in np.eye(theta.size) * 1e-6], axis=1)
    assert bench.lm_jacobian(X, W0, b0, W1) == pytest.approx(num, abs=1e-7)
    assert bench.lm_anchor_epoch(X, y, hidden=H) > 0


def test_rows_are_ratios_to_their_baselines_with_targets():
    rows = bench.inprocess_rows(
        {"flight_seconds": 10.0, "physics_s": 0.05, "run_s": {"smc": 0.1, "asmc": 0.2}}
    )
    smc, asmc = rows
    assert (
        smc.value == pytest.approx(1.0)
        and smc.baseline == pytest.approx(0.5)
        and smc.ratio == pytest.approx(2.0)
    )
    assert smc.met is True and asmc.value == pytest.approx(2.0) and asmc.met is False  # ≤ 1.2 s / ≤ 1.6 s
    assert "scaled ×10" in smc.note
    text = bench.format_rows(rows, markdown=True)
    assert "| in-process 100 s run, smc | 1 s | physics alone: 0.5 s | 2 | ≤ 1.2 s | met |" in text
    assert "MISSED" in text


def _lockstep_report(**figures: float) -> dict[str, object]:
    """A bench report's lockstep part: a 100 s flight of 10 s wall at 3125 cycles/s, unless given."""
    m: dict[str, object] = {
        "flight_seconds": 100.0,
        "fly_wall_s": 10.0,
        "cycles": 25_000,
        "cycles_per_s": 3125.0,
    }
    m.update(figures)
    m.update(
        rtt_us={"p50": 190.0, "p90": 250.0, "p99": 400.0},
        raw={"cycles_per_s": 12_000.0},
        ping_pong={"cycles_per_s": 5000.0},
    )
    return m


def test_why_the_lockstep_flight_misses_names_its_cycle_and_its_start():
    m = _lockstep_report()  # 320 µs a cycle
    rows = bench.mavlink_rows(m)
    assert [r.met for r in rows] == [False, False]  # 10 s > 8 s; 3125 / 12000 = 0.26 < 0.3
    (why,) = bench.why_missed({"mavlink": m}, rows)
    assert "need 5.0 s for the 25,000 cycles" in why
    assert "at its 3,125 cycles/s the 25,000 cycles take 8.0 s, 3.0 s more than the exchange" in why
    assert "(320 µs a cycle against the ping-pong's 200 µs)" in why
    # 10 s of wall, 24,999 cycle intervals at 3125/s = 8.0 s of trajectory: 2.0 s of start and landing
    assert "the flight's other 2.0 s of wall (10.0 s in all) are its start" in why


def test_a_short_lockstep_flight_scales_its_trajectory_not_its_start():
    # the trajectory: 2500 intervals at 2500 cycles/s = 1.0 s; start and landing: 2.0 s
    m = _lockstep_report(flight_seconds=10.0, fly_wall_s=3.0, cycles=2_501, cycles_per_s=2500.0)
    wall = bench.mavlink_rows(m)[0]
    assert wall.value == pytest.approx(2.0 + 10 * 1.0) and "its trajectory scaled ×10" in wall.note


def test_split_arithmetic_on_a_scripted_clock():
    ticks = iter(range(100))
    spent = bench.new_spent()
    clock = lambda: float(next(ticks))  # noqa: E731 - one tick per reading
    calls = {p: bench._timer(lambda *a: None, p, spent, clock) for p in bench.SPLIT_PARTS}
    for _ in range(2):  # two steps: each timed call reads the clock twice, 1 s apart
        for p in bench.SPLIT_PARTS:
            calls[p]()
    assert spent["start"] == 0.0 and spent["end"] == 4 * len(bench.SPLIT_PARTS) - 1
    us = bench.split_us(spent, steps=2)
    assert all(us[p] == pytest.approx(1e6) for p in bench.SPLIT_PARTS)  # 2 s over 2 steps each
    # span 23 s over 2 steps = 11.5 s a step, 6 of it in the parts: 5.5 s between the calls
    assert us["rest"] == pytest.approx(
        (4 * len(bench.SPLIT_PARTS) - 1) / 2 * 1e6 - len(bench.SPLIT_PARTS) * 1e6
    )


def test_the_timed_run_flies_the_same_numbers():
    """The split's timing proxies change no number of the run they time."""
    from gains.compare_variants import Variant
    from gains.scenarios import SCENARIOS
    from gains.sweep import RunSpec, fly_inprocess

    spec, sc = RunSpec("noise", Variant("asmc", "asmc"), 1, 2.0, 250.0), SCENARIOS["noise"]
    spent = bench.new_spent()
    plain, o1, p1 = fly_inprocess(spec, sc)
    timed, o2, p2 = fly_inprocess(spec, sc, wrap=bench.timing_wrap(spent))
    assert len(plain) == len(timed) == 500 and o1 == o2 and np.array_equal(p1, p2)
    for k in ("t", "state", "truth", "ref", "u", "att", "gains"):
        assert np.array_equal(getattr(plain, k), getattr(timed, k)), k
    assert all(spent[p] > 0 for p in bench.SPLIT_PARTS)  # every part was timed


def test_why_missed_is_computed_from_the_run():
    report = {
        "inprocess": {
            "flight_seconds": 10.0,
            "physics_s": 0.08,
            "run_s": {"smc": 0.3},
            "split": {
                "controller": "smc",
                "total_us": 100.0,
                "us_per_step": {
                    "actuate": 41.0,
                    "controller": 33.0,
                    "reference": 9.0,
                    "record": 8.0,
                    "hook": 4.0,
                    "observe": 2.0,
                    "rest": 3.0,
                },  # fmt: skip
            },
        },
        "controllers": {"step_us": {"smc": 30.0, "almsmc": 90.0}, "batched_nets_us": 36.0},
    }
    rows = bench.inprocess_rows(report["inprocess"]) + bench.controller_rows(report["controllers"])
    why = bench.why_missed(report, rows)
    assert len(why) == 2  # no MAVLink part in this report
    # 0.8 s of physics per 100 s = 32 µs of the 25,000 steps; (1.2 − 0.8) s / 25,000 = 16 µs left
    assert "takes 0.80 s" in why[0] and "(32 µs per control step" in why[0] and "leaves 16 µs" in why[0]
    assert "takes 36 µs against the 35 µs target" in why[1] and "ASMC step" not in why[1]  # not in the report
    # the split of the SMC run's step, part by part, beside the untimed run (3 s / 100 s: 120 µs a step)
    assert "one in each round of the untimed ones: 100 µs per step, -17 % against the untimed run's" in why[0]
    assert (
        "120 µs: the timing itself (the timers, their effect on the caches) is in the parts below)" in why[0]
    )
    assert "41 µs in the vehicle's autopilot and physics (the port's actuate; the physics alone" in why[0]
    assert "measured apart: 32 µs), 33 µs in the controller (its step alone" in why[0]
    assert "tight loop: 30 µs), 9 µs in the reference, 8 µs in the record, 4 µs in the run's" in why[0]
    assert "2 µs in observe and 3 µs between these calls (the loop and the timers)" in why[0]
    met = bench.inprocess_rows({"flight_seconds": 100.0, "physics_s": 0.5, "run_s": {"smc": 1.0}})
    assert bench.why_missed({"inprocess": {}}, met) == []  # nothing missed: nothing to explain


def test_why_the_asmc_step_misses_is_its_adaptation():
    c = {
        "step_us": {"smc": 17.5, "asmc": 21.0, "almsmc": 40.0},
        "batched_nets_us": 22.0,
        "asmc_law": "tracking",
    }
    nets, why = bench.why_missed({"controllers": c}, bench.controller_rows(c))
    assert why == (
        "**ASMC step.** 21.0 µs against 20 µs: the SMC step (17.5 µs) and the adaptation of the six gains "
        "by the leakage law k̄' = −ζ1·k̄ + ζ2·|s| of the digital preset, 3.5 µs more."
    )
    c.update(asmc_law="thesis", batched_nets_us=float("nan"))  # no baseline: the ASMC line stands alone
    (why,) = bench.why_missed({"controllers": c}, bench.controller_rows(c))
    assert why.endswith("the adaptation of the six gains by Eq. 4.71/4.79, 3.5 µs more.")
    c["step_us"].update(asmc=19.0, almsmc=30.0)  # met: nothing to explain
    assert bench.why_missed({"controllers": c}, bench.controller_rows(c)) == []


def test_why_the_training_target_is_missed_comes_from_the_reports():
    train = {
        "n_train": 700_000,
        "bp_epoch_s": 1.0,
        "lm_epoch_s": 0.5,
        "lm6_epoch_s_per_net": 0.45,
        "anchor_epoch_s": 1.0,
        "data": "synthetic",
        "training_report": (41.0, "weights/thesis/report.json", "epochs 1000, attempts 3"),
        "training_jobs": {
            "thesis lm": {"seconds": 2400.0, "epochs": [300, 1000]},
            "digital lm": {"seconds": 1200.0, "epochs": [151, 689]},
            "thesis bp": {"seconds": 600.0, "epochs": [32, 176]},
        },
    }
    rows = bench.train_rows(train)
    assert rows[-1].met is False  # 41 min at the thesis settings against 30
    (why,) = bench.why_missed({"train": train}, rows)
    # 4200 s of one core = 70 min; on 2 cores at least 35 min; LM 3600 / 4200 = 86 %
    assert "add up to 70 min of one core, so 2 cores need at least 35 min" in why
    assert "measured: 41 min wall" in why and "LM jobs are 86 %" in why and "ran 151–1000 epochs" in why
    assert "0.45 s per network" in why


@pytest.mark.parametrize("argv", [["--skip", "gpu"], ["--seconds", "0.1"], ["--train-samples", "5"]])
def test_bad_options_are_one_line_errors(argv, capsys):
    assert bench.main(argv) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


def test_quick_bench_runs_every_part_and_writes_json_and_markdown(tmp_path, capsys):
    js, md = tmp_path / "b.json", tmp_path / "b.md"
    argv = ["--quick", "--seconds", "2", "--train-samples", "3000", "--json", str(js), "--md", str(md)]
    rc = bench.main(argv)
    assert rc == 0
    r = json.loads(js.read_text())
    p, m = r["physics"], r["mavlink"]
    assert p["compiled_steps_per_s"] > 0 and p["speedup"] == pytest.approx(
        p["compiled_steps_per_s"] / p["python_steps_per_s"]
    )
    assert m["cycles_per_s"] > 50 and m["raw"]["cycles_per_s"] > 0 and m["ping_pong"]["cycles_per_s"] > 0
    assert m["flights"] == bench.REPEATS  # the fastest of three flights
    assert set(r["inprocess"]["run_s"]) >= {"smc", "asmc"} and r["inprocess"]["physics_s"] > 0
    split = r["inprocess"]["split"]
    assert split["steps"] == 500 and split["controller"] == "smc"  # 2 s at 250 Hz
    us = split["us_per_step"]
    assert set(us) == {"reference", "controller", "record", "actuate", "observe", "hook", "rest"}
    assert split["total_us"] == pytest.approx(sum(us.values()))
    assert set(r["controllers"]["step_us"]) >= {"smc", "asmc"}
    assert isinstance(r["train"], dict) or r["train"].startswith("skipped: ")
    names = [row["name"] for row in r["rows"]]
    assert any(n.startswith("lockstep flight 100 s") for n in names)
    assert any(n.startswith("in-process 100 s run, smc") for n in names)
    for row in r["rows"]:
        if row["baseline_name"]:
            assert row["ratio"] == pytest.approx(row["value"] / row["baseline"])
    text = md.read_text()
    assert "quadlink bench --quick" in text and r["git"]["commit"][:12] in text and r["date_utc"] in text
    assert "| figure | measured | baseline (same run) | ratio | target | met | note |" in text
    assert "lockstep loop" in capsys.readouterr().out


def test_timed_functions_take_turns_round_by_round():
    from gains.bench_nets import time_us_rounds

    calls: list[str] = []
    fns = {"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}
    us = time_us_rounds(fns, repeat=2, rounds=3)
    assert calls == ["a", "b"] + ["a", "a", "b", "b"] * 3  # warm-up, then the rounds in turns
    assert set(us) == {"a", "b"} and all(v > 0 for v in us.values())
    calls.clear()
    time_us_rounds(fns, repeat=1, rounds=2, warm_up=False)
    assert calls == ["a", "b", "a", "b"]
