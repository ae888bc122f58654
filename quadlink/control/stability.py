"""Discrete-time and delay stability conditions of the presets.

``python -m quadlink.control.stability [T] [--delay D] [--params FILE]``

Prints T·(μ_i + k_i/ε_i) per channel (k_i: SMC's fixed gain, the thesis law's lower bound η, the
tracking law's upper bound k_max) for a control period T [s] (default 0.004 s, 250 Hz), and each
preset's physical gain limits at that rate (:mod:`quadlink.control.limits`).  With
``--delay D`` (the loop's transport delay [s]: telemetry latency + command latency, i.e. twice
the one-way latency of a symmetric link) it also prints, per channel, a·τ with a = μ + k/ε and
τ = D + T/2 (the delay condition a·τ < π/2), and the largest loop delay the sampled boundary-layer
loop tolerates, D_max.  See docs/thesis.md, Finding 1.

Model (inside the boundary layer, Δ constant): ṡ(t) = −a·s_held(t − D), the command computed from
s[n] held for one period T and applied D later.  With D = N·T + δ (0 ≤ δ < T) that is exactly

    s[n+1] = s[n] − a·((T − δ)·s[n−N] + δ·s[n−N−1]),

characteristic polynomial z^(N+2) − z^(N+1) + a(T − δ)·z + a·δ; D = 0 gives the pole 1 − aT.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterator

import numpy as np

from quadlink.control.params import (
    CHANNELS,
    PRESET_NAMES,
    ChannelParams,
    ControllerParams,
    ParamsError,
    discrete_pole_products,
    get_preset,
    resolve_params,
)

#: above this many periods of delay, D_max comes from the continuous limit π/(2a) − T/2 (the sampled
#: bound converges to it as O(1/N²))
_MAX_EXACT_PERIODS = 50


def sampled_delay_radius(a: float, period: float, delay: float) -> float:
    """Spectral radius of the sampled boundary-layer loop ṡ = −a·s_held(t − delay) (module doc);
    < 1 ⇔ stable.  a [1/s] = μ + k/ε, period T [s] > 0, delay D [s] ≥ 0."""
    n = int(math.floor(delay / period + 1e-9))
    frac = max(0.0, delay / period - n)
    coeffs = np.zeros(n + 3)
    coeffs[0], coeffs[1] = 1.0, -1.0
    coeffs[-2] += a * period * (1.0 - frac)
    coeffs[-1] += a * period * frac
    return float(np.max(np.abs(np.roots(coeffs))))


def max_whole_period_delay(a: float, period: float) -> int | None:
    """Largest N such that a delay of N whole periods keeps the sampled loop stable: the loop
    s[n+1] = s[n] − aT·s[n−N] is stable iff 0 < aT < 2·sin(π/(2(2N+1))) (Levin–May).  None if
    a·T ≥ 2 (unstable without delay)."""
    c = a * period
    if c >= 2.0:
        return None
    n = int(math.floor((math.pi / (2.0 * math.asin(c / 2.0)) - 1.0) / 2.0))
    while n >= 0 and c >= 2.0 * math.sin(math.pi / (2.0 * (2 * n + 1))):  # guard rounding
        n -= 1
    return max(n, 0)


def max_loop_delay(a: float, period: float) -> float | None:
    """Largest loop delay D [s] for which the sampled boundary-layer loop with rate a [1/s] and
    period T [s] is stable (None if it is unstable even at D = 0, i.e. a·T ≥ 2).  Exact (whole
    periods by the closed form, the fraction of a period by bisection on the spectral radius)
    up to 50 periods of delay, beyond that the continuous limit π/(2a) − T/2."""
    if a <= 0:
        return math.inf
    n = max_whole_period_delay(a, period)
    if n is None:
        return None
    if n > _MAX_EXACT_PERIODS:
        return math.pi / (2.0 * a) - period / 2.0  # continuous limit: a·(D + T/2) = π/2
    lo, hi = n * period, (n + 1) * period
    while hi - lo > 1e-3 * period:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sampled_delay_radius(a, period, mid) < 1.0 else (lo, mid)
    return lo


def channel_rates(channels: tuple[ChannelParams, ...], k: tuple[float, ...]) -> list[float]:
    """a_i = μ_i + k_i/ε_i [1/s]: the boundary-layer rate of each channel."""
    return discrete_pole_products(channels, k, 1.0)


def controller_rows(
    p: ControllerParams,
) -> Iterator[tuple[str, tuple[ChannelParams, ...], tuple[float, ...]]]:
    """(label, channel parameters, the largest k per channel) of the sliding-mode controllers whose
    k is bounded a priori: SMC (fixed k), ASMC's thesis law (its floor η: Eq. 4.79 has no ceiling),
    ASMC's tracking law (k_max)."""
    yield f"{p.name}/smc", p.smc.channels(), p.smc.k
    yield f"{p.name}/asmc law=thesis (k=eta)", p.asmc.channels(), (p.asmc.thesis.eta,) * 6
    yield f"{p.name}/asmc law=tracking", p.asmc.channels(), p.asmc.tracking.k_max


def discrete_loop_gains(ctrl: str, params: ControllerParams, rate: float) -> list[float] | None:
    """T·(μ_i + k_max,i/ε_i) per channel at period T = 1/rate [s] for the controllers whose k is
    bounded a priori (``smc``; ``asmc`` with the tracking law), else None."""
    if ctrl == "smc":
        return discrete_pole_products(params.smc.channels(), params.smc.k, 1.0 / rate)
    if ctrl == "asmc" and params.asmc.law == "tracking":
        return discrete_pole_products(params.asmc.channels(), params.asmc.tracking.k_max, 1.0 / rate)
    return None


_PRESETS: tuple[ControllerParams, ...] = ()


def _rows(
    presets: tuple[ControllerParams, ...] = _PRESETS,
) -> Iterator[tuple[str, tuple[ChannelParams, ...], tuple[float, ...]]]:
    for p in presets or tuple(get_preset(n) for n in PRESET_NAMES):
        yield from controller_rows(p)


def _header() -> str:
    return f"{'preset/controller':34s}" + "".join(f"{c:>10s}" for c in CHANNELS)


def stability_table(period: float, presets: tuple[ControllerParams, ...] = _PRESETS) -> str:
    """Text table of T·(μ + k_max/ε) per preset, controller family and channel at period T [s]."""
    lines = [f"T·(mu + k_max/eps) at T = {period:g} s  (stable < 2, no ringing < 1)", _header()]
    for label, ch, k in _rows(presets):
        prods = discrete_pole_products(ch, k, period)
        lines.append(f"{label:34s}" + "".join(f"{v:10.3g}" for v in prods))
    return "\n".join(lines)


def delay_table(period: float, delay: float, presets: tuple[ControllerParams, ...] = _PRESETS) -> str:
    """Text tables of the delay condition at period T [s] and loop delay D [s]: a·τ per channel
    (τ = D + T/2, stable if < π/2) and D_max [ms] of the sampled loop ('-': unstable at D = 0);
    a '*' marks a channel that the sampled model finds unstable at D."""
    tau = delay + period / 2.0
    lines = [
        f"(mu + k_max/eps)·tau at T = {period:g} s, loop delay D = {delay:g} s, tau = D + T/2 = "
        f"{tau:g} s  (stable < pi/2 = {math.pi / 2:.3f}; * = sampled loop unstable at D)",
        _header(),
    ]
    dmax_lines = [f"max loop delay D_max [ms] of the sampled loop at T = {period:g} s", _header()]
    for label, ch, k in _rows(presets):
        cells, dcells = [], []
        for a in channel_rates(ch, k):
            d_max = max_loop_delay(a, period)
            unstable = d_max is None or delay >= d_max
            cells.append(f"{a * tau:9.3g}{'*' if unstable else ' '}")
            dcells.append(f"{'-':>10s}" if d_max is None else f"{1e3 * d_max:10.4g}")
        lines.append(f"{label:34s}" + "".join(cells))
        dmax_lines.append(f"{label:34s}" + "".join(dcells))
    return "\n".join(lines + [""] + dmax_lines)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0 [s], got {text!r}")
    return v


def _nonnegative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and 0 <= v <= 10.0):
        raise argparse.ArgumentTypeError(f"must be a number in [0, 10] [s], got {text!r}")
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m quadlink.control.stability",
        description="Discrete-time (and, with --delay, transport-delay) stability of the presets.",
    )
    ap.add_argument("period", nargs="?", type=_positive, default=0.004, help="control period T [s]")
    ap.add_argument(
        "--delay",
        type=_nonnegative,
        default=None,
        metavar="D",
        help="loop transport delay [s] (telemetry + command latency, 2x one-way latency)",
    )
    ap.add_argument(
        "--params",
        metavar="FILE",
        action="append",
        help="a controller parameter file or preset name instead of the shipped presets (repeatable)",
    )
    args = ap.parse_args(argv)
    try:
        presets = tuple(resolve_params(p) for p in args.params or ())
    except ParamsError as exc:
        ap.error(str(exc))
    from quadlink.control.limits import limits_table
    from quadlink.model import NominalModel

    print(stability_table(args.period, presets))
    if args.delay is not None:
        print()
        print(delay_table(args.period, args.delay, presets))
    for p in presets or tuple(get_preset(n) for n in PRESET_NAMES):
        print()
        print(limits_table(NominalModel(), p, 1.0 / args.period))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
