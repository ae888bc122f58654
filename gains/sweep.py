"""Executor plumbing of ``quadlink compare``: one run per (scenario, controller, seed), in parallel.

:func:`run_one` flies one :class:`RunSpec` — in-process (``gains.inprocess.simulate``) or over
MAVLink (a ``python -m sim_vehicle --lockstep`` child per run, flown by ``quadlink.demo.demo``,
the same code path as ``quadlink demo``) — and returns a small, picklable :class:`RunResult`:
the metrics of ``quadlink.metrics``, whether the run diverged, and (when asked) the traces the
figures need.  :func:`run_sweep` maps it over any ``concurrent.futures.Executor``:
:func:`make_executor` gives a ``ProcessPoolExecutor`` (``--jobs``) or a Dask cluster's executor
(``--dask ADDRESS``, ``distributed.Client(address).get_executor()``).
"""

from __future__ import annotations

import contextlib
import io
import math
import multiprocessing as mp
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from gains.scenarios import SCENARIOS, Scenario, write_vehicle_file

#: A run has diverged when the position error leaves this sphere [m] ...
DIVERGE_POS_ERR = 10.0
#: ... or roll or pitch exceed this [rad] (80°), or anything is non-finite.
DIVERGE_TILT = math.radians(80.0)
#: State columns (thesis order) and reference columns kept in the traces: x, y, z, ψ.
_STATE_COLS = [0, 2, 4, 10]
_REF_COLS = [0, 1, 2, 9]
#: How long to wait for a Dask scheduler to answer.
DASK_CONNECT_TIMEOUT = "5s"


@dataclass(frozen=True)
class RunSpec:
    """One flight of the sweep.

    scenario: name in :data:`gains.scenarios.SCENARIOS`; controller: ``make_controller`` name;
    seed; duration [s] of the thesis trajectory; preset "digital" | "thesis"; rate [Hz] control
    rate (period 1/rate, a whole multiple of the 1e-4 s physics step); mavlink: fly over MAVLink
    instead of in-process; traces: return the per-step traces for the figures.
    """

    scenario: str
    controller: str
    seed: int
    duration: float
    preset: str = "digital"
    rate: float = 250.0
    mavlink: bool = False
    traces: bool = False


@dataclass
class RunResult:
    """Outcome of one :class:`RunSpec`.

    ok: finished without diverging; reason: why not (one line); fail_time [s] flight time of
    the divergence; axes: {axis: (IAE, ITAE, RMSE)}; inputs: {U: (∫U² dt, ∫|U| dt, Σ|ΔU|)};
    saturated_fraction; dist_peak (6,): max |Δ_i| of the vehicle's disturbance accelerations
    (x, y, z [m/s²], φ, θ, ψ [rad/s²]; NaN over MAVLink, where the vehicle's internals are not
    visible); wall_s: wall time of the run; traces: {name: float32 array} or None.
    """

    spec: RunSpec
    ok: bool
    reason: str = ""
    fail_time: float = float("nan")
    axes: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    inputs: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    saturated_fraction: float = float("nan")
    dist_peak: tuple[float, ...] = (float("nan"),) * 6
    wall_s: float = 0.0
    traces: dict[str, np.ndarray] | None = None


def _limit_threads() -> None:
    """One thread per worker: the machine's cores are the pool's, not each worker's."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    torch = sys.modules.get("torch")  # flight code never imports torch; set it only if someone did
    if torch is not None:
        torch.set_num_threads(1)


def divergence(rec: Any) -> tuple[str, float] | None:
    """(reason, flight time [s]) of the first sample where ``rec`` left the flight envelope, or None."""
    st, ref, u, t = rec.state, rec.ref, rec.u, rec.t
    bad = ~(np.all(np.isfinite(st), axis=1) & np.all(np.isfinite(u), axis=1))
    pos_err = np.linalg.norm(st[:, [0, 2, 4]] - ref[:, 0:3], axis=1)
    tilt = np.maximum(np.abs(st[:, 6]), np.abs(st[:, 8]))
    checks = (
        (bad, "non-finite state or input"),
        (~bad & (pos_err > DIVERGE_POS_ERR), f"position error above {DIVERGE_POS_ERR:g} m"),
        (~bad & (tilt > DIVERGE_TILT), f"roll or pitch above {math.degrees(DIVERGE_TILT):.0f}°"),
    )
    first: tuple[str, float] | None = None
    for mask, why in checks:
        idx = np.flatnonzero(mask)
        if idx.size and (first is None or t[idx[0]] < first[1]):
            first = (why, float(t[idx[0]]))
    return first


def _traces(rec: Any) -> dict[str, np.ndarray]:
    return {
        "t": rec.t.astype(np.float32),
        "pos": rec.state[:, _STATE_COLS].astype(np.float32),
        "ref": rec.ref[:, _REF_COLS].astype(np.float32),
        "u": rec.u.astype(np.float32),
        # NaN for controllers without modulation gains (stsmc reports |w|; se3 and plug-ins none)
        "gains": rec.diagnostics.get("gains", np.full((len(rec), 6), np.nan)).astype(np.float32),
    }


def _fly_inprocess(spec: RunSpec, sc: Scenario) -> Any:
    from gains.inprocess import simulate

    return simulate(
        spec.controller,
        "thesis",
        vehicle_params=sc.vehicle_params(),
        sim_config=sc.sim_config(spec.seed),
        control_period=1.0 / spec.rate,
        duration=spec.duration,
        preset=spec.preset,
        sensor_noise=sc.sensor_noise,
        seed=spec.seed,
    )


def demo_args(
    controller: str, duration: float, rate: float, preset: str, log: str, vehicle_args: list[str]
) -> Any:
    """``quadlink demo`` options (parsed by quadlink's own CLI parser, so every default is its own):
    the thesis trajectory, actuator output, Table 4.1 nominal model, quiet."""
    from quadlink.cli import build_parser

    argv = [
        "demo",
        "--traj",
        "thesis",
        "--duration",
        repr(float(duration)),
        "--rate",
        repr(float(rate)),
        "--preset",
        preset,
        "--quiet",
        "--log",
        log,
    ] + [f"--vehicle-arg={a}" for a in vehicle_args]
    args = build_parser().parse_args(argv)
    args.ctrl = controller  # after parsing: the CLI's --ctrl choices do not list every registered controller
    return args


def _fly_mavlink(spec: RunSpec, sc: Scenario) -> Any:
    """``quadlink demo``'s path: a lockstep vehicle child on a free port, flown with quadlink.fly."""
    from quadlink.demo import demo

    with tempfile.TemporaryDirectory(prefix="quadlink-compare-") as tmp:
        vfile = write_vehicle_file(sc, spec.seed, Path(tmp) / "vehicle.toml")
        args = demo_args(
            spec.controller,
            spec.duration,
            spec.rate,
            spec.preset,
            str(Path(tmp) / "log"),
            [f"--vehicle={vfile}", "--quiet"],
        )
        result = demo(args, out=io.StringIO())
    if result.exit_code != 0 and (result.record is None or len(result.record) == 0):
        raise RuntimeError(f"MAVLink flight failed: {result.message}")
    if result.exit_code != 0:
        raise _PartialFlightError(result.message, result.record)
    return result.record


class _PartialFlightError(RuntimeError):
    def __init__(self, message: str, record: Any) -> None:
        super().__init__(message)
        self.record = record


def run_one(spec: RunSpec) -> RunResult:
    """Fly ``spec`` and evaluate it; never raises for a failing flight (it is a failed result)."""
    _limit_threads()
    from quadlink.metrics import compute_metrics

    t0 = time.perf_counter()
    sc = SCENARIOS[spec.scenario]
    try:
        rec = _fly_mavlink(spec, sc) if spec.mavlink else _fly_inprocess(spec, sc)
    except _PartialFlightError as exc:
        t_end = float(exc.record.t[-1]) if len(exc.record) else 0.0
        return RunResult(spec, False, f"flight aborted: {exc}", t_end, wall_s=time.perf_counter() - t0)
    except Exception as exc:  # a diverging plant can raise anywhere; the run is failed, not the sweep
        text = str(exc).strip().splitlines()
        reason = f"{type(exc).__name__}: {text[0] if text else ''}"
        return RunResult(spec, False, reason, wall_s=time.perf_counter() - t0)
    res = RunResult(spec, True)
    if len(rec) < 2 or rec.t[-1] < spec.duration - 2.0 / spec.rate - 1e-9:
        res.ok, res.reason = False, f"record ends at {rec.t[-1] if len(rec) else 0:.2f} s"
    div = divergence(rec)
    if div is not None:
        res.ok, res.reason, res.fail_time = False, div[0], div[1]
    if len(rec):
        m = compute_metrics(rec)
        res.axes = {a: (v.iae, v.itae, v.rmse) for a, v in m.axes.items()}
        res.inputs = {k: (v.energy, v.effort, v.chattering) for k, v in m.inputs.items()}
        res.saturated_fraction = m.saturated_fraction
        finite = [x for v in (*res.axes.values(), *res.inputs.values()) for x in v]
        if res.ok and not all(math.isfinite(x) for x in finite):
            res.ok, res.reason = False, "non-finite metric"
    dist = rec.extra.get("disturbance") if hasattr(rec, "extra") else None
    if dist is not None and len(dist):
        res.dist_peak = tuple(float(x) for x in np.nanmax(np.abs(dist), axis=0))
    if spec.traces and len(rec):
        res.traces = _traces(rec)
    res.wall_s = time.perf_counter() - t0
    return res


# --------------------------------------------------------------------------- executors


@contextlib.contextmanager
def make_executor(jobs: int = 2, dask_address: str | None = None) -> Iterator[Executor]:
    """A ``concurrent.futures`` executor for the sweep.

    ``dask_address`` (e.g. ``tcp://10.0.0.5:8786``): an existing Dask cluster, through
    ``distributed.Client(address).get_executor()`` (needs ``pip install '.[dask]'``); otherwise a
    ``ProcessPoolExecutor`` of ``jobs`` worker processes (spawned, one thread each).
    """
    if dask_address:
        try:
            from distributed import Client
        except ModuleNotFoundError:
            raise RuntimeError("--dask needs the dask extra: pip install -e '.[dask]'") from None
        try:
            client = Client(dask_address, timeout=DASK_CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise RuntimeError(f"cannot connect to the Dask scheduler at {dask_address}: {exc}") from None
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
        return
    with ProcessPoolExecutor(
        max_workers=max(1, int(jobs)), mp_context=mp.get_context("spawn"), initializer=_limit_threads
    ) as pool:
        try:
            yield pool
        except BaseException:  # Ctrl-C or an error: drop the queued runs, wait only for the running ones
            pool.shutdown(wait=False, cancel_futures=True)
            raise


class ProgressBar:
    """``[#####-----] 12/60 runs  1:02 elapsed  ~2:10 left`` on stderr: redrawn in place on a
    terminal, one line per 10 % otherwise, nothing when ``quiet``."""

    def __init__(self, total: int, out: TextIO | None = None, quiet: bool = False, width: int = 30) -> None:
        self.total = max(1, total)
        self.out = out if out is not None else sys.stderr
        self.quiet = quiet
        self.width = width
        self.done = 0
        self.failed = 0
        self.t0 = time.monotonic()
        self.tty = bool(getattr(self.out, "isatty", lambda: False)())
        self._next_pct = 10

    @staticmethod
    def _clock(s: float) -> str:
        s = int(round(s))
        return f"{s // 60}:{s % 60:02d}"

    def advance(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        if self.quiet:
            return
        pct = 100 * self.done // self.total
        if not self.tty and pct < self._next_pct and self.done < self.total:
            return
        self._next_pct = pct // 10 * 10 + 10
        el = time.monotonic() - self.t0
        left = el / self.done * (self.total - self.done)
        n = self.width * self.done // self.total
        bar = "#" * n + "-" * (self.width - n)
        fail = f"  {self.failed} failed" if self.failed else ""
        times = f"{self._clock(el)} elapsed  ~{self._clock(left)} left"
        line = f"[{bar}] {self.done}/{self.total} runs  {times}{fail}"
        self.out.write(("\r" + line) if self.tty else (line + "\n"))
        if self.tty and self.done == self.total:
            self.out.write("\n")
        self.out.flush()


def run_sweep(
    specs: list[RunSpec],
    executor: Executor,
    progress: ProgressBar | None = None,
    fn: Callable[[RunSpec], RunResult] = run_one,
) -> list[RunResult]:
    """Submit every spec to ``executor`` and collect the results (in the order of ``specs``)."""
    futures: dict[Future[RunResult], int] = {executor.submit(fn, s): i for i, s in enumerate(specs)}
    results: list[RunResult | None] = [None] * len(specs)
    for fut in as_completed(futures):
        i = futures[fut]
        try:
            r = fut.result()
        except Exception as exc:  # a worker that died (killed, out of memory) fails its run only
            r = RunResult(specs[i], False, f"worker error: {type(exc).__name__}: {exc}")
        results[i] = r
        if progress is not None:
            progress.advance(failed=not r.ok)
    return [r for r in results if r is not None]
