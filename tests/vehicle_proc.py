"""Start ``sim-vehicle`` as a real process for integration tests, and talk to it with pymavlink.

``start_vehicle(*args) -> (proc, port)`` launches ``python -m sim_vehicle --out udp:127.0.0.1:PORT
*args`` with a free PORT for the test to listen on (``udpin:127.0.0.1:PORT``); ``stop_vehicle(proc)``
ends it (SIGINT, then kill) and returns its stdout.  :class:`Link` is a thin pymavlink helper.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
COMPANION_COMPID = 191


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_vehicle(*args: str, port: int | None = None) -> tuple[subprocess.Popen, int]:
    """Launch the vehicle sending to 127.0.0.1:``port`` (a free port if None) → (process, port)."""
    port = free_udp_port() if port is None else port
    cmd = [sys.executable, "-m", "sim_vehicle", "--out", f"udp:127.0.0.1:{port}", *args]
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    return proc, port


def stop_vehicle(proc: subprocess.Popen, timeout: float = 10.0) -> str:
    """SIGINT the vehicle, wait, kill if needed; returns everything it printed on stdout."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _err = proc.communicate()
    return out or ""


def exit_counters(stdout: str) -> dict:
    """The counters JSON the vehicle prints on exit."""
    for line in stdout.splitlines():
        if line.startswith("sim-vehicle: counters "):
            return json.loads(line[len("sim-vehicle: counters ") :])
    raise AssertionError(f"no counters line in vehicle output: {stdout[-500:]!r}")


class Link:
    """A companion-computer-side pymavlink connection listening on ``port``.

    A reader thread drains the socket continuously into a queue (the vehicle streams ~700 messages/s
    by default, more than a default UDP receive buffer holds while a test sleeps).
    """

    def __init__(self, port: int, sysid: int = 1, signing_key: bytes | None = None) -> None:
        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=sysid, source_component=COMPANION_COMPID
        )
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.mav = self.conn.mav
        self.queue: queue.Queue = queue.Queue()
        self._running = True
        self._thread = threading.Thread(target=self._reader, daemon=True)
        self._thread.start()

    def _reader(self) -> None:
        while self._running:
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.05)
            except OSError:
                if not self._running:
                    return
                continue
            if m is not None and m.get_type() != "BAD_DATA":
                self.queue.put((time.monotonic(), m))

    @property
    def vehicle_address(self) -> tuple[str, int] | None:
        """Where the vehicle's datagrams come from (its socket)."""
        clients = getattr(self.conn, "clients", None)
        if clients:
            return next(iter(clients))
        return getattr(self.conn, "last_address", None)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self.conn.close()

    def drain(self) -> list:
        """Every message received so far, as (wall time, message)."""
        out = []
        while True:
            try:
                out.append(self.queue.get_nowait())
            except queue.Empty:
                return out

    def recv(self, types: str | list[str] | None = None, timeout: float = 5.0, cond=None):
        """Next message of ``types`` (satisfying ``cond``) within ``timeout`` wall seconds, or None."""
        if isinstance(types, str):
            types = [types]
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                _t, m = self.queue.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            if (types is None or m.get_type() in types) and (cond is None or cond(m)):
                return m

    def wait_ready(self, timeout: float = 30.0):
        """Wait for the first HEARTBEAT (the vehicle JIT-compiles its physics on a cold start)."""
        hb = self.recv("HEARTBEAT", timeout)
        assert hb is not None, "no HEARTBEAT from the vehicle"
        return hb

    def command(self, command: int, *params: float, timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.sysid, 1, command, 0, *p)
        return self.recv("COMMAND_ACK", timeout, cond=lambda m: m.command == command)

    def arm(self, arm: bool = True, force: bool = False, timeout: float = 5.0):
        p2 = 21196.0 if force else 0.0
        return self.command(
            mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, p2, timeout=timeout
        )

    def set_mode(self, custom_mode: int):
        flag = mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, flag, float(custom_mode))

    def set_rate(self, msg_id: int, hz: float):
        interval = -1.0 if hz <= 0 else 1e6 / hz
        return self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval)

    def actuators(self, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, thrust: float = 0.0) -> None:
        self.mav.set_actuator_control_target_send(0, 0, self.sysid, 1, [roll, pitch, yaw, thrust, 0, 0, 0, 0])

    def param(self, name: str, timeout: float = 5.0) -> float:
        self.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
        m = self.recv("PARAM_VALUE", timeout, cond=lambda m: m.param_id == name)
        assert m is not None, f"no PARAM_VALUE for {name}"
        return m.param_value
