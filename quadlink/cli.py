"""``quadlink`` command line: ``fly | demo | compare | train | bench``.

``fly`` and ``demo`` live here (numpy + pymavlink only).  ``compare``, ``train`` and ``bench`` are the
offline tools of the ``gains`` package; they are imported only when asked for
(``gains.compare:main(argv)``, ``gains.train:main(argv)``, ``gains.bench:main(argv)``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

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


def _add_flight_options(p: argparse.ArgumentParser, ctrl_default: str | None) -> None:
    from quadlink.control import controller_names

    p.add_argument(
        "--ctrl", choices=controller_names(), default=ctrl_default, help="controller (default: %(default)s)"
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
        "--vehicle", metavar="FILE", help="nominal-model TOML for the controller (default: Table 4.1)"
    )
    from quadlink.control import PRESET_NAMES

    p.add_argument("--preset", choices=PRESET_NAMES, default="digital", help="controller parameter set")
    p.add_argument(
        "--allow-unstable",
        action="store_true",
        help="fly even if the preset violates the discrete-time stability condition at --rate",
    )
    p.add_argument("--quiet", action="store_true", help="no status line, no table")


def build_parser() -> argparse.ArgumentParser:
    from quadlink.reference import REFERENCE_NAMES

    parser = argparse.ArgumentParser(
        prog="quadlink", description="SMC / adaptive SMC / NN-gain SMC flying a MAVLink quadrotor."
    )
    sub = parser.add_subparsers(dest="command", metavar="{fly,demo,compare,train,bench}")

    fly = sub.add_parser("fly", help="fly a trajectory over MAVLink (UDP)")
    _add_flight_options(fly, "asmc")
    fly.add_argument("--traj", choices=REFERENCE_NAMES, default="thesis", help="reference trajectory")
    fly.add_argument("--udp", type=_port, default=14550, help="UDP port to listen on (default: 14550)")
    fly.add_argument("--host", default="0.0.0.0", help="address to bind (default: 0.0.0.0)")
    fly.add_argument("--sysid", type=_sysid, help="vehicle system id (default: the first heartbeat's)")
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
        "--autopilot",
        choices=("sim", "px4", "ardupilot"),
        default="sim",
        help="mode numbers of the vehicle: sim-vehicle, PX4 (OFFBOARD) or ArduPilot (GUIDED_NOGPS); "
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
    _add_flight_options(demo, None)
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
    try:
        if args.command == "fly":
            from quadlink.fly import FlyConfig, fly

            cfg = FlyConfig.from_args(args)
            result = fly(cfg)
        else:
            from quadlink.demo import demo

            result = demo(args)
    except KeyboardInterrupt:
        print("quadlink: interrupted", file=sys.stderr)
        return 130
    if result.exit_code != 0:
        print(f"quadlink {args.command}: {result.message}", file=sys.stderr)
    return result.exit_code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
