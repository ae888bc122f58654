"""Telemetry noise: what the vehicle reports is the true state plus seeded Gaussian noise.

Model frame, thesis order (Eq. 3.38).  Standard deviations at ``sensor_noise = 1``
(:data:`NOISE_STD`): position 0.02 m, velocity 0.05 m/s, Euler angles 0.005 rad, Euler-angle rates
0.01 rad/s — roughly a GNSS/vision-aided EKF output on a small multirotor.  The noise is white
(independent per sample); ``scale`` multiplies all of them (0 → exact telemetry).
"""

from __future__ import annotations

import numpy as np

#: Standard deviation per state component at scale 1 (thesis order: pos, vel, ... angle, rate).
NOISE_STD = np.array([0.02, 0.05, 0.02, 0.05, 0.02, 0.05, 0.005, 0.01, 0.005, 0.01, 0.005, 0.01])


def measure(state: np.ndarray, rng: np.random.Generator, scale: float) -> np.ndarray:
    """A noisy copy of ``state`` (12,), noise σ = NOISE_STD · ``scale``; ``rng`` is the caller's.

    With ``scale == 0`` the copy is exact and ``rng`` is not advanced.
    """
    s = np.array(state, dtype=float)
    if scale == 0.0:
        return s
    if not np.isfinite(scale) or scale < 0.0:
        raise ValueError(f"sensor noise scale must be finite and >= 0, got {scale!r}")
    return s + rng.standard_normal(12) * NOISE_STD * scale
