"""MAVLink 2 signing, and the bad-input storm: >= 10,000 mutated and random datagrams at a vehicle
hovering in OFFBOARD, which must hold its height and then obey a mode change."""

from __future__ import annotations

import hashlib
import socket
import time

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from vehicle_proc import exit_counters

M = mavutil.mavlink
PASSPHRASE = "correct horse battery staple"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
NAN, INF = float("nan"), float("inf")


def test_signing(vehicle):
    proc, link = vehicle("--signing-key", PASSPHRASE, "--speedup", "2")
    m = link.recv("ATTITUDE")
    assert m._header.incompat_flags & mavlink2.MAVLINK_IFLAG_SIGNED  # outgoing telemetry is signed
    # unsigned command: rejected, no ACK
    assert link.arm(timeout=0.7) is None
    # wrongly signed command: rejected, no ACK
    link.conn.setup_signing(hashlib.sha256(b"wrong").digest(), sign_outgoing=True)
    assert link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout=0.7) is None
    # correctly signed: accepted, and our side verifies the vehicle's signatures
    link.conn.setup_signing(KEY, sign_outgoing=True)
    assert link.arm().result == M.MAV_RESULT_ACCEPTED
    assert link.recv("ATTITUDE", cond=lambda m: m._signed) is not None
    # a replayed signed datagram is rejected (MAVLink 2 timestamp replay protection)
    disarm = link.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    raw = bytes(disarm.pack(link.mav))
    link.conn.write(raw)
    assert link.recv("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    assert link.arm().result == M.MAV_RESULT_ACCEPTED
    link.drain()
    link.conn.write(raw)
    assert link.recv("COMMAND_ACK", timeout=0.7) is None
    assert link.recv("HEARTBEAT", timeout=2.0).base_mode & ARMED
    rejected = exit_counters(vehicle.stop(proc))["rejected"]
    assert rejected.get("unsigned", 0) >= 1
    assert rejected.get("bad_signature", 0) >= 2  # wrong key + replay


def _hostile_messages(mav) -> list:
    """CRC-valid messages with bad content: each must be rejected, none may arm or steer the vehicle."""
    e = mav
    return [
        e.set_attitude_target_encode(0, 1, 1, 0, [NAN, 0, 0, 0], 0, 0, 0, 0.5),
        e.set_attitude_target_encode(0, 1, 1, 0, [0.5, 0, 0, 0], 0, 0, 0, 0.5),
        e.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 7.0),
        e.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], INF, 0, 0, 0.5),
        e.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 1e6, 0, 0, 0.5),
        e.set_attitude_target_encode(0, 1, 1, 32, [1, 0, 0, 0], 0, 0, 0, 0.5),
        e.set_attitude_target_encode(0, 9, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5),
        e.set_actuator_control_target_encode(0, 0, 1, 1, [NAN, 0, 0, 0.5, 0, 0, 0, 0]),
        e.set_actuator_control_target_encode(0, 0, 1, 1, [0, 0, 0, 3.0, 0, 0, 0, 0]),
        e.set_actuator_control_target_encode(0, 0, 1, 1, [-2, 0, 0, 0.5, 0, 0, 0, 0]),
        e.set_actuator_control_target_encode(0, 2, 1, 1, [0, 0, 0, 0.5, 0, 0, 0, 0]),
        e.set_actuator_control_target_encode(0, 0, 1, 77, [0, 0, 0, 0.5, 0, 0, 0, 0]),
        e.command_long_encode(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 3, 0, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, NAN, 0, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 99, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 2, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 1, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 0, 1, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 1.5, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 10, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, INF, 1e4, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0),
        e.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 4242, 0, 0, 0, 0, 0, 0),
        e.set_mode_encode(1, 0, 1),
        e.set_mode_encode(5, 1, 1),
        e.param_set_encode(1, 1, b"SIM_U1_MAX", NAN, M.MAV_PARAM_TYPE_REAL32),
        e.param_set_encode(1, 1, b"SIM_U1_MAX", -5.0, M.MAV_PARAM_TYPE_REAL32),
        e.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32),
        e.param_request_read_encode(1, 1, b"", 999),
        e.param_request_list_encode(9, 1),
        e.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
        e.timesync_encode(0, 1),
    ]


def storm(rng: np.random.Generator, n: int) -> list[bytes]:
    """``n`` seeded datagrams: random bytes, bit-flipped / truncated / glued / re-headed valid packets,
    MAVLink 1 frames, unknown message ids and CRC-valid hostile content."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    mav1 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    hostile = [bytes(m.pack(mav)) for m in _hostile_messages(mav)]
    v1 = [bytes(m.pack(mav1, force_mavlink1=True)) for m in _hostile_messages(mav1)[12:20]]
    out = []
    for _ in range(n):
        kind = rng.integers(0, 8)
        base = bytearray(hostile[rng.integers(len(hostile))])
        if kind == 0:
            d = rng.bytes(int(rng.integers(0, 300)))
        elif kind == 1:
            for _k in range(int(rng.integers(1, 6))):
                i = int(rng.integers(len(base)))
                base[i] ^= 1 << int(rng.integers(8))
            d = bytes(base)
        elif kind == 2:
            d = bytes(base[: int(rng.integers(0, len(base)))])
        elif kind == 3:
            d = bytes(base) + rng.bytes(int(rng.integers(1, 40))) + bytes(hostile[rng.integers(len(hostile))])
        elif kind == 4:
            hdr = bytes([0xFD, int(rng.integers(0, 256)), int(rng.integers(0, 2)), 0, 0, 1, 191])
            d = hdr + rng.bytes(3) + rng.bytes(int(rng.integers(0, 260)))
        elif kind == 5:
            d = (
                v1[rng.integers(len(v1))]
                if rng.random() < 0.5
                else bytes([0xFE]) + rng.bytes(int(rng.integers(5, 60)))
            )
        elif kind == 6:  # unknown message id, framing and length consistent
            payload = rng.bytes(int(rng.integers(1, 40)))
            mid = int(rng.integers(50000, 60000))
            hdr = bytes([0xFD, len(payload), 0, 0, 0, 1, 191, mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16])
            d = hdr + payload + rng.bytes(2)
        else:
            d = bytes(base)  # CRC-valid hostile content
        out.append(d)
    return out


#: Lockstep flight of the storm test: height reference [m], PD gains of this side's height hold.
HOLD_HEIGHT, KP_H, KD_H = 1.0, 9.0, 6.0
CLIMB_STEPS, STORM_STEPS, STORM_PER_STEP = 500, 1200, 10


def test_bad_input_storm_in_flight(vehicle):
    """Hover at 1 m in OFFBOARD (lockstep, level SET_ATTITUDE_TARGET + this side's height PD), then
    12,000 seeded mutated / random datagrams, 10 before every setpoint: the height holds, no storm
    datagram is taken as a setpoint (the clock advances exactly one SIM_LOCKSTEP_DT per real one),
    and afterwards the vehicle obeys a mode change to LAND, lands and disarms."""
    # generated first: on a busy machine this takes longer than the 1 s wall-clock offboard-loss timeout
    datagrams = storm(np.random.default_rng(20240613), STORM_STEPS * STORM_PER_STEP)
    proc, link = vehicle("--lockstep", "--speedup", "4", "--quiet")
    u1_max = link.param("SIM_U1_MAX")
    hover = 1.1 * 9.81 / u1_max
    target = link.vehicle_address
    assert target is not None
    assert link.arm().result == M.MAV_RESULT_ACCEPTED
    level = [1.0, 0.0, 0.0, 0.0]
    last_ms = 0
    seen: dict = {}  # newest ATTITUDE / HEARTBEAT met while waiting for lockstep replies

    def step(thrust: float):
        """One setpoint → the LOCAL_POSITION_NED of the new lockstep instant (exactly 4 ms later)."""
        nonlocal last_ms
        # stamped with the time of the state it was computed from (lockstep contract)
        link.mav.set_attitude_target_send(last_ms, 1, 1, 0b111, level, 0, 0, 0, thrust)
        while True:
            m = link.recv(["LOCAL_POSITION_NED", "ATTITUDE", "HEARTBEAT"], timeout=5.0)
            assert m is not None, "no lockstep reply"
            if m.get_type() != "LOCAL_POSITION_NED":
                seen[m.get_type()] = m
            elif m.time_boot_ms > last_ms:
                break
        assert m.time_boot_ms == last_ms + 4, (last_ms, m.time_boot_ms)
        last_ms = m.time_boot_ms
        return m

    def hold(lp) -> float:
        """Normalized thrust of a PD on height (NED: height = -z, climb rate = -vz)."""
        accel = KP_H * (HOLD_HEIGHT + lp.z) + KD_H * lp.vz
        return min(max(hover * (1.0 + accel / 9.81), 0.0), 1.0)

    lp = None
    for _ in range(5):
        lp = step(0.0)
    assert link.set_mode(1).result == M.MAV_RESULT_ACCEPTED
    for _ in range(CLIMB_STEPS):  # 2 s simulated
        lp = step(hold(lp))
    assert abs(-lp.z - HOLD_HEIGHT) < 0.05, lp
    heights, tilts = [], []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i in range(STORM_STEPS):  # 4.8 s simulated
            for d in datagrams[i * STORM_PER_STEP : (i + 1) * STORM_PER_STEP]:
                s.sendto(d, target)
            lp = step(hold(lp))  # its socket queue is FIFO: the storm datagrams are handled first
            heights.append(-lp.z)
            tilts.append(max(abs(seen["ATTITUDE"].roll), abs(seen["ATTITUDE"].pitch)))
    err = max(abs(h - HOLD_HEIGHT) for h in heights)
    assert err < 0.05, err
    assert max(tilts) < 0.02, max(tilts)
    # keep the stream going (lockstep counts setpoint loss in wall time) until a fresh HEARTBEAT
    seen.pop("HEARTBEAT", None)
    while "HEARTBEAT" not in seen:
        lp = step(hold(lp))
    hb = seen["HEARTBEAT"]
    assert hb.base_mode & ARMED and hb.custom_mode == 1  # still armed, still OFFBOARD
    # still obeys: LAND, then (no more setpoints, the lockstep clock free-runs) touchdown and disarm
    assert link.set_mode(3).result == M.MAV_RESULT_ACCEPTED
    assert link.recv("STATUSTEXT", timeout=10.0, cond=lambda m: m.text == "Landed: disarmed") is not None
    hb = link.recv("HEARTBEAT", timeout=2.0)
    assert not hb.base_mode & ARMED and hb.custom_mode == 0
    counters = exit_counters(vehicle.stop(proc))
    rejected = counters["rejected"]
    assert counters["received"]["datagrams"] >= 10_000, counters
    for internal in ("handler_error", "parse_error", "control_fault", "telemetry_error", "loop_error"):
        assert rejected.get(internal, 0) == 0, rejected
    for reason in (
        "bad_crc",
        "truncated",
        "unknown_msgid",
        "non_finite",
        "non_unit_quaternion",
        "out_of_range",
        "other_sysid",
        "unknown_param",
        "bad_param_value",
    ):
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    assert counters["rejected_total"] >= 5_000


def test_signed_lockstep_resends_are_freshly_signed(vehicle):
    """In lockstep with signing, the state the vehicle repeats while it waits (and everything else)
    is signed afresh each time: a receiver's replay check accepts every copy, then the steps."""
    _proc, link = vehicle("--lockstep", "--signing-key", PASSPHRASE, signing_key=KEY)
    link.drain()
    time.sleep(1.2)
    idle = [m for _t, m in link.drain() if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(idle) >= 4 and {m.time_boot_ms for m in idle} == {0}  # 5 Hz, all accepted
    assert link.arm().result == M.MAV_RESULT_ACCEPTED
    for i in range(20):
        lp = link.step(0.0)
        assert lp is not None and lp.time_boot_ms == 4 * (i + 1)


def test_a_flood_of_strangers_keeps_at_most_max_pending_parsers():
    """Hostile peer: 200 source addresses each send an unfinished frame (a parser per address would
    grow without bound).  The server keeps at most MAX_PENDING_PARSERS of them, dropping the oldest,
    and still learns a real GCS that speaks up afterwards.  (The messaging object without sockets:
    no ``--out``, no bind.)"""
    from types import SimpleNamespace

    from sim_vehicle.dynamics import Vehicle
    from sim_vehicle.params import SimConfig, VehicleParams
    from sim_vehicle.server import MAX_PENDING_PARSERS, ServerOptions, VehicleServer

    p, c = VehicleParams(), SimConfig()
    server = VehicleServer(Vehicle(p, c), p, c, ServerOptions(quiet=True))
    link = SimpleNamespace(index=0, datagram=True)
    for i in range(200):
        server.handle_bytes(link, ("127.0.0.1", 20000 + i), b"\xfd\x09\x00\x00unfinished", 0.0)
    pending = list(server._pending)
    assert len(pending) == MAX_PENDING_PARSERS
    assert pending[0] == (0, ("127.0.0.1", 20000 + 200 - MAX_PENDING_PARSERS)) and pending[-1][1][1] == 20199
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    hb = gcs.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs)
    server.handle_bytes(link, ("127.0.0.1", 30000), hb, 0.0)
    assert (0, ("127.0.0.1", 30000)) in server._peers and len(server._pending) <= MAX_PENDING_PARSERS
