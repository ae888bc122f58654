"""``quadlink bench``: the tlog analysis on known messages, the raw floor, and a real quick run."""

from __future__ import annotations

import json
import os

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


def test_bad_skip_is_a_one_line_error(capsys):
    assert bench.main(["--skip", "gpu"]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


def test_quick_bench_runs_every_part_and_writes_json_and_markdown(tmp_path, capsys):
    js, md = tmp_path / "b.json", tmp_path / "b.md"
    rc = bench.main(["--quick", "--train-samples", "3000", "--json", str(js), "--md", str(md)])
    assert rc == 0
    r = json.loads(js.read_text())
    p, m = r["physics"], r["mavlink"]
    assert p["compiled_steps_per_s"] > 0 and p["speedup"] == pytest.approx(
        p["compiled_steps_per_s"] / p["python_steps_per_s"]
    )
    assert m["cycles_per_s"] > 50 and m["rtt_us"]["p50"] > 0 and m["raw"]["cycles_per_s"] > 0
    assert m["cycles_ratio"] == pytest.approx(m["cycles_per_s"] / m["raw"]["cycles_per_s"])
    for part in ("nets", "train"):  # measured, or skipped with the reason said
        assert isinstance(r[part], dict) or r[part].startswith("skipped: ")
    if isinstance(r["train"], dict):
        assert r["train"]["n_train"] == 3000 and r["train"]["lm_over_bp"] > 0
    text = md.read_text()
    assert "quadlink bench --quick" in text and r["machine"]["cpu"] in text and r["date_utc"] in text
    assert "round trip" in capsys.readouterr().out
