"""quadlink/link.py against a scripted MAVLink peer on real UDP sockets (no vehicle process)."""

from __future__ import annotations

import math
import os
import socket
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from quadlink import frames, link  # noqa: E402
from quadlink.control.api import AttitudeCommand, ControlOutput  # noqa: E402
from quadlink.model import NominalModel  # noqa: E402


class FakeVehicle:
    """A MAVLink peer on 127.0.0.1 that sends what the test tells it to (sysid 1, compid 1)."""

    def __init__(self, port: int, sysid: int = 1, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(1.0)
        self.dest = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.rx = mavlink.MAVLink(None, 255, 0)

    def send(self, *msgs) -> None:
        self.sock.sendto(b"".join(m.pack(self.mav) for m in msgs), self.dest)
        self.mav.seq = (self.mav.seq + len(msgs)) % 256

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def heartbeat(self, custom_mode: int = 0, armed: bool = False):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        )
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base, custom_mode, 4
        )

    def state(self, ms: int, s: np.ndarray):
        n = frames.ned_state_from_model(s)
        return (
            self.mav.attitude_encode(ms, n.roll, n.pitch, n.yaw, n.p, n.q, n.r),
            self.mav.local_position_ned_encode(ms, *n.pos, *n.vel),
        )

    def recv(self) -> list:
        data, _ = self.sock.recvfrom(65535)
        return self.rx.parse_buffer(data) or []

    def close(self) -> None:
        self.sock.close()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def pair(tmp_path):
    port = free_port()
    session = link.MavlinkSession(port, "127.0.0.1", tlog=tmp_path / "t.tlog")
    veh = FakeVehicle(port)
    yield session, veh
    session.close()
    veh.close()


def test_heartbeat_timeout_is_a_clean_error():
    with link.MavlinkSession(free_port(), "127.0.0.1") as s:
        t0 = time.monotonic()
        with pytest.raises(link.NoHeartbeatError, match="no vehicle heartbeat"):
            s.wait_heartbeat(0.3)
        assert time.monotonic() - t0 < 1.0


def test_observe_converts_frames_and_requires_fresh_time(pair):
    session, veh = pair
    veh.send(veh.heartbeat())
    info = session.wait_heartbeat(1.0)
    assert (info.sysid, info.compid) == (1, 1)
    port = link.MavlinkPort(session, "attitude", NominalModel(), lost_timeout=0.3)
    s = np.array([1.0, 0.1, -2.0, 0.2, 3.0, -0.3, 0.1, 0.01, -0.2, 0.02, 0.5, 0.03])
    veh.send(*veh.state(1000, s))
    obs = port.observe()
    assert obs.t == 1.0
    np.testing.assert_allclose(obs.state, s, atol=1e-5)  # float32 on the wire
    # The same time stamp again is not fresh: the port waits, then reports the vehicle lost.
    veh.send(*veh.state(1000, s))
    with pytest.raises(link.VehicleLostError, match="vehicle lost"):
        port.observe()
    # Only ATTITUDE newer is not enough either: both halves of the pair must be fresh.
    veh.send(veh.state(1004, s)[0])
    with pytest.raises(link.VehicleLostError):
        port.observe()
    veh.send(veh.state(1004, s)[1])
    assert port.observe().t == pytest.approx(1.004)


def test_garbage_other_systems_and_nan_are_dropped(pair):
    session, veh = pair
    veh.send(veh.heartbeat())
    session.wait_heartbeat(1.0)
    port = link.MavlinkPort(session, "attitude", NominalModel(), lost_timeout=0.3)
    rng = np.random.default_rng(0)
    good = veh.state(2000, np.zeros(12))
    for _ in range(200):
        blob = bytearray(good[0].pack(veh.mav))
        blob[rng.integers(len(blob))] ^= 0xFF
        veh.raw(bytes(blob))
        veh.raw(rng.bytes(int(rng.integers(1, 300))))
    other = FakeVehicle(session.sock.getsockname()[1], sysid=7)
    other.send(*other.state(5000, np.ones(12)))
    other.close()
    veh.send(*good)
    obs = port.observe()
    assert obs.t == 2.0 and np.all(obs.state == 0.0)
    assert session.bad_datagrams > 0
    veh.send(*veh.state(2004, np.full(12, np.nan)))
    with pytest.raises(link.VehicleLostError, match="non-finite"):
        port.observe()


def test_actuator_setpoint_scaling_and_signs(pair):
    session, veh = pair
    veh.send(veh.heartbeat())
    session.wait_heartbeat(1.0)
    scales = link.ActuatorScales(21.58, 1.0, 1.0, 0.1)
    port = link.MavlinkPort(session, "actuator", NominalModel(), scales=scales)

    port.actuate(ControlOutput(np.array([10.79, 0.5, 0.25, 0.05]), None))
    (msg,) = veh.recv()
    assert msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    assert (msg.target_system, msg.target_component, msg.group_mlx) == (1, 1, 0)
    c = msg.controls
    assert c[3] == pytest.approx(0.5, rel=1e-6)  # thrust 10.79 / 21.58
    assert c[0] == pytest.approx(0.5, rel=1e-6)  # roll torque: same sign in FLU and FRD
    assert c[1] == pytest.approx(-0.25, rel=1e-6)  # pitch torque flips (FLU y left → FRD y right)
    assert c[2] == pytest.approx(-0.5, rel=1e-6)  # yaw torque flips (z up → z down)
    # controls order: roll, pitch, yaw torque, thrust; saturated, non-finite → 0.
    wild = link.actuator_controls(np.array([1e9, -1e9, math.nan, math.inf]), scales)
    assert wild[:4] == [-1.0, 0.0, 0.0, 1.0]


def test_attitude_setpoint_quaternion_and_thrust(pair):
    session, veh = pair
    veh.send(veh.heartbeat())
    session.wait_heartbeat(1.0)
    model = NominalModel()
    port = link.MavlinkPort(session, "attitude", model)

    port.actuate(ControlOutput(None, AttitudeCommand(0.1, 0.2, 0.3, model.hover_thrust)))
    (msg,) = veh.recv()
    assert msg.get_type() == "SET_ATTITUDE_TARGET"
    assert msg.type_mask == link.ATTITUDE_IGNORE_RATES
    np.testing.assert_allclose(msg.q, frames.ned_quat_from_model(0.1, 0.2, 0.3), atol=1e-6)
    assert msg.thrust == pytest.approx(model.hover_thrust / model.max_thrust, rel=1e-6)
    roll, pitch, yaw = frames.euler_from_quat(msg.q)
    assert (roll, pitch, yaw) == pytest.approx((0.1, -0.2, -0.3), abs=1e-6)


def test_lockstep_port_resends_last_setpoint_to_advance_the_clock(pair):
    session, veh = pair
    veh.send(veh.heartbeat())
    session.wait_heartbeat(1.0)
    port = link.MavlinkPort(session, "attitude", NominalModel(), lockstep=True, lost_timeout=0.3)
    port.actuate_idle()
    assert veh.recv()[0].get_type() == "SET_ATTITUDE_TARGET"
    veh.send(*veh.state(4, np.zeros(12)))
    port.observe()
    # No setpoint since that observation: observe() re-sends the last one (one setpoint per step).
    with pytest.raises(link.VehicleLostError):
        port.observe()
    assert veh.recv()[0].get_type() == "SET_ATTITUDE_TARGET"


def test_commands_params_and_ack_handling(pair):
    session, veh = pair
    veh.send(veh.heartbeat())
    session.wait_heartbeat(1.0)
    veh.sock.settimeout(0.05)
    with pytest.raises(link.CommandFailedError, match="did not acknowledge"):
        session.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout=0.05, retries=2)
    # A DENIED acknowledgement (queued before the request is read) makes require() fail clearly.
    veh.send(veh.mav.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_DENIED, 0, 0, 1, 191))
    with pytest.raises(link.CommandFailedError, match="rejected mode OFFBOARD: MAV_RESULT_DENIED"):
        session.set_mode(link.MODE_OFFBOARD, timeout=0.2, retries=1)
    veh.send(
        veh.mav.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191)
    )
    session.set_mode(link.MODE_LAND, timeout=0.2, retries=1)
    veh.send(veh.mav.param_value_encode(b"SIM_U1_MAX", 21.5, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0))
    assert session.param_read("SIM_U1_MAX", timeout=0.2, retries=1) == pytest.approx(21.5)
    with pytest.raises(link.CommandFailedError, match="SIM_NOPE"):
        session.param_read("SIM_NOPE", timeout=0.05, retries=1)


def test_signing_outgoing_signed_incoming_unsigned_rejected(tmp_path):
    key = link.signing_key_bytes("correct horse")
    assert key == link.signing_key_bytes("correct horse") and len(key) == 32
    assert link.signing_key_bytes("ab" * 32) == bytes.fromhex("ab" * 32)
    port = free_port()
    with link.MavlinkSession(port, "127.0.0.1", signing_key=key) as session:
        unsigned = FakeVehicle(port)
        unsigned.send(unsigned.heartbeat())
        with pytest.raises(link.NoHeartbeatError):
            session.wait_heartbeat(0.3)
        signed = FakeVehicle(port, key=key)
        signed.send(signed.heartbeat())
        session.wait_heartbeat(1.0)
        session.send(session.mav.heartbeat_encode(18, 8, 0, 0, 4))
        raw, _ = signed.sock.recvfrom(65535)
        assert raw[2] & mavlink.MAVLINK_IFLAG_SIGNED  # incompat_flags: signed
        assert signed.rx.parse_buffer(raw)[0].get_type() == "HEARTBEAT"
        unsigned.close()
        signed.close()


def test_tlog_is_readable_by_mavutil(pair, tmp_path):
    session, veh = pair
    veh.send(veh.heartbeat())
    session.wait_heartbeat(1.0)
    port = link.MavlinkPort(session, "attitude", NominalModel())
    for k in range(1, 6):
        veh.send(*veh.state(4 * k, np.zeros(12)))
        port.observe()
        port.actuate_idle()
    session.close()
    log = mavutil.mavlink_connection(str(tmp_path / "t.tlog"))
    types = []
    while (m := log.recv_match()) is not None:
        types.append(m.get_type())
    assert types.count("ATTITUDE") == 5 and types.count("SET_ATTITUDE_TARGET") == 5
    assert types[0] == "HEARTBEAT"


def test_autopilot_mode_numbers():
    px4, ap, sim = link.AUTOPILOTS["px4"], link.AUTOPILOTS["ardupilot"], link.AUTOPILOTS["sim"]
    # PX4 HEARTBEAT.custom_mode packs main mode in byte 2 and sub mode in byte 3 (px4_custom_mode.h).
    assert px4.is_offboard(6 << 16) and not px4.is_offboard(4 << 16 | 6 << 24)
    assert px4.decode(6 << 16) == "OFFBOARD" and px4.land == (4, 6) and px4.arm_first
    assert ap.offboard == (20, 0) and ap.land == (9, 0) and ap.is_offboard(20) and ap.decode(9) == "LAND"
    assert sim.is_offboard(link.MODE_OFFBOARD) and sim.decode(link.MODE_FAILSAFE_HOVER) == "FAILSAFE"
    assert not sim.is_offboard(None) and sim.decode(None) == "?"


def test_tlog_write_error_stops_the_log_not_the_flight(tmp_path):
    """A failing .tlog write (disk full) is remembered and ends the log; it never raises into the loop."""

    class Full:
        def write(self, data):
            raise OSError(28, "No space left on device")

        def close(self):
            pass

    w = link.TlogWriter(tmp_path / "t.tlog")
    w._f.close()
    w._f = Full()
    w.write(b"abc")
    w.write(b"def")  # after the first error: nothing happens
    assert isinstance(w.error, OSError) and w.error.errno == 28
    w.close()
