"""The lockstep hot path's framing (sim_vehicle.wire) against pymavlink, byte for byte."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim_vehicle import frames, wire  # noqa: E402

finite = st.floats(-1e3, 1e3, allow_nan=False, width=32)


@settings(max_examples=100, deadline=None)
@given(st.lists(finite, min_size=12, max_size=12), st.integers(0, 2**32 - 1), st.integers(0, 255))
def test_state_frames_equal_pymavlinks(values, ms, seq):
    ned = frames.ned_state_from_model(np.array(values))
    a = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    b = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    a.seq = b.seq = seq
    mine = wire.state_frames(a, ms, ned)
    ref = bytes(b.attitude_encode(ms, ned.roll, ned.pitch, ned.yaw, ned.p, ned.q, ned.r).pack(b))
    b.seq = (b.seq + 1) % 256
    ref += bytes(b.local_position_ned_encode(ms, *ned.pos, *ned.vel).pack(b))
    assert mine == ref and a.seq == (seq + 2) % 256
    assert wire.state_frames(a, ms, ned, attitude=False)[7] == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


@settings(max_examples=100, deadline=None)
@given(st.lists(finite, min_size=8, max_size=8), st.integers(0, 2**63), st.integers(0, 255))
def test_setpoint_parse_equals_pymavlinks(controls, stamp, mask):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    for msg in (
        mav.set_actuator_control_target_encode(stamp, 0, 1, 1, controls),
        mav.set_attitude_target_encode(stamp & 0xFFFFFFFF, 1, 1, mask, controls[:4], *controls[4:8]),
    ):
        data = bytes(msg.pack(mav))
        got = wire.parse_setpoint(data)
        ref = mavlink.MAVLink(None).parse_buffer(data)[0]
        assert got is not None and got[:3] == (ref.get_msgId(), 1, 191)
        names = ref.ordered_fieldnames
        flat = []
        for name in names:
            v = getattr(ref, name)
            flat += list(v) if isinstance(v, (list, tuple)) else [v]
        np.testing.assert_array_equal(np.array(got[3], dtype=float), np.array(flat, dtype=float))


def test_parse_setpoint_leaves_everything_else_to_pymavlink():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    good = bytes(mav.set_actuator_control_target_encode(0, 0, 1, 1, [0.1] * 8).pack(mav))
    assert wire.parse_setpoint(good) is not None
    bad_crc = good[:-1] + bytes([good[-1] ^ 1])
    assert wire.parse_setpoint(bad_crc) is None
    assert wire.parse_setpoint(good + good) is None  # two frames: pymavlink's job
    assert wire.parse_setpoint(good[:-3]) is None
    hb = bytes(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
    assert wire.parse_setpoint(hb) is None
    signed = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    signed.signing.secret_key = bytes(32)
    signed.signing.sign_outgoing = True
    assert (
        wire.parse_setpoint(
            bytes(signed.set_actuator_control_target_encode(0, 0, 1, 1, [0.1] * 8).pack(signed))
        )
        is None
    )
    v1 = bytes(mav.set_actuator_control_target_encode(0, 0, 1, 1, [0.1] * 8).pack(mav, force_mavlink1=True))
    assert wire.parse_setpoint(v1) is None
