"""Seeded link impairment: datagram loss, one-way latency and jitter, for one direction of a link.

Every datagram offered to :meth:`LinkImpairment.submit` is dropped with probability ``loss`` or
released ``latency + U(-jitter, +jitter)`` seconds (clipped at 0) later, wall clock.  With jitter,
datagrams may be reordered, as on a real network.  With ``loss == latency == jitter == 0`` it is a
pass-through that draws no random numbers.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class ImpairmentConfig:
    """loss: fraction of datagrams dropped [0, 1); latency_ms, jitter_ms: one-way delay, spread [ms]."""

    loss: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0

    @property
    def active(self) -> bool:
        return self.loss > 0.0 or self.latency_ms > 0.0 or self.jitter_ms > 0.0


class LinkImpairment:
    """A delay line with random drops for datagrams of one direction (wall-clock seconds)."""

    def __init__(self, config: ImpairmentConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._heap: list[tuple[float, int, Any]] = []
        self._seq = 0
        self.dropped = 0

    def submit(self, now: float, item: Any) -> list[Any]:
        """Offer ``item`` at wall time ``now``; returns the items released immediately (0 or 1)."""
        cfg = self.config
        if not cfg.active:
            return [item]
        if cfg.loss > 0.0 and self._rng.random() < cfg.loss:
            self.dropped += 1
            return []
        delay = cfg.latency_ms * 1e-3
        if cfg.jitter_ms > 0.0:
            delay += self._rng.uniform(-cfg.jitter_ms, cfg.jitter_ms) * 1e-3
        if delay <= 0.0:
            return [item]
        heapq.heappush(self._heap, (now + delay, self._seq, item))
        self._seq += 1
        return []

    def release(self, now: float) -> list[Any]:
        """Items whose delay has elapsed by wall time ``now``, in release order."""
        out = []
        while self._heap and self._heap[0][0] <= now:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def next_release(self) -> float | None:
        """Wall time of the next pending release, or None."""
        return self._heap[0][0] if self._heap else None
