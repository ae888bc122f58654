"""`quadlink fly` / `quadlink demo` against the real `sim-vehicle` process over real UDP sockets.

Each flight starts ``python -m sim_vehicle`` (tests/vehicle_proc.py), flies with
:func:`quadlink.fly.fly` (the code behind ``quadlink fly``) and always stops the vehicle.
Lockstep unless stated, physics step 1e-4 s (the vehicle's default), control at 250 Hz.
"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_fly_link import FakeVehicle
from vehicle_proc import REPO, free_udp_port, start_vehicle, stop_vehicle

from quadlink.fly import FlyConfig, FlyResult, fly
from quadlink.metrics import compute_metrics, tracking_errors

#: The scenario of most tests: the thesis trajectory's first 25 s (take-off, yaw pulse 5-15 s, the
#: start of the climbing circle at 20 s).
DURATION = 25.0
#: max |error| per axis x, y, z [m], yaw [rad] after the first 3 s (the same bounds as the
#: in-process closed-loop tests, tests/test_inprocess_closed_loop.py)
BOUNDS = {"none": (0.03, 0.03, 0.01, 0.02), "thesis": (0.25, 0.25, 0.05, 0.1)}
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
            udp=port,
            host="127.0.0.1",
            log_dir=str(log_dir),
            timeout=60.0,
            quiet=True,
            lockstep=True if lockstep else None,
            **{"ctrl": "asmc", "traj": "thesis", "duration": DURATION, **cfg_kw},
        )
        result = fly(cfg, out=io.StringIO())
    finally:
        stop.set()
        if storm:
            flood.join(5)
        stop_vehicle(proc)
    assert result.exit_code == 0, result.message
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


@pytest.fixture(scope="module")
def asmc_flight(tmp_path_factory) -> FlyResult:
    return mavlink_flight(tmp_path_factory.mktemp("asmc"))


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


def test_smc_actuator_with_disturbance_and_a_vehicle_unlike_the_model(tmp_path):
    """Thesis disturbance, and a vehicle 20 % heavier, 30 % more inertia and with 20 ms motor lag
    than the nominal model the controller has (Table 4.1)."""
    vehicle = ("--disturbance", "thesis", "--seed", "3", "--mass-scale", "1.2", "--inertia-scale", "1.3")
    res = mavlink_flight(tmp_path, *vehicle, "--motor-tau", "0.02", ctrl="smc", land=False)
    err = max_errors(res.record)
    assert np.all(err <= BOUNDS["thesis"]), f"max errors {err.round(4)} > {BOUNDS['thesis']}"
    assert np.isfinite(res.record.u).all()


def test_asmc_attitude_output_uses_the_vehicle_inner_loop(tmp_path):
    res = mavlink_flight(tmp_path, output="attitude", duration=16.0, land=False)  # take-off, yaw pulse
    err = max_errors(res.record)
    assert np.all(err <= BOUNDS_ATTITUDE), f"max errors {err.round(4)} > {BOUNDS_ATTITUDE}"
    assert compute_metrics(res.record).axes["yaw"].rmse < 0.1


def test_lockstep_flight_is_deterministic_even_through_a_garbage_storm(tmp_path):
    """Two lockstep flights give the same log, bit for bit — the second one while the companion's
    port is flooded with garbage and with another system's (NaN) telemetry, all of it dropped."""
    a = mavlink_flight(tmp_path / "a", ctrl="smc", duration=6.0, land=False)  # take-off, yaw pulse
    # With another system on the port the vehicle is named (--sysid), as with several vehicles.
    b = mavlink_flight(tmp_path / "b", ctrl="smc", duration=6.0, land=False, storm=True, sysid=1)
    assert b.bad_datagrams > 100 and a.bad_datagrams == 0
    za, zb = np.load(tmp_path / "a" / "flight.npz"), np.load(tmp_path / "b" / "flight.npz")
    assert sorted(za.files) == sorted(zb.files)
    for k in za.files:
        np.testing.assert_array_equal(za[k], zb[k], err_msg=k)
    assert a.cycles == b.cycles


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
    assert out.returncode == 1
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
            udp=port,
            host="127.0.0.1",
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


@pytest.mark.slow
def test_real_time_through_loss_and_latency(asmc_flight, tmp_path):
    """Real time, 10 % datagram loss each way and 20 ms one-way latency: ASMC stays stable."""
    # 22 s of real time: take-off, the yaw pulse and the start of the climbing circle at 20 s.
    res = mavlink_flight(
        tmp_path, "--loss", "0.1", "--latency", "20", "--seed", "1", lockstep=False, land=False, duration=22.0
    )
    window = 22.0

    def rmse(rec):  # per axis x, y, z, yaw over the same window of both flights
        e = tracking_errors(rec)[rec.t < window]
        return np.sqrt(np.mean(e**2, axis=0))

    clean, bad = rmse(asmc_flight.record), rmse(res.record)
    err = max_errors(res.record)
    lines = [
        f"{ax}: RMSE {c:.4f} -> {b:.4f} (x{b / max(c, 1e-12):.1f})"
        for ax, c, b in zip(("x", "y", "z", "yaw"), clean, bad, strict=True)
    ]
    print("\nlockstep clean -> real time, 10 % loss, 20 ms latency:\n  " + "\n  ".join(lines))
    assert np.all(err <= BOUNDS["thesis"]), f"max errors {err.round(4)} > {BOUNDS['thesis']}"
    assert res.record.t[-1] > window - 0.5


def test_ctrl_c_lands_and_keeps_the_log(tmp_path):
    proc, port = start_vehicle("--lockstep")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [sys.executable, "-m", "quadlink", "fly", "--traj", "hover", "--udp", str(port)]
    cmd += ["--host", "127.0.0.1", "--lockstep", "--timeout", "60", "--log", str(tmp_path)]
    fl = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "flight.tlog").exists() or (tmp_path / "flight.tlog").stat().st_size < 200_000:
            assert time.monotonic() < deadline and fl.poll() is None, "flight did not start"
            time.sleep(0.1)
        fl.send_signal(signal.SIGINT)
        out, err = fl.communicate(timeout=30)
    finally:
        if fl.poll() is None:
            fl.kill()
        vehicle_out = stop_vehicle(proc)
    assert fl.returncode == 130, err
    assert "interrupted: vehicle switched to LAND" in out and "Traceback" not in err
    assert "Mode LAND" in vehicle_out
    assert (tmp_path / "flight.npz").exists() and (tmp_path / "tracking.png").exists()


def test_signed_flight(tmp_path):
    key = "quadlink test passphrase"
    res = mavlink_flight(
        tmp_path, "--signing-key", key, traj="hover", duration=2.0, signing_key=key, land=False
    )
    assert len(res.record) == 500
