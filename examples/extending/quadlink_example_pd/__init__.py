"""A cascaded PD controller for quadlink: position PD → roll, pitch → attitude PD (docs/extending.md)."""

import math

import numpy as np

from quadlink.control.api import AttitudeCommand, ControlOutput
from quadlink.frames import wrap_pi


class CascadedPD:
    """Model frame (NWU/FLU, z up).  kp [1/s²], kd [1/s] per x, y, z; k_att [1/s²], d_att [1/s]."""

    outputs = frozenset({"actuator", "attitude"})

    def __init__(self, model, kp=(1.5, 1.5, 4.0), kd=(2.0, 2.0, 4.0), k_att=150.0, d_att=25.0):
        self.name, self.model = "example-pd", model
        self.kp, self.kd, self.k_att, self.d_att = kp, kd, k_att, d_att
        self.last = None

    def reset(self):
        self.last = None

    def update(self, t, state, ref):
        m, g = self.model.mass, self.model.g
        if not (np.isfinite(state).all() and np.isfinite(ref.pos).all()):  # bad input: hold
            last = self.last or ControlOutput(np.array([m * g, 0, 0, 0]), AttitudeCommand(0, 0, 0, m * g), {})
            return ControlOutput(last.u, last.attitude, last.diagnostics, held=True)
        x, xd, y, yd, z, zd, phi, phid, th, thd, psi, psid = state.tolist()
        e, ed = (x - ref.pos[0], y - ref.pos[1], z - ref.pos[2]), (xd, yd, zd) - ref.vel
        acc = [ref.acc[i] - self.kp[i] * e[i] - self.kd[i] * ed[i] for i in range(3)]  # desired [m/s²]
        u1 = m * (acc[2] + g) / max(math.cos(phi) * math.cos(th), 0.5)  # Eq. 3.39, z row [N]
        c, s = math.cos(psi), math.sin(psi)  # small-angle inverse of Eq. 3.39's x, y rows
        th_d = max(min((acc[0] * c + acc[1] * s) / g, 0.5), -0.5)  # [rad]
        phi_d = max(min((acc[0] * s - acc[1] * c) / g, 0.5), -0.5)
        e_psi = wrap_pi(psi - ref.yaw)
        k, d, mod = self.k_att, self.d_att, self.model
        u2 = mod.Ix * (-k * (phi - phi_d) - d * phid)  # [N·m]
        u3 = mod.Iy * (-k * (th - th_d) - d * thd)
        u4 = mod.Iz * (-k * e_psi - d * (psid - ref.yaw_rate))
        u = np.array([u1, u2, u3, u4])
        self.last = ControlOutput(u, AttitudeCommand(phi_d, th_d, ref.yaw, u1), {"acc_d": np.array(acc)})
        return self.last


def make(model, params, **kw):
    """The factory quadlink's registry calls; gains from [plugins.example-pd] of a parameter file."""
    return CascadedPD(model, **{**params.plugins.get("example-pd", {}), **kw})
