"""Controller parameter sets ("presets"): the thesis's tables verbatim, and a digital set.

Channel order everywhere: x, y, z, φ, θ, ψ (the thesis's e_1 ... e_6).

* ``thesis``: Table 4.2 (SMC) and Table 4.3 (ASMC) verbatim, ε = ε0 = 0.003 on every channel.
  Tuned by the thesis for a continuous-time controller (Simulink, ODE4 at 1e-4 s).  As a sampled
  controller it violates the discrete-time condition T·(μ + k/ε) < 2 at any period above ~17 µs
  (attitude: k/ε = 363/0.003 ≈ 1.2e5 s⁻¹); use it only in-process at the thesis's 1e-4 s step,
  and expect relay-like chattering there (docs/thesis.md, "Discrete-time stability").
* ``digital``: the β's of the thesis with wider boundary layers and gains such that
  T·(μ + k_max/ε) ≤ 0.5 at T = 4 ms (250 Hz) on every channel, and an outer loop slower than the
  inner one.  The default, and what flies over MAVLink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

CHANNELS: tuple[str, ...] = ("x", "y", "z", "phi", "theta", "psi")


@dataclass(frozen=True)
class ChannelParams:
    """One channel's sliding-mode parameters.

    beta β_i [1/s] sliding-surface slope (Eq. 4.29 ...); mu μ_i [1/s] linear reaching term in the
    equivalent control (Eq. 4.77, Table 4.3; 0 for SMC, Table 4.2); eps ε_i boundary-layer width of
    sat(s/ε), in units of s (m/s or rad/s).
    """

    beta: float
    mu: float
    eps: float

    def __post_init__(self) -> None:
        if not (self.beta > 0 and self.mu >= 0 and self.eps > 0):
            raise ValueError(f"channel parameters need beta > 0, mu >= 0, eps > 0: {self}")


@dataclass(frozen=True)
class ThesisLawParams:
    """Eq. 4.71/4.79 parameters (Table 4.3), the same for every channel in the thesis."""

    zeta1: float = 200.0
    zeta2: float = 100.0
    eta: float = 0.9
    eps0: float = 0.003


@dataclass(frozen=True)
class TrackingLawParams:
    """Retuned leakage law (TrackingAdaptiveGain): k_min, k_max [channel accel. units], ζ1 [1/s], ζ2."""

    k_min: float
    k_max: float
    zeta1: float
    zeta2: float


@dataclass(frozen=True)
class ControlPreset:
    """A complete parameter set for the cascade.

    smc / asmc: per-channel (β, μ, ε) for SMC and for the adaptive controllers (ASMC and the
    network gains of chapter 5 share the ASMC set); k_smc: SMC's fixed gains (Table 4.2 k_1..k_6);
    thesis_law: Eq. 4.71 parameters; tracking_law: per-channel parameters of the adapting preset;
    default_law: ASMC's law when none is asked for; cmd_filter_wn [rad/s]: natural frequency of the
    critically damped command filter on φ_d, θ_d; max_tilt [rad]: limit on φ_d, θ_d and the
    cosφcosθ guard; u1_min_frac: floor of U1 (fraction of m·g) used when dividing by U1 (Eq. 4.31).
    """

    name: str
    smc: tuple[ChannelParams, ...]
    asmc: tuple[ChannelParams, ...]
    k_smc: tuple[float, ...]
    thesis_law: ThesisLawParams
    tracking_law: tuple[TrackingLawParams, ...]
    default_law: str
    cmd_filter_wn: float
    max_tilt: float = math.radians(35.0)
    u1_min_frac: float = 0.1

    def __post_init__(self) -> None:
        for field_name in ("smc", "asmc", "k_smc", "tracking_law"):
            if len(getattr(self, field_name)) != 6:
                raise ValueError(
                    f"preset {self.name}: {field_name} needs 6 entries (x, y, z, phi, theta, psi)"
                )
        if not (0.0 < self.max_tilt < math.radians(80.0)):
            raise ValueError("max_tilt must be in (0, 80) degrees")
        if self.default_law not in ("thesis", "tracking"):
            raise ValueError("default_law must be 'thesis' or 'tracking'")


def _thesis() -> ControlPreset:
    eps0 = 0.003  # Table 4.2/4.3 ε0, used on all channels
    betas = (2.5, 2.5, 6.5, 5.5, 5.5, 4.5)  # Tables 4.2 and 4.3
    mus = (8.0, 0.0, 0.0, 0.0025, 0.0025, 0.00025)  # Table 4.3 μ_1..μ_6
    k_smc = (2.0, 2.0, 10.0, 363.0, 363.0, 212.0)  # Table 4.2 k_1..k_6
    return ControlPreset(
        name="thesis",
        smc=tuple(ChannelParams(b, 0.0, eps0) for b in betas),
        asmc=tuple(ChannelParams(b, m, eps0) for b, m in zip(betas, mus, strict=True)),
        k_smc=k_smc,
        thesis_law=ThesisLawParams(),
        # The adapting law with the thesis's boundary layer (only for experiments at the thesis step).
        tracking_law=tuple(TrackingLawParams(0.9, max(k, 0.9), 5.0, 0.5 * k) for k in k_smc),
        default_law="thesis",
        cmd_filter_wn=300.0,  # 100 loses y on the circle, 1000 diverges (docs/thesis.md)
    )


def _digital() -> ControlPreset:
    betas = (2.5, 2.5, 6.5, 5.5, 5.5, 4.5)  # thesis β's kept
    eps = (0.5, 0.5, 0.5, 0.5, 0.5, 0.5)
    smc_mu = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    asmc_mu = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    k_smc = (2.0, 2.0, 10.0, 50.0, 50.0, 20.0)
    # k_min = k_smc/10 (the a-priori bound is not needed), k_max = k_smc (discrete-time bound),
    # ζ2/ζ1 sets how far k rises per unit |s| (trade-off: tracking vs. noise-driven chattering).
    tracking = (
        TrackingLawParams(k_min=0.2, k_max=2.0, zeta1=1.0, zeta2=8.0),
        TrackingLawParams(k_min=0.2, k_max=2.0, zeta1=1.0, zeta2=8.0),
        TrackingLawParams(k_min=1.0, k_max=10.0, zeta1=1.0, zeta2=40.0),
        TrackingLawParams(k_min=5.0, k_max=50.0, zeta1=2.0, zeta2=200.0),
        TrackingLawParams(k_min=5.0, k_max=50.0, zeta1=2.0, zeta2=200.0),
        TrackingLawParams(k_min=2.0, k_max=20.0, zeta1=2.0, zeta2=80.0),
    )
    return ControlPreset(
        name="digital",
        smc=tuple(ChannelParams(b, m, e) for b, m, e in zip(betas, smc_mu, eps, strict=True)),
        asmc=tuple(ChannelParams(b, m, e) for b, m, e in zip(betas, asmc_mu, eps, strict=True)),
        k_smc=k_smc,
        thesis_law=ThesisLawParams(),
        tracking_law=tracking,
        default_law="tracking",
        cmd_filter_wn=30.0,
    )


_PRESETS = {"thesis": _thesis, "digital": _digital}
PRESET_NAMES: tuple[str, ...] = tuple(_PRESETS)


def get_preset(name: str) -> ControlPreset:
    """The named parameter set; unknown name → ValueError listing the valid names."""
    try:
        return _PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown controller preset {name!r}; valid: {', '.join(PRESET_NAMES)}") from None


def discrete_pole_products(
    channels: tuple[ChannelParams, ...], k_max: tuple[float, ...], period: float
) -> list[float]:
    """T·(μ_i + k_i/ε_i) per channel: the boundary-layer loop gain of a sampled controller.

    Inside |s| < ε the channel's sliding variable obeys s[n+1] ≈ (1 − T(μ + k/ε))·s[n] + T·Δ, so a
    controller with period T [s] is stable only if this is < 2, and free of sign-alternating
    ringing only if it is < 1 (docs/thesis.md, "Discrete-time stability").
    """
    return [period * (c.mu + k / c.eps) for c, k in zip(channels, k_max, strict=True)]
