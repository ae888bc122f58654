"""Vehicle physics (sim_vehicle.dynamics): Eq. 3.39, ground, actuators, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_vehicle.dynamics import PSI, PSID, XD, YD, ZD, PythonVehicle, Vehicle, X, Y, Z
from sim_vehicle.params import (
    AIRFRAME_KEYS,
    TRUTH_KEYS,
    ConfigError,
    SimConfig,
    VehicleParams,
    load_vehicle_file,
    vehicle_file_text,
)

P = VehicleParams()
MG = P.mass * P.g
WINDY = dict(disturbance="thesis", wind_speed=4.0, wind_dir_deg=30.0, turbulence="moderate", gusts=True)


def airborne(params: VehicleParams = P, config: SimConfig | None = None, z: float = 10.0, **state) -> Vehicle:
    """A vehicle placed at rest at altitude z (model frame), optional state overrides by index name."""
    v = Vehicle(params, config or SimConfig())
    s = np.zeros(12)
    s[Z] = z
    for idx, val in state.items():
        s[int(idx[1:])] = val
    v.state = s
    return v


def test_starts_at_rest_on_the_ground():
    v = Vehicle(P, SimConfig())
    assert v.t == 0.0 and v.landed
    assert np.array_equal(v.state, np.zeros(12))
    assert np.array_equal(v.rotor_speeds, np.zeros(4))
    v.step(np.array([0.5 * MG, 0.0, 0.0, 0.0]), 1.0)
    assert v.landed and v.state[Z] == 0.0 and v.t == pytest.approx(1.0)


def test_thrust_above_weight_climbs_exactly_like_constant_acceleration():
    v = Vehicle(P, SimConfig())
    u1 = 1.3 * MG
    v.step(np.array([u1, 0.0, 0.0, 0.0]), 2.0)
    a = u1 / P.mass - P.g
    assert not v.landed
    assert v.state[Z] == pytest.approx(0.5 * a * 4.0, abs=1e-9)  # RK4 is exact for constant a
    assert v.state[ZD] == pytest.approx(2.0 * a, abs=1e-9)
    assert np.allclose(v.acceleration(), [0.0, 0.0, a], atol=1e-9)


def test_hover_thrust_holds_an_airborne_vehicle_in_place():
    v = airborne(z=5.0)
    v.step(np.array([MG, 0.0, 0.0, 0.0]), 5.0)
    assert not v.landed
    assert np.allclose(v.state, [0, 0, 0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0], atol=1e-9)


def test_lift_off_then_hover_keeps_constant_climb_rate():
    v = Vehicle(P, SimConfig())
    v.step(np.array([1.2 * MG, 0, 0, 0]), 0.5)
    vz = v.state[ZD]
    v.step(np.array([MG, 0, 0, 0]), 1.0)
    assert v.state[ZD] == pytest.approx(vz, abs=1e-9) and vz > 0.9


def test_free_fall_stops_at_the_ground_and_reports_landed():
    v = airborne(z=2.0, s1=0.5)
    v.step(np.zeros(4), 0.3)
    assert not v.landed and 0.0 < v.state[Z] < 2.0
    assert v.state[ZD] == pytest.approx(-P.g * 0.3, abs=1e-9)
    v.step(np.zeros(4), 1.0)  # touchdown at t = sqrt(2·2/g) ≈ 0.64 s
    assert v.landed
    assert v.state[Z] == 0.0 and v.state[ZD] == 0.0 and v.state[XD] == 0.0
    x_touch = v.state[X]
    v.step(np.zeros(4), 1.0)
    assert v.state[X] == x_touch and v.state[Z] == 0.0


def test_vehicle_never_goes_below_ground_and_lifts_off_again():
    v = Vehicle(P, SimConfig())
    for u1 in (0.0, 0.99 * MG, MG):
        v.step(np.array([u1, 0.02, -0.02, 0.01]), 0.5)
        assert v.landed and v.state[Z] == 0.0
        assert np.array_equal(v.state, np.zeros(12))
    v.step(np.array([1.01 * MG, 0, 0, 0]), 0.5)
    assert not v.landed and v.state[Z] > 0.0


def test_positive_torques_rotate_positively_and_tilt_moves_the_vehicle():
    v = airborne()
    v.step(np.array([MG, 1e-3, 0.0, 0.0]), 0.5)
    assert v.state[6] > 0.0 and v.state[7] > 0.0
    assert v.state[YD] < 0.0  # positive roll (right wing down) → towards east = −y in NWU
    v = airborne()
    v.step(np.array([MG, 0.0, 1e-3, 0.0]), 0.5)
    assert v.state[8] > 0.0 and v.state[XD] > 0.0  # Eq. 3.39: ẍ = cφ sθ cψ U1/m
    v = airborne()
    v.step(np.array([MG, 0.0, 0.0, 1e-3]), 0.5)
    assert v.state[PSI] > 0.0 and v.state[PSID] > 0.0


def test_roll_acceleration_includes_the_gyroscopic_term_of_eq_3_39():
    v = airborne(s9=1.0)  # θ̇ = 1 rad/s, ψ̇ = 0 → φ̈ = −(Ir/Ix) θ̇ Ω_r (Eq. 3.39)
    u = np.array([MG, 0.0, 0.0, 0.05])  # yaw torque → unequal rotors → Ω_r ≠ 0
    v.step(u, 0.0)
    w = v.mixer.mix(u).rotor_speeds
    omega_r = -w[0] + w[1] - w[2] + w[3]
    assert omega_r > 10.0
    dt = 1e-4
    v.step(u, dt)
    phidd = v.state[7] / dt
    expected = -P.Ir / P.Ix * 1.0 * omega_r
    assert phidd == pytest.approx(expected, rel=1e-3)


def test_eq_3_39_gyroscopic_terms_are_not_energy_neutral():
    """Both gyroscopic terms carry a minus sign (Eq. 3.39, chosen over Eq. 3.36's +/−): with
    ψ̇ = 0 and U2 = U3 = 0 the roll/pitch energy ½(Ix φ̇² + Iy θ̇²) changes at −2 Ir Ω_r φ̇ θ̇,
    where Eq. 3.36's signs would give 0 (docs/thesis.md, "Vehicle (sim_vehicle)")."""
    v = airborne(s7=0.5, s9=1.0)
    u = np.array([MG, 0.0, 0.0, 0.05])
    w = v.mixer.mix(u).rotor_speeds
    omega_r = -w[0] + w[1] - w[2] + w[3]
    dt = 1e-4

    def energy(s):
        return 0.5 * (P.Ix * s[7] ** 2 + P.Iy * s[9] ** 2)

    e0 = energy(v.state)
    v.step(u, dt)
    power = (energy(v.state) - e0) / dt
    assert power == pytest.approx(-2 * P.Ir * omega_r * 0.5 * 1.0, rel=1e-2)
    assert abs(power) > 1e-3


def test_rotational_and_translational_energy_conserved_without_inputs():
    # With Ω_r = 0 and no torque, Eq. 3.39's rotational part conserves Ix φ̇² + Iy θ̇² + Iz ψ̇²,
    # and the ballistic part conserves ½v² + g z (per unit mass).
    v = airborne(z=100.0, s1=3.0, s3=-2.0, s7=0.7, s9=-0.4, s11=1.1)
    s0 = v.state.copy()

    def energies(s):
        rot = P.Ix * s[7] ** 2 + P.Iy * s[9] ** 2 + P.Iz * s[11] ** 2
        tr = 0.5 * (s[1] ** 2 + s[3] ** 2 + s[5] ** 2) + P.g * s[4]
        return rot, tr

    v.step(np.zeros(4), 2.0)
    assert v.state[Z] > 0.0
    for e0, e1 in zip(energies(s0), energies(v.state), strict=True):
        assert e1 == pytest.approx(e0, rel=1e-9)


def test_compiled_and_interpreted_kernels_agree():
    cfg = SimConfig(seed=5, **WINDY)
    params = VehicleParams(motor_tau=0.02)
    fast, slow = Vehicle(params, cfg), PythonVehicle(params, cfg)
    for k in range(10):
        u = np.array([1.2 * MG, 0.01 * math.sin(k), -0.01, 0.002])
        fast.step(u, 0.004)
        slow.step(u, 0.004)
    assert fast.t == slow.t
    assert np.allclose(fast.state, slow.state, rtol=0, atol=1e-12)
    assert np.allclose(fast.rotor_speeds, slow.rotor_speeds, rtol=1e-12)
    assert np.allclose(fast.disturbance_now(), slow.disturbance_now(), rtol=0, atol=1e-12)


def test_same_seed_same_trajectory_and_reset_replays_it():
    cfg = SimConfig(seed=11, **WINDY)
    a, b = Vehicle(P, cfg), Vehicle(P, cfg)
    script = [np.array([1.25 * MG, 0.003, -0.002, 0.001])] * 50
    for u in script:
        a.step(u, 0.004)
        b.step(u, 0.004)
    assert np.array_equal(a.state, b.state)
    end = a.state.copy()
    a.reset()
    assert a.t == 0.0 and a.landed and np.array_equal(a.state, np.zeros(12))
    for u in script:
        a.step(u, 0.004)
    assert np.array_equal(a.state, end)
    c = Vehicle(P, SimConfig(seed=12, **WINDY))
    for u in script:
        c.step(u, 0.004)
    assert not np.allclose(c.state, end)


def test_duration_is_rounded_to_whole_steps():
    v = Vehicle(P, SimConfig())
    v.step(np.zeros(4), 0.00123)
    assert v.t == pytest.approx(0.0012, abs=1e-15)
    v.step(np.zeros(4), 0.0)
    assert v.t == pytest.approx(0.0012, abs=1e-15)


@pytest.mark.parametrize(
    "u, duration",
    [
        ([np.nan, 0, 0, 0], 0.01),
        ([1.0, 0, 0], 0.01),
        ([np.inf, 0, 0, 0], 0.01),
        ([1, 0, 0, 0], -1.0),
        ([1, 0, 0, 0], math.nan),
    ],
)
def test_bad_step_arguments_raise_value_error_and_leave_state(u, duration):
    v = airborne()
    before = v.state.copy()
    with pytest.raises(ValueError):
        v.step(np.array(u, dtype=float), duration)
    assert np.array_equal(v.state, before)


def test_rotor_limits_saturate_and_ideal_actuators_do_not():
    big = np.array([5.0 * MG, 0.0, 0.0, 0.0])
    v = Vehicle(P, SimConfig())
    v.step(big, 0.01)
    assert v.saturated
    assert v.applied_u[0] == pytest.approx(4 * P.b * P.omega_max**2)
    assert np.all(v.rotor_speeds <= P.omega_max + 1e-9)
    ideal = Vehicle(VehicleParams(ideal_actuators=True), SimConfig())
    ideal.step(big, 0.5)
    assert np.array_equal(ideal.applied_u, big)
    assert np.all(ideal.rotor_speeds > P.omega_max)
    assert ideal.state[ZD] == pytest.approx((5.0 * P.g - P.g) * 0.5, abs=1e-9)


def test_first_order_motor_lag():
    tau = 0.05
    v = Vehicle(VehicleParams(motor_tau=tau), SimConfig())
    u = np.array([1.5 * MG, 0.0, 0.0, 0.0])
    target = v.mixer.mix(u).rotor_speeds
    v.step(u, tau)
    assert np.allclose(v.rotor_speeds, target * (1 - math.exp(-1.0)), rtol=1e-9)
    assert v.applied_u[0] == pytest.approx(P.b * np.sum(v.rotor_speeds**2))
    assert v.landed  # thrust still below weight after one time constant (0.63² · 1.5 < 1)
    v.step(u, 0.5)
    assert not v.landed


def test_true_mass_scale_is_the_plant_mass():
    params = VehicleParams(mass_scale=1.2)
    v = Vehicle(params, SimConfig())
    v.step(np.array([1.1 * MG, 0, 0, 0]), 1.0)  # nominal +10 % < true weight
    assert v.landed
    v = airborne(params)
    v.step(np.array([1.2 * MG, 0, 0, 0]), 2.0)
    assert v.state[Z] == pytest.approx(10.0, abs=1e-9)


def test_disturbance_now_and_wind_are_zero_without_disturbances():
    v = airborne()
    v.step(np.array([MG, 0, 0, 0]), 0.1)
    assert np.array_equal(v.disturbance_now(), np.zeros(6))
    assert np.array_equal(v.wind_now(), np.zeros(3))


def test_mean_wind_pushes_the_vehicle_downwind_through_drag():
    # wind FROM the east (90°) blows towards the west = +y in NWU
    v = airborne(config=SimConfig(wind_speed=5.0, wind_dir_deg=90.0))
    v.step(np.array([MG, 0, 0, 0]), 0.5)
    assert v.state[YD] > 0.0 and abs(v.state[XD]) < 1e-9
    assert v.disturbance_now()[1] > 0.0
    v.step(np.array([MG, 0, 0, 0]), 60.0)  # terminal velocity = wind speed
    assert v.state[YD] == pytest.approx(5.0, rel=1e-3)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(mass=math.nan),
        dict(mass=-1.0),
        dict(Ix=0.0),
        dict(motor_tau=-0.1),
        dict(b=math.inf),
        dict(mass="heavy"),
        dict(ideal_actuators=1),
        dict(mass=True),
        dict(omega_max=False),
        dict(inertia_scale=True),
    ],
)
def test_bad_vehicle_params_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        VehicleParams(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        (dict(mass=1e308, b=1e-300), "derived omega_max = inf"),  # Ω_max would be inf, SIM_U*_MAX NaN
        (dict(omega_max=1e200), "derived full thrust"),  # 4·b·Ω_max² overflows
        (dict(d=1e300, b=1e-300, omega_max=1e10), "d/b"),
        (dict(mass_scale=1e308), "derived true weight"),
        (dict(omega_max=290.0), "does not exceed the true weight"),  # below hover speed (≈ 293.6 rad/s)
        (dict(mass_scale=2.5), "does not exceed the true weight"),  # Ω_max sized on the nominal mass
    ],
)
def test_derived_vehicle_values_are_checked(kwargs, needle):
    with pytest.raises(ConfigError, match=needle) as exc:
        VehicleParams(**kwargs)
    assert "\n" not in str(exc.value)


def test_thrust_check_follows_ideal_actuators_and_the_true_weight():
    hover_speed = math.sqrt(P.mass * P.g / (4 * P.b))
    VehicleParams(omega_max=1.01 * hover_speed)  # just enough
    with pytest.raises(ConfigError):
        VehicleParams(omega_max=0.99 * hover_speed)
    VehicleParams(omega_max=0.99 * hover_speed, ideal_actuators=True)  # no rotor limits: allowed
    VehicleParams(mass_scale=2.5, ideal_actuators=True)
    assert VehicleParams(mass_scale=1.9).omega_max == pytest.approx(math.sqrt(2) * hover_speed)


def test_vehicle_file_without_omega_max_keeps_it_automatic(tmp_path):
    f = tmp_path / "heavy.toml"
    f.write_text("[airframe]\nmass = 3.0\n")
    params, _cfg = load_vehicle_file(f)
    assert params.omega_max == pytest.approx(math.sqrt(2 * 3.0 * P.g / (4 * P.b)))


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(dt=0.0),
        dict(dt=math.nan),
        dict(dt=0.1),
        dict(disturbance="storm"),
        dict(turbulence="x"),
        dict(wind_speed=-1.0),
        dict(sensor_noise=math.inf),
        dict(seed=-1),
        dict(seed=1.5),
        dict(gusts="yes"),
    ],
)
def test_bad_sim_config_raises_config_error(kwargs):
    with pytest.raises(ConfigError):
        SimConfig(**kwargs)


def test_vehicle_file_errors_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_vehicle_file(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[airframe]\nmass = -2.0\n")
    with pytest.raises(ConfigError, match="mass"):
        load_vehicle_file(bad)
    good = tmp_path / "good.toml"
    good.write_text("[airframe]\nmass = 1.5\n[truth]\nmotor_tau = 0.02\n[sim]\ndisturbance = 'thesis'\n")
    params, cfg = load_vehicle_file(good)
    v = Vehicle(params, cfg)
    v.step(np.array([1.6 * P.g, 0, 0, 0]), 0.5)
    assert v.state[Z] > 0.0 and v.state[Y] != 0.0


def test_physics_benchmark_reports_both_paths_and_writes_json(tmp_path, capsys):
    from sim_vehicle.bench import bench_physics, main

    r = bench_physics(0.1, python_seconds=0.05)
    assert r["compiled_steps_per_s"] > 0 and r["python_steps_per_s"] > 0
    assert r["speedup"] == pytest.approx(r["compiled_steps_per_s"] / r["python_steps_per_s"])
    assert r["realtime_factor"] == pytest.approx(r["compiled_steps_per_s"] * 1e-4)
    reps = r["compiled_repeats_steps_per_s"]
    assert len(reps) == 5 and r["compiled_steps_per_s"] == pytest.approx(float(np.median(reps)))
    assert r["realtime_factor_best_repeat"] == pytest.approx(max(reps) * 1e-4)
    assert r["realtime_factor_worst_repeat"] == pytest.approx(min(reps) * 1e-4)
    assert r["meets_target"] == (r["realtime_factor"] >= 50.0)
    with pytest.raises(ValueError):
        bench_physics(-1.0)
    assert main(["--seconds", "nan"]) == 2
    assert capsys.readouterr().err.strip().startswith("error: seconds must be > 0")
    out = tmp_path / "b.json"
    fast = ["--seconds", "0.1", "--python-seconds", "0.05"]
    assert main([*fast, "--json", str(tmp_path / "missing" / "b.json")]) == 1
    assert "cannot write" in capsys.readouterr().err
    assert main([*fast, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "real-time factor" in printed and "median" in printed
    assert "best repeat" in printed and "worst repeat" in printed and "judged on the median" in printed
    assert "Vehicle.step" in printed and "kernel alone" in printed and "overhead" in printed
    import json

    saved = json.loads(out.read_text())
    assert saved["target_realtime_factor"] == 50.0
    c = saved["step_call"]
    assert c["physics_steps_per_call"] == 40 and c["calls_per_100s_flight"] == 25_000
    assert c["overhead_us_per_call"] == pytest.approx(c["step_us_per_call"] - c["kernel_us_per_call"])
    assert c["step_over_kernel"] == pytest.approx(c["step_us_per_call"] / c["kernel_us_per_call"])
    assert c["step_s_per_100s_flight"] == pytest.approx(25_000 * c["step_us_per_call"] * 1e-6)


def test_result_does_not_depend_on_how_a_hold_is_split_into_calls():
    # the lumped Δ is a function of time inside the kernel, so one 40 ms call equals ten 4 ms calls
    cfg = SimConfig(disturbance="thesis", seed=8)
    a, b = airborne(config=cfg), airborne(config=cfg)
    u = np.array([1.05 * MG, 0.001, -0.001, 0.0005])
    for _ in range(20):
        a.step(u, 0.04)
        for _ in range(10):
            b.step(u, 0.004)
    assert a.t == pytest.approx(b.t, abs=1e-12)
    assert np.allclose(a.state, b.state, rtol=0, atol=1e-10)
    assert np.allclose(a.disturbance_now(), b.disturbance_now(), rtol=0, atol=1e-12)


# ---- ground contact: touchdown reports, and a hard impact is not turned into a landing ----------


def test_touchdown_reports_the_impact_of_a_free_fall():
    v = airborne(z=2.0, s1=0.5)  # ẋ = 0.5 m/s
    assert v.contact is None and v.touchdowns == 0
    v.step(np.zeros(4), 1.0)
    c = v.contact
    assert v.touchdowns == 1 and c is not None and c.count == 1
    t_hit = math.sqrt(2 * 2.0 / P.g)
    assert c.t == pytest.approx(t_hit, abs=1e-4)  # end of the step that reached the ground
    assert c.vertical_speed == pytest.approx(P.g * t_hit, abs=2 * P.g * 1e-4)
    assert c.horizontal_speed == pytest.approx(0.5, abs=1e-12)
    assert c.tilt == 0.0 and c.max_tilt == 0.0 and not c.flipped
    assert c.hard  # 6.3 m/s > gear_max_speed = 3 m/s
    assert v.landed and v.state[Z] == 0.0 and v.state[XD] == 0.0
    v.step(np.zeros(4), 1.0)
    assert v.touchdowns == 1 and v.contact is c  # resting is not a new touchdown


def test_hard_tilted_impact_stays_where_it_hit_and_is_not_levelled():
    v = airborne(z=1.0, s5=-14.0, s6=0.5, s10=0.3)  # 14 m/s down, rolled 0.5 rad
    v.step(np.zeros(4), 0.2)
    c = v.contact
    assert c is not None and c.hard and c.vertical_speed > 14.0
    assert c.tilt == pytest.approx(0.5, abs=1e-9)
    assert v.landed
    s = v.state
    assert s[Z] == 0.0 and s[6] == pytest.approx(0.5, abs=1e-9) and s[10] == pytest.approx(0.3, abs=1e-9)
    assert np.all(s[[XD, YD, ZD, 7, 9, 11]] == 0.0)
    assert v.tilt == pytest.approx(0.5, abs=1e-9)
    before = s.copy()
    v.step(np.array([0.5 * MG, 0.01, -0.01, 0.0]), 1.0)  # torques do not move the wreck
    assert np.array_equal(v.state, before) and v.touchdowns == 1


def test_after_a_hard_touchdown_a_gentle_one_does_not_level_the_wreck():
    """A hop after the impact (thrust still on until the autopilot cuts it) must not turn the crash
    into a landing: the gear is broken until reset."""
    v = airborne(z=0.5, s5=-6.0, s6=0.4)
    v.step(np.zeros(4), 0.2)
    assert v.contact is not None and v.contact.hard and v.landed
    v.step(np.array([2.0 * MG, 0, 0, 0]), 0.05)  # lifts the tilted wreck a little
    assert not v.landed and v.state[Z] > 0.0
    v.step(np.zeros(4), 1.0)  # and drops it again, slowly
    c = v.contact
    assert v.touchdowns == 2 and not c.hard and c.vertical_speed < 1.0
    assert v.landed and v.state[6] == pytest.approx(0.4, abs=1e-9)  # still as it hit
    v.reset()
    v.state = np.r_[np.zeros(4), 0.1, 0.0, 0.2, np.zeros(5)]
    v.step(np.zeros(4), 1.0)
    assert v.landed and v.state[6] == 0.0  # after a reset the gear settles it level again


def test_gentle_landing_is_settled_level_as_before():
    v = airborne(z=0.05, s5=-0.5, s6=0.1, s8=-0.05, s10=1.0)
    v.step(np.array([0.98 * MG, 0.0, 0.0, 0.0]), 0.5)
    c = v.contact
    assert c is not None and not c.hard and c.vertical_speed == pytest.approx(0.5, abs=0.05)
    assert c.tilt == pytest.approx(math.acos(math.cos(0.1) * math.cos(-0.05)), abs=1e-6)
    assert v.landed
    s = v.state
    assert s[6] == 0.0 and s[8] == 0.0 and s[10] == pytest.approx(1.0, abs=1e-9)  # levelled, yaw kept
    assert v.tilt == 0.0


@pytest.mark.parametrize(
    ("speed", "tilt", "hard"),
    [(2.9, 0.0, False), (3.1, 0.0, True), (0.5, 1.0, False), (0.5, 1.1, True)],
)
def test_gear_limits_decide_hard_or_settled(speed, tilt, hard):
    v = airborne(z=1e-3, s5=-speed, s8=tilt)
    v.step(np.zeros(4), 0.01)
    assert v.contact is not None and v.contact.hard is hard
    assert v.state[8] == (tilt if hard else 0.0)  # a hard touchdown keeps its attitude


def test_gear_limits_are_airframe_parameters():
    v = airborne(VehicleParams(gear_max_speed=10.0), z=1e-3, s5=-5.0)
    v.step(np.zeros(4), 0.01)
    assert v.contact is not None and not v.contact.hard
    for bad in (dict(gear_max_speed=0.0), dict(gear_max_tilt=4.0), dict(gear_max_tilt=math.nan)):
        with pytest.raises(ConfigError):
            VehicleParams(**bad)


def test_a_flip_in_the_air_is_seen_even_inside_one_step_call():
    v = airborne(z=20.0, s7=40.0)  # 40 rad/s roll: a full turn in 0.157 s
    v.step(np.array([MG, 0.0, 0.0, 0.0]), 0.1)  # at 0.1 s: rolled 4 rad, past inverted
    assert v.airborne_max_tilt == pytest.approx(math.pi, abs=1e-2)
    v.step(np.array([MG, 0.0, 0.0, 0.0]), 0.06)  # rolled ≈ 2π: upright again
    assert v.tilt < 0.3 and v.airborne_max_tilt == pytest.approx(math.pi, abs=1e-2)
    v.step(np.zeros(4), 3.0)
    c = v.contact
    assert c is not None and c.flipped and c.max_tilt == pytest.approx(math.pi, abs=1e-2)


def test_an_upside_down_vehicle_cannot_lift_off_and_counts_every_touchdown():
    v = airborne(z=0.5, s6=math.pi - 0.2)
    v.step(np.array([2.0 * MG, 0, 0, 0]), 1.0)  # thrust pushes it into the ground
    assert v.touchdowns == 1 and v.contact is not None and v.contact.hard and v.landed
    assert v.tilt == pytest.approx(math.pi - 0.2, abs=1e-9)
    v.state = np.r_[np.zeros(4), 0.3, np.zeros(7)]  # placed: no impact history, levelled on rest
    v.step(np.zeros(4), 1.0)
    assert v.touchdowns == 2 and not v.contact.hard
    v.reset()
    assert v.touchdowns == 0 and v.contact is None and v.airborne_max_tilt == 0.0


# ---- airframe files (examples/airframes/*.toml: [airframe], [truth], [sim]) ----------------------

AIRFRAMES = sorted((Path(__file__).parent.parent / "examples" / "airframes").glob("*.toml"))


def test_the_example_airframes_ship():
    assert {f.stem for f in AIRFRAMES} >= {"thesis", "hummingbird"}


@pytest.mark.parametrize("path", AIRFRAMES, ids=lambda p: p.stem)
def test_every_example_airframe_loads_hovers_and_uses_all_three_tables(path):
    from sim_vehicle.params import tomllib  # tomli on Python 3.10

    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert set(data) == {"airframe", "truth", "sim"}
    assert set(data["airframe"]) == set(AIRFRAME_KEYS) and set(data["truth"]) == set(TRUTH_KEYS)
    params, config = load_vehicle_file(path)
    v = airborne(params, config, z=5.0)
    v.step(np.array([params.true_mass * params.g, 0.0, 0.0, 0.0]), 0.5)  # hover thrust holds it
    assert not v.landed and abs(v.state[Z] - 5.0) < 0.2 and not v.saturated


def test_thesis_airframe_is_table_4_1():
    params, config = load_vehicle_file(next(f for f in AIRFRAMES if f.stem == "thesis"))
    assert params == VehicleParams() and config == SimConfig()  # the defaults are Table 4.1


def test_hummingbird_comments_match_its_numbers():
    """The file's stated derived figures (thrust-to-weight, hover-speed drag) follow from its values."""
    params, _ = load_vehicle_file(next(f for f in AIRFRAMES if f.stem == "hummingbird"))
    full_thrust = 4 * params.b * params.omega_max**2
    assert full_thrust == pytest.approx(50.0, rel=0.01)
    assert full_thrust / (params.mass * params.g) == pytest.approx(10.0, rel=0.03)
    hover_speed = math.sqrt(params.mass * params.g / (4 * params.b))
    assert params.drag_coeff == pytest.approx(1.19e-4 * 4 * hover_speed, rel=0.02)  # RotorPy k_d


def test_old_vehicle_table_is_a_clear_one_line_error(tmp_path):
    f = tmp_path / "old.toml"
    f.write_text("[vehicle]\nmass = 1.5\n[sim]\nseed = 2\n")
    with pytest.raises(ConfigError) as exc:
        load_vehicle_file(f)
    msg = str(exc.value)
    assert "\n" not in msg and "[airframe]" in msg and "[truth]" in msg and "[vehicle]" in msg


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[airframe]\nmotor_tau = 0.02\n", "'motor_tau' in [airframe]; it belongs in [truth]"),
        ("[truth]\nmass = 2.0\n", "'mass' in [truth]; it belongs in [airframe]"),
        ("[sim]\nmass = 2.0\n", "belongs in [airframe]"),
        ("[airframe]\nmasss = 2.0\n", "unknown key 'masss' in [airframe]; known: mass, g"),
        ("[wind]\nspeed = 2.0\n", "unknown tables ['wind']"),
        ("airframe = 3\n", "airframe must be a table"),
        ("[truth]\ngear_max_tilt = 9.0\n", "gear_max_tilt must be <= pi"),
        ("[sim]\nextra = 1\n", "unknown key 'extra' in [sim]"),
    ],
)
def test_misplaced_or_unknown_keys_name_the_right_table(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_vehicle_file(f)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
    assert str(f) in str(exc.value)


def test_vehicle_file_text_round_trips(tmp_path):
    params = VehicleParams(
        mass=1.4, Ir=5e-5, motor_tau=0.01, ideal_actuators=True, mass_scale=1.1, gear_max_speed=2.0
    )
    config = SimConfig(
        dt=5e-4, seed=7, disturbance="thesis", disturbance_scale=0.15, turbulence="light", gusts=True
    )
    f = tmp_path / "rt.toml"
    f.write_text(vehicle_file_text(params, config, header="written by a test\nsecond line"))
    text = f.read_text()
    assert text.startswith("# written by a test\n# second line\n")
    assert load_vehicle_file(f) == (params, config)
    assert f"omega_max = {params.omega_max!r}" in text  # Ω_max as computed, not "automatic"


def test_a_directory_is_not_a_vehicle_file(tmp_path):
    with pytest.raises(ConfigError, match="is a directory"):
        load_vehicle_file(tmp_path)


@pytest.mark.parametrize("path", AIRFRAMES, ids=lambda p: p.stem)
def test_the_controller_reads_the_same_nominal_airframe(path):
    """``quadlink fly --vehicle FILE`` reads [airframe] only; both sides see the same nominal values."""
    from quadlink.model import ModelFileError, NominalModel

    try:
        nominal = NominalModel.from_toml(path)
    except ModelFileError as exc:  # the reader of top-level keys, before [airframe]
        if "unknown keys ['airframe'" in str(exc):
            pytest.skip("quadlink's [airframe] reader is not merged on this branch yet")
        raise
    params, _ = load_vehicle_file(path)
    assert {k: getattr(nominal, k) for k in AIRFRAME_KEYS} == {k: getattr(params, k) for k in AIRFRAME_KEYS}


def test_a_rejected_non_finite_command_changes_nothing_wind_included():
    """A NaN command raises before any physics step or wind draw: the vehicle then flies on exactly as
    one that never received it (turbulence and gusts seeded)."""
    cfg = SimConfig(seed=3, wind_speed=5.0, turbulence="moderate", gusts=True)
    a, b = Vehicle(VehicleParams(), cfg), Vehicle(VehicleParams(), cfg)
    hover = np.array([VehicleParams().mass * 9.81, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        a.step(np.array([np.nan, 0.0, 0.0, 0.0]), 0.004)
    for v in (a, b):
        v.step(hover, 0.5)
    np.testing.assert_array_equal(a.state, b.state)
