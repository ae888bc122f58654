"""``quadlink`` command line: ``fly | demo | compare | train | bench``.

``fly`` and ``demo`` live here (numpy + pymavlink only; pyserial for serial links).  Exit codes of
``fly`` and ``demo``: 0 complete, 1 flight failed, 2 usage, 3 pre-flight gate refused, 4 abort
envelope → LAND, 130 SIGINT, 143 SIGTERM (docs/porting.md).  ``compare``, ``train`` and ``bench`` are the
offline tools of the ``gains`` package; they are imported only when asked for
(``gains.compare:main(argv)``, ``gains.train:main(argv)``, ``gains.bench:main(argv)``).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from quadlink import __version__
from quadlink.link.anchor import ANCHORS

OFFLINE_TOOLS = {
    "compare": ("gains.compare", "compare controllers in batch (in-process runs, tables, figures)"),
    "train": ("gains.train", "train the modulation-gain networks of chapter 5 (needs torch)"),
    "bench": ("gains.bench", "benchmarks: MAVLink cycles per second, controller cost per step"),
}


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return v


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 < v < 65536:
        raise argparse.ArgumentTypeError(f"port must be in 1..65535, got {v}")
    return v


def _sysid(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a system id: {text!r}") from None
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"system id must be in 1..255, got {v}")
    return v


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return v


def _fence(text: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected X_MIN,X_MAX,Y_MIN,Y_MAX,Z_MIN,Z_MAX, got {text!r}"
        ) from None
    if len(vals) != 6 or not all(v == v and abs(v) < float("inf") for v in vals):
        raise argparse.ArgumentTypeError(
            f"expected six finite numbers X_MIN,X_MAX,Y_MIN,Y_MAX,Z_MIN,Z_MAX, got {text!r}"
        )
    return vals


def _add_flight_options(p: argparse.ArgumentParser, ctrl_default: str | None, ctrl_help: str = "") -> None:
    from quadlink.control import PRESET_NAMES, controller_names

    p.add_argument(
        "--ctrl",
        choices=controller_names(),
        default=ctrl_default,
        help=f"controller (default: {ctrl_help or '%(default)s'})",
    )
    p.add_argument("--duration", type=_positive_float, help="flight time [s] (default: the trajectory's own)")
    p.add_argument("--rate", type=_positive_float, default=250.0, help="control rate [Hz] (default: 250)")
    p.add_argument(
        "--output",
        choices=("actuator", "attitude"),
        default="actuator",
        help="actuator: U1..U4 as SET_ACTUATOR_CONTROL_TARGET (full cascade here); "
        "attitude: desired attitude + thrust as SET_ATTITUDE_TARGET (vehicle's inner loop)",
    )
    p.add_argument(
        "--vehicle",
        metavar="FILE",
        help="airframe TOML for the controller's nominal model (default: Table 4.1)",
    )
    p.add_argument("--preset", choices=PRESET_NAMES, default="digital", help="controller parameter set")
    p.add_argument("--params", metavar="FILE", help="controller parameter TOML (instead of --preset)")
    p.add_argument(
        "--allow-unstable",
        action="store_true",
        help="fly even if the preset violates the discrete-time stability condition at --rate",
    )
    p.add_argument(
        "--anchor",
        choices=ANCHORS,
        help="fly the trajectory from where the vehicle stands and faces when offboard starts (start), "
        "or from the local origin facing north (origin); default: start on px4/ardupilot, origin on sim",
    )
    env = p.add_argument_group("abort envelope (crossing it switches the vehicle to LAND, exit 4; 0 = off)")
    env.add_argument(
        "--max-pos-error", type=_nonneg_float, metavar="M", help="position error limit [m] (default: 3)"
    )
    env.add_argument("--max-tilt", type=_nonneg_float, metavar="DEG", help="tilt limit [deg] (default: 60)")
    env.add_argument(
        "--max-alt",
        type=_nonneg_float,
        metavar="M",
        help="height above the anchor [m] (default: the trajectory's top + 2)",
    )
    env.add_argument(
        "--geofence",
        type=_fence,
        metavar="X0,X1,Y0,Y1,Z0,Z1",
        help="box the position must stay in [m], trajectory frame (x north/forward, y west/left, z up)",
    )
    p.add_argument("--quiet", action="store_true", help="no status line, no table, warnings only")
    p.add_argument("--no-plots", action="store_true", help="no PNGs in the log directory")
    p.add_argument(
        "--log-level",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="logging level on stderr (default: INFO, WARNING with --quiet)",
    )


def build_parser() -> argparse.ArgumentParser:
    from quadlink.profiles import PROFILE_NAMES
    from quadlink.reference import REFERENCE_NAMES

    parser = argparse.ArgumentParser(
        prog="quadlink", description="SMC / adaptive SMC / NN-gain SMC flying a MAVLink quadrotor."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="{fly,demo,compare,train,bench}")

    fly = sub.add_parser("fly", help="fly a trajectory over MAVLink (UDP, TCP or serial)")
    _add_flight_options(fly, "asmc")
    fly.add_argument("--traj", choices=REFERENCE_NAMES, default="thesis", help="reference trajectory")
    fly.add_argument(
        "--connect",
        metavar="URL",
        help="udpin:HOST:PORT (listen), udpout:HOST:PORT (send first), tcp:HOST:PORT, tcpin:HOST:PORT, "
        "/dev/DEVICE:BAUD or serial:/dev/DEVICE:BAUD (default: udpin:127.0.0.1:14550)",
    )
    fly.add_argument(
        "--udp", type=_port, metavar="PORT", help="short for --connect udpin:0.0.0.0:PORT (all interfaces)"
    )
    fly.add_argument(
        "--host", default="0.0.0.0", help="with --udp: the address to listen on (default: 0.0.0.0)"
    )
    fly.add_argument(
        "--sysid", type=_sysid, help="vehicle system id (default: the first autopilot heartbeat's)"
    )
    fly.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing: 64 hex digits or a passphrase")
    fly.add_argument("--log", metavar="DIR", help="write flight log (.npz, .tlog, PNGs, metrics) here")
    fly.add_argument("--lockstep", action="store_true", help="the vehicle is lockstep (default: detect)")
    fly.add_argument("--timeout", type=_positive_float, default=10.0, help="heartbeat wait [s] (default: 10)")
    fly.add_argument(
        "--lost-timeout",
        type=_positive_float,
        default=0.5,
        help="stop when telemetry is missing this long [s] (default: 0.5)",
    )
    fly.add_argument(
        "--health-timeout",
        type=_positive_float,
        default=10.0,
        help="wait this long for a valid attitude / local-position estimate [s] (default: 10)",
    )
    fly.add_argument(
        "--autopilot",
        choices=PROFILE_NAMES,
        default="sim",
        help="autopilot profile: sim-vehicle, PX4 (OFFBOARD) or ArduPilot Copter (GUIDED_NOGPS); "
        "px4/ardupilot need --output attitude (docs/porting.md)",
    )
    fly.add_argument(
        "--no-land",
        action="store_true",
        help="do not land at the end: switch the vehicle to its hold mode (sim-vehicle STANDBY, "
        "PX4 AUTO.LOITER, ArduPilot LOITER), where it holds its position and yaw, armed",
    )

    demo = sub.add_parser(
        "demo", help="start sim-vehicle --lockstep and fly the thesis trajectory (one command)"
    )
    _add_flight_options(demo, None, "almsmc, or asmc when its weights are not installed")
    demo.add_argument("--traj", choices=REFERENCE_NAMES, default="thesis", help="reference trajectory")
    demo.add_argument(
        "--log", metavar="DIR", default="demo_out", help="output directory (default: ./demo_out)"
    )
    demo.add_argument(
        "--vehicle-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="extra argument for sim-vehicle, e.g. --vehicle-arg=--disturbance=thesis (repeatable)",
    )

    for name, (_, text) in OFFLINE_TOOLS.items():
        sub.add_parser(name, help=text, add_help=False)
    return parser


def setup_logging(level: str | None, quiet: bool) -> None:
    """Log records of the flight path to stderr as ``quadlink: message``."""
    name = level or ("WARNING" if quiet else "INFO")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("quadlink: %(message)s"))
    root = logging.getLogger("quadlink")
    root.handlers[:] = [handler]
    root.setLevel(name)
    root.propagate = False


def _offline(name: str, argv: list[str]) -> int:
    module = OFFLINE_TOOLS[name][0]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (exc.name == module or module.startswith(exc.name + ".")):
            print(
                f"quadlink {name}: not available ({module} is not installed in this checkout)",
                file=sys.stderr,
            )
            return 2
        print(
            f"quadlink {name}: needs the Python package {exc.name!r}; try pip install -e '.[train]'",
            file=sys.stderr,
        )
        return 2
    entry = getattr(mod, "main", None)
    if entry is None:
        print(f"quadlink {name}: not available ({module} has no main(argv))", file=sys.stderr)
        return 2
    rc = entry(argv)
    return int(rc or 0)


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list and args_list[0] in OFFLINE_TOOLS:
        return _offline(args_list[0], args_list[1:])
    parser = build_parser()
    args = parser.parse_args(args_list)
    if args.command is None:
        parser.print_help()
        return 2
    setup_logging(args.log_level, args.quiet)
    try:
        if args.command == "fly":
            from quadlink.fly import FlyConfig, fly

            cfg = FlyConfig.from_args(args)
            result = fly(cfg)
        else:
            from quadlink.demo import demo

            result = demo(args)
    except KeyboardInterrupt:  # before or after the flight's own signal handling
        print("quadlink: interrupted", file=sys.stderr)
        return 130
    if result.exit_code != 0:
        print(f"quadlink {args.command}: {result.message}", file=sys.stderr)
    return result.exit_code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
