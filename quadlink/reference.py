"""Reference trajectories with analytic first and second derivatives (model frame: NWU, z up; SI).

A :class:`Reference` is a sum of parts (takeoff, climb, circle, figure-8, step, yaw pulse); each
part is a closed-form function of time with exact derivatives.  Steps and the start of motions go
through a critically damped second-order prefilter (natural frequency ω_p), whose responses are

    unit step:  y = 1 − (1 + ω_p τ)e^(−ω_p τ),  ẏ = ω_p² τ e^(−ω_p τ),  ÿ = ω_p²(1 − ω_p τ)e^(−ω_p τ)
    unit ramp:  y = τ − 2/ω_p + (τ + 2/ω_p)e^(−ω_p τ),  ẏ = 1 − (1 + ω_p τ)e^(−ω_p τ),
                ÿ = ω_p² τ e^(−ω_p τ)

(τ = t − t_start ≥ 0; all zero before), so position and velocity are continuous and acceleration
exists everywhere (it jumps by A·ω_p² at a step's start).  Exact formulas of each named trajectory
are in docs/thesis.md, "Reference trajectories".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np


class RefSample(NamedTuple):
    """The reference at one time: pos, vel, acc (3,) [m, m/s, m/s²] (NWU), yaw ψ_d [rad], ψ̇_d, ψ̈_d.

    An immutable named tuple (built every control step: a tuple is the cheapest immutable record)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: float
    yaw_rate: float
    yaw_acc: float


_new = tuple.__new__


def prefilter_step(tau: float, wn: float) -> tuple[float, float, float]:
    """Critically damped 2nd-order response to a unit step at τ = 0: (y, ẏ, ÿ)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    ex = math.exp(-wn * tau)
    return 1.0 - (1.0 + wn * tau) * ex, wn * wn * tau * ex, wn * wn * (1.0 - wn * tau) * ex


def prefilter_ramp(tau: float, wn: float) -> tuple[float, float, float]:
    """Critically damped 2nd-order response to a unit ramp starting at τ = 0: (y, ẏ, ÿ)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    ex = math.exp(-wn * tau)
    return tau - 2.0 / wn + (tau + 2.0 / wn) * ex, 1.0 - (1.0 + wn * tau) * ex, wn * wn * tau * ex


Triple = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class Takeoff:
    """z_d = altitude · step(t − start) [m]."""

    altitude: float = 2.0
    start: float = 0.0
    wn: float = 0.8

    def xyz(self, t: float) -> Triple:
        y, yd, ydd = prefilter_step(t - self.start, self.wn)
        a = self.altitude
        return (0.0, 0.0, a * y), (0.0, 0.0, a * yd), (0.0, 0.0, a * ydd)


@dataclass(frozen=True)
class Climb:
    """z_d += rate · ramp(t − start): a constant climb rate [m/s] after a smooth start."""

    rate: float = 0.05
    start: float = 20.0
    wn: float = 1.0

    def xyz(self, t: float) -> Triple:
        y, yd, ydd = prefilter_ramp(t - self.start, self.wn)
        r = self.rate
        return (0.0, 0.0, r * y), (0.0, 0.0, r * yd), (0.0, 0.0, r * ydd)


@dataclass(frozen=True)
class Circle:
    """x = R sin θ, y = R(cos θ − 1), θ = Ω·ramp(t − start): a circle through the origin, centre
    (0, −R); x rises first and y falls first.  Ω = 2π/period [rad/s]; direction clockwise seen from
    above (NWU)."""

    radius: float = 2.0
    period: float = 25.0
    start: float = 20.0
    wn: float = 1.0

    def xyz(self, t: float) -> Triple:
        w = 2.0 * math.pi / self.period
        p, pd, pdd = prefilter_ramp(t - self.start, self.wn)
        th, thd, thdd = w * p, w * pd, w * pdd
        r, s, c = self.radius, math.sin(th), math.cos(th)
        return (
            (r * s, r * (c - 1.0), 0.0),
            (r * c * thd, -r * s * thd, 0.0),
            (r * (c * thdd - s * thd * thd), -r * (s * thdd + c * thd * thd), 0.0),
        )


@dataclass(frozen=True)
class Figure8:
    """x = A sin θ, y = (A/2) sin 2θ (a lemniscate of Gerono), θ = Ω·ramp(t − start)."""

    size: float = 2.0
    period: float = 30.0
    start: float = 5.0
    wn: float = 1.0

    def xyz(self, t: float) -> Triple:
        w = 2.0 * math.pi / self.period
        p, pd, pdd = prefilter_ramp(t - self.start, self.wn)
        th, thd, thdd = w * p, w * pd, w * pdd
        a = self.size
        s, c, s2, c2 = math.sin(th), math.cos(th), math.sin(2 * th), math.cos(2 * th)
        return (
            (a * s, 0.5 * a * s2, 0.0),
            (a * c * thd, a * c2 * thd, 0.0),
            (a * (c * thdd - s * thd * thd), a * (c2 * thdd - 2.0 * s2 * thd * thd), 0.0),
        )


@dataclass(frozen=True)
class Step:
    """A prefiltered position step (dx, dy, dz) [m] at t = start."""

    dx: float = 1.0
    dy: float = 0.0
    dz: float = 0.0
    start: float = 8.0
    wn: float = 1.5

    def xyz(self, t: float) -> Triple:
        y, yd, ydd = prefilter_step(t - self.start, self.wn)
        d = (self.dx, self.dy, self.dz)
        return (
            (d[0] * y, d[1] * y, d[2] * y),
            (d[0] * yd, d[1] * yd, d[2] * yd),
            (d[0] * ydd, d[1] * ydd, d[2] * ydd),
        )


@dataclass(frozen=True)
class YawPulse:
    """ψ_d = A·(step(t − on) − step(t − off)) [rad] through the prefilter (the thesis's yaw step)."""

    amplitude: float = 1.0
    on: float = 5.0
    off: float = 15.0
    wn: float = 2.0

    def yaw(self, t: float) -> tuple[float, float, float]:
        a0, a1, a2 = prefilter_step(t - self.on, self.wn)
        b0, b1, b2 = prefilter_step(t - self.off, self.wn) if self.off > self.on else (0.0, 0.0, 0.0)
        amp = self.amplitude
        return amp * (a0 - b0), amp * (a1 - b1), amp * (a2 - b2)


@dataclass(frozen=True)
class Reference:
    """A named trajectory: the sum of its translational parts and yaw parts; ``duration`` [s]."""

    name: str
    duration: float
    parts: tuple[Any, ...] = ()
    yaw_parts: tuple[YawPulse, ...] = ()
    params: dict[str, Any] = field(default_factory=dict)

    def sample(self, t: float) -> RefSample:
        """The reference at time t [s] (time since the start of the flight)."""
        px = py = pz = vx = vy = vz = ax = ay = az = 0.0  # summed as floats: one array each at the end
        for part in self.parts:
            (p0, p1, p2), (v0, v1, v2), (a0, a1, a2) = part.xyz(t)
            px, py, pz = px + p0, py + p1, pz + p2
            vx, vy, vz = vx + v0, vy + v1, vz + v2
            ax, ay, az = ax + a0, ay + a1, az + a2
        y = yd = ydd = 0.0
        for part in self.yaw_parts:
            y0, y1, y2 = part.yaw(t)
            y, yd, ydd = y + y0, yd + y1, ydd + y2
        pva = np.array((px, py, pz, vx, vy, vz, ax, ay, az))  # one array; pos, vel, acc are views of it
        return _new(RefSample, (pva[0:3], pva[3:6], pva[6:9], y, yd, ydd))  # RefSample(...), one frame less


def _thesis(altitude=2.0, radius=2.0, period=25.0, climb_rate=0.05, start=20.0, yaw_step=1.0, duration=100.0):
    return Reference(
        "thesis",
        duration,
        (Takeoff(altitude), Climb(climb_rate, start), Circle(radius, period, start)),
        (YawPulse(yaw_step, 5.0, 15.0),),
    )


def _hover(altitude=2.0, duration=20.0):
    return Reference("hover", duration, (Takeoff(altitude),))


def _circle(altitude=2.0, radius=2.0, period=20.0, start=6.0, duration=40.0):
    return Reference("circle", duration, (Takeoff(altitude), Circle(radius, period, start)))


def _figure8(altitude=2.0, size=2.0, period=30.0, start=6.0, duration=40.0):
    return Reference("figure8", duration, (Takeoff(altitude), Figure8(size, period, start)))


def _step(altitude=2.0, dx=1.0, dy=0.0, dz=0.0, start=8.0, yaw_step=0.0, duration=20.0):
    yaw = (YawPulse(yaw_step, start, math.inf),) if yaw_step else ()
    return Reference("step", duration, (Takeoff(altitude), Step(dx, dy, dz, start)), yaw)


_BUILDERS: dict[str, Callable[..., Reference]] = {
    "thesis": _thesis,
    "hover": _hover,
    "circle": _circle,
    "figure8": _figure8,
    "step": _step,
}
REFERENCE_NAMES: tuple[str, ...] = tuple(_BUILDERS)


def make_reference(name: str, **kw: Any) -> Reference:
    """Build a named trajectory; keyword arguments override its parameters (see docs/thesis.md).

    Unknown name or parameter, or a non-finite / non-positive duration → ValueError (one line).
    """
    try:
        builder = _BUILDERS[name]
    except KeyError:
        raise ValueError(f"unknown trajectory {name!r}; valid: {', '.join(REFERENCE_NAMES)}") from None
    try:
        ref = builder(**kw)
    except TypeError:
        valid = builder.__code__.co_varnames[: builder.__code__.co_argcount]
        raise ValueError(
            f"bad parameter for trajectory {name!r}: {sorted(kw)}; valid: {', '.join(valid)}"
        ) from None
    for k, v in kw.items():
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"trajectory parameter {k} must be a finite number, got {v!r}")
    for k in ("duration", "period"):
        if k in kw and kw[k] <= 0:
            raise ValueError(f"trajectory {k} must be > 0, got {kw[k]!r}")
    return Reference(ref.name, ref.duration, ref.parts, ref.yaw_parts, dict(kw))
