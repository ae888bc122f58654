"""The network controllers fly the thesis trajectory over MAVLink (issue 4, "Done when").

Every flight is the real thing: ``python -m sim_vehicle --lockstep`` as its own process
(tests/vehicle_proc.py) and ``python -m quadlink.cli fly`` as another, over UDP on 127.0.0.1, with the
shipped weights (gains/weights).  ASMC, ABPSMC, ALMSMC, ARBFSMC and ARBFSMC-online each fly the
first ``DURATION`` s of the thesis trajectory (take-off, yaw pulse 5-15 s, climbing circle from
20 s) with the thesis's lumped disturbance (``--disturbance thesis``, seed 0; the undisturbed
flights are the in-process tests' job), digital preset, 250 Hz.  Lockstep makes every flight
deterministic, so the comparison with ASMC is between identical runs except for the gain source.
The five flights run concurrently (each is two processes that mostly wait on each other).

Checked per flight: it completes, the state stays finite, the tracking error stays inside the
integration-test bounds (tests/test_fly_integration.py ``BOUNDS``), the six gains stay inside
the network's [k_min, k_max]; and per position axis x, y, z the RMSE is at most ``TOLERANCE`` ×
ASMC's RMSE on the same disturbance setting.

Reproduce the numbers: ``python -m pytest tests/test_gains_mavlink_flight.py -q -s -n 0`` prints the
RMSE table; ``QUADLINK_NN_FLIGHT_TABLE=docs/figures/nn_mavlink_flights.json python -m pytest
tests/test_gains_mavlink_flight.py -q`` also writes it for docs/gains.md ("Over MAVLink").
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from test_fly_integration import BOUNDS
from test_fly_support import has
from vehicle_proc import REPO, start_vehicle, stop_vehicle

from quadlink.control.networks import CONTROLLERS, load_networks, load_online_rbf_gains
from quadlink.metrics import compute_metrics, tracking_errors
from quadlink.record import FlightRecord

#: seconds of the thesis trajectory flown: the take-off, the yaw pulse and 10 s (0.4 turn) of the
#: climbing circle that starts at 20 s
DURATION = 30.0
#: a network controller's per-axis position RMSE may exceed ASMC's by at most this factor.  The
#: networks approximate E[k | e, ė] of the law ASMC runs (docs/gains.md: k also depends on the law's
#: history), so equal tracking is the expectation, not better; 10 % is the margin for that
#: approximation (the in-process 100 s flights of gains_in_flight differ from ASMC by ≤ 7 %).
TOLERANCE = 1.10
NN_CTRLS = ("abpsmc", "almsmc", "arbfsmc", "arbfsmc-online")
DISTURBANCES = ("thesis",)
POS_AXES = ("x", "y", "z")
#: when set, the RMSE table is also written to this JSON file (gains/experiments/update_gains_doc.py)
TABLE_ENV = "QUADLINK_NN_FLIGHT_TABLE"


def _fly(ctrl: str, disturbance: str, log_dir: Path) -> tuple[FlightRecord, str]:
    """One lockstep MAVLink flight: vehicle process + ``quadlink fly`` process → (record, output).

    With five flights starting at once, another flight's vehicle can take the free port between
    ``vehicle_proc.free_udp_port`` and the bind of ``quadlink fly``; that (and only that) is retried."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for _attempt in range(3):
        proc, port = start_vehicle("--quiet", "--lockstep", "--disturbance", disturbance, "--seed", "0")
        cmd = [
            sys.executable,
            "-m",
            "quadlink.cli",
            "fly",
            *("--ctrl", ctrl, "--traj", "thesis", "--duration", str(DURATION)),
            *("--udp", str(port), "--host", "127.0.0.1", "--lockstep", "--timeout", "60"),
            *("--log", str(log_dir), "--quiet", "--no-land", "--no-plots"),
        ]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=REPO, env=env)
        finally:
            stop_vehicle(proc)
        if not (out.returncode != 0 and "Address already in use" in out.stderr):
            break
    assert out.returncode == 0, f"{ctrl}/{disturbance}: exit {out.returncode}: {out.stderr[-800:]}"
    return FlightRecord.from_npz(log_dir / "flight.npz"), out.stdout


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict[tuple[str, str], FlightRecord]:
    jobs = [(c, d) for d in DISTURBANCES for c in ("asmc", *NN_CTRLS)]
    root = tmp_path_factory.mktemp("nnflights")
    with ThreadPoolExecutor(max_workers=len(jobs)) as pool:
        futs = {j: pool.submit(_fly, *j, root / f"{j[0]}_{j[1]}") for j in jobs}
        res = {j: f.result()[0] for j, f in futs.items()}
    table = {
        d: {c: dict(zip(POS_AXES, _rmse(res[(c, d)]).tolist(), strict=True)) for c in ("asmc", *NN_CTRLS)}
        for d in DISTURBANCES
    }
    print(f"\nposition RMSE [m] over MAVLink, thesis trajectory 0-{DURATION:g} s, lockstep, seed 0")
    for d, rows in table.items():
        for c, r in rows.items():
            ratios = " ".join(f"{r[a] / table[d]['asmc'][a]:.3f}" for a in POS_AXES)
            print(f"{d:7s} {c:15s} " + " ".join(f"{r[a]:.5f}" for a in POS_AXES) + f"  / ASMC {ratios}")
    if os.environ.get(TABLE_ENV):  # docs/gains.md "Over MAVLink" is spliced from this file
        meta = {"duration": DURATION, "tolerance": TOLERANCE, "seed": 0, "traj": "thesis"}
        Path(os.environ[TABLE_ENV]).write_text(json.dumps({"_config": meta, **table}, indent=1) + "\n")
    return res


def _rmse(rec: FlightRecord) -> np.ndarray:
    m = compute_metrics(rec)
    return np.array([m.axes[a].rmse for a in POS_AXES])


def _gain_bounds(ctrl: str) -> tuple[np.ndarray, np.ndarray]:
    if ctrl == "arbfsmc-online":
        gains = load_online_rbf_gains()
        return np.array([g.params.eta for g in gains]), np.array([g.params.k_max for g in gains])
    nets = load_networks(CONTROLLERS[ctrl]).values()
    return np.array([n.k_min for _, n in nets]), np.array([n.k_max for _, n in nets])


@pytest.mark.parametrize("disturbance", DISTURBANCES)
@pytest.mark.parametrize("ctrl", NN_CTRLS)
def test_network_controller_flies_stably_with_gains_in_bounds(flights, ctrl: str, disturbance: str) -> None:
    rec = flights[(ctrl, disturbance)]
    # One step per setpoint, resends included (C3.3); the vehicle before C3 steps on a resend too.
    if has("lockstep_owner"):
        assert len(rec) == round(DURATION * 250)
    assert np.isfinite(rec.state).all() and np.isfinite(rec.u).all()
    err = np.abs(tracking_errors(rec)[rec.t >= 3.0]).max(axis=0)
    assert np.all(err <= BOUNDS[disturbance]), f"max errors {err.round(4)} > {BOUNDS[disturbance]}"
    assert rec.state[-1, 4] > 1.9  # climbed to the circle's altitude
    k_min, k_max = _gain_bounds(ctrl)
    g = rec.gains
    assert np.all(g >= k_min - 1e-12) and np.all(g <= k_max + 1e-12)
    assert (np.ptp(g, axis=0) > 0).all()  # every one of the six gains varies (none is a constant SMC gain)


@pytest.mark.parametrize("disturbance", DISTURBANCES)
@pytest.mark.parametrize("ctrl", NN_CTRLS)
def test_network_controller_tracks_no_worse_than_asmc(flights, ctrl: str, disturbance: str) -> None:
    r, ref = _rmse(flights[(ctrl, disturbance)]), _rmse(flights[("asmc", disturbance)])
    ratio = r / ref
    assert np.all(ratio <= TOLERANCE), (
        f"{ctrl} ({disturbance}) RMSE x/y/z {r.round(4)} vs ASMC {ref.round(4)}: ratio {ratio.round(3)}"
        f" > {TOLERANCE}"
    )
