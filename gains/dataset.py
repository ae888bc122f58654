"""Training data for the network gains: (e, ė) → k per channel, from closed-loop ASMC flights.

Source ``inprocess`` (the real one, thesis sections 5.3-5.4): a schedule of in-process ASMC flights
(``gains.inprocess.simulate``) with the preset whose adaptive law really adapts (``digital``,
law "tracking") over varied trajectories, disturbance scales, wind and seeds; each control step
of each flight gives one sample per channel: inputs (e, ė), target k (the adaptive law's output
that step).  Source ``synthetic`` (tests and offline development only): a seeded random error
process with the same leakage law applied to it — same shapes, no simulator.

Samples of all flights are pooled, ``samples`` of them drawn per channel without replacement
(seeded) and split 70/15/15 at random into train/validation/test (as MATLAB ``dividerand``,
which the thesis used; consecutive samples of one flight are correlated, so validation and test
errors measure interpolation within the flown region, not generalisation to new flights).
Saved with its metadata (seed, flight schedule, config) to one ``.npz``.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gains.fit import ChannelData, Progress
from quadlink.control.networks import CHANNELS

SPLIT = (0.70, 0.15, 0.15)
TRAJECTORIES = ("thesis", "circle", "figure8", "hover", "step")


@dataclass(frozen=True)
class FlightSpec:
    """One in-process flight: trajectory name and parameter overrides (pairs), duration [s] (None =
    the reference's own), lumped disturbance profile and scale, mean wind [m/s] (with moderate
    turbulence and gusts when > 0), telemetry-noise scale, seed (vehicle and sensors)."""

    traj: str
    traj_kw: tuple[tuple[str, float], ...]
    duration: float | None
    disturbance: str
    dist_scale: float
    wind: float
    sensor_noise: float
    seed: int


@dataclass(frozen=True)
class DataConfig:
    """samples: per channel; seed: everything random derives from it; source: "inprocess" |
    "synthetic"; preset/law: the ASMC whose adaptive gain is the target; rate [Hz] control rate;
    flight_duration [s] cap per flight (in-process flights last their reference's duration up to
    it); workers: processes for the flights; dist_scales: "thesis" lumped-disturbance scales
    (0 = none); winds: mean wind speeds [m/s]."""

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
    parameters, telemetry noise on a third of the flights, and per-flight seeds."""
    rng = np.random.default_rng(cfg.seed)
    combos = [(t, d, w) for t in TRAJECTORIES for d in cfg.dist_scales for w in cfg.winds]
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


def inprocess_flight(spec: FlightSpec, cfg: DataConfig) -> dict[str, np.ndarray]:
    """One closed-loop in-process ASMC flight (``gains.inprocess.simulate``, CONTROL's harness,
    the same flight loop as over MAVLink) → per-step channel signals (T, 6) each."""
    from gains.inprocess import simulate
    from quadlink.reference import make_reference
    from sim_vehicle.params import SimConfig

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
    rec = simulate(
        "asmc",
        make_reference(spec.traj, **dict(spec.traj_kw)),
        sim_config=sim,
        control_period=1.0 / cfg.rate,
        duration=spec.duration,
        preset=cfg.preset,
        sensor_noise=spec.sensor_noise,
        seed=spec.seed,
        controller_kw={"law": cfg.law},
        log_disturbance=False,
    )
    return {"e": rec.e, "edot": rec.edot, "k": rec.gains, "s": rec.s, "u_l": rec.u_l}


def _run_flight(args: tuple[FlightSpec, DataConfig]) -> dict[str, np.ndarray]:
    spec, cfg = args
    flight = synthetic_flight if cfg.source == "synthetic" else inprocess_flight
    out = flight(spec, cfg)
    finite = np.all([np.all(np.isfinite(v), axis=1) for v in out.values()], axis=0)
    return {k: v[finite] for k, v in out.items()}


def channel_law(cfg: DataConfig) -> list[dict[str, float]]:
    """Per channel the adaptive law's parameters (k_min = η, k_max, ζ1, ζ2) of the target."""
    if cfg.source == "synthetic":
        k_min = [0.2, 0.2, 1.0, 5.0, 5.0, 2.0]
        return [{"k_min": k, "k_max": 10 * k, "zeta1": 1.0, "zeta2": 4.0 * k / 0.2} for k in k_min]
    from quadlink.control.params import get_preset

    p = get_preset(cfg.preset)
    if cfg.law != "tracking":
        t = p.asmc.thesis
        return [{"k_min": t.eta, "k_max": float("inf"), "zeta1": t.zeta1, "zeta2": t.zeta2}] * 6
    q = p.asmc.tracking
    return [
        {"k_min": q.k_min[i], "k_max": q.k_max[i], "zeta1": q.zeta1[i], "zeta2": q.zeta2[i]} for i in range(6)
    ]


def generate(cfg: DataConfig, progress: bool = True) -> Dataset:
    """Fly the schedule, pool, subsample, split.  Deterministic for a given cfg (incl. seed)."""
    if cfg.source not in ("inprocess", "synthetic"):
        raise ValueError(f"unknown data source {cfg.source!r} (inprocess | synthetic)")
    if cfg.samples < 20:
        raise ValueError(f"need at least 20 samples per channel, got {cfg.samples}")
    t0 = time.perf_counter()
    specs = flight_schedule(cfg)
    bar = Progress("data: flights", len(specs), enabled=progress)
    parts: list[dict[str, np.ndarray]] = []
    jobs = [(s, cfg) for s in specs]
    if cfg.workers > 1 and len(jobs) > 1:
        with mp.get_context("spawn").Pool(cfg.workers) as pool:
            for i, r in enumerate(pool.imap(_run_flight, jobs)):
                parts.append(r)
                bar.update(i + 1)
    else:
        for i, j in enumerate(jobs):
            parts.append(_run_flight(j))
            bar.update(i + 1)
    bar.close()
    pooled = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    n_avail = len(pooled["k"])
    if n_avail < cfg.samples:
        raise RuntimeError(f"flights produced {n_avail} samples per channel, fewer than {cfg.samples}")
    law = channel_law(cfg)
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
    ul2 = np.mean(pooled["u_l"] ** 2, axis=0)
    meta = {
        "config": asdict(cfg),
        "flights": [asdict(s) for s in specs],
        "n_flights": len(specs),
        "samples_available": int(n_avail),
        "law": law,
        "mean_u_l_sq": ul2.tolist(),
        "mean_abs_s": np.mean(np.abs(pooled["s"]), axis=0).tolist(),
        "seconds": time.perf_counter() - t0,
        "summary": f"{cfg.samples} samples/channel from {len(specs)} {cfg.source} ASMC flights "
        f"(preset {cfg.preset}, law {cfg.law}, seed {cfg.seed}), split 70/15/15",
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
