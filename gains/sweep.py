"""Executor plumbing of ``quadlink compare``: one run per (scenario, variant, seed), in parallel.

:func:`run_one` flies one :class:`RunSpec` — in-process (the vehicle's physics in the worker,
``quadlink.loop.run`` with an in-process plant port) or over MAVLink (a ``sim-vehicle --lockstep``
child per run, flown by ``quadlink.demo.demo``, the same code path as ``quadlink demo``) — and
returns a small, picklable :class:`RunResult`: the metrics on the **true** vehicle state (the
measured-state ones beside them), the outcome, and (when asked) the traces the figures need.

Only outcome-checked flights are data.  A run is *failed* (listed, never averaged in) when the
vehicle crashed or the flight did not complete (the port's or the MAVLink flight's outcome), when
it left the flight envelope (:func:`divergence`), ended early, or gave a non-finite metric.

:func:`run_sweep` maps :func:`run_one` over any ``concurrent.futures.Executor``:
:func:`make_executor` gives a ``ProcessPoolExecutor`` (``--jobs``) or a Dask cluster's executor
(``--dask ADDRESS``, ``distributed.Client(address).get_executor()``); progress is a tqdm bar.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import math
import multiprocessing as mp
import os
import pickle
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gains.compare_variants import Variant, build, variant_params, weights_key
from gains.scenarios import SCENARIOS, Scenario, write_vehicle_file

log = logging.getLogger(__name__)

#: A run has diverged when the position error leaves this sphere [m] ...
DIVERGE_POS_ERR = 10.0
#: ... or roll or pitch exceed this [rad] (80°), or anything is non-finite.
DIVERGE_TILT = math.radians(80.0)
#: State columns (thesis order) and reference columns kept in the traces: x, y, z, ψ.
_STATE_COLS = [0, 2, 4, 10]
_REF_COLS = [0, 1, 2, 9]
#: Traces are kept at most at this rate [Hz] (figures of a 1e-4 s run need no 10 kHz trace).
TRACE_RATE = 250.0
#: How long to wait for a Dask scheduler to answer.
DASK_CONNECT_TIMEOUT = "5s"
#: Metric tuple orders.
AXIS_METRICS: tuple[str, ...] = ("IAE", "ITAE", "RMSE")
INPUT_METRICS: tuple[str, ...] = ("int_U2", "int_absU", "chattering")


@dataclass(frozen=True)
class RunSpec:
    """One flight of a suite.

    scenario: name in :data:`gains.scenarios.SCENARIOS`; variant: the controller configuration
    (:class:`gains.compare_variants.Variant`); seed; duration [s] of the thesis trajectory; rate
    [Hz] control rate (period 1/rate, a whole multiple of the 1e-4 s physics step); mavlink: fly
    over MAVLink instead of in-process; traces: return the per-step traces for the figures.
    """

    scenario: str
    variant: Variant
    seed: int
    duration: float
    rate: float = 250.0
    mavlink: bool = False
    traces: bool = False


@dataclass
class RunResult:
    """Outcome of one :class:`RunSpec`.

    ok: an outcome-checked, complete flight (its numbers are data); reason: why not (one line);
    fail_time [s] flight time of the failure; source: "truth" (the true vehicle state) or
    "measured" (a MAVLink flight without a truth log); axes: {axis: (IAE, ITAE, RMSE)} on that
    state; measured: the same on the state the controller saw (secondary); inputs: {U: (∫U² dt,
    ∫|U| dt, Σ|ΔU|)}; saturated_fraction; dist_peak (6,): max |Δ_i| of the vehicle's disturbance
    accelerations (x, y, z [m/s²], φ, θ, ψ [rad/s²]; NaN over MAVLink); outcome: the flight's
    {"status", "cause"}; wall_s: wall time of the run; traces: {name: float32 array} or None.
    """

    spec: RunSpec
    ok: bool
    reason: str = ""
    fail_time: float = float("nan")
    source: str = "truth"
    axes: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    measured: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    inputs: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    saturated_fraction: float = float("nan")
    dist_peak: tuple[float, ...] = (float("nan"),) * 6
    outcome: dict[str, str] = field(default_factory=dict)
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
    """(reason, flight time [s]) of the first sample where ``rec`` left the flight envelope, or None.
    Judged on the true state when the record has one (a non-finite true state is a divergence)."""
    st = rec.truth if bool(np.isfinite(rec.truth).any()) else rec.state
    ref, u, t = rec.ref, rec.u, rec.t
    u_ok = np.all(np.isfinite(u), axis=1) | np.all(np.isnan(u), axis=1)  # NaN row: no actuator output
    bad = ~(np.all(np.isfinite(st), axis=1) & u_ok)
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


def _traces(rec: Any, rate: float) -> dict[str, np.ndarray]:
    """Per-step traces for the figures (true state when recorded), decimated to TRACE_RATE."""
    step = max(1, int(round(rate / TRACE_RATE)))
    st = rec.truth if rec.has_truth() else rec.state
    gains = rec.diag("gains") if "gains" in rec.diagnostics else np.full((len(rec), 6), np.nan)
    return {
        "t": rec.t[::step].astype(np.float32),
        "pos": st[::step, _STATE_COLS].astype(np.float32),
        "ref": rec.ref[::step, _REF_COLS].astype(np.float32),
        "u": rec.u[::step].astype(np.float32),
        "gains": gains[::step].astype(np.float32),
    }


# ----------------------------------------------------------------------------- in-process


class _Watch:
    """Step hook of an in-process run: the peak |Δ_i| of the vehicle's disturbance at each step."""

    def __init__(self, vehicle: Any) -> None:
        self.vehicle = vehicle
        self.peak = np.zeros(6)

    def __call__(self, tau: float, obs: Any, ref: Any, out: Any) -> None:
        d = self.vehicle.disturbance_now()  # a copy: made absolute in place
        np.maximum(self.peak, np.abs(d, out=d), out=self.peak)


def make_port(vehicle: Any, period: float, sensor_noise: float, seed: int) -> Any:
    """The vehicle's in-process port (actuator output; crash and outcome information)."""
    from sim_vehicle.inprocess import InProcessPort

    return InProcessPort(vehicle, period, output="actuator", sensor_noise=sensor_noise, seed=seed)


def fly_inprocess(
    spec: RunSpec, sc: Scenario, reference: str = "thesis", wrap: Callable[[str, Any], Any] | None = None
) -> tuple[Any, dict[str, str], np.ndarray]:
    """Fly ``spec`` in-process on scenario ``sc`` along ``reference``: (record with the true state,
    outcome {"status", "cause"}, peak |Δ_i| of the vehicle's disturbance per channel).

    ``wrap(role, obj)``, when given, returns what the run uses in place of each of its parts (role
    "reference", "controller", "port", "record" or "hook"): the benchmark's timing proxies
    (:func:`gains.bench.timed_run`)."""
    from quadlink.loop import run
    from quadlink.record import FlightRecord, capacity_for
    from quadlink.reference import make_reference
    from sim_vehicle.dynamics import Vehicle

    ctrl = build(spec.variant, spec.rate)
    vehicle = Vehicle(sc.vehicle_params(), sc.sim_config(spec.seed))
    port = make_port(vehicle, 1.0 / spec.rate, sc.sensor_noise, spec.seed)
    watch = _Watch(vehicle)
    meta = {
        "controller": spec.variant.controller,
        "variant": spec.variant.id,
        "scenario": spec.scenario,
        "seed": spec.seed,
        "control_period": 1.0 / spec.rate,
        "hover_thrust": ctrl.model.hover_thrust if hasattr(ctrl, "model") else 1.1 * 9.81,
        "mode": "in-process",
    }
    record = FlightRecord(meta, capacity_for(spec.duration, 1.0 / spec.rate))
    parts: dict[str, Any] = {
        "reference": make_reference(reference), "controller": ctrl, "port": port, "record": record,
        "hook": watch,
    }  # fmt: skip
    if wrap is not None:
        parts = {role: wrap(role, obj) for role, obj in parts.items()}
    run(parts["controller"], parts["reference"], parts["port"], spec.duration, parts["record"], parts["hook"])
    return record, port.outcome(), watch.peak


# ----------------------------------------------------------------------------- MAVLink


def demo_args(
    controller: str,
    duration: float,
    rate: float,
    preset: str,
    log: str,
    vehicle_args: list[str],
    params_file: str | None = None,
) -> Any:
    """``quadlink demo`` options (parsed by quadlink's own CLI parser, so every default is its own):
    the thesis trajectory, actuator output, Table 4.1 nominal model, quiet; the controller's
    parameters from ``preset`` or, when given, ``params_file`` (``--params``)."""
    from quadlink.cli import build_parser

    chosen = ["--params", params_file] if params_file else ["--preset", preset]
    argv = [
        "demo",
        "--traj",
        "thesis",
        "--duration",
        repr(float(duration)),
        "--rate",
        repr(float(rate)),
        *chosen,
        "--quiet",
        "--log",
        log,
    ] + [f"--vehicle-arg={a}" for a in vehicle_args]
    args = build_parser().parse_args(argv)
    args.ctrl = controller  # after parsing: the CLI's --ctrl choices do not list every registered controller
    return args


def is_plain(v: Variant) -> bool:
    """A variant that is just a preset (``quadlink demo --preset`` flies it as it is)."""
    return v == Variant(v.family, v.controller, preset=v.preset, k_max=v.k_max, tag=v.tag)


def attach_truth(rec: Any, truth_log: Path) -> bool:
    """Fill ``rec.truth`` from a ``sim-vehicle --truth-log`` file: each record step (flight time
    τ, vehicle time τ + meta ``t0``, which over MAVLink is the telemetry's ``time_boot_ms``) gets the
    true state the log holds for that millisecond (the last row with it, of the last boot).  False,
    with the truth left NaN, when the file is missing, unreadable or lacks a row for some step."""
    try:
        with np.load(truth_log, allow_pickle=False) as z:
            ms = np.asarray(z["time_boot_ms"], dtype=np.int64)
            st = np.asarray(z["state"], dtype=float)
            boot = np.asarray(z["boot"], dtype=np.int64) if "boot" in z.files else np.zeros(len(ms), np.int64)
    except (OSError, KeyError, ValueError) as exc:
        log.warning("truth log %s unusable: %s", truth_log, exc)
        return False
    if len(ms) == 0 or len(rec) == 0 or st.shape != (len(ms), 12):
        return False
    last = boot == boot[-1]
    ms, st = ms[last], st[last]
    want = np.round((rec.t + float(rec.meta.get("t0", 0.0))) * 1000.0).astype(np.int64)
    idx = np.searchsorted(ms, want, side="right") - 1
    if np.any(idx < 0) or np.any(ms[np.clip(idx, 0, None)] != want):
        log.warning("truth log %s has no row for some observation times", truth_log)
        return False
    rec.truth[:] = st[idx]
    return True


def _fly_mavlink(spec: RunSpec, sc: Scenario) -> tuple[Any, dict[str, str], np.ndarray]:
    """``quadlink demo``'s path: a lockstep vehicle child on a free port, flown with quadlink.fly,
    scored on the vehicle's truth log when sim-vehicle writes one."""
    from quadlink.demo import demo

    v = spec.variant
    with tempfile.TemporaryDirectory(prefix="quadlink-compare-") as tmp:
        params_file = None
        if not is_plain(v):
            params_file = str(Path(tmp) / "params.toml")
            Path(params_file).write_text(variant_params(v, spec.rate).to_toml())
        vfile = write_vehicle_file(sc, spec.seed, Path(tmp) / "vehicle.toml")
        truth_log = Path(tmp) / "truth.npz"
        vargs = [f"--vehicle={vfile}", "--quiet", f"--truth-log={truth_log}"]
        args = demo_args(
            v.controller, spec.duration, spec.rate, v.preset, str(Path(tmp) / "log"), vargs, params_file
        )
        result = demo(args, out=io.StringIO())
        rec = result.record
        if rec is None or len(rec) == 0:
            raise RuntimeError(f"MAVLink flight failed: {result.message}")
        attach_truth(rec, truth_log)
    outcome = rec.meta.get("outcome") if isinstance(rec.meta.get("outcome"), dict) else None
    if outcome is None:
        outcome = {"status": "complete" if result.exit_code == 0 else "failed", "cause": result.message}
    if result.exit_code != 0 and outcome.get("status") == "complete":
        outcome = {"status": "failed", "cause": result.message}
    return (
        rec,
        {"status": str(outcome.get("status")), "cause": str(outcome.get("cause", ""))},
        np.full(6, np.nan),
    )


# ----------------------------------------------------------------------------- one run


def _metric_tuples(
    m: Any,
) -> tuple[dict[str, tuple[float, float, float]], dict[str, tuple[float, float, float]]]:
    axes = {a: (v.iae, v.itae, v.rmse) for a, v in m.axes.items()}
    inputs = {k: (v.energy, v.effort, v.chattering) for k, v in m.inputs.items()}
    return axes, inputs


def run_one(spec: RunSpec) -> RunResult:
    """Fly ``spec`` and evaluate it; never raises for a failing flight (it is a failed result)."""
    _limit_threads()
    from quadlink.metrics import compute_metrics

    t0 = time.perf_counter()
    sc = SCENARIOS[spec.scenario]
    try:
        rec, outcome, peak = _fly_mavlink(spec, sc) if spec.mavlink else fly_inprocess(spec, sc)
    except Exception as exc:  # a diverging plant can raise anywhere; the run is failed, not the sweep
        text = str(exc).strip().splitlines()
        reason = f"{type(exc).__name__}: {text[0] if text else ''}"
        return RunResult(
            spec, False, reason, outcome={"status": "error", "cause": reason}, wall_s=time.perf_counter() - t0
        )
    res = RunResult(spec, True, outcome=outcome, dist_peak=tuple(float(x) for x in peak))
    if outcome.get("status") != "complete":
        res.ok, res.reason = False, f"{outcome.get('status')}: {outcome.get('cause', '')}".rstrip(": ")
    if len(rec) < 2 or rec.t[-1] < spec.duration - 2.0 / spec.rate - 1e-9:
        res.ok = False
        res.reason = res.reason or f"record ends at {rec.t[-1] if len(rec) else 0:.2f} s"
        res.fail_time = float(rec.t[-1]) if len(rec) else 0.0
    div = divergence(rec) if len(rec) else None
    if div is not None and res.ok:
        res.ok, res.reason, res.fail_time = False, div[0], div[1]
    if len(rec):
        res.source = "truth" if rec.has_truth() else "measured"
        m = compute_metrics(rec, source=res.source)
        res.axes, res.inputs = _metric_tuples(m)
        res.measured = _metric_tuples(compute_metrics(rec, source="measured"))[0]
        res.saturated_fraction = m.saturated_fraction
        finite = [x for v in (*res.axes.values(), *res.inputs.values()) for x in v]
        if res.ok and not all(math.isfinite(x) for x in finite):
            res.ok, res.reason = False, "non-finite metric"
        if spec.traces:
            res.traces = _traces(rec, spec.rate)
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


def progress_bar(total: int, quiet: bool = False, desc: str = "runs") -> Any:
    """A tqdm bar on stderr (disabled when ``quiet`` or tqdm is not installed)."""
    try:
        from tqdm import tqdm
    except ModuleNotFoundError:
        tqdm = None
    if tqdm is None or quiet:
        return contextlib.nullcontext(_NoBar())
    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr, mininterval=1.0, dynamic_ncols=True)


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def refresh(self) -> None:
        pass

    def set_postfix_str(self, s: str) -> None:
        pass


class RunCache:
    """Finished runs of a sweep kept on disk, one file per :class:`RunSpec`, so that an interrupted
    or split sweep loses nothing: ``quadlink compare --resume`` flies only the specs not in it.

    ``directory`` (``--out DIR``/runs) holds ``<sha256 of the spec>.pkl`` files — the spec, its
    :class:`RunResult`, the commit that flew it (``+dirty`` with uncommitted changes), the host CPU
    (numba compiles for it: results are bit-identical per CPU, not across CPUs) and the SHA-256 of
    the network file its controller flies (none for a law without a network) — written atomically
    (temporary file, then rename) as each run finishes, and a ``.gitignore`` so the cache is never
    committed with the results.  An entry whose network file differs from the one in ``weights``
    (retrained, another ``QUADLINK_WEIGHTS_DIR``) or is not recorded (an older cache) is not
    reused; the runs of the laws without a network are, so a sweep resumed after retraining flies
    only the network controllers again.  A run that raised (``outcome.status == "error"``: a port
    in use, a worker's exception) and a worker that died are not kept, so a resumed sweep flies
    them again; a crashed or diverged flight is a result and is kept.  The files are pickles:
    resume only from a directory you wrote.
    """

    SUFFIX = ".pkl"

    def __init__(
        self,
        directory: str | Path,
        commit: str | None = None,
        weights: dict[str, str] | None = None,
        cpu: str | None = None,
    ) -> None:
        self.dir = Path(directory)
        self.commit = commit
        self.cpu = cpu
        self.weights = dict(weights or {})
        self._keys: dict[Variant, str | None] = {}
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / ".gitignore").write_text("*\n")

    @staticmethod
    def key(spec: RunSpec) -> str:
        return hashlib.sha256(repr(spec).encode()).hexdigest()[:32]

    def _weights_of(self, spec: RunSpec) -> dict[str, str]:
        """{file: SHA} of the network ``spec`` flies, out of ``weights`` (empty without one)."""
        if spec.variant not in self._keys:
            self._keys[spec.variant] = weights_key(spec.variant)
        key = self._keys[spec.variant]
        return {key: self.weights[key]} if key in self.weights else {}

    def load(self, spec: RunSpec) -> tuple[RunResult, str | None, str | None] | None:
        """(result, commit that flew it, its host CPU) of ``spec``, or None (absent, unreadable,
        another spec, or flown with another version of its network file)."""
        try:
            with open(self.dir / (self.key(spec) + self.SUFFIX), "rb") as fh:
                entry = pickle.load(fh)
        except FileNotFoundError:
            return None
        except Exception as exc:  # any unreadable entry (truncated, other Python, other code) is a miss
            log.warning("run cache: %s unreadable (%s): flown again", spec, type(exc).__name__)
            return None
        if (
            not isinstance(entry, dict)
            or entry.get("spec") != spec
            or not isinstance(entry.get("result"), RunResult)
        ):
            return None
        flown = entry.get("weights") or {}
        if any(flown.get(k) != v for k, v in self._weights_of(spec).items()):  # unrecorded: not trusted
            return None
        return entry["result"], entry.get("commit"), entry.get("cpu")

    def store(self, result: RunResult) -> None:
        """Keep ``result`` (not one that raised); OSError when the directory cannot be written."""
        if result.outcome.get("status") == "error":
            return
        path = self.dir / (self.key(result.spec) + self.SUFFIX)
        tmp = path.with_suffix(".tmp")
        entry = {
            "spec": result.spec,
            "result": result,
            "commit": self.commit,
            "cpu": self.cpu,
            "weights": self._weights_of(result.spec),
        }
        with open(tmp, "wb") as fh:
            pickle.dump(entry, fh, protocol=4)
        os.replace(tmp, path)


def kept_runs(directory: str | Path) -> list[Path]:
    """The run files a :class:`RunCache` keeps in ``directory`` (none when it does not exist)."""
    d = Path(directory)
    return sorted(d.glob("*" + RunCache.SUFFIX)) if d.is_dir() else []


def run_sweep(
    specs: list[RunSpec],
    executor: Executor,
    quiet: bool = False,
    fn: Callable[[RunSpec], RunResult] = run_one,
    cache: RunCache | None = None,
    done: dict[int, RunResult] | None = None,
) -> list[RunResult]:
    """Submit every spec to ``executor`` and collect the results (in the order of ``specs``).

    done: results already known by index (a resumed sweep: not flown again); cache: where each
    finished result is stored as it arrives."""
    known = dict(done or {})
    futures: dict[Future[RunResult], int] = {
        executor.submit(fn, s): i for i, s in enumerate(specs) if i not in known
    }
    results: list[RunResult | None] = [known.get(i) for i in range(len(specs))]
    failed = sum(not r.ok for r in known.values())
    with progress_bar(len(specs), quiet) as bar:
        if known:  # a resumed sweep starts at what it kept
            bar.update(len(known))
            bar.refresh()
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                r = fut.result()
            except Exception as exc:  # a worker that died (killed, out of memory) fails its run only
                r = RunResult(specs[i], False, f"worker error: {type(exc).__name__}: {exc}")
            else:
                if cache is not None:
                    try:
                        cache.store(r)
                    except OSError as exc:  # a full disk must not cost the results in memory
                        log.warning("run cache %s not writable (%s): runs are no longer kept", cache.dir, exc)
                        cache = None
            results[i] = r
            failed += not r.ok
            bar.update(1)
            if failed:
                bar.set_postfix_str(f"{failed} failed")
    return [r for r in results if r is not None]
