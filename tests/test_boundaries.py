"""Package boundaries: the flight side needs only numpy + pymavlink; the vehicle imports no quadlink.

These run in fresh interpreters, so what is imported is exactly what the code pulls in.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imported_modules(code: str) -> set[str]:
    probe = code + "\nimport sys\nprint(' '.join(sorted(sys.modules)))\n"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, cwd=ROOT, check=True
    )
    return set(out.stdout.split())


def _top(mods: set[str]) -> set[str]:
    return {m.split(".")[0] for m in mods}


def test_flight_path_imports_no_torch_vehicle_gains_or_numba() -> None:
    mods = _top(
        _imported_modules(
            "from quadlink import cli, fly, link, loop\n"
            "from quadlink.control.factory import make_controller\n"
            "from quadlink.model import NominalModel\n"
            "for name in ('smc', 'asmc', 'abpsmc', 'almsmc', 'arbfsmc', 'arbfsmc-online', 'stsmc', 'se3'):\n"
            "    make_controller(name, NominalModel())\n"
        )
    )
    forbidden = {"torch", "sim_vehicle", "gains", "numba", "matplotlib"}
    assert not (mods & forbidden), f"flight path imported {sorted(mods & forbidden)}"
    assert {"numpy", "pymavlink"} <= mods


def test_vehicle_imports_nothing_from_quadlink_or_gains() -> None:
    mods = _top(_imported_modules("from sim_vehicle import cli, server, dynamics"))
    assert not (mods & {"quadlink", "gains", "torch"}), sorted(mods & {"quadlink", "gains", "torch"})


def _static_imports(pkg: str) -> set[tuple[str, str]]:
    found = set()
    for path in (ROOT / pkg).rglob("*.py"):
        if path.name.startswith("test_"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {(str(path.relative_to(ROOT)), a.name.split(".")[0]) for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add((str(path.relative_to(ROOT)), node.module.split(".")[0]))
    return found


def test_no_static_cross_imports() -> None:
    """Not even a lazy import: quadlink's CLI reaches gains through importlib by name only."""
    bad = [(f, m) for f, m in _static_imports("quadlink") if m in {"sim_vehicle", "gains", "torch"}]
    bad += [(f, m) for f, m in _static_imports("sim_vehicle") if m in {"quadlink", "gains", "torch"}]
    assert not bad, bad


def test_ci_runs_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", readme, re.S)
    assert block, "README must start with a bash block of two commands"
    lines = [ln.split("#")[0].strip() for ln in block.group(1).strip().splitlines()]
    assert len(lines) == 2 and "quadlink demo" in lines[0]
    assert lines[1] in (ROOT / ".ci" / "run").read_text(), "`.ci/run` must call the README's test command"
