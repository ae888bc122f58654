"""Flight record: per-step arrays of one closed-loop run, saved as .npz (numpy reads it).

Arrays (N steps): t [s] flight time; state (N, 12) what the controller saw (measured), model frame,
thesis order; truth (N, 12) the true state when the port knew it (NaN otherwise); ref (N, 12)
columns REF_COLUMNS (x_d, y_d, z_d, ẋ_d, ẏ_d, ż_d, ẍ_d, ÿ_d, z̈_d, ψ_d, ψ̇_d, ψ̈_d); u (N, 4) U1..U4
[N, N·m] (NaN for a controller that gives none); att (N, 4) the attitude command φ_d, θ_d, ψ_d [rad]
and thrust U1 [N] (NaN if none); saturated, held (N,) bool; and one array per key of the
controllers' ``diagnostics`` (allocated on first sight: a float key → (N,), an array key → (N, *shape);
a step without a key leaves NaN).  Diagnostics are read with :meth:`FlightRecord.diag` or as
attributes (``rec.gains``).  ``meta`` is a JSON-able dict (controller, preset, periods, hover
thrust, outcome ...); ``extra`` holds further named per-step arrays (e.g. the simulator's disturbance).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

REF_COLUMNS: tuple[str, ...] = (
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "ax",
    "ay",
    "az",
    "yaw",
    "yaw_rate",
    "yaw_acc",
)
ATT_COLUMNS: tuple[str, ...] = ("roll", "pitch", "yaw", "thrust")

_FIELDS: dict[str, tuple[int, ...]] = {
    "t": (),
    "state": (12,),
    "truth": (12,),
    "ref": (12,),
    "u": (4,),
    "att": (4,),
    "saturated": (),
    "held": (),
}
_BOOL = ("saturated", "held")
#: prefix of the diagnostics arrays in the .npz
_DIAG = "diag_"


#: Largest capacity :func:`capacity_for` preallocates (a longer run grows its record as it goes).
MAX_PREALLOCATED_STEPS = 1 << 17


def capacity_for(duration: float, period: float) -> int:
    """A record capacity for a run of ``duration`` [s] at ``period`` [s] per step: all its steps,
    so the arrays never regrow (at least 1; at most :data:`MAX_PREALLOCATED_STEPS`; 1024 for a
    non-finite or non-positive figure)."""
    n = duration / period if period > 0 else math.nan
    if not (math.isfinite(n) and n > 0):
        return 1024
    return int(min(math.ceil(n) + 1, MAX_PREALLOCATED_STEPS))


class RecordFileError(ValueError):
    """A flight-record file that cannot be read (message is one user-facing line)."""


class FlightRecord:
    """Growing per-step arrays; read them as attributes (``rec.t``, ``rec.u`` ...) once filled."""

    def __init__(self, meta: dict[str, Any] | None = None, capacity: int = 1024) -> None:
        self.meta: dict[str, Any] = dict(meta or {})
        self.extra: dict[str, np.ndarray] = {}
        self._n = 0
        self._cap = capacity
        self._buf = {
            k: np.zeros((capacity, *shape), dtype=bool if k in _BOOL else float)
            for k, shape in _FIELDS.items()
        }
        self._buf["truth"][:] = np.nan
        self._diag: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return self._n

    def __getattr__(self, name: str) -> np.ndarray:
        d = self.__dict__
        buf = d.get("_buf")
        if buf is not None and name in buf:
            return buf[name][: self._n]
        diag = d.get("_diag")
        if diag is not None and name in diag:
            return diag[name][: self._n]
        raise AttributeError(name)

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        """Every diagnostics key → its (N, ...) array."""
        return {k: v[: self._n] for k, v in self._diag.items()}

    def diag(self, name: str) -> np.ndarray:
        """The (N, ...) array of diagnostics key ``name`` (KeyError if no step had it)."""
        return self._diag[name][: self._n]

    def has_truth(self) -> bool:
        """True if every step has a finite true state."""
        return self._n > 0 and bool(np.isfinite(self.truth).all())

    def _grow(self) -> None:
        cap = 2 * self._cap
        for store in (self._buf, self._diag):
            for k, a in store.items():
                unset = np.nan if (store is self._diag or k == "truth") else 0
                new = np.full((cap, *a.shape[1:]), unset, dtype=a.dtype)
                new[: a.shape[0]] = a
                store[k] = new
        self._cap = cap

    def _new_diag(self, key: str, value: float | np.ndarray) -> np.ndarray:
        shape = np.shape(value)
        arr = np.full((self._cap, *shape), np.nan)
        self._diag[key] = arr
        return arr

    def append(
        self, t: float, state: np.ndarray, ref: Any, out: Any, truth: np.ndarray | None = None
    ) -> None:
        """Add one step: time, measured state, RefSample, ControlOutput and the true state (or None)."""
        if self._n == self._cap:
            self._grow()
        i, b = self._n, self._buf
        b["t"][i] = t
        b["state"][i] = state
        if truth is not None:
            b["truth"][i] = truth
        r = b["ref"][i]
        r[0:3] = ref.pos
        r[3:6] = ref.vel
        r[6:9] = ref.acc
        r[9:12] = (ref.yaw, ref.yaw_rate, ref.yaw_acc)
        b["u"][i] = out.u if out.u is not None else math.nan
        a = out.attitude
        b["att"][i] = (a.roll, a.pitch, a.yaw, a.thrust) if a is not None else math.nan
        b["saturated"][i] = out.saturated
        b["held"][i] = out.held
        diag: Mapping[str, Any] = out.diagnostics
        store = self._diag
        for k, v in diag.items():
            arr = store.get(k)
            if arr is None:
                arr = self._new_diag(k, v)
            try:
                arr[i] = v
            except ValueError:  # a key whose shape changed: keep the step, mark it unrecorded
                arr[i] = math.nan
        self._n += 1

    def to_npz(self, path: str | Path) -> None:
        """Write all arrays, diagnostics (prefixed ``diag_``), ``meta`` (as JSON) and ``extra``
        (prefixed ``extra_``) to one .npz."""
        arrays = {k: getattr(self, k) for k in _FIELDS}
        arrays.update({f"{_DIAG}{k}": v for k, v in self.diagnostics.items()})
        arrays.update({f"extra_{k}": np.asarray(v) for k, v in self.extra.items()})
        arrays["meta_json"] = np.array(json.dumps(self.meta, default=str))
        np.savez_compressed(path, **arrays)

    @classmethod
    def from_npz(cls, path: str | Path) -> FlightRecord:
        """Read a record written by :meth:`to_npz`.  Missing/corrupt file → RecordFileError."""
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise RecordFileError(f"flight record not found: {path}") from None
        except (OSError, ValueError) as exc:
            raise RecordFileError(f"cannot read flight record {path}: {exc}") from None
        missing = [k for k in _FIELDS if k not in data]
        if missing:
            raise RecordFileError(f"flight record {path} lacks arrays {missing}")
        n = int(data["t"].shape[0])
        rec = cls(json.loads(str(data["meta_json"])) if "meta_json" in data else {}, capacity=max(n, 1))
        for k in _FIELDS:
            rec._buf[k][:n] = data[k]
        for k, v in data.items():
            if k.startswith(_DIAG):
                arr = rec._new_diag(k[len(_DIAG) :], v[0] if len(v) else 0.0)
                arr[:n] = v
        rec._n = n
        rec.extra = {k[6:]: v for k, v in data.items() if k.startswith("extra_")}
        return rec
