"""``quadlink bench``: every speed figure of the project, each against a baseline measured in the same run.

    quadlink bench [--quick] [--json FILE] [--md FILE] [--train-samples N] [--skip physics,nets,mavlink,train]

* physics: RK4 steps per second at dt = 1e-4 s of the numba kernel vs the same model in plain
  Python (``sim_vehicle.bench.bench_physics``);
* controllers: one ``CascadeController.update`` [µs] for each controller, and the six network
  gains evaluated with numpy (flight side) vs the same networks in torch (``gains.bench_nets``);
* MAVLink loop: a ``quadlink demo`` flight (sim-vehicle ``--lockstep`` child, real UDP on
  127.0.0.1, ASMC) — lockstep control cycles per second and round-trip latency percentiles
  (setpoint sent → fresh ATTITUDE + LOCAL_POSITION_NED parsed), read from the flight's own
  ``.tlog`` stamps — vs raw pymavlink pack + parse of the same four messages in one process, the
  floor for this stack;
* training: seconds per BP and per LM epoch on ``--train-samples`` samples (default 700,000 =
  the 70 % training split of the 1,000,000-sample dataset): the x channel's split of
  ``gains/data/dataset.npz`` when ``quadlink train`` has written it, else a synthetic (e, ė) → k
  regression of the same shape (an epoch's cost depends on the sample count and the network, not
  on the values); LM's epoch against BP's.

Torch parts are skipped with a notice when torch is not installed, network parts when the shipped
weights are missing.  ``--md`` writes the printed report with the date and the machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import json
import os
import platform
import shlex
import struct
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

PARTS: tuple[str, ...] = ("physics", "nets", "mavlink", "train")
TRAIN_SPLIT = 700_000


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
    have been parsed (what ``MavlinkPort.observe`` waits for).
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


def raw_pack_parse(cycles: int) -> dict[str, Any]:
    """The floor: one cycle = pack SET_ACTUATOR_CONTROL_TARGET (companion) and parse it (vehicle),
    pack ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED (vehicle) and parse them (companion);
    pymavlink, MAVLink 2, one process, no sockets.  Returns cycles/s (best of 3) and the per-cycle
    time percentiles."""
    from pymavlink.dialects.v20 import common as mavlink

    comp = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    controls = [0.01, -0.02, 0.0, 0.55, 0.0, 0.0, 0.0, 0.0]

    def cycle(k: int) -> None:
        up = comp.set_actuator_control_target_encode(k * 4000, 0, 1, 1, controls).pack(comp)
        veh.parse_buffer(up)
        ms = k * 4
        down = (
            veh.attitude_encode(ms, 0.01, -0.02, 0.3, 0.001, 0.002, 0.003).pack(veh)
            + veh.attitude_quaternion_encode(
                ms, 0.99, 0.01, 0.01, 0.1, 0.001, 0.002, 0.003, [0, 0, 0, 0]
            ).pack(veh)
            + veh.local_position_ned_encode(ms, 1.0, -2.0, -2.0, 0.1, 0.2, -0.01).pack(veh)
        )
        comp.parse_buffer(down)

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


def bench_mavlink(seconds: float) -> dict[str, Any]:
    """A ``quadlink demo`` flight of ``seconds`` (ASMC, lockstep, 250 Hz) and the raw floor."""
    from gains.sweep import demo_args
    from quadlink.demo import demo

    with tempfile.TemporaryDirectory(prefix="quadlink-bench-") as tmp:
        args = demo_args("asmc", seconds, 250.0, "digital", tmp, ["--quiet"])
        result = demo(args, out=io.StringIO())
        if result.exit_code != 0:
            raise RuntimeError(f"MAVLink flight failed: {result.message}")
        stats = loop_stats(read_tlog(Path(tmp) / "flight.tlog"))
    floor = raw_pack_parse(min(stats["cycles"], 5000))
    stats.update(
        flight_seconds=seconds,
        controller="asmc",
        raw=floor,
        cycles_ratio=stats["cycles_per_s"] / floor["cycles_per_s"],
        rtt_over_raw_p50=stats["rtt_us"]["p50"] / floor["cycle_us"]["p50"],
    )
    return stats


# ----------------------------------------------------------------------------- report


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "system": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "loadavg_1_5_15": [round(x, 2) for x in load],
    }


def format_report(r: dict[str, Any]) -> str:
    lines = []
    p = r.get("physics")
    lines.append("physics (RK4, dt 1e-4 s, all disturbances on)")
    if isinstance(p, dict):
        lines += [
            f"  numba kernel        {p['compiled_steps_per_s']:14,.0f} steps/s  "
            f"({p['us_per_step']:.2f} µs/step, "
            f"real-time factor {p['realtime_factor']:.0f}x)",
            f"  plain-Python RK4    {p['python_steps_per_s']:14,.0f} steps/s",
            f"  ratio               {p['speedup']:14.1f} x",
        ]
    else:
        lines.append(f"  {p}")
    n = r.get("nets")
    lines.append("controllers (one CascadeController.update; network gains numpy vs torch)")
    if isinstance(n, dict):
        for name, us in n["controller_step_us"].items():
            lines.append(f"  {name:<16} step {us:8.1f} µs")
        for m in n["gain_eval_us"]:
            lines.append(
                f"  6 {m.upper():<3} gains      numpy {n['gain_eval_us'][m]:8.1f} µs   "
                f"torch {n['torch_eval_us'][m]:8.1f} µs"
                f"   torch/numpy {n['torch_over_numpy'][m]:6.2f} x"
            )
    else:
        lines.append(f"  {n}")
    m = r.get("mavlink")
    lines.append("MAVLink loop (lockstep sim-vehicle child, UDP 127.0.0.1, ASMC at 250 Hz)")
    if isinstance(m, dict):
        rt, raw = m["rtt_us"], m["raw"]
        lines += [
            f"  lockstep loop       {m['cycles_per_s']:10,.0f} cycles/s over {m['cycles']} cycles "
            f"({m['cycles_per_s'] * 0.004:.1f}x real time)",
            f"  round trip          p50 {rt['p50']:7.0f} µs   p90 {rt['p90']:7.0f} µs   "
            f"p99 {rt['p99']:7.0f} µs",
            f"  raw pack+parse      {raw['cycles_per_s']:10,.0f} cycles/s, "
            f"p50 {raw['cycle_us']['p50']:.0f} µs per cycle",
            f"  ratio               loop/raw cycles {m['cycles_ratio']:.3f}; round trip p50 / raw cycle "
            f"{m['rtt_over_raw_p50']:.1f} x",
        ]
    else:
        lines.append(f"  {m}")
    t = r.get("train")
    lines.append("training (one thread)")
    if isinstance(t, dict):
        lines += [
            f"  samples             {t['n_train']:,} ({t['data']})",
            f"  BP epoch            {t['bp_epoch_s']:8.3f} s",
            f"  LM epoch            {t['lm_epoch_s']:8.3f} s   ({t['lm_solves_per_epoch']:.1f} solves/epoch)",
            f"  ratio               LM/BP {t['lm_over_bp']:.2f} x",
        ]
    else:
        lines.append(f"  {t}")
    return "\n".join(lines)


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


def _nets(repeat: int) -> Any:
    if importlib.util.find_spec("torch") is None:
        return "skipped: torch not installed"
    from gains.bench_nets import bench_networks
    from quadlink.control.networks import WeightsError

    try:
        return bench_networks(repeat=repeat, training=False)
    except WeightsError as exc:
        return f"skipped: {exc}"


#: The training data set ``quadlink train`` writes (not in git); its x-channel training split is
#: timed when it is there, otherwise a synthetic regression of the same shape.
DATASET = Path(__file__).resolve().parent / "data" / "digital.npz"


def _train_real(path: Path, n: int) -> dict[str, Any]:
    """Seconds per BP and LM epoch on the first ``n`` samples of the x channel's training split."""
    import torch

    from gains.bp import BPConfig, train_bp
    from gains.dataset import load
    from gains.fit import fit_normalisation
    from gains.lm import LMConfig, train_lm

    cd = load(path).channels["x"]
    if len(cd.y_train) < n:
        raise ValueError(f"{path} has {len(cd.y_train)} training samples, fewer than {n}")
    norm = fit_normalisation(cd)
    X, y = norm.inputs(cd.X_train[:n]), norm.targets(cd.y_train[:n])
    Xv, yv = norm.inputs(cd.X_val), norm.targets(cd.y_val)
    res: dict[str, Any] = {"n_train": n, "threads": torch.get_num_threads()}
    _, log = train_bp(X, y, Xv, yv, BPConfig(max_epochs=5, max_fail=100), seed=0)
    res["bp_epoch_s"] = log.seconds / log.epochs
    _, log = train_lm(X, y, Xv, yv, LMConfig(max_epochs=3, max_fail=100), seed=0)
    res["lm_epoch_s"] = log.seconds / max(log.epochs, 1)
    res["lm_solves_per_epoch"] = float(log.extra["solves"]) / max(log.epochs, 1)
    res["data"] = f"{path.name}, channel x, training split"
    return res


def _train(n: int) -> Any:
    if importlib.util.find_spec("torch") is None:
        return "skipped: torch not installed"
    if DATASET.is_file():
        r = _train_real(DATASET, n)
    else:
        from gains.bench_nets import _bench_training

        r = _bench_training(n)
        r["data"] = (
            "synthetic (e, ė) → k regression of the training split's shape; gains/data/digital.npz absent"
        )
    r["lm_over_bp"] = r["lm_epoch_s"] / r["bp_epoch_s"]
    return r


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadlink bench", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short run (seconds instead of minutes)")
    p.add_argument("--json", metavar="FILE", help="write the numbers as JSON")
    p.add_argument("--md", metavar="FILE", help="write the report as Markdown with the date and the machine")
    p.add_argument(
        "--train-samples", type=int, help=f"training samples (default {TRAIN_SPLIT:,}; quick 50,000)"
    )
    p.add_argument("--skip", default="", help=f"comma-separated parts to skip: {','.join(PARTS)}")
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
    try:
        import torch

        torch.set_num_threads(1)
    except ModuleNotFoundError:
        pass
    started = datetime.now(UTC)
    report: dict[str, Any] = {
        "date_utc": started.strftime("%Y-%m-%d %H:%M"),
        "machine": _machine(),
        "command": "quadlink bench" + (" " + shlex.join(argv) if argv else ""),
        "quick": args.quick,
    }
    from sim_vehicle.bench import bench_physics

    plan = {
        "physics": lambda: bench_physics(2.0 if args.quick else 20.0),
        "nets": lambda: _nets(200 if args.quick else 2000),
        "mavlink": lambda: bench_mavlink(3.0 if args.quick else 20.0),
        "train": lambda: _train(n_train),
    }
    for name, fn in plan.items():
        if name in skip:
            report[name] = "skipped (--skip)"
            continue
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        report[name] = _run_part(name, fn)
    text = format_report(report)
    mach = report["machine"]
    header = (
        f"{report['date_utc']} UTC, {mach['cpu']}, {mach['cores']} cores, {mach['system']}, "
        f"Python {mach['python']}; "
        f"load average at start {mach['loadavg_1_5_15']}"
    )
    print(header)
    print(text)
    try:
        if args.json:
            Path(args.json).write_text(json.dumps(report, indent=2, default=float) + "\n")
        if args.md:
            Path(args.md).write_text(
                f"<!-- generated by `{report['command']}`; do not edit by hand -->\n\n"
                f"# quadlink bench\n\nCommand: `{report['command']}`\n\n{header}\n\n"
                "Every figure is measured against its baseline in the same run (docstring of "
                "`gains/bench.py`). The machine is shared: the load average shows how busy it was; the "
                "ratios are more stable than "
                "the absolute numbers.\n\n```\n" + text + "\n```\n"
            )
    except OSError as exc:
        print(f"quadlink bench: error: cannot write output: {exc.strerror or exc}", file=sys.stderr)
        return 1
    failed = [k for k in PARTS if isinstance(report.get(k), str) and report[k].startswith("failed")]
    return 1 if failed else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
