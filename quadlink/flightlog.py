"""The flight log of ``quadlink fly --log DIR`` / ``quadlink demo``.

Files in DIR:

* ``flight.npz``   the per-step record (:meth:`quadlink.record.FlightRecord.to_npz`: time, state,
  reference, U1..U4, desired attitude, modulation gains, sliding variables; ``meta_json``);
* ``flight.tlog``  every MAVLink message in and out (written live by the session; read it with
  ``mavlogdump.py flight.tlog``);
* ``metrics.txt``  the metric table (:mod:`quadlink.metrics`), also printed at the end of a flight;
  ``metrics.json`` the same numbers, machine-readable, with the flight's ``"outcome"``
  (``{"status": "complete" | "failed" | "refused" | "aborted" | "interrupted" | "terminated",
  "cause": ..., "exit_code": ...}``): anything but "complete" is not data (a crash, a forced
  disarm, an abort); the same dict is in the npz meta;
* ``tracking.png``, ``path3d.png``, ``inputs.png``, ``gains.png`` (:mod:`quadlink.plots`) when
  matplotlib is installed.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from quadlink import metrics
from quadlink import plots as figures


def metrics_table(rec: Any) -> tuple[str, dict[str, Any]]:
    """The printed table and a JSON-able dict of the record's metrics (Table 6.1 style)."""
    m = metrics.compute_metrics(rec)
    label = str(rec.meta.get("controller", "run")).upper()
    return metrics.format_metrics({label: m}), dataclasses.asdict(m)


def write_flight_log(
    rec: Any, log_dir: str | Path | None, meta: dict[str, Any] | None = None, plots: bool = True
) -> tuple[str, list[Path]]:
    """Write the log of ``rec`` into ``log_dir`` (None → only compute the table); the PNGs only if
    ``plots`` and matplotlib is installed.

    ``meta`` is merged into ``rec.meta`` first.  Returns (metric table text, files written).
    """
    if meta:
        rec.meta.update(meta)
    table, numbers = metrics_table(rec)
    if log_dir is None:
        return table, []
    d = Path(log_dir)
    d.mkdir(parents=True, exist_ok=True)
    files = []
    rec.to_npz(d / "flight.npz")
    files.append(d / "flight.npz")
    if (d / "flight.tlog").exists():
        files.append(d / "flight.tlog")
    (d / "metrics.txt").write_text(table + "\n")
    doc = {"outcome": rec.meta.get("outcome"), "meta": rec.meta, "metrics": numbers}
    (d / "metrics.json").write_text(json.dumps(doc, indent=2, default=str))
    files += [d / "metrics.txt", d / "metrics.json"]
    if plots and figures.matplotlib_available():
        files += figures.plot_flight(rec, d)
    return table, files
