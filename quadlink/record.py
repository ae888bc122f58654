"""Flight record: per-step arrays of one closed-loop run, saved as .npz (numpy reads it).

Arrays (N steps): t [s] flight time; state (N, 12) model frame, thesis order; ref (N, 12) columns
REF_COLUMNS (x_d, y_d, z_d, ẋ_d, ẏ_d, ż_d, ẍ_d, ÿ_d, z̈_d, ψ_d, ψ̇_d, ψ̈_d); u (N, 4) U1..U4 [N, N·m];
phi_d, theta_d, psi_d (N,) [rad]; gains, s, e, edot, u_l (N, 6) per channel x, y, z, φ, θ, ψ;
saturated, held (N,) bool.  ``meta`` is a JSON-able dict (controller, preset, periods, hover
thrust ...); ``extra`` holds further named per-step arrays (e.g. the simulator's disturbance).
"""

from __future__ import annotations

import json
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

_FIELDS: dict[str, tuple[int, ...]] = {
    "t": (),
    "state": (12,),
    "ref": (12,),
    "u": (4,),
    "phi_d": (),
    "theta_d": (),
    "psi_d": (),
    "gains": (6,),
    "s": (6,),
    "e": (6,),
    "edot": (6,),
    "u_l": (6,),
    "saturated": (),
    "held": (),
}


class RecordFileError(ValueError):
    """A flight-record file that cannot be read (message is one user-facing line)."""


class FlightRecord:
    """Growing per-step arrays; read them as attributes (``rec.t``, ``rec.u`` ...) once filled."""

    def __init__(self, meta: dict[str, Any] | None = None, capacity: int = 1024) -> None:
        self.meta: dict[str, Any] = dict(meta or {})
        self.extra: dict[str, np.ndarray] = {}
        self._n = 0
        self._buf = {
            k: np.zeros((capacity, *shape), dtype=bool if k in ("saturated", "held") else float)
            for k, shape in _FIELDS.items()
        }

    def __len__(self) -> int:
        return self._n

    def __getattr__(self, name: str) -> np.ndarray:
        buf = self.__dict__.get("_buf")
        if buf is not None and name in buf:
            return buf[name][: self._n]
        raise AttributeError(name)

    def _grow(self) -> None:
        for k, a in self._buf.items():
            new = np.zeros((2 * a.shape[0], *a.shape[1:]), dtype=a.dtype)
            new[: a.shape[0]] = a
            self._buf[k] = new

    def append(self, t: float, state: np.ndarray, ref: Any, out: Any) -> None:
        """Add one step: time, measured state, RefSample and ControlOutput."""
        if self._n == self._buf["t"].shape[0]:
            self._grow()
        i, b = self._n, self._buf
        b["t"][i] = t
        b["state"][i] = state
        r = b["ref"][i]
        r[0:3] = ref.pos
        r[3:6] = ref.vel
        r[6:9] = ref.acc
        r[9], r[10], r[11] = ref.yaw, ref.yaw_rate, ref.yaw_acc
        b["u"][i] = out.u
        b["phi_d"][i], b["theta_d"][i], b["psi_d"][i] = out.phi_d, out.theta_d, out.psi_d
        for k in ("gains", "s", "e", "edot", "u_l"):
            b[k][i] = getattr(out, k)
        b["saturated"][i] = out.saturated
        b["held"][i] = out.held
        self._n += 1

    def to_npz(self, path: str | Path) -> None:
        """Write all arrays, ``meta`` (as JSON) and ``extra`` (prefixed ``extra_``) to one .npz."""
        arrays = {k: getattr(self, k) for k in _FIELDS}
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
        rec._n = n
        rec.extra = {k[6:]: v for k, v in data.items() if k.startswith("extra_")}
        return rec
