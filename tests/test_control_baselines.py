"""The two controllers that are not the thesis's: super-twisting SMC (a ChannelLaw in the cascade) and
Lee et al.'s SE(3) geometric controller (a whole Controller).  Unit tests of the laws, in-process
flights of the thesis trajectory with bounds, and one lockstep MAVLink flight each (``quadlink fly``
against a ``sim-vehicle`` process)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from vehicle_proc import REPO, start_vehicle, stop_vehicle

from gains.inprocess import simulate
from quadlink.control import make_controller
from quadlink.control.factory import cascade
from quadlink.control.params import get_preset
from quadlink.control.se3 import attitude_error, rotation_zyx
from quadlink.control.super_twisting import SuperTwistingChannel, layer_width, levant_gains
from quadlink.loop import run
from quadlink.metrics import compute_metrics, tracking_errors
from quadlink.model import NominalModel
from quadlink.record import FlightRecord
from quadlink.reference import RefSample, make_reference
from sim_vehicle.params import SimConfig

FAST = 1e-3
#: max |error| x, y, z [m], yaw [rad] after 3 s of the thesis trajectory's first 30 s (in-process,
#: 250 Hz): no disturbance / the lumped disturbance.  SE(3) has no integral action, so a slowly
#: varying disturbance leaves a proportional error (centimetres), and its yaw loop (8 rad/s) lags
#: the 1 rad yaw pulse by a few centiradians.
BOUNDS = {
    ("stsmc", "none"): (0.01, 0.01, 0.005, 0.005),
    ("stsmc", "thesis"): (0.03, 0.03, 0.01, 0.01),
    ("se3", "none"): (0.01, 0.01, 0.005, 0.05),
    ("se3", "thesis"): (0.15, 0.15, 0.08, 0.1),
}


def _ref(pos=(0.0, 0.0, 2.0), yaw=0.0):
    return RefSample(np.array(pos), np.zeros(3), np.zeros(3), yaw, 0.0, 0.0)


# -- super-twisting -----------------------------------------------------------------------------


def test_levant_gains_meet_the_condition():
    for c in (0.5, 2.0, 10.0):
        k1, k2 = levant_gains(c, ratio=2.0)
        assert k2 > c and k1**2 >= 4 * c * (k2 + c) / (k2 - c) * (1 - 1e-12)
    with pytest.raises(ValueError):
        levant_gains(1.0, ratio=1.0)


def test_super_twisting_hand_values_and_integrator():
    # ẍ = f + g u with f = −1, g = 2; β = 2, k1 = 3, k2 = 4, w_max = 1; e = 0.5, ė = 0.2, r̈ = 0.5
    ch = SuperTwistingChannel(beta=2.0, k1=3.0, k2=4.0, w_max=1.0, layer=0.01)
    o = ch.update(0.0, 0.0, 0.5, 0.2, 0.5, -1.0, 2.0)  # first call: dt = 0, w = 0, |s| > δ
    s = 0.2 + 2.0 * 0.5
    u_l = (0.5 - 2.0 * 0.2 + 1.0) / 2.0
    assert o.s == pytest.approx(s) and o.u_l == pytest.approx(u_l)
    assert o.u == pytest.approx(u_l + (-3.0 * math.sqrt(s)) / 2.0) and o.k == 0.0
    # next step, 0.01 s later: w = −T·k2·sign(s_prev) = −0.04, s outside the layer
    o = ch.update(0.01, 0.01, -0.5, 0.0, 0.0, 0.0, 1.0)
    assert ch.w == pytest.approx(-0.04)
    assert o.u == pytest.approx(-3.0 * -1.0 * math.sqrt(1.0) - 0.04)  # u_l = 0, s = −1
    # anti-windup: w never leaves [−w_max, w_max]
    for _ in range(1000):
        ch.update(0.0, 0.01, -0.5, 0.0, 0.0, 0.0, 1.0)
    assert ch.w == pytest.approx(1.0)
    # inside the layer the law is continuous: ρ(s) = s/√δ
    ch.reset()
    ch.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    tiny = 1e-5
    o = ch.update(0.01, 0.01, 0.0, tiny, 0.0, 0.0, 1.0)
    assert o.u == pytest.approx(-2.0 * tiny - 3.0 * tiny / 0.1)  # u_l = −βė, then −k1·s/√δ
    o = ch.update(0.02, 0.01, 0.0, tiny, 0.0, 0.0, 1.0)
    assert ch.w == pytest.approx(-0.01 * 4.0 * tiny / 0.01)  # w' = −k2·s/δ inside the layer


def test_super_twisting_converges_and_estimates_the_disturbance():
    # ṡ = v + Δ(t), |Δ̇| ≤ C: s reaches ~0 in finite time and w → −Δ (continuous limit, small dt)
    c = 1.0
    k1, k2 = levant_gains(c)
    ch = SuperTwistingChannel(beta=1.0, k1=k1, k2=k2, w_max=10.0)
    dt, x, xd = 1e-4, 0.5, 0.0
    for n in range(int(8.0 / dt)):
        t = n * dt
        delta = 0.8 * math.sin(c / 0.8 * t)  # |Δ̇| ≤ C
        o = ch.update(t, dt if n else 0.0, x, xd, 0.0, 0.0, 1.0)
        xd += dt * (o.u + delta)
        x += dt * xd
    assert abs(o.s) < 1e-3 and abs(ch.w + delta) < 0.02


def test_presets_layer_is_the_criterion_at_250hz():
    for name in ("digital", "thesis"):
        st = get_preset(name).stsmc
        wn = get_preset("digital").cmd_filter_wn
        want = [layer_width(k1, 250.0, wn if i < 2 else None) for i, k1 in enumerate(st.k1)]
        np.testing.assert_allclose(st.layer, want, rtol=1e-3)


def test_super_twisting_layer_removes_the_limit_cycle():
    # With only the discrete criterion's layer on x, y (no allowance for the command filter's lag)
    # the position channels limit-cycle through the attitude: roll swings at a few hertz and U2
    # chatters; with the preset's layer they do not.
    p = get_preset("digital")
    m = NominalModel()

    def fly(wn: float | None) -> FlightRecord:
        st = p.stsmc
        layers = [layer_width(k1, 250.0, wn if i < 2 else None) for i, k1 in enumerate(st.k1)]
        laws = [SuperTwistingChannel(*c) for c in zip(st.beta, st.k1, st.k2, st.w_max, layers, strict=True)]
        from gains.inprocess import InProcessPort
        from sim_vehicle.dynamics import Vehicle
        from sim_vehicle.params import VehicleParams

        port = InProcessPort(
            Vehicle(VehicleParams(), SimConfig(dt=FAST, disturbance="thesis", seed=3)), 0.004
        )
        return run(cascade("st", m, p, laws), make_reference("hover"), port, 8.0)

    bare, layered = fly(None), fly(p.cmd_filter_wn)
    tv = [compute_metrics(r, t_from=4.0).inputs["U2"].chattering for r in (bare, layered)]
    swing = [np.abs(r.state[r.t > 4.0, 7]).max() for r in (bare, layered)]  # max |φ̇| [rad/s]
    assert tv[0] > 100 * tv[1] and swing[0] > 10 * swing[1], (tv, swing)


# -- SE(3) ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("angles", [(0.1, -0.2, 0.3), (0.5, 0.4, -2.5), (-1.0, 0.2, 3.0)])
def test_se3_rotation_and_attitude_error(angles):
    phi, th, psi = angles
    r = np.column_stack(rotation_zyx(phi, th, psi))
    np.testing.assert_allclose(r, Rotation.from_euler("ZYX", [psi, th, phi]).as_matrix(), atol=1e-12)
    rd = Rotation.from_euler("ZYX", [psi + 0.2, th - 0.1, phi + 0.05]).as_matrix()
    s = 0.5 * (rd.T @ r - r.T @ rd)
    expected = np.array([-s[1, 2], s[0, 2], -s[0, 1]])  # vee (RotorPy's vee_map)
    got = attitude_error(tuple(map(tuple, r.T)), tuple(map(tuple, rd.T)))
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert attitude_error(tuple(map(tuple, r.T)), tuple(map(tuple, r.T))) == pytest.approx((0.0, 0.0, 0.0))


def test_se3_hover_and_directions():
    m = NominalModel()
    c = make_controller("se3", m)
    state = np.zeros(12)
    state[4] = 2.0
    out = c.update(0.0, state, _ref())
    np.testing.assert_allclose(out.u, [m.hover_thrust, 0, 0, 0], atol=1e-12)
    assert not out.saturated and out.attitude.roll == pytest.approx(0.0, abs=1e-12)
    state[0] = -1.0  # 1 m behind the reference in x → accelerate +x → pitch forward θ_d > 0
    out = c.update(0.004, state, _ref())
    assert out.attitude.pitch > 0 and abs(out.attitude.roll) < 1e-12 and out.u[2] > 0
    state[0], state[2] = 0.0, -1.0  # 1 m east (−y) → ÿ > 0 → φ_d < 0
    assert c.update(0.008, state, _ref()).attitude.roll < 0
    state[2] = 0.0
    out = c.update(0.012, state, _ref(yaw=0.5))  # yaw reference → R_d's yaw and a positive U4
    assert out.attitude.yaw == pytest.approx(0.5) and out.u[3] > 0
    state[0] = -50.0  # far away: the tilt of b3d is limited to max_tilt
    out = c.update(0.016, state, _ref())
    assert out.saturated and out.attitude.pitch == pytest.approx(math.radians(35.0))


# -- in-process flights -------------------------------------------------------------------------------


@pytest.mark.parametrize("dist", ["none", "thesis"])
@pytest.mark.parametrize("ctrl", ["stsmc", "se3"])
def test_baselines_fly_the_thesis_trajectory_in_process(ctrl, dist):
    rec = simulate(ctrl, "thesis", sim_config=SimConfig(dt=FAST, disturbance=dist, seed=3), duration=30.0)
    err = np.abs(tracking_errors(rec)[rec.t >= 3.0]).max(axis=0)
    assert np.all(err <= BOUNDS[(ctrl, dist)]), f"{ctrl}/{dist}: {err.round(4)} > {BOUNDS[(ctrl, dist)]}"
    assert not rec.held.any() and np.isfinite(rec.u).all()
    m = compute_metrics(rec, t_from=3.0)
    assert m.inputs["U2"].chattering < 1.0  # continuous commands (the layer of the super-twisting law)


def test_aggressiveness_knob_changes_the_flight():
    p = get_preset("digital")
    cfg = SimConfig(dt=FAST, disturbance="thesis", seed=3)
    for ctrl in ("stsmc", "se3"):
        errs = []
        for level in (0.5, 2.0):
            rec = simulate(ctrl, "hover", sim_config=cfg, duration=15.0, preset=p.scaled(ctrl, level))
            errs.append(np.abs(tracking_errors(rec)[rec.t >= 5.0, 2]).max())
        assert errs[1] < errs[0], (ctrl, errs)  # more aggressive → smaller altitude error


# -- over MAVLink -------------------------------------------------------------------------------------


@pytest.mark.parametrize("ctrl", ["stsmc", "se3"])
def test_baselines_fly_over_mavlink(ctrl, tmp_path):
    """Lockstep, actuator output: ``quadlink fly --ctrl CTRL`` against a sim-vehicle process, the
    thesis trajectory's first 12 s (take-off and the yaw pulse), with the vehicle's disturbance."""
    proc, port = start_vehicle("--quiet", "--lockstep", "--disturbance", "thesis", "--seed", "3")
    try:
        cmd = [sys.executable, "-m", "quadlink", "fly", "--ctrl", ctrl, "--traj", "thesis",
               "--duration", "12", "--udp", str(port), "--host", "127.0.0.1", "--lockstep",
               "--log", str(tmp_path), "--quiet"]  # fmt: skip
        r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    finally:
        stop_vehicle(proc)
    assert r.returncode == 0, (r.stdout[-1000:], r.stderr[-2000:])
    rec = FlightRecord.from_npz(tmp_path / "flight.npz")
    assert rec.meta.get("ctrl", rec.meta.get("controller")) == ctrl and rec.t[-1] >= 11.9
    err = np.abs(tracking_errors(rec)[rec.t >= 3.0]).max(axis=0)
    assert np.all(err <= BOUNDS[(ctrl, "thesis")]), err.round(4)
    assert (tmp_path / "metrics.json").is_file() and json.loads((tmp_path / "metrics.json").read_text())
