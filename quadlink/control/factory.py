"""Controllers by name: ``make_controller(name, model=None, params=None, **kw)`` and ``controller_names()``.

A controller *factory* is ``f(model: NominalModel, params: ControllerParams, **kw) -> Controller``
(:class:`~quadlink.control.api.Controller`).  Factories are found by name in

1. the static table :data:`BUILTIN` ("module:attribute"; imported only when that controller is
   built), so an un-reinstalled checkout works; the same entries are registered in the
   entry-point group ``quadlink.controllers`` of quadlink's own pyproject;
2. the entry-point group :data:`ENTRY_POINT_GROUP` of every installed distribution: a third-party
   package registers ``[project.entry-points."quadlink.controllers"] NAME = "pkg.mod:factory"``
   and ``quadlink fly --ctrl NAME`` flies it (docs/extending.md).  Listing names never imports a
   plug-in; a plug-in that fails to import, is not callable, or builds something that is not a
   controller raises :class:`ControllerError` (one line naming it) when it is built.

Built-in names cannot be taken over by a plug-in (it is ignored, with a warning in the log).  The
thesis's five controllers share the cascade and differ only in the six modulation gains;
:func:`build_controller` makes such a cascade with a gain builder of one's own.  Nothing registers
itself by import side effect and there is no module-level mutable state.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable, Mapping
from importlib import metadata
from pathlib import Path
from types import MappingProxyType
from typing import Any

from quadlink.control.api import OUTPUTS, Controller
from quadlink.control.cascade import CascadeController, Prefetch
from quadlink.control.modulation_gain import (
    FixedGain,
    ModulationGain,
    ThesisAdaptiveGain,
    TrackingAdaptiveGain,
)
from quadlink.control.params import (
    ADAPTIVE_LAWS,
    CHANNELS,
    ControllerParams,
    ParamsError,
    resolve_params,
)
from quadlink.control.smc_law import SlidingModeChannel
from quadlink.model import NominalModel

log = logging.getLogger(__name__)

#: Entry-point group of controller factories.
ENTRY_POINT_GROUP = "quadlink.controllers"

#: factory(model, params, **kw) -> Controller
ControllerFactory = Callable[..., Controller]
#: gain_builder(channel_index, channel_name, params, model, **kw) -> ModulationGain
GainBuilder = Callable[..., ModulationGain]

#: The built-in controllers, name → "module:factory" (the same lines are in pyproject's entry points).
BUILTIN: Mapping[str, str] = MappingProxyType(
    {
        "smc": "quadlink.control.factory:smc",
        "asmc": "quadlink.control.factory:asmc",
        "abpsmc": "quadlink.control.networks:abpsmc",
        "almsmc": "quadlink.control.networks:almsmc",
        "arbfsmc": "quadlink.control.networks:arbfsmc",
        "arbfsmc-online": "quadlink.control.networks:arbfsmc_online",
        "stsmc": "quadlink.control.super_twisting:stsmc",
        "se3": "quadlink.control.se3:se3",
    }
)
#: The thesis's five (chapter 6) and the two baselines that are not the thesis's.
THESIS_CONTROLLERS: tuple[str, ...] = ("smc", "asmc", "abpsmc", "almsmc", "arbfsmc")

#: Top-level parameters a keyword argument of :func:`make_controller` may override.
PARAM_OVERRIDES: tuple[str, ...] = ("cmd_filter_wn", "max_tilt_deg", "u1_min_frac", "input_clamp")


class ControllerError(ValueError):
    """A controller that cannot be built (unknown name, broken plug-in); one user-facing line."""


def _plugins() -> dict[str, metadata.EntryPoint]:
    """Entry points of the group, by name, without the built-in names (not loaded)."""
    try:
        eps = metadata.entry_points(group=ENTRY_POINT_GROUP)
    except Exception as exc:  # broken metadata of some installed distribution: built-ins still work
        log.warning("cannot read entry points %s: %s", ENTRY_POINT_GROUP, exc)
        return {}
    out: dict[str, metadata.EntryPoint] = {}
    for ep in eps:
        if ep.name in BUILTIN:
            if ep.value != BUILTIN[ep.name]:
                log.warning(
                    "controller plug-in %s = %s ignored: %r is a built-in", ep.name, ep.value, ep.name
                )
            continue
        out.setdefault(ep.name, ep)
    return out


def controller_names() -> tuple[str, ...]:
    """Every controller name: the built-ins, then the installed plug-ins (sorted).  Imports nothing."""
    return (*BUILTIN, *sorted(_plugins()))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def controller_factory(name: str) -> ControllerFactory:
    """The factory registered under ``name`` (imported now).  ControllerError if unknown or broken."""
    if name in BUILTIN:
        target, where = BUILTIN[name], "built-in"
        mod_name, _, attr = target.partition(":")
        try:
            obj = getattr(importlib.import_module(mod_name), attr)
        except (ImportError, AttributeError) as exc:
            raise ControllerError(
                f"controller {name!r} ({target}) cannot be loaded: {_one_line(exc)}"
            ) from None
    else:
        ep = _plugins().get(name)
        if ep is None:
            raise ControllerError(f"unknown controller {name!r}; valid: {', '.join(controller_names())}")
        dist = getattr(ep, "dist", None)
        where = f"plug-in {ep.value}" + (f" from {dist.name}" if dist is not None else "")
        try:
            obj = ep.load()
        except Exception as exc:  # any error inside a third-party import: one line, naming it
            raise ControllerError(
                f"controller {name!r} ({where}) cannot be loaded: {_one_line(exc)}"
            ) from None
    if not callable(obj):
        raise ControllerError(f"controller {name!r} ({where}) is not callable")
    return obj


def _check_controller(name: str, ctrl: Any) -> Controller:
    ok = callable(getattr(ctrl, "update", None)) and callable(getattr(ctrl, "reset", None))
    outputs = getattr(ctrl, "outputs", None)
    if not ok or not isinstance(outputs, frozenset) or not outputs or not outputs <= OUTPUTS:
        raise ControllerError(
            f"controller {name!r}: its factory returned {type(ctrl).__name__}, which is not a Controller "
            "(needs update(t, state, ref), reset() and outputs, a non-empty subset of {actuator, attitude})"
        )
    if not isinstance(getattr(ctrl, "name", None), str):
        raise ControllerError(f"controller {name!r}: its controller has no name (str)")
    return ctrl


def make_controller(
    name: str,
    model: NominalModel | None = None,
    params: ControllerParams | str | Path | None = None,
    *,
    preset: str | None = None,
    **kw: Any,
) -> Controller:
    """Build the named controller with the nominal ``model`` (default Table 4.1) and ``params``
    (:class:`ControllerParams`, a preset name or a TOML path; default the "digital" preset).

    ``preset`` is an alias of ``params`` (older callers).  Keyword arguments named in
    :data:`PARAM_OVERRIDES` (e.g. ``cmd_filter_wn=30.0``) replace that parameter; the others go to
    the factory (e.g. ``law="thesis"`` for asmc).  Errors: :class:`ControllerError` (unknown or
    broken controller), :class:`~quadlink.control.params.ParamsError` (bad parameters), both
    ValueErrors with one line.
    """
    if preset is not None:
        if params is not None:
            raise ControllerError("give params or preset, not both")
        params = preset
    p = resolve_params(params)
    overrides = {k: kw.pop(k) for k in PARAM_OVERRIDES if k in kw and kw[k] is not None}
    for k in PARAM_OVERRIDES:  # an explicit None means "the preset's value"
        kw.pop(k, None)
    if overrides:
        p = p.with_values(overrides)
    factory = controller_factory(name)
    model = model or NominalModel()
    if name in BUILTIN:
        return factory(model, p, **kw)
    try:
        ctrl = factory(model, p, **kw)
    except (ValueError, OSError) as exc:  # the plug-in's own one-line user errors
        raise ControllerError(f"controller {name!r}: {_one_line(exc)}") from None
    except Exception as exc:
        raise ControllerError(f"controller {name!r} (plug-in) failed to build: {_one_line(exc)}") from None
    return _check_controller(name, ctrl)


# ----------------------------------------------------------------------------------------------
# the sliding-mode family


def build_controller(
    name: str,
    gain_builder: GainBuilder,
    family: str = "asmc",
    model: NominalModel | None = None,
    params: ControllerParams | str | Path | None = None,
    **kw: Any,
) -> CascadeController:
    """The cascade of SMC channels with ``gain_builder(i, channel, params, model, **kw)`` for its six
    modulation gains and the channel parameters (β, μ, ε) of ``family`` ("smc": ``[smc]``,
    "asmc": ``[asmc]``, shared by the adaptive and network controllers)."""
    if family not in ("smc", "asmc"):
        raise ControllerError(f"family must be smc or asmc, got {family!r}")
    p = resolve_params(params)
    model = model or NominalModel()
    gains = [gain_builder(i, ch, p, model, **kw) for i, ch in enumerate(CHANNELS)]
    channels = p.smc.channels() if family == "smc" else p.asmc.channels()
    laws = [SlidingModeChannel(c, g) for c, g in zip(channels, gains, strict=True)]
    return cascade(name, model, p, laws)


def cascade(
    name: str,
    model: NominalModel,
    params: ControllerParams,
    laws: list[Any],
    prefetch: Prefetch | None = None,
) -> CascadeController:
    """The cascade of six channel laws with the command filter, tilt limit, U1 floor and input
    clamp of ``params`` (``prefetch``: see :class:`CascadeController`)."""
    return CascadeController(
        model,
        laws,
        cmd_filter_wn=params.cmd_filter_wn,
        max_tilt=params.max_tilt,
        u1_min_frac=params.u1_min_frac,
        input_clamp=params.input_clamp,
        name=name,
        prefetch=prefetch,
    )


def _no_options(name: str, kw: Mapping[str, Any]) -> None:
    if kw:
        raise ControllerError(f"controller {name}: unknown option(s) {', '.join(sorted(kw))}")


def smc_gain(i: int, name: str, params: ControllerParams, model: NominalModel, **kw: Any) -> ModulationGain:
    """SMC: fixed k_i (``[smc] k``; Table 4.2 in the thesis preset)."""
    return FixedGain(params.smc.k[i])


def asmc_gain(
    i: int, name: str, params: ControllerParams, model: NominalModel, law: str | None = None, **kw: Any
) -> ModulationGain:
    """ASMC: ``law="thesis"`` (Eq. 4.71/4.79, ``[asmc.thesis]``) or ``"tracking"``
    (``[asmc.tracking]``); None → ``[asmc] law``."""
    law = law or params.asmc.law
    if law == "thesis":
        t = params.asmc.thesis
        return ThesisAdaptiveGain(t.zeta1, t.zeta2, t.eta, t.eps0)
    if law == "tracking":
        q = params.asmc.tracking
        return TrackingAdaptiveGain(q.k_min[i], q.zeta1[i], q.zeta2[i], q.k_max[i])
    raise ParamsError(f"unknown adaptive law {law!r}; valid: {', '.join(ADAPTIVE_LAWS)}")


def smc(model: NominalModel, params: ControllerParams, **kw: Any) -> CascadeController:
    """SMC (chapter 4, Table 4.2 in the thesis preset): fixed switching gains."""
    _no_options("smc", kw)
    return build_controller("smc", smc_gain, "smc", model, params)


def asmc(
    model: NominalModel, params: ControllerParams, law: str | None = None, **kw: Any
) -> CascadeController:
    """ASMC (Eq. 4.71/4.79 or the tracking law); ``law`` overrides ``[asmc] law``."""
    _no_options("asmc", kw)
    if law is not None and law not in ADAPTIVE_LAWS:
        raise ParamsError(f"unknown adaptive law {law!r}; valid: {', '.join(ADAPTIVE_LAWS)}")
    return build_controller("asmc", asmc_gain, "asmc", model, params, law=law)
