"""Shared helpers of the flight tests (tests/test_fly_*.py): vehicle processes on 127.0.0.1 with any
``--out`` form, in-process ``quadlink.fly`` flights and ``quadlink fly`` processes, a pseudo-terminal
"serial" cable, and readers for what a flight leaves behind.  Everything real: sim-vehicle is its own
process, the sockets and ptys are the kernel's.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import pty
import select
import signal
import subprocess
import sys
import termios
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from vehicle_proc import REPO, Link, free_udp_port, stop_vehicle

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from quadlink.fly import FlyConfig, FlyResult, fly  # noqa: E402

ENV = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
#: A short flight: the hover take-off's first 3 s (z ≈ 1.4 m), then LAND.
SHORT = {"ctrl": "asmc", "traj": "hover", "duration": 3.0}


# ---------------------------------------------------------------------------- vehicle features
# A test that needs a vehicle feature of contract C3 is marked ``@needs("feature")``: while the
# vehicle in this checkout lacks it the test is an expected failure that is not run (it could only
# wait for time-outs); once the vehicle has it the mark is inert and the test must pass.  Features are
# read from ``sim-vehicle --help`` (flags) and from the vehicle's modules (behaviour).
#: feature -> (what must appear in ``sim-vehicle --help``, or a module file) and the contract item
FEATURES = {
    "out_forms": ("udpin:", "C3.1 --out udpin/tcpin/tcp/serial"),
    "personalities": ("--personality", "C3.8 --personality px4|ardupilot"),
    "fail": ("--fail", "C3.5 --fail estimate|mode-confirm"),
    "max_stream_rate": ("--max-stream-rate", "C3.5 --max-stream-rate"),
    "truth_log": ("--truth-log", "C3.9 --truth-log"),
    "lockstep_owner": ("file:sim_vehicle/autopilot.py", "C3.3 stream owner, idempotent resend"),
    "safety": ("file:sim_vehicle/autopilot.py", "C3.6/C3.7 crash model, actuator staleness, locks"),
}


@functools.cache
def _help_text() -> str:
    out = subprocess.run(
        [sys.executable, "-m", "sim_vehicle", "--help"], capture_output=True, text=True, timeout=60, cwd=REPO
    )
    return out.stdout


def has(feature: str) -> bool:
    probe, _ = FEATURES[feature]
    if probe.startswith("file:"):
        return (REPO / probe[5:]).exists()
    return probe in _help_text()


def needs(*features: str):
    """Expected failure (not run) while the vehicle lacks any of ``features``."""
    missing = [f for f in features if not has(f)]
    reason = "needs vehicle " + ", ".join(FEATURES[f][1] for f in missing)
    return pytest.mark.xfail(bool(missing), reason=reason, strict=True, run=not missing)


# ---------------------------------------------------------------------------- processes and links
def free_tcp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def spawn_vehicle(*args: str) -> subprocess.Popen:
    """``python -m sim_vehicle *args`` as its own process (stdout/stderr captured)."""
    cmd = [sys.executable, "-m", "sim_vehicle", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)


class VehicleRun:
    """A running vehicle: ``proc``, the UDP ``ports`` it sends to, and after the ``with`` block its
    stdout (``output``, with the exit counters)."""

    def __init__(self, proc: subprocess.Popen, ports: list[int]) -> None:
        self.proc = proc
        self.ports = ports
        self.output = ""

    @property
    def url(self) -> str:
        """Where quadlink listens for this vehicle (its first output)."""
        return f"udpin:127.0.0.1:{self.ports[0]}"


@contextlib.contextmanager
def vehicle(*args: str, outs: int = 1) -> Iterator[VehicleRun]:
    """A vehicle sending to ``outs`` free UDP ports of 127.0.0.1 (the first for quadlink, the others
    for observers and strangers); always stopped, its stdout kept in ``.output``."""
    ports = [free_udp_port() for _ in range(outs)]
    out_args = [a for p in ports for a in ("--out", f"udp:127.0.0.1:{p}")]
    run = VehicleRun(spawn_vehicle(*out_args, *args), ports)
    try:
        yield run
    finally:
        run.output = stop_vehicle(run.proc)


def config(connect: str, log_dir: Path | None = None, lockstep: bool = True, **kw) -> FlyConfig:
    """A quiet flight config for tests (long first-heartbeat wait: the vehicle may be compiling)."""
    base = {
        "connect": connect,
        "log_dir": None if log_dir is None else str(log_dir),
        "timeout": 60.0,
        "quiet": True,
        "lockstep": True if lockstep else None,
        # lockstep results do not depend on wall time; the longer lost timeout only keeps a stall of
        # this shared machine from ending a flight (the lost path has its own test)
        "lost_timeout": 2.0 if lockstep else 0.5,
        "plots": False,
        **SHORT,
    }
    base.update(kw)
    return FlyConfig(**base)


def fly_quiet(cfg: FlyConfig) -> FlyResult:
    return fly(cfg, out=io.StringIO())


def quadlink_fly(*args: str) -> subprocess.Popen:
    """``python -m quadlink fly *args`` as its own process (text pipes)."""
    cmd = [sys.executable, "-m", "quadlink", "fly", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)


def outcome(log_dir: Path) -> dict:
    """The outcome recorded in a flight log's metrics.json."""
    return json.loads((log_dir / "metrics.json").read_text())["outcome"]


def tlog_messages(path: Path) -> list:
    """Every message of a .tlog (mavutil reads it to the end: a truncated last frame would be lost)."""
    log = mavutil.mavlink_connection(str(path))
    msgs = []
    while (m := log.recv_match()) is not None:
        msgs.append(m)
    return msgs


def wait_for(cond, timeout: float, what: str, poll: float = 0.05) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(poll)


class Watcher:
    """A MAVLink observer on one of the vehicle's outputs, recording (wall, message) in a thread, and
    able to send as a *stranger* (sysid 255, a GCS)."""

    def __init__(self, port: int, sysid: int = 255) -> None:
        self.link = Link(port, sysid=sysid)
        self.link.sysid = 1  # commands target the vehicle (system 1)
        self.log: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for item in self.link.drain():
                self.log.append(item)
            time.sleep(0.005)

    def messages(self, mtype: str) -> list:
        return [m for _t, m in list(self.log) if m.get_type() == mtype]

    def wait(self, cond, timeout: float, what: str):
        """The first logged message satisfying ``cond`` (waits up to ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            log = list(self.log)
            for _t, m in log[seen:]:
                if cond(m):
                    return m
            seen = len(log)
            time.sleep(0.01)
        raise AssertionError(f"timed out waiting for {what}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.link.close()

    def max_tilt(self) -> float:
        """Largest tilt acos(cos roll · cos pitch) [rad] seen in ATTITUDE."""
        att = self.messages("ATTITUDE")
        if not att:
            return 0.0
        return max(float(np.arccos(np.clip(np.cos(a.roll) * np.cos(a.pitch), -1, 1))) for a in att)


class PtyCable:
    """Two pseudo-terminal pairs with the test relaying bytes between their masters: a "serial
    cable" between the device paths :attr:`a` and :attr:`b` (both raw, like a UART)."""

    def __init__(self) -> None:
        self._m1, s1 = pty.openpty()
        self._m2, s2 = pty.openpty()
        for fd in (s1, s2):
            tty.setraw(fd, termios.TCSANOW)
        self.a, self.b = os.ttyname(s1), os.ttyname(s2)
        self._slaves = (s1, s2)  # kept open so the masters never see EOF between users
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._relay, daemon=True)
        self._thread.start()

    def _relay(self) -> None:
        pair = {self._m1: self._m2, self._m2: self._m1}
        while not self._stop.is_set():
            r, _, _ = select.select(list(pair), [], [], 0.05)
            for fd in r:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    continue
                self.bytes += len(data)
                with contextlib.suppress(OSError):
                    os.write(pair[fd], data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        for fd in (self._m1, self._m2, *self._slaves):
            with contextlib.suppress(OSError):
                os.close(fd)


def send_signal_when(
    proc: subprocess.Popen, path: Path, min_bytes: int, sig: int, timeout: float = 90
) -> None:
    """Wait until ``path`` (a growing .tlog) has ``min_bytes``, then send ``sig`` to ``proc``."""
    wait_for(
        lambda: (path.exists() and path.stat().st_size >= min_bytes) or proc.poll() is not None,
        timeout,
        f"{path} to reach {min_bytes} bytes",
    )
    assert proc.poll() is None, f"quadlink exited early: {proc.communicate()}"
    proc.send_signal(sig)


def children_of(pid: int) -> list[int]:
    """Child process ids of ``pid`` (Linux /proc)."""
    out: list[int] = []
    with contextlib.suppress(OSError):
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(x) for x in f.read().split()]
    return out


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with contextlib.suppress(OSError), open(f"/proc/{pid}/stat") as f:
        return f.read().split()[2] != "Z"
    return True


def kill_quietly(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)


def test_pty_cable_carries_bytes_both_ways():
    cable = PtyCable()
    try:
        fa, fb = os.open(cable.a, os.O_RDWR | os.O_NOCTTY), os.open(cable.b, os.O_RDWR | os.O_NOCTTY)
        os.write(fa, b"\xfd\x00hello")
        wait_for(lambda: select.select([fb], [], [], 0)[0] != [], 2, "bytes at b")
        assert os.read(fb, 100) == b"\xfd\x00hello"
        os.write(fb, b"back")
        wait_for(lambda: select.select([fa], [], [], 0)[0] != [], 2, "bytes at a")
        assert os.read(fa, 100) == b"back"
        os.close(fa)
        os.close(fb)
    finally:
        cable.close()
