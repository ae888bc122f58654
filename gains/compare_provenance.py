"""Provenance of a results file: git commit, package versions, machine, date (compare and bench)."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

#: Packages whose versions every results header records.
PACKAGES: tuple[str, ...] = ("quadlink", "numpy", "numba", "pymavlink", "torch", "matplotlib", "scipy")


def git(*args: str) -> str | None:
    """Output of ``git ARGS`` in this checkout (None when git or the repository is not there)."""
    try:
        out = subprocess.run(
            ["git", *args],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def versions() -> dict[str, str | None]:
    """Python and the versions of :data:`PACKAGES` (None: not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def cpu_name() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return cpu


def provenance() -> dict[str, Any]:
    """git commit (and whether tracked files had changes), versions, machine, load, date (UTC)."""
    status = git("status", "--porcelain", "--untracked-files=no")
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "git": {"commit": git("rev-parse", "HEAD"), "dirty": bool(status) if status is not None else None},
        "versions": versions(),
        "machine": {
            "machine": platform.machine(),
            "cpu": cpu_name(),
            "system": f"{platform.system()} {platform.release()}",
            "cores": os.cpu_count(),
            "loadavg_1_5_15": [round(x, 2) for x in load],
        },
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M"),
    }


def header_line(p: dict[str, Any]) -> str:
    """One line: date, commit, machine, versions."""
    git_ = p["git"]
    commit = (git_["commit"] or "unknown")[:12] + (" (with uncommitted changes)" if git_.get("dirty") else "")
    pkgs = ", ".join(f"{k} {v}" for k, v in p["versions"].items() if v)
    m = p["machine"]
    return (
        f"{p['date_utc']} UTC, commit `{commit}`, {m['cpu']}, {m['cores']} cores, {m['system']}, "
        f"load average {m['loadavg_1_5_15']}; {pkgs}"
    )
