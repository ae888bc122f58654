"""The in-process port (sim_vehicle.inprocess) against the same lockstep MAVLink flight.

A controller flies the step trajectory twice: over MAVLink against a real ``sim-vehicle --lockstep``
process (a raw pymavlink companion in this test, following the lockstep contract: setpoints stamped
with the observation's time, one step per setpoint), and in one process through
:class:`InProcessPort` with ``wire=True``.  The true trajectories (the vehicle's ``--truth-log`` and
the in-process record) agree to 1e-6 m — for actuator output and for attitude output, where the
vehicle's own inner loop flies both.  Also: the port's encoders match the companion's, and the
port reports a crash.
"""

from __future__ import annotations

import math
import os
from types import SimpleNamespace

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from quadlink.control import make_controller  # noqa: E402
from quadlink.loop import run  # noqa: E402
from quadlink.model import NominalModel  # noqa: E402
from quadlink.record import FlightRecord  # noqa: E402
from quadlink.reference import make_reference  # noqa: E402
from sim_vehicle import frames  # noqa: E402
from sim_vehicle.dynamics import Vehicle  # noqa: E402
from sim_vehicle.inprocess import InProcessPort, actuator_controls, attitude_target  # noqa: E402
from sim_vehicle.params import SimConfig, VehicleParams  # noqa: E402

PRESTREAM = 5
DURATION = 2.0
SEED = 3
RATES_IGNORED = 0b111


class LockstepMavlinkPort:
    """A minimal lockstep companion over the test's pymavlink :class:`vehicle_proc.Link`."""

    def __init__(self, link, output: str, model: NominalModel) -> None:
        self.link, self.output, self.model = link, output, model
        self.scales = tuple(link.param(f"SIM_U{i}_MAX") for i in range(1, 5))
        self.last_ms = 0

    def send(self, out) -> None:
        mav = self.link.mav
        if self.output == "actuator":
            c = actuator_controls(out.u, self.scales)
            mav.set_actuator_control_target_send(self.last_ms * 1000, 0, 1, 1, c + [0.0] * 4)
        else:
            a = out.attitude
            q, thrust = attitude_target(a.roll, a.pitch, a.yaw, a.thrust, self.model.max_thrust)
            mav.set_attitude_target_send(self.last_ms, 1, 1, RATES_IGNORED, q, 0, 0, 0, thrust)

    def observe(self):
        got = {}
        while len(got) < 2 or got["ATTITUDE"].time_boot_ms != got["LOCAL_POSITION_NED"].time_boot_ms:
            m = self.link.recv(["ATTITUDE", "LOCAL_POSITION_NED"], timeout=5.0)
            assert m is not None, "no lockstep reply"
            if m.time_boot_ms > self.last_ms:
                got[m.get_type()] = m
        a, p = got["ATTITUDE"], got["LOCAL_POSITION_NED"]
        ned = frames.NedState(
            (p.x, p.y, p.z), (p.vx, p.vy, p.vz), a.roll, a.pitch, a.yaw, a.rollspeed, a.pitchspeed, a.yawspeed
        )
        self.last_ms = a.time_boot_ms
        return SimpleNamespace(t=a.time_boot_ms / 1000.0, state=frames.model_state_from_ned(ned), truth=None)

    def actuate(self, out) -> None:
        self.send(out)


_IDLE = SimpleNamespace(u=np.zeros(4), attitude=SimpleNamespace(roll=0.0, pitch=0.0, yaw=0.0, thrust=0.0))


@pytest.mark.parametrize("output", ["actuator", "attitude"])
def test_in_process_matches_lockstep_mavlink_flight(vehicle, tmp_path, output):
    from pymavlink import mavutil

    truth_file = tmp_path / "truth.npz"
    args = ("--lockstep", "--disturbance", "thesis", "--seed", str(SEED), "--truth-log", str(truth_file))
    proc, link = vehicle(*args)
    model = NominalModel()
    ref = make_reference("step", duration=DURATION, start=0.5)
    # MAVLink: arm, pre-stream idle setpoints, OFFBOARD, then the flight loop
    port = LockstepMavlinkPort(link, output, model)
    assert link.arm().result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    for _ in range(PRESTREAM):
        port.send(_IDLE)
        port.observe()
    assert link.set_mode(1).result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    port.send(_IDLE)
    rec_mav = run(make_controller("smc", model, "digital"), ref, port, DURATION, FlightRecord())
    vehicle.stop(proc)
    log = np.load(truth_file)
    # in process: the same vehicle, idled on the ground for the same pre-stream, then the same loop
    v = Vehicle(VehicleParams(), SimConfig(disturbance="thesis", seed=SEED))
    v.step(np.zeros(4), (PRESTREAM + 1) * 0.004)
    inproc = InProcessPort(v, 0.004, output, wire=True, max_thrust=model.max_thrust)
    rec_in = run(make_controller("smc", model, "digital"), ref, inproc, DURATION, FlightRecord())
    assert inproc.outcome()["status"] == "complete"
    # the true states at the same vehicle times
    assert len(rec_in) == len(rec_mav) > 400
    t_in = np.round((rec_in.t + rec_in.meta["t0"]) * 1e6).astype(np.int64)
    index = {int(round(t * 1e6)): i for i, t in enumerate(log["t"])}
    rows = np.array([index[t] for t in t_in])
    diff = np.abs(log["state"][rows] - rec_in.truth)
    pos_err = diff[:, [0, 2, 4]].max()
    assert pos_err < 1e-6, pos_err
    assert np.abs(log["state"][rows][:, 4]).max() > 0.5  # it flew (a 1 m step at 2 m height)
    np.testing.assert_allclose(rec_mav.state, rec_in.state, atol=1e-6)


def test_port_encoders_match_the_companion():
    link = pytest.importorskip("quadlink.link")
    if not hasattr(link, "actuator_controls") or not hasattr(link, "attitude_setpoint"):
        pytest.skip("quadlink.link has no actuator_controls / attitude_setpoint (moved): compare by hand")
    from sim_vehicle.param_table import f32

    rng = np.random.default_rng(1)
    scales = (21.582, 1.98, 1.98, 0.2465)
    for _ in range(200):
        u = rng.normal(0.0, [8.0, 1.5, 1.5, 0.2]) + np.array([10.0, 0, 0, 0])
        theirs = [f32(x) for x in link.actuator_controls(u, link.ActuatorScales(*scales))[:4]]
        assert actuator_controls(u, scales) == theirs
        angles = rng.uniform(-0.6, 0.6, 3)
        u1 = float(rng.uniform(-2.0, 30.0))
        q, thrust = link.attitude_setpoint(*angles, u1, 21.582)
        mine = attitude_target(*angles, u1, 21.582)
        assert mine == ([f32(x) for x in q], f32(thrust))


def test_port_reports_a_crash_and_validates_its_arguments():
    v = Vehicle(VehicleParams(), SimConfig())
    s = np.zeros(12)
    s[4] = 3.0
    v.state = s
    port = InProcessPort(v, 0.004)
    off = SimpleNamespace(u=np.zeros(4), attitude=None)
    for _ in range(400):  # motors off from 3 m: 7.7 m/s at touchdown
        port.actuate(off)
    assert port.crashed and port.outcome()["status"] == "crashed"
    assert "impact" in port.outcome()["cause"] and any(e.severity == 0 for e in port.events)
    assert port.observe().truth[4] < 0.05
    with pytest.raises(ValueError, match="whole multiple"):
        InProcessPort(Vehicle(VehicleParams(), SimConfig()), 0.00045)
    with pytest.raises(ValueError, match="output"):
        InProcessPort(Vehicle(VehicleParams(), SimConfig()), 0.004, "rates")
    with pytest.raises(ValueError, match="attitude"):
        InProcessPort(Vehicle(VehicleParams(), SimConfig()), 0.004, "actuator", personality="ardupilot")
    att = InProcessPort(Vehicle(VehicleParams(), SimConfig()), 0.004, "attitude")
    with pytest.raises(ValueError, match="attitude command"):
        att.actuate(off)
    assert math.isclose(att.max_thrust, att.table["SIM_U1_MAX"])
