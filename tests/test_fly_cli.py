"""`quadlink` command line: bad input gives one clear line and a non-zero exit, never a traceback."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from test_fly_link import FakeVehicle, free_port

from quadlink import cli
from quadlink.fly import FlyConfig, fly


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        rc = cli.main(list(argv))
    except SystemExit as exc:  # argparse usage errors
        rc = int(exc.code)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["fly", "--ctrl", "pid"], "invalid choice: 'pid'"),
        (["fly", "--traj", "loop-the-loop"], "invalid choice: 'loop-the-loop'"),
        (["fly", "--rate", "-5"], "must be a positive number"),
        (["fly", "--udp", "70000"], "port must be in 1..65535"),
        (["fly", "--duration", "nan"], "must be a positive number"),
        (["fly", "--bogus"], "unrecognized arguments: --bogus"),
        (["fly", "--sysid", "0"], "system id must be in 1..255, got 0"),
        (["fly", "--sysid", "999"], "system id must be in 1..255, got 999"),
        (["fly", "--sysid", "one"], "not a system id: 'one'"),
    ],
)
def test_bad_flags_are_usage_errors(capsys, argv, needle):
    rc, _, err = run_cli(capsys, *argv)
    assert rc == 2 and needle in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "code", "needle"),
    [
        (["fly", "--connect", "udp:1.2.3.4:5"], 2, "--connect: say udpin: (listen) or udpout:"),
        (["fly", "--connect", "/dev/ttyS0"], 2, "serial link needs DEVICE:BAUD"),
        (["fly", "--connect", "udpin:127.0.0.1:5", "--udp", "6"], 2, "give either --connect or --udp"),
        (["fly", "--geofence", "1,2,3"], 2, "expected six finite numbers"),
        (["fly", "--max-tilt", "-3"], 2, "must be a number >= 0"),
        (["fly", "--max-tilt", "200"], 2, "max_tilt must be below 180 deg"),
        (["fly", "--geofence", "1,0,0,1,0,1"], 2, "fence minima must be below the maxima"),
        (["fly", "--autopilot", "px4", "--output", "attitude", "--lockstep"], 2, "--lockstep is for sim"),
        (["fly", "--anchor", "there"], 2, "invalid choice: 'there'"),
    ],
)
def test_link_and_envelope_flags(capsys, argv, code, needle):
    rc, _, err = run_cli(capsys, *argv, "--timeout", "0.2")
    assert rc == code and needle in err and "Traceback" not in err, err


def test_version(capsys):
    from quadlink import __version__

    rc, out, _ = run_cli(capsys, "--version")
    assert rc == 0 and out.strip() == f"quadlink {__version__}"


def test_listening_on_all_interfaces_without_signing_is_loud(capsys):
    port = free_port()
    rc, _, err = run_cli(capsys, "fly", "--udp", str(port), "--timeout", "0.2")
    assert rc == 3 and "LISTENING ON ALL INTERFACES (udpin:0.0.0.0:" in err


def test_missing_vehicle_file(capsys, tmp_path):
    rc, _, err = run_cli(capsys, "fly", "--vehicle", str(tmp_path / "nope.toml"), "--timeout", "0.2")
    assert rc == 2 and "vehicle file not found" in err


def test_bad_vehicle_file(capsys, tmp_path):
    f = tmp_path / "v.toml"
    f.write_text("[airframe]\nmass = -1\n")
    rc, _, err = run_cli(capsys, "fly", "--vehicle", str(f), "--timeout", "0.2")
    assert rc == 2 and "mass must be positive" in err and len(err.splitlines()) == 1
    f.write_text("[vehicle]\nmass = 1\n")  # the old table: named, with where its values go now
    rc, _, err = run_cli(capsys, "fly", "--vehicle", str(f), "--timeout", "0.2")
    assert rc == 2 and "[vehicle] table is the old format" in err and "[airframe]" in err


def test_rate_out_of_range(capsys):
    rc, _, err = run_cli(capsys, "fly", "--rate", "5000", "--timeout", "0.2")
    assert rc == 2 and "--rate must be in 10..1000 Hz" in err


def test_port_in_use_is_one_line(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        rc, _, err = run_cli(capsys, "fly", "--udp", str(port), "--host", "127.0.0.1", "--timeout", "0.2")
    assert rc == 1 and f"cannot open udpin:127.0.0.1:{port}: Address already in use" in err
    assert "Traceback" not in err


def test_no_heartbeat(capsys):
    port = free_port()
    rc, _, err = run_cli(
        capsys, "fly", "--udp", str(port), "--host", "127.0.0.1", "--timeout", "0.3", "--quiet"
    )
    assert rc == 3 and f"refused: no vehicle heartbeat on udpin:127.0.0.1:{port} within 0.3 s" in err


@pytest.mark.parametrize("tool", ["compare", "train", "bench"])
def test_offline_tools_dispatch_or_say_not_available(capsys, monkeypatch, tool):
    import importlib

    real = importlib.import_module
    calls = []

    def fake_import(name, *a, **k):
        if name == f"gains.{tool}":

            class Mod:
                @staticmethod
                def main(argv):
                    calls.append(argv)
                    return 0

            return Mod
        return real(name, *a, **k)

    monkeypatch.setattr(cli.importlib, "import_module", fake_import)
    assert cli.main([tool, "--x", "1"]) == 0 and calls == [["--x", "1"]]

    def missing(name, *a, **k):
        if name == f"gains.{tool}":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real(name, *a, **k)

    monkeypatch.setattr(cli.importlib, "import_module", missing)
    rc, _, err = run_cli(capsys, tool)
    assert rc == 2 and f"quadlink {tool}: not available" in err


def _garbage_vehicle(port: int, stop: threading.Event, mode: str) -> None:
    """A peer that sends heartbeats and then only garbage (or nothing) — never real telemetry."""
    veh = FakeVehicle(port)
    rng = np.random.default_rng(1)
    try:
        while not stop.is_set():
            veh.send(veh.heartbeat())
            if mode == "garbage":
                for _ in range(20):
                    veh.raw(rng.bytes(int(rng.integers(1, 200))))
                    veh.raw(b"\xfd" + rng.bytes(40))
            time.sleep(0.02)
    finally:
        veh.close()


@pytest.mark.parametrize("mode", ["garbage", "silent"])
def test_vehicle_that_sends_garbage_or_no_telemetry(tmp_path, mode):
    port = free_port()
    stop = threading.Event()
    th = threading.Thread(target=_garbage_vehicle, args=(port, stop, mode), daemon=True)
    th.start()
    try:
        res = fly(
            FlyConfig(udp=port, host="127.0.0.1", timeout=2.0, quiet=True, output="attitude", lockstep=True),
        )
    finally:
        stop.set()
        th.join(2)
    # It never gets as far as flying: a pre-flight gate (the parameter handshake) refuses, one line.
    assert res.exit_code == 3
    assert "\n" not in res.message
    assert any(k in res.message for k in ("did not confirm", "did not answer")), res.message
    assert res.record is None or len(res.record) == 0
    if mode == "garbage":
        assert res.bad_datagrams > 0


def test_real_autopilots_need_attitude_output(capsys):
    rc, _, err = run_cli(capsys, "fly", "--autopilot", "px4", "--timeout", "0.2")
    assert rc == 2 and "--autopilot px4 accepts --output attitude only" in err


def test_status_line_in_place_on_a_tty_and_periodic_otherwise(caplog):
    import io
    import logging

    from quadlink.fly import StatusLine

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    line = StatusLine(tty, quiet=False, wall_period=0.0)
    for k in range(3):
        line.update(k * 0.5, 0.01 * k, "OFFBOARD")
    line.done()
    text = tty.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and text.count("\n") == 1
    assert "|e_pos| =   0.020 m   mode OFFBOARD" in text

    plain = io.StringIO()
    line = StatusLine(plain, quiet=False, every=5.0)
    with caplog.at_level(logging.INFO, logger="quadlink.fly"):
        for k in range(1001):
            line.update(k * 0.01, 0.0, "OFFBOARD")  # 10 s of vehicle time
    assert plain.getvalue() == ""  # not a tty: log lines, no status line
    assert len([r for r in caplog.records if "mode OFFBOARD" in r.getMessage()]) == 3  # t = 0, 5, 10

    quiet = io.StringIO()
    StatusLine(quiet, quiet=True).update(1.0, 0.0, "OFFBOARD")
    assert quiet.getvalue() == ""


def test_preset_unstable_at_the_rate_is_refused(capsys):
    rc, _, err = run_cli(capsys, "fly", "--preset", "thesis", "--ctrl", "smc", "--timeout", "0.2")
    assert rc == 2 and "unstable at 250 Hz" in err and "channel phi" in err


@pytest.mark.parametrize("command", ["fly", "demo"])
@pytest.mark.parametrize("where", ["file", "proc"])
def test_unusable_log_directory_is_one_line(capsys, tmp_path, command, where):
    """``--log`` naming an existing file, or a place where no directory can be made: one line, exit 2,
    before any vehicle is contacted or started."""
    if where == "file":
        log = tmp_path / "a-file"
        log.write_text("x")
    else:
        log = "/proc/quadlink-nope/x"
    extra = ["--timeout", "0.2"] if command == "fly" else []
    rc, _, err = run_cli(capsys, command, "--log", str(log), *extra)
    assert rc == 2 and f"cannot use log directory {log}" in err, err
    assert "Traceback" not in err and err.count("\n") == 1


def test_attitude_output_checks_only_the_position_channels(capsys):
    """At 40 Hz the digital preset's attitude channels violate T·(μ + k/ε) < 2 (2.5), its position
    channels do not (≤ 0.5): refused with actuator output (and advice to raise --rate, the preset
    already being digital), accepted with attitude output, where φ/θ/ψ run on the vehicle."""
    rc, _, err = run_cli(capsys, "fly", "--ctrl", "smc", "--rate", "40", "--timeout", "0.2")
    assert rc == 2 and "unstable at 40 Hz" in err and "channel phi" in err
    assert "use a higher --rate" in err and "--preset digital" not in err
    port = free_port()
    argv = ["fly", "--ctrl", "smc", "--rate", "40", "--output", "attitude", "--timeout", "0.2"]
    rc, _, err = run_cli(capsys, *argv, "--udp", str(port), "--host", "127.0.0.1", "--quiet")
    assert rc == 3 and "no vehicle heartbeat" in err  # got past the stability check
    rc, _, err = run_cli(capsys, "fly", "--preset", "thesis", "--ctrl", "smc", "--output", "attitude")
    assert rc == 2 and "channel z" in err and "use --preset digital" in err  # not phi (484)


def test_attitude_mode_table_marks_the_torques_not_sent():
    from quadlink.control.api import AttitudeCommand, ControlOutput
    from quadlink.metrics import compute_metrics, format_metrics
    from quadlink.record import FlightRecord

    att = AttitudeCommand(0.0, 0.0, 0.0, 10.8)
    out = ControlOutput(np.array([10.8, 0.01, -0.02, 0.0]), att, {"gains": np.zeros(6)})

    class Ref:
        pos, vel, acc = (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        yaw = yaw_rate = yaw_acc = 0.0

    tables = {}
    for output in ("actuator", "attitude"):
        rec = FlightRecord(meta={"output": output})
        for k in range(10):
            rec.append(0.004 * k, np.zeros(12), Ref, out)
        tables[output] = format_metrics(compute_metrics(rec))
    assert "n/a" not in tables["actuator"]
    rows = [ln for ln in tables["attitude"].splitlines() if ln.split()[1:2] in (["U2"], ["U3"], ["U4"])]
    assert len(rows) == 3 and all(ln.split()[2:] == ["n/a"] * 3 for ln in rows)
    assert "torques computed by the vehicle's inner loop" in tables["attitude"]
