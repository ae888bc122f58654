"""Control allocation: U1..U4 <-> rotor speeds, with rotor-speed saturation (Eq. 3.19, 3.23).

Model frame (FLU body).  X layout, rotors numbered as in Eq. 3.23::

    U1 = b (W1² + W2² + W3² + W4²)                       thrust [N]          (Eq. 3.19)
    U2 = l/√2 · b (−W1² + W2² + W3² − W4²)               roll torque [N·m]   (Eq. 3.23, τx)
    U3 = l/√2 · b ( W1² + W2² − W3² − W4²)               pitch torque [N·m]  (Eq. 3.23, τy)
    U4 = d (−W1² + W2² − W3² + W4²)                      yaw torque [N·m]    (Eq. 3.23, τz)

Saturation (``Mixer.mix``) keeps priorities thrust > roll/pitch > yaw, as flight-stack mixers
do (PX4's mixer desaturates yaw first):

1. U1 is clamped to [0, 4 b Ω_max²];
2. the roll/pitch torque pair is scaled by the largest β ∈ [0, 1] for which some yaw scale
   α ∈ [0, 1] keeps every W_i² in [0, Ω_max²] (the direction of the roll/pitch torque is kept);
3. then the yaw torque is scaled by the largest such α.

Steps 2-3 are a two-variable lexicographic linear program, solved exactly in closed form
(:func:`_lexicographic_scales`).  A command that fits is applied unchanged.  The allocation
(:func:`allocate`) is compiled with numba, as the physics is, because a controller that
saturates often would otherwise pay tens of microseconds of Python per control period.

The applied U is recomputed from the resulting (clipped) rotor speeds.  Thrust is never shifted
to make room for torque (no "air mode").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sim_vehicle.params import VehicleParams


@dataclass(frozen=True)
class MixResult:
    """Result of one allocation.

    rotor_speeds (4,) [rad/s]; applied_u (4,) U1..U4 [N, N·m] realised by those speeds;
    saturated: True when the command had to be reduced to fit the rotor limits.
    """

    rotor_speeds: np.ndarray
    applied_u: np.ndarray
    saturated: bool


@njit(cache=True)
def _lexicographic_scales(base, rp, yaw, w2_max):
    """Largest β ∈ [0, 1], then largest α ∈ [0, 1], with 0 ≤ base + β·rp + α·yaw ≤ w2_max.

    ``base`` (4,) must be feasible.  The yaw column has equal magnitudes and alternating signs
    (Eq. 3.23: yaw_i = s_i·Y), so with a = α|Y| every rotor bounds a from below and above by
    lines in β with the same slope (plus 0 ≤ a ≤ |Y|); β is feasible iff every lower line ≤ every
    upper line, i.e. linear conditions gap + slope·β ≥ 0, each capping β at gap/(−slope) when
    slope < 0.  Then a = min over the upper lines at that β.  Exact, no iteration.
    """
    y_mag = 0.0
    for i in range(4):
        y_mag = max(y_mag, abs(yaw[i]))
    slope = np.zeros(5)  # a ≥ lower + slope·β,  a ≤ upper + slope·β
    lower = np.zeros(5)
    upper = np.zeros(5)
    upper[0] = y_mag
    for i in range(4):
        if yaw[i] >= 0.0:  # c + βr + a ∈ [0, M]
            slope[i + 1] = -rp[i]
            lower[i + 1] = -base[i]
            upper[i + 1] = w2_max - base[i]
        else:  # c + βr − a ∈ [0, M]
            slope[i + 1] = rp[i]
            lower[i + 1] = base[i] - w2_max
            upper[i + 1] = base[i]
    beta = 1.0
    for j in range(5):
        for k in range(5):
            ds = slope[k] - slope[j]
            if ds < 0.0:
                beta = min(beta, max(upper[k] - lower[j], 0.0) / -ds)
    a = upper[0] + slope[0] * beta
    for k in range(1, 5):
        a = min(a, upper[k] + slope[k] * beta)
    alpha = min(max(a / y_mag, 0.0), 1.0) if y_mag > 0.0 else 0.0
    return beta, alpha


@njit(cache=True)
def allocate(u, A, inv, w2_max, ideal, w_out, u_out):
    """Rotor speeds ``w_out`` (4,) [rad/s] and applied ``u_out`` (4,) for command ``u`` (4,).

    A (4, 4) allocation (Eq. 3.19, 3.23), inv its inverse, w2_max = Ω_max².  ``ideal``: apply U
    exactly, speeds √max(W², 0) unclipped above.  Otherwise the saturation of the module doc.
    Returns 1 when the command was reduced, 0 when it fits, and -1 (writing nothing) when ``u``
    is not finite.
    """
    for i in range(4):
        if not math.isfinite(u[i]):
            return -1
    w2 = np.empty(4)
    for i in range(4):
        w2[i] = inv[i, 0] * u[0] + inv[i, 1] * u[1] + inv[i, 2] * u[2] + inv[i, 3] * u[3]
    lo = min(w2[0], w2[1], w2[2], w2[3])
    hi = max(w2[0], w2[1], w2[2], w2[3])
    if ideal or (lo >= 0.0 and hi <= w2_max):  # applied exactly
        for i in range(4):
            w_out[i] = math.sqrt(max(w2[i], 0.0))
            u_out[i] = u[i]
        return 0
    tol = 1e-12 * w2_max
    saturated = not (lo >= -tol and hi <= w2_max + tol)  # else feasible up to rounding: clip
    if saturated:
        u1_max = (A[0, 0] + A[0, 1] + A[0, 2] + A[0, 3]) * w2_max
        u1 = min(max(u[0], 0.0), u1_max)
        base = np.empty(4)
        rp = np.empty(4)
        yaw = np.empty(4)
        for i in range(4):
            base[i] = inv[i, 0] * u1
            rp[i] = inv[i, 1] * u[1] + inv[i, 2] * u[2]
            yaw[i] = inv[i, 3] * u[3]
        beta, alpha = _lexicographic_scales(base, rp, yaw, w2_max)
        for i in range(4):
            w2[i] = base[i] + beta * rp[i] + alpha * yaw[i]
    for i in range(4):
        w2[i] = min(max(w2[i], 0.0), w2_max)
        w_out[i] = math.sqrt(w2[i])
    for r in range(4):
        u_out[r] = A[r, 0] * w2[0] + A[r, 1] * w2[1] + A[r, 2] * w2[2] + A[r, 3] * w2[3]
    return 1 if saturated else 0


class Mixer:
    """Allocation between U1..U4 and rotor speeds for an X quadrotor (Eq. 3.19, 3.23).

    Parameters: b thrust coefficient [N·s²], d yaw-drag coefficient [N·m·s²], l arm length [m],
    omega_max rotor speed limit [rad/s].
    """

    def __init__(self, b: float, d: float, l: float, omega_max: float) -> None:
        a = l / math.sqrt(2.0)
        #: A with U = A · [W1², W2², W3², W4²] (Eq. 3.19, 3.23).
        self.allocation = np.array(
            [
                [b, b, b, b],
                [-a * b, a * b, a * b, -a * b],
                [a * b, a * b, -a * b, -a * b],
                [-d, d, -d, d],
            ]
        )
        self.allocation_inv = np.linalg.inv(self.allocation)
        self.omega_max = float(omega_max)
        self.w2_max = float(omega_max) ** 2
        self.u1_max = 4.0 * b * self.w2_max

    @classmethod
    def from_params(cls, p: VehicleParams) -> Mixer:
        return cls(p.b, p.d, p.l, p.omega_max)

    def forward(self, rotor_speeds: np.ndarray) -> np.ndarray:
        """U1..U4 [N, N·m] produced by rotor speeds [rad/s] (Eq. 3.19, 3.23)."""
        w = np.asarray(rotor_speeds, dtype=float)
        return self.allocation @ (w * w)

    def unconstrained_w2(self, u: np.ndarray) -> np.ndarray:
        """Squared rotor speeds [rad²/s²] that realise U exactly (may be negative or too large)."""
        return self.allocation_inv @ np.asarray(u, dtype=float)

    def _run(self, u: np.ndarray, ideal: bool) -> MixResult:
        u = np.ascontiguousarray(u, dtype=float)
        w, applied = np.empty(4), np.empty(4)
        status = allocate(u, self.allocation, self.allocation_inv, self.w2_max, ideal, w, applied)
        if status < 0:
            raise ValueError("u must be 4 finite numbers U1..U4")
        return MixResult(w, applied, status > 0)

    def mix(self, u: np.ndarray) -> MixResult:
        """Rotor speeds for U within [0, Ω_max], priority thrust > roll/pitch > yaw (module doc)."""
        return self._run(u, False)

    def mix_ideal(self, u: np.ndarray) -> MixResult:
        """Ideal actuators: U applied as commanded; speeds (for telemetry and Ω_r) unclipped above."""
        return self._run(u, True)
