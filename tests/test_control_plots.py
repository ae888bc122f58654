"""quadlink.plots: matplotlib's object API only, and plots for controllers without modulation gains."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from quadlink.control import make_controller
from quadlink.loop import Observation, run
from quadlink.plots import plot_flight
from quadlink.reference import make_reference

ROOT = Path(__file__).resolve().parents[1]


class _Hold:
    """A port whose vehicle follows the reference exactly (enough to draw every figure)."""

    def __init__(self) -> None:
        self.t = 0.0
        self.ref = make_reference("circle", duration=2.0)

    def observe(self) -> Observation:
        r = self.ref.sample(self.t)
        s = np.zeros(12)
        s[[0, 2, 4]] = r.pos
        s[[1, 3, 5]] = r.vel
        return Observation(self.t, s, s.copy())

    def actuate(self, out) -> None:
        self.t += 0.02


def test_plots_for_sliding_mode_and_for_se3(tmp_path):
    for name in ("smc", "se3"):
        rec = run(make_controller(name), make_reference("circle", duration=2.0), _Hold())
        files = plot_flight(rec, tmp_path / name)
        names = sorted(f.name for f in files)
        expected = ["gains.png", "inputs.png", "path3d.png", "tracking.png"] if name == "smc" else [
            "inputs.png", "path3d.png", "tracking.png"
        ]  # fmt: skip
        assert names == expected, names  # SE(3) has no modulation gains: no gains.png, no error
        assert all(f.stat().st_size > 1000 for f in files)


def test_no_pyplot_and_no_backend_switch(tmp_path):
    code = (
        "import matplotlib, sys\n"
        "matplotlib.use('svg')\n"
        "from quadlink.control import make_controller\n"
        "from quadlink.loop import run\n"
        "from quadlink.plots import plot_flight\n"
        "from quadlink.reference import make_reference\n"
        "sys.path.insert(0, 'tests')\n"
        "from test_control_plots import _Hold\n"
        "rec = run(make_controller('smc'), make_reference('hover', duration=1.0), _Hold())\n"
        f"plot_flight(rec, {str(tmp_path)!r})\n"
        "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "tracking.png").is_file()
