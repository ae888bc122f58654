"""``quadlink bench``: every speed figure of the project as a ratio to a baseline measured in the same run.

    quadlink bench [--quick] [--json FILE] [--md FILE] [--train-samples N] [--seconds S]
                   [--skip physics,mavlink,inprocess,controllers,train]

Rows (each: the figure, its baseline measured now, their ratio, the target and met/missed):

* **lockstep flight** — a ``quadlink demo`` flight of the thesis trajectory (SMC, 250 Hz, lockstep
  ``sim-vehicle`` child, real UDP on 127.0.0.1, flight log and ``.tlog`` on): the fly's wall time
  for 100 s of flight (``--quick``: 10 s, its trajectory scaled ×10) and its cycles per second
  (from the ``.tlog`` stamps of the flight phase), against a **Python UDP ping-pong** of the same
  messages between two processes (SET_ACTUATOR_CONTROL_TARGET up; ATTITUDE, ATTITUDE_QUATERNION,
  LOCAL_POSITION_NED down, packed and parsed with pymavlink) — the floor of a two-process Python
  lockstep loop; three rounds of flight, ping-pong and raw floor in turns, the fastest of each;
* **lockstep loop / raw** — the same flight's cycles per second against **raw pymavlink pack +
  parse** of those messages in one process, no sockets (the floor of this stack);
* **in-process run** — a 100 s thesis run per controller (``quadlink.loop.run`` on the in-process
  plant port, one core; ``--quick``: 10 s, scaled) against the **physics alone** (the same
  ``Vehicle.step`` calls with a constant hover command), each the best of three rounds in which
  all of them take turns; and one SMC run timed part by part (:func:`timed_run`), which the
  *why* of a missed target quotes;
* **controller step** — one ``update`` per controller [µs] against **six networks evaluated in one
  batched numpy call** (the shipped BP weights stacked over the channels), each the best of five
  rounds in which all of them take turns (a slow spell of the shared machine falls on all alike);
* **training epoch** — seconds per BP and per LM epoch of ``gains.bp``/``gains.lm`` on
  ``--train-samples`` samples, against an **analytic-Jacobian LM epoch** in numpy on the same data
  (a 2-16-1 tanh network, 65 parameters: J in closed form, JᵀJ, one Cholesky solve and one trial
  evaluation) — the anchor;
* **physics** — the numba RK4 kernel against the same code in plain Python (``sim_vehicle.bench``).

Figures from a loaded machine are indicative; the ratios are steadier than the absolute numbers.
``--md`` writes the report (with the commit, versions, machine and load) as Markdown.
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import json
import math
import multiprocessing as mp
import os
import shlex
import socket
import struct
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gains.compare_provenance import header_line, provenance

os.environ.setdefault("MAVLINK20", "1")

PARTS: tuple[str, ...] = ("physics", "mavlink", "inprocess", "controllers", "train")
TRAIN_SPLIT = 700_000
#: Flight seconds the lockstep and in-process rows are stated for (the issue's 100 s thesis run).
FLIGHT_S = 100.0
CONTROL_RATE = 250.0
#: Targets.
TARGET_FLIGHT_WALL_S = 8.0
TARGET_LOOP_OVER_RAW = 0.3
TARGET_INPROCESS_SMC_S = 1.2
TARGET_INPROCESS_S = 1.6
TARGET_STEP_SMC_US = 20.0
TARGET_STEP_NN_US = 35.0
TARGET_TRAIN_MIN = 30.0
#: Rounds of the in-process runs (with the physics alone and the timed run) and of the lockstep
#: flight (with the ping-pong and the raw floor): the best of this many (the machine is shared; the
#: fastest run is the one least disturbed, as ``timeit`` takes it).
REPEATS = 3


@dataclass
class Row:
    """One line of the report: ``value`` [unit] against ``baseline`` [baseline_unit], their ratio
    (value / baseline), the target and whether it is met (None: no target checked here)."""

    part: str
    name: str
    value: float
    unit: str
    baseline_name: str = ""
    baseline: float = float("nan")
    baseline_unit: str = ""
    ratio: float = float("nan")
    target: str = ""
    met: bool | None = None
    note: str = ""


def _percentiles(x: np.ndarray) -> dict[str, float]:
    return {f"p{q}": float(np.percentile(x, q)) for q in (50, 90, 99)}


# ----------------------------------------------------------------------------- MAVLink loop


def read_tlog(path: Path) -> list[tuple[float, Any]]:
    """(wall time [s], message) of every message in a ``.tlog`` (8-byte big-endian µs + raw MAVLink 2)."""
    from pymavlink.dialects.v20 import common as mavlink

    data = Path(path).read_bytes()
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    out: list[tuple[float, Any]] = []
    i = 0
    while i + 8 + 8 <= len(data):
        (stamp,) = struct.unpack_from(">Q", data, i)
        i += 8
        if data[i] == 0xFD:  # MAVLink 2: 10-byte header + payload + CRC (+ 13-byte signature)
            n = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
        elif data[i] == 0xFE:  # MAVLink 1: 6-byte header + payload + CRC
            n = 8 + data[i + 1]
        else:
            break
        msgs = mav.parse_buffer(data[i : i + n]) or []
        out += [(stamp * 1e-6, m) for m in msgs if not isinstance(m, mavlink.MAVLink_bad_data)]
        i += n
    return out


def loop_stats(messages: list[tuple[float, Any]], companion_compid: int = 191) -> dict[str, Any]:
    """Cycles per second and round trips of the flight phase (setpoints with thrust > 0).

    Round trip of a setpoint: from its send stamp to the first moment after it when both an
    ATTITUDE and a LOCAL_POSITION_NED with a ``time_boot_ms`` later than the previous observation's
    have been parsed (what the companion's port waits for).
    """
    rtt: list[float] = []
    sends: list[float] = []
    pending: float | None = None
    last_ms = -1
    att_ms = pos_ms = -1
    for t, m in messages:
        mtype = m.get_type()
        if mtype == "SET_ACTUATOR_CONTROL_TARGET" and m.get_srcComponent() == companion_compid:
            if m.controls[3] > 0.0:
                sends.append(t)
                pending = t
            else:
                pending = None
        elif mtype == "ATTITUDE":
            att_ms = max(att_ms, m.time_boot_ms)
        elif mtype == "LOCAL_POSITION_NED":
            pos_ms = max(pos_ms, m.time_boot_ms)
        if mtype in ("ATTITUDE", "LOCAL_POSITION_NED") and att_ms > last_ms and pos_ms > last_ms:
            last_ms = min(att_ms, pos_ms)
            if pending is not None:
                rtt.append(t - pending)
                pending = None
    if len(sends) < 10:
        raise RuntimeError(f"only {len(sends)} flight setpoints in the log")
    span = sends[-1] - sends[0]
    r = np.array(rtt)
    return {
        "cycles": len(sends),
        "cycles_per_s": (len(sends) - 1) / span,
        "rtt_us": {k: v * 1e6 for k, v in _percentiles(r).items()},
        "rtt_samples": int(r.size),
    }


def _encoders() -> tuple[Any, Any, Any]:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    comp = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mavlink, comp, veh


_CONTROLS = [0.01, -0.02, 0.0, 0.55, 0.0, 0.0, 0.0, 0.0]


def _uplink(comp: Any, k: int) -> bytes:
    return bytes(comp.set_actuator_control_target_encode(k * 4000, 0, 1, 1, _CONTROLS).pack(comp))


def _downlink(veh: Any, k: int) -> bytes:
    ms = k * 4
    return bytes(
        veh.attitude_encode(ms, 0.01, -0.02, 0.3, 0.001, 0.002, 0.003).pack(veh)
        + veh.attitude_quaternion_encode(ms, 0.99, 0.01, 0.01, 0.1, 0.001, 0.002, 0.003, [0, 0, 0, 0]).pack(
            veh
        )
        + veh.local_position_ned_encode(ms, 1.0, -2.0, -2.0, 0.1, 0.2, -0.01).pack(veh)
    )


def raw_pack_parse(cycles: int) -> dict[str, Any]:
    """The floor: one cycle = pack SET_ACTUATOR_CONTROL_TARGET (companion) and parse it (vehicle),
    pack ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED (vehicle) and parse them (companion);
    pymavlink, MAVLink 2, one process, no sockets.  Returns cycles/s (best of 3) and the per-cycle
    time percentiles."""
    _, comp, veh = _encoders()

    def cycle(k: int) -> None:
        veh.parse_buffer(_uplink(comp, k))
        comp.parse_buffer(_downlink(veh, k))

    per = np.empty(cycles)
    best = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        for k in range(cycles):
            a = time.perf_counter()
            cycle(k)
            per[k] = time.perf_counter() - a
        best = max(best, cycles / (time.perf_counter() - t0))
    return {"cycles_per_s": best, "cycle_us": {k: v * 1e6 for k, v in _percentiles(per).items()}}


def _pong(conn: Any) -> None:
    """The ping-pong's vehicle side (a child process): parse each setpoint, answer with telemetry."""
    _, _, veh = _encoders()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    conn.send(sock.getsockname()[1])
    k = 0
    while True:
        data, addr = sock.recvfrom(4096)
        if data == b"STOP":
            break
        veh.parse_buffer(data)
        k += 1
        sock.sendto(_downlink(veh, k), addr)
    sock.close()


def udp_ping_pong(cycles: int) -> dict[str, Any]:
    """Two Python processes exchanging the lockstep messages over UDP on 127.0.0.1 (one setpoint up,
    one telemetry datagram down per cycle, both packed and parsed with pymavlink): cycles/s."""
    _, comp, _ = _encoders()
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_pong, args=(child,), daemon=True)
    proc.start()
    try:
        if not parent.poll(30.0):
            raise RuntimeError("ping-pong responder did not start")
        port = parent.recv()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(5.0)
        addr = ("127.0.0.1", port)
        for k in range(50):  # warm-up
            sock.sendto(_uplink(comp, k), addr)
            comp.parse_buffer(sock.recv(4096))
        t0 = time.perf_counter()
        for k in range(cycles):
            sock.sendto(_uplink(comp, k), addr)
            comp.parse_buffer(sock.recv(4096))
        rate = cycles / (time.perf_counter() - t0)
        sock.sendto(b"STOP", addr)
        sock.close()
    finally:
        proc.join(5.0)
        if proc.is_alive():
            proc.terminate()
            proc.join(5.0)
    return {"cycles_per_s": rate, "cycles": cycles}


def _lockstep_flight(seconds: float) -> dict[str, Any]:
    """One ``quadlink demo`` flight of ``seconds`` (SMC, lockstep, 250 Hz, logs and .tlog on): its
    .tlog loop figures (:func:`loop_stats`) and wall time; RuntimeError if it did not complete."""
    from gains.sweep import demo_args
    from quadlink.demo import demo

    with tempfile.TemporaryDirectory(prefix="quadlink-bench-") as tmp:
        args = demo_args("smc", seconds, CONTROL_RATE, "digital", tmp, ["--quiet"])
        result = demo(args, out=io.StringIO())
        if result.exit_code != 0:
            raise RuntimeError(f"MAVLink flight failed: {result.message}")
        stats = loop_stats(read_tlog(Path(tmp) / "flight.tlog"))
    stats["fly_wall_s"] = result.wall_time
    return stats


def bench_mavlink(seconds: float) -> dict[str, Any]:
    """:data:`REPEATS` rounds of a lockstep flight of ``seconds`` (:func:`_lockstep_flight`), the UDP
    ping-pong and the raw floor, in turns; the flight with the shortest wall time with its own loop
    figures (both lockstep rows are of that one flight), the fastest ping-pong and raw floor."""
    flights, pongs, raws = [], [], []
    for _ in range(REPEATS):
        flights.append(_lockstep_flight(seconds))
        n = min(flights[-1]["cycles"], 5000)
        pongs.append(udp_ping_pong(n))
        raws.append(raw_pack_parse(n))
    stats = min(flights, key=lambda f: f["fly_wall_s"])
    stats.update(
        flight_seconds=seconds,
        controller="smc",
        flights=len(flights),
        raw=max(raws, key=lambda r: r["cycles_per_s"]),
        ping_pong=max(pongs, key=lambda r: r["cycles_per_s"]),
    )
    return stats


def mavlink_rows(m: dict[str, Any]) -> list[Row]:
    scale = FLIGHT_S / m["flight_seconds"]
    wall = _scaled_fly_wall(m)
    assert wall is not None
    pp, raw = m["ping_pong"]["cycles_per_s"], m["raw"]["cycles_per_s"]
    cycles = FLIGHT_S * CONTROL_RATE  # control cycles of the stated flight
    note = "" if scale == 1 else f"{m['flight_seconds']:g} s flight, its trajectory scaled ×{scale:g}"
    return [
        Row(
            "mavlink",
            f"lockstep flight {FLIGHT_S:g} s, SMC {CONTROL_RATE:g} Hz, logs on: wall",
            wall,
            "s",
            f"UDP ping-pong, {cycles:,.0f} cycles",
            cycles / pp,
            "s",
            wall / (cycles / pp),
            f"≤ {TARGET_FLIGHT_WALL_S:g} s wall (≥ {cycles / TARGET_FLIGHT_WALL_S:,.0f} cycles/s)",
            wall <= TARGET_FLIGHT_WALL_S,
            note,
        ),
        Row(
            "mavlink",
            "lockstep loop (same flight)",
            m["cycles_per_s"],
            "cycles/s",
            "raw pymavlink pack + parse",
            raw,
            "cycles/s",
            m["cycles_per_s"] / raw,
            f"loop/raw ≥ {TARGET_LOOP_OVER_RAW:g}",
            m["cycles_per_s"] / raw >= TARGET_LOOP_OVER_RAW,
            f"round trip p50 {m['rtt_us']['p50']:.0f} µs, p99 {m['rtt_us']['p99']:.0f} µs",
        ),
    ]


# ----------------------------------------------------------------------------- in-process runs


def physics_alone(seconds: float, calls: int) -> Any:
    """A function flying ``seconds`` of the nominal vehicle's physics in 4 ms ``Vehicle.step`` calls
    with a constant hover command (what an in-process run costs without any controller), on a
    fresh vehicle each of its ``calls`` calls (built now: outside the timing)."""
    from quadlink.model import NominalModel
    from sim_vehicle.dynamics import Vehicle
    from sim_vehicle.params import SimConfig, VehicleParams

    v = Vehicle(VehicleParams(), SimConfig())
    u = np.array([NominalModel().hover_thrust, 0.0, 0.0, 0.0])
    v.step(u, 1.0 / CONTROL_RATE)  # JIT / cache warm-up
    n = int(round(seconds * CONTROL_RATE))

    fresh = [Vehicle(VehicleParams(), SimConfig()) for _ in range(calls)]

    def fly() -> None:
        v = fresh.pop()
        for _ in range(n):
            v.step(u, 1.0 / CONTROL_RATE)

    return fly


def controllers() -> list[str]:
    """Every registered controller that can be built here (networks need their weights)."""
    from gains.compare_variants import Variant, buildable
    from quadlink.control import controller_names

    ok, _ = buildable([Variant(c, c) for c in controller_names()], CONTROL_RATE)
    return [v.controller for v in ok]


def bench_inprocess(seconds: float) -> dict[str, Any]:
    """Wall seconds of a ``seconds`` in-process thesis run (nominal scenario) per controller, and of
    the physics alone: the best of :data:`REPEATS` rounds in which they take turns
    (:func:`gains.bench_nets.time_us_rounds`); ``split``: the SMC run timed part by part
    (:func:`timed_run`), a turn of its own in each round, the round with the shortest span."""
    from gains.bench_nets import time_us_rounds
    from gains.compare_variants import Variant
    from gains.scenarios import SCENARIOS
    from gains.sweep import RunSpec, fly_inprocess

    sc = SCENARIOS["nominal"]
    fns: dict[str, Any] = {_PHYSICS: physics_alone(seconds, REPEATS)}
    for c in controllers():
        fly_inprocess(RunSpec("nominal", Variant(c, c), 0, 0.1, CONTROL_RATE), sc)  # warm-up
        spec = RunSpec("nominal", Variant(c, c), 0, seconds, CONTROL_RATE)
        fns[c] = lambda spec=spec: fly_inprocess(spec, sc)
    fns[_SPLIT], splits = timed_run(seconds)
    s = {name: us * 1e-6 for name, us in time_us_rounds(fns, 1, REPEATS, warm_up=False).items()}
    del s[_SPLIT]
    out: dict[str, Any] = {
        "flight_seconds": seconds, "rounds": REPEATS, "physics_s": s.pop(_PHYSICS), "run_s": s,
    }  # fmt: skip
    out["split"] = min(splits, key=lambda x: x["total_us"])  # the least disturbed of the timed runs
    return out


#: the physics baseline's and the timed run's names among the functions of :func:`bench_inprocess`
_PHYSICS, _SPLIT = "(physics alone)", "(smc, timed part by part)"


#: The calls of an in-process step that :func:`timed_run` times: role → {method: part}.
SPLIT_CALLS: dict[str, dict[str, str]] = {
    "reference": {"sample": "reference"},
    "controller": {"update": "controller"},
    "record": {"append": "record"},
    "port": {"actuate": "actuate", "observe": "observe"},
}
#: The timed parts of a step: the calls of :data:`SPLIT_CALLS` and the run's step hook.
SPLIT_PARTS: tuple[str, ...] = (*[p for calls in SPLIT_CALLS.values() for p in calls.values()], "hook")


def new_spent() -> dict[str, float]:
    """The totals :func:`_timer` adds to: 0 s per part of :data:`SPLIT_PARTS`, no call yet."""
    return {**dict.fromkeys(SPLIT_PARTS, 0.0), "start": math.inf, "end": -math.inf}


def _timer(fn: Any, part: str, spent: dict[str, float], clock: Any = time.perf_counter) -> Any:
    """``fn`` with its wall time added to ``spent[part]`` [s] at each call, the first call's start
    kept as ``spent["start"]`` and the latest end as ``spent["end"]`` (``spent``: :func:`new_spent`)."""

    def timed(*args: Any) -> Any:
        t0 = clock()
        if t0 < spent["start"]:
            spent["start"] = t0
        try:
            return fn(*args)
        finally:
            spent["end"] = t1 = clock()
            spent[part] += t1 - t0

    return timed


class _Timed:
    """``obj`` with the methods of ``calls`` ({method: part}) timed into ``spent``; every other
    attribute is the object's own."""

    def __init__(self, obj: Any, calls: dict[str, str], spent: dict[str, float]) -> None:
        self._obj = obj
        for method, part in calls.items():
            setattr(self, method, _timer(getattr(obj, method), part, spent))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._obj, name)


def timing_wrap(spent: dict[str, float]) -> Any:
    """The ``wrap(role, obj)`` of :func:`gains.sweep.fly_inprocess` that times a run's parts into
    ``spent`` (:func:`new_spent`): the calls of :data:`SPLIT_CALLS` and the step hook."""

    def wrap(role: str, obj: Any) -> Any:
        if role == "hook":
            return _timer(obj, "hook", spent)
        return _Timed(obj, SPLIT_CALLS[role], spent)

    return wrap


def split_us(spent: dict[str, float], steps: int) -> dict[str, float]:
    """µs per step of each timed part, and ``rest``: the time between the timed calls (the loop
    itself and the timers' own cost, ≈ 0.2-0.5 µs a call), from the first call's start to the last
    call's end.  (Each part includes its timer's share inside the interval it measures.)"""
    us = {part: spent[part] / steps * 1e6 for part in SPLIT_PARTS}
    us["rest"] = (spent["end"] - spent["start"]) / steps * 1e6 - sum(us.values())
    return us


def timed_run(seconds: float, controller: str = "smc") -> tuple[Any, list[dict[str, Any]]]:
    """A function flying a ``seconds`` nominal run of ``controller`` through ``quadlink.loop.run``
    with each part's calls timed — the reference's ``sample``, the controller's ``update``, the
    record's ``append``, the port's ``actuate`` (the vehicle's autopilot and physics) and
    ``observe``, and the run's step hook — and the list each call appends its split to:
    {"controller", "steps", "total_us": the span from the first timed call to the last per step,
    "us_per_step": :func:`split_us`}."""
    from gains.compare_variants import Variant
    from gains.scenarios import SCENARIOS
    from gains.sweep import RunSpec, fly_inprocess

    sc = SCENARIOS["nominal"]
    spec = RunSpec("nominal", Variant(controller, controller), 0, seconds, CONTROL_RATE)
    splits: list[dict[str, Any]] = []

    def fly() -> None:
        spent = new_spent()
        rec, _, _ = fly_inprocess(spec, sc, wrap=timing_wrap(spent))
        us = split_us(spent, len(rec))
        splits.append(
            {"controller": controller, "steps": len(rec), "total_us": sum(us.values()), "us_per_step": us}
        )

    return fly, splits


def inprocess_rows(r: dict[str, Any]) -> list[Row]:
    scale = FLIGHT_S / r["flight_seconds"]
    phys = r["physics_s"] * scale
    note = "" if scale == 1 else f"{r['flight_seconds']:g} s run, scaled ×{scale:g}"
    rows = []
    for c, s in r["run_s"].items():
        wall = s * scale
        target = TARGET_INPROCESS_SMC_S if c == "smc" else TARGET_INPROCESS_S
        rows.append(
            Row(
                "inprocess",
                f"in-process {FLIGHT_S:g} s run, {c}",
                wall,
                "s",
                "physics alone",
                phys,
                "s",
                wall / phys,
                f"≤ {target:g} s",
                wall <= target,
                note,
            )
        )
    return rows


# ----------------------------------------------------------------------------- controller step


def batched_bp(e: np.ndarray, edot: np.ndarray) -> Any:
    """A function evaluating the six channels' BP networks (2-16-16-1, shipped weights) at (e_i, ė_i)
    in one batched numpy computation: weights stacked over the channel axis, clip and normalise,
    the layers by ``np.matmul``, scale back and clamp to [k_min, k_max] — the same result as the six
    ``NetworkGain.update`` calls (tested), the baseline of the controller-step row."""
    from quadlink.control.networks import MLP, load_networks

    nets = load_networks("bp")
    mlps = [net for net, _ in nets.values() if isinstance(net, MLP)]
    if len(mlps) != len(nets):
        raise ValueError("bp.npz has a channel that is not an MLP")
    W = [np.stack([np.asarray(n.weights[i], dtype=float) for n in mlps]) for i in range(len(mlps[0].weights))]
    b = [np.stack([np.asarray(n.biases[i], dtype=float) for n in mlps])[..., None] for i in range(len(W))]
    norms = [norm for _, norm in nets.values()]
    lo = np.array([n.in_lo for n in norms], dtype=float)[..., None]
    hi = np.array([n.in_hi for n in norms], dtype=float)[..., None]
    olo, ohi = (np.array([getattr(n, a) for n in norms], dtype=float) for a in ("out_lo", "out_hi"))
    kmin, kmax = (np.array([getattr(n, a) for n in norms], dtype=float) for a in ("k_min", "k_max"))
    x = np.stack([np.asarray(e, dtype=float), np.asarray(edot, dtype=float)], axis=1)[..., None]  # (6, 2, 1)

    def evaluate() -> np.ndarray:
        h = 2.0 * (np.clip(x, lo, hi) - lo) / (hi - lo) - 1.0
        for i in range(len(W) - 1):
            h = np.tanh(W[i] @ h + b[i])
        y = (W[-1] @ h + b[-1])[:, 0, 0]
        return np.clip(olo + (y + 1.0) * 0.5 * (ohi - olo), kmin, kmax)

    return evaluate


#: the batched-nets baseline's name among the timed functions of :func:`bench_controllers`
_NETS = "(6 batched nets)"
#: Rounds of the controller-step timing: each controller (and the baseline) is timed this many
#: times, in turns, and its best round kept.
STEP_ROUNDS = 5


def bench_controllers(repeat: int) -> dict[str, Any]:
    """One ``update`` [µs] per controller at a mid-circle state, and the batched-nets baseline,
    timed in turns (:func:`gains.bench_nets.time_us_rounds`, :data:`STEP_ROUNDS` rounds)."""
    from gains.bench_nets import time_us_rounds
    from gains.compare_variants import Variant, build, variant_params
    from quadlink.reference import make_reference

    r = make_reference("thesis").sample(30.0)
    state = np.zeros(12)
    state[[0, 2, 4]] = np.asarray(r.pos) + 0.05
    fns: dict[str, Any] = {}
    for c in controllers():
        ctrl = build(Variant(c, c), CONTROL_RATE)
        t = [30.0]

        def step(ctrl: Any = ctrl, t: list[float] = t) -> None:
            t[0] += 1.0 / CONTROL_RATE
            ctrl.update(t[0], state, r)

        fns[c] = step
    out: dict[str, Any] = {}
    try:
        fns[_NETS] = batched_bp(np.full(6, 0.05), np.full(6, -0.1))
    except (ValueError, OSError) as exc:
        out["batched_nets_note"] = str(exc).splitlines()[0]
    us = time_us_rounds(fns, repeat, STEP_ROUNDS)
    out["batched_nets_us"] = us.pop(_NETS, float("nan"))
    out["step_us"] = us
    out["rounds"] = STEP_ROUNDS
    if "asmc" in us:
        out["asmc_law"] = variant_params(Variant("asmc", "asmc"), CONTROL_RATE).asmc.law
    return out


def controller_rows(r: dict[str, Any]) -> list[Row]:
    base = r["batched_nets_us"]
    rows = []
    for c, us in r["step_us"].items():
        target = TARGET_STEP_SMC_US if c in ("smc", "asmc") else TARGET_STEP_NN_US
        rows.append(
            Row(
                "controllers",
                f"controller step, {c}",
                us,
                "µs",
                "6 batched nets (numpy)",
                base,
                "µs",
                us / base,
                f"≤ {target:g} µs",
                us <= target,
                r.get("batched_nets_note", ""),
            )
        )
    return rows


# ----------------------------------------------------------------------------- training


def lm_jacobian(X: np.ndarray, W0: np.ndarray, b0: np.ndarray, W1: np.ndarray) -> np.ndarray:
    """Closed-form Jacobian (N × (4H+1)) of a 2-H-1 tanh network's output with respect to its
    parameters, ordered W0 (row-major), b0, W1, b1."""
    hidden = len(b0)
    h = np.tanh(X @ W0.T + b0)  # (N, H)
    g = (1.0 - h * h) * W1  # ∂out/∂(pre-activation), (N, H)
    J = np.empty((len(X), 4 * hidden + 1))
    J[:, 0 : 2 * hidden : 2] = g * X[:, :1]  # ∂/∂W0[:, 0]
    J[:, 1 : 2 * hidden : 2] = g * X[:, 1:2]  # ∂/∂W0[:, 1]
    J[:, 2 * hidden : 3 * hidden] = g  # ∂/∂b0
    J[:, 3 * hidden : 4 * hidden] = h  # ∂/∂W1
    J[:, 4 * hidden] = 1.0  # ∂/∂b1
    return J


def lm_anchor_epoch(X: np.ndarray, y: np.ndarray, hidden: int = 16, seed: int = 0) -> float:
    """Seconds of one analytic-Jacobian Levenberg–Marquardt epoch of a 2-H-1 tanh network in numpy:
    forward pass, the Jacobian in closed form (:func:`lm_jacobian`), JᵀJ and Jᵀe, one Cholesky solve
    of (JᵀJ + μI)δ = Jᵀe and one trial evaluation.  The anchor the project's trainer is measured by."""
    rng = np.random.default_rng(seed)
    W0, b0 = rng.normal(0, 0.5, (hidden, 2)), np.zeros(hidden)
    W1, b1 = rng.normal(0, 0.5, hidden), 0.0
    t0 = time.perf_counter()
    e = np.tanh(X @ W0.T + b0) @ W1 + b1 - y
    J = lm_jacobian(X, W0, b0, W1)
    A = J.T @ J
    L = np.linalg.cholesky(A + 1e-3 * np.eye(A.shape[0]))
    delta = np.linalg.solve(L.T, np.linalg.solve(L, J.T @ e))
    W0t = W0 - delta[: 2 * hidden].reshape(hidden, 2)
    b0t = b0 - delta[2 * hidden : 3 * hidden]
    W1t = W1 - delta[3 * hidden : 4 * hidden]
    _ = np.tanh(X @ W0t.T + b0t) @ W1t + (b1 - delta[-1]) - y  # trial evaluation
    return time.perf_counter() - t0


#: The training data sets ``quadlink train`` writes (not in git); the first one present has its
#: x-channel training split timed, otherwise a synthetic regression of the same shape.
DATASETS = tuple(Path(__file__).resolve().parent / "data" / n for n in ("digital.npz", "dataset.npz"))


def _training_data(n: int) -> tuple[np.ndarray, np.ndarray, str]:
    for path in DATASETS:
        if not path.is_file():
            continue
        try:
            from gains.dataset import load
            from gains.fit import fit_normalisation

            cd = load(path).channels["x"]
            if len(cd.y_train) >= n:
                norm = fit_normalisation(cd)
                return norm.inputs(cd.X_train[:n]), norm.targets(cd.y_train[:n]), f"{path.name}, channel x"
        except (ImportError, AttributeError, KeyError, OSError, ValueError):
            continue  # a data set of another format: time the synthetic one
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(n, 2))
    y = np.tanh(2 * X[:, 0]) * np.cos(X[:, 1]) + 0.1 * rng.standard_normal(n)
    return X, y, "synthetic (e, ė) → k regression of the training split's shape"


def bench_train(n: int) -> dict[str, Any]:
    """Seconds per BP and LM epoch (the project's trainers, one thread) and per anchor epoch."""
    import torch

    from gains.bp import BPConfig, train_bp
    from gains.lm import LMConfig, train_lm

    torch.set_num_threads(1)
    X, y, what = _training_data(n)
    Xv, yv = X[: max(n // 5, 10)], y[: max(n // 5, 10)]
    res: dict[str, Any] = {"n_train": n, "data": what}
    _, log = train_bp(X, y, Xv, yv, BPConfig(max_epochs=2, max_fail=100), seed=0)
    res["bp_epoch_s"] = log.seconds / max(log.epochs, 1)
    _, log = train_lm(X, y, Xv, yv, LMConfig(max_epochs=3, max_fail=100), seed=0)
    res["lm_epoch_s"] = log.seconds / max(log.epochs, 1)
    try:  # the trainer's six channels in one batched model, when it has one
        from gains.lm import train_lm_batched
    except ImportError:
        pass
    else:
        t0 = time.perf_counter()
        out = train_lm_batched(
            [X] * 6, [y] * 6, [Xv] * 6, [yv] * 6, LMConfig(max_epochs=3, max_fail=100), list(range(6))
        )
        epochs = max(log.epochs for _, log in out)
        res["lm6_epoch_s_per_net"] = (time.perf_counter() - t0) / max(epochs, 1) / 6
    lm_anchor_epoch(X[:1000], y[:1000])  # warm-up (BLAS)
    res["anchor_epoch_s"] = min(lm_anchor_epoch(X, y) for _ in range(2))
    res["training_report"] = training_report_minutes()
    res["training_jobs"] = training_jobs()
    return res


#: Where ``quadlink train`` reports live: the shipped weight sets, and gains/weights of older checkouts.
REPORT_ROOTS = (
    Path(__file__).resolve().parents[1] / "quadlink" / "control" / "weights",
    Path(__file__).resolve().parent / "weights",
)


def _shipped_reports() -> list[tuple[str, str, dict[str, Any]]]:
    """(set name, path relative to its root's parent, parsed report) of every readable report."""
    out = []
    for root in REPORT_ROOTS:
        for f in sorted(root.glob("**/report.json")):
            try:
                rep = json.loads(f.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(rep, dict):
                out.append((f.parent.name, str(f.relative_to(root.parent)), rep))
    return out


def training_jobs() -> dict[str, Any]:
    """Per shipped set and method, the job's seconds (one core each) and the epochs its networks
    ran (the shipped attempt's), from the reports: {"<set> <method>": {"seconds", "epochs"}}."""
    jobs: dict[str, Any] = {}
    for set_name, _, rep in _shipped_reports():
        for m, sec in rep.get("methods", {}).items():
            secs = sec.get("seconds")
            if isinstance(secs, (int, float)):
                epochs = [int(r.get("epochs", 0)) for r in sec.get("channels", {}).values()]
                jobs[f"{set_name} {m}"] = {"seconds": float(secs), "epochs": epochs}
    return jobs


def training_report_minutes() -> tuple[float, str, str] | None:
    """(wall minutes, which report, its LM settings "epochs E, attempts A") of the longest shipped
    ``quadlink train`` run that trained all three methods, from its ``report.json``
    (``provenance.wall_seconds``), when a shipped report has it."""
    best: tuple[float, str, str] | None = None
    for _, where, rep in _shipped_reports():
        wall = rep.get("provenance", {}).get("wall_seconds")
        if not isinstance(wall, (int, float)) or set(rep.get("methods", {})) < {"bp", "lm", "rbf"}:
            continue
        if best is None or wall / 60.0 > best[0]:
            o = rep["methods"]["lm"].get("options", {})
            settings = f"epochs {o.get('epochs', '?')}, attempts {o.get('max_attempts', '?')}"
            best = (wall / 60.0, where, settings)
    return best


def train_rows(r: dict[str, Any]) -> list[Row]:
    a = r["anchor_epoch_s"]
    rep = r.get("training_report")
    mins = rep[0] if rep else None
    rows = [
        Row(
            "train",
            f"BP epoch on {r['n_train']:,} samples",
            r["bp_epoch_s"],
            "s",
            "analytic-J LM epoch (numpy)",
            a,
            "s",
            r["bp_epoch_s"] / a,
            note=r["data"],
        ),
        *(
            [
                Row(
                    "train",
                    "LM epoch, six channels batched, per network",
                    r["lm6_epoch_s_per_net"],
                    "s",
                    "analytic-J LM epoch (numpy)",
                    a,
                    "s",
                    r["lm6_epoch_s_per_net"] / a,
                )
            ]
            if "lm6_epoch_s_per_net" in r
            else []
        ),
        Row(
            "train",
            f"LM epoch on {r['n_train']:,} samples",
            r["lm_epoch_s"],
            "s",
            "analytic-J LM epoch (numpy)",
            a,
            "s",
            r["lm_epoch_s"] / a,
        ),
    ]
    rows.append(
        Row(
            "train",
            "quadlink train --method all (shipped run)",
            mins if mins else float("nan"),
            "min",
            target=f"≤ {TARGET_TRAIN_MIN:g} min at the thesis settings (epochs 1000, attempts 3)",
            met=None if rep is None or rep[2] != "epochs 1000, attempts 3" else mins <= TARGET_TRAIN_MIN,
            note=(
                f"from {rep[1]} ({rep[2]}; not the thesis settings unless 1000/3)"
                if rep
                else "no training report with a wall time: not measured"
            ),  # fmt: skip
        )
    )
    return rows


# ----------------------------------------------------------------------------- physics


def physics_rows(p: dict[str, Any]) -> list[Row]:
    return [
        Row(
            "physics",
            "physics RK4 steps/s (numba kernel)",
            p["compiled_steps_per_s"],
            "steps/s",
            "same code in plain Python",
            p["python_steps_per_s"],
            "steps/s",
            p["speedup"],
            "real-time factor ≥ 50",
            p["realtime_factor"] >= 50,
            f"real-time factor {p['realtime_factor']:.0f}",
        ),
    ]


# ----------------------------------------------------------------------------- report


def _num(v: float, unit: str) -> str:
    if v != v:  # NaN
        return "—"
    if unit in ("cycles/s", "steps/s"):
        return f"{v:,.0f} {unit}"
    return f"{v:.3g} {unit}"


def format_rows(rows: list[Row], markdown: bool = False) -> str:
    """The rows as a text (or Markdown) table: figure, measured, baseline, ratio, target, met, note."""
    head = ["figure", "measured", "baseline (same run)", "ratio", "target", "met", "note"]
    body = []
    for r in rows:
        met = "—" if r.met is None else ("met" if r.met else "MISSED")
        base = f"{r.baseline_name}: {_num(r.baseline, r.baseline_unit)}" if r.baseline_name else "—"
        ratio = "—" if r.ratio != r.ratio else f"{r.ratio:.3g}"
        body.append([r.name, _num(r.value, r.unit), base, ratio, r.target or "—", met, r.note])
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in body]
        return "\n".join(lines)
    w = [max(len(h), *(len(row[i]) for row in body)) if body else len(h) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{x}}}" for x in w)
    return "\n".join([fmt.format(*head)] + [fmt.format(*row).rstrip() for row in body])


def _trajectory_s(m: dict[str, Any]) -> float | None:
    """Wall seconds of the flight's trajectory: from its first setpoint to its last (the ``.tlog``
    figures: ``cycles`` setpoints at ``cycles_per_s``), when the report has them."""
    n, cps = m.get("cycles"), m.get("cycles_per_s")
    if isinstance(n, int) and n > 1 and isinstance(cps, (int, float)) and cps > 0:
        return (n - 1) / float(cps)
    return None


def _scaled_fly_wall(m: dict[str, Any]) -> float | None:
    """The lockstep flight's wall time stated for FLIGHT_S [s] of flight: a shorter flight's
    trajectory time scaled up, its start and landing (which do not grow with the flight) as flown;
    None when the report lacks the wall time."""
    wall, secs = m.get("fly_wall_s"), m.get("flight_seconds")
    if not (isinstance(wall, (int, float)) and isinstance(secs, (int, float)) and secs > 0):
        return None
    scale = FLIGHT_S / float(secs)
    traj = _trajectory_s(m)
    if traj is None or traj > wall:
        return float(wall) * scale
    return float(wall) - traj + traj * scale


#: What ASMC's adaptive laws are called in the *why* (``[asmc] law`` of the controller parameters).
_ASMC_LAWS = {
    "tracking": "the leakage law k̄' = −ζ1·k̄ + ζ2·|s| of the digital preset",
    "thesis": "Eq. 4.71/4.79",
}


def _asmc_step_why(c: dict[str, Any], rows: list[Row]) -> str:
    """When the ASMC step misses its target: what it adds to the SMC step (the six gains' update,
    by the law the benchmarked ASMC flies: ``c["asmc_law"]``)."""
    smc, asmc = c["step_us"].get("smc"), c["step_us"].get("asmc")
    missed = any(r.part == "controllers" and r.met is False and r.name.endswith(", asmc") for r in rows)
    if not (missed and isinstance(smc, (int, float)) and isinstance(asmc, (int, float))):
        return ""
    law = c.get("asmc_law")
    by = f" by {_ASMC_LAWS.get(law, law)}" if law else ""
    return (
        f"**ASMC step.** {asmc:.1f} µs against {TARGET_STEP_SMC_US:g} µs: the SMC step ({smc:.1f} µs) and "
        f"the adaptation of the six gains{by}, {asmc - smc:.1f} µs more."
    )


def why_missed(report: dict[str, Any], rows: list[Row]) -> list[str]:
    """For each part with a missed target, one sentence of *why*, computed from this run's own
    figures (the floor each target sits on), never typed in."""
    missed = {r.part for r in rows if r.met is False}
    out: list[str] = []
    m = report.get("mavlink")
    if "mavlink" in missed and isinstance(m, dict):
        steps = FLIGHT_S * CONTROL_RATE
        pp = steps / m["ping_pong"]["cycles_per_s"]
        cps, fly = m.get("cycles_per_s"), _scaled_fly_wall(m)
        loop = isinstance(cps, (int, float)) and cps > 0
        out.append(
            f"**Lockstep flight.** Two Python processes exchanging the same MAVLink messages over UDP, "
            f"with no controller and no physics, need {pp:.1f} s for the {steps:,.0f} cycles of a "
            f"{FLIGHT_S:g} s flight (target {TARGET_FLIGHT_WALL_S:g} s). The flight adds the controller, "
            f"the physics and the logs to each cycle, in series (lockstep: each side waits for the other)"
            + (
                f": at its {cps:,.0f} cycles/s the {steps:,.0f} cycles take {steps / cps:.1f} s, "
                f"{steps / cps - pp:.1f} s more than the exchange alone ({1e6 / cps:.0f} µs a cycle "
                f"against the ping-pong's {pp / steps * 1e6:.0f} µs)"
                if loop
                else ""
            )
            + (
                f"; the flight's other {fly - steps / cps:.1f} s of wall ({fly:.1f} s in all) are its start "
                f"(the vehicle process, heartbeat, configuration, arming, the pre-stream) and its landing, "
                f"which do not grow with the flight."
                if loop and fly is not None
                else "."
            )
        )
    r = report.get("inprocess")
    c = report.get("controllers")
    if "inprocess" in missed and isinstance(r, dict):
        scale = FLIGHT_S / r["flight_seconds"]
        steps = FLIGHT_S * CONTROL_RATE
        phys = r["physics_s"] * scale
        smc_missed = any(x.part == "inprocess" and x.met is False and x.name.endswith(", smc") for x in rows)
        target, who = (
            (TARGET_INPROCESS_SMC_S, "SMC") if smc_missed else (TARGET_INPROCESS_S, "per-controller")
        )
        left = max((target - phys) / steps * 1e6, 0.0)
        split = r.get("split")
        tail = "."
        if isinstance(split, dict):
            us, who_split = split["us_per_step"], split["controller"]
            alone_us = c["step_us"].get(who_split) if isinstance(c, dict) else None
            alone = (
                f" (its step alone, one fixed state in a tight loop: {alone_us:.0f} µs)"
                if isinstance(alone_us, (int, float)) and math.isfinite(alone_us)
                else ""
            )
            untimed = r.get("run_s", {}).get(who_split)
            total = split["total_us"]
            against = ""
            if untimed:
                u = untimed * scale / steps * 1e6
                against = (
                    f", {100 * (total / u - 1):+.0f} % against the untimed run's {u:.0f} µs: the timing "
                    f"itself (the timers, their effect on the caches) is in the parts below"
                )
            tail = (
                f". Timed part by part (the fastest of {r.get('rounds', REPEATS)} timed runs, one in each "
                f"round of the untimed ones: {total:.0f} µs per step{against}), one {who_split.upper()} "
                f"step of the loop spends "
                f"{us['actuate']:.0f} µs in the vehicle's autopilot and physics (the port's actuate; "
                f"the physics alone, measured apart: {phys / steps * 1e6:.0f} µs), {us['controller']:.0f} µs "
                f"in the controller{alone}, {us['reference']:.0f} µs in the reference, {us['record']:.0f} µs "
                f"in the record, {us['hook']:.0f} µs in the run's step hook, {us['observe']:.0f} µs in "
                f"observe and {us['rest']:.0f} µs between these calls (the loop and the timers)."
            )
        out.append(
            f"**In-process runs.** The physics alone takes {phys:.2f} s of a {FLIGHT_S:g} s run "
            f"({phys / steps * 1e6:.0f} µs per control step: {round(1 / CONTROL_RATE / 1e-4)} RK4 steps of "
            f"1e-4 s), which leaves {left:.0f} µs per control step of the {target:g} s {who} "
            f"target for the controller, the reference, the record and the port together" + tail
        )
    if (
        "controllers" in missed
        and isinstance(c, dict)
        and c.get("batched_nets_us") == c.get("batched_nets_us")
    ):
        base = c["batched_nets_us"]
        smc = c["step_us"].get("smc")
        left = TARGET_STEP_NN_US - base
        out.append(
            f"**Controller steps.** Evaluating the six networks in one batched numpy computation (no "
            f"control law around it) takes {base:.0f} µs against the {TARGET_STEP_NN_US:g} µs target of a "
            f"whole NN controller step, which leaves {max(left, 0.0):.0f} µs for the cascade's laws"
            + (
                f"; those alone (the SMC step, no network) measure {smc:.0f} µs."
                if smc and math.isfinite(smc)
                else "."
            )
        )
    if "controllers" in missed and isinstance(c, dict) and (asmc_why := _asmc_step_why(c, rows)):
        out.append(asmc_why)
    t = report.get("train")
    if "train" in missed and isinstance(t, dict) and t.get("training_jobs") and t.get("training_report"):
        jobs = t["training_jobs"]
        total = sum(j["seconds"] for j in jobs.values())
        lm = {k: j for k, j in jobs.items() if k.endswith(" lm")}
        lm_s = sum(j["seconds"] for j in lm.values())
        epochs = [e for j in lm.values() for e in j["epochs"]]
        per = t.get("lm6_epoch_s_per_net")
        text = (
            f"**Training.** The shipped run's {len(jobs)} jobs (a set and a method each, one core each) "
            f"add up to {total / 60:.0f} min of one core, so 2 cores need at least {total / 120:.0f} min "
            f"(measured: {t['training_report'][0]:.0f} min wall, data flights included; target "
            f"{TARGET_TRAIN_MIN:g} min). The LM jobs are {100 * lm_s / total:.0f} % of it"
        )
        if epochs:
            text += (
                f": their networks ran {min(epochs)}–{max(epochs)} epochs (the reports' epoch column: "
                f"each to a stopping rule or the epoch cap)"
            )
        if isinstance(per, (int, float)) and math.isfinite(per):
            text += (
                f", and an LM epoch costs {per:.2f} s per network in this run (JᵀJ over "
                f"{t['n_train']:,} rows)"
            )
        out.append(text + ".")
    return out


def _run_part(name: str, fn: Any) -> Any:
    t0 = time.perf_counter()
    try:
        out = fn()
    except ModuleNotFoundError as exc:
        return f"skipped: {exc.name} not installed"
    except (RuntimeError, ValueError, OSError) as exc:
        return f"failed: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
    if isinstance(out, dict):
        out["bench_wall_s"] = time.perf_counter() - t0
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadlink bench", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short run (seconds instead of minutes)")
    p.add_argument("--json", metavar="FILE", help="write the numbers as JSON")
    p.add_argument("--md", metavar="FILE", help="write the report as Markdown (commit, versions, machine)")
    p.add_argument(
        "--train-samples", type=int, help=f"training samples (default {TRAIN_SPLIT:,}; quick 50,000)"
    )
    p.add_argument("--skip", default="", help=f"comma-separated parts to skip: {','.join(PARTS)}")
    p.add_argument(
        "--seconds",
        type=float,
        help=f"flight seconds of the lockstep and in-process rows (default {FLIGHT_S:g}; quick 10), "
        f"scaled to {FLIGHT_S:g} s",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    if skip - set(PARTS):
        print(
            f"quadlink bench: error: unknown part(s) {', '.join(sorted(skip - set(PARTS)))}", file=sys.stderr
        )
        return 2
    n_train = args.train_samples or (50_000 if args.quick else TRAIN_SPLIT)
    if n_train < 100:
        print("quadlink bench: error: --train-samples must be >= 100", file=sys.stderr)
        return 2
    flight = args.seconds or (10.0 if args.quick else FLIGHT_S)
    if not (flight >= 1.0 and flight == flight):
        print("quadlink bench: error: --seconds must be >= 1", file=sys.stderr)
        return 2
    report: dict[str, Any] = {
        "command": "quadlink bench" + (" " + shlex.join(argv) if argv else ""),
        "quick": args.quick,
        **provenance(),
    }
    from sim_vehicle.bench import bench_physics

    plan = {
        "physics": (lambda: bench_physics(2.0 if args.quick else 20.0), physics_rows),
        "mavlink": (lambda: bench_mavlink(flight), mavlink_rows),
        "inprocess": (lambda: bench_inprocess(flight), inprocess_rows),
        "controllers": (lambda: bench_controllers(200 if args.quick else 2000), controller_rows),
        "train": (
            lambda: (
                bench_train(n_train) if importlib.util.find_spec("torch") else "skipped: torch not installed"
            ),
            train_rows,
        ),
    }
    rows: list[Row] = []
    for name, (fn, to_rows) in plan.items():
        if name in skip:
            report[name] = "skipped (--skip)"
            continue
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        report[name] = _run_part(name, fn)
        if isinstance(report[name], dict):
            rows += to_rows(report[name])
        else:
            rows.append(Row(name, f"{name}: {report[name]}", float("nan"), ""))
    report["rows"] = [asdict(r) for r in rows]
    header = header_line(report)
    why = why_missed(report, rows)
    report["why_missed"] = why
    text = format_rows(rows)
    print(header)
    print(text)
    try:
        if args.json:
            Path(args.json).write_text(json.dumps(report, indent=2, default=float) + "\n")
        if args.md:
            Path(args.md).write_text(
                f"<!-- generated by `{report['command']}`; do not edit by hand -->\n\n"
                f"# quadlink bench\n\nCommand: `{report['command']}`\n\n{header}\n\n"
                "Each figure is measured against its baseline in the same run (the docstring of "
                "`gains/bench.py` says what each baseline is); the ratio is figure / baseline. The machine "
                "is shared: the load average shows how busy it was; ratios are steadier than absolute "
                "numbers.\n\n"
                + format_rows(rows, markdown=True)
                + "\n"
                + (
                    "\n## Why the missed targets are missed\n\nFrom the figures of this run:\n\n"
                    + "\n".join(f"* {w}" for w in why)
                    + "\n"
                    if why
                    else ""
                )
            )
    except OSError as exc:
        print(f"quadlink bench: error: cannot write output: {exc.strerror or exc}", file=sys.stderr)
        return 1
    failed = [k for k in PARTS if isinstance(report.get(k), str) and report[k].startswith("failed")]
    return 1 if failed else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
