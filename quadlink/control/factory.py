"""Build controllers by name: ``make_controller("smc" | "asmc" | <plug-in name>, model, preset)``.

The five controllers of the thesis share the cascade and differ only in the six modulation gains.
``smc`` and ``asmc`` are built in; chapter 5's network gains come from the plug-in module
``quadlink.control.networks``, whose read-only ``BUILDERS`` mapping (name → gain builder: "abpsmc",
"almsmc", "arbfsmc", "arbfsmc-online") is read, and the module imported lazily, by
:func:`controller_registry`.  Nothing registers itself by import side effect and there is no
module-level mutable state: the registry is assembled on demand.  A controller with a gain
builder of one's own is built with :func:`build_controller`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from types import MappingProxyType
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


#: built-in controllers: name -> (gain builder, parameter family "smc" | "asmc" for β, μ, ε)
_BUILTIN: Mapping[str, tuple[GainBuilder, str]] = MappingProxyType(
    {"smc": (smc_gain, "smc"), "asmc": (asmc_gain, "asmc")}
)
#: plug-in modules exposing ``BUILDERS: Mapping[str, GainBuilder]`` (family "asmc": chapter 5's
#: networks share ASMC's channel parameters)
_PLUGINS: tuple[str, ...] = ("quadlink.control.networks",)
FAMILIES: tuple[str, ...] = ("smc", "asmc")


def controller_registry() -> Mapping[str, tuple[GainBuilder, str]]:
    """A read-only mapping name -> (gain builder, family): the built-ins first, then each plug-in
    module's ``BUILDERS`` (a plug-in that is not installed is skipped).  Built afresh per call."""
    reg = dict(_BUILTIN)
    for mod in _PLUGINS:
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
            continue
        for name, builder in module.BUILDERS.items():
            reg.setdefault(name, (builder, "asmc"))
    return MappingProxyType(reg)


def controller_names() -> tuple[str, ...]:
    """All controller names (built-in first, then the plug-ins')."""
    return tuple(controller_registry())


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
    registry = controller_registry()
    if name not in registry:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(registry)}")
    builder, family = registry[name]
    return build_controller(name, builder, family, model, preset, cmd_filter_wn=cmd_filter_wn, **kw)


def build_controller(
    name: str,
    gain_builder: GainBuilder,
    family: str = "asmc",
    model: NominalModel | None = None,
    preset: str = "digital",
    *,
    cmd_filter_wn: float | None = None,
    **kw: Any,
) -> CascadeController:
    """The cascade with ``gain_builder(i, channel, preset, model, **kw)`` for its six gains and the
    channel parameters (β, μ, ε) of ``family`` ("smc" or "asmc") of the named preset; the other
    arguments as :func:`make_controller`."""
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    p = get_preset(preset)
    model = model or NominalModel()
    gains = [gain_builder(i, ch, p, model, **kw) for i, ch in enumerate(CHANNELS)]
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
