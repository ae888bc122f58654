"""Unit tests of the pure control laws against hand-derived values (quadlink.control)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlink.control import FixedGain, ThesisAdaptiveGain, TrackingAdaptiveGain, make_controller
from quadlink.control.cascade import input_limits
from quadlink.control.desired_attitude import CommandFilter, desired_attitude, virtual_commands
from quadlink.control.params import ChannelParams, discrete_pole_products, get_preset
from quadlink.control.smc_law import SlidingModeChannel
from quadlink.control.stability import main as stability_main
from quadlink.control.stability import max_loop_delay, max_whole_period_delay, sampled_delay_radius
from quadlink.model import NominalModel
from quadlink.reference import RefSample


def sat(x: float) -> float:
    """The hand-derived oracle's unit saturation (the law writes its own inline)."""
    return max(-1.0, min(1.0, x))


def test_channel_law_hand_values():
    # ẍ = f + g u:  f = −1, g = 2; β = 2, μ = 1, ε = 0.5, k = 3; e = 0.1, ė = 0.2, r̈ = 0.5
    ch = SlidingModeChannel(ChannelParams(beta=2.0, mu=1.0, eps=0.5), FixedGain(3.0))
    out = ch.update(0.0, 0.0, 0.1, 0.2, 0.5, -1.0, 2.0)
    assert out.s == pytest.approx(0.4)  # 0.2 + 2·0.1
    assert out.u_l == pytest.approx((0.5 - 0.4 - 0.4 + 1.0) / 2.0)  # = 0.35
    assert out.u == pytest.approx(0.35 - 3.0 * 0.8 / 2.0)  # −k sat(0.8)/g → −0.85
    # outside the boundary layer the switching part is the full ±k/g
    out = ch.update(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    assert out.u == pytest.approx(-1.0 * 2.0 - 3.0)  # u_l = −μ s = −2 (ė = 0), then −k
    out = ch.update(0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0)
    assert out.s == -2.0 and out.u == pytest.approx(2.0 + 3.0)  # sat(−4) = −1: the full +k


def test_thesis_adaptive_gain_barely_moves():
    g = ThesisAdaptiveGain()  # Table 4.3
    u_l, s = 10.79, 0.01  # hover thrust, a typical |s|
    k = 0.0
    for _ in range(20000):
        k = g.update(0.0, 1e-3, 0.0, 0.0, s, u_l)
    kbar_ss = 100 * 0.003 * u_l * s / 200  # ζ2 ε0 |u_l||s| / ζ1
    assert g.kbar == pytest.approx(kbar_ss, rel=1e-9)
    assert k == pytest.approx(0.9 + u_l * kbar_ss)  # Eq. 4.79
    assert (k - 0.9) / 0.9 < 0.005  # less than half a percent above η


def test_thesis_adaptive_gain_exact_step():
    g = ThesisAdaptiveGain(zeta1=2.0, zeta2=1.0, eta=0.5, eps0=1.0)
    k = g.update(0.0, 0.5, 0.0, 0.0, 2.0, 3.0)  # drive = 1·1·3·2 = 6
    kbar = (1 - math.exp(-1.0)) * 6 / 2.0
    assert k == pytest.approx(3.0 * kbar + 0.5)


def test_tracking_gain_rises_falls_and_is_bounded():
    g = TrackingAdaptiveGain(k_min=1.0, zeta1=2.0, zeta2=10.0, k_max=4.0)
    ks = [g.update(0, 0.01, 0, 0, 0.1, 0) for _ in range(500)]
    assert ks[-1] == pytest.approx(1.0 + 10.0 * 0.1 / 2.0, rel=1e-3)  # k_min + ζ2|s|/ζ1
    assert all(b >= a for a, b in zip(ks, ks[1:], strict=False))
    big = [g.update(0, 0.01, 0, 0, 10.0, 0) for _ in range(500)]
    assert max(big) == pytest.approx(4.0)  # k_max
    back = [g.update(0, 0.01, 0, 0, 0.0, 0) for _ in range(2000)]
    assert back[-1] == pytest.approx(1.0, abs=1e-6)
    g.reset()
    assert g.update(0, 0.0, 0, 0, 0, 0) == 1.0


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-0.55, 0.55), st.floats(-0.5, 0.5), st.floats(-math.pi, math.pi),
)  # fmt: skip
def test_desired_attitude_inverts_virtual_commands(phi, theta, psi):
    tx, ty = virtual_commands(phi, theta, psi)  # Eq. 4.23/4.24
    phi_d, theta_d, clamped = desired_attitude(tx, ty, psi, math.radians(35))  # Eq. 4.25/4.26
    assert not clamped
    assert phi_d == pytest.approx(phi, abs=1e-9)
    assert theta_d == pytest.approx(theta, abs=1e-9)


def test_desired_attitude_clamps_domain():
    phi_d, theta_d, clamped = desired_attitude(5.0, -7.0, 0.3, math.radians(35))
    assert clamped and abs(phi_d) <= math.radians(35) + 1e-12 and abs(theta_d) <= math.radians(35) + 1e-12
    assert desired_attitude(float("nan"), 0.0, 0.0, 0.5) == (0.0, 0.0, True)


def test_command_filter_closed_form_and_derivatives():
    f = CommandFilter(10.0)
    f.update(0.0, 0.0)
    dt, ys, vs = 1e-3, [], []
    for _ in range(300):
        y, v, a = f.update(1.0, dt)
        ys.append(y)
        vs.append(v)
    t = 0.3
    assert ys[-1] == pytest.approx(1 - (1 + 10 * t) * math.exp(-10 * t), abs=1e-12)
    assert vs[-1] == pytest.approx(100 * t * math.exp(-10 * t), abs=1e-12)
    assert a == pytest.approx(100 * (1 - 10 * t) * math.exp(-10 * t), abs=1e-9)
    assert np.allclose(np.gradient(ys, dt)[5:-5], vs[5:-5], atol=1e-3)


def _ref(pos=(0.0, 0.0, 2.0), yaw=0.0):
    return RefSample(np.array(pos), np.zeros(3), np.zeros(3), yaw, 0.0, 0.0)


@pytest.mark.parametrize("name", ["smc", "asmc"])
def test_hover_equilibrium_thrust(name):
    m = NominalModel()
    c = make_controller(name, m)
    phi, theta = 0.1, -0.05
    state = np.zeros(12)
    state[4], state[6], state[8] = 2.0, phi, theta
    out = c.update(0.0, state, _ref())
    assert out.u[0] == pytest.approx(m.mass * m.g / (math.cos(phi) * math.cos(theta)))  # Eq. 4.46, e = 0
    assert np.allclose(out.diagnostics["e"][:3], 0.0) and out.diagnostics["phi_d_raw"] == pytest.approx(
        0.0, abs=1e-12
    )
    assert out.diagnostics["theta_d_raw"] == pytest.approx(0.0, abs=1e-12)


def test_cascade_level_hover_is_exact_equilibrium():
    m = NominalModel()
    c = make_controller("smc", m)
    state = np.zeros(12)
    state[4] = 2.0
    out = c.update(0.0, state, _ref())
    assert np.allclose(out.u, [m.hover_thrust, 0, 0, 0]) and not out.saturated


def test_position_error_tilts_the_right_way():
    # vehicle 1 m south of (behind) the reference in x → accelerate +x → pitch θ_d > 0 (Eq. 4.23: ẍ ∝ sin θ)
    c = make_controller("smc", NominalModel())
    state = np.zeros(12)
    state[0], state[4] = -1.0, 2.0
    out = c.update(0.0, state, _ref())
    assert out.diagnostics["theta_d_raw"] > 0 and abs(out.diagnostics["phi_d_raw"]) < 1e-12
    state[0], state[2] = 0.0, -1.0  # 1 m east (−y in NWU) of the reference → ÿ > 0 → φ_d < 0 (Eq. 4.24)
    c.reset()
    out = c.update(0.0, state, _ref())
    assert out.diagnostics["phi_d_raw"] < 0


finite_or_not = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e6, 1e6),
    st.sampled_from([0.0, math.pi / 2, -math.pi / 2]),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(finite_or_not, min_size=12, max_size=12), st.lists(finite_or_not, min_size=4, max_size=4),
       st.sampled_from(["smc", "asmc", "stsmc", "se3"]), st.sampled_from(["digital", "thesis"]))  # fmt: skip
def test_no_nan_out_on_adversarial_states(state, refv, name, preset):
    m = NominalModel()
    c = make_controller(name, m, preset)
    clamp = get_preset(preset).input_clamp
    lim = input_limits(m)
    ref = RefSample(np.array(refv[:3]), np.zeros(3), np.zeros(3), refv[3], 0.0, 0.0)
    good = np.zeros(12)
    for t, s in ((0.0, good), (0.004, np.array(state)), (0.008, good), (0.012, np.array(state))):
        out = c.update(t, s, ref)
        assert np.isfinite(out.u).all()
        if clamp:  # the digital preset clamps U to the nominal limits; the thesis's has ideal actuators
            assert 0.0 <= out.u[0] <= lim[0] + 1e-9
            assert all(abs(out.u[i]) <= lim[i] + 1e-9 for i in (1, 2, 3))
        assert all(np.isfinite(v).all() for v in out.diagnostics.values())
        if not (np.isfinite(s).all() and np.isfinite(ref.pos).all() and math.isfinite(ref.yaw)):
            assert out.held
    # after garbage, a good state is flown normally again
    out = c.update(0.016, good, RefSample(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0))
    assert not out.held and np.isfinite(out.u).all()


def test_no_input_clamp_means_ideal_actuators():
    # a 1 rad roll error: the thesis preset's Table 4.2 torque (Ix·k4 ≈ 2.7 N·m) is above the rotors'
    # 1.98 N·m; with input_clamp = false it is sent as computed, with the clamp it is cut
    m = NominalModel()
    state = np.zeros(12)
    state[4], state[6] = 2.0, 1.0
    free = make_controller("smc", m, "thesis").update(0.0, state, _ref())
    clamped = make_controller("smc", m, "thesis", input_clamp=True).update(0.0, state, _ref())
    lim = input_limits(m)
    assert abs(free.u[1]) > lim[1] and not free.saturated
    assert abs(clamped.u[1]) == pytest.approx(lim[1]) and clamped.saturated


def test_asmc_law_defaults():
    assert isinstance(make_controller("asmc").gains[0], TrackingAdaptiveGain)  # digital → adapting law
    assert isinstance(
        make_controller("asmc", params="thesis").gains[0], ThesisAdaptiveGain
    )  # Table 4.3 verbatim
    assert isinstance(make_controller("asmc", law="thesis").gains[3], ThesisAdaptiveGain)
    with pytest.raises(ValueError, match="adaptive law"):
        make_controller("asmc", law="magic")


def test_thesis_gains_verbatim():
    p = get_preset("thesis")
    assert p.smc.k == (2.0, 2.0, 10.0, 363.0, 363.0, 212.0)  # Table 4.2
    assert p.smc.beta == p.asmc.beta == (2.5, 2.5, 6.5, 5.5, 5.5, 4.5)
    assert p.asmc.mu == (8.0, 0.0, 0.0, 0.0025, 0.0025, 0.00025)  # Table 4.3
    assert p.smc.mu == (0.0,) * 6 and p.smc.eps == p.asmc.eps == (0.003,) * 6  # Table 4.2: no μ; ε0
    t = p.asmc.thesis
    assert (t.zeta1, t.zeta2, t.eta, t.eps0) == (200.0, 100.0, 0.9, 0.003)
    assert p.asmc.law == "thesis" and not p.input_clamp


def test_discrete_stability_condition():
    T = 0.004  # 250 Hz
    th, dg = get_preset("thesis"), get_preset("digital")
    prod_th = discrete_pole_products(th.smc.channels(), th.smc.k, T)
    assert prod_th[3] == pytest.approx(T * 363 / 0.003) and prod_th[3] > 2  # ≈ 484: unstable pole
    assert max(discrete_pole_products(th.smc.channels(), th.smc.k, 1.0 / 60e3)) > 2 * 0.99  # ~60 kHz marginal
    assert max(discrete_pole_products(dg.smc.channels(), dg.smc.k, T)) <= 0.5
    assert max(discrete_pole_products(dg.asmc.channels(), dg.asmc.tracking.k_max, T)) <= 0.5 + 1e-12


def test_delay_condition_of_the_sampled_loop():
    T = 0.004
    # no delay: the pole 1 − aT of finding 1
    assert sampled_delay_radius(100.0, T, 0.0) == pytest.approx(0.6)
    assert max_whole_period_delay(600.0, T) is None and max_loop_delay(600.0, T) is None
    # the closed form for whole periods agrees with the roots of the sampled loop
    for a in (5.0, 40.0, 100.0, 300.0):
        n = max_whole_period_delay(a, T)
        assert sampled_delay_radius(a, T, n * T) < 1.0 < sampled_delay_radius(a, T, (n + 1) * T)
        d = max_loop_delay(a, T)
        assert n * T <= d < (n + 1) * T
        assert sampled_delay_radius(a, T, 0.99 * d) < 1.0 < sampled_delay_radius(a, T, 1.01 * d + 1e-6)
    # for aT ≪ 1 the sampled bound tends to the delay-differential one: a·(D + T/2) = π/2
    a = 2.0
    assert max_loop_delay(a, 1e-4) == pytest.approx(math.pi / (2 * a) - 0.5e-4, rel=1e-3)
    assert max_loop_delay(40.0, 1e-4) == pytest.approx(math.pi / 80 - 0.5e-4, rel=1e-2)


def test_stability_cli(capsys):
    assert stability_main(["0.004", "--delay", "0.04"]) == 0
    out = capsys.readouterr().out
    row = next(ln for ln in out.splitlines() if ln.startswith("digital/smc") and "*" in ln)
    assert row.split()[4:6] == ["4.2*", "4.2*"]  # phi, theta: 100 s⁻¹ · 42 ms > π/2
    with pytest.raises(SystemExit) as exc:
        stability_main(["0.004", "--delay", "nan"])
    assert exc.value.code == 2 and "--delay" in capsys.readouterr().err


def test_attitude_laws_match_eq_4_54_4_62_4_70():
    from quadlink.control.attitude import AttitudeLaw

    m = NominalModel()
    b4, b5, b6, k4, k5, k6, eps = 5.5, 5.5, 4.5, 363.0, 363.0, 212.0, 0.003
    law = AttitudeLaw(
        SlidingModeChannel(ChannelParams(b4, 0.0, eps), FixedGain(k4)),
        SlidingModeChannel(ChannelParams(b5, 0.0, eps), FixedGain(k5)),
        SlidingModeChannel(ChannelParams(b6, 0.0, eps), FixedGain(k6)),
        m,
    )
    x7, x8, x9, x10, x11, x12, om = 0.1, 0.3, -0.05, -0.2, 0.4, 0.15, 120.0
    phi_d, theta_d, psi_d = (0.1005, 0.3, 1.5), (-0.0502, -0.1, -2.0), (0.3999, 0.1, 0.5)
    o2, o3, o4 = law.update(0.0, 0.0, (x7, x8, x9, x10, x11, x12), phi_d, theta_d, psi_d, om)
    Ix, Iy, Iz, Ir = m.Ix, m.Iy, m.Iz, m.Ir
    s4 = (x8 - phi_d[1]) + b4 * (x7 - phi_d[0])
    s5 = (x10 - theta_d[1]) + b5 * (x9 - theta_d[0])
    s6 = (x12 - psi_d[1]) + b6 * (x11 - psi_d[0])
    u2 = Ix * (
        phi_d[2] - x10 * x12 * (Iy - Iz) / Ix + Ir / Ix * x10 * om - b4 * (x8 - phi_d[1]) - k4 * sat(s4 / eps)
    )
    u3 = Iy * (
        theta_d[2]
        - x8 * x12 * (Iz - Ix) / Iy
        + Ir / Iy * x8 * om
        - b5 * (x10 - theta_d[1])
        - k5 * sat(s5 / eps)
    )
    u4 = Iz * (psi_d[2] - x8 * x10 * (Ix - Iy) / Iz - b6 * (x12 - psi_d[1]) - k6 * sat(s6 / eps))
    assert (o2.u, o3.u, o4.u) == (
        pytest.approx(u2),
        pytest.approx(u3),
        pytest.approx(u4),
    )  # Eq. 4.54, 4.62, 4.70
    assert abs(s4) < eps  # the case inside the boundary layer is exercised


def test_yaw_error_is_wrapped():
    from quadlink.control.attitude import AttitudeLaw

    ch = [SlidingModeChannel(ChannelParams(4.5, 0.0, 0.5), FixedGain(1.0)) for _ in range(3)]
    law = AttitudeLaw(*ch, NominalModel())
    _, _, o = law.update(
        0.0, 0.0, (0, 0, 0, 0, math.pi - 0.05, 0), (0, 0, 0), (0, 0, 0), (-math.pi + 0.05, 0, 0), 0.0
    )
    assert o.e == pytest.approx(-0.1)  # the short way round


def test_altitude_law_matches_eq_4_46():
    from quadlink.control.altitude import AltitudeLaw

    m = NominalModel()
    law = AltitudeLaw(SlidingModeChannel(ChannelParams(6.5, 0.0, 0.003), FixedGain(10.0)), m.mass, m.g, 0.5)
    o = law.update(0.0, 0.0, 1.0, 0.2, 1.001, 0.1, 0.3, 0.1, 0.2)
    e3, e3d = 1.0 - 1.001, 0.2 - 0.1
    s3 = e3d + 6.5 * e3
    u1 = m.mass / (math.cos(0.1) * math.cos(0.2)) * (m.g + 0.3 - 6.5 * e3d - 10.0 * sat(s3 / 0.003))
    assert o.u == pytest.approx(u1)


@pytest.mark.parametrize("name", ["abpsmc", "almsmc", "arbfsmc", "arbfsmc-online"])
def test_network_step_evaluation_matches_the_networks(name):
    # The cascade prefetches the networks in two block-diagonal groups per step ((x, y, z, ψ), then
    # (φ, θ)); every k equals the network evaluated alone (vectorised __call__ path), and a
    # controller without the prefetch hook gives the same commands.
    from quadlink.control.cascade import CascadeController

    fast = make_controller(name)
    slow = make_controller(name)
    slow.prefetch = None
    assert isinstance(fast, CascadeController) and fast.prefetch is not None
    rng = np.random.default_rng(3)
    for n in range(60):
        state = np.zeros(12)
        state[[0, 2, 4]] = rng.normal(0, 0.3, 3) + (0, 0, 2)
        state[[1, 3, 5, 7, 9, 11]] = rng.normal(0, 0.3, 6)
        state[[6, 8, 10]] = rng.normal(0, 0.1, 3)
        a, b = fast.update(0.004 * n, state, _ref()), slow.update(0.004 * n, state, _ref())
        np.testing.assert_allclose(a.u, b.u, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.diagnostics["gains"], b.diagnostics["gains"], rtol=1e-12)
    if name != "arbfsmc-online":  # offline: k is the network of (e, ė), the vectorised path
        e, ed = a.diagnostics["e"], a.diagnostics["edot"]
        ks = [g.evaluate(np.array([e[i]]), np.array([ed[i]]))[0] for i, g in enumerate(fast.gains)]
        np.testing.assert_allclose(a.diagnostics["gains"], ks, rtol=1e-12)
    # a non-finite channel in a prefetch group is left out; its gain returns k_max
    g0 = fast.gains[0]
    g0.step.prefetch((0, 1), (math.nan, 0.1), (0.0, 0.2))
    k_top = g0.params.k_max if name == "arbfsmc-online" else g0.scale * g0.norm.k_max
    assert g0.update(0.0, 0.0, math.nan, 0.0, 0.0, 0.0) == pytest.approx(k_top)
