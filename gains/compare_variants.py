"""Controller variants of ``quadlink compare``: families, their aggressiveness knobs, and the build.

A :class:`Variant` is one controller configuration (picklable, hashable: it travels to Dask
workers): the controller, its base parameter set, the μ choice, a knob and its level, and the
thesis-suite options (command-filter ω_n, no input clamp, network weight set).  :func:`build`
turns it into a ``quadlink.control`` controller — the *only* place of compare that knows how
parameters are set.

Families of the fronts suite (:data:`FAMILIES`), each swept over :data:`LEVELS` of its knob
(``ControllerParams.scaled``), with every adaptive law's ceiling k_max from the physical limits
(:func:`gain_limits`), never from SMC's fixed gain:

* ``smc``: k_i = level × k_SMC,i (digital preset);
* ``asmc`` (the retuned leakage law): ζ2,i → level × ζ2,i, k_max,i = physical limit;
* ``arbfsmc-online``: adaptation gain Γ × level, k_max,i = physical limit;
* ``abpsmc``, ``almsmc``, ``arbfsmc`` (offline networks): output k × level;
* ``stsmc``: k1 × √level, k2 × level; ``se3``: bandwidth × level.

A gain that *is* the knob (SMC's k, the networks' output) is not capped: beyond the physical
limits it only saturates, which the fronts show.

μ (the linear reaching term of the equivalent control, Table 4.3) is a declared choice, flown both
ways for every family that has it: ``mu=zero`` (μ = 0 for all) and ``mu=table4.3`` (Table 4.3's
μ₁..μ₆ for all, SMC included).  The thesis's asymmetric set (SMC without μ, the adaptive
controllers with it) is formed from those runs in the analysis, as a labelled variant.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadlink.control.params import TABLE_4_3_MU

#: Table 4.3's μ₁..μ₆ (x, y, z, φ, θ, ψ) [1/s].
MU_TABLE_4_3: tuple[float, ...] = TABLE_4_3_MU
MU_CHOICES: tuple[str, ...] = ("zero", "table4.3")
#: μ of the preset as it is (the thesis suite: Table 4.2 for SMC, Table 4.3 for the adaptive ones).
MU_PRESET = "preset"
#: Aggressiveness levels of every family's knob (1 = the preset's own setting).
LEVELS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
QUICK_LEVELS: tuple[float, ...] = (1.0, 2.0)


@dataclass(frozen=True)
class Family:
    """A controller family of the fronts suite: its controller, knob and levels.

    uses_mu: the family's channels have the μ term (else it is flown once, under ``mu=zero``'s
    name, and the same runs stand for both μ choices); what: the knob in words.
    """

    name: str
    controller: str
    knob: str
    label: str
    what: str
    uses_mu: bool = True


FAMILIES: tuple[Family, ...] = (
    Family("smc", "smc", "k_scale", "SMC", "fixed gains k_i = level × k_SMC,i"),
    Family("asmc", "asmc", "zeta_scale", "ASMC", "leakage law ζ2,i × level, k_max,i physical"),
    Family(
        "arbfsmc-online", "arbfsmc-online", "gamma_scale", "ARBFSMC-online", "Γ × level, k_max,i physical"
    ),
    Family("abpsmc", "abpsmc", "output_scale", "ABPSMC", "network output k × level"),
    Family("almsmc", "almsmc", "output_scale", "ALMSMC", "network output k × level"),
    Family("arbfsmc", "arbfsmc", "output_scale", "ARBFSMC", "network output k × level"),
    Family("stsmc", "stsmc", "gain_scale", "STSMC", "super-twisting k1 × √level, k2 × level", uses_mu=False),
    Family(
        "se3",
        "se3",
        "gain_scale",
        "SE(3)",
        "bandwidth × level (kx, kR × level², kv, kw × level)",
        uses_mu=False,
    ),
)
FAMILY_BY_NAME: dict[str, Family] = {f.name: f for f in FAMILIES}


def family(name: str) -> Family:
    """The family ``name``: a built-in one of :data:`FAMILIES`, else an installed controller
    (a ``quadlink.controllers`` plug-in) as a family of one point: no knob, flown at its parameters
    (it has no front until it names an aggressiveness knob), without μ.  ValueError if neither."""
    if name in FAMILY_BY_NAME:
        return FAMILY_BY_NAME[name]
    from quadlink.control import controller_names

    if name not in controller_names():
        raise ValueError(
            f"unknown family {name!r}; valid: {', '.join(FAMILY_BY_NAME)} or an installed controller"
        )
    return Family(name, name, "", name, "plug-in at its own parameters (one point, no knob)", uses_mu=False)


#: The reference every variant is paired with: SMC at level 1 (the preset's k_SMC), same μ choice.
REFERENCE_FAMILY = "smc"
REFERENCE_LEVEL = 1.0


@dataclass(frozen=True)
class Variant:
    """One controller configuration.

    family: :data:`FAMILIES` name (or the controller name in the thesis suite); controller: the
    registry name; knob, level: the aggressiveness knob and its value ("" and 1 for none); mu:
    "zero" | "table4.3" | "preset"; preset: base parameter set "digital" | "thesis"; law: ASMC's
    law ("thesis" = Eq. 4.71/4.79 as printed, "tracking", None = the preset's); cmd_filter_wn
    [rad/s] (None = the preset's); input_clamp: False = no controller saturation (thesis suite);
    weights: network weight set "digital" | "thesis" (None = the parameters'); k_max: "physical"
    (adaptive ceilings from
    :func:`gain_limits`) or "preset"; params_text / params_name: a ``--params`` file's TOML text
    and its name (a user-defined variant, replacing ``preset``); tag: a label appended to the id
    (the thesis suite's timing).
    """

    family: str
    controller: str
    knob: str = ""
    level: float = 1.0
    mu: str = MU_PRESET
    preset: str = "digital"
    law: str | None = None
    cmd_filter_wn: float | None = None
    input_clamp: bool = True
    weights: str | None = None
    k_max: str = "physical"
    params_text: str | None = None
    params_name: str | None = None
    tag: str = ""

    @property
    def id(self) -> str:
        """Stable identifier, e.g. ``smc@k_scale=2/mu=zero`` (keys of summary.json)."""
        s = self.family
        if self.knob:
            s += f"@{self.knob}={self.level:g}"
        if self.params_name:
            s += f"[{self.params_name}]"
        if self.mu != MU_PRESET:
            s += f"/mu={self.mu}"
        if self.tag:
            s += f"/{self.tag}"
        return s

    def describe(self) -> dict[str, Any]:
        """The variant's settings (JSON-able)."""
        d = dataclasses.asdict(self)
        d.pop("params_text")
        d["id"] = self.id
        return d


# ------------------------------------------------------------------------------------ the plan


def fronts_variants(
    families: list[str] | tuple[str, ...],
    levels: tuple[float, ...] = LEVELS,
    mu_choices: tuple[str, ...] = MU_CHOICES,
    available: tuple[str, ...] | None = None,
) -> list[Variant]:
    """Every (family, level, μ choice) of the fronts suite, the reference level always included.
    ``available``: controller names that can be built (families outside it are left out)."""
    out: list[Variant] = []
    for name in families:
        fam = family(name)
        if available is not None and fam.controller not in available:
            continue
        lv = tuple(sorted(set(levels) | ({REFERENCE_LEVEL} if name == REFERENCE_FAMILY else set())))
        if not fam.knob:  # a plug-in: one point
            lv = (REFERENCE_LEVEL,)
        for mu in mu_choices if fam.uses_mu else mu_choices[:1]:
            out += [Variant(fam.name, fam.controller, fam.knob, lev, mu) for lev in lv]
    return out


def reference_of(v: Variant) -> Variant:
    """The SMC reference a fronts-suite variant is paired with: SMC at level 1 with the same μ
    choice (μ = 0 for families without μ and for ``--params`` variants, whose μ is their file's)."""
    fam = FAMILY_BY_NAME[REFERENCE_FAMILY]
    mu = v.mu if v.mu in MU_CHOICES else MU_CHOICES[0]
    if v.family in FAMILY_BY_NAME and not FAMILY_BY_NAME[v.family].uses_mu:
        mu = MU_CHOICES[0]
    return Variant(fam.name, fam.controller, fam.knob, REFERENCE_LEVEL, mu, v.preset)


#: Thesis suite timings: (tag, control rate [Hz], command-filter ω_n [rad/s]) — the thesis's step
#: with its 300 rad/s filter, and 250 Hz with the 30 rad/s filter.
THESIS_TIMINGS: tuple[tuple[str, float, float], ...] = (("T=1e-4s", 10_000.0, 300.0), ("250Hz", 250.0, 30.0))
THESIS_CONTROLLERS: tuple[str, ...] = ("smc", "asmc", "abpsmc", "almsmc", "arbfsmc")


def thesis_variants(
    controllers: tuple[str, ...] = THESIS_CONTROLLERS, wn: float = 300.0, tag: str = ""
) -> list[Variant]:
    """The thesis suite's controllers: thesis preset (Table 4.2 for SMC, Table 4.3 with Eq. 4.71/4.79
    as printed for ASMC, the thesis weight set for the networks), no input clamp, command filter ω_n."""
    return [
        Variant(
            c,
            c,
            preset="thesis",
            law="thesis" if c == "asmc" else None,
            cmd_filter_wn=wn,
            input_clamp=False,
            weights="thesis",
            k_max="preset",
            tag=tag,
        )
        for c in controllers
    ]


# ------------------------------------------------------------------------------------ the build
# Everything below adapts a Variant to quadlink.control's parameter API.


def gain_limits(model: Any, params: Any, rate: float, family: str = "asmc") -> tuple[float, ...]:
    """Per-channel k_max [channel units] for the β, μ, ε of ``family``
    (``quadlink.control.limits.physical_gain_limits``: tilt, thrust and torque authority, the
    cascade's separation and the discrete-time bound)."""
    from quadlink.control.limits import physical_gain_limits

    return tuple(float(g.k_max) for g in physical_gain_limits(model, params, rate, family))


def weights_file(weight_set: str, method: str) -> Path | None:
    """The network file of a weight set ("digital", "thesis": ``quadlink/control/weights/<set>/``),
    or None when not shipped."""
    from quadlink.control.networks import weights_dir

    p = weights_dir(weight_set) / f"{method}.npz"
    return p if p.is_file() else None


def variant_params(v: Variant, rate: float, model: Any = None) -> Any:
    """The ``ControllerParams`` of ``v`` at control rate ``rate`` [Hz]: the base (``--params`` text or
    the preset), the μ choice (``with_mu``), the thesis-suite options, the adaptive ceilings
    ``asmc.tracking.k_max`` from ``physical_gain_limits`` (``k_max="physical"``), then the knob
    (``ControllerParams.scaled(controller, level)``)."""
    from quadlink._toml import tomllib
    from quadlink.control.params import TABLE_4_3_MU, get_preset, params_from_mapping
    from quadlink.model import NominalModel

    model = model or NominalModel()
    if v.params_text is not None:
        try:
            p = params_from_mapping(tomllib.loads(v.params_text))
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"--params {v.params_name}: not valid TOML: {exc}") from None
        except ValueError as exc:
            raise ValueError(f"--params {v.params_name}: {str(exc).splitlines()[0]}") from None
    else:
        p = get_preset(v.preset)
    if v.mu in MU_CHOICES:
        p = p.with_mu(TABLE_4_3_MU if v.mu == "table4.3" else (0.0,) * 6)
    values: dict[str, Any] = {}
    if v.cmd_filter_wn is not None:
        values["cmd_filter_wn"] = float(v.cmd_filter_wn)
    if not v.input_clamp:
        values["input_clamp"] = False
    if v.weights is not None:
        values["networks.weights"] = v.weights
    if v.law is not None:
        values["asmc.law"] = v.law
    p = p.with_values(values) if values else p
    if v.k_max == "physical":
        lim = gain_limits(model, p, rate, "asmc")
        k_min = p.asmc.tracking.k_min
        p = p.with_values(
            {"asmc.tracking.k_max": tuple(max(km, lo) for km, lo in zip(lim, k_min, strict=True))}
        )
    if v.knob:
        p = p.scaled(v.controller, v.level)
    return p


def weight_set_of(v: Variant, rate: float = 250.0) -> str:
    """The network weight set ``v`` flies ("digital" | "thesis")."""
    if v.weights is not None:
        return v.weights
    return str(variant_params(v, rate).networks.weights)


def weights_key(v: Variant) -> str | None:
    """``"<set>/<method>.npz"``: the network file ``v`` flies, or None for a law without one (SMC,
    ASMC, STSMC, SE(3): its flights do not depend on any weights)."""
    from quadlink.control.networks import CONTROLLERS

    method = CONTROLLERS.get(v.controller)
    return None if method is None else f"{weight_set_of(v)}/{method}.npz"


def build(v: Variant, rate: float, model: Any = None) -> Any:
    """The controller of ``v`` for control at ``rate`` [Hz] with the nominal ``model`` (default
    Table 4.1).  Raises ValueError (one line) when it cannot be built (unknown controller,
    weights not shipped, bad parameter file)."""
    from quadlink.control import make_controller
    from quadlink.model import NominalModel

    model = model or NominalModel()
    p = variant_params(v, rate, model)
    ctrl = make_controller(v.controller, model, p)
    if v.controller == "arbfsmc-online" and v.k_max == "physical":
        # the online RBF's ceiling is stored with its weights; the fronts use the physical one
        for law, km in zip(ctrl.laws, gain_limits(model, p, rate, "asmc"), strict=True):
            gp = law.gain.params
            law.gain.params = dataclasses.replace(gp, k_max=max(km, gp.eta))
    return ctrl


def buildable(variants: list[Variant], rate: float) -> tuple[list[Variant], dict[str, str]]:
    """(variants that can be built, {controller: why not}) — one build per distinct controller
    configuration."""
    ok: list[Variant] = []
    why: dict[str, str] = {}
    for v in variants:
        key = v.controller
        if key in why:
            continue
        try:
            build(v, rate)
        except ValueError as exc:
            why[key] = str(exc).splitlines()[0]
            continue
        ok.append(v)
    return ok, why
