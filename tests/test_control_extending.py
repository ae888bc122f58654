"""docs/extending.md's example controller, installed for real as an entry-point plug-in
(``pip install --no-deps --no-build-isolation --target``) and flown with ``quadlink fly --ctrl``
against a ``sim-vehicle`` process and with ``quadlink compare``; and the template controller."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from vehicle_proc import REPO, start_vehicle, stop_vehicle

from gains.inprocess import InProcessPort
from quadlink.control import make_controller
from quadlink.control.params import get_preset
from quadlink.control.template import make_controller as make_template
from quadlink.loop import run
from quadlink.metrics import tracking_errors
from quadlink.model import NominalModel
from quadlink.record import FlightRecord
from quadlink.reference import make_reference
from sim_vehicle.dynamics import Vehicle
from sim_vehicle.params import SimConfig, VehicleParams

EXAMPLE = REPO / "examples" / "extending"


def test_the_page_shows_the_example_verbatim():
    page = (REPO / "docs" / "extending.md").read_text()
    block = re.search(r"```python\n(.*?)```", page, re.S)
    assert block is not None
    assert block.group(1) == (EXAMPLE / "quadlink_example_pd" / "__init__.py").read_text()
    assert len(block.group(1).splitlines()) <= 50  # "a controller in 40 lines" (+ imports)


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory) -> Path:
    """The example installed with pip into a target directory (a copy: the tree stays clean)."""
    src = tmp_path_factory.mktemp("src") / "extending"
    shutil.copytree(EXAMPLE, src)
    target = tmp_path_factory.mktemp("site")
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
           "--target", str(target), str(src)]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (target / "quadlink_example_pd-0.1.0.dist-info" / "entry_points.txt").is_file()
    return target


def _env(plugin_path: Path) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(plugin_path), str(REPO)]))


def test_installed_example_flies_over_mavlink(plugin_path, tmp_path):
    proc, port = start_vehicle("--quiet", "--lockstep")
    try:
        cmd = [sys.executable, "-m", "quadlink", "fly", "--ctrl", "example-pd", "--traj", "thesis",
               "--duration", "10", "--udp", str(port), "--host", "127.0.0.1", "--lockstep",
               "--log", str(tmp_path), "--quiet"]  # fmt: skip
        r = subprocess.run(cmd, cwd=REPO, env=_env(plugin_path), capture_output=True, text=True, timeout=300)
    finally:
        stop_vehicle(proc)
    assert r.returncode == 0, (r.stdout[-1000:], r.stderr[-2000:])
    rec = FlightRecord.from_npz(tmp_path / "flight.npz")
    assert rec.t[-1] >= 9.9 and not rec.held.any()
    err = np.abs(tracking_errors(rec)[rec.t >= 3.0]).max(axis=0)
    assert np.all(err < (0.05, 0.05, 0.02, 0.05)), err.round(4)
    assert rec.diag("acc_d").shape == (len(rec), 3)  # its own diagnostics key was recorded


def test_installed_example_in_quadlink_compare(plugin_path, tmp_path):
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "quadlink", "compare", "--families", "smc,example-pd", "--quick",
           "--scenarios", "nominal", "--out", str(out), "--no-plots", "--quiet",
           "--jobs", "1"]  # fmt: skip
    r = subprocess.run(cmd, cwd=REPO, env=_env(plugin_path), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.stdout[-1000:], r.stderr[-2000:])
    summary = json.loads((out / "summary.json").read_text())
    flown = summary["scenarios"]["nominal"]["variants"]
    (pd,) = [e for e in flown.values() if e["variant"]["family"] == "example-pd"]  # one point, no knob
    assert pd["n_ok"] == pd["n_runs"] == 1 and pd["source"] == "truth"
    assert all(math.isfinite(v["mean"]) for v in pd["scores"].values())
    assert "example-pd" in (out / "summary.md").read_text()


def test_parameters_reach_the_plugin(plugin_path, monkeypatch, tmp_path):
    monkeypatch.syspath_prepend(str(plugin_path))
    f = tmp_path / "p.toml"
    f.write_text('base = "digital"\n[plugins.example-pd]\nk_att = 222.0\n')
    c = make_controller("example-pd", params=f)
    assert c.k_att == 222.0 and c.kp == (1.5, 1.5, 4.0)
    assert make_controller("example-pd", params=f, k_att=3.0).k_att == 3.0  # keywords win


def test_template_controller_holds_level_hover():
    port = InProcessPort(Vehicle(VehicleParams(), SimConfig(dt=1e-3)), 0.004)
    c = make_template(NominalModel(), get_preset("digital"))
    rec = run(c, make_reference("hover", altitude=0.0, duration=5.0), port)
    assert not rec.held.any() and np.abs(rec.state[:, [6, 8]]).max() < 1e-9  # level, on its weight
    bad = c.update(5.0, np.full(12, np.nan), make_reference("hover").sample(5.0))
    assert bad.held and np.isfinite(bad.u).all()
