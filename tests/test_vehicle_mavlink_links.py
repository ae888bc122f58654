"""Every ``--out`` form against the real vehicle process: udpin, tcpin, tcp (client) and a serial
link over a pseudo-terminal pair; each carries a signed or unsigned MAVLink 2 conversation (HEARTBEAT
in, ARM command answered), byte streams through a streaming parser."""

from __future__ import annotations

import hashlib
import os
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_proc import REPO, exit_counters, free_udp_port, stop_vehicle

M = mavlink


def _start(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "sim_vehicle", "--speedup", "1", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class StreamEnd:
    """This side of a byte-stream link: write frames, parse whatever arrives, in pieces."""

    def __init__(self, read, write) -> None:
        self._read, self._write = read, write
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.messages: list = []

    def send(self, msg) -> None:
        self._write(bytes(msg.pack(self.mav)))
        self.mav.seq = (self.mav.seq + 1) % 256

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            data = self._read()
            if data:
                # feed in small pieces: frames straddle reads on a stream
                for i in range(0, len(data), 7):
                    self.messages += [m for m in (self.parser.parse_buffer(data[i : i + 7]) or [])]
            else:
                time.sleep(0.005)

    def wait(self, mtype: str, timeout: float = 15.0, cond=None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.messages:
                if m.get_type() == mtype and (cond is None or cond(m)):
                    self.messages.remove(m)
                    return m
            self.pump(0.05)
        return None


def _conversation(end: StreamEnd) -> None:
    hb = end.wait("HEARTBEAT")
    assert hb is not None and hb.get_srcSystem() == 1
    end.send(end.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    end.send(end.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    ack = end.wait("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert end.wait("ATTITUDE") is not None
    bad = [m for m in end.messages if m.get_type() == "BAD_DATA"]
    assert not bad, bad[:3]  # the streaming parser never lost a frame boundary


def _nonblocking_socket_end(sock: socket.socket) -> StreamEnd:
    sock.setblocking(False)

    def read() -> bytes:
        try:
            return sock.recv(65536)
        except BlockingIOError:
            return b""

    return StreamEnd(read, sock.sendall)


def test_udpin_answers_any_sender():
    port = free_udp_port()
    proc = _start("--out", f"udpin:127.0.0.1:{port}")
    try:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        parser = mavlink.MAVLink(None)
        got = None
        end = time.monotonic() + 20.0
        while got is None and time.monotonic() < end:  # a udpin vehicle is silent until spoken to
            s.sendto(
                bytes(mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)),
                ("127.0.0.1", port),
            )
            s.settimeout(0.5)
            try:
                data, _ = s.recvfrom(65535)
            except TimeoutError:
                continue
            got = next((m for m in parser.parse_buffer(data) or [] if m.get_type() == "HEARTBEAT"), None)
        assert got is not None and got.autopilot == M.MAV_AUTOPILOT_GENERIC
        s.close()
    finally:
        stop_vehicle(proc)


def test_tcpin_serves_a_signed_tcp_client():
    port = _free_tcp_port()
    proc = _start("--out", f"tcpin:127.0.0.1:{port}", "--signing-key", "tcp secret")
    try:
        sock = None
        end = time.monotonic() + 20.0
        while sock is None and time.monotonic() < end:
            try:
                sock = socket.create_connection(("127.0.0.1", port), timeout=1.0)
            except OSError:
                time.sleep(0.2)
        assert sock is not None, "vehicle never listened"
        end = _nonblocking_socket_end(sock)
        key = hashlib.sha256(b"tcp secret").digest()
        for mav in (end.mav, end.parser):
            mav.signing.secret_key = key
            mav.signing.link_id = 1
            mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        end.mav.signing.sign_outgoing = True
        end.parser.signing.allow_unsigned_callback = lambda _mav, _msgid: False
        _conversation(end)
        sock.close()
    finally:
        out = stop_vehicle(proc)
    counters = exit_counters(out)
    assert counters["received"]["COMMAND_LONG"] == 1 and counters["rejected_total"] == 0, counters


def test_tcp_client_connects_and_reconnects():
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(20.0)
    port = server.getsockname()[1]
    proc = _start("--out", f"tcp:127.0.0.1:{port}")
    try:
        conn, _ = server.accept()
        _conversation(_nonblocking_socket_end(conn))
        conn.close()  # the companion goes away: the vehicle reconnects
        conn2, _ = server.accept()
        end = _nonblocking_socket_end(conn2)
        assert end.wait("HEARTBEAT") is not None
        conn2.close()
    finally:
        stop_vehicle(proc)
        server.close()


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_serial_link_over_a_pseudo_terminal():
    import tty

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    path = os.ttyname(slave)
    proc = _start("--out", f"serial:{path}:921600")
    try:
        os.set_blocking(master, False)

        def read() -> bytes:
            try:
                return os.read(master, 65536)
            except BlockingIOError:
                return b""

        def write(data: bytes) -> None:
            os.write(master, data)

        _conversation(StreamEnd(read, write))
    finally:
        out = stop_vehicle(proc)
        os.close(master)
        os.close(slave)
    counters = exit_counters(out)
    assert counters["received"]["COMMAND_LONG"] == 1 and counters["rejected_total"] == 0, counters


def test_bad_connection_strings_are_one_line():
    for text, needle in (
        ("tcpin:nohost.invalid:5760", "cannot resolve"),
        ("udp:127.0.0.1:notaport", "bad port"),
        ("serial:/dev/ttyNOPE:fast", "bad baud"),
        ("carrier-pigeon", "unknown connection"),
    ):
        r = subprocess.run(
            [sys.executable, "-m", "sim_vehicle", "--out", text],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=60,
        )
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, (text, r.stderr)
    r = subprocess.run(
        [sys.executable, "-m", "sim_vehicle", "--out", "serial:/dev/ttyNOPE0:57600"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
    )
    assert r.returncode == 2 and "cannot open" in r.stderr and "Traceback" not in r.stderr, r.stderr
