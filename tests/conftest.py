"""Shared fixtures: a factory that starts ``sim-vehicle`` processes and always stops them."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from vehicle_proc import Link, start_vehicle, stop_vehicle  # noqa: E402


@pytest.fixture
def vehicle():
    """``vehicle(*args, signing_key=None) -> (proc, link)``; every process and link is cleaned up.

    ``vehicle.stop(proc)`` ends a process early and returns its stdout (with the exit counters).
    """
    started: list = []

    class Factory:
        def __call__(self, *args: str, signing_key: bytes | None = None, ready: bool = True):
            proc, port = start_vehicle(*args)
            link = Link(port, signing_key=signing_key)
            started.append((proc, link))
            if ready:
                link.wait_ready()
            return proc, link

        @staticmethod
        def stop(proc) -> str:
            return stop_vehicle(proc)

    yield Factory()
    for proc, link in started:
        stop_vehicle(proc)
        link.close()
