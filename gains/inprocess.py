"""In-process plant port: the controller flies ``sim_vehicle``'s physics in one process, no sockets.

:class:`InProcessPort` is the second implementation of ``quadlink.loop.PlantPort`` (the MAVLink
link is the first), so in-process runs use exactly the flight loop ``quadlink.loop.run``.
Deterministic: the vehicle is seeded by its SimConfig, sensor noise by ``seed``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadlink.control import make_controller
from quadlink.control.api import ControlOutput
from quadlink.loop import Observation, run
from quadlink.model import NominalModel
from quadlink.record import FlightRecord
from quadlink.reference import Reference, make_reference
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.params import SimConfig, VehicleParams


class InProcessPort:
    """Plant port around a :class:`sim_vehicle.dynamics.Vehicle`.

    actuate() holds the command's U1..U4 for ``control_period`` [s] (zero-order hold, as a DAC or a
    lockstep vehicle does); observe() returns (vehicle.t, state), the state measured through
    ``sim_vehicle.sensors.measure`` when ``sensor_noise`` > 0 (scale of the telemetry noise).
    ``log_disturbance`` keeps vehicle.disturbance_now() and applied_u at each observation.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        control_period: float,
        sensor_noise: float = 0.0,
        seed: int = 0,
        log_disturbance: bool = False,
    ) -> None:
        if not (math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control period must be > 0 s, got {control_period!r}")
        n = control_period / vehicle.config.dt
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(
                f"control period {control_period} s must be a whole multiple "
                f"of the physics step {vehicle.config.dt} s"
            )
        if sensor_noise < 0:
            raise ValueError("sensor_noise must be >= 0")
        self.vehicle = vehicle
        self.control_period = control_period
        self.sensor_noise = sensor_noise
        self.rng = np.random.default_rng(seed)
        self._measure = None
        if sensor_noise > 0:
            from sim_vehicle.sensors import measure  # PHYS's telemetry noise model

            self._measure = measure
        self.log_disturbance = log_disturbance
        self.disturbance: list[np.ndarray] = []
        self.applied: list[np.ndarray] = []

    def observe(self) -> Observation:
        v = self.vehicle
        truth = v.state.copy()
        state = truth
        if self._measure is not None:
            state = np.asarray(self._measure(truth, self.rng, self.sensor_noise), dtype=float)
        if self.log_disturbance:
            self.disturbance.append(v.disturbance_now())
            self.applied.append(np.array(v.applied_u, dtype=float))
        return Observation(v.t, state, truth)

    def actuate(self, out: ControlOutput) -> None:
        self.vehicle.step(out.u, self.control_period)


def simulate(
    controller_name: str,
    reference: Reference | str = "thesis",
    vehicle_params: VehicleParams | None = None,
    sim_config: SimConfig | None = None,
    control_period: float = 0.004,
    duration: float | None = None,
    preset: str = "digital",
    *,
    model: NominalModel | None = None,
    sensor_noise: float = 0.0,
    seed: int = 0,
    controller_kw: dict[str, Any] | None = None,
    log_disturbance: bool = True,
) -> FlightRecord:
    """Fly ``controller_name`` in-process and return the flight record.

    The controller gets the nominal ``model`` (default Table 4.1), never ``vehicle_params``.
    With ``log_disturbance`` the record's ``extra`` holds ``disturbance`` (N, 6) — the vehicle's
    lumped + wind accelerations at each step — and ``applied_u`` (N, 4).
    """
    ref = make_reference(reference) if isinstance(reference, str) else reference
    vp = vehicle_params or VehicleParams()
    cfg = sim_config or SimConfig()
    model = model or NominalModel()
    ctrl = make_controller(controller_name, model, preset, **(controller_kw or {}))
    vehicle = Vehicle(vp, cfg)
    port = InProcessPort(vehicle, control_period, sensor_noise, seed, log_disturbance=log_disturbance)
    meta = {
        "controller": controller_name,
        "preset": preset,
        "controller_kw": controller_kw or {},
        "reference": ref.name,
        "reference_params": ref.params,
        "control_period": control_period,
        "physics_dt": cfg.dt,
        "disturbance": cfg.disturbance,
        "disturbance_scale": cfg.disturbance_scale,
        "seed": cfg.seed,
        "sensor_noise": sensor_noise,
        "hover_thrust": model.hover_thrust,
        "mode": "in-process",
    }
    rec = run(ctrl, ref, port, duration, FlightRecord(meta))
    if log_disturbance:
        n = len(rec)
        rec.extra["disturbance"] = np.array(port.disturbance[:n]).reshape(n, 6)
        rec.extra["applied_u"] = np.array(port.applied[:n]).reshape(n, 4)
    return rec
