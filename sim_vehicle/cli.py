"""``sim-vehicle``: run the simulated quadrotor as a MAVLink 2 endpoint (UDP, TCP or serial).

Every user mistake (bad flag, bad vehicle file, unusable address) ends in one line on stderr and a
non-zero exit status; SIGINT / SIGTERM end the run cleanly (the truth log is written) and print the
counters.  Progress and events go through ``logging`` (``--log-level``; ``--quiet`` = warnings only).
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import math
import os
import signal
import socket
import sys
from dataclasses import replace
from pathlib import Path

from sim_vehicle.links import LinkSpec, LinkSpecError, parse_link
from sim_vehicle.params import ConfigError, SimConfig, VehicleParams, auto_omega_max, load_vehicle_file

EXIT_USAGE = 2


def _positive(text: str) -> float:
    v = _finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def _nonneg(text: str) -> float:
    v = _finite(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def _fraction(text: str) -> float:
    v = _finite(text)
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text!r}")
    return v


def _sysid(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"must be in 1..255, got {v}")
    return v


def parse_endpoint(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``--bind``) → (IPv4 address, port)."""
    host, sep, port_s = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    try:
        port = int(port_s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad port in {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range in {text!r}")
    try:
        addr = socket.gethostbyname(host)
    except OSError:
        raise argparse.ArgumentTypeError(f"cannot resolve host {host!r}") from None
    return addr, port


def parse_out(text: str) -> LinkSpec:
    """An ``--out`` connection string (see :func:`sim_vehicle.links.parse_link`)."""
    try:
        return parse_link(text)
    except LinkSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_param(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` for ``--param``."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), _finite(value)


def parse_signing_key(text: str) -> bytes:
    """64 hex digits → the 32-byte key; anything else is a passphrase: SHA-256 of its UTF-8 bytes
    exactly as given, no stripping (MAVProxy's ``signing setup``).  The companion applies the same
    rule (``quadlink.link.signing_key_bytes``; tests/test_signing_rule.py)."""
    if not text:
        raise argparse.ArgumentTypeError("signing key must not be empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}")
    return tuple(_finite(p) for p in parts)  # type: ignore[return-value]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="sim-vehicle",
        description="Simulated quadrotor (thesis Eq. 3.39) speaking MAVLink 2, SITL style.",
    )
    ap.add_argument("--version", action="version", version=f"sim-vehicle {_version()}")
    link = ap.add_argument_group("link")
    link.add_argument(
        "--out",
        action="append",
        type=parse_out,
        metavar="URL",
        help="link, repeatable: udp:/udpout:HOST:PORT (send there), udpin:HOST:PORT, tcpin:HOST:PORT, "
        "tcp:HOST:PORT, [serial:]DEVICE:BAUD (default udp:127.0.0.1:14550)",
    )
    link.add_argument(
        "--bind",
        type=parse_endpoint,
        metavar="HOST:PORT",
        help="local address of the vehicle's main UDP socket (default: ephemeral port)",
    )
    link.add_argument("--sysid", type=_sysid, default=1, help="MAVLink system id (default 1)")
    link.add_argument(
        "--signing-key",
        type=parse_signing_key,
        metavar="HEX|PASSPHRASE",
        help="enable MAVLink 2 signing (64 hex digits, or a passphrase hashed with SHA-256)",
    )
    link.add_argument("--loss", type=_fraction, default=0.0, help="datagram loss fraction, each direction")
    link.add_argument("--latency", type=_nonneg, default=0.0, metavar="MS", help="one-way latency [ms]")
    link.add_argument("--jitter", type=_nonneg, default=0.0, metavar="MS", help="latency jitter ± [ms]")
    pers = ap.add_argument_group("autopilot")
    pers.add_argument(
        "--personality",
        choices=("sim", "px4", "ardupilot"),
        default="sim",
        help="how the vehicle presents itself: sim-vehicle's own, PX4's or ArduCopter's modes, "
        "parameters and companion rules (docs/vehicle.md; default sim)",
    )
    pers.add_argument(
        "--param",
        action="append",
        type=parse_param,
        default=[],
        metavar="NAME=VALUE",
        help="set a vehicle parameter at start, repeatable (e.g. SYSID_ENFORCE=1)",
    )
    pers.add_argument(
        "--fail",
        action="append",
        choices=("estimate", "mode-confirm"),
        default=[],
        help="fault injection (test aid), repeatable: estimate = never a valid position estimate; "
        "mode-confirm = mode changes are acknowledged but not made",
    )
    pers.add_argument(
        "--max-stream-rate",
        type=_positive,
        metavar="HZ",
        help="cap every telemetry stream at HZ (simulated time), like a UART-bound autopilot",
    )
    pers.add_argument(
        "--truth-log", metavar="FILE.npz", help="write the true state at exit (also on SIGTERM)"
    )
    clk = ap.add_argument_group("clock")
    clk.add_argument("--speedup", type=_positive, default=1.0, help="simulated seconds per wall second")
    clk.add_argument("--lockstep", action="store_true", help="advance SIM_LOCKSTEP_DT per received setpoint")
    clk.add_argument("--dt", type=_positive, help="physics step [s] (default 1e-4)")
    clk.add_argument(
        "--duration",
        type=_positive,
        metavar="S",
        help="exit after S simulated seconds (wall seconds with --lockstep)",
    )
    phys = ap.add_argument_group("vehicle and environment")
    phys.add_argument(
        "--vehicle", metavar="FILE", help="TOML vehicle file ([airframe], [truth], [sim] tables)"
    )
    phys.add_argument("--disturbance", choices=("none", "thesis"), help="lumped matched disturbance")
    phys.add_argument("--wind", type=_nonneg, metavar="SPEED", help="mean wind speed [m/s]")
    phys.add_argument("--wind-dir", type=_finite, metavar="DEG", help="direction the wind blows from [deg]")
    phys.add_argument(
        "--turbulence", choices=("none", "light", "moderate", "severe"), help="Dryden turbulence"
    )
    phys.add_argument("--gusts", action="store_true", default=None, help="add discrete gusts")
    phys.add_argument("--mass-scale", type=_positive, help="true mass = nominal × scale")
    phys.add_argument("--inertia-scale", type=_positive, help="true inertia = nominal × scale")
    phys.add_argument("--sensor-noise", type=_nonneg, help="telemetry noise scale (0 = exact)")
    phys.add_argument("--ideal-actuators", action="store_true", default=None, help="no rotor limits")
    phys.add_argument("--motor-tau", type=_nonneg, metavar="S", help="first-order motor lag [s] (0 = off)")
    phys.add_argument("--seed", type=int, help="seed of every random source (default 0)")
    phys.add_argument("--home", type=_home, metavar="LAT,LON,ALT", help="home for GLOBAL_POSITION_INT")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors and the exit counters")
    ap.add_argument(
        "--log-level", choices=("debug", "info", "warning", "error"), help="logging level (default info)"
    )
    return ap


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("quadlink")
    except Exception:
        from sim_vehicle import __version__

        return __version__


def build_config(args: argparse.Namespace) -> tuple[VehicleParams, SimConfig]:
    """Vehicle file (if any) overridden by flags.  Raises ConfigError."""
    params, config = load_vehicle_file(args.vehicle) if args.vehicle else (VehicleParams(), SimConfig())
    pv = {
        "mass_scale": args.mass_scale,
        "inertia_scale": args.inertia_scale,
        "ideal_actuators": args.ideal_actuators,
        "motor_tau": args.motor_tau,
    }
    pv = {k: v for k, v in pv.items() if v is not None}
    if pv:
        if abs(params.omega_max - auto_omega_max(params.mass, params.g, params.b)) < 1e-9:
            pv["omega_max"] = 0.0  # keep "automatic" Ω_max automatic after a mass change
        params = replace(params, **pv)
    sv = {
        "dt": args.dt,
        "seed": args.seed,
        "disturbance": args.disturbance,
        "wind_speed": args.wind,
        "wind_dir_deg": args.wind_dir,
        "turbulence": args.turbulence,
        "gusts": args.gusts,
        "sensor_noise": args.sensor_noise,
    }
    if args.home is not None:
        sv.update(home_lat=args.home[0], home_lon=args.home[1], home_alt=args.home[2])
    sv = {k: v for k, v in sv.items() if v is not None}
    if sv:
        config = replace(config, **sv)
    return params, config


def _terminate(_signum, _frame) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    import importlib.util

    if importlib.util.find_spec("numba") is None:  # the flight-side install (`pip install quadlink`)
        print("sim-vehicle: the simulator needs numba: pip install 'quadlink[sim]'", file=sys.stderr)
        return 2
    # Until the server installs its own handlers, SIGINT / SIGTERM end start-up quietly (also when
    # the process was started with SIGINT ignored, as background jobs of a shell are).
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, _terminate)
    args = build_parser().parse_args(argv)
    level = args.log_level or ("warning" if args.quiet else "info")
    logging.basicConfig(level=level.upper(), format="sim-vehicle: %(message)s", stream=sys.stdout)
    try:
        params, config = build_config(args)
        from sim_vehicle.impairment import ImpairmentConfig
        from sim_vehicle.server import ServerOptions, VehicleServer, print_counters

        if args.truth_log is not None:
            parent = Path(args.truth_log).resolve().parent
            if not parent.is_dir() or not os.access(parent, os.W_OK):
                raise ConfigError(f"--truth-log: cannot write into {parent}")
        if args.lockstep and args.personality != "sim":
            raise ConfigError(f"--lockstep is a simulator feature: not with --personality {args.personality}")
        options = ServerOptions(
            sysid=args.sysid,
            links=tuple(args.out) if args.out else (parse_link("udp:127.0.0.1:14550"),),
            bind=args.bind,
            speedup=args.speedup,
            lockstep=args.lockstep,
            signing_key=args.signing_key,
            impairment=ImpairmentConfig(args.loss, args.latency, args.jitter),
            seed=config.seed,
            duration=args.duration,
            quiet=args.quiet,
            personality=args.personality,
            faults=frozenset(args.fail),
            max_stream_rate=args.max_stream_rate,
            truth_log=args.truth_log,
            params=tuple(args.param),
        )
        from sim_vehicle.dynamics import Vehicle

        vehicle = Vehicle(params, config)
        server = VehicleServer(vehicle, params, config, options)
    except ConfigError as exc:
        print(f"sim-vehicle: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"sim-vehicle: error: cannot open a link: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    counters = server.run()
    print_counters(counters)
    return 0


if __name__ == "__main__":
    sys.exit(main())
