"""One MAVLink flight (``quadlink fly``): the sequence, its gates, the envelope and the outcome.

MAVSDK-Python's offboard shape — connection string, wait for health, arm, pre-stream, offboard,
fly, stop — with a pre-flight gate at every step (each refusal is one line and exit code 3):

1. open the link (``--connect URL``, :mod:`quadlink.link.endpoint`) and wait for the vehicle's
   HEARTBEAT (gate: heartbeat);
2. refuse an airborne vehicle (the trajectory starts on the ground);
3. the autopilot profile (:mod:`quadlink.profiles`) prepares the connection — telemetry at
   ``--rate``, actuator scales and lockstep (sim only) — and checks the parameters the output mode
   relies on (gate: parameters; e.g. ArduPilot GUID_OPTIONS bit 3);
4. wait until the vehicle's attitude and local-position estimate is valid (gate: health);
5. stream idle setpoints for :data:`PRESTREAM_S` of vehicle time, measuring the telemetry rate
   (gate: ≥ :data:`RATE_GATE` × ``--rate``, else the discrete-time stability check at the
   measured rate);
6. arm and switch to the offboard mode in the profile's order, each confirmed by HEARTBEAT
   (gate: mode confirmed);
7. fix the anchor (``--anchor start``: the pose now) and fly the reference with
   :func:`quadlink.loop.run`, checking the vehicle monitor (:mod:`quadlink.link.monitor`) and the
   abort envelope (:mod:`quadlink.link.envelope`) after every step;
8. hand over to the vehicle's LAND and watch it to touchdown and disarm (``--no-land``: its hold
   mode instead).

Anything going wrong ends the flight with LAND where that is still possible, and an exit code naming
the cause: 0 complete, 1 flight failed (vehicle failure, vehicle lost, link), 2 usage, 3 pre-flight
gate refused, 4 abort envelope → LAND, 130 SIGINT, 143 SIGTERM.  The outcome is in ``metrics.json``
and the flight.npz meta (``"outcome": {"status", "cause", "exit_code"}``).  Times are the vehicle's.
"""

from __future__ import annotations

import contextlib
import inspect
import logging
import math
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from quadlink import link
from quadlink.link.codec import mavlink
from quadlink.link.monitor import DONE, FLYING, LANDING, STARTING, VehicleMonitor
from quadlink.loop import run
from quadlink.model import ModelFileError, NominalModel
from quadlink.profiles import (
    PROFILE_NAMES,
    AutopilotProfile,
    Context,
    GateRefusedError,
    Preparation,
    get_profile,
)
from quadlink.record import FlightRecord

log = logging.getLogger(__name__)

#: Vehicle-time length of the setpoint stream before the switch to OFFBOARD [s] (PX4 enables
#: offboard only after more than 1 s of setpoints, docs.px4.io "Offboard Mode").
PRESTREAM_S = 1.2
#: Vehicle-time limit for the LAND phase beyond the descent itself [s].
LAND_MARGIN_S = 10.0
#: The telemetry-rate gate: the measured rate must reach this fraction of ``--rate``.
RATE_GATE = 0.8
#: Default abort envelope: position error [m], tilt [deg]; the altitude limit defaults to the
#: trajectory's highest point plus ALT_MARGIN_M.
DEFAULT_MAX_POS_ERROR = 3.0
DEFAULT_MAX_TILT_DEG = 60.0
ALT_MARGIN_M = 2.0

EXIT_OK, EXIT_FLIGHT_FAILED, EXIT_USAGE, EXIT_REFUSED, EXIT_ABORTED = 0, 1, 2, 3, 4
EXIT_SIGINT, EXIT_SIGTERM = 130, 143
#: Outcome status of each exit code (``metrics.json`` "outcome").
STATUS = {
    EXIT_OK: "complete",
    EXIT_FLIGHT_FAILED: "failed",
    EXIT_USAGE: "usage_error",
    EXIT_REFUSED: "refused",
    EXIT_ABORTED: "aborted",
    EXIT_SIGINT: "interrupted",
    EXIT_SIGTERM: "terminated",
}


class FlightError(RuntimeError):
    """A user-facing, one-line usage failure (bad option value, bad file): exit 2."""


class FlightFailedError(RuntimeError):
    """The vehicle or the link failed during the flight: exit 1."""


class EnvelopeAbortError(RuntimeError):
    """The state left the abort envelope: LAND, exit 4."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM during a flight (``signum`` says which)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@dataclass(frozen=True)
class Outcome:
    """How a flight ended: ``status`` (:data:`STATUS`), one-line ``cause``, process ``exit_code``."""

    status: str
    cause: str
    exit_code: int

    @classmethod
    def of(cls, exit_code: int, cause: str) -> Outcome:
        return cls(STATUS[exit_code], cause, exit_code)

    def as_dict(self) -> dict[str, Any]:
        return {"status": self.status, "cause": self.cause, "exit_code": self.exit_code}


# ---------------------------------------------------------------------------- signals
class _SignalState:
    """Process-wide: whether a stop is in progress (a second signal then only says so)."""

    stopping = False
    ignored = 0


@contextlib.contextmanager
def interrupts_as_exceptions() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` (SIGTERM as systemd, docker and ``timeout``
    send it, handled like Ctrl-C) until :func:`stopping` — after that a further signal is counted
    and logged, never raised, so nothing can interrupt the landing command or the log being
    written.  Only in the main thread (signals are delivered there); elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        if _SignalState.stopping:
            _SignalState.ignored += 1
            log.warning("%s received while stopping: finishing the stop first", signal.Signals(signum).name)
            return
        _SignalState.stopping = True
        raise Interrupted(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    was_stopping = _SignalState.stopping
    _SignalState.ignored = 0
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _SignalState.stopping = was_stopping


def stopping() -> None:
    """From now on signals do not interrupt (the flight is stopping and writing its log)."""
    _SignalState.stopping = True


# ---------------------------------------------------------------------------- configuration
def prepare_log_dir(path: str | Path) -> Path:
    """Create the log directory ``path`` (and parents) and check it is writable; :class:`FlightError`
    with one line otherwise (``--log`` naming a file, a read-only place, ...)."""
    d = Path(path)
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / ".quadlink-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise FlightError(f"cannot use log directory {d}: {exc.strerror or _one_line(exc)}") from None
    return d


@dataclass
class FlyConfig:
    """Options of one MAVLink flight (the ``quadlink fly`` flags).

    ctrl controller name; traj reference name; duration [s] (None → the reference's own);
    rate control rate [Hz]; connect connection string (``udpin:…``, ``udpout:…``, ``tcp:…``,
    ``tcpin:…``, ``/dev/X:BAUD``); udp/host the short form ``udpin:HOST:UDP`` (host default 0.0.0.0);
    neither → :data:`quadlink.link.DEFAULT_URL`; output "actuator" | "attitude"; vehicle nominal-model
    TOML (None → Table 4.1); preset "digital" | "thesis"; params controller-parameter TOML (overrides
    the preset); signing_key text (:func:`quadlink.link.signing_key_bytes`); log_dir; lockstep True
    (force) or None (detect, sim only); timeout [s] for the first heartbeat; lost_timeout [s] of wall
    time without fresh telemetry; health_timeout [s] for a valid estimate; sysid of the vehicle
    (None → the first autopilot heartbeat); autopilot profile name; anchor "start" | "origin" (None →
    the profile's default); max_pos_error [m], max_tilt [deg], max_alt [m above the anchor] (None →
    default, 0 → off), geofence (x_min, x_max, y_min, y_max, z_min, z_max) [m, anchor frame]; land
    at the end; allow_unstable; quiet: no status output; plots: PNGs in the log.
    """

    ctrl: str = "asmc"
    traj: str = "thesis"
    duration: float | None = None
    rate: float = 250.0
    connect: str | None = None
    udp: int | None = None
    host: str = "0.0.0.0"
    output: str = "actuator"
    vehicle: str | None = None
    preset: str = "digital"
    params: str | None = None
    signing_key: str | None = None
    log_dir: str | None = None
    lockstep: bool | None = None
    timeout: float = 10.0
    lost_timeout: float = 0.5
    health_timeout: float = 10.0
    sysid: int | None = None
    autopilot: str = "sim"
    anchor: str | None = None
    max_pos_error: float | None = None
    max_tilt: float | None = None
    max_alt: float | None = None
    geofence: tuple[float, ...] | None = None
    land: bool = True
    allow_unstable: bool = False
    quiet: bool = False
    plots: bool = True

    @classmethod
    def from_args(cls, args: Any, **overrides: Any) -> FlyConfig:
        """From parsed ``quadlink fly`` / ``demo`` arguments; options a subcommand lacks keep the
        defaults above, and ``overrides`` win."""
        lockstep = getattr(args, "lockstep", False)
        kw: dict[str, Any] = {
            name: getattr(args, name)
            for name in cls.__dataclass_fields__
            if name not in ("log_dir", "lockstep", "land", "plots") and hasattr(args, name)
        }
        kw.update(
            log_dir=getattr(args, "log", None),
            lockstep=True if lockstep else None,
            land=not getattr(args, "no_land", False),
            plots=not getattr(args, "no_plots", False),
        )
        kw.update(overrides)
        return cls(**kw)

    def endpoint(self) -> link.Endpoint:
        """The link to open (FlightError for a bad or conflicting choice)."""
        try:
            if self.connect is not None:
                if self.udp is not None:
                    raise FlightError("give either --connect or --udp, not both")
                return link.parse_endpoint(self.connect)
            if self.udp is not None:
                return link.Endpoint("udpin", self.host, int(self.udp))
            return link.parse_endpoint(link.DEFAULT_URL)
        except link.EndpointError as exc:
            raise FlightError(f"--connect: {exc}") from None


@dataclass
class FlyResult:
    """Outcome: exit code, one-line message, the flight record (may be partial), metrics table text,
    wall time [s], control cycles, rejected frames, files written, lockstep, the outcome."""

    exit_code: int
    message: str
    record: Any = None
    table: str = ""
    wall_time: float = 0.0
    cycles: int = 0
    bad_datagrams: int = 0
    files: list[Path] = field(default_factory=list)
    lockstep: bool = False
    outcome: Outcome | None = None


def _check_config(cfg: FlyConfig, profile: AutopilotProfile) -> None:
    if not (math.isfinite(cfg.rate) and 10.0 <= cfg.rate <= 1000.0):
        raise FlightError(f"--rate must be in 10..1000 Hz, got {cfg.rate:g}")
    if cfg.duration is not None and not (math.isfinite(cfg.duration) and cfg.duration > 0):
        raise FlightError(f"--duration must be > 0 s, got {cfg.duration:g}")
    if cfg.output not in ("actuator", "attitude"):
        raise FlightError(f"--output must be actuator or attitude, got {cfg.output!r}")
    for name in ("timeout", "lost_timeout", "health_timeout"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v > 0):
            raise FlightError(f"--{name.replace('_', '-')} must be > 0 s, got {v:g}")
    if cfg.output not in profile.outputs:
        raise FlightError(f"--autopilot {cfg.autopilot} accepts --output {' or '.join(profile.outputs)} only")
    if cfg.lockstep and not profile.lockstep_capable:
        raise FlightError(f"--lockstep is for sim-vehicle only, not --autopilot {cfg.autopilot}")
    if cfg.anchor not in (None, *link.anchor.ANCHORS):
        raise FlightError(f"--anchor must be start or origin, got {cfg.anchor!r}")
    cfg.endpoint()


def make_envelope(cfg: FlyConfig, reference: Any, duration: float) -> link.Envelope:
    """The abort envelope of ``cfg`` (defaults: :data:`DEFAULT_MAX_POS_ERROR`,
    :data:`DEFAULT_MAX_TILT_DEG`, the trajectory's top + :data:`ALT_MARGIN_M`; 0 = off)."""

    def pick(v: float | None, default: float | None) -> float | None:
        if v is None:
            return default
        return None if v == 0 else v

    tilt = pick(cfg.max_tilt, DEFAULT_MAX_TILT_DEG)
    top = max(float(reference.sample(t).pos[2]) for t in np.linspace(0.0, duration, 401))
    fence = cfg.geofence
    try:
        return link.Envelope(
            max_pos_error=pick(cfg.max_pos_error, DEFAULT_MAX_POS_ERROR),
            max_tilt=None if tilt is None else math.radians(tilt),
            max_alt=pick(cfg.max_alt, top + ALT_MARGIN_M),
            fence=None if fence is None else (fence[0], fence[1], fence[2], fence[3], fence[4], fence[5]),
        )
    except (ValueError, IndexError) as exc:
        raise FlightError(f"abort envelope: {_one_line(exc)}") from None


def load_model(path: str | None) -> NominalModel:
    """The nominal model from ``--vehicle FILE`` (Table 4.1 defaults without one)."""
    if path is None:
        return NominalModel()
    try:
        return NominalModel.from_toml(path)
    except ModelFileError as exc:
        raise FlightError(str(exc)) from None
    except TypeError as exc:
        raise FlightError(f"vehicle file {path}: {exc}") from None


def load_controller_params(path: str) -> Any:
    """``--params FILE``: the controller-parameter file (``quadlink.control.params.load_params``)."""
    from quadlink.control import params as control_params

    loader = getattr(control_params, "load_params", None)
    if loader is None:
        raise FlightError("--params needs quadlink.control.params.load_params, not in this version")
    try:
        return loader(path)
    except (ValueError, OSError) as exc:
        raise FlightError(f"--params {path}: {_one_line(exc)}") from None


def build_controller(ctrl: str, model: NominalModel, preset: str, params_file: str | None = None) -> Any:
    """``quadlink.control.make_controller`` with its errors turned into :class:`FlightError`."""
    from quadlink.control import make_controller

    choice: Any = preset if params_file is None else load_controller_params(params_file)
    try:
        if "params" in inspect.signature(make_controller).parameters:
            return make_controller(ctrl, model, params=choice)
        if params_file is not None:
            raise FlightError("--params is not supported by this version's controllers")
        return make_controller(ctrl, model, preset=preset)
    except (ValueError, KeyError, FileNotFoundError, OSError, TypeError) as exc:
        raise FlightError(f"controller {ctrl!r}: {_one_line(exc)}") from None


def build_reference(traj: str) -> Any:
    """``quadlink.reference.make_reference`` with its errors turned into :class:`FlightError`."""
    from quadlink.reference import make_reference

    try:
        return make_reference(traj)
    except (ValueError, KeyError) as exc:
        raise FlightError(f"trajectory {traj!r}: {_one_line(exc)}") from None


def discrete_loop_gains(ctrl: str, params: Any, rate: float) -> list[float] | None:
    """T·(μ_i + k_max,i/ε_i) per channel at period T = 1/rate for controllers whose k is bounded a
    priori (SMC: fixed k; ASMC with the tracking law: k ≤ k_max), else None.  ``params`` is a preset
    name, a parameter file or a loaded parameter set.

    A sampled boundary-layer SMC channel is stable only if this is < 2 (``quadlink.control.stability``,
    docs/thesis.md).
    """
    from quadlink.control.params import resolve_params
    from quadlink.control.stability import discrete_loop_gains as loop_gains

    return loop_gains(ctrl, resolve_params(params), rate)


def stability_problem(ctrl: str, params: Any, rate: float, output: str) -> str | None:
    """Why ``ctrl`` with ``params`` is unstable at ``rate`` [Hz] (the worst channel), or None.
    With ``output`` attitude the φ/θ/ψ laws run on the vehicle and are not checked."""
    gains = discrete_loop_gains(ctrl, params, rate)
    if gains is None:
        return None
    channels = range(3) if output == "attitude" else range(6)
    worst = max(channels, key=lambda i: gains[i])
    if gains[worst] < 2.0:
        return None
    from quadlink.control.params import CHANNELS

    name = params if isinstance(params, str) else getattr(params, "name", "params")
    return (
        f"preset {name!r} with {ctrl} is unstable at {rate:g} Hz: T·(μ + k/ε) = {gains[worst]:.3g} "
        f"on channel {CHANNELS[worst]} (must be < 2, docs/thesis.md)"
    )


def _params_choice(cfg: FlyConfig) -> Any:
    """What the controller is built from: the ``--params`` file, else the ``--preset`` name."""
    return cfg.params if cfg.params is not None else cfg.preset


def _check_discrete_stability(cfg: FlyConfig) -> None:
    if cfg.allow_unstable:
        return
    problem = stability_problem(cfg.ctrl, _params_choice(cfg), cfg.rate, cfg.output)
    if problem is not None:
        advice = "a higher --rate" if cfg.preset == "digital" or cfg.params else "--preset digital"
        raise FlightError(f"{problem}; use {advice}, or --allow-unstable to fly it anyway")


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


class StatusLine:
    """The live status (vehicle time, position error norm, mode), rewritten in place — on a TTY
    only; elsewhere a log line every ``every`` seconds of vehicle time (logging at INFO)."""

    def __init__(self, out: TextIO, quiet: bool, every: float = 5.0, wall_period: float = 0.1) -> None:
        self.out = out
        self.quiet = quiet
        self.tty = bool(getattr(out, "isatty", lambda: False)())
        self.every = every
        self.wall_period = wall_period
        self._next_t = 0.0
        self._next_wall = 0.0
        self._shown = False

    def update(self, t: float, err: float, mode: str) -> None:
        if self.quiet:
            return
        if self.tty:
            now = time.monotonic()
            if now < self._next_wall:
                return
            self._next_wall = now + self.wall_period
            self.out.write(f"\r  t = {t:7.2f} s   |e_pos| = {err:7.3f} m   mode {mode:<12}")
            self.out.flush()
            self._shown = True
        elif t >= self._next_t:
            self._next_t = t + self.every
            log.info("t = %7.2f s   |e_pos| = %7.3f m   mode %s", t, err, mode)

    def done(self) -> None:
        if self._shown:
            self.out.write("\n")
            self.out.flush()
            self._shown = False


def _position_error(state: np.ndarray, ref: Any) -> float:
    p = ref.pos
    return math.sqrt((state[0] - p[0]) ** 2 + (state[2] - p[1]) ** 2 + (state[4] - p[2]) ** 2)


class Flight:
    """One MAVLink flight: owns the connection and the port; :meth:`run` returns a :class:`FlyResult`."""

    def __init__(self, cfg: FlyConfig, out: TextIO | None = None) -> None:
        self.cfg = cfg
        self.out = out if out is not None else sys.stdout
        self.status = StatusLine(self.out, cfg.quiet)
        # An unknown --autopilot is reported by run(); the sim profile stands in until then.
        self.profile: AutopilotProfile = get_profile(
            cfg.autopilot if cfg.autopilot in PROFILE_NAMES else "sim"
        )
        self.conn: link.MavlinkConnection | None = None
        self.services: link.Services | None = None
        self.monitor: VehicleMonitor | None = None
        self.port: link.MavlinkPort | None = None
        self.ctx: Context | None = None
        self.prep = Preparation()
        self.record: Any = None
        self.model: NominalModel | None = None
        self.envelope: link.Envelope | None = None
        self.measured_rate: float | None = None
        #: Set once the flight starts commanding the vehicle (a stop then lands or disarms it).
        self.commanding = False
        #: The outcome once decided (kept if a signal interrupts the landing watch that follows).
        self.outcome: Outcome | None = None
        #: Wall time [s] and control cycles of the trajectory phase (the loop's own speed).
        self.fly_wall = 0.0
        self.fly_cycles = 0

    # ------------------------------------------------------------------ helpers
    def say(self, text: str) -> None:
        self.status.done()
        if self.cfg.quiet:
            log.debug("%s", text)
        elif text.startswith("warning: "):
            log.warning("%s", text[len("warning: ") :])
        else:
            log.info("%s", text)

    def _tick(self) -> None:
        """Real time: keep the setpoint stream alive while waiting (idle on the ground, the hold
        setpoint once flying); lockstep needs none (the vehicle waits)."""
        port, conn = self.port, self.conn
        assert port is not None and conn is not None
        if self.monitor is not None and self.monitor.phase in (FLYING, LANDING):
            port.actuate_hold()
        else:
            port.actuate_idle()
        conn.receive(1.0 / self.cfg.rate)

    # ------------------------------------------------------------------ phases
    def _connect(self) -> None:
        cfg = self.cfg
        key = None
        if cfg.signing_key is not None:
            try:
                key = link.signing_key_bytes(cfg.signing_key)
            except ValueError as exc:
                raise FlightError(f"--signing-key: {exc}") from None
        endpoint = cfg.endpoint()
        if endpoint.all_interfaces and key is None:
            log.warning(
                "LISTENING ON ALL INTERFACES (%s) WITHOUT SIGNING: anyone on the network can reach this "
                "link; use --connect udpin:127.0.0.1:PORT or --signing-key",
                endpoint.url,
            )
        tlog = Path(cfg.log_dir) / "flight.tlog" if cfg.log_dir else None
        try:
            self.conn = link.MavlinkConnection(
                endpoint, sysid=cfg.sysid, signing_key=key, tlog=tlog, connect_timeout=cfg.timeout
            )
        except OSError as exc:  # the .tlog could not be opened
            raise FlightError(f"cannot write {tlog}: {exc.strerror or _one_line(exc)}") from None
        conn = self.conn
        self.services = link.Services(conn)
        profile = self.profile
        self.monitor = VehicleMonitor(profile.is_offboard, profile.is_land, profile.mode_name)
        self.monitor.attach(conn)
        self.say(f"{endpoint.url}: waiting for a vehicle heartbeat ...")
        try:
            info = conn.wait_heartbeat(cfg.timeout)
        except link.NoHeartbeatError as exc:
            raise GateRefusedError(str(exc)) from None
        self.say(f"vehicle sysid {info.sysid} (MAV_TYPE {info.mav_type}, MAV_AUTOPILOT {info.autopilot})")
        model = self.model
        assert model is not None
        self.ctx = Context(
            self.services,
            self.monitor,
            cfg.output,
            cfg.rate,
            lockstep=cfg.lockstep,
            lost_timeout=cfg.lost_timeout,
            hover_fraction=model.hover_thrust / model.max_thrust,
            say=self.say,
        )

    def _check_landed(self) -> None:
        """Refuse an airborne vehicle: the reference starts on the ground, so flying it from the air
        would command a descent (MAV_LANDED_STATE via EXTENDED_SYS_STATE; a vehicle that does not
        report one must at least be disarmed)."""
        s, m = self.services, self.monitor
        assert s is not None and m is not None
        m.landed_state = None
        s.request_message(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, timeout=0.5)
        if m.heartbeat is None:
            s.conn.receive(0.2)
        state = m.landed_state
        if state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            return
        if state is None and not m.armed:
            return
        said = "no landed state, armed" if state is None else link.enum_name("MAV_LANDED_STATE", state)
        raise GateRefusedError(
            f"vehicle is not on the ground ({said}); the trajectory starts from the ground — land it first"
        )

    def _prepare(self) -> None:
        ctx, monitor, model = self.ctx, self.monitor, self.model
        assert ctx is not None and monitor is not None and model is not None
        profile = self.profile
        try:
            self.prep = prep = profile.prepare(ctx)
            profile.check_params(ctx, prep)
        except GateRefusedError:
            raise
        except link.LinkError as exc:  # a parameter never answered, a bad actuator scale
            if isinstance(exc, link.VehicleLostError):
                raise
            raise GateRefusedError(str(exc)) from None
        for name, value in prep.params.items():
            monitor.watch_param(name, value)
        self.port = link.MavlinkPort(
            ctx.services.conn,
            self.cfg.output,
            model,
            scales=prep.scales,
            lockstep=prep.lockstep,
            lost_timeout=prep.lost_timeout,
            on_reboot=monitor.note_reboot,
        )
        self.say(
            f"{'lockstep' if prep.lockstep else 'real-time'} vehicle ({profile.name}); control at "
            f"{self.cfg.rate:g} Hz, output {self.cfg.output}"
        )

    def _health_gate(self) -> None:
        ctx = self.ctx
        assert ctx is not None
        since = time.monotonic()
        deadline = since + self.cfg.health_timeout
        problem: str | None = "no health information"
        while True:
            self.profile.refresh_health(ctx)
            problem = self.profile.health_problem(ctx)
            if problem is None:
                return
            if time.monotonic() >= deadline:
                break
            ctx.services.conn.receive(0.2)
        texts = [
            t for t in ctx.monitor.recent_texts(since - 5.0) if t.lower().startswith(("prearm", "preflight"))
        ]
        said = f"; vehicle says {texts[-1]!r}" if texts else ""
        raise GateRefusedError(
            f"no valid attitude and local-position estimate after {self.cfg.health_timeout:g} s: "
            f"{problem}{said}"
        )

    def _prestream(self) -> None:
        """Idle setpoints for PRESTREAM_S of vehicle time (one per fresh observation); measures the
        telemetry rate and applies the rate gate.  Ends with a setpoint whose answer (in lockstep the
        next step) is the flight's first observation."""
        port, cfg = self.port, self.cfg
        assert port is not None
        self.commanding = True
        port.actuate_idle()
        # The vehicle's first step may be slow (a simulator warming up): wait for it as for a heartbeat.
        lost, port.lost_timeout = port.lost_timeout, max(port.lost_timeout, cfg.timeout)
        try:
            t0 = port.observe().t
        finally:
            port.lost_timeout = lost
        samples0 = min(port.att_samples, port.pos_samples)
        n, t = 1, t0
        while t - t0 < PRESTREAM_S:
            port.actuate_idle()
            t = port.observe().t
            n += 1
        port.actuate_idle()
        span = t - t0
        # What arrives (the slower of the two streams), and how fast this loop kept up with it.
        rate = (min(port.att_samples, port.pos_samples) - samples0) / span if span > 0 else 0.0
        self.measured_rate = rate
        loop_rate = (n - 1) / span if span > 0 else 0.0
        if loop_rate < RATE_GATE * min(rate, cfg.rate):
            self.say(f"warning: this computer kept up with {loop_rate:.1f} Hz of {rate:.1f} Hz telemetry")
        if rate >= RATE_GATE * cfg.rate:
            return
        choice = _params_choice(cfg)
        problem = stability_problem(cfg.ctrl, choice, rate, cfg.output) if rate > 0 else "no telemetry"
        bounded = discrete_loop_gains(cfg.ctrl, choice, max(rate, 1.0)) is not None
        if rate > 0 and bounded and problem is None:
            self.say(
                f"warning: telemetry arrives at {rate:.1f} Hz, below {RATE_GATE:g} × --rate {cfg.rate:g} Hz; "
                f"{cfg.ctrl} with preset {cfg.preset!r} is stable at that rate, flying at {rate:.1f} Hz"
            )
            return
        why = problem if problem is not None else f"{cfg.ctrl} has no a-priori stability bound to re-check"
        raise GateRefusedError(
            f"telemetry arrives at {rate:.1f} Hz, below {RATE_GATE:g} × --rate {cfg.rate:g} Hz, and {why}"
        )

    def _start_offboard(self) -> None:
        ctx, port, monitor = self.ctx, self.port, self.monitor
        assert ctx is not None and port is not None and monitor is not None
        ctx.tick = None if self.prep.lockstep else self._tick
        monitor.set_phase(STARTING)
        self.profile.start(ctx)
        if monitor.failure is not None:
            raise FlightFailedError(monitor.failure)
        anchor = self.cfg.anchor or self.profile.default_anchor
        if anchor == "start" and port.last_state is not None:
            port.anchor = link.Anchor.at(port.last_state)
        monitor.set_phase(FLYING)
        self.say(f"{self.profile.offboard.name}, armed; anchor {anchor}")

    def _fly(self, controller: Any, reference: Any, duration: float) -> None:
        port, monitor, envelope = self.port, self.monitor, self.envelope
        assert port is not None and monitor is not None and envelope is not None
        self.record = FlightRecord(meta=self._meta(None))
        status = self.status

        def on_step(tau: float, obs: Any, ref: Any, out: Any) -> None:
            status.update(tau, _position_error(obs.state, ref), monitor.mode)
            if monitor.failure is not None:
                raise FlightFailedError(f"{monitor.failure} at t = {tau:.2f} s")
            why = envelope.check(obs.state, ref.pos)
            if why is not None:
                raise EnvelopeAbortError(f"abort envelope: {why} at t = {tau:.2f} s")

        wall0, cycles0 = time.perf_counter(), port.cycles
        try:
            run(controller, reference, port, duration, record=self.record, on_step=on_step)
        finally:
            self.fly_wall = time.perf_counter() - wall0
            self.fly_cycles = port.cycles - cycles0
        status.done()

    def _land(self, command: bool = True, insist: bool = False) -> None:
        """Hand over to the vehicle's LAND (``command``; else it was commanded already) and watch it
        to touchdown and disarm.

        In lockstep the companion keeps the clock running with the hold setpoint (level, hover
        thrust, SET_ATTITUDE_TARGET: the vehicle's own attitude loop would fly it if anyone switched
        back to offboard); in real time no setpoints are sent (the vehicle's LAND owns the motors).
        FlightFailedError if the vehicle leaves LAND, crashes, or does not land in time — unless
        ``insist`` (the flight has failed already and is being brought down): then every departure
        from LAND is answered by commanding LAND again, until the vehicle is down or the time is up.
        """
        ctx, port, monitor = self.ctx, self.port, self.monitor
        assert ctx is not None and port is not None and monitor is not None
        monitor.set_phase(LANDING)
        if command:
            self.profile.land_now(ctx, timeout=0.2 if insist else 0.5)
            self.say(f"{self.profile.land.name}")
        height = max(0.0, float(port.last_state[4])) if port.last_state is not None else 0.0
        limit = height / max(self.prep.land_speed, 0.05) + LAND_MARGIN_S
        t0, wall0 = port.vehicle_time, time.monotonic()
        conn = ctx.services.conn
        next_insist = 0.0
        while monitor.armed and (insist or monitor.failure is None):
            if self.prep.lockstep:
                port.actuate_hold()
                port.observe()
                if port.vehicle_time - t0 > limit:
                    break
            else:
                conn.receive(0.05)
                if time.monotonic() - wall0 > limit:
                    break
            mode = monitor.custom_mode
            now = time.monotonic()
            if insist and mode is not None and not self.profile.is_land(mode) and now >= next_insist:
                next_insist = now + 0.2
                self.say(f"vehicle is in {monitor.mode}, not {self.profile.land.name}: commanding it again")
                with contextlib.suppress(link.CommandFailedError):
                    self.profile.land_now(ctx, timeout=0.2, retries=1)
        if monitor.failure is not None and not insist:
            raise FlightFailedError(f"during LAND: {monitor.failure}")
        if monitor.armed:
            on_ground = monitor.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
            if not on_ground:
                why = f"vehicle did not land within {limit:.0f} s ({monitor.landed_text()})"
                raise FlightFailedError(why)
            ctx.services.arm(False, tick=ctx.tick)
        monitor.set_phase(DONE)
        self.say("landed, disarmed")

    def _hold(self) -> None:
        """``--no-land``: hand over to the vehicle's hold mode (sim-vehicle STANDBY holds position)."""
        ctx, monitor = self.ctx, self.monitor
        assert ctx is not None and monitor is not None
        monitor.set_phase(DONE)
        name = self.profile.hold_now(ctx)
        self.say(f"{name}: vehicle holds its position, armed")

    def _safe_stop(self, reason: str, wait_landing: bool) -> None:
        """Best effort, never raises: a vehicle this flight was commanding is disarmed if it is on
        the ground and armed, else switched to LAND (and, if ``wait_landing``, watched down)."""
        ctx, monitor = self.ctx, self.monitor
        if ctx is None or monitor is None or not self.commanding or monitor.heartbeat is None:
            return
        ctx.tick = None  # no setpoint stream while stopping: LAND owns the motors
        try:
            if not monitor.armed:
                self.say(f"{reason}: vehicle is disarmed")
                return
            flying = (
                self.port is not None and self.port.last_state is not None and self.port.last_state[4] > 0.05
            )
            if monitor.phase == STARTING and not flying:
                ctx.services.arm(False, timeout=0.2, retries=2)
                self.say(f"{reason}: vehicle disarmed on the ground")
                return
            self.profile.land_now(ctx, timeout=0.2, retries=2)
            self.say(f"{reason}: vehicle switched to {self.profile.land.name}")
            if wait_landing:
                self._land(command=False, insist=True)
        except (link.LinkError, OSError, FlightFailedError) as exc:
            self.say(f"{reason}: could not bring the vehicle down cleanly ({_one_line(exc)})")

    # -------------------------------------------------------------------- run
    def run(self) -> FlyResult:
        wall0 = time.perf_counter()
        with interrupts_as_exceptions():
            try:
                outcome = self._run()
            except Interrupted as exc:  # a signal while watching the landing after an abort/failure
                stopping()
                name = signal.Signals(exc.signum).name
                self.say(f"{name} while watching the landing: stopped watching")
                outcome = self.outcome or Outcome.of(EXIT_SIGINT, f"interrupted ({name})")
            stopping()
            self.status.done()
            result = FlyResult(outcome.exit_code, outcome.cause, outcome=outcome)
            result.wall_time = time.perf_counter() - wall0
            result.record = self.record
            result.lockstep = self.prep.lockstep
            if self.port is not None:
                result.cycles = self.port.cycles
            if self.conn is not None:
                result.bad_datagrams = self.conn.bad_frames
                self.conn.close()
                tlog = self.conn.tlog
                if tlog is not None and tlog.error is not None:
                    self.say(f"warning: {tlog.path} is incomplete: {_one_line(tlog.error)}")
            self._report(result)
        return result

    def _run(self) -> Outcome:
        """The sequence; every way out is an :class:`Outcome` (only a signal during the landing watch
        after an abort escapes, as :class:`Interrupted`)."""
        cfg = self.cfg
        try:
            if cfg.autopilot not in PROFILE_NAMES:
                raise FlightError(
                    f"--autopilot must be one of {', '.join(PROFILE_NAMES)}, got {cfg.autopilot!r}"
                )
            _check_config(cfg, self.profile)
            _check_discrete_stability(cfg)
            model = self.model = load_model(cfg.vehicle)
            reference = build_reference(cfg.traj)
            controller = build_controller(cfg.ctrl, model, cfg.preset, cfg.params)
            duration = float(cfg.duration if cfg.duration is not None else reference.duration)
            self.envelope = make_envelope(cfg, reference, duration)
            if cfg.log_dir:
                prepare_log_dir(cfg.log_dir)
            self._connect()
            self._check_landed()
            self._prepare()
            self._health_gate()
            self._prestream()
            self._start_offboard()
            self._fly(controller, reference, duration)
            if cfg.land:
                self._land()
            else:
                self._hold()
            return Outcome.of(EXIT_OK, "flight complete")
        except Interrupted as exc:
            stopping()
            code = EXIT_SIGTERM if exc.signum == signal.SIGTERM else EXIT_SIGINT
            outcome = Outcome.of(code, f"interrupted ({signal.Signals(exc.signum).name})")
            self._safe_stop("interrupted", wait_landing=False)
        except KeyboardInterrupt:  # not from our handler (e.g. flying outside the main thread)
            stopping()
            outcome = Outcome.of(EXIT_SIGINT, "interrupted (Ctrl-C)")
            self._safe_stop("interrupted", wait_landing=False)
        except GateRefusedError as exc:
            stopping()
            outcome = Outcome.of(EXIT_REFUSED, f"refused: {exc}")
            self._safe_stop("refused", wait_landing=False)
        except EnvelopeAbortError as exc:
            outcome = self.outcome = Outcome.of(EXIT_ABORTED, str(exc))
            self.say(outcome.cause)
            self._safe_stop("aborted", wait_landing=True)
        except FlightFailedError as exc:
            taken = self.monitor.taken_over if self.monitor is not None else None
            if taken is not None:  # RC take-over (or the vehicle's own failsafe): never fight it
                stopping()
                if self.ctx is not None:
                    self.ctx.tick = None
                why = f"flight failed: {exc}; quadlink stopped commanding, the vehicle is in {taken}"
                outcome = self.outcome = Outcome.of(EXIT_FLIGHT_FAILED, why)
                self.say(outcome.cause)
                return outcome
            outcome = self.outcome = Outcome.of(EXIT_FLIGHT_FAILED, f"flight failed: {exc}")
            self.say(outcome.cause)
            self._safe_stop("failed", wait_landing=True)
        except FlightError as exc:
            stopping()
            outcome = Outcome.of(EXIT_USAGE, str(exc))
            self._safe_stop("stopped", wait_landing=False)
        except link.LinkError as exc:  # vehicle lost, connection closed, command never answered
            stopping()
            outcome = Outcome.of(EXIT_FLIGHT_FAILED, str(exc) + self._impostor_note())
            self._safe_stop("stopped", wait_landing=False)
        except OSError as exc:  # a socket or file error mid-flight: keep what was recorded
            stopping()
            outcome = Outcome.of(EXIT_FLIGHT_FAILED, f"I/O error: {_one_line(exc)}")
            self._safe_stop("stopped", wait_landing=False)
        return outcome

    def _impostor_note(self) -> str:
        n = self.conn.stats.impostor_frames if self.conn is not None else 0
        if not n:
            return ""
        return (
            f" ({n} frames claimed the vehicle's identity from another address: two vehicles with one sysid?)"
        )

    def _report(self, result: FlyResult) -> None:
        from quadlink.flightlog import write_flight_log

        rec = self.record
        if rec is None or len(rec) == 0:
            return
        try:
            table, files = write_flight_log(
                rec, self.cfg.log_dir, meta=self._meta(result), plots=self.cfg.plots
            )
        except OSError as exc:
            # Never lose a flight to a full disk or a vanished directory: write it somewhere else.
            fallback = Path(tempfile.mkdtemp(prefix="quadlink-flight-"))
            self.say(
                f"warning: could not write the flight log to {self.cfg.log_dir}: {_one_line(exc)}; "
                f"writing it to {fallback}"
            )
            try:
                table, files = write_flight_log(rec, fallback, plots=self.cfg.plots)
            except (OSError, ValueError) as exc2:
                self.say(f"warning: could not write the flight log: {_one_line(exc2)}")
                return
            result.message += f" (log written to {fallback})"
        except ValueError as exc:
            self.say(f"warning: could not write the flight log: {_one_line(exc)}")
            return
        result.table = table
        result.files = files
        if not self.cfg.quiet:
            self.out.write(table + "\n")
            for f in files:
                self.out.write(f"  wrote {f}\n")
            self.out.write(
                f"{result.cycles} control cycles in {result.wall_time:.1f} s wall; trajectory "
                f"{self.fly_cycles} cycles at {self.fly_cycles / max(self.fly_wall, 1e-9):.0f} cycles/s; "
                f"{result.bad_datagrams} bad frames dropped; outcome {STATUS[result.exit_code]}\n"
            )
            if self.conn is not None and self.conn.other_systems:
                self.out.write(f"note: ignored messages of other systems {sorted(self.conn.other_systems)}\n")
            self.out.flush()

    def _meta(self, result: FlyResult | None) -> dict[str, Any]:
        cfg = self.cfg
        meta: dict[str, Any] = {
            "ctrl": cfg.ctrl,
            "traj": cfg.traj,
            "preset": cfg.preset,
            "params_file": cfg.params,
            "output": cfg.output,
            "rate_hz": cfg.rate,
            "lockstep": self.prep.lockstep,
            "autopilot": cfg.autopilot,
            "vehicle_file": cfg.vehicle,
            "link": "mavlink",
            "connect": self.conn.describe() if self.conn is not None else None,
        }
        if self.model is not None:
            meta["hover_thrust"] = self.model.hover_thrust
        if self.port is not None:
            meta["anchor"] = self.port.anchor.as_dict()
        if self.measured_rate is not None:
            meta["telemetry_rate_hz"] = self.measured_rate
        if self.fly_wall > 0:
            meta["loop_cycles_per_s"] = self.fly_cycles / self.fly_wall
        if result is not None:
            meta.update(exit_code=result.exit_code, message=result.message, cycles=result.cycles)
            if result.outcome is not None:
                meta["outcome"] = result.outcome.as_dict()
            meta["link_stats"] = self._link_stats()
        return meta

    def _link_stats(self) -> dict[str, Any]:
        stats: dict[str, Any] = {}
        if self.conn is not None:
            stats.update(self.conn.codec.counters.as_dict())
            stats.update(
                impostor_frames=self.conn.stats.impostor_frames,
                other_systems=sorted(self.conn.other_systems),
            )
        if self.port is not None:
            stats.update(
                resends=self.port.resends,
                nan_samples=self.port.nan_samples,
                dropped_stamps=self.port.dropped_stamps,
                clock_jumps=self.port.clock_jumps,
            )
        if self.monitor is not None:
            stats.update(
                param_changes=[list(c) for c in self.monitor.param_changes], reboots=self.monitor.reboots
            )
        stats["signals_ignored_while_stopping"] = _SignalState.ignored
        return stats


def fly(cfg: FlyConfig, out: TextIO | None = None) -> FlyResult:
    """Fly one trajectory over MAVLink as configured; never raises for user or vehicle errors."""
    return Flight(cfg, out).run()
