"""The vehicle's half of a lockstep control cycle, measured in one process (no sockets, no peer).

``python -m sim_vehicle.loopbench [--steps N] [--json FILE]`` feeds a :class:`VehicleServer` the
datagrams a lockstep companion sends — one SET_ACTUATOR_CONTROL_TARGET (or SET_ATTITUDE_TARGET)
per step, stamped as the contract says — through its real receive path (parse, checks, autopilot,
physics, telemetry reply, flush to a link whose send is a no-op), and times it in CPU time of this
process (``time.process_time``: other processes on a shared machine do not count, cache and clock
effects still do).  In the same run it times the physics alone (``Vehicle.step`` over one control
period) and the raw pymavlink parse + pack of the same messages, and prints each as a ratio:

* ``step / physics``: what the vehicle adds around the physics per cycle;
* ``step / pymavlink``: the vehicle's whole cycle against pymavlink doing only its own part of it
  (parse one setpoint, pack two state messages) — the floor of a MAVLink implementation in Python.

Medians of ``--repeats`` repeats of ``--steps`` steps each are reported (indicative: the lead
re-measures on a quiet machine).  The flight is a climb at a constant command, airborne throughout.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim_vehicle import telemetry  # noqa: E402
from sim_vehicle.dynamics import Vehicle  # noqa: E402
from sim_vehicle.links import parse_link  # noqa: E402
from sim_vehicle.params import SimConfig, VehicleParams  # noqa: E402
from sim_vehicle.server import ServerOptions, VehicleServer  # noqa: E402

ADDRESS = ("127.0.0.1", 9)


def _server() -> tuple[VehicleServer, mavlink.MAVLink]:
    params, config = VehicleParams(), SimConfig()
    vehicle = Vehicle(params, config)
    opts = ServerOptions(links=(parse_link(f"udp:{ADDRESS[0]}:{ADDRESS[1]}"),), lockstep=True)
    srv = VehicleServer(vehicle, params, config, opts)
    link = srv.links[0]
    link.send = lambda address, data: None  # type: ignore[method-assign]
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
    return srv, mav


def _pack(mav: mavlink.MAVLink, msg) -> bytes:
    buf = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return buf


def _setpoints(srv: VehicleServer, mav, output: str, n: int, thrust: float) -> list[bytes]:
    ms0 = telemetry.ms(srv.vehicle.t)
    step_ms = round(srv.table["SIM_LOCKSTEP_DT"] * 1000)
    out = []
    for i in range(n):
        stamp = ms0 + step_ms * i
        if output == "actuator":
            msg = mav.set_actuator_control_target_encode(stamp * 1000, 0, 1, 1, [0, 0, 0, thrust, 0, 0, 0, 0])
        else:
            msg = mav.set_attitude_target_encode(stamp, 1, 1, 0b111, [1.0, 0, 0, 0], 0, 0, 0, thrust)
        out.append(_pack(mav, msg))
    return out


def measure(output: str = "actuator", steps: int = 1000, repeats: int = 5) -> dict[str, float]:
    """Median CPU µs per lockstep cycle: the vehicle's (``step``), the physics alone and pymavlink's
    parse + pack of the same messages; and the two ratios."""
    srv, mav = _server()
    link = srv.links[0]
    thrust = 1.1 * 9.81 / srv.table["SIM_U1_MAX"] * 1.05
    now = time.monotonic()
    srv.handle_bytes(
        link, ADDRESS, _pack(mav, mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)), now
    )
    for sp in _setpoints(srv, mav, output, 5, 0.0):
        srv.handle_bytes(link, ADDRESS, sp, now)
    srv.handle_bytes(
        link, ADDRESS, _pack(mav, mav.command_long_encode(1, 1, 176, 0, 1, 1, 0, 0, 0, 0, 0)), now
    )
    period = srv.table["SIM_LOCKSTEP_DT"]
    phys = Vehicle(VehicleParams(), SimConfig())
    s = np.zeros(12)
    s[4] = 2.0
    phys.state = s
    u = np.array([1.1 * 9.81, 0.0, 0.0, 0.0])
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    sample = _setpoints(srv, mav, output, 1, thrust)[0]
    res: dict[str, list[float]] = {"step": [], "physics": [], "pymavlink": []}
    for _ in range(repeats):
        batch = _setpoints(srv, mav, output, steps, thrust)
        c0 = time.process_time()
        for d in batch:
            srv.handle_bytes(link, ADDRESS, d, time.monotonic())
        res["step"].append((time.process_time() - c0) / steps * 1e6)
        c0 = time.process_time()
        for _ in range(steps):
            phys.step(u, period)
        res["physics"].append((time.process_time() - c0) / steps * 1e6)
        c0 = time.process_time()
        for i in range(steps):
            parser.parse_buffer(sample)
            _pack(ref, ref.attitude_encode(i, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03))
            _pack(ref, ref.local_position_ned_encode(i, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03))
        res["pymavlink"].append((time.process_time() - c0) / steps * 1e6)
    med = {k: statistics.median(v) for k, v in res.items()}
    med["step/physics"] = med["step"] / med["physics"]
    med["step/pymavlink"] = med["step"] / med["pymavlink"]
    med["airborne"] = float(srv.vehicle.state[4] > 0.1)
    return med


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_vehicle.loopbench", description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=1000, help="lockstep cycles per repeat (default 1000)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats, median reported (default 5)")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args(argv)
    if args.steps < 10 or args.repeats < 1:
        print("loopbench: --steps must be >= 10 and --repeats >= 1", file=sys.stderr)
        return 2
    out = {}
    for output in ("actuator", "attitude"):
        r = measure(output, args.steps, args.repeats)
        out[output] = r
        print(
            f"{output:8s}: vehicle {r['step']:6.1f} us/cycle CPU; physics alone {r['physics']:6.1f} us "
            f"(ratio {r['step/physics']:.2f}); pymavlink parse+pack {r['pymavlink']:6.1f} us "
            f"(ratio {r['step/pymavlink']:.2f})"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2, sort_keys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
