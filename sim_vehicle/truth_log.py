"""The vehicle's true state, logged for scoring (``sim-vehicle --truth-log FILE.npz``).

One row per lockstep step (per physics call — at most one inner tick of 1 ms while the command
changes — in real time): ``boot`` (reboot counter), ``time_boot_ms`` (int64, as in the telemetry of
that instant), ``t`` [s] simulated time since (re)boot, ``state`` (N, 12) the true model-frame state
(Eq. 3.38, NWU/FLU).  Rows are kept in preallocated blocks (no per-step allocation) and written
once, at exit — also after SIGINT / SIGTERM — to a temporary file renamed into place, so a reader
never sees half a file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

BLOCK_ROWS = 1 << 16


class TruthLog:
    """Append-only truth log written to ``path`` by :meth:`write`."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise OSError(f"directory {self.path.parent} does not exist")
        self._blocks: list[np.ndarray] = []
        self._n = 0  # rows in the last block

    def __len__(self) -> int:
        return max(0, len(self._blocks) - 1) * BLOCK_ROWS + self._n if self._blocks else 0

    def append(self, boot: int, t: float, state: np.ndarray) -> None:
        """One row: reboot counter, simulated time t [s], true state (12,)."""
        if not self._blocks or self._n == BLOCK_ROWS:
            self._blocks.append(np.empty((BLOCK_ROWS, 14)))
            self._n = 0
        row = self._blocks[-1][self._n]
        row[0] = boot
        row[1] = t
        row[2:] = state
        self._n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        if not self._blocks:
            data = np.empty((0, 14))
        else:
            data = np.concatenate(self._blocks[:-1] + [self._blocks[-1][: self._n]])
        t = data[:, 1]
        ms = np.floor(t * 1000.0 + 1e-9).astype(np.int64) if len(t) else np.empty(0, np.int64)
        return {
            "boot": data[:, 0].astype(np.int64),
            "time_boot_ms": ms,
            "t": t.copy(),
            "state": data[:, 2:].copy(),
        }

    def write(self) -> None:
        """Write the .npz (atomically: a temporary file in the same directory, then renamed)."""
        tmp = self.path.with_name(self.path.name + ".tmp.npz")
        with open(tmp, "wb") as f:
            np.savez(f, **self.arrays())
        os.replace(tmp, self.path)
