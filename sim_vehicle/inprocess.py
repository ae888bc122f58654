"""In-process plant port: a controller flies ``sim_vehicle``'s physics and autopilot in one process.

:class:`InProcessPort` is the second implementation of the flight loop's plant port (contract C2;
``quadlink.link``'s MAVLink port is the first), so in-process runs use exactly the flight loop of
MAVLink runs.  It runs the same :class:`sim_vehicle.autopilot.Autopilot` as ``sim-vehicle``, through
the same tick loop (:func:`sim_vehicle.autopilot.fly_ticks`, inner tick 1 ms), the way a lockstep
vehicle runs it: each ``actuate()`` is one setpoint followed by one control period of physics.

* ``output="actuator"``: the command's U1..U4 [N, N·m] are held for the control period (as by
  SET_ACTUATOR_CONTROL_TARGET in OFFBOARD).
* ``output="attitude"``: the command's attitude and thrust go to the vehicle's own inner attitude
  loop, encoded as SET_ATTITUDE_TARGET is on the wire (quaternion and normalised thrust rounded to
  float32), so that the in-process run and the same lockstep MAVLink flight agree to ~1e-6 m.
* ``wire=True`` also puts the actuator command (controls normalised by the float32 actuator scales,
  clipped to [−1, 1] / [0, 1]) and the observation (float32 NED telemetry, millisecond time) through
  what MAVLink carries — to compare with a MAVLink flight bit for bit.

The autopilot's safety behaviour applies: a crash (touchdown beyond SIM_CRASH_SPEED / SIM_CRASH_TILT,
or a flip) cuts the motors; :attr:`InProcessPort.crashed` and :meth:`InProcessPort.outcome` report
it.  Deterministic: the vehicle is seeded by its SimConfig, the sensor noise by ``seed``.  Nothing
here imports ``quadlink`` (``sim_vehicle`` never does): the observation is a structural match of
``quadlink.loop.Observation`` and commands are read by attribute (``u``, ``attitude``).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from sim_vehicle import frames, sensors
from sim_vehicle.autopilot import INNER_TICK_S, Airframe, Autopilot, Event, fly_ticks
from sim_vehicle.commands import (
    MASK_PITCH_RATE_IGNORE,
    MASK_ROLL_RATE_IGNORE,
    MASK_YAW_RATE_IGNORE,
    ActuatorSetpoint,
    AttitudeSetpoint,
    decode_actuator_target,
    decode_attitude_target,
)
from sim_vehicle.param_table import ParamTable, f32
from sim_vehicle.personality import PERSONALITIES

RATES_IGNORED = MASK_ROLL_RATE_IGNORE | MASK_PITCH_RATE_IGNORE | MASK_YAW_RATE_IGNORE


class PortObservation(NamedTuple):
    """t [s] vehicle time; state (12,) measured model state (Eq. 3.38); truth (12,) true state."""

    t: float
    state: np.ndarray
    truth: np.ndarray | None


def actuator_controls(u: Any, scales: tuple[float, float, float, float]) -> list[float]:
    """SET_ACTUATOR_CONTROL_TARGET controls[0..3] as a companion encodes U1..U4 [N, N·m] (model
    frame): FRD torques / scale clipped to [−1, 1], thrust / scale clipped to [0, 1], non-finite → 0,
    each rounded to float32 (the wire type).  (The companion's encoder is ``quadlink.link``'s;
    ``sim_vehicle`` cannot import it, tests/test_vehicle_mavlink_inprocess.py checks they agree.)"""
    tx, ty, tz = frames.frd_from_flu((float(u[1]), float(u[2]), float(u[3])))
    c = [tx / scales[1], ty / scales[2], tz / scales[3], float(u[0]) / scales[0]]
    c = [v if math.isfinite(v) else 0.0 for v in c]
    return [f32(min(1.0, max(-1.0, v))) for v in c[:3]] + [f32(min(1.0, max(0.0, c[3])))]


def attitude_target(roll: float, pitch: float, yaw: float, thrust: float, max_thrust: float) -> tuple:
    """SET_ATTITUDE_TARGET (q, thrust) as a companion encodes a model-frame attitude [rad] and
    collective thrust U1 [N]: q = (w, x, y, z) of FRD in NED, thrust = U1 / ``max_thrust`` clipped to
    [0, 1], all float32."""
    angles = [a if math.isfinite(a) else 0.0 for a in (roll, pitch, yaw)]
    q = [f32(x) for x in frames.ned_quat_from_model(*angles)]
    t = thrust / max_thrust if math.isfinite(thrust) else 0.0
    return q, f32(min(1.0, max(0.0, t)))


class InProcessPort:
    """Plant port around a :class:`sim_vehicle.dynamics.Vehicle` and the vehicle's autopilot.

    vehicle: the physics (its state and clock are used as they are: a vehicle advanced on the
    ground first starts from there); control_period [s]: physics time per ``actuate()``, a whole
    number of physics steps; output: "actuator" | "attitude"; sensor_noise: scale of the telemetry
    noise of ``sim_vehicle.sensors`` (0 = exact), seeded by ``seed``; wire: round commands and
    observations as MAVLink does (see the module docstring); max_thrust [N]: the thrust the
    companion normalises SET_ATTITUDE_TARGET.thrust by (default SIM_U1_MAX); personality: whose
    parameters and behaviour (default "sim"); params: parameter overrides {name: value};
    log_disturbance: keep ``vehicle.disturbance_now()`` and ``applied_u`` at each observation.

    The vehicle is armed and put in OFFBOARD at construction (this port is its only commander).
    """

    def __init__(
        self,
        vehicle: Any,
        control_period: float,
        output: str = "actuator",
        sensor_noise: float = 0.0,
        seed: int = 0,
        *,
        wire: bool = False,
        max_thrust: float | None = None,
        personality: str = "sim",
        params: dict[str, float] | None = None,
        log_disturbance: bool = False,
    ) -> None:
        if not (math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control period must be > 0 s, got {control_period!r}")
        dt = vehicle.config.dt
        n = control_period / dt
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(
                f"control period {control_period} s must be a whole multiple of the physics step {dt} s"
            )
        if output not in ("actuator", "attitude"):
            raise ValueError(f"output must be 'actuator' or 'attitude', got {output!r}")
        if not (math.isfinite(sensor_noise) and sensor_noise >= 0):
            raise ValueError("sensor_noise must be >= 0")
        if personality not in PERSONALITIES:
            raise ValueError(f"personality must be one of {sorted(PERSONALITIES)}, got {personality!r}")
        pers = PERSONALITIES[personality]
        if output == "actuator" and not pers.actuator_setpoints:
            raise ValueError(
                f"the {personality} personality takes no actuator setpoints; use output='attitude'"
            )
        self.vehicle = vehicle
        self.control_period = control_period
        self.output = output
        self.sensor_noise = sensor_noise
        self.wire = wire
        self.rng = np.random.default_rng(seed)
        self._steps = int(round(n))
        self._steps_per_tick = max(1, round(INNER_TICK_S / dt))
        p = vehicle.params
        self.table = ParamTable(pers.specs(p))
        for name, value in (params or {}).items():
            err = self.table.set(name, value)
            if err is not None:
                raise ValueError(err)
        self.autopilot = Autopilot(
            Airframe(p.mass, p.g, (p.Ix, p.Iy, p.Iz)), self.table, pers.names, pers.behaviour
        )
        t = self.table
        self._scales = (t["SIM_U1_MAX"], t["SIM_U2_MAX"], t["SIM_U3_MAX"], t["SIM_U4_MAX"])
        self.max_thrust = float(max_thrust) if max_thrust is not None else self._scales[0]
        if not (math.isfinite(self.max_thrust) and self.max_thrust > 0):
            raise ValueError(f"max_thrust must be > 0 N, got {max_thrust!r}")
        #: the one actuator setpoint this port gives (its ``u`` refilled by each ``actuate()``)
        self._actuator_sp = ActuatorSetpoint(np.zeros(4))
        self.events: list[Event] = []
        self.log_disturbance = log_disturbance
        self.disturbance: list[np.ndarray] = []
        self.applied: list[np.ndarray] = []
        self.autopilot.start_offboard(vehicle.t, vehicle.t, vehicle.state)

    # ------------------------------------------------------------------ port
    def observe(self) -> PortObservation:
        v = self.vehicle
        truth = np.array(v.state, dtype=float)
        state = sensors.measure(truth, self.rng, self.sensor_noise) if self.sensor_noise > 0 else truth
        t = v.t
        if self.wire:
            ned = frames.ned_state_from_model(state)
            ned = frames.NedState(
                tuple(f32(x) for x in ned.pos),  # type: ignore[arg-type]
                tuple(f32(x) for x in ned.vel),  # type: ignore[arg-type]
                f32(ned.roll),
                f32(ned.pitch),
                f32(ned.yaw),
                f32(ned.p),
                f32(ned.q),
                f32(ned.r),
            )
            state = frames.model_state_from_ned(ned)
            t = math.floor(t * 1000.0 + 1e-9) / 1000.0
        if self.log_disturbance:
            self.disturbance.append(v.disturbance_now())
            self.applied.append(np.array(v.applied_u, dtype=float))
        return PortObservation(t, state, truth)

    def actuate(self, out: Any) -> None:
        """One setpoint from ``out`` (``u`` for actuator output, ``attitude`` for attitude output),
        then one control period of physics under the autopilot."""
        ap, v = self.autopilot, self.vehicle
        sp: ActuatorSetpoint | AttitudeSetpoint | str
        if self.output == "actuator":
            u = out.u
            if u is None:
                raise ValueError("output 'actuator' needs a controller that gives U1..U4")
            if self.wire:
                sp = decode_actuator_target(actuator_controls(u, self._scales), 0, self._scales)
            else:
                sp = self._actuator_sp
                sp.u[:] = u
        else:
            a = out.attitude
            if a is None:
                raise ValueError("output 'attitude' needs a controller that gives an attitude command")
            q, thrust = attitude_target(a.roll, a.pitch, a.yaw, float(a.thrust), self.max_thrust)
            rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
            mask = RATES_IGNORED
            if getattr(a, "body_rates", None) is not None:
                rates = tuple(f32(x) for x in frames.frd_from_flu(a.body_rates))  # type: ignore[assignment]
                mask = 0
            sp = decode_attitude_target(q, rates, thrust, mask)
        if isinstance(sp, str):
            raise ValueError(f"command rejected by the vehicle: {sp}")
        clock = v.t
        ap.setpoint_received(sp, clock)
        fly_ticks(v, ap, self._steps, self._steps_per_tick, clock, self._on_tick)

    def _on_tick(self, events: list[Event]) -> None:
        if events:
            self.events.extend(events)

    # ------------------------------------------------------------------ outcome
    @property
    def crashed(self) -> bool:
        return self.autopilot.crashed

    def outcome(self) -> dict[str, str]:
        """{"status": "complete" | "crashed" | "disarmed", "cause": text} of the run so far."""
        ap = self.autopilot
        if ap.crashed:
            return {"status": "crashed", "cause": ap.crash_text}
        if not ap.armed:
            last = next((e.text for e in reversed(self.events) if "isarm" in e.text), "disarmed")
            return {"status": "disarmed", "cause": last}
        return {"status": "complete", "cause": ""}
