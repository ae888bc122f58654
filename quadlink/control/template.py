"""A controller to copy: the :class:`~quadlink.control.api.Controller` protocol with every symbol's
unit and frame, one ``update()``, the input guard every flight controller needs, and its factory.

Copy this file into your own package, rename the class, replace the body of ``update`` (between
the two ``---`` lines) with your law, and register the factory as an entry point
(docs/extending.md)::

    [project.entry-points."quadlink.controllers"]
    my-ctrl = "my_package.my_controller:make_controller"

Then ``quadlink fly --ctrl my-ctrl`` flies it over MAVLink and ``quadlink compare --controllers
my-ctrl`` compares it.  As shipped, the law is the simplest one that keeps a nominal vehicle in
the air: hover thrust along the body z axis, PD on the attitude towards level at the reference yaw;
it does not track a position.

Frames and units (quadlink.frames): the *model frame* of the thesis — NWU world (x north, y west,
z up), FLU body (x forward, y left, z up), Z-Y-X Euler angles φ (roll), θ (pitch), ψ (yaw).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadlink.control.api import AttitudeCommand, ControlOutput, hold
from quadlink.control.cascade import usable_inputs
from quadlink.control.params import ControllerParams
from quadlink.frames import wrap_pi
from quadlink.model import NominalModel
from quadlink.reference import RefSample


class TemplateController:
    """Hover thrust and a level attitude (replace with your law).

    model: the *nominal* vehicle (mass m [kg], g [m/s²], inertia I_x, I_y, I_z [kg·m²], ...), never
    the simulator's truth; k_att [1/s²], d_att [1/s]: attitude PD gains per unit inertia.
    """

    #: which commands ``update`` gives: "actuator" (U1..U4) and/or "attitude" (φ_d, θ_d, ψ_d, U1)
    outputs: frozenset[str] = frozenset({"actuator", "attitude"})

    def __init__(self, model: NominalModel, k_att: float = 100.0, d_att: float = 20.0) -> None:
        self.name = "template"  # label in logs and tables
        self.model = model
        self.k_att, self.d_att = k_att, d_att
        self.reset()

    def reset(self) -> None:
        """Back to the initial state; the loop calls it before the first step."""
        self._last: ControlOutput | None = None  # the last good command (held on bad input)

    def update(self, t: float, state: np.ndarray, ref: RefSample) -> ControlOutput:
        """One control step.

        t [s]: flight time (vehicle clock, 0 at the first step; use differences as dt).
        state (12,): [x, ẋ, y, ẏ, z, ż, φ, φ̇, θ, θ̇, ψ, ψ̇] (Eq. 3.38) [m, m/s, rad, rad/s], model frame;
            φ̇, θ̇, ψ̇ are Euler-angle rates.
        ref: pos, vel, acc (3,) [m, m/s, m/s²] NWU; yaw ψ_d [rad], yaw_rate [rad/s], yaw_acc [rad/s²].
        Returns u = (U1 [N], U2, U3, U4 [N·m] about the FLU body axes) and/or the attitude command.
        """
        inputs = usable_inputs(t, state, ref)  # None: NaN, inf or absurd values — never fly them
        if inputs is None:
            return self._hold()
        sv, rv = inputs  # 12 floats of the state; 12 of the reference (pos, vel, acc, ψ_d, ψ̇_d, ψ̈_d)
        x, xd, y, yd, z, zd, phi, phid, th, thd, psi, psid = sv
        m = self.model
        # --- your law: from (sv, rv) to U1..U4 -----------------------------------------------------
        u1 = m.mass * m.g / max(math.cos(phi) * math.cos(th), 0.5)  # [N]: weight along body z
        e_psi = wrap_pi(psi - rv[9])  # [rad], the short way round
        u2 = m.Ix * (-self.k_att * phi - self.d_att * phid)  # [N·m]
        u3 = m.Iy * (-self.k_att * th - self.d_att * thd)
        u4 = m.Iz * (-self.k_att * e_psi - self.d_att * (psid - rv[10]))
        attitude = AttitudeCommand(roll=0.0, pitch=0.0, yaw=rv[9], thrust=u1)
        diagnostics = {"e_psi": e_psi}  # any named floats or arrays: the flight record keeps them
        # --------------------------------------------------------------------------------------------
        u = np.array([u1, u2, u3, u4])
        if not np.isfinite(u).all():
            return self._hold()
        self._last = ControlOutput(u, attitude, diagnostics)
        return self._last

    def _hold(self) -> ControlOutput:
        """The last good command (hover if none), marked held: the input was not usable."""
        return hold(self._last, self.model.hover_thrust, {"e_psi": 0.0})


def make_controller(model: NominalModel, params: ControllerParams, **kw: Any) -> TemplateController:
    """The factory the registry calls: ``f(model, params, **kw) -> Controller``.  ``params`` is the
    controller parameter file (shared settings such as ``max_tilt_deg``; your own values can live in
    a ``[plugins.<name>]`` table: ``params.plugins.get("template", {})``); ``kw`` are the keyword
    arguments of :func:`quadlink.control.make_controller`."""
    return TemplateController(model, **{**params.plugins.get("template", {}), **kw})
