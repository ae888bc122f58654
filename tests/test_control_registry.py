"""The controller registry (quadlink.control.factory): built-ins, entry-point plug-ins found through
real distribution metadata on sys.path (a ``*.dist-info`` directory, as pip writes it), and the
one-line errors of broken plug-ins."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from quadlink._toml import tomllib
from quadlink.control import (
    BUILTIN,
    ENTRY_POINT_GROUP,
    ControllerError,
    FixedGain,
    build_controller,
    controller_names,
    make_controller,
)
from quadlink.control.factory import controller_factory
from quadlink.control.params import ParamsError, get_preset
from quadlink.model import NominalModel
from quadlink.reference import make_reference

ROOT = Path(__file__).resolve().parents[1]

PLUGIN = textwrap.dedent(
    """
    import numpy as np
    from quadlink.control.api import ControlOutput

    class Hover:
        name = "hover-plugin"
        outputs = frozenset({"actuator"})
        def __init__(self, model, params, gain=1.0):
            self.u1 = model.hover_thrust * gain
        def reset(self):
            pass
        def update(self, t, state, ref):
            return ControlOutput(np.array([self.u1, 0.0, 0.0, 0.0]), None, {"t": t})

    def good(model, params, **kw):
        return Hover(model, params, **kw)

    def not_a_controller(model, params):
        return 42

    def crashes(model, params):
        raise RuntimeError("boom\\nsecond line")

    NOT_CALLABLE = 3
    """
)
ENTRY_POINTS = textwrap.dedent(
    f"""
    [{ENTRY_POINT_GROUP}]
    good = qlplug:good
    broken-import = qlplug_missing_module:factory
    not-callable = qlplug:NOT_CALLABLE
    not-a-controller = qlplug:not_a_controller
    crashes = qlplug:crashes
    smc = qlplug:good
    """
)


@pytest.fixture()
def plugin_site(tmp_path, monkeypatch):
    """A distribution 'qlplug' installed into a directory on sys.path (module + dist-info)."""
    site = tmp_path / "site"
    info = site / "qlplug-0.1.dist-info"
    info.mkdir(parents=True)
    (site / "qlplug.py").write_text(PLUGIN)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: qlplug\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(site))
    return site


def test_builtin_names_and_errors():
    names = controller_names()
    assert names[: len(BUILTIN)] == tuple(BUILTIN)
    assert {"smc", "asmc", "abpsmc", "almsmc", "arbfsmc", "arbfsmc-online", "stsmc", "se3"} <= set(names)
    with pytest.raises(ControllerError, match="unknown controller 'pid'; valid: smc, asmc"):
        make_controller("pid")
    with pytest.raises(ControllerError, match="unknown option"):
        make_controller("smc", law="thesis")
    with pytest.raises(ControllerError, match="params or preset"):
        make_controller("smc", params="digital", preset="thesis")
    # every built-in entry of the static table is importable and registered in pyproject too
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    assert declared[ENTRY_POINT_GROUP] == dict(BUILTIN)
    assert all(callable(controller_factory(name)) for name in BUILTIN)


def test_build_controller_with_own_gain():
    c = build_controller("const7", lambda i, ch, p, m, **kw: FixedGain(7.0), "smc", NominalModel())
    assert all(g.k == 7.0 for g in c.gains) and c.name == "const7"
    for family, mu in (("smc", 0.0), ("asmc", 0.0025)):  # Table 4.2 has no μ; Table 4.3 μ_4
        c2 = build_controller("c", lambda i, ch, p, m, **kw: FixedGain(1.0), family, params="thesis")
        assert c2.laws[3].mu == mu
    with pytest.raises(ControllerError, match="family"):
        build_controller("x", lambda *a, **kw: FixedGain(1.0), "pid")
    assert "const7" not in controller_names()  # building registers nothing


def test_plugin_found_and_flown(plugin_site):
    names = controller_names()
    assert {"good", "broken-import", "crashes"} <= set(names)
    assert names.count("smc") == 1  # a plug-in cannot take over a built-in name
    c = make_controller("good", NominalModel(), gain=1.0)
    assert c.name == "hover-plugin" and c.outputs == frozenset({"actuator"})
    out = c.update(0.5, np.zeros(12), make_reference("hover").sample(0.5))
    assert out.u[0] == pytest.approx(NominalModel().hover_thrust)
    assert type(make_controller("smc")).__name__ == "CascadeController"


@pytest.mark.parametrize(
    ("name", "pattern"),
    [
        ("broken-import", r"controller 'broken-import' \(plug-in qlplug_missing_module:factory from qlplug\) "
                          r"cannot be loaded: ModuleNotFoundError"),
        ("not-callable", r"controller 'not-callable' .* is not callable"),
        ("not-a-controller", r"its factory returned int, which is not a Controller"),
        ("crashes", r"controller 'crashes' \(plug-in\) failed to build: RuntimeError: boom$"),
    ],
)  # fmt: skip
def test_broken_plugins_give_one_line(plugin_site, name, pattern):
    with pytest.raises(ControllerError, match=pattern) as exc:
        make_controller(name)
    assert "\n" not in str(exc.value)


def test_broken_plugin_never_breaks_help(plugin_site):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(plugin_site), str(ROOT)]))
    r = subprocess.run([sys.executable, "-m", "quadlink", "--help"], env=env, capture_output=True, text=True)
    assert r.returncode == 0 and "Traceback" not in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "quadlink", "fly", "--help"], env=env, capture_output=True, text=True
    )
    assert r.returncode == 0 and "Traceback" not in r.stderr and "broken-import" in r.stdout


def test_network_weight_sets(monkeypatch, tmp_path):
    from quadlink.control.networks import WeightsError, weights_dir

    assert weights_dir("digital").name == "digital" and weights_dir("thesis").name == "thesis"
    digital = make_controller("abpsmc")  # the digital set ships
    k = [g.update(0.0, 0.0, 0.05, 0.01, 0.0, 0.0) for g in digital.gains]
    scaled = make_controller("abpsmc", params=get_preset("digital").scaled("abpsmc", 2.0))
    k2 = [g.update(0.0, 0.0, 0.05, 0.01, 0.0, 0.0) for g in scaled.gains]
    assert k2 == pytest.approx([2 * v for v in k])  # [networks] output_scale
    if not (weights_dir("thesis") / "bp.npz").is_file():  # until the thesis set is trained
        with pytest.raises(WeightsError, match="weight set 'thesis' has no bp networks") as exc:
            make_controller("abpsmc", params="thesis")
        assert "\n" not in str(exc.value)
    with pytest.raises(ParamsError, match="weights must be one of digital, thesis"):
        get_preset("digital").with_values({"networks.weights": "mine"})
    monkeypatch.setenv("QUADLINK_WEIGHTS_DIR", str(tmp_path))  # overrides the set's directory
    assert weights_dir("thesis") == tmp_path
    with pytest.raises(WeightsError, match=str(tmp_path)):
        make_controller("almsmc")
