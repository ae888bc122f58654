"""Geometric tracking controller on SE(3) (``se3``): a whole :class:`~quadlink.control.api.Controller`
that is not the thesis's (docs/thesis.md lists it as a baseline).

Reference: T. Lee, M. Leok and N. H. McClamroch, "Geometric tracking control of a quadrotor UAV on
SE(3)", 49th IEEE Conference on Decision and Control, pp. 5420-5425, 2010 — in the form of
RotorPy's ``SE3Control`` (S. Folk et al., the usual baseline): gains per unit mass and inertia,
Ω_d = (0, 0, ψ̇_d) in place of the desired angular velocity derived from R_d.

Model frame (NWU world, FLU body, z up; e3 = (0, 0, 1)); position p, velocity v [m, m/s]; R the
body-to-world rotation of the Z-Y-X Euler angles (φ, θ, ψ) of the state; Ω the FLU body rates,
from the state's Euler-angle rates (:func:`quadlink.frames.body_rates_from_euler_rates`):

    e_x = p − p_d,  e_v = v − v_d
    F   = m·(−k_x∘e_x − k_v∘e_v + p̈_d + g·e3)                 desired force [N] (Lee Eq. 12 with m)
    U1  = F · R e3                                            thrust along the body z axis [N]
    b3d = F/|F|,  b1c = (cos ψ_d, sin ψ_d, 0),  b2d = b3d × b1c/|b3d × b1c|,  b1d = b2d × b3d
    R_d = [b1d  b2d  b3d]
    e_R = ½ (R_dᵀR − RᵀR_d)^∨,  e_Ω = Ω − (0, 0, ψ̇_d)
    M   = J·(−k_R∘e_R − k_Ω∘e_Ω) + Ω × JΩ                      U2, U3, U4 [N·m] (Lee Eq. 16)

with J = diag(I_x, I_y, I_z) of the nominal model.  Safety additions (not in the paper): the tilt of
b3d is limited to max_tilt (the cascade's limit) with F_z floored at u1_min_frac·m·g, and with
``input_clamp`` U1..U4 are clamped to the nominal rotor limits (``saturated`` says either).  The
plant of the thesis (Eq. 3.39) integrates Euler angles with Euler-rate accelerations U/I; the
rigid-body kinematics used here differ from it at second order in the angles and rates, which the
feedback absorbs.

Outputs: ``u`` = (U1, M) and ``attitude`` = the Euler angles of R_d with thrust U1.  Diagnostics:
``e_x``, ``e_v`` (3, world), ``e_R``, ``e_W`` (3, body) and ``tilt_limited`` (0/1).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadlink.control.api import AttitudeCommand, ControlOutput, hold
from quadlink.control.cascade import input_limits, usable_inputs
from quadlink.control.params import ControllerParams, SE3Params
from quadlink.frames import body_rates_from_euler_rates
from quadlink.model import NominalModel
from quadlink.reference import RefSample

Vec = tuple[float, float, float]


def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec) -> Vec:
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    return (a[0] / n, a[1] / n, a[2] / n)


def rotation_zyx(phi: float, theta: float, psi: float) -> tuple[Vec, Vec, Vec]:
    """Columns (b1, b2, b3) of R = Rz(ψ)·Ry(θ)·Rx(φ) (body-to-world, Eq. 3.16)."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    b1 = (cth * cps, cth * sps, -sth)
    b2 = (sph * sth * cps - cph * sps, sph * sth * sps + cph * cps, sph * cth)
    b3 = (cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth)
    return b1, b2, b3


def attitude_error(r: tuple[Vec, Vec, Vec], rd: tuple[Vec, Vec, Vec]) -> Vec:
    """e_R = ½ (R_dᵀR − RᵀR_d)^∨ for rotations given by their columns; (R_dᵀR)_ij = b_dᵢ·b_j."""

    def dot(a: Vec, b: Vec) -> float:
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    # vee of the skew part S = ½(A − Aᵀ), A = R_dᵀR: (S32, S13, S21)
    return (
        0.5 * (dot(rd[2], r[1]) - dot(rd[1], r[2])),
        0.5 * (dot(rd[0], r[2]) - dot(rd[2], r[0])),
        0.5 * (dot(rd[1], r[0]) - dot(rd[0], r[1])),
    )


class SE3Controller:
    """Lee et al.'s geometric controller (module docstring).  Gains per unit mass/inertia, per axis:
    kx [1/s²], kv [1/s] (world x, y, z), kR [1/s²], kw [1/s] (body x, y, z)."""

    outputs: frozenset[str] = frozenset({"actuator", "attitude"})

    def __init__(
        self,
        model: NominalModel,
        gains: SE3Params,
        *,
        max_tilt: float,
        u1_min_frac: float = 0.1,
        input_clamp: bool = True,
        name: str = "se3",
    ) -> None:
        self.name = name
        self.model = model
        self.gains = gains
        self.tan_tilt = math.tan(max_tilt)
        self.fz_min = u1_min_frac * model.hover_thrust
        self.input_clamp = bool(input_clamp)
        self.limits = input_limits(model)
        self.inertia = (model.Ix, model.Iy, model.Iz)
        self.reset()

    def reset(self) -> None:
        self._last: ControlOutput | None = None

    def _held(self) -> ControlOutput:
        z3 = np.zeros(3)
        return hold(
            self._last,
            self.model.hover_thrust,
            {"e_x": z3, "e_v": z3, "e_R": z3, "e_W": z3, "tilt_limited": 0.0},
        )

    def update(self, t: float, state: np.ndarray, ref: RefSample) -> ControlOutput:
        """One step at flight time t [s] from the model-frame state (12,) and the reference sample."""
        inputs = usable_inputs(t, state, ref)
        if inputs is None:
            return self._held()
        sv, rv = inputs
        x, xd, y, yd, z, zd, phi, phid, th, thd, psi, psid = sv
        g = self.gains
        m, grav = self.model.mass, self.model.g
        # desired force (Lee Eq. 12), world frame
        ex = (x - rv[0], y - rv[1], z - rv[2])
        ev = (xd - rv[3], yd - rv[4], zd - rv[5])
        f = [m * (-g.kx[i] * ex[i] - g.kv[i] * ev[i] + rv[6 + i]) for i in range(3)]
        f[2] += m * grav
        # tilt limit of b3d (safety, not in the paper)
        fz = max(f[2], self.fz_min)
        h = math.hypot(f[0], f[1])
        hmax = fz * self.tan_tilt
        tilt_limited = h > hmax or fz != f[2]
        if h > hmax:
            f[0], f[1] = f[0] * hmax / h, f[1] * hmax / h
        fvec = (f[0], f[1], fz)
        r = rotation_zyx(phi, th, psi)
        u1 = fvec[0] * r[2][0] + fvec[1] * r[2][1] + fvec[2] * r[2][2]  # F · R e3
        # desired attitude
        b3d = _unit(fvec)
        b1c = (math.cos(rv[9]), math.sin(rv[9]), 0.0)
        b2d = _unit(_cross(b3d, b1c))
        b1d = _cross(b2d, b3d)
        rd = (b1d, b2d, b3d)
        e_r = attitude_error(r, rd)
        w = body_rates_from_euler_rates(phi, th, phid, thd, psid)
        e_w = (w[0], w[1], w[2] - rv[10])
        jx, jy, jz = self.inertia
        jw = (jx * w[0], jy * w[1], jz * w[2])
        gyro = _cross(w, jw)
        u2 = jx * (-g.kR[0] * e_r[0] - g.kw[0] * e_w[0]) + gyro[0]  # Lee Eq. 16
        u3 = jy * (-g.kR[1] * e_r[1] - g.kw[1] * e_w[1]) + gyro[1]
        u4 = jz * (-g.kR[2] * e_r[2] - g.kw[2] * e_w[2]) + gyro[2]
        sat = tilt_limited
        if self.input_clamp:
            l1, l2, l3, l4 = self.limits
            c1, c2, c3, c4 = (
                min(max(u1, 0.0), l1),
                min(max(u2, -l2), l2),
                min(max(u3, -l3), l3),
                min(max(u4, -l4), l4),
            )
            sat = sat or (c1, c2, c3, c4) != (u1, u2, u3, u4)
            u1, u2, u3, u4 = c1, c2, c3, c4
        if not math.isfinite(u1 + u2 + u3 + u4):
            return self._held()
        # Euler angles of R_d (Z-Y-X): R31 = −sin θ, R32 = sin φ cos θ, R33, R21, R11
        roll_d = math.atan2(b2d[2], b3d[2])
        pitch_d = -math.asin(min(max(b1d[2], -1.0), 1.0))
        yaw_d = math.atan2(b1d[1], b1d[0])
        diag: dict[str, float | np.ndarray] = {
            "e_x": np.array(ex), "e_v": np.array(ev), "e_R": np.array(e_r), "e_W": np.array(e_w),
            "tilt_limited": float(tilt_limited),
        }  # fmt: skip
        out = ControlOutput(
            np.array((u1, u2, u3, u4)), AttitudeCommand(roll_d, pitch_d, yaw_d, u1), diag, sat
        )
        self._last = out
        return out


def se3(model: NominalModel, params: ControllerParams, **kw: Any) -> SE3Controller:
    """The SE(3) controller with ``[se3]`` gains and the tilt limit, U1 floor and input clamp of
    ``params``."""
    from quadlink.control.factory import _no_options

    _no_options("se3", kw)
    return SE3Controller(
        model,
        params.se3,
        max_tilt=params.max_tilt,
        u1_min_frac=params.u1_min_frac,
        input_clamp=params.input_clamp,
    )
