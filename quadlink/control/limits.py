"""Physical limits of a switching gain k per channel: how much k the vehicle and the sampled cascade
can actually use.

``physical_gain_limits(model, params, rate)`` gives, per channel x, y, z, φ, θ, ψ, the largest k
[m/s², rad/s²] allowed by each of these criteria and the one that binds:

* **authority** — what the vehicle can produce: x, y ``tilt``: g·tan(max_tilt) (the horizontal
  acceleration at the tilt limit with the altitude held, Eq. 4.25/4.26 clamp); z ``thrust``:
  min(U1_max/m − g, g) (up with full thrust, down with none); φ, θ, ψ ``torque``: U2,3,4_max/I
  (:func:`quadlink.control.cascade.input_limits`, two rotors full and two stopped).  A larger k
  only saturates (with ``input_clamp`` off the nominal limits still bound what a real vehicle does).
* **discrete** — the sampled boundary-layer loop s[n+1] = (1 − T(μ + k/ε))·s[n]: T(μ + k/ε) ≤
  :data:`DISCRETE_PRODUCT` = 0.5, i.e. k ≤ ε(0.5/T − μ): the pole stays in [0.5, 1) — no ringing,
  and still stable with two periods of loop delay (Levin–May bound 2·sin(π/10) ≈ 0.62,
  :func:`quadlink.control.stability.max_whole_period_delay`).
* **separation** (x, y only) — the position loop acts through the attitude: a τ_x command becomes
  a tracked φ_d, θ_d through the command filter ω_n²/(s + ω_n)² (the attitude law follows the
  filtered angle with its derivatives as feedforward) and half a period of hold.  The position
  channel's boundary-layer loop ṡ = −a·s, a = μ + k/ε, then has the open loop
  L(s) = (a/s)·ω_n²/(s + ω_n)²·e^(−sT/2), and a phase margin of at least :data:`SEPARATION_PHASE`
  = 45° needs a ≤ a_sep (:func:`separation_rate`): with ω_c the frequency at which the lag
  2·atan(ω_c/ω_n) + ω_c·T/2 is π/4, a_sep = ω_c(1 + ω_c²/ω_n²), i.e. k ≤ ε(a_sep − μ).  (Without
  margin, |L| = 1 at phase −π is at a = 2ω_n for T → 0: k = 30 m/s² for the digital preset, where
  a flight with k = 45.6 indeed oscillates and k = 22.8 does not; docs/thesis.md, finding 1.)

``python -m quadlink.control.stability`` prints the table for the presets.  These bounds are for the
boundary-layer (linear) regime; a k beyond them makes the channel a relay, which may still be
bounded (docs/thesis.md, finding 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadlink.control.params import CHANNELS, ChannelParams, ControllerParams
from quadlink.model import NominalModel

#: Largest T·(μ + k/ε) a designed k may reach (pole 1 − T·a ≥ 0.5).
DISCRETE_PRODUCT = 0.5
#: Smallest phase margin of a position channel through the command filter [rad] (45°).
SEPARATION_PHASE = math.pi / 4


@dataclass(frozen=True, slots=True)
class GainLimit:
    """One channel's limit: k_max [m/s² | rad/s²], the criterion that binds (``reason``) and every
    criterion's bound (``bounds``: name → k; inf where a criterion does not apply)."""

    channel: str
    k_max: float
    reason: str
    bounds: dict[str, float]


def _authority(model: NominalModel, max_tilt: float) -> list[tuple[str, float]]:
    from quadlink.control.cascade import input_limits

    u1_max, u2_max, u3_max, u4_max = input_limits(model)
    tilt = model.g * math.tan(max_tilt)
    thrust = min(u1_max / model.mass - model.g, model.g)
    return [
        ("tilt", tilt),
        ("tilt", tilt),
        ("thrust", thrust),
        ("torque", u2_max / model.Ix),
        ("torque", u3_max / model.Iy),
        ("torque", u4_max / model.Iz),
    ]


def separation_rate(cmd_filter_wn: float, rate: float, margin: float = SEPARATION_PHASE) -> float:
    """a_sep [1/s]: the largest boundary-layer rate a = μ + k/ε of a position channel whose loop
    (a/s)·ω_n²/(s + ω_n)²·e^(−sT/2) keeps a phase margin ≥ ``margin`` [rad] (module docstring)."""
    wn, half = cmd_filter_wn, 0.5 / rate

    def lag(w: float) -> float:  # phase lag beyond the integrator's π/2 [rad], increasing in w
        return 2.0 * math.atan(w / wn) + w * half

    target = math.pi / 2 - margin
    lo, hi = 0.0, wn
    while lag(hi) < target:
        hi *= 2.0
    for _ in range(100):  # bisection on the crossover frequency
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if lag(mid) < target else (lo, mid)
    wc = 0.5 * (lo + hi)
    return wc * (1.0 + (wc / wn) ** 2)  # |L(jω_c)| = 1


def physical_gain_limits(
    model: NominalModel, params: ControllerParams, rate: float, family: str = "asmc"
) -> tuple[GainLimit, ...]:
    """Per channel (x, y, z, φ, θ, ψ) the largest usable k at control rate ``rate`` [Hz] for the
    β, μ, ε of ``family`` ("asmc": the adaptive family, "smc"); see the module docstring."""
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"control rate must be > 0 Hz, got {rate!r}")
    if family not in ("smc", "asmc"):
        raise ValueError(f"family must be smc or asmc, got {family!r}")
    chans: tuple[ChannelParams, ...] = params.smc.channels() if family == "smc" else params.asmc.channels()
    period = 1.0 / rate
    a_sep = separation_rate(params.cmd_filter_wn, rate)
    out = []
    for i, (name, c, (auth_name, auth)) in enumerate(
        zip(CHANNELS, chans, _authority(model, params.max_tilt), strict=True)
    ):
        bounds = {auth_name: auth, "discrete": max(c.eps * (DISCRETE_PRODUCT / period - c.mu), 0.0)}
        bounds["separation"] = max(c.eps * (a_sep - c.mu), 0.0) if i < 2 else math.inf
        reason = min(bounds, key=lambda k: bounds[k])
        out.append(GainLimit(name, bounds[reason], reason, bounds))
    return tuple(out)


def limits_table(model: NominalModel, params: ControllerParams, rate: float, family: str = "asmc") -> str:
    """Text table of :func:`physical_gain_limits`: one row per channel, every bound and the binding one."""
    lim = physical_gain_limits(model, params, rate, family)
    head = (
        f"physical k_max of preset {params.name!r} ({family} beta, mu, eps) at {rate:g} Hz; "
        f"position-loop rate a = mu + k/eps <= {separation_rate(params.cmd_filter_wn, rate):.4g} 1/s "
        f"(45 deg phase margin through the wn = {params.cmd_filter_wn:g} rad/s command filter)"
    )
    cols = ("authority", "discrete", "separation")
    lines = [head, f"{'channel':8s}" + "".join(f"{c:>12s}" for c in cols) + f"{'k_max':>12s}  binding"]
    for g in lim:
        auth = next(v for k, v in g.bounds.items() if k not in ("discrete", "separation"))
        cells = [auth, g.bounds["discrete"], g.bounds["separation"]]
        lines.append(
            f"{g.channel:8s}"
            + "".join(f"{'-':>12s}" if math.isinf(v) else f"{v:12.4g}" for v in cells)
            + f"{g.k_max:12.4g}  {g.reason}"
        )
    return "\n".join(lines)
