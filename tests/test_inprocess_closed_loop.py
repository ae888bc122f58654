"""Closed loop in-process (gains.inprocess + quadlink.loop): tracking bounds, adaptation, the
discrete-time finding, determinism.  Physics step 1e-3 s (the point here is the law, not the
thesis's 1e-4 s step); control at 250 Hz with the digital preset unless stated."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gains.experiments.discrete_stability import DelayedPort
from gains.experiments.thesis_verbatim import ROWS as VERBATIM_ROWS
from gains.experiments.thesis_verbatim import fly, summarise
from gains.inprocess import InProcessPort, simulate
from quadlink.control import get_preset, make_controller
from quadlink.control.limits import separation_rate
from quadlink.control.stability import channel_rates, max_loop_delay
from quadlink.loop import Observation, run
from quadlink.metrics import compute_metrics, tracking_errors
from quadlink.reference import make_reference
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.params import SimConfig, VehicleParams

FAST = 1e-3

# max |error| per axis x, y, z [m], yaw [rad] after the first 3 s (takeoff transient)
BOUNDS = {
    "none": (0.03, 0.03, 0.01, 0.02),
    "thesis": (0.25, 0.25, 0.05, 0.1),
}


def _max_err(rec, t_from=3.0):
    e = tracking_errors(rec)[rec.t >= t_from]
    return np.abs(e).max(axis=0)


@pytest.mark.parametrize("ctrl", ["smc", "asmc"])
@pytest.mark.parametrize("dist", ["none", "thesis"])
@pytest.mark.parametrize(("traj", "dur"), [("hover", 10.0), ("circle", 20.0), ("thesis", 30.0)])
def test_tracking_bounds(ctrl, dist, traj, dur):
    rec = simulate(ctrl, traj, sim_config=SimConfig(dt=FAST, disturbance=dist, seed=3), duration=dur)
    err = _max_err(rec)
    assert np.all(err <= BOUNDS[dist]), f"{ctrl}/{traj}/{dist}: max errors {err.round(4)} > {BOUNDS[dist]}"
    assert not rec.held.any() and np.isfinite(rec.u).all()


def test_adaptive_gain_rises_with_disturbance():
    means = []
    for scale in (0.25, 1.0, 3.0):
        cfg = SimConfig(dt=FAST, disturbance="thesis", disturbance_scale=scale, seed=5)
        rec = simulate("asmc", "hover", sim_config=cfg, duration=15.0)
        means.append(rec.gains[rec.t > 5.0].mean(axis=0))
    means = np.array(means)
    # every channel's mean gain grows with the disturbance scale, by a visible amount
    assert np.all(np.diff(means, axis=0) > 0), means
    assert np.all(means[2] > 1.3 * means[0]), means


def test_thesis_law_hardly_moves_in_flight():
    # Eq. 4.71/4.79 with Table 4.3 in the digital cascade.  At a fifth of the thesis disturbance it
    # still flies, and k stays within 1 % of η = 0.9 on every channel (the attitude channels within
    # 1e-8).  At full scale |Δ_φ| > η and it diverges (docs/thesis.md, finding 2).
    cfg = SimConfig(dt=FAST, disturbance="thesis", disturbance_scale=0.2, seed=5)
    rec = simulate("asmc", "hover", sim_config=cfg, duration=15.0, controller_kw={"law": "thesis"})
    k = rec.gains[rec.t > 5.0]
    assert np.all(np.abs(k - 0.9) / 0.9 < 0.01)
    assert np.all(np.abs(k[:, 3:] - 0.9) < 1e-6)
    assert _max_err(rec)[:3].max() < 0.2


def _attitude_chatter(rec, t_from=2.0):
    """Sign-change rate of s_φ, s_θ in flight: from t_from until the vehicle is back on the ground
    (after a crash it rests where it hit and no longer chatters)."""
    on_ground = np.nonzero((rec.state[:, 4] <= 0.0) & (rec.t > 0.1))[0]
    t_end = rec.t[on_ground[0]] if on_ground.size else np.inf
    s = rec.s[(rec.t > t_from) & (rec.t < t_end), 3:5]
    return np.mean(np.sign(s[1:]) != np.sign(s[:-1]))


# Finding 1 in the thesis's own conditions (ideal actuators, no input clamp, lumped disturbance × 0.15;
# gains.experiments.thesis_verbatim prints the full table, docs/thesis.md quotes it).
VERBATIM = {r.name: r for r in VERBATIM_ROWS}
ROTOR_TORQUE = 1.98  # |U2| the nominal rotors can give [N·m] (input_limits)


def test_table_4_2_smc_is_a_relay_even_at_the_thesis_step():
    # T·k/ε = 1e-4 · 363/0.003 ≈ 12 > 2 on φ, θ: even at the thesis's 1e-4 s step, Table 4.2's SMC is a
    # sampled relay (s_4, s_5 outside the boundary layer, flipping sign, torques far beyond the rotors'),
    # while Table 4.3's ASMC (T·(μ + η/ε) ≈ 0.03) stays inside it.
    smc = summarise(fly(VERBATIM["smc-1e-4"], 1.0, "hover"), t_from=0.3)
    asmc = summarise(fly(VERBATIM["asmc-1e-4"], 1.0, "hover"), t_from=0.3)
    assert smc.flips > 0.3 and smc.outside > 0.8 and smc.max_u2 > 10 * ROTOR_TORQUE, smc
    assert asmc.flips < 0.02 and asmc.outside < 0.02 and asmc.max_u2 < ROTOR_TORQUE, asmc
    assert max(smc.max_err[:3]) < 1e-3 and max(asmc.max_err[:3]) < 1e-3  # ideal actuators absorb the relay


def test_table_4_3_asmc_flies_verbatim_at_250hz_with_the_30rad_filter():
    # T·(μ1 + η/ε) = 0.004 · (8 + 300) ≈ 1.2 < 2: Table 4.3 flies at 250 Hz with the 30 rad/s command
    # filter; what fails is the 300 rad/s filter (ω_n·T = 1.2: φ̈_d = ω_n²(u − y) amplifies the switching).
    good = summarise(fly(VERBATIM["asmc-250"], 6.0))
    bad = summarise(fly(VERBATIM["asmc-250-wn300"], 6.0))
    assert max(good.max_err) < 0.01 and good.held == 0, good
    assert max(bad.max_err[:3]) > 0.5, bad


def test_table_4_2_smc_holds_yaw_with_ideal_actuators():
    # With ideal actuators and no clamp Table 4.2 holds the heading through a 1 rad yaw step to
    # millirad; with the nominal rotor limits (clamp + mixer) its yaw torque Iz·k6 saturates and the
    # heading lags by a large fraction of the step.
    ref = make_reference("step", dx=0.0, yaw_step=1.0, start=0.3, duration=2.5)
    ideal = summarise(fly(VERBATIM["smc-1e-4"], 2.5, ref), t_from=0.3)
    rotors = summarise(fly(VERBATIM["smc-1e-4-rotors"], 2.5, ref), t_from=0.3)
    assert ideal.max_err[3] < 5e-3 and rotors.max_err[3] > 0.1, (ideal, rotors)


def test_digital_preset_does_not_ring_at_250hz():
    for ctrl in ("smc", "asmc"):
        rec = simulate(ctrl, "circle", sim_config=SimConfig(dt=FAST), duration=20.0, preset="digital")
        assert _max_err(rec).max() < 0.03 and _attitude_chatter(rec) < 0.05


def test_separation_bound_predicts_the_position_limit_cycle():
    # docs/thesis.md, finding 1: the position channel's boundary-layer loop a = μ + k/ε acts through
    # the command filter ω_n²/(s + ω_n)²; without phase margin it is unstable beyond a ≈ 2ω_n (the
    # zero-margin separation_rate).  Digital SMC with k_x = k_y at 0.75× and 1.5× that bound.
    d = get_preset("digital")
    k_lim = d.smc.eps[0] * separation_rate(d.cmd_filter_wn, 250.0, margin=0.0)
    out = {}
    for f in (0.75, 1.5):
        k = f * k_lim
        p = d.with_values({"smc.k": (k, k, *d.smc.k[2:])})
        cfg = SimConfig(dt=FAST, disturbance="thesis", seed=3)
        rec = simulate("smc", "circle", sim_config=cfg, duration=20.0, preset=p, log_disturbance=False)
        out[f] = (_max_err(rec, 5.0)[:2].max(), compute_metrics(rec, t_from=5.0).inputs["U2"].chattering)
    (e_in, tv_in), (e_out, tv_out) = out[0.75], out[1.5]
    assert e_in < 0.01 and e_out > 0.1 and tv_out > 100 * tv_in, out
    # the physical k_max of the digital preset (45° margin, and the tilt limit) lies well inside
    assert get_preset("digital").asmc.tracking.k_max[0] < 0.3 * k_lim


def test_deterministic():
    cfg = SimConfig(dt=FAST, disturbance="thesis", seed=9)
    a = simulate("asmc", "thesis", sim_config=cfg, duration=5.0)
    b = simulate("asmc", "thesis", sim_config=cfg, duration=5.0)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.u, b.u) and np.array_equal(a.gains, b.gains)


def test_heavier_vehicle_is_a_robustness_test():
    # the controller keeps its Table 4.1 model; the true vehicle is 30 % heavier
    vp = VehicleParams(mass_scale=1.3)
    rec = simulate("asmc", "hover", vehicle_params=vp, sim_config=SimConfig(dt=FAST), duration=15.0)
    assert abs(rec.state[-1, 4] - 2.0) < 0.05
    assert rec.gains[-1, 2] > rec.gains[0, 2]  # z gain rose to fight the model error


class _OffsetClockPort:
    """A port whose vehicle clock starts at 1000 s (the loop must use flight time from it)."""

    def __init__(self):
        self.inner = InProcessPort(Vehicle(VehicleParams(), SimConfig(dt=FAST)), 0.004)
        self.n = 0

    def observe(self):
        o = self.inner.observe()
        return Observation(o.t + 1000.0, o.state)

    def actuate(self, out):
        self.n += 1
        self.inner.actuate(out)


def test_loop_uses_vehicle_time_and_stops():
    port = _OffsetClockPort()
    rec = run(make_controller("smc"), make_reference("hover"), port, duration=1.0)
    assert rec.t[0] == 0.0 and rec.t[-1] == pytest.approx(0.996) and port.n == 250
    assert rec.meta["t0"] == pytest.approx(1000.0)
    stopped = run(
        make_controller("smc"), make_reference("hover"), _OffsetClockPort(), 1.0, on_step=lambda *a: False
    )
    assert len(stopped) == 1


def test_port_rejects_bad_period():
    v = Vehicle(VehicleParams(), SimConfig(dt=FAST))
    with pytest.raises(ValueError, match="multiple"):
        InProcessPort(v, 0.0045)
    with pytest.raises(ValueError, match="> 0"):
        InProcessPort(v, 0.0)


def test_asmc_less_effort_and_chattering_than_smc_with_noise():
    # the claim of chapter 4, in the case where it holds (docs/thesis.md, "SMC against ASMC")
    cfg = SimConfig(dt=FAST, disturbance="thesis", seed=2)
    m = {}
    for ctrl in ("smc", "asmc"):
        rec = simulate(ctrl, "thesis", sim_config=cfg, duration=30.0, sensor_noise=1.0, seed=4)
        m[ctrl] = compute_metrics(rec, t_from=3.0)
    for u in ("U1", "U2", "U3"):
        assert m["asmc"].inputs[u].effort < 0.8 * m["smc"].inputs[u].effort
        assert m["asmc"].inputs[u].chattering < 0.8 * m["smc"].inputs[u].chattering
    for ax in ("x", "y", "z"):  # comparable tracking: same order of magnitude
        assert m["asmc"].axes[ax].rmse < 2.5 * m["smc"].axes[ax].rmse


def test_thesis_physics_step_hover():
    # the same law at the thesis's physics step 1e-4 s
    rec = simulate("asmc", "hover", sim_config=SimConfig(dt=1e-4, disturbance="thesis"), duration=6.0)
    assert np.all(_max_err(rec) <= BOUNDS["thesis"])


def _fly_delayed(ctrl: str, n: int):
    rec = run(
        make_controller(ctrl),
        make_reference("circle"),
        DelayedPort(InProcessPort(Vehicle(VehicleParams(), SimConfig(dt=FAST)), 0.004), n),
        duration=12.0,
    )
    sel = rec.t > 3.0
    return rec, compute_metrics(rec, t_from=3.0), np.abs(rec.s[sel, 3]).max(), _max_err(rec)


def test_delay_condition_predicts_attitude_limit_cycle():
    # docs/thesis.md, Finding 1: with loop delay D the boundary-layer loop ṡ = −a·s(t − τ),
    # a = μ + k/ε, τ = D + T/2, is stable only if a·τ < π/2.  Digital SMC's roll channel has
    # a = 50/0.5 = 100 s⁻¹; the sampled-loop bound says how many periods of delay it tolerates.
    T = 0.004
    p = get_preset("digital")
    a = channel_rates(p.smc.channels(), p.smc.k)[3]
    n_ok = math.floor(max_loop_delay(a, T) / T)
    assert a * (n_ok * T + T / 2) < math.pi / 2 < a * ((n_ok + 1) * T + T / 2)  # both forms agree
    _, m_ok, s_ok, e_ok = _fly_delayed("smc", n_ok)
    _, m_bad, s_bad, e_bad = _fly_delayed("smc", n_ok + 1)
    _, m_far, s_far, e_far = _fly_delayed("smc", 10)  # 20 ms one-way latency
    # inside the condition: no oscillation at all; one period more: a roll limit cycle
    assert m_ok.inputs["U2"].chattering < 0.01 and s_ok < 0.01
    for m, s4 in ((m_bad, s_bad), (m_far, s_far)):
        assert m.inputs["U2"].chattering > 1000 * m_ok.inputs["U2"].chattering and s4 > 0.1
    assert s_far > p.smc.eps[3]  # leaves the boundary layer: a relay oscillation
    # the position loop (a = 4 s⁻¹, inside its condition) still tracks to centimetres
    assert max(e_ok[:2].max(), e_bad[:2].max(), e_far[:2].max()) < 0.02
    # ASMC at the same 40 ms: its k stays near k_min, so a·τ < π/2 with the k it actually used
    rec, m_asmc, s_asmc, _ = _fly_delayed("asmc", 10)
    a_used = rec.gains[:, 3].max() / p.asmc.eps[3] + p.asmc.mu[3]
    assert a_used * (10 * T + T / 2) < math.pi / 2
    assert m_asmc.inputs["U2"].chattering < 0.01 and s_asmc < 0.01
