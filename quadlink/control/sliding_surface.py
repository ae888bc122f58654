"""Sliding surface and boundary-layer switching function (Eq. 4.2, 4.29, 4.35, 4.42, 4.50, 4.58, 4.66)."""

from __future__ import annotations


def sliding_surface(e: float, edot: float, beta: float) -> float:
    """s = ė + β·e (Eq. 4.2).

    ``e`` is the tracking error (state − reference, thesis sign convention Eq. 4.28), ``edot`` its
    derivative, ``beta`` > 0 the surface slope [1/s].  On s = 0 the error decays as e^(−βt).
    Units of s: units of e per second.
    """
    return edot + beta * e


def sat(x: float) -> float:
    """Unit saturation: x clipped to [−1, 1].

    Used as sat(s/ε) in every switching term, including the position loop where the thesis writes
    s/‖s‖ (Eq. 4.32, 4.38); inside the boundary layer |s| < ε the switching term is the linear gain
    k/ε on s (see docs/thesis.md, "Discrete-time stability").
    """
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x
