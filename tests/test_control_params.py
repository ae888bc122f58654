"""Controller parameter files (quadlink.control.params), the presets as files, the variants a sweep
builds, and the physical gain limits (quadlink.control.limits)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from quadlink.control import make_controller
from quadlink.control.cascade import input_limits
from quadlink.control.limits import DISCRETE_PRODUCT, physical_gain_limits, separation_rate
from quadlink.control.params import (
    PRESET_NAMES,
    TABLE_4_3_MU,
    ControllerParams,
    ParamsError,
    ParamsFileError,
    get_preset,
    load_params,
    resolve_params,
)
from quadlink.model import NominalModel

PRESET_DIR = Path(__file__).resolve().parents[1] / "quadlink" / "control" / "presets"


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_presets_are_the_shipped_files_and_round_trip(name, tmp_path):
    p = get_preset(name)
    assert load_params(PRESET_DIR / f"{name}.toml") == p  # the preset IS the file
    f = tmp_path / "p.toml"
    f.write_text(p.to_toml())
    assert load_params(f) == p  # to_toml writes every key, exactly
    assert (
        resolve_params(str(f)) == p
        and resolve_params(name) == p
        and resolve_params(None) == get_preset("digital")
    )


def test_base_file_overrides_only_what_it_gives(tmp_path):
    f = tmp_path / "v.toml"
    f.write_text(
        'base = "digital"\nname = "k3"\n[smc]\nk = [6, 6, 10, 50, 50, 20]\n'
        "[asmc.tracking]\nzeta2 = [1, 1, 1, 1, 1, 1]\n"
    )
    p, d = load_params(f), get_preset("digital")
    assert p.name == "k3" and p.smc.k == (6.0, 6.0, 10.0, 50.0, 50.0, 20.0) and p.smc.beta == d.smc.beta
    assert p.asmc.tracking.zeta2 == (1.0,) * 6 and p.asmc.tracking.k_max == d.asmc.tracking.k_max
    assert p.cmd_filter_wn == d.cmd_filter_wn and p.se3 == d.se3
    c = make_controller("smc", params=f)
    assert [g.k for g in c.gains] == list(p.smc.k)


BAD_FILES = {
    "unknown key": (
        'base = "digital"\n[smc]\nkk = [1, 1, 1, 1, 1, 1]\n',
        r"unknown key \[smc\] kk.*known: beta",
    ),
    "unknown table": ('base = "digital"\n[pid]\nkp = 1\n', r"unknown key pid in the top level"),
    "short vector": ('base = "digital"\n[smc]\nk = [1, 2, 3]\n', r"\[smc\] k: needs a list of 6 numbers"),
    "string for number": ('base = "digital"\ncmd_filter_wn = "fast"\n', r"cmd_filter_wn: needs a number"),
    "bool for number": ('base = "digital"\n[se3]\nkx = [true, 1, 1]\n', r"\[se3\] kx: needs a list of 3"),
    "negative gain": ('base = "digital"\n[smc]\nk = [1, 1, 1, -1, 1, 1]\n', r"\[smc\] k\[phi\] must be"),
    "k_min > k_max": (
        'base = "digital"\n[asmc.tracking]\nk_min = [9, 1, 1, 1, 1, 1]\n',
        r"\[asmc.tracking\] k_min\[x\] = 9 > k_max\[x\]",
    ),
    "bad law": ('base = "digital"\n[asmc]\nlaw = "magic"\n', r"\[asmc\] law must be one of tracking, thesis"),
    "bad weight set": ('base = "digital"\n[networks]\nweights = "mine"\n', r"weights must be one of digital"),
    "tilt": ('base = "digital"\nmax_tilt_deg = 85\n', r"max_tilt_deg must be a finite number > 0 and < 80"),
    "clamp": ('base = "digital"\ninput_clamp = 0\n', r"input_clamp: needs true or false"),
    "missing key": ('name = "x"\n', r"missing key description"),
    "bad base": ('base = "fast"\n', r"base: unknown preset 'fast'; valid: digital, thesis"),
    "not toml": ("k = [1, 2\n", r"is not valid TOML"),
    "table as value": ('base = "digital"\nsmc = 3\n', r"\[smc\] must be a table"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_is_one_line_naming_the_key(case, tmp_path):
    text, pattern = BAD_FILES[case]
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ParamsFileError, match=pattern) as exc:
        load_params(f)
    msg = str(exc.value)
    assert "\n" not in msg and str(f) in msg


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ParamsFileError, match="not found"):
        load_params(tmp_path / "nope.toml")
    with pytest.raises(ParamsError, match="valid: digital, thesis"):
        get_preset("fast")
    with pytest.raises(ParamsError, match="unknown controller preset or parameter file 'fast'"):
        make_controller("smc", params="fast")


def test_variants_for_sweeps():
    d = get_preset("digital")
    assert d.scaled("smc", 3.0).smc.k == tuple(3 * k for k in d.smc.k)
    assert d.scaled("asmc", 2.0).asmc.tracking.zeta2 == tuple(2 * z for z in d.asmc.tracking.zeta2)
    assert d.scaled("asmc", 2.0).asmc.tracking.k_max == d.asmc.tracking.k_max  # k_max stays physical
    th = get_preset("thesis")
    assert th.scaled("asmc", 2.0).asmc.thesis.eta == pytest.approx(1.8)
    assert d.scaled("abpsmc", 0.5).networks.output_scale == 0.5
    assert d.scaled("arbfsmc-online", 4.0).networks.online_gamma_scale == 4.0
    st = d.scaled("stsmc", 4.0).stsmc
    assert st.k1 == pytest.approx(tuple(2 * k for k in d.stsmc.k1)) and st.k2 == tuple(
        4 * k for k in d.stsmc.k2
    )
    g = d.scaled("se3", 2.0).se3
    assert g.kx == tuple(4 * k for k in d.se3.kx) and g.kw == tuple(2 * k for k in d.se3.kw)
    with pytest.raises(ParamsError, match="no aggressiveness knob"):
        d.scaled("pid", 2.0)
    with pytest.raises(ParamsError, match="level must be"):
        d.scaled("smc", 0.0)
    # μ is a declared choice: Table 4.3's for every family, or none
    mu = d.with_mu(TABLE_4_3_MU)
    assert mu.smc.mu == mu.asmc.mu == TABLE_4_3_MU
    assert th.with_mu((0.0,) * 6, families=("asmc",)).asmc.mu == (0.0,) * 6
    v = d.with_values({"cmd_filter_wn": 60.0, "asmc.tracking.k_max": [9, 9, 9, 90, 90, 19]})
    assert v.cmd_filter_wn == 60.0 and v.asmc.tracking.k_max == (9.0, 9.0, 9.0, 90.0, 90.0, 19.0)
    with pytest.raises(ParamsError, match="unknown parameter 'smc.kk'"):
        d.with_values({"smc.kk": 1})
    with pytest.raises(ParamsError, match=r"smc.k: k\[x\] must be"):
        d.with_values({"smc.k": [-1, 1, 1, 1, 1, 1]})
    assert isinstance(v, ControllerParams) and v != d


def test_mu_choice_is_declared_in_the_files():
    # thesis: Table 4.2's SMC has no μ, Table 4.3's adaptive family has it; digital: μ = 0 for all
    th, d = get_preset("thesis"), get_preset("digital")
    assert th.smc.mu == (0.0,) * 6 and th.asmc.mu == TABLE_4_3_MU
    assert d.smc.mu == d.asmc.mu == (0.0,) * 6
    text = (PRESET_DIR / "digital.toml").read_text()
    assert "mu = 0 for every controller" in text


def test_physical_gain_limits():
    m, d = NominalModel(), get_preset("digital")
    lim = {g.channel: g for g in physical_gain_limits(m, d, 250.0)}
    u = input_limits(m)
    assert lim["x"].bounds["tilt"] == pytest.approx(m.g * math.tan(math.radians(35)))  # ≈ 6.87 m/s²
    assert lim["z"].bounds["thrust"] == pytest.approx(m.g)  # full thrust = 2 m g
    assert lim["phi"].bounds["torque"] == pytest.approx(u[1] / m.Ix)
    assert lim["psi"].bounds["torque"] == pytest.approx(u[3] / m.Iz)
    assert lim["phi"].bounds["discrete"] == pytest.approx(0.5 * DISCRETE_PRODUCT * 250.0)
    a_sep = separation_rate(30.0, 250.0)
    assert lim["x"].bounds["separation"] == pytest.approx(0.5 * a_sep)
    # a_sep: phase margin 45° of (a/s)·ω_n²/(s + ω_n)²·e^(−sT/2) at its crossover
    w = np.logspace(-1, 3, 200001)
    loop = a_sep / (1j * w) * 900.0 / (1j * w + 30.0) ** 2 * np.exp(-1j * w * 0.002)
    wc = w[np.argmin(np.abs(np.abs(loop) - 1.0))]
    margin = math.pi + np.angle(a_sep / (1j * wc) * 900.0 / (1j * wc + 30.0) ** 2 * np.exp(-1j * wc * 0.002))
    assert margin == pytest.approx(math.pi / 4, abs=2e-3)
    assert separation_rate(30.0, 1e9, margin=0.0) == pytest.approx(60.0, rel=1e-6)  # 2·ω_n as T → 0
    assert math.isinf(lim["z"].bounds["separation"])
    reasons = [lim[c].reason for c in ("x", "y", "z", "phi", "theta", "psi")]
    assert reasons == ["tilt", "tilt", "thrust", "discrete", "discrete", "torque"]
    assert lim["x"].bounds["separation"] < 1.05 * lim["x"].bounds["tilt"]  # the two nearly coincide
    # the digital preset's adaptive k_max comes from these limits (rounded down), not from k_SMC
    for c, kmax in zip(("x", "y", "z", "phi", "theta", "psi"), d.asmc.tracking.k_max, strict=True):
        assert 0.95 * lim[c].k_max <= kmax <= lim[c].k_max, c
    assert d.asmc.tracking.k_max != d.smc.k
    # at a faster rate the discrete bound moves and no longer binds phi
    fast = {g.channel: g for g in physical_gain_limits(m, d, 1000.0)}
    assert fast["phi"].bounds["discrete"] == pytest.approx(4 * lim["phi"].bounds["discrete"])
    with pytest.raises(ValueError, match="rate"):
        physical_gain_limits(m, d, 0.0)
