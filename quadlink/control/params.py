"""Controller parameters: one frozen, validated :class:`ControllerParams`, read from and written to TOML.

Channel order everywhere: x, y, z, φ, θ, ψ (the thesis's e_1 ... e_6; :data:`CHANNELS`).  Units:
β [1/s]; μ [1/s]; ε in units of the sliding variable s (m/s for x, y, z, rad/s for φ, θ, ψ); gains
k, k_min, k_max, η in units of the channel's acceleration (m/s², rad/s²).

The shipped presets are such files, read by :func:`get_preset`:

* ``quadlink/control/presets/thesis.toml`` — Table 4.2 (SMC) and Table 4.3 (ASMC, Eq. 4.71/4.79)
  verbatim, ε = ε0 = 0.003 on every channel, no input clamp (the thesis assumes ideal actuators),
  command filter ω_n = 300 rad/s;
* ``quadlink/control/presets/digital.toml`` — the default, what flies over MAVLink at 250 Hz: the
  thesis's β's, ε = 0.5, SMC gains inside the discrete-time condition, the adaptive law's k_max
  from the physical limits (:mod:`quadlink.control.limits`), μ = 0 for every controller, input
  clamp on.

A file may start from a preset (``base = "digital"``) and give only what it changes; without a
base every key must be present (what :meth:`ControllerParams.to_toml` writes).  Unknown tables or
keys, wrong types and out-of-range values raise :class:`ParamsFileError`, one line naming the key.
Variants for sweeps: :meth:`ControllerParams.with_values` (dotted keys), :meth:`ControllerParams.scaled`
(one aggressiveness knob per controller) and :meth:`ControllerParams.with_mu`.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, get_args, get_origin, get_type_hints

from quadlink._toml import read_toml

CHANNELS: tuple[str, ...] = ("x", "y", "z", "phi", "theta", "psi")
AXES3: tuple[str, ...] = ("x", "y", "z")

Six = tuple[float, float, float, float, float, float]
Three = tuple[float, float, float]

#: The shipped presets (files ``quadlink/control/presets/<name>.toml``); the first is the default.
PRESET_NAMES: tuple[str, ...] = ("digital", "thesis")
#: Network weight sets (directories ``quadlink/control/weights/<set>/``).
WEIGHT_SETS: tuple[str, ...] = ("digital", "thesis")
#: The adaptive laws of the ASMC family.
ADAPTIVE_LAWS: tuple[str, ...] = ("tracking", "thesis")
#: Table 4.3's μ_1 ... μ_6 (the thesis's ASMC; Table 4.2's SMC has none).
TABLE_4_3_MU: Six = (8.0, 0.0, 0.0, 0.0025, 0.0025, 0.00025)


class ParamsError(ValueError):
    """A parameter value out of its range (the message names the key)."""


class ParamsFileError(ParamsError):
    """A parameter file that cannot be used: missing, not TOML, unknown/missing key, bad value.
    The message is one user-facing line naming the file and the key."""


def _doc(text: str) -> Any:
    return field(metadata={"doc": text})


def _check(name: str, values: tuple[float, ...], labels: tuple[str, ...], lo: float, strict: bool) -> None:
    for lab, v in zip(labels, values, strict=True):
        ok = v > lo if strict else v >= lo
        if not (math.isfinite(v) and ok):
            raise ParamsError(
                f"{name}[{lab}] must be a finite number {'>' if strict else '>='} {lo:g}, got {v!r}"
            )


def _vector(obj: Any, name: str, labels: tuple[str, ...], lo: float = 0.0, strict: bool = False) -> None:
    """Normalise field ``name`` of ``obj`` to a tuple of floats of len(labels) and check v > / >= lo."""
    raw = getattr(obj, name)
    try:
        vals = tuple(float(v) for v in raw)
    except (TypeError, ValueError):
        raise ParamsError(f"{name} needs {len(labels)} numbers ({', '.join(labels)}), got {raw!r}") from None
    if len(vals) != len(labels) or any(isinstance(v, bool) for v in raw):
        raise ParamsError(f"{name} needs {len(labels)} numbers ({', '.join(labels)}), got {raw!r}")
    _check(name, vals, labels, lo, strict)
    object.__setattr__(obj, name, vals)


def _scalar(obj: Any, name: str, lo: float = 0.0, strict: bool = False, hi: float = math.inf) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParamsError(f"{name} must be a number, got {v!r}")
    v = float(v)
    ok = (v > lo if strict else v >= lo) and v < hi
    if not (math.isfinite(v) and ok):
        rng = f"{'>' if strict else '>='} {lo:g}" + (f" and < {hi:g}" if math.isfinite(hi) else "")
        raise ParamsError(f"{name} must be a finite number {rng}, got {v!r}")
    object.__setattr__(obj, name, v)


# The tables below are declarations of one shape (name: type = its documentation, then the range
# checks): `duplicates` sees the schema's regularity, not repeated logic.


@dataclass(frozen=True, slots=True)
class ChannelParams:
    """One channel's sliding-mode parameters: beta β [1/s] surface slope (Eq. 4.2); mu μ [1/s]
    linear reaching term (Eq. 4.77); eps ε boundary-layer width of sat(s/ε) [units of s]."""

    beta: float
    mu: float
    eps: float

    def __post_init__(self) -> None:
        if not (self.beta > 0 and self.mu >= 0 and self.eps > 0):
            raise ParamsError(f"channel parameters need beta > 0, mu >= 0, eps > 0: {self}")


def _check_sliding(obj: Any) -> None:
    """β > 0, μ ≥ 0, ε > 0 per channel (the [smc] and [asmc] tables)."""
    _vector(obj, "beta", CHANNELS, strict=True)
    _vector(obj, "mu", CHANNELS)
    _vector(obj, "eps", CHANNELS, strict=True)


def _channels(obj: Any) -> tuple[ChannelParams, ...]:
    return tuple(ChannelParams(*c) for c in zip(obj.beta, obj.mu, obj.eps, strict=True))


@dataclass(frozen=True, slots=True)
class SMCParams:
    """``[smc]``: the fixed-gain SMC (Table 4.2 in the thesis preset)."""

    beta: Six = _doc("surface slope beta [1/s] (Eq. 4.2)")
    mu: Six = _doc("linear reaching term mu [1/s] (Eq. 4.77; Table 4.2 has none)")
    eps: Six = _doc("boundary layer eps of sat(s/eps) [m/s | rad/s]")
    k: Six = _doc("switching gain k [m/s^2 | rad/s^2] (Eq. 4.11)")

    def __post_init__(self) -> None:
        _check_sliding(self)
        _vector(self, "k", CHANNELS)

    def channels(self) -> tuple[ChannelParams, ...]:
        return _channels(self)


@dataclass(frozen=True, slots=True)
class ThesisLawParams:
    """``[asmc.thesis]``: Eq. 4.71/4.79, k̄' = −ζ1·k̄ + ζ2·ε0·|u_l|·|s|, k = |u_l|·k̄ + η (Table 4.3)."""

    zeta1: float = _doc("leakage zeta1 [1/s]")
    zeta2: float = _doc("drive zeta2")
    eta: float = _doc("floor eta of k [m/s^2 | rad/s^2]")
    eps0: float = _doc("eps0 of the drive")

    def __post_init__(self) -> None:
        _scalar(self, "zeta1")
        _scalar(self, "zeta2")
        _scalar(self, "eta")
        _scalar(self, "eps0", strict=True)


@dataclass(frozen=True, slots=True)
class TrackingLawParams:
    """``[asmc.tracking]``: the leakage law k̄' = −ζ1·k̄ + ζ2·|s|, k = clip(k_min + k̄, k_min, k_max)."""

    k_min: Six = _doc("floor of k [m/s^2 | rad/s^2]")
    k_max: Six = _doc("ceiling of k [m/s^2 | rad/s^2] (physical limits, quadlink.control.limits)")
    zeta1: Six = _doc("leakage zeta1 [1/s]")
    zeta2: Six = _doc("drive zeta2 [k-units per s-unit per s]")

    def __post_init__(self) -> None:
        _vector(self, "k_min", CHANNELS)
        _vector(self, "k_max", CHANNELS)
        _vector(self, "zeta1", CHANNELS)
        _vector(self, "zeta2", CHANNELS)
        for c, lo, hi in zip(CHANNELS, self.k_min, self.k_max, strict=True):
            if lo > hi:
                raise ParamsError(f"k_min[{c}] = {lo:g} > k_max[{c}] = {hi:g}")


@dataclass(frozen=True, slots=True)
class AdaptiveParams:
    """``[asmc]``: β, μ, ε of the adaptive family (ASMC and the network controllers share them),
    the law ASMC uses, and both laws' parameters."""

    beta: Six = _doc("surface slope beta [1/s]")
    mu: Six = _doc("linear reaching term mu [1/s] (Eq. 4.77, Table 4.3)")
    eps: Six = _doc("boundary layer eps [m/s | rad/s]")
    law: str = _doc('ASMC\'s adaptive law: "tracking" | "thesis" (Eq. 4.71/4.79)')
    thesis: ThesisLawParams = _doc("Eq. 4.71/4.79")
    tracking: TrackingLawParams = _doc("leakage law")

    def __post_init__(self) -> None:
        _check_sliding(self)
        if self.law not in ADAPTIVE_LAWS:
            raise ParamsError(f"law must be one of {', '.join(ADAPTIVE_LAWS)}, got {self.law!r}")

    def channels(self) -> tuple[ChannelParams, ...]:
        return _channels(self)


@dataclass(frozen=True, slots=True)
class NetworkParams:
    """``[networks]``: chapter 5's network gains (ABPSMC, ALMSMC, ARBFSMC, ARBFSMC-online)."""

    weights: str = _doc('weight set: "digital" | "thesis" (quadlink/control/weights/<set>/)')
    output_scale: float = _doc("multiplies the offline networks' k (aggressiveness)")
    online_gamma_scale: float = _doc("multiplies the online RBF's adaptation gain Gamma")
    online_sigma_scale: float = _doc("multiplies the online RBF's leakage sigma")

    def __post_init__(self) -> None:
        if self.weights not in WEIGHT_SETS:
            raise ParamsError(f"weights must be one of {', '.join(WEIGHT_SETS)}, got {self.weights!r}")
        _scalar(self, "output_scale", strict=True)
        _scalar(self, "online_gamma_scale", strict=True)
        _scalar(self, "online_sigma_scale", strict=True)


@dataclass(frozen=True, slots=True)
class STSMCParams:
    """``[stsmc]``: super-twisting channels (quadlink.control.super_twisting), not the thesis's."""

    beta: Six = _doc("surface slope beta [1/s]")
    k1: Six = _doc("lambda of -lambda*|s|^(1/2)*sign(s) [(s-units)^(1/2)/s]")
    k2: Six = _doc("alpha of w' = -alpha*sign(s) [m/s^3 | rad/s^3]")
    w_max: Six = _doc("bound of the integral term |w| [m/s^2 | rad/s^2] (anti-windup)")
    layer: Six = _doc("boundary layer delta of the sampled law [m/s | rad/s] (super_twisting.layer_width)")

    def __post_init__(self) -> None:
        _vector(self, "beta", CHANNELS, strict=True)
        _vector(self, "k1", CHANNELS, strict=True)
        _vector(self, "k2", CHANNELS, strict=True)
        _vector(self, "w_max", CHANNELS, strict=True)
        _vector(self, "layer", CHANNELS)


@dataclass(frozen=True, slots=True)
class SE3Params:
    """``[se3]``: Lee, Leok & McClamroch's geometric controller (quadlink.control.se3), per axis
    x, y, z of the world (position) or body (attitude) frame; gains per unit mass / inertia."""

    kx: Three = _doc("position gain [1/s^2]")
    kv: Three = _doc("velocity gain [1/s]")
    kR: Three = _doc("attitude gain [1/s^2]")
    kw: Three = _doc("angular-rate gain [1/s]")

    def __post_init__(self) -> None:
        for name in ("kx", "kv", "kR", "kw"):
            _vector(self, name, AXES3, strict=True)


@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Everything the built-in controllers read.  Build one with :func:`get_preset`,
    :func:`load_params` or :meth:`with_values`; write it with :meth:`to_toml`."""

    name: str = _doc("label of this parameter set")
    description: str = _doc("one line: where the values come from")
    cmd_filter_wn: float = _doc("natural frequency of the command filter on phi_d, theta_d [rad/s]")
    max_tilt_deg: float = _doc("limit of phi_d, theta_d and the cos(phi)cos(theta) guard [deg]")
    u1_min_frac: float = _doc("floor of U1 in the position loop's division, fraction of m*g")
    input_clamp: bool = _doc("clamp U1..U4 to the nominal rotor limits (false: ideal actuators, thesis)")
    smc: SMCParams = _doc("fixed-gain SMC")
    asmc: AdaptiveParams = _doc("adaptive family")
    networks: NetworkParams = _doc("network gains")
    stsmc: STSMCParams = _doc("super-twisting SMC")
    se3: SE3Params = _doc("SE(3) geometric controller")
    plugins: Mapping[str, Mapping[str, Any]] = field(
        default_factory=lambda: MappingProxyType({}),
        metadata={"doc": "free-form tables [plugins.NAME] for third-party controllers (optional)"},
    )

    def __post_init__(self) -> None:
        for key in ("name", "description"):
            v = getattr(self, key)
            if not isinstance(v, str) or not v.isprintable():
                raise ParamsError(f"{key} must be a one-line printable string, got {v!r}")
        if not self.name:
            raise ParamsError("name must not be empty")
        _scalar(self, "cmd_filter_wn", strict=True)
        _scalar(self, "max_tilt_deg", strict=True, hi=80.0)
        _scalar(self, "u1_min_frac", strict=True, hi=1.0 + 1e-12)
        if not isinstance(self.input_clamp, bool):
            raise ParamsError(f"input_clamp must be true or false, got {self.input_clamp!r}")
        object.__setattr__(self, "plugins", _plugin_tables(self.plugins))
        for key, cls in (
            ("smc", SMCParams),
            ("asmc", AdaptiveParams),
            ("networks", NetworkParams),
            ("stsmc", STSMCParams),
            ("se3", SE3Params),
        ):
            if not isinstance(getattr(self, key), cls):
                raise ParamsError(f"{key} must be a {cls.__name__}")

    @property
    def max_tilt(self) -> float:
        """max_tilt_deg in radians."""
        return math.radians(self.max_tilt_deg)

    # -- variants ------------------------------------------------------------------------------

    def with_values(self, values: Mapping[str, Any]) -> ControllerParams:
        """A copy with dotted keys replaced, e.g. ``{"smc.k": (...), "asmc.tracking.zeta2": (...),
        "cmd_filter_wn": 30.0}``; every value is validated again (ParamsError naming the key)."""
        out: Any = self
        for key, value in values.items():
            out = _replace_path(out, key.split("."), value, key)
        return out

    def with_mu(
        self, mu: Six | tuple[float, ...], families: tuple[str, ...] = ("smc", "asmc")
    ) -> ControllerParams:
        """μ per channel set on the named families ("smc", "asmc", "stsmc" has none): the declared
        μ choice (e.g. :data:`TABLE_4_3_MU` for all, or zeros for all)."""
        bad = sorted(set(families) - {"smc", "asmc"})
        if bad:
            raise ParamsError(f"with_mu: unknown families {bad}; valid: smc, asmc")
        return self.with_values({f"{fam}.mu": tuple(mu) for fam in families})

    def scaled(self, controller: str, level: float) -> ControllerParams:
        """The named controller's aggressiveness multiplied by ``level`` > 0 (for gain fronts):

        ============== ======================================================================
        smc            k × level
        asmc           tracking law: ζ2 × level (k_max stays physical); thesis law: η × level
        abpsmc, almsmc, arbfsmc   networks.output_scale × level
        arbfsmc-online networks.online_gamma_scale × level
        stsmc          k1 × √level, k2 × level (the disturbance-rate bound C × level, Levant's
                       condition k1² ≥ 4C(k2 + C)/(k2 − C) keeps holding; the layer δ is fixed)
        se3            bandwidth × level: kx, kR × level², kv, kw × level
        ============== ======================================================================
        """
        if not (isinstance(level, (int, float)) and math.isfinite(level) and level > 0):
            raise ParamsError(f"aggressiveness level must be a finite number > 0, got {level!r}")
        s = float(level)

        def mul(v: tuple[float, ...], f: float) -> tuple[float, ...]:
            return tuple(x * f for x in v)

        if controller == "smc":
            return self.with_values({"smc.k": mul(self.smc.k, s)})
        if controller == "asmc":
            if self.asmc.law == "tracking":
                return self.with_values({"asmc.tracking.zeta2": mul(self.asmc.tracking.zeta2, s)})
            return self.with_values({"asmc.thesis.eta": self.asmc.thesis.eta * s})
        if controller in ("abpsmc", "almsmc", "arbfsmc"):
            return self.with_values({"networks.output_scale": self.networks.output_scale * s})
        if controller == "arbfsmc-online":
            return self.with_values({"networks.online_gamma_scale": self.networks.online_gamma_scale * s})
        if controller == "stsmc":
            st = self.stsmc
            return self.with_values({"stsmc.k1": mul(st.k1, math.sqrt(s)), "stsmc.k2": mul(st.k2, s)})
        if controller == "se3":
            g = self.se3
            return self.with_values(
                {
                    "se3.kx": mul(g.kx, s * s),
                    "se3.kv": mul(g.kv, s),
                    "se3.kR": mul(g.kR, s * s),
                    "se3.kw": mul(g.kw, s),
                }
            )
        raise ParamsError(f"no aggressiveness knob for controller {controller!r}")

    # -- TOML ----------------------------------------------------------------------------------

    def to_toml(self) -> str:
        """The complete parameter file (every key; :func:`load_params` reads it back equal)."""
        lines = [
            "# quadlink controller parameters (quadlink.control.params.load_params reads this file).",
            "# Channel order of 6-vectors: x, y, z, phi, theta, psi; of 3-vectors: x, y, z.",
        ]
        _emit(self, "", lines)
        return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------
# writing


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def _plugin_tables(value: Any) -> Mapping[str, Mapping[str, Any]]:
    """``plugins`` as read-only tables of TOML scalars and lists of scalars (ParamsError otherwise)."""
    if not isinstance(value, Mapping):
        raise ParamsError(f"plugins must be a table of tables, got {value!r}")
    out = {}
    for name, table in value.items():
        if not isinstance(name, str) or not isinstance(table, Mapping):
            raise ParamsError(f"[plugins.{name}] must be a table")
        for key, v in table.items():
            items = v if isinstance(v, (list, tuple)) else [v]
            if not all(isinstance(x, (bool, int, float, str)) for x in items):
                raise ParamsError(f"[plugins.{name}] {key}: only numbers, booleans, strings, lists of them")
        out[name] = MappingProxyType({k: tuple(v) if isinstance(v, list) else v for k, v in table.items()})
    return MappingProxyType(out)


def _key(name: str) -> str:
    return name if name.replace("_", "").replace("-", "").isalnum() and name.isascii() else json.dumps(name)


def _emit(obj: Any, prefix: str, lines: list[str]) -> None:
    nested: list[tuple[str, Any]] = []
    for f in fields(obj):
        v = getattr(obj, f.name)
        if f.name == "plugins" and not prefix:
            nested += [(f"plugins.{_key(n)}", dict(t)) for n, t in v.items()]
            continue
        if is_dataclass(v):
            nested.append((f.name, v))
            continue
        doc = f.metadata.get("doc", "")
        lines.append(f"{f.name} = {_fmt(v)}" + (f"  # {doc}" if doc else ""))
    for name, v in nested:
        key = f"{prefix}{name}"
        lines += ["", f"[{key}]"]
        if isinstance(v, dict):  # a plug-in's free-form table
            lines += [f"{_key(k)} = {_fmt(x)}" for k, x in v.items()]
        else:
            _emit(v, key + ".", lines)


# ----------------------------------------------------------------------------------------------
# reading


def _replace_path(obj: Any, parts: list[str], value: Any, key: str) -> Any:
    names = {f.name for f in fields(obj)}
    head = parts[0]
    if head not in names:
        raise ParamsError(f"unknown parameter {key!r}")
    if len(parts) == 1:
        new = value
    else:
        child = getattr(obj, head)
        if not is_dataclass(child):
            raise ParamsError(f"unknown parameter {key!r}")
        new = _replace_path(child, parts[1:], value, key)
    try:
        return replace(obj, **{head: new})
    except ParamsError as exc:
        raise ParamsError(f"{key}: {exc}") from None


def _convert(value: Any, hint: Any, where: str) -> Any:
    origin = get_origin(hint)
    if origin is tuple:
        n = len(get_args(hint))
        labels = CHANNELS if n == 6 else AXES3
        ok = isinstance(value, list) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value
        )
        if not ok or len(value) != n:
            raise ParamsError(f"{where}: needs a list of {n} numbers ({', '.join(labels)}), got {value!r}")
        return tuple(float(x) for x in value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamsError(f"{where}: needs a number, got {value!r}")
        return float(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{where}: needs true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ParamsError(f"{where}: needs a string, got {value!r}")
        return value
    raise TypeError(hint)  # pragma: no cover - every field type is handled above


def _where(table: str, key: str) -> str:
    return f"[{table}] {key}" if table else key


def _from_table(cls: Any, data: Any, table: str, base: Any) -> Any:
    if not isinstance(data, dict):
        raise ParamsError(f"[{table}] must be a table")
    hints = get_type_hints(cls)
    known = [f.name for f in fields(cls)]
    unknown = sorted(set(data) - set(known) - ({"base"} if not table else set()))
    if unknown:
        what = f"table [{table}]" if table else "the top level"
        nested = {k for k in known if is_dataclass(hints[k])}
        names = [f"[{table + '.' if table else ''}{k}]" if k in nested else k for k in known]
        raise ParamsError(f"unknown key {_where(table, unknown[0])} in {what}; known: {', '.join(names)}")
    values: dict[str, Any] = {}
    for name in known:
        hint = hints[name]
        sub = f"{table}.{name}" if table else name
        if is_dataclass(hint):
            if name in data:
                values[name] = _from_table(hint, data[name], sub, getattr(base, name) if base else None)
            elif base is not None:
                values[name] = getattr(base, name)
            else:
                raise ParamsError(f'missing table [{sub}] (or start the file with base = "digital")')
        elif name == "plugins" and not table:
            values[name] = data.get(name, getattr(base, name) if base is not None else {})
        elif name in data:
            values[name] = _convert(data[name], hint, _where(table, name))
        elif base is not None:
            values[name] = getattr(base, name)
        else:
            raise ParamsError(f'missing key {_where(table, name)} (or start the file with base = "digital")')
    try:
        return cls(**values)
    except ParamsError as exc:
        raise ParamsError(f"[{table}] {exc}" if table else str(exc)) from None


def params_from_mapping(data: Mapping[str, Any]) -> ControllerParams:
    """ControllerParams from a parsed TOML mapping (``base`` = a preset the rest overrides)."""
    base_name = data.get("base")
    base = None
    if base_name is not None:
        if base_name not in PRESET_NAMES:
            raise ParamsError(f"base: unknown preset {base_name!r}; valid: {', '.join(PRESET_NAMES)}")
        base = get_preset(base_name)
    return _from_table(ControllerParams, dict(data), "", base)


def load_params(path: str | Path) -> ControllerParams:
    """Read a parameter file; any problem raises :class:`ParamsFileError` (one line, naming the key)."""
    data = read_toml(path, "controller parameter file", ParamsFileError)
    try:
        return params_from_mapping(data)
    except ParamsError as exc:
        raise ParamsFileError(f"{path}: {exc}") from None


@functools.cache
def _preset(name: str) -> ControllerParams:
    text = (resources.files("quadlink.control") / "presets" / f"{name}.toml").read_text(encoding="utf-8")
    from quadlink._toml import tomllib

    try:
        return params_from_mapping(tomllib.loads(text))
    except ParamsError as exc:  # a broken shipped file is a packaging bug: say which
        raise ParamsFileError(f"shipped preset {name}.toml: {exc}") from None


def get_preset(name: str) -> ControllerParams:
    """The named preset (``quadlink/control/presets/<name>.toml``); unknown name → ParamsError
    listing the valid names."""
    if name not in PRESET_NAMES:
        raise ParamsError(f"unknown controller preset {name!r}; valid: {', '.join(PRESET_NAMES)}")
    return _preset(name)


def resolve_params(params: ControllerParams | str | Path | None) -> ControllerParams:
    """``None`` → the default preset; a preset name → that preset; a path → :func:`load_params`."""
    if params is None:
        return get_preset(PRESET_NAMES[0])
    if isinstance(params, ControllerParams):
        return params
    if isinstance(params, str) and params in PRESET_NAMES:
        return get_preset(params)
    if isinstance(params, (str, Path)):
        p = Path(params)
        if p.suffix == ".toml" or p.exists():
            return load_params(p)
        raise ParamsError(
            f"unknown controller preset or parameter file {str(params)!r}; presets: {', '.join(PRESET_NAMES)}"
        )
    raise ParamsError(f"params must be ControllerParams, a preset name or a TOML path, got {params!r}")


def discrete_pole_products(
    channels: tuple[ChannelParams, ...], k_max: tuple[float, ...], period: float
) -> list[float]:
    """T·(μ_i + k_i/ε_i) per channel: the boundary-layer loop gain of a sampled controller.

    Inside |s| < ε the channel's sliding variable obeys s[n+1] ≈ (1 − T(μ + k/ε))·s[n] + T·Δ, so a
    controller with period T [s] is stable only if this is < 2, and free of sign-alternating
    ringing only if it is < 1 (docs/thesis.md, "Discrete-time stability").
    """
    return [period * (c.mu + k / c.eps) for c, k in zip(channels, k_max, strict=True)]
