"""``quadlink demo``: start ``sim-vehicle --lockstep`` as a child process and fly it, in one command.

The vehicle runs as its own process (``python -m sim_vehicle``, the same interpreter), talking to this
one only over MAVLink on a free UDP port of 127.0.0.1 — the same path as ``quadlink fly`` against any
vehicle.  It always stops: at the end, on an error, on Ctrl-C or SIGTERM (handled like Ctrl-C), and —
on Linux, through ``PR_SET_PDEATHSIG`` — when this process dies without cleaning up (SIGKILL).
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import signal
import socket
import subprocess
import sys
import time
from typing import Any

from quadlink.fly import (
    EXIT_FLIGHT_FAILED,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    EXIT_USAGE,
    FlightError,
    FlyConfig,
    FlyResult,
    Interrupted,
    Outcome,
    build_controller,
    fly,
    interrupts_as_exceptions,
    load_model,
    prepare_log_dir,
    stopping,
)

log = logging.getLogger(__name__)

#: The demo's controller.  ALMSMC (chapter 5, LM-trained network gains) when its weights ship with
#: the package; otherwise :data:`FALLBACK_CONTROLLER` with a one-line notice.
DEMO_CONTROLLER = "almsmc"
FALLBACK_CONTROLLER = "asmc"
#: Wall seconds to wait for the child's first heartbeat (includes its start-up and JIT warm-up).
VEHICLE_START_TIMEOUT = 60.0
#: prctl option: deliver a signal to this process when its parent dies (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def vehicle_command(port: int, extra: list[str] | None = None) -> list[str]:
    """The child command line: ``python -m sim_vehicle --lockstep --out udp:127.0.0.1:PORT [extra]``."""
    return [
        sys.executable,
        "-m",
        "sim_vehicle",
        "--lockstep",
        "--out",
        f"udp:127.0.0.1:{port}",
        *(extra or []),
    ]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """In the child: SIGTERM when the parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def start_vehicle(cmd: list[str], log_file: Any) -> subprocess.Popen[Any]:
    """Start the vehicle child (its output into ``log_file``); it dies with this process on Linux."""
    pre = _die_with_parent if sys.platform.startswith("linux") else None
    return subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT, preexec_fn=pre
    )


def stop_process(proc: subprocess.Popen[Any], grace: float = 5.0) -> None:
    """Terminate a child process (SIGTERM, then SIGKILL after ``grace`` seconds)."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(grace)


def choose_controller(requested: str | None, preset: str, vehicle: str | None, out: Any) -> str:
    """The requested controller, else :data:`DEMO_CONTROLLER` if it can be built, else the fallback."""
    if requested is not None:
        return requested
    try:
        build_controller(DEMO_CONTROLLER, load_model(vehicle), preset)
        return DEMO_CONTROLLER
    except FlightError as exc:
        out.write(
            f"note: {DEMO_CONTROLLER.upper()} unavailable ({exc}); flying {FALLBACK_CONTROLLER.upper()}\n"
        )
        return FALLBACK_CONTROLLER


def demo(args: argparse.Namespace, out: Any = None) -> FlyResult:
    """Run the demo for parsed ``quadlink demo`` arguments; returns the flight's result."""
    out = out if out is not None else sys.stdout
    try:
        log_dir = prepare_log_dir(args.log)
        ctrl = choose_controller(args.ctrl, args.preset, args.vehicle, out)
    except FlightError as exc:
        return FlyResult(EXIT_USAGE, str(exc), outcome=Outcome.of(EXIT_USAGE, str(exc)))
    port = free_udp_port()
    cmd = vehicle_command(port, list(args.vehicle_arg))
    vehicle_log = log_dir / "vehicle.log"
    if not args.quiet:
        out.write(f"starting the vehicle: {' '.join(cmd[1:])}  (its output: {vehicle_log})\n")
    with interrupts_as_exceptions(), open(vehicle_log, "wb") as vlog:
        proc: subprocess.Popen[Any] | None = None
        try:
            proc = start_vehicle(cmd, vlog)
            cfg = FlyConfig.from_args(
                args,
                ctrl=ctrl,
                connect=f"udpin:127.0.0.1:{port}",
                log_dir=str(log_dir),
                lockstep=True,
                timeout=VEHICLE_START_TIMEOUT,
            )
            t0 = time.perf_counter()
            result = fly(cfg, out)
            if proc.poll() is not None and result.exit_code != 0:
                tail = vehicle_log.read_text(errors="replace").strip().splitlines()[-1:] or ["(no output)"]
                cause = f"the vehicle process exited with code {proc.returncode}: {tail[0]}"
                result = FlyResult(
                    EXIT_FLIGHT_FAILED,
                    cause,
                    record=result.record,
                    outcome=Outcome.of(EXIT_FLIGHT_FAILED, cause),
                )
            elif not args.quiet and result.exit_code == 0:
                out.write(f"demo done in {time.perf_counter() - t0:.1f} s; outputs in {log_dir}/\n")
            return result
        except Interrupted as exc:  # before or after the flight (during it, fly() handles it)
            code = EXIT_SIGTERM if exc.signum == signal.SIGTERM else EXIT_SIGINT
            cause = f"interrupted ({signal.Signals(exc.signum).name})"
            return FlyResult(code, cause, outcome=Outcome.of(code, cause))
        finally:
            stopping()  # nothing interrupts stopping the child
            if proc is not None:
                stop_process(proc)
