"""PNG plots of a flight record, laid out as the thesis's figures 4.4-4.12.

* ``tracking.png``  x, y, z, ψ: reference (solid red) against the vehicle (dotted black), Fig. 4.4-4.7
  (the true state when the record has it, else what the controller saw);
* ``path3d.png``    the 3-D path, Fig. 4.8;
* ``inputs.png``    U1 [N], U2, U3, U4 [N·m], Fig. 4.9-4.12 (when the controller gave U);
* ``gains.png``     each channel's modulation gain k_i(t) (the part the five controllers differ in),
  only for controllers whose diagnostics have ``gains`` (the sliding-mode family).

For an ``--output attitude`` flight (``meta["output"] == "attitude"``) U2..U4 and the φ/θ/ψ gains are
marked n/a: the torques were computed by the vehicle's inner loop.

All in the model frame (NWU, z up, as the thesis plots).  matplotlib is optional (``pip install
'.[plot]'``): :func:`matplotlib_available` tells whether these can be drawn; nothing else in
``quadlink`` needs it.  Only matplotlib's object API is used (:func:`new_figure` gives a
``matplotlib.figure.Figure`` with an Agg canvas), so no global backend or pyplot state is touched.
Each function takes one record or a mapping label → record (overlaid).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

CHANNELS = ("x", "y", "z", "φ", "θ", "ψ")
_STYLES = ("k:", "b--", "g-.", "m:", "c--", "y-.")
_LINES = ("k-", "b-", "g-", "m-", "c-", "y-")


def matplotlib_available() -> bool:
    return importlib.util.find_spec("matplotlib") is not None


def new_figure(figsize: tuple[float, float]) -> Any:
    """A ``matplotlib.figure.Figure`` with its own Agg canvas (no pyplot, no backend switch)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as PNG to ``path`` (parent directories created)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)
    return p


def _records(rec: Any) -> dict[str, Any]:
    if isinstance(rec, Mapping):
        return dict(rec)
    return {str(rec.meta.get("controller", "vehicle")).upper(): rec}


def _title(recs: dict[str, Any]) -> str:
    first = next(iter(recs.values()))
    traj = first.meta.get("traj", "")
    return f"{', '.join(recs)}{' — ' + str(traj) if traj else ''}"


def _inner_loop(r: Any) -> bool:
    """True for an --output attitude flight: U2..U4 and the φ/θ/ψ laws were the vehicle's."""
    return r.meta.get("output") == "attitude"


def _actual(r: Any) -> np.ndarray:
    """The true state when every step has one, else the state the controller saw."""
    truth = getattr(r, "truth", None)
    if truth is not None and len(truth) and np.isfinite(truth).all():
        return np.asarray(truth)
    return np.asarray(r.state)


def _gains(r: Any) -> np.ndarray | None:
    g = getattr(r, "gains", None)
    if g is None:
        return None
    g = np.asarray(g, dtype=float)
    return g if g.ndim == 2 and g.shape[1] == 6 and np.isfinite(g).any() else None


def _mark_na(ax: Any) -> None:
    from quadlink.metrics import INNER_LOOP_NOTE

    ax.text(0.5, 0.5, INNER_LOOP_NOTE, transform=ax.transAxes, ha="center", va="center", fontsize=9)


def plot_tracking(rec: Any, path: str | Path) -> Path:
    """x, y, z [m] and ψ [rad] against time: reference solid red, flights dotted (Fig. 4.4-4.7)."""
    recs = _records(rec)
    first = next(iter(recs.values()))
    fig = new_figure((9, 10))
    axes = fig.subplots(4, 1, sharex=True)
    cols = [(0, 0, "x [m]"), (2, 1, "y [m]"), (4, 2, "z [m]"), (10, 9, "ψ [rad]")]
    for ax, (si, ri, label) in zip(axes, cols, strict=True):
        ax.plot(first.t, first.ref[:, ri], "r-", lw=1.5, label="desired")
        for (name, r), style in zip(recs.items(), _STYLES, strict=False):
            ax.plot(r.t, _actual(r)[:, si], style, lw=1.2, label=name)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Tracking — {_title(recs)}")
    fig.tight_layout()
    return save(fig, path)


def plot_path3d(rec: Any, path: str | Path) -> Path:
    """The 3-D path (x, y, z) [m], reference solid red (Fig. 4.8)."""
    recs = _records(rec)
    first = next(iter(recs.values()))
    fig = new_figure((7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(first.ref[:, 0], first.ref[:, 1], first.ref[:, 2], "r-", lw=1.5, label="desired")
    for (name, r), style in zip(recs.items(), _STYLES, strict=False):
        st = _actual(r)
        ax.plot(st[:, 0], st[:, 2], st[:, 4], style, lw=1.0, label=name)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"3-D path — {_title(recs)}")
    return save(fig, path)


def plot_inputs(rec: Any, path: str | Path) -> Path:
    """Control inputs U1 [N] and U2, U3, U4 [N·m] against time (Fig. 4.9-4.12); U2..U4 of an
    --output attitude flight are marked n/a (never sent)."""
    recs = _records(rec)
    fig = new_figure((9, 10))
    axes = fig.subplots(4, 1, sharex=True)
    labels = ("U1 [N]", "U2 [N·m]", "U3 [N·m]", "U4 [N·m]")
    for i, (ax, label) in enumerate(zip(axes, labels, strict=True)):
        for (name, r), style in zip(recs.items(), _LINES, strict=False):
            if i == 0 or not _inner_loop(r):
                ax.plot(r.t, r.u[:, i], style, lw=0.8, label=name)
        if i > 0 and any(_inner_loop(r) for r in recs.values()):
            _mark_na(ax)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Control inputs — {_title(recs)}")
    fig.tight_layout()
    return save(fig, path)


def plot_gains(rec: Any, path: str | Path) -> Path | None:
    """Modulation gain k_i(t) of each channel x, y, z, φ, θ, ψ (φ/θ/ψ of an --output attitude flight
    marked n/a: those laws ran on the vehicle).  Records without a (N, 6) ``gains`` diagnostic are
    left out; None (nothing written) if no record has one."""
    recs = {name: r for name, r in _records(rec).items() if _gains(r) is not None}
    if not recs:
        return None
    fig = new_figure((10, 8))
    axes = fig.subplots(3, 2, sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        for (name, r), style in zip(recs.items(), _LINES, strict=False):
            if i < 3 or not _inner_loop(r):
                ax.plot(r.t, _gains(r)[:, i], style, lw=0.8, label=name)  # type: ignore[index]
        if i >= 3 and any(_inner_loop(r) for r in recs.values()):
            _mark_na(ax)
        ax.set_ylabel(f"k_{CHANNELS[i]}")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Modulation gains — {_title(recs)}")
    fig.tight_layout()
    return save(fig, path)


def plot_flight(rec: Any, log_dir: str | Path) -> list[Path]:
    """All figures of one flight into ``log_dir``; returns the files written."""
    d = Path(log_dir)
    if len(np.asarray(rec.t)) < 2:
        return []
    files = [plot_tracking(rec, d / "tracking.png"), plot_path3d(rec, d / "path3d.png")]
    if np.isfinite(np.asarray(rec.u, dtype=float)).any():
        files.append(plot_inputs(rec, d / "inputs.png"))
    gains = plot_gains(rec, d / "gains.png")
    return files + ([gains] if gains is not None else [])
