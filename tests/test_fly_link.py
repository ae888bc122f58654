"""quadlink/link/ against scripted MAVLink peers on real sockets (no vehicle process), and its pure
parts (endpoint, codec, time guard, monitor, envelope, anchor, profiles) on their own."""

from __future__ import annotations

import math
import os
import socket
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from quadlink import frames, link, profiles  # noqa: E402
from quadlink.control.api import AttitudeCommand, ControlOutput  # noqa: E402
from quadlink.link import monitor as mon  # noqa: E402
from quadlink.link.codec import Codec  # noqa: E402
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

    def heartbeat(self, custom_mode: int = 0, armed: bool = False, status: int = 4):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        )
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base, custom_mode, status
        )

    def state(self, ms: int, s: np.ndarray):
        n = frames.ned_state_from_model(s)
        return (
            self.mav.attitude_encode(ms, n.roll, n.pitch, n.yaw, n.p, n.q, n.r),
            self.mav.local_position_ned_encode(ms, *n.pos, *n.vel),
        )

    def recv(self, skip_heartbeats: bool = True) -> list:
        while True:
            data, _ = self.sock.recvfrom(65535)
            msgs = self.rx.parse_buffer(data) or []
            if not skip_heartbeats or any(m.get_type() != "HEARTBEAT" for m in msgs):
                return [m for m in msgs if m.get_type() != "HEARTBEAT"] if skip_heartbeats else msgs

    def close(self) -> None:
        self.sock.close()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listen(port: int, **kw) -> link.MavlinkConnection:
    return link.MavlinkConnection(link.Endpoint("udpin", "127.0.0.1", port), **kw)


@pytest.fixture
def pair(tmp_path):
    port = free_port()
    conn = listen(port, tlog=tmp_path / "t.tlog")
    veh = FakeVehicle(port)
    yield conn, veh
    conn.close()
    veh.close()


def connected(pair):
    conn, veh = pair
    veh.send(veh.heartbeat())
    conn.wait_heartbeat(1.0)
    return conn, veh


# ---------------------------------------------------------------------------- endpoint
@pytest.mark.parametrize(
    ("text", "scheme", "host", "port"),
    [
        ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
        ("udpout:192.168.1.5:14550", "udpout", "192.168.1.5", 14550),
        ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
        ("tcpin:0.0.0.0:5760", "tcpin", "0.0.0.0", 5760),
        ("/dev/ttyAMA0:921600", "serial", "/dev/ttyAMA0", 921600),
        ("serial:/dev/ttyUSB0:57600", "serial", "/dev/ttyUSB0", 57600),
    ],
)
def test_connection_strings(text, scheme, host, port):
    e = link.parse_endpoint(text)
    assert (e.scheme, e.host, e.port) == (scheme, host, port)
    assert e.is_stream == (scheme in ("tcp", "tcpin", "serial"))
    assert link.parse_endpoint(e.url) == e


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("udp:1.2.3.4:5", "udpin: (listen) or udpout:"),
        ("udpin:1.2.3.4", "expected HOST:PORT"),
        ("udpin:1.2.3.4:99999", "port must be in 1..65535"),
        ("tcp:host:abc", "bad port 'abc'"),
        ("/dev/ttyAMA0", "serial link needs DEVICE:BAUD"),
        ("/dev/ttyAMA0:12345", "unsupported baud rate 12345"),
        ("http://x", "unknown connection string"),
    ],
)
def test_bad_connection_strings_are_one_line(text, needle):
    with pytest.raises(link.EndpointError, match=None) as err:
        link.parse_endpoint(text)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_default_and_udp_shorthand():
    assert link.parse_endpoint(link.DEFAULT_URL) == link.Endpoint("udpin", "127.0.0.1", 14550)
    assert not link.parse_endpoint(link.DEFAULT_URL).all_interfaces
    assert link.udp_listen(14550).all_interfaces


# ---------------------------------------------------------------------------- codec
def _frames(mav, n=20, seed=0):
    rng = np.random.default_rng(seed)
    msgs = []
    for k in range(n):
        v = rng.normal(size=6).tolist()
        v[5] = 0.0 if k % 3 == 0 else v[5]  # trailing zero bytes: MAVLink 2 trims them
        msgs += [
            mav.attitude_encode(k, *v),
            mav.local_position_ned_encode(k, *v),
            mav.heartbeat_encode(2, 3, 4, k, 4),
            mav.statustext_encode(4, f"text {k}".encode()),
        ]
    return msgs


@pytest.mark.parametrize("stream", [False, True])
def test_codec_matches_pymavlink_datagrams_and_streams(stream):
    """Every message decodes to what pymavlink's own parser gives, field for field — in whole
    datagrams and cut into arbitrary chunks of a byte stream, with garbage in between."""
    tx = mavlink.MAVLink(None, 1, 1)
    msgs = _frames(tx)
    packed = []
    for m in msgs:
        packed.append(bytes(m.pack(tx)))
        tx.seq = (tx.seq + 1) % 256
    ref = mavlink.MAVLink(None, 0, 0)
    expect = [ref.decode(bytearray(b)) for b in packed]
    codec = Codec(mavlink.MAVLink(None, 1, 191), stream=stream)
    got = []
    if stream:
        blob = b"\x00junk\xfd\x05".join(packed)
        rng = np.random.default_rng(1)
        i = 0
        while i < len(blob):
            k = int(rng.integers(1, 60))
            got += codec.feed(blob[i : i + k])
            i += k
    else:
        for b in packed:
            got += codec.feed(b"\x13" + b)
    assert [f.msgid for f in got] == [m.get_msgId() for m in expect]
    for f, m in zip(got, expect, strict=True):
        d = codec.decode(f)
        for name in m.get_fieldnames():
            assert getattr(d, name) == getattr(m, name), (m.get_type(), name)
    assert codec.counters.bad_crc + codec.counters.garbage_bytes > 0  # the junk was seen and skipped


def test_codec_rejects_corruption_and_truncation():
    tx = mavlink.MAVLink(None, 1, 1)
    good = bytes(tx.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(tx))
    codec = Codec(mavlink.MAVLink(None, 1, 191), stream=False)
    for i in range(1, len(good)):
        bad = bytearray(good)
        bad[i] ^= 0x40
        assert all(f.raw != bytes(bad) for f in codec.feed(bytes(bad)))
    assert codec.feed(good[:-3]) == [] and codec.counters.truncated >= 1
    assert len(codec.feed(good)) == 1


def test_signing_forged_future_timestamp_does_not_lock_out_the_vehicle():
    """A wrongly-signed frame with a signing timestamp far in the future is rejected — and does not
    move the stream's replay window (pymavlink stores the timestamp before checking): the genuine,
    correctly signed frames that follow are still accepted."""
    key = link.signing_key_bytes("right key")
    veh = mavlink.MAVLink(None, 1, 1)
    veh.signing.secret_key, veh.signing.sign_outgoing = key, True
    veh.signing.timestamp = link.codec.signing_timestamp_now()
    forger = mavlink.MAVLink(None, 1, 1)
    forger.signing.secret_key, forger.signing.sign_outgoing = link.signing_key_bytes("wrong"), True
    forger.signing.timestamp = veh.signing.timestamp + 10**9  # ~2.8 h ahead
    rx = mavlink.MAVLink(None, 1, 191)
    rx.signing.secret_key = key
    rx.signing.timestamp = veh.signing.timestamp
    codec = Codec(rx, stream=False, signing=True)
    assert len(codec.feed(bytes(veh.heartbeat_encode(2, 3, 4, 5, 6).pack(veh)))) == 1
    assert codec.feed(bytes(forger.heartbeat_encode(2, 3, 4, 5, 6).pack(forger))) == []
    assert codec.counters.bad_signature == 1
    assert len(codec.feed(bytes(veh.heartbeat_encode(2, 3, 4, 5, 6).pack(veh)))) == 1
    unsigned = mavlink.MAVLink(None, 1, 1)
    assert codec.feed(bytes(unsigned.heartbeat_encode(2, 3, 4, 5, 6).pack(unsigned))) == []
    assert codec.counters.unsigned == 1


def test_signing_key_rule():
    key = link.signing_key_bytes("correct horse")
    assert key == link.signing_key_bytes("correct horse") and len(key) == 32
    assert link.signing_key_bytes("correct horse ") != key  # no stripping
    assert link.signing_key_bytes("ab" * 32) == bytes.fromhex("ab" * 32)
    with pytest.raises(ValueError, match="empty"):
        link.signing_key_bytes("")


# ---------------------------------------------------------------------------- time guard
def test_time_guard_drops_a_spoofed_future_stamp_and_reports_a_reboot():
    g = mon.TimeGuard(confirm=3)
    wall = 0.0
    for ms in range(0, 5000, 4):
        assert g.check(ms, wall) == mon.ACCEPT
        wall += 0.004
    assert g.check(0xFFFFFFF0, wall) == mon.DROPPED  # one spoofed far-future sample
    assert g.check(5000, wall + 0.004) == mon.ACCEPT and g.last_ms == 5000  # nothing latched
    assert g.check(5000, wall + 0.008) == mon.STALE  # duplicate
    assert g.check(4900, wall + 0.008) == mon.STALE  # reordered by 100 ms: not a reboot
    # A reboot: the clock starts again near 0 and keeps going
    verdicts = [g.check(ms, wall + 0.01 + k * 0.004) for k, ms in enumerate((4, 8, 12))]
    assert verdicts == [mon.DROPPED, mon.DROPPED, mon.REBOOT] and g.last_ms == 12
    assert g.check(16, wall + 0.03) == mon.ACCEPT
    # scattered garbage never confirms
    for k in range(10):
        assert g.check(10**8 + k * 10**8, wall + 0.04 + 0.001 * k) == mon.DROPPED
    assert g.last_ms == 16 and g.dropped >= 9


# ---------------------------------------------------------------------------- monitor
def _monitor():
    p = profiles.get_profile("sim")
    return mon.VehicleMonitor(p.is_offboard, p.is_land, p.mode_name, clock=lambda: 0.0)


def test_monitor_failures():
    tx = mavlink.MAVLink(None, 1, 1)
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

    def hb(mode, base=armed, status=mavlink.MAV_STATE_ACTIVE):
        return tx.heartbeat_encode(2, 0, base, mode, status)

    m = _monitor()
    m.on_heartbeat(hb(1))
    m.set_phase(mon.FLYING)
    m.on_heartbeat(hb(1))
    assert m.failure is None
    m.on_heartbeat(hb(1, base=mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED))
    assert m.failure.startswith("vehicle disarmed in flight")

    m = _monitor()
    m.on_heartbeat(hb(1))
    m.set_phase(mon.FLYING)
    m.on_heartbeat(hb(3))
    assert m.failure.startswith("vehicle left offboard control (mode LAND")

    m = _monitor()
    m.watch_param("SIM_U1_MAX", 21.58)
    m.set_phase(mon.FLYING)
    m.on_param_value(tx.param_value_encode(b"SIM_U1_MAX", 21.58, 9, 17, 0))
    assert m.failure is None  # an echo of the same value
    m.on_param_value(tx.param_value_encode(b"SIM_U1_MAX", 0.001, 9, 17, 0))
    assert m.failure == "parameter SIM_U1_MAX changed by someone else (21.58 -> 0.001)"

    m = _monitor()
    m.set_phase(mon.LANDING)
    m.on_heartbeat(hb(3))
    m.on_heartbeat(hb(1))
    assert m.failure.startswith("vehicle left LAND while armed (mode OFFBOARD")

    m = _monitor()
    m.set_phase(mon.FLYING)
    m.on_statustext(tx.statustext_encode(0, b"Crash: impact 6.1 m/s"))
    assert m.failure == "vehicle reported: Crash: impact 6.1 m/s" and m.crash


# ---------------------------------------------------------------------------- envelope, anchor
def test_envelope():
    env = link.Envelope(
        max_pos_error=1.0, max_tilt=math.radians(30), max_alt=5.0, fence=(-2, 2, -2, 2, -1, 6)
    )
    s = np.zeros(12)
    s[4] = 1.0
    assert env.check(s, np.array([0.0, 0.0, 1.0])) is None
    assert "position error 1.50 m" in env.check(s, np.array([0.0, 0.0, 2.5]))
    s[6] = math.radians(35)
    assert "tilt 35.0 deg" in env.check(s, np.array([0.0, 0.0, 1.0]))
    s[6], s[4] = 0.0, 5.5
    assert "altitude 5.50 m" in env.check(s, np.array([0.0, 0.0, 5.5]))
    s[4], s[0] = 1.0, 2.5
    assert "outside --geofence" in env.check(s, np.array([2.5, 0.0, 1.0]))
    s[0] = math.nan
    assert env.check(s, np.zeros(3)) is not None  # NaN is outside
    with pytest.raises(ValueError):
        link.Envelope(max_tilt=-1.0)


def test_anchor_rotates_and_shifts_the_state():
    rng = np.random.default_rng(3)
    s0 = rng.normal(size=12)
    a = link.Anchor.at(s0)
    local = a.to_local(s0)
    assert np.allclose(local[[0, 2, 4, 10]], 0.0)
    s = rng.normal(size=12)
    loc = a.to_local(s)
    # distances and speeds are kept, roll/pitch and all rates untouched
    assert math.isclose(np.hypot(loc[0], loc[2]), np.hypot(s[0] - s0[0], s[2] - s0[2]))
    assert math.isclose(np.hypot(loc[1], loc[3]), np.hypot(s[1], s[3]))
    np.testing.assert_array_equal(loc[[5, 6, 7, 8, 9, 11]], s[[5, 6, 7, 8, 9, 11]])
    # 'forward' in the anchor frame is the heading the vehicle had
    fwd = s0.copy()
    fwd[0] += math.cos(s0[10])
    fwd[2] += math.sin(s0[10])
    assert np.allclose(a.to_local(fwd)[[0, 2]], [1.0, 0.0])
    assert a.yaw_to_model(0.0) == s0[10]


# ---------------------------------------------------------------------------- profiles
def test_profile_mode_numbers_come_from_pymavlink():
    px4, ap, sim = (profiles.get_profile(n) for n in ("px4", "ardupilot", "sim"))
    for name, spec in (("OFFBOARD", px4.offboard), ("LAND", px4.land), ("LOITER", px4.hold)):
        base, main, sub = mavutil.px4_map[name]
        assert (spec.base_mode, spec.main, spec.sub) == (base, main, sub)
        hb_mode = px4.custom_mode(spec)
        assert mavutil.interpret_px4_mode(base, hb_mode) == name  # pymavlink decodes what we expect
    assert px4.is_offboard(px4.custom_mode(px4.offboard)) and not px4.is_offboard(px4.custom_mode(px4.land))
    acm = {v: k for k, v in mavutil.mode_mapping_acm.items()}
    assert (ap.offboard.main, ap.land.main, ap.hold.main) == (acm["GUIDED_NOGPS"], acm["LAND"], acm["LOITER"])
    assert ap.mode_name(acm["GUIDED_NOGPS"]) == "GUIDED_NOGPS" and ap.is_land(acm["LAND"])
    assert sim.is_offboard(1) and sim.mode_name(2) == "FAILSAFE" and sim.is_land(3)
    assert px4.arm_first and not ap.arm_first and sim.outputs == ("actuator", "attitude")
    assert px4.default_anchor == ap.default_anchor == "start" and sim.default_anchor == "origin"


def test_health_checks():
    tx = mavlink.MAVLink(None, 1, 1)
    imu = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    ahrs = mavlink.MAV_SYS_STATUS_AHRS
    ok = tx.sys_status_encode(imu | ahrs, imu | ahrs, imu | ahrs, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0)
    sick = tx.sys_status_encode(imu | ahrs, imu | ahrs, imu, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0)
    assert profiles.sys_status_problem(ok, profiles.SENSORS_IMU) is None
    assert "unhealthy MAV_SYS_STATUS_AHRS" in profiles.sys_status_problem(sick, profiles.SENSORS_IMU)
    est = tx.estimator_status_encode(0, profiles.ESTIMATOR_NEEDED, 0, 0, 0, 0, 0, 0, 0, 0)
    assert profiles.flags_problem(est, "ESTIMATOR_STATUS", profiles.ESTIMATOR_NEEDED) is None
    ekf = tx.ekf_status_report_encode(mavlink.EKF_ATTITUDE, 0, 0, 0, 0, 0)
    why = profiles.flags_problem(ekf, "EKF_STATUS_REPORT", profiles.EKF_NEEDED)
    assert "EKF_POS_HORIZ_REL" in why and "EKF_ATTITUDE" not in why
    assert (
        profiles.flags_problem(None, "EKF_STATUS_REPORT", profiles.EKF_NEEDED) == "no EKF_STATUS_REPORT yet"
    )


# ---------------------------------------------------------------------------- connection and port
def test_heartbeat_timeout_is_a_clean_error():
    with listen(free_port()) as c:
        t0 = time.monotonic()
        with pytest.raises(link.NoHeartbeatError, match="no vehicle heartbeat on udpin:127.0.0.1"):
            c.wait_heartbeat(0.3)
        assert time.monotonic() - t0 < 1.0


def test_companion_heartbeat_and_address_pinning(pair):
    """After the vehicle's first heartbeat the companion sends its own (ONBOARD_CONTROLLER, compid
    191, the vehicle's sysid); another sender claiming the vehicle's identity is counted, ignored."""
    conn, veh = pair
    veh.send(veh.heartbeat())
    info = conn.wait_heartbeat(1.0)
    assert (info.sysid, info.compid, info.address) == (1, 1, veh.sock.getsockname())
    msgs = veh.recv(skip_heartbeats=False)
    hb = next(m for m in msgs if m.get_type() == "HEARTBEAT")
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 191)
    port = link.MavlinkPort(conn, "attitude", NominalModel(), lost_timeout=0.3)
    impostor = FakeVehicle(conn.transport.local_address()[1])
    impostor.send(*impostor.state(5000, np.ones(12)))
    with pytest.raises(link.VehicleLostError):
        port.observe()
    assert conn.stats.impostor_frames == 2
    impostor.close()
    veh.send(*veh.state(10, np.zeros(12)))
    assert port.observe().t == 0.01


def test_observe_converts_frames_and_requires_fresh_time(pair):
    conn, veh = connected(pair)
    port = link.MavlinkPort(conn, "attitude", NominalModel(), lost_timeout=0.3)
    s = np.array([1.0, 0.1, -2.0, 0.2, 3.0, -0.3, 0.1, 0.01, -0.2, 0.02, 0.5, 0.03])
    veh.send(*veh.state(1000, s))
    obs = port.observe()
    assert obs.t == 1.0
    np.testing.assert_allclose(obs.state, s, atol=1e-5)  # float32 on the wire
    veh.send(*veh.state(1000, s))  # the same time stamp again is not fresh
    with pytest.raises(link.VehicleLostError, match="vehicle lost"):
        port.observe()
    veh.send(veh.state(1004, s)[0])  # only ATTITUDE newer is not enough: both halves must be fresh
    with pytest.raises(link.VehicleLostError):
        port.observe()
    veh.send(veh.state(1004, s)[1])
    assert port.observe().t == pytest.approx(1.004)


def test_nan_and_spoofed_stamps_are_dropped_not_fatal(pair):
    conn, veh = connected(pair)
    port = link.MavlinkPort(conn, "attitude", NominalModel(), lost_timeout=0.3)
    veh.send(*veh.state(2000, np.zeros(12)))
    assert port.observe().t == 2.0
    veh.send(*veh.state(2004, np.full(12, np.nan)))  # a NaN pair: dropped, counted
    veh.send(veh.mav.attitude_encode(0xFFFFFFF0, 0, 0, 0, 0, 0, 0))  # a spoofed far-future stamp
    veh.send(*veh.state(2008, np.ones(12) * 0.1))
    obs = port.observe()
    assert obs.t == 2.008 and np.allclose(obs.state, 0.1, atol=1e-5)
    assert port.nan_samples == 2 and port.dropped_stamps == 1


def test_garbage_and_other_systems_are_dropped(pair):
    conn, veh = connected(pair)
    port = link.MavlinkPort(conn, "attitude", NominalModel(), lost_timeout=0.3)
    rng = np.random.default_rng(0)
    good = veh.state(2000, np.zeros(12))
    for _ in range(200):
        blob = bytearray(good[0].pack(veh.mav))
        blob[rng.integers(len(blob))] ^= 0xFF
        veh.raw(bytes(blob))
        veh.raw(rng.bytes(int(rng.integers(1, 300))))
    other = FakeVehicle(conn.transport.local_address()[1], sysid=7)
    other.send(*other.state(5000, np.ones(12)))
    other.close()
    veh.send(*good)
    obs = port.observe()
    assert obs.t == 2.0 and np.all(obs.state == 0.0)
    assert conn.bad_frames > 0 and 7 in conn.other_systems


def test_actuator_setpoint_scaling_signs_and_stamp(pair):
    conn, veh = connected(pair)
    veh.recv(skip_heartbeats=False)
    scales = link.ActuatorScales(21.58, 1.0, 1.0, 0.1)
    port = link.MavlinkPort(conn, "actuator", NominalModel(), scales=scales)
    veh.send(*veh.state(1234, np.zeros(12)))
    port.observe()
    port.actuate(ControlOutput(np.array([10.79, 0.5, 0.25, 0.05]), None))
    (msg,) = veh.recv()
    assert msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    assert (msg.target_system, msg.target_component, msg.group_mlx) == (1, 1, 0)
    assert msg.time_usec == 1234 * 1000  # the vehicle time of the observation it answers
    c = msg.controls
    assert c[3] == pytest.approx(0.5, rel=1e-6)  # thrust 10.79 / 21.58
    assert c[0] == pytest.approx(0.5, rel=1e-6)  # roll torque: same sign in FLU and FRD
    assert c[1] == pytest.approx(-0.25, rel=1e-6)  # pitch torque flips (FLU y left → FRD y right)
    assert c[2] == pytest.approx(-0.5, rel=1e-6)  # yaw torque flips (z up → z down)
    wild = link.actuator_controls(np.array([1e9, -1e9, math.nan, math.inf]), scales)
    assert wild[:4] == [-1.0, 0.0, 0.0, 1.0]


def test_attitude_setpoint_quaternion_thrust_and_anchor_yaw(pair):
    conn, veh = connected(pair)
    model = NominalModel()
    port = link.MavlinkPort(conn, "attitude", model)
    port.actuate(ControlOutput(None, AttitudeCommand(0.1, 0.2, 0.3, model.hover_thrust)))
    (msg,) = veh.recv()
    assert msg.get_type() == "SET_ATTITUDE_TARGET" and msg.type_mask == link.ATTITUDE_IGNORE_RATES
    np.testing.assert_allclose(msg.q, frames.ned_quat_from_model(0.1, 0.2, 0.3), atol=1e-6)
    assert msg.thrust == pytest.approx(model.hover_thrust / model.max_thrust, rel=1e-6)
    assert frames.euler_from_quat(msg.q) == pytest.approx((0.1, -0.2, -0.3), abs=1e-6)
    port.anchor = link.Anchor((0.0, 0.0, 0.0), 1.0)
    port.actuate(ControlOutput(None, AttitudeCommand(0.0, 0.0, 0.3, model.hover_thrust)))
    (msg,) = veh.recv()
    assert frames.euler_from_quat(msg.q)[2] == pytest.approx(-1.3, abs=1e-6)  # NED yaw = −(ψ_d + ψ0)
    port.actuate_hold()
    (msg,) = veh.recv()
    assert msg.thrust == pytest.approx(model.hover_thrust / model.max_thrust, rel=1e-6)
    assert frames.euler_from_quat(msg.q)[:2] == pytest.approx((0.0, 0.0), abs=1e-7)


def test_lockstep_port_resends_the_last_setpoint_with_the_same_stamp(pair):
    conn, veh = connected(pair)
    port = link.MavlinkPort(conn, "attitude", NominalModel(), lockstep=True, lost_timeout=0.3)
    veh.send(*veh.state(4, np.zeros(12)))
    port.observe()
    port.actuate_idle()
    (first,) = veh.recv()
    with pytest.raises(link.VehicleLostError):  # nothing comes back: resent, backing off
        port.observe()
    resent = [m for m in _drain(veh) if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert 2 <= len(resent) <= 6 and port.resends == len(resent)
    assert all(m.time_boot_ms == first.time_boot_ms == 4 for m in resent)


def _drain(veh):
    veh.sock.settimeout(0.05)
    out = []
    try:
        while True:
            out += veh.recv(skip_heartbeats=False)
    except OSError:
        return out


def test_services_commands_params_and_acks(pair):
    conn, veh = connected(pair)
    s = link.Services(conn)
    with pytest.raises(link.CommandFailedError, match="did not acknowledge"):
        s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout=0.05, retries=2)
    veh.send(veh.mav.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_DENIED, 0, 0, 1, 191))
    with pytest.raises(link.CommandFailedError, match="rejected OFFBOARD mode: MAV_RESULT_DENIED"):
        s.set_mode(1, 1, what="OFFBOARD mode", timeout=0.2, retries=1)
    veh.send(veh.mav.param_value_encode(b"SIM_U1_MAX", 21.5, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0))
    assert s.param_read("SIM_U1_MAX", timeout=0.2, retries=1) == pytest.approx(21.5)
    with pytest.raises(link.CommandFailedError, match="SIM_NOPE"):
        s.param_read("SIM_NOPE", timeout=0.05, retries=1)
    assert s.param_try("SIM_NOPE", timeout=0.05) is None


def test_signed_link_accepts_only_the_key(tmp_path):
    key = link.signing_key_bytes("correct horse")
    port = free_port()
    with listen(port, signing_key=key) as conn:
        unsigned = FakeVehicle(port)
        unsigned.send(unsigned.heartbeat())
        with pytest.raises(link.NoHeartbeatError):
            conn.wait_heartbeat(0.3)
        signed = FakeVehicle(port, key=key)
        signed.send(signed.heartbeat())
        conn.wait_heartbeat(1.0)
        raw, _ = signed.sock.recvfrom(65535)  # the companion's heartbeat, signed
        assert raw[2] & mavlink.MAVLINK_IFLAG_SIGNED
        assert conn.signing_rejects >= 1
        unsigned.close()
        signed.close()


def test_tlog_holds_the_frames_as_received_and_sent(pair, tmp_path):
    conn, veh = connected(pair)
    port = link.MavlinkPort(conn, "attitude", NominalModel())
    for k in range(1, 6):
        veh.send(*veh.state(4 * k, np.zeros(12)))
        port.observe()
        port.actuate_idle()
    conn.close()
    log = mavutil.mavlink_connection(str(tmp_path / "t.tlog"))
    types = []
    while (m := log.recv_match()) is not None:
        types.append(m.get_type())
    assert types.count("ATTITUDE") == 5 and types.count("SET_ATTITUDE_TARGET") == 5
    assert types.count("HEARTBEAT") >= 2  # the vehicle's and the companion's


def test_tlog_write_error_stops_the_log_not_the_flight(tmp_path):
    class Full:
        def write(self, data):
            raise OSError(28, "No space left on device")

        def close(self):
            pass

    w = link.TlogWriter(tmp_path / "t.tlog")
    w._f.close()
    w._f = Full()
    w.write(b"abc")
    w.write_many([b"def"])  # after the first error: nothing happens
    assert isinstance(w.error, OSError) and w.error.errno == 28
    w.close()
