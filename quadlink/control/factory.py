"""Build controllers by name: ``make_controller("smc" | "asmc" | <registered>, model, preset)``.

The five controllers of the thesis share the cascade and differ only in the six modulation gains.
``smc`` and ``asmc`` are built in; chapter 5's network gains are added with
:func:`register_controller` (``quadlink.control.networks`` registers "abpsmc", "almsmc",
"arbfsmc", "arbfsmc-online" when imported; :func:`controller_names` imports it lazily).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from quadlink.control.cascade import CascadeController
from quadlink.control.modulation_gain import (
    FixedGain,
    ModulationGain,
    ThesisAdaptiveGain,
    TrackingAdaptiveGain,
)
from quadlink.control.params import CHANNELS, ControlPreset, get_preset
from quadlink.model import NominalModel

#: gain_builder(channel_index, channel_name, preset, model, **kw) -> ModulationGain
GainBuilder = Callable[..., ModulationGain]

ADAPTIVE_LAWS: tuple[str, ...] = ("tracking", "thesis")


def smc_gain(i: int, name: str, preset: ControlPreset, model: NominalModel, **kw: Any) -> ModulationGain:
    """SMC: fixed k_i (Table 4.2 in the thesis preset)."""
    return FixedGain(preset.k_smc[i])


def asmc_gain(
    i: int, name: str, preset: ControlPreset, model: NominalModel, law: str | None = None, **kw: Any
) -> ModulationGain:
    """ASMC: ``law="thesis"`` (Eq. 4.71/4.79, Table 4.3) or ``"tracking"`` (the adapting preset);
    None → the preset's default (thesis preset: "thesis"; digital preset: "tracking")."""
    law = law or preset.default_law
    if law == "thesis":
        p = preset.thesis_law
        return ThesisAdaptiveGain(p.zeta1, p.zeta2, p.eta, p.eps0)
    if law == "tracking":
        q = preset.tracking_law[i]
        return TrackingAdaptiveGain(q.k_min, q.zeta1, q.zeta2, q.k_max)
    raise ValueError(f"unknown adaptive law {law!r}; valid: {', '.join(ADAPTIVE_LAWS)}")


#: name -> (gain builder, parameter family "smc" | "asmc" for β, μ, ε)
_REGISTRY: dict[str, tuple[GainBuilder, str]] = {"smc": (smc_gain, "smc"), "asmc": (asmc_gain, "asmc")}
_PLUGINS = ("quadlink.control.networks",)


def register_controller(name: str, gain_builder: GainBuilder, family: str = "asmc") -> None:
    """Add a controller: the cascade with ``gain_builder`` for its six gains and the channel
    parameters (β, μ, ε) of ``family`` ("asmc" for chapter 5's networks).  Re-registering a name
    replaces it."""
    if family not in ("smc", "asmc"):
        raise ValueError("family must be 'smc' or 'asmc'")
    _REGISTRY[name] = (gain_builder, family)


def _load_plugins() -> None:
    for mod in _PLUGINS:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise


def controller_names() -> tuple[str, ...]:
    """All controller names (built-in first, then registered)."""
    _load_plugins()
    return tuple(_REGISTRY)


def make_controller(
    name: str,
    model: NominalModel | None = None,
    preset: str = "digital",
    *,
    cmd_filter_wn: float | None = None,
    **kw: Any,
) -> CascadeController:
    """Build the named controller with the nominal ``model`` (default Table 4.1) and parameter set.

    ``cmd_filter_wn`` [rad/s] overrides the preset's command-filter frequency (experiments).
    Extra keyword arguments go to the gain builder (e.g. ``law="thesis"`` for asmc).  Unknown
    names → ValueError listing the valid ones.
    """
    if name not in _REGISTRY:
        _load_plugins()
    if name not in _REGISTRY:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(controller_names())}")
    builder, family = _REGISTRY[name]
    p = get_preset(preset)
    model = model or NominalModel()
    gains = [builder(i, ch, p, model, **kw) for i, ch in enumerate(CHANNELS)]
    channels = p.smc if family == "smc" else p.asmc
    return CascadeController(
        model,
        channels,
        gains,
        cmd_filter_wn=p.cmd_filter_wn if cmd_filter_wn is None else cmd_filter_wn,
        max_tilt=p.max_tilt,
        u1_min_frac=p.u1_min_frac,
        name=name,
    )
