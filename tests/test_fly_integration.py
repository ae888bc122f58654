"""`quadlink fly` / `quadlink demo` against the real `sim-vehicle` process over real UDP sockets.

Each flight starts ``python -m sim_vehicle`` (tests/vehicle_proc.py), flies with
:func:`quadlink.fly.fly` (the code behind ``quadlink fly``) and always stops the vehicle.
Lockstep unless stated, physics step 1e-4 s (the vehicle's default), control at 250 Hz.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from test_fly_link import FakeVehicle
from test_fly_support import needs
from vehicle_proc import REPO, Link, free_udp_port, start_vehicle, stop_vehicle

from quadlink.fly import FlyConfig, FlyResult, fly
from quadlink.metrics import compute_metrics, tracking_errors

#: The scenario of most tests: the thesis trajectory's first 40 s (take-off, yaw pulse 5-15 s, the
#: climbing circle from 20 s on).
DURATION = 40.0
#: max |error| per axis x, y, z [m], yaw [rad] after the first 3 s (the same bounds as the
#: in-process closed-loop tests, tests/test_inprocess_closed_loop.py)
BOUNDS = {"none": (0.03, 0.03, 0.01, 0.02), "thesis": (0.25, 0.25, 0.05, 0.1)}
#: sim-vehicle arguments of each disturbance case
DISTURBANCE_ARGS = {"none": (), "thesis": ("--disturbance", "thesis", "--seed", "3")}
#: attitude output: the vehicle's own PD attitude loop (ATT_* params) replaces the SMC attitude laws;
#: its yaw loop (ATT_KP_Y = 25, ATT_KD_Y = 10: about 5 rad/s) lags the 1 rad yaw pulse by up to ~0.26 rad
BOUNDS_ATTITUDE = (0.05, 0.05, 0.01, 0.3)


def mavlink_flight(
    log_dir: Path,
    *vehicle_args: str,
    lockstep: bool = True,
    storm: bool = False,
    **cfg_kw,
) -> FlyResult:
    """Start a vehicle, fly it with quadlink.fly.fly, stop it.  ``storm``: meanwhile another sender
    floods the companion's UDP port with garbage and with other systems' messages."""
    args = ["--quiet", *(["--lockstep"] if lockstep else []), *vehicle_args]
    proc, port = start_vehicle(*args)
    stop = threading.Event()
    flood = threading.Thread(target=garbage_storm, args=(port, stop), daemon=True)
    if storm:
        flood.start()
    try:
        cfg = FlyConfig(
            connect=f"udpin:127.0.0.1:{port}",
            log_dir=str(log_dir),
            timeout=60.0,
            quiet=True,
            lockstep=True if lockstep else None,
            # Lockstep results do not depend on wall time; a longer lost timeout only keeps a wall-clock
            # stall of this shared test machine from ending a flight (the lost path has its own test).
            lost_timeout=2.0 if lockstep else 0.5,
            **{"ctrl": "asmc", "traj": "thesis", "duration": DURATION, "plots": False, **cfg_kw},
        )
        result = fly(cfg, out=io.StringIO())
    finally:
        stop.set()
        if storm:
            flood.join(5)
        stop_vehicle(proc)
    assert result.exit_code == 0, result.message
    assert result.outcome is not None and result.outcome.status == "complete"
    return result


def garbage_storm(port: int, stop: threading.Event) -> None:
    """Random bytes, corrupted copies of real packets and well-formed messages of system 7."""
    rng = np.random.default_rng(7)
    intruder = FakeVehicle(port, sysid=7)
    good = intruder.state(1, np.full(12, np.nan))[0].pack(intruder.mav)
    try:
        while not stop.is_set():
            for _ in range(20):
                blob = bytearray(good)
                blob[rng.integers(len(blob))] ^= 1 << int(rng.integers(8))
                intruder.raw(bytes(blob))
                intruder.raw(rng.bytes(int(rng.integers(1, 280))))
            intruder.send(intruder.heartbeat(), *intruder.state(int(rng.integers(1, 10**6)), np.ones(12)))
            time.sleep(0.002)
    finally:
        intruder.close()


def max_errors(rec, t_from: float = 3.0) -> np.ndarray:
    return np.abs(tracking_errors(rec)[rec.t >= t_from]).max(axis=0)


#: The long lockstep flights of this file, flown by one fixture two at a time (lockstep results do
#: not depend on timing, so running them concurrently only saves wall time): label → (vehicle
#: arguments, FlyConfig overrides).
LONG_FLIGHTS = {
    **{
        f"{ctrl}-{dist}": (DISTURBANCE_ARGS[dist], {"ctrl": ctrl, "land": ctrl == "asmc" and dist == "none"})
        for ctrl in ("smc", "asmc")
        for dist in ("none", "thesis")
    },
    # Thesis disturbance on a vehicle 20 % heavier, with 30 % more inertia and 20 ms motor lag than
    # the controller's nominal model (Table 4.1); the first 20 s (take-off, yaw pulse).
    "smc-mismatch": (
        (*DISTURBANCE_ARGS["thesis"], "--mass-scale", "1.2", "--inertia-scale", "1.3", "--motor-tau", "0.02"),
        {"ctrl": "smc", "land": False, "duration": 20.0},
    ),
    # Attitude output: 30 s (take-off, yaw pulse, 10 s of the circle, which needs roll and pitch).
    "asmc-attitude": ((), {"output": "attitude", "land": False, "duration": 30.0}),
}


@pytest.fixture(scope="module")
def long_flights(tmp_path_factory) -> dict[str, FlyResult]:
    with ThreadPoolExecutor(2) as pool:
        jobs = {
            label: pool.submit(mavlink_flight, tmp_path_factory.mktemp(label), *vargs, **kw)
            for label, (vargs, kw) in LONG_FLIGHTS.items()
        }
        return {label: job.result() for label, job in jobs.items()}


@pytest.fixture(scope="module")
def asmc_flight(long_flights) -> FlyResult:
    """ASMC, no disturbance, the first 40 s of the thesis trajectory, landed at the end."""
    return long_flights["asmc-none"]


# One step per setpoint even when this loaded machine stalls long enough for a resend (C3.3).
@needs("lockstep_owner")
def test_asmc_actuator_lockstep_tracks_and_logs(asmc_flight):
    rec = asmc_flight.record
    assert len(rec) == round(DURATION * 250)
    np.testing.assert_allclose(np.diff(rec.t), 0.004, atol=1e-9)  # vehicle time, one step per setpoint
    err = max_errors(rec)
    assert np.all(err <= BOUNDS["none"]), f"max errors {err.round(4)} > {BOUNDS['none']}"
    assert rec.state[-1, 4] > 1.9  # climbed to the circle's altitude
    names = {f.name for f in asmc_flight.files}
    assert {"flight.npz", "flight.tlog", "metrics.txt", "metrics.json"} <= names
    z = np.load(asmc_flight.files[0].parent / "flight.npz")
    np.testing.assert_array_equal(z["state"], rec.state)


def test_tlog_reads_with_mavlogdump(asmc_flight):
    tlog = asmc_flight.files[0].parent / "flight.tlog"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pymavlink.tools.mavlogdump",
            "--types",
            "SET_ACTUATOR_CONTROL_TARGET",
            str(tlog),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if out.returncode != 0 and "No module named" in out.stderr:
        script = Path(sys.executable).parent / "mavlogdump.py"
        out = subprocess.run(
            [sys.executable, str(script), "--types", "SET_ACTUATOR_CONTROL_TARGET", str(tlog)],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert out.returncode == 0, out.stderr[-500:]
    lines = [ln for ln in out.stdout.splitlines() if "SET_ACTUATOR_CONTROL_TARGET" in ln]
    assert len(lines) >= len(asmc_flight.record)


@pytest.mark.parametrize("disturbance", ["none", "thesis"])
@pytest.mark.parametrize("ctrl", ["smc", "asmc"])
def test_smc_and_asmc_fly_the_thesis_trajectory_over_mavlink(long_flights, ctrl, disturbance):
    """Lockstep, actuator output, the thesis trajectory's first 40 s (take-off, yaw pulse, 20 s of
    the climbing circle), without and with the vehicle's thesis disturbance (``--disturbance
    thesis``): per-axis tracking bounds."""
    rec = long_flights[f"{ctrl}-{disturbance}"].record
    assert rec.meta["ctrl"] == ctrl and rec.t[-1] >= DURATION - 0.01
    err = max_errors(rec)
    print(f"\n{ctrl} / disturbance {disturbance}: max |e| x, y, z, yaw = {err.round(4)}")
    assert np.all(err <= BOUNDS[disturbance]), f"max errors {err.round(4)} > {BOUNDS[disturbance]}"
    assert np.isfinite(rec.u).all()


def test_smc_actuator_with_disturbance_and_a_vehicle_unlike_the_model(long_flights):
    """Thesis disturbance, and a vehicle 20 % heavier, 30 % more inertia and with 20 ms motor lag
    than the nominal model the controller has (Table 4.1); the first 20 s (take-off, yaw pulse)."""
    res = long_flights["smc-mismatch"]
    err = max_errors(res.record)
    assert np.all(err <= BOUNDS["thesis"]), f"max errors {err.round(4)} > {BOUNDS['thesis']}"
    assert np.isfinite(res.record.u).all()


def test_asmc_attitude_output_uses_the_vehicle_inner_loop(long_flights):
    """Position → desired attitude → SET_ATTITUDE_TARGET quaternion → the vehicle's attitude loop, over
    30 s of the thesis trajectory (take-off, yaw pulse, 10 s of the circle, which needs roll and pitch).

    A roll or a pitch sign error in the setpoint quaternion diverges by > 100 m in y or x here
    (checked by flipping phi or theta in ``frames.ned_quat_from_model``), far outside the bounds.
    """
    res = long_flights["asmc-attitude"]
    rec = res.record
    err = max_errors(rec)
    assert np.all(err <= BOUNDS_ATTITUDE), f"max errors {err.round(4)} > {BOUNDS_ATTITUDE}"
    assert compute_metrics(rec).axes["yaw"].rmse < 0.1
    # the circle really was flown: it needs tilt both ways on both axes
    assert np.ptp(rec.state[rec.t > 20.0, 0]) > 1.0 and np.ptp(rec.state[rec.t > 20.0, 2]) > 1.0
    assert "U2" in res.table and "n/a" in res.table and "vehicle's inner loop" in res.table


# One step per setpoint even when this loaded machine stalls long enough for a resend (C3.3).
@needs("lockstep_owner")
def test_lockstep_flight_is_deterministic_even_through_a_garbage_storm(tmp_path):
    """Two lockstep flights give the same log, bit for bit — the second one while the companion's
    port is flooded with garbage and with another system's (NaN) telemetry, all of it dropped."""
    kw = {"ctrl": "smc", "duration": 6.0, "land": False}  # take-off, yaw pulse
    with ThreadPoolExecutor(2) as pool:  # at the same time: lockstep does not depend on timing
        ja = pool.submit(mavlink_flight, tmp_path / "a", **kw)
        # With another system on the port the vehicle is named (--sysid), as with several vehicles.
        jb = pool.submit(mavlink_flight, tmp_path / "b", storm=True, sysid=1, **kw)
        a, b = ja.result(), jb.result()
    assert b.bad_datagrams > 100 and a.bad_datagrams == 0
    za, zb = np.load(tmp_path / "a" / "flight.npz"), np.load(tmp_path / "b" / "flight.npz")
    assert sorted(za.files) == sorted(zb.files)
    for k in za.files:
        if k != "meta_json":  # the meta names the ports, the wall-clock speed and what was dropped
            np.testing.assert_array_equal(za[k], zb[k], err_msg=k)
    ma, mb = json.loads(str(za["meta_json"])), json.loads(str(zb["meta_json"]))
    assert ma["outcome"] == mb["outcome"] and ma["t0"] == mb["t0"]
    assert mb["link_stats"]["bad_crc"] > 100 and 7 in mb["link_stats"]["other_systems"]
    assert a.cycles == b.cycles


# One step per setpoint even when this loaded machine stalls long enough for a resend (C3.3).
@needs("lockstep_owner")
def test_mavlink_flight_agrees_with_in_process_run(asmc_flight):
    """Same scenario in one process (gains.inprocess.simulate, same physics step, same control period).

    The only difference is the wire: telemetry and setpoints are float32 (time is whole
    milliseconds, exact at 4 ms).  Stated tolerance: 1e-5 m and 1e-5 rad over the flight
    (docs/porting.md, "How it is checked").
    """
    inprocess = pytest.importorskip("gains.inprocess")
    ref = inprocess.simulate("asmc", "thesis", duration=DURATION, control_period=0.004, log_disturbance=False)
    rec = asmc_flight.record
    assert len(ref) == len(rec)
    np.testing.assert_allclose(rec.t, ref.t, atol=1e-9)
    dpos = np.abs(rec.state[:, [0, 2, 4]] - ref.state[:, [0, 2, 4]]).max()
    datt = np.abs(rec.state[:, [6, 8, 10]] - ref.state[:, [6, 8, 10]]).max()
    du = np.abs(rec.u - ref.u).max(axis=0)
    print(
        f"\nMAVLink vs in-process over {DURATION:g} s: max |Δpos| {dpos:.2e} m, max |Δangle| {datt:.2e} rad"
    )
    assert dpos < 1e-5 and datt < 1e-5
    assert np.all(du < [1e-3, 1e-4, 1e-4, 1e-4]), du


def test_no_vehicle_is_a_clean_error():
    env = dict(os.environ, PYTHONPATH=str(REPO))
    t0 = time.monotonic()
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "quadlink",
            "fly",
            "--udp",
            str(free_udp_port()),
            "--host",
            "127.0.0.1",
            "--timeout",
            "0.5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert out.returncode == 3  # a pre-flight gate: no vehicle heartbeat
    assert "no vehicle heartbeat" in out.stderr and "Traceback" not in out.stderr
    assert time.monotonic() - t0 < 30


def test_vehicle_that_stops_answering_ends_cleanly(tmp_path):
    """Kill the vehicle mid-flight: the flight stops after the lost timeout, keeps its log, exit 1."""
    proc, port = start_vehicle("--quiet", "--lockstep")
    try:
        cfg = FlyConfig(
            ctrl="asmc",
            traj="hover",
            duration=30.0,
            connect=f"udpin:127.0.0.1:{port}",
            log_dir=str(tmp_path),
            timeout=60.0,
            quiet=True,
            lockstep=True,
        )

        import quadlink.fly as flymod

        flight = flymod.Flight(cfg, out=io.StringIO())
        original = flight._fly

        def fly_then_kill(controller, reference, duration):
            import threading

            threading.Timer(1.0, proc.kill).start()
            original(controller, reference, duration)

        flight._fly = fly_then_kill
        res = flight.run()
    finally:
        stop_vehicle(proc)
    assert res.exit_code == 1 and "vehicle lost" in res.message
    assert 0 < len(res.record) < 30 * 250
    assert (tmp_path / "flight.npz").exists()
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["outcome"] == {"status": "failed", "cause": res.message, "exit_code": 1}


def test_demo_end_to_end(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run(
        [sys.executable, "-m", "quadlink", "demo", "--duration", "3", "--log", str(tmp_path / "demo")],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr[-1000:]
    assert "IAE" in out.stdout and "RMSE" in out.stdout
    for name in ("flight.npz", "flight.tlog", "metrics.txt", "tracking.png", "inputs.png"):
        assert (tmp_path / "demo" / name).stat().st_size > 0, name


#: Real-time comparison: both flights fly the thesis trajectory's first 30 s (take-off, yaw pulse and
#: 10 s of the climbing circle) in real time, one unimpaired and one through the impairments.
REALTIME_S = 30.0
#: Stated bound on the degradation: RMSE(impaired) / RMSE(unimpaired) on x and y (tracking, the part
#: the delay acts on through the attitude loop), and the impaired flight within BOUNDS["thesis"].
DEGRADATION_BOUND = 3.0


@pytest.mark.slow
def test_real_time_through_loss_and_latency(tmp_path, record_property):
    """Real time, 10 % datagram loss each way and 20 ms one-way latency: ASMC stays stable, and its
    tracking degrades by at most DEGRADATION_BOUND against an unimpaired real-time flight of the same
    length (ratios printed, run with -s, and recorded as test properties for --junitxml).

    SMC is not flown here: its attitude boundary layer (k/ε = 100 s⁻¹) with 2 × 20 ms of delay violates
    (k/ε)·τ < π/2 and limit-cycles (docs/thesis.md, Finding 1; docs/porting.md).
    """
    kw = {"lockstep": False, "land": False, "duration": REALTIME_S}
    # Both at once (two vehicle processes, each on its own port) to halve the wall time.
    with ThreadPoolExecutor(2) as pool:
        jobs = [
            pool.submit(mavlink_flight, tmp_path / "clean", "--seed", "1", **kw),
            pool.submit(
                mavlink_flight, tmp_path / "bad", "--loss", "0.1", "--latency", "20", "--seed", "1", **kw
            ),
        ]
        clean, bad = (j.result() for j in jobs)
    assert not clean.lockstep and not bad.lockstep

    def rmse(rec):  # per axis x, y, z, yaw after the take-off transient, same window for both
        sel = (rec.t >= 3.0) & (rec.t < REALTIME_S - 0.5)
        return np.sqrt(np.mean(tracking_errors(rec)[sel] ** 2, axis=0))

    c, b = rmse(clean.record), rmse(bad.record)
    ratio = b / np.maximum(c, 1e-12)
    lines = [
        f"{ax}: RMSE {ci:.4f} -> {bi:.4f} (x{ri:.2f})"
        for ax, ci, bi, ri in zip(("x", "y", "z", "yaw"), c, b, ratio, strict=True)
    ]
    print("\nreal time unimpaired -> 10 % loss, 20 ms latency (ASMC):\n  " + "\n  ".join(lines))
    for ax, ri in zip(("x", "y", "z", "yaw"), ratio, strict=True):
        record_property(f"rmse_ratio_{ax}", round(float(ri), 3))
    err = max_errors(bad.record)
    assert np.all(err <= BOUNDS["thesis"]), f"max errors {err.round(4)} > {BOUNDS['thesis']}"
    assert np.all(ratio[:2] <= DEGRADATION_BOUND), (
        f"x/y RMSE ratio {ratio[:2].round(2)} > {DEGRADATION_BOUND}"
    )
    for res in (clean, bad):
        assert res.record.t[-1] > REALTIME_S - 0.5
        assert np.abs(res.record.state[:, [6, 8]]).max() < 0.5  # no attitude limit cycle [rad]


def test_signed_flight(tmp_path):
    key = "quadlink test passphrase"
    res = mavlink_flight(
        tmp_path, "--signing-key", key, traj="hover", duration=2.0, signing_key=key, land=False
    )
    assert len(res.record) == 500


def test_no_land_holds_and_an_airborne_vehicle_is_refused(tmp_path):
    """``--no-land`` hands the vehicle to STANDBY, which holds its position in the air (no offboard-loss
    failsafe); a second flight against the now airborne vehicle is refused with one line and leaves
    it alone (still STANDBY, still armed, no LAND)."""
    proc, port = start_vehicle("--lockstep")  # not --quiet: its mode announcements are checked
    base = {"connect": f"udpin:127.0.0.1:{port}", "timeout": 60.0, "quiet": True, "lockstep": True}
    try:
        first = fly(FlyConfig(traj="hover", duration=4.0, land=False, **base), out=io.StringIO())
        assert first.exit_code == 0, first.message
        z_end = first.record.state[-1, 4]
        assert z_end > 0.5
        watch = Link(port)
        try:
            time.sleep(1.5)  # beyond COM_OF_LOSS_T (1 s): an OFFBOARD vehicle would be in failsafe now
            watch.drain()
            hb = watch.recv("HEARTBEAT", 5.0)
            pos = watch.recv("LOCAL_POSITION_NED", 5.0)
        finally:
            watch.close()
        assert hb is not None and hb.custom_mode == 0  # STANDBY
        assert hb.base_mode & 128  # MAV_MODE_FLAG_SAFETY_ARMED
        assert pos is not None and abs(-pos.z - z_end) < 0.2  # holds its altitude (NED z down)
        out = io.StringIO()
        second = fly(FlyConfig(traj="hover", duration=4.0, log_dir=str(tmp_path), **base), out=out)
        assert second.exit_code == 3 and "\n" not in second.message
        assert "vehicle is not on the ground (MAV_LANDED_STATE_IN_AIR)" in second.message, second.message
        assert second.record is None and not (tmp_path / "flight.npz").exists()
    finally:
        vehicle_out = stop_vehicle(proc)
    assert "Mode STANDBY" in vehicle_out and "Mode LAND" not in vehicle_out and "Failsafe" not in vehicle_out


def test_a_failed_log_write_keeps_the_flight(tmp_path, monkeypatch):
    """If writing the flight log fails at the end (disk full, directory gone), the record is kept in
    memory and written to a fresh temporary directory instead, and the result says where."""
    import quadlink.flightlog as flightlog

    real = flightlog.write_flight_log
    target = tmp_path / "log"

    def failing(rec, log_dir, meta=None, **kw):
        if log_dir is not None and Path(log_dir) == target:
            raise OSError(28, "No space left on device")
        return real(rec, log_dir, meta, **kw)

    monkeypatch.setattr(flightlog, "write_flight_log", failing)
    res = mavlink_flight(target, traj="hover", duration=1.0, land=False)
    assert len(res.record) == 250
    assert "log written to " in res.message
    fallback = Path(res.message.split("log written to ")[1].rstrip(")"))
    try:
        np.testing.assert_array_equal(np.load(fallback / "flight.npz")["state"], res.record.state)
    finally:
        import shutil

        shutil.rmtree(fallback, ignore_errors=True)
