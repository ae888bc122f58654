"""Start ``sim-vehicle`` as a real process for integration tests, and talk to it with pymavlink.

``start_vehicle(*args) -> (proc, port)`` launches ``python -m sim_vehicle --out udp:127.0.0.1:PORT
*args`` with a free PORT for the test to listen on (``udpin:127.0.0.1:PORT``); ``stop_vehicle(proc)``
ends it (SIGINT, then kill) and returns its stdout.  :class:`Link` is a thin pymavlink helper (with
:meth:`Link.step`, one lockstep step as the contract has it); :class:`Peer` is another MAVLink
sender on its own UDP socket (a second GCS, a stranger) with its own parser.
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
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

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
        self.skipped: list = []  # messages :meth:`step` passed over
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

    def set_param(self, name: str, value: float, timeout: float = 5.0) -> float:
        """PARAM_SET; returns the value the vehicle echoes (unchanged if it refused)."""
        self.mav.param_set_send(self.sysid, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        m = self.recv("PARAM_VALUE", timeout, cond=lambda m: m.param_id == name)
        assert m is not None, f"no PARAM_VALUE for {name}"
        return m.param_value

    #: time_boot_ms of the last lockstep reply (the stamp of the next setpoint).
    last_ms = 0

    def step(self, thrust: float = 0.0, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, timeout=5.0):
        """One lockstep step: SET_ACTUATOR_CONTROL_TARGET stamped with the last reply's time, then the
        LOCAL_POSITION_NED of the new instant (None if none came within ``timeout``)."""
        self.mav.set_actuator_control_target_send(
            self.last_ms * 1000, 0, self.sysid, 1, [roll, pitch, yaw, thrust, 0, 0, 0, 0]
        )
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                _t, m = self.queue.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            if m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms > self.last_ms:
                self.last_ms = m.time_boot_ms
                return m
            self.skipped.append(m)
        return None

    def texts(self) -> list[str]:
        """STATUSTEXTs skipped by :meth:`step` and queued since (both consumed)."""
        msgs = self.skipped + [m for _t, m in self.drain()]
        self.skipped = []
        return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


class Peer:
    """Another MAVLink sender on its own UDP socket (sysid / compid of its own) talking to ``address``."""

    def __init__(self, address: tuple[str, int], sysid: int = 255, compid: int = 190) -> None:
        self.address = address
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def send(self, msg) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), self.address)
        self.mav.seq = (self.mav.seq + 1) % 256

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def messages(self, seconds: float) -> list:
        """Everything received within ``seconds`` wall seconds."""
        out: list = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                continue
            out += [m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        return out

    def recv(self, mtype: str, timeout: float = 3.0, cond=None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.messages(0.05):
                if m.get_type() == mtype and (cond is None or cond(m)):
                    return m
        return None

    def close(self) -> None:
        self.sock.close()
