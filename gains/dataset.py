"""Training data for the network gains: (e, ė) → k per channel, from closed-loop ASMC flights.

Two weight sets (:data:`SETS`), each from its own ASMC and flight conditions:

* ``digital``: a schedule of in-process ASMC flights (``gains.inprocess.simulate``) with the
  ``digital`` preset and its adapting law "tracking", 250 Hz, over varied trajectories,
  disturbance scales, wind and seeds;
* ``thesis``: Table 4.3's ASMC (law Eq. 4.71/4.79 as printed, ``thesis`` preset) flown in the
  thesis suite's conditions (``gains.scenarios.THESIS_SUITE_SCENARIO``: ideal actuators, lumped
  disturbance × 0.15, seeded) on the thesis trajectory, control every 1e-4 s (the thesis's step;
  1 000 000 samples are what one 100 s flight gives there, as in the thesis), no controller input
  clamp where this quadlink offers the option.

Each control step of each flight gives one sample per channel: inputs (e, ė), target k (the
adaptive law's output that step).  Source ``synthetic`` (tests and offline development only): a
seeded random error process with a leakage law applied to it — same shapes, no simulator.

Samples of all flights are pooled, ``samples`` of them drawn per channel without replacement
(seeded) and split 70/15/15 at random into train/validation/test (as MATLAB ``dividerand``,
which the thesis used; consecutive samples of one flight are correlated, so validation and test
errors measure interpolation within the flown region, not generalisation to new flights).
Saved with its metadata (seed, flight schedule, config) to one ``.npz``.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gains.fit import ChannelData
from quadlink.control.networks import CHANNELS

log = logging.getLogger(__name__)

SPLIT = (0.70, 0.15, 0.15)
TRAJECTORIES = ("thesis", "circle", "figure8", "hover", "step")


@dataclass(frozen=True)
class FlightSpec:
    """One in-process flight: trajectory name and parameter overrides (pairs), duration [s] (None =
    the reference's own), lumped disturbance profile and scale, mean wind [m/s] (with moderate
    turbulence and gusts when > 0), telemetry-noise scale, seed (vehicle and sensors); scenario: a
    ``gains.scenarios`` name whose vehicle and settings replace disturbance ... sensor_noise."""

    traj: str
    traj_kw: tuple[tuple[str, float], ...]
    duration: float | None
    disturbance: str
    dist_scale: float
    wind: float
    sensor_noise: float
    seed: int
    scenario: str = ""


@dataclass(frozen=True)
class DataConfig:
    """samples: per channel; seed: everything random derives from it; source: "inprocess" |
    "synthetic"; preset/law: the ASMC whose adaptive gain is the target; rate [Hz] control rate;
    flight_duration [s] cap per flight (in-process flights last their reference's duration up to
    it); workers: processes for the flights; dist_scales: "thesis" lumped-disturbance scales
    (0 = none); winds: mean wind speeds [m/s]; scenario: a ``gains.scenarios`` name whose vehicle
    and simulation settings every flight uses (then only ``trajectories`` and the seed vary; ""
    = the varied schedule above); trajectories: the references flown; input_clamp: the
    controller's input clamp (False = none, the thesis suite); cmd_filter_wn [rad/s]: command
    filter (None = the preset's)."""

    samples: int = 1_000_000
    seed: int = 0
    source: str = "inprocess"
    preset: str = "digital"
    law: str = "tracking"
    rate: float = 250.0
    flight_duration: float = 100.0
    workers: int = 2
    dist_scales: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 3.0)
    winds: tuple[float, ...] = (0.0, 3.0, 6.0)
    scenario: str = ""
    trajectories: tuple[str, ...] = TRAJECTORIES
    input_clamp: bool = True
    cmd_filter_wn: float | None = None

    def __post_init__(self) -> None:
        if self.source not in ("inprocess", "synthetic"):
            raise ValueError(f"unknown data source {self.source!r} (inprocess | synthetic)")
        if self.samples < 20:
            raise ValueError(f"need at least 20 samples per channel, got {self.samples}")
        if not (self.rate > 0 and self.flight_duration > 0 and self.workers >= 1):
            raise ValueError("data rate and flight duration must be > 0, workers >= 1")
        bad = [t for t in self.trajectories if t not in TRAJECTORIES]
        if bad or not self.trajectories:
            raise ValueError(f"unknown trajectories {bad}; valid: {', '.join(TRAJECTORIES)}")


#: The two weight sets and the data each is trained on (``quadlink train --set``).
SETS: dict[str, DataConfig] = {
    "digital": DataConfig(),
    "thesis": DataConfig(
        preset="thesis",
        law="thesis",
        rate=10_000.0,
        scenario="thesis-lumped",
        trajectories=("thesis",),
        input_clamp=False,
    ),
}
SET_DESCRIPTIONS = {
    "digital": "the digital preset's ASMC (adapting law 'tracking'), 250 Hz, varied trajectories, "
    "lumped disturbance scales, wind and telemetry noise",
    "thesis": "Table 4.3's ASMC (Eq. 4.71/4.79 as printed, thesis preset) in the thesis suite's "
    "conditions (scenario thesis-lumped: ideal actuators, lumped disturbance x 0.15), thesis "
    "trajectory, control every 1e-4 s",
}


def config_from_meta(meta: dict[str, Any]) -> DataConfig:
    """The DataConfig recorded in a data set's (or report's) metadata (unknown keys ignored)."""
    names = {f.name for f in fields(DataConfig)}
    cfg = meta.get("config", meta)
    return DataConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items() if k in names})


def set_config(name: str, **overrides: Any) -> DataConfig:
    """The data configuration of weight set ``name`` with ``overrides`` (samples, seed ...)."""
    if name not in SETS:
        raise ValueError(f"unknown weight set {name!r}; valid: {', '.join(SETS)}")
    return replace(SETS[name], **overrides)


@dataclass
class Dataset:
    """Per-channel splits plus the metadata that produced them."""

    channels: dict[str, ChannelData]
    meta: dict[str, Any] = field(default_factory=dict)


def _traj_kw(traj: str, rng: np.random.Generator) -> tuple[tuple[str, float], ...]:
    """Random but bounded trajectory parameters, so the flights cover more of the (e, ė) plane."""
    u = rng.uniform
    if traj == "circle":
        return (("radius", round(u(1.0, 3.0), 3)), ("period", round(u(12.0, 30.0), 3)))
    if traj == "figure8":
        return (("size", round(u(1.0, 3.0), 3)), ("period", round(u(15.0, 35.0), 3)))
    if traj == "step":
        return (
            ("dx", round(u(-2.0, 2.0), 3)),
            ("dy", round(u(-2.0, 2.0), 3)),
            ("dz", round(u(-0.5, 1.0), 3)),
            ("yaw_step", round(u(-1.0, 1.0), 3)),
        )
    if traj == "hover":
        return (("altitude", round(u(1.0, 4.0), 3)),)
    return ()


def _duration(spec_traj: str, kw: tuple[tuple[str, float], ...], cfg: DataConfig) -> float:
    if cfg.source == "synthetic":
        return cfg.flight_duration
    from quadlink.reference import make_reference

    return min(make_reference(spec_traj, **dict(kw)).duration, cfg.flight_duration)


def flight_schedule(cfg: DataConfig) -> list[FlightSpec]:
    """Enough flights for ``cfg.samples`` samples per channel (plus 5 % margin), cycling over
    trajectories × disturbance scales × winds in a seeded random order, with seeded trajectory
    parameters, telemetry noise on a third of the flights, and per-flight seeds.  With a
    ``scenario``: its trajectories with their own parameters, the scenario's settings, per-flight
    seeds (random 31-bit, so not the comparison's seeds 0, 1, ...)."""
    rng = np.random.default_rng(cfg.seed)
    if cfg.scenario:
        from gains.scenarios import get_scenarios

        sc = get_scenarios([cfg.scenario])[0]
        dist = str(sc.sim.get("disturbance", "none"))
        scale = float(sc.sim.get("disturbance_scale", 1.0)) if dist != "none" else 0.0
        wind = float(sc.sim.get("wind_speed", 0.0))
        specs: list[FlightSpec] = []
        steps = 0
        while steps < 1.05 * cfg.samples:
            t = cfg.trajectories[len(specs) % len(cfg.trajectories)]
            dur = _duration(t, (), cfg)
            seed = int(rng.integers(2**31))
            specs.append(FlightSpec(t, (), dur, dist, scale, wind, sc.sensor_noise, seed, sc.name))
            steps += int(round(dur * cfg.rate))
        return specs
    combos = [(t, d, w) for t in cfg.trajectories for d in cfg.dist_scales for w in cfg.winds]
    order = rng.permutation(len(combos))
    specs: list[FlightSpec] = []
    steps = 0
    need = 1.05 * cfg.samples
    while steps < need:
        t, d, w = combos[order[len(specs) % len(combos)]]
        kw = _traj_kw(t, rng)
        dur = _duration(t, kw, cfg)
        noise = 1.0 if rng.uniform() < 1.0 / 3.0 else 0.0
        specs.append(
            FlightSpec(t, kw, dur, "thesis" if d > 0 else "none", d, w, noise, int(rng.integers(2**31)))
        )
        steps += int(dur * cfg.rate)
    return specs


# ----------------------------------------------------------------------------------------------
# sources


def synthetic_flight(spec: FlightSpec, cfg: DataConfig) -> dict[str, np.ndarray]:
    """A stand-in for a flight: per channel a damped error process driven by seeded noise and
    steps, s = ė + βe, and k from the leakage law k̄' = −ζ1 k̄ + ζ2|s|, k = k_min + k̄ (clipped).
    → {"e": (T, 6), "edot": (T, 6), "k": (T, 6), "s": (T, 6), "u_l": (T, 6)}."""
    rng = np.random.default_rng(spec.seed)
    T = int(round((spec.duration or cfg.flight_duration) * cfg.rate))
    dt = 1.0 / cfg.rate
    k_min = np.array([0.2, 0.2, 1.0, 5.0, 5.0, 2.0])
    k_max = 10.0 * k_min
    zeta1, zeta2, beta = 1.0, 4.0 * k_min / 0.2, 2.5
    e = np.zeros(6)
    ed = np.zeros(6)
    kbar = np.zeros(6)
    out = {key: np.empty((T, 6)) for key in ("e", "edot", "k", "s", "u_l")}
    scale = 0.2 * (1.0 + spec.dist_scale)
    for i in range(T):
        dist = scale * (rng.standard_normal(6) + (np.sin(0.3 * i * dt + np.arange(6)) > 0.9))
        edd = -4.0 * ed - 4.0 * e + dist
        ed = ed + dt * edd
        e = e + dt * ed
        s = ed + beta * e
        kbar = np.clip(kbar + dt * (-zeta1 * kbar + zeta2 * np.abs(s)), 0.0, k_max - k_min)
        out["e"][i], out["edot"][i], out["s"][i] = e, ed, s
        out["k"][i] = k_min + kbar
        out["u_l"][i] = edd
    return out


def controller_params(cfg: DataConfig) -> tuple[Any, str]:
    """The ``preset`` argument of the data flights' controller and a note on its input clamp.

    ``input_clamp=False`` needs the controller-parameter option of that name (the thesis suite's
    "no controller saturation"); a quadlink without it flies the preset with its clamp, says so in
    the log and in the data set's metadata."""
    if cfg.input_clamp:
        return cfg.preset, "controller input clamp on (the preset's)"
    import dataclasses

    from quadlink.control import params as cparams

    p = cparams.get_preset(cfg.preset)
    if dataclasses.is_dataclass(p) and "input_clamp" in {f.name for f in dataclasses.fields(p)}:
        return dataclasses.replace(p, input_clamp=False), "no controller input clamp (input_clamp = false)"
    note = "this quadlink's controller parameters have no input_clamp option: flown with the clamp"
    log.warning("data set %s: %s", cfg.preset, note)
    return cfg.preset, note


def inprocess_flight(spec: FlightSpec, cfg: DataConfig) -> dict[str, np.ndarray]:
    """One closed-loop in-process ASMC flight (``gains.inprocess.simulate``, the same flight loop
    as over MAVLink) → per-step channel signals (T, 6) each, and ``saturated`` (T,)."""
    from gains.inprocess import simulate
    from quadlink.reference import make_reference
    from sim_vehicle.params import SimConfig

    vehicle = None
    if spec.scenario:
        from gains.scenarios import get_scenarios

        sc = get_scenarios([spec.scenario])[0]
        vehicle, sim = sc.vehicle_params(), sc.sim_config(spec.seed)
    else:
        sim = SimConfig(
            seed=spec.seed,
            disturbance=spec.disturbance,
            disturbance_scale=spec.dist_scale if spec.dist_scale > 0 else 1.0,
            wind_speed=spec.wind,
            wind_dir_deg=float(spec.seed % 360),
            turbulence="moderate" if spec.wind > 0 else "none",
            gusts=spec.wind > 0,
            sensor_noise=spec.sensor_noise,
        )
    kw: dict[str, Any] = {"law": cfg.law}
    if cfg.cmd_filter_wn is not None:
        kw["cmd_filter_wn"] = cfg.cmd_filter_wn
    rec = simulate(
        "asmc",
        make_reference(spec.traj, **dict(spec.traj_kw)),
        vehicle_params=vehicle,
        sim_config=sim,
        control_period=1.0 / cfg.rate,
        duration=spec.duration,
        preset=controller_params(cfg)[0],
        sensor_noise=spec.sensor_noise,
        seed=spec.seed,
        controller_kw=kw,
        log_disturbance=False,
    )
    return {
        "e": rec.e,
        "edot": rec.edot,
        "k": rec.gains,
        "s": rec.s,
        "u_l": rec.u_l,
        "saturated": rec.saturated,
    }


def _run_flight(args: tuple[FlightSpec, DataConfig]) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """→ (the finite rows of the channel signals, {"steps", "saturated_fraction"})."""
    spec, cfg = args
    if cfg.source == "synthetic":
        out = synthetic_flight(spec, cfg)
        sat = np.zeros(len(out["k"]), dtype=bool)
    else:
        out = inprocess_flight(spec, cfg)
        sat = np.asarray(out.pop("saturated"), dtype=bool)
    finite = np.all([np.all(np.isfinite(v), axis=1) for v in out.values()], axis=0)
    info = {"steps": float(len(finite)), "saturated_fraction": float(np.mean(sat)) if len(sat) else 0.0}
    return {k: v[finite] for k, v in out.items()}, info


def channel_law(cfg: DataConfig, mean_u_l_sq: list[float] | None = None) -> list[dict[str, float]]:
    """Per channel the adaptive law's parameters (k_min = η, k_max, ζ1, ζ2) of the target, in the
    tracking law's form k̄' = −ζ1 k̄ + ζ2|s|, k = k_min + k̄ ≤ k_max.  The thesis law (Eq. 4.71/4.79,
    k̄' = −ζ1 k̄ + ζ2 ε0 |u_l||s|, k = |u_l| k̄ + η) has that form with ζ2 → ζ2 ε0 u_l² for a slowly
    varying u_l; ``mean_u_l_sq`` (per channel, from the flights) gives u_l², and it has no ceiling
    (k_max = inf; the networks clamp at the largest k of their training data)."""
    if cfg.source == "synthetic":
        k_min = [0.2, 0.2, 1.0, 5.0, 5.0, 2.0]
        return [{"k_min": k, "k_max": 10 * k, "zeta1": 1.0, "zeta2": 4.0 * k / 0.2} for k in k_min]
    from quadlink.control.params import get_preset

    p = get_preset(cfg.preset)
    if cfg.law != "tracking":
        t = p.asmc.thesis
        ul2 = mean_u_l_sq if mean_u_l_sq is not None else [1.0] * len(CHANNELS)
        return [
            {"k_min": t.eta, "k_max": float("inf"), "zeta1": t.zeta1, "zeta2": t.zeta2 * t.eps0 * float(u)}
            for u in ul2
        ]
    q = p.asmc.tracking
    return [
        {"k_min": q.k_min[i], "k_max": q.k_max[i], "zeta1": q.zeta1[i], "zeta2": q.zeta2[i]} for i in range(6)
    ]


def generate(cfg: DataConfig, progress: bool = True) -> Dataset:
    """Fly the schedule, pool, subsample, split.  Deterministic for a given cfg (incl. seed)."""
    return generate_many({"": cfg}, progress)[""]


def generate_many(cfgs: dict[str, DataConfig], progress: bool = True) -> dict[str, Dataset]:
    """:func:`generate` for several configurations, all flights in one pool (``workers`` of the
    first configuration; longest flights first, so two sets' flights share the cores)."""
    t0 = time.perf_counter()
    jobs = [(name, spec, cfg) for name, cfg in cfgs.items() for spec in flight_schedule(cfg)]
    order = sorted(range(len(jobs)), key=lambda i: -(jobs[i][1].duration or 0.0) * jobs[i][2].rate)
    results: dict[int, tuple[dict[str, np.ndarray], dict[str, float]]] = {}
    workers = next(iter(cfgs.values())).workers
    with tqdm(
        total=len(jobs), desc="data: flights", unit="flight", disable=None if progress else True
    ) as bar:
        args = [(jobs[i][1], jobs[i][2]) for i in order]
        if workers > 1 and len(jobs) > 1:
            with mp.get_context("spawn").Pool(workers) as pool:
                for i, r in zip(order, pool.imap(_run_flight, args), strict=True):
                    results[i] = r
                    bar.update()
        else:
            for i, a in zip(order, args, strict=True):
                results[i] = _run_flight(a)
                bar.update()
    seconds = time.perf_counter() - t0
    out = {}
    for name, cfg in cfgs.items():
        idx = [i for i in range(len(jobs)) if jobs[i][0] == name]
        out[name] = _assemble(cfg, [jobs[i][1] for i in idx], [results[i] for i in idx], seconds)
    return out


def _assemble(
    cfg: DataConfig,
    specs: list[FlightSpec],
    parts: list[tuple[dict[str, np.ndarray], dict[str, float]]],
    seconds: float,
) -> Dataset:
    pooled = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}
    n_avail = len(pooled["k"])
    if n_avail < cfg.samples:
        raise RuntimeError(f"flights produced {n_avail} samples per channel, fewer than {cfg.samples}")
    ul2 = np.mean(pooled["u_l"] ** 2, axis=0)
    law = channel_law(cfg, ul2.tolist())
    rng = np.random.default_rng(cfg.seed + 1)
    n_tr = int(round(SPLIT[0] * cfg.samples))
    n_va = int(round(SPLIT[1] * cfg.samples))
    channels = {}
    for j, ch in enumerate(CHANNELS):
        idx = rng.choice(n_avail, size=cfg.samples, replace=False)  # random order = dividerand
        X = np.stack([pooled["e"][idx, j], pooled["edot"][idx, j]], axis=1)
        y = pooled["k"][idx, j]
        channels[ch] = ChannelData(
            ch,
            X[:n_tr],
            y[:n_tr],
            X[n_tr : n_tr + n_va],
            y[n_tr : n_tr + n_va],
            X[n_tr + n_va :],
            y[n_tr + n_va :],
            law[j]["k_min"],
        )
    steps = sum(p[1]["steps"] for p in parts)
    sat = sum(p[1]["saturated_fraction"] * p[1]["steps"] for p in parts) / max(steps, 1.0)
    clamp = controller_params(cfg)[1] if cfg.source == "inprocess" else "synthetic data"
    meta = {
        "config": asdict(cfg),
        "flights": [asdict(s) for s in specs],
        "n_flights": len(specs),
        "samples_available": int(n_avail),
        "law": law,
        "mean_u_l_sq": ul2.tolist(),
        "mean_abs_s": np.mean(np.abs(pooled["s"]), axis=0).tolist(),
        "input_clamp": clamp,
        "saturated_fraction": float(sat),
        "seconds": seconds,
        "summary": f"{cfg.samples} samples/channel from {len(specs)} {cfg.source} ASMC flights "
        f"(preset {cfg.preset}, law {cfg.law}, {cfg.rate:g} Hz"
        + (f", scenario {cfg.scenario}" if cfg.scenario else "")
        + f", seed {cfg.seed}), split 70/15/15",
    }
    return Dataset(channels, meta)


def save(ds: Dataset, path: Path) -> None:
    """One ``.npz``: {ch}__{X,y}_{train,val,test}, {ch}__eta, and ``meta`` (JSON text)."""
    arrays: dict[str, Any] = {"meta": np.str_(json.dumps(ds.meta))}
    for ch, cd in ds.channels.items():
        for name in ("train", "val", "test"):
            X, y = cd.split(name)
            arrays[f"{ch}__X_{name}"] = X
            arrays[f"{ch}__y_{name}"] = y
        arrays[f"{ch}__eta"] = np.float64(cd.eta)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)


def load(path: Path) -> Dataset:
    """Inverse of :func:`save` (no pickle)."""
    try:
        with np.load(path, allow_pickle=False) as d:
            meta = json.loads(str(d["meta"]))
            chans = {}
            for ch in CHANNELS:
                parts = [d[f"{ch}__{a}_{n}"] for n in ("train", "val", "test") for a in ("X", "y")]
                chans[ch] = ChannelData(ch, *parts, float(d[f"{ch}__eta"]))
    except (KeyError, ValueError, OSError, EOFError) as exc:  # wrong file kind, truncated, not npz
        raise ValueError(f"{path}: not a quadlink data set ({type(exc).__name__}: {exc})") from None
    return Dataset(chans, meta)
