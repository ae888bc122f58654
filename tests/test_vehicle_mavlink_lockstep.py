"""Lockstep: every setpoint advances the physics by SIM_LOCKSTEP_DT and is answered at once;
two runs of the same command sequence give the same bytes of state."""

from __future__ import annotations

import math
import time

from pymavlink import mavutil

M = mavutil.mavlink
STATE_TYPES = ("ATTITUDE", "LOCAL_POSITION_NED")  # what each lockstep step answers with
N_STEPS = 250


def fly_sequence(vehicle) -> tuple[list[bytes], list[int]]:
    """Arm, OFFBOARD, then N_STEPS mixed setpoints; returns the state payloads and the step times."""
    proc, link = vehicle("--lockstep", "--sensor-noise", "1", "--disturbance", "thesis", "--seed", "7")
    hover = 1.1 * 9.81 / link.param("SIM_U1_MAX")
    assert link.arm().result == M.MAV_RESULT_ACCEPTED
    last_ms = 0
    payloads: list[bytes] = []
    times: list[int] = []

    def step(i: int) -> None:
        nonlocal last_ms
        last_ms = max(last_ms, 0)
        if i % 2 == 0:
            c = [0.02 * math.sin(0.05 * i), 0.01 * math.cos(0.03 * i), 0.0, hover + 0.15, 0, 0, 0, 0]
            link.mav.set_actuator_control_target_send(last_ms * 1000, 0, 1, 1, c)
        else:
            half = 0.05 * math.sin(0.02 * i) / 2
            q = [math.cos(half), math.sin(half), 0.0, 0.0]
            link.mav.set_attitude_target_send(last_ms, 1, 1, 0b111, q, 0, 0, 0, hover + 0.15)
        got = {}
        while len(got) < len(STATE_TYPES):
            m = link.recv(list(STATE_TYPES), timeout=5.0, cond=lambda m: m.time_boot_ms > last_ms)
            assert m is not None, f"no lockstep reply to setpoint {i}"
            got[m.get_type()] = m
        ms = {m.time_boot_ms for m in got.values()}
        assert len(ms) == 1
        last_ms = ms.pop()
        times.append(last_ms)
        payloads.extend(bytes(got[t].get_payload()) for t in STATE_TYPES)

    for i in range(5):
        step(i)
    assert link.set_mode(1).result == M.MAV_RESULT_ACCEPTED
    for i in range(5, N_STEPS):
        step(i)
    vehicle.stop(proc)
    return payloads, times


def test_lockstep_determinism(vehicle):
    a, times_a = fly_sequence(vehicle)
    b, times_b = fly_sequence(vehicle)
    # time advances exactly SIM_LOCKSTEP_DT = 4 ms per setpoint, from the first setpoint on
    assert times_a == times_b == [4 * (i + 1) for i in range(N_STEPS)]
    assert a == b
    # it actually flew (so identical bytes are not a vehicle sitting still)
    assert len(set(a[1::2])) > N_STEPS // 2


def test_lockstep_idle_state_and_wall_clock_failsafe(vehicle):
    """Before any setpoint the state is repeated (time 0); setpoint loss counts wall time, and the
    failsafe then free-runs the clock (x8 here) so the vehicle hovers, lands and disarms."""
    # shorter failsafe hover and landed-disarm delay: the free-running part stays short on a busy machine
    _proc, link = vehicle(
        "--lockstep", "--speedup", "8", "--param", "SIM_FS_HOVER_T=1", "--param", "COM_DISARM_LAND=0.5"
    )
    lp = link.recv("LOCAL_POSITION_NED", timeout=2.0)
    assert lp is not None and lp.time_boot_ms == 0
    hover = 1.1 * 9.81 / link.param("SIM_U1_MAX")
    assert link.arm().result == M.MAV_RESULT_ACCEPTED
    last = 0
    for i in range(600):  # 2.4 s simulated
        thrust = 0.0 if i < 5 else (hover + 0.1 if i < 250 else hover - 0.02)
        link.mav.set_actuator_control_target_send(last * 1000, 0, 1, 1, [0, 0, 0, thrust, 0, 0, 0, 0])
        m = link.recv("LOCAL_POSITION_NED", timeout=5.0, cond=lambda m, last=last: m.time_boot_ms > last)
        last = m.time_boot_ms
        if i == 4:
            assert link.set_mode(1).result == M.MAV_RESULT_ACCEPTED
    assert last == 2400 and m.z < -0.8
    t_stop = time.monotonic()
    hb = link.recv("HEARTBEAT", timeout=4.0, cond=lambda h: h.custom_mode == 2)
    assert hb is not None and hb.system_status == M.MAV_STATE_CRITICAL
    assert 0.6 < time.monotonic() - t_stop < 5.0  # COM_OF_LOSS_T = 1 s of wall time in lockstep
    text = link.recv("STATUSTEXT", timeout=8.0, cond=lambda s: s.text == "Landed: disarmed")
    assert text is not None
    lp = link.recv("LOCAL_POSITION_NED", timeout=2.0)
    assert lp.time_boot_ms > last + 3000 and abs(lp.z) < 0.02  # the clock ran on through the failsafe
