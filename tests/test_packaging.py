"""Flight-side packaging: ``pip install .`` with no extras gives a companion computer numpy, pymavlink
and pyserial only — no numba, no torch, no matplotlib — and works on Python 3.10 (Ubuntu 22.04 /
JetPack images) as well as on the running interpreter.

Real installs into fresh virtual environments (from the wheel of this checkout and the package
index this machine is configured with); about a minute.
"""

from __future__ import annotations

import glob
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: What a companion computer must not be made to install.
HEAVY = {"numba", "llvmlite", "torch", "matplotlib", "scipy", "dask", "tqdm"}
IMPORT_ALL = (
    "import importlib, pkgutil, sys, quadlink; "
    "mods = [m.name for m in pkgutil.walk_packages(quadlink.__path__, 'quadlink.')]; "
    "[importlib.import_module(m) for m in mods if not m.endswith('__main__')]; "
    "bad = sorted(n for n in ('numba', 'torch', 'matplotlib', 'sim_vehicle', 'gains') if n in sys.modules); "
    "print('loaded:', bad); sys.exit(1 if bad else 0)"
)


def _version() -> str:
    import quadlink
    import sim_vehicle

    assert sim_vehicle.__version__ == quadlink.__version__  # one release number for both CLIs
    return quadlink.__version__


def _python310() -> str | None:
    """A working Python 3.10 interpreter, if this machine has one (pyenv keeps it out of PATH)."""
    cands = [*glob.glob("/root/.pyenv/versions/3.10*/bin/python3.10"), "python3.10"]
    for c in cands:
        try:
            out = subprocess.run([c, "-c", "import sys; print(sys.version_info[:2])"], capture_output=True,
                                 text=True, timeout=30)  # fmt: skip
        except (OSError, subprocess.TimeoutExpired):
            continue
        if out.returncode == 0 and out.stdout.strip() == "(3, 10)":
            return c
    return None


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel of a copy of the sources (building in place would leave build/ in the checkout)."""
    out = tmp_path_factory.mktemp("wheel")
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for pkg in ("quadlink", "sim_vehicle", "gains"):
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__", "data"))
    build = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out)]
    subprocess.run([*build, str(src)], check=True, timeout=300)
    (whl,) = out.glob("quadlink-*.whl")
    return whl


def _fresh_install(python: str, wheel: Path, where: Path) -> Path:
    """A new venv made by ``python`` with ``pip install <wheel>`` (no extras); returns its bin dir."""
    env_dir = where / "venv"
    subprocess.run([python, "-m", "venv", str(env_dir)], check=True, timeout=120)
    bin_dir = env_dir / "bin"
    subprocess.run(
        [str(bin_dir / "python"), "-m", "pip", "install", "-q", str(wheel)], check=True, timeout=600
    )
    return bin_dir


def _check_flight_side(bin_dir: Path) -> None:
    py = str(bin_dir / "python")
    listed = subprocess.run(
        [py, "-m", "pip", "list", "--format=json"], capture_output=True, text=True, check=True
    )
    names = {p["name"].lower() for p in json.loads(listed.stdout)}
    assert {"numpy", "pymavlink", "pyserial", "quadlink"} <= names
    assert not names & HEAVY, f"the flight side pulled {sorted(names & HEAVY)}"
    help_ = subprocess.run(
        [str(bin_dir / "quadlink"), "fly", "--help"], capture_output=True, text=True, timeout=60
    )
    assert help_.returncode == 0 and "--connect" in help_.stdout, help_.stderr
    ver = subprocess.run([str(bin_dir / "quadlink"), "--version"], capture_output=True, text=True, timeout=60)
    assert ver.returncode == 0 and ver.stdout.split() == ["quadlink", _version()], ver.stdout + ver.stderr
    imp = subprocess.run(
        [str(bin_dir / "python"), "-c", IMPORT_ALL], capture_output=True, text=True, timeout=120
    )
    assert imp.returncode == 0, imp.stdout + imp.stderr
    # The vehicle is an extra: without it, sim-vehicle says how to get it (one line, no traceback).
    sim = subprocess.run([str(bin_dir / "sim-vehicle"), "--help"], capture_output=True, text=True, timeout=60)
    assert sim.returncode != 0 and "quadlink[sim]" in sim.stderr and "Traceback" not in sim.stderr


@pytest.mark.slow
def test_flight_side_installs_alone(wheel, tmp_path):
    """On Python 3.10 when this machine has it (the oldest supported, the companion images' one),
    else on the running interpreter: one fresh install is the check (each costs minutes of pip)."""
    _check_flight_side(_fresh_install(_python310() or sys.executable, wheel, tmp_path))
