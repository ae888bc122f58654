"""Figures of ``quadlink compare`` (PNG, matplotlib Agg), all controllers overlaid, one scenario each.

* ``<scenario>_tracking.png``  x, y, z, ψ against the reference (thesis Fig. 6.1-6.4);
* ``<scenario>_errors.png``    the tracking errors e = actual − reference (what Table 6.1 integrates);
* ``<scenario>_inputs.png``    U1 [N], U2, U3, U4 [N·m] (Fig. 6.5-6.8);
* ``<scenario>_path3d.png``    the 3-D helix;
* ``<scenario>_gains.png``     the six modulation gains k_x ... k_ψ over time.

The layouts are ``quadlink.plots``' (the ones ``quadlink fly --log`` draws; matplotlib's object API,
no pyplot), fed with the traces a sweep worker returns (seed 0 of each controller at its level 1,
the true state); model frame NWU, z up, as the thesis plots.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gains.compare_claims import LABELS
from gains.sweep import RunResult
from quadlink import plots


class _TraceRecord:
    """The attributes of a FlightRecord that ``quadlink.plots`` reads, rebuilt from sweep traces."""

    def __init__(self, tr: dict[str, np.ndarray], title: str) -> None:
        n = len(tr["t"])
        self.t = tr["t"].astype(float)
        self.state = np.zeros((n, 12))
        self.state[:, [0, 2, 4, 10]] = tr["pos"]
        self.ref = np.zeros((n, 12))
        self.ref[:, [0, 1, 2, 9]] = tr["ref"]
        self.u = tr["u"].astype(float)
        self.gains = tr["gains"].astype(float)
        self.meta: dict[str, Any] = {"traj": title}


def plot_errors(recs: dict[str, _TraceRecord], path: Path) -> Path:
    """e_x, e_y, e_z [m] and e_ψ [rad] (true state − reference) of every controller against time."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 10))
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True)
    cols = [(0, 0, "e_x [m]"), (2, 1, "e_y [m]"), (4, 2, "e_z [m]"), (10, 9, "e_ψ [rad]")]
    styles = ("k-", "b-", "g-", "m-", "c-", "y-")
    for ax, (si, ri, label) in zip(axes, cols, strict=True):
        for (name, r), style in zip(recs.items(), styles, strict=False):
            e = r.state[:, si] - r.ref[:, ri]
            if si == 10:
                e = (e + np.pi) % (2 * np.pi) - np.pi
            ax.plot(r.t, e, style, lw=0.8, label=name)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    first = next(iter(recs.values()))
    fig.suptitle(f"Tracking errors — {first.meta['traj']}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def _name(r: RunResult) -> str:
    v = r.spec.variant
    return LABELS.get(v.family, v.family) + (f" [{v.tag}]" if v.tag else "")


def plot_scenario(scenario: str, results: list[RunResult], out_dir: Path) -> list[Path]:
    """All figures of one scenario from the results that carry traces; returns the files written."""
    recs = {
        _name(r): _TraceRecord(r.traces, f"scenario {scenario}")
        for r in results
        if r.traces is not None and len(r.traces["t"]) > 1
    }
    if not recs:
        return []
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    files = [
        plots.plot_tracking(recs, d / f"{scenario}_tracking.png"),
        plot_errors(recs, d / f"{scenario}_errors.png"),
        plots.plot_inputs(recs, d / f"{scenario}_inputs.png"),
        plots.plot_path3d(recs, d / f"{scenario}_path3d.png"),
        plots.plot_gains(recs, d / f"{scenario}_gains.png"),  # None when no record has gains
    ]
    return [Path(f) for f in files if f is not None]
