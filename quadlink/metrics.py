"""Flight metrics (Table 6.1 and the effort/chattering comparison of issue 3), from a FlightRecord.

Per axis x, y, z, yaw (error = actual − reference; yaw wrapped to [−π, π)), where "actual" is the
*true* state when the record has it (in-process runs, ``source="truth"``) and the state the
controller saw otherwise (``source="measured"``; over MAVLink that is the vehicle's telemetry):
  IAE = ∫|e| dt,  ITAE = ∫ t·|e| dt,  RMSE = sqrt(mean e²).
Per input U1..U4 (U1 taken about the hover thrust m·g, the others about 0):
  ∫U² dt,  ∫|U| dt,  chattering index TV = Σ|U[n+1] − U[n]| (total variation).
With ``--output attitude`` (``rec.meta["output"] == "attitude"``) U2..U4 were never sent: the torques
are computed by the vehicle's inner loop, so the table marks them n/a (the numbers in
:class:`FlightMetrics` are then those of the companion's unused attitude laws, ``torques_sent`` False).
Integrals use the rectangle rule with each sample held until the next one (zero-order hold, as the
command is), the last sample held for the median period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadlink.frames import wrap_pi
from quadlink.record import FlightRecord

AXES: tuple[str, ...] = ("x", "y", "z", "yaw")
INPUTS: tuple[str, ...] = ("U1", "U2", "U3", "U4")
#: The table's (and plots') note for U2..U4 and the φ/θ/ψ gains of an --output attitude flight.
INNER_LOOP_NOTE = "n/a: --output attitude, torques computed by the vehicle's inner loop"


@dataclass(frozen=True)
class AxisMetrics:
    iae: float
    itae: float
    rmse: float


@dataclass(frozen=True)
class InputMetrics:
    energy: float  # ∫U² dt
    effort: float  # ∫|U| dt
    chattering: float  # Σ|ΔU|


@dataclass(frozen=True)
class FlightMetrics:
    axes: dict[str, AxisMetrics]
    inputs: dict[str, InputMetrics]
    duration: float
    saturated_fraction: float
    held_steps: int
    torques_sent: bool = True  # False with --output attitude: U2..U4 are the vehicle's own
    source: str = "measured"  # which state the tracking errors use: "truth" or "measured"


def _hold_dt(t: np.ndarray) -> np.ndarray:
    if t.size == 0:
        return t
    if t.size == 1:
        return np.zeros(1)
    d = np.diff(t)
    return np.append(d, np.median(d))


def resolve_source(rec: FlightRecord, source: str = "auto") -> str:
    """ "truth" or "measured": ``auto`` takes the true state when every step has one."""
    if source not in ("auto", "truth", "measured"):
        raise ValueError(f"source must be auto, truth or measured, got {source!r}")
    if source == "auto":
        return "truth" if rec.has_truth() else "measured"
    if source == "truth" and not rec.has_truth():
        raise ValueError("the record has no true state (source='truth')")
    return source


def tracking_errors(rec: FlightRecord, source: str = "auto") -> np.ndarray:
    """(N, 4) errors x, y, z, yaw of the record (actual − reference), actual = ``source`` state."""
    st = rec.truth if resolve_source(rec, source) == "truth" else rec.state
    ref = rec.ref
    e = np.empty((len(rec), 4))
    e[:, 0] = st[:, 0] - ref[:, 0]
    e[:, 1] = st[:, 2] - ref[:, 1]
    e[:, 2] = st[:, 4] - ref[:, 2]
    e[:, 3] = wrap_pi(st[:, 10] - ref[:, 9])  # elementwise on arrays
    return e


def compute_metrics(
    rec: FlightRecord, hover_thrust: float | None = None, t_from: float = 0.0, source: str = "auto"
) -> FlightMetrics:
    """Metrics of ``rec`` over t ≥ ``t_from`` [s].  hover_thrust [N] defaults to rec.meta["hover_thrust"]
    (else 1.1 kg × 9.81, Table 4.1); source: "truth", "measured" or "auto" (:func:`resolve_source`)."""
    if len(rec) == 0:
        raise ValueError("flight record is empty")
    hover = hover_thrust if hover_thrust is not None else float(rec.meta.get("hover_thrust", 1.1 * 9.81))
    sel = rec.t >= t_from
    t = rec.t[sel]
    dt = _hold_dt(t)
    src = resolve_source(rec, source)
    e = tracking_errors(rec, src)[sel]
    axes = {
        name: AxisMetrics(
            iae=float(np.sum(np.abs(e[:, i]) * dt)),
            itae=float(np.sum((t - t[0]) * np.abs(e[:, i]) * dt)),
            rmse=float(np.sqrt(np.mean(e[:, i] ** 2))),
        )
        for i, name in enumerate(AXES)
    }
    u = rec.u[sel].copy()
    u[:, 0] -= hover
    inputs = {
        name: InputMetrics(
            energy=float(np.sum(u[:, i] ** 2 * dt)),
            effort=float(np.sum(np.abs(u[:, i]) * dt)),
            chattering=float(np.sum(np.abs(np.diff(u[:, i])))),
        )
        for i, name in enumerate(INPUTS)
    }
    return FlightMetrics(
        axes,
        inputs,
        float(t[-1] - t[0] + dt[-1]),
        float(np.mean(rec.saturated[sel])),
        int(np.sum(rec.held[sel])),
        torques_sent=rec.meta.get("output") != "attitude",
        source=src,
    )


def format_metrics(metrics: dict[str, FlightMetrics] | FlightMetrics, markdown: bool = False) -> str:
    """A text (or Markdown) table; ``metrics`` may map run labels to their metrics."""
    runs = metrics if isinstance(metrics, dict) else {"run": metrics}
    head_a = ["run", "axis", "IAE", "ITAE", "RMSE"]
    head_u = ["run", "input", "∫U²dt", "∫|U|dt", "chattering ΣΔU"]
    rows_a = [
        [lbl, ax, f"{m.iae:.4g}", f"{m.itae:.4g}", f"{m.rmse:.4g}"]
        for lbl, fm in runs.items()
        for ax, m in fm.axes.items()
    ]
    rows_u = [
        [lbl, nm, f"{m.energy:.4g}", f"{m.effort:.4g}", f"{m.chattering:.4g}"]
        if fm.torques_sent or nm == "U1"
        else [lbl, nm, "n/a", "n/a", "n/a"]
        for lbl, fm in runs.items()
        for nm, m in fm.inputs.items()
    ]
    text = _table(head_a, rows_a, markdown) + "\n\n" + _table(head_u, rows_u, markdown)
    if not all(fm.torques_sent for fm in runs.values()):
        text += "\n" + INNER_LOOP_NOTE
    return text


def _table(head: list[str], rows: list[list[str]], markdown: bool) -> str:
    if markdown:

        def esc(c: str) -> str:
            return c.replace("|", "\\|")

        lines = ["| " + " | ".join(map(esc, head)) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
        return "\n".join(lines)
    w = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{x}}}" if i < 2 else f"{{:>{x}}}" for i, x in enumerate(w))
    return "\n".join([fmt.format(*head)] + [fmt.format(*r) for r in rows])
