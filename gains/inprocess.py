"""In-process runs: :func:`simulate` flies a quadlink controller on ``sim_vehicle``'s physics and
autopilot in one process, no sockets.

The plant port is :class:`sim_vehicle.inprocess.InProcessPort` (it lives with the vehicle: it needs
nothing from gains), so in-process runs use exactly the flight loop ``quadlink.loop.run`` and the
vehicle's own autopilot.  Deterministic: the vehicle is seeded by its SimConfig, sensor noise by
``seed``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadlink.control import make_controller
from quadlink.loop import run
from quadlink.model import NominalModel
from quadlink.record import FlightRecord, capacity_for
from quadlink.reference import Reference, make_reference
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.inprocess import InProcessPort
from sim_vehicle.params import SimConfig, VehicleParams

__all__ = ["InProcessPort", "simulate"]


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
    output: str = "actuator",
) -> FlightRecord:
    """Fly ``controller_name`` in-process and return the flight record.

    The controller gets the nominal ``model`` (default Table 4.1), never ``vehicle_params``.
    ``output`` "actuator" holds the controller's U1..U4; "attitude" hands its attitude command to
    the vehicle's inner loop (thrust normalised by the model's ``max_thrust``, as over MAVLink).
    With ``log_disturbance`` the record's ``extra`` holds ``disturbance`` (N, 6) — the vehicle's
    lumped + wind accelerations at each step — and ``applied_u`` (N, 4).  ``meta["outcome"]`` is the
    vehicle's verdict ({"status": "complete" | "crashed" | "disarmed", "cause": …}).
    """
    ref = make_reference(reference) if isinstance(reference, str) else reference
    vp = vehicle_params or VehicleParams()
    cfg = sim_config or SimConfig()
    model = model or NominalModel()
    ctrl = make_controller(controller_name, model, preset, **(controller_kw or {}))
    vehicle = Vehicle(vp, cfg)
    port = InProcessPort(
        vehicle,
        control_period,
        output,
        sensor_noise,
        seed,
        max_thrust=model.max_thrust,
        log_disturbance=log_disturbance,
    )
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
        "output": output,
    }
    record = FlightRecord(meta, capacity_for(ref.duration if duration is None else duration, control_period))
    rec = run(ctrl, ref, port, duration, record)
    rec.meta["outcome"] = port.outcome()
    if log_disturbance:
        n = len(rec)
        rec.extra["disturbance"] = np.array(port.disturbance[:n]).reshape(n, 6)
        rec.extra["applied_u"] = np.array(port.applied[:n]).reshape(n, 4)
    return rec
