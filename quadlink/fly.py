"""Flight orchestration over MAVLink: connect, prepare, fly one trajectory, land, report.

Sequence (``quadlink fly``), all over one :class:`~quadlink.link.MavlinkSession`:

1. listen on the UDP port and wait for the vehicle's HEARTBEAT (``--timeout``; none → exit 1);
2. read the actuator scales ``SIM_U1_MAX..SIM_U4_MAX`` (PARAM_REQUEST_READ); find out whether the
   vehicle runs in lockstep (``--lockstep``, else its ``SIM_LOCKSTEP`` parameter if it publishes one,
   else whether its telemetry clock advances on its own) and, in lockstep, set ``SIM_LOCKSTEP_DT`` to
   the control period;
3. ask for ATTITUDE and LOCAL_POSITION_NED at the control rate (MAV_CMD_SET_MESSAGE_INTERVAL);
4. stream idle setpoints for :data:`PRESTREAM_S` of vehicle time, then switch to OFFBOARD
   (MAV_CMD_DO_SET_MODE, custom mode 1) and arm (MAV_CMD_COMPONENT_ARM_DISARM);
5. fly the reference with the shared loop (:func:`quadlink.loop.run`) — the trajectory starts on the
   ground, so take-off is part of it;
6. land by handing over to the vehicle's LAND mode (custom mode 3), which descends at its own
   ``SIM_LAND_SPEED`` holding x/y and disarms on touchdown; in lockstep the companion keeps the
   vehicle's clock running with (ignored) setpoints until it reports disarmed.  If it is still armed
   after the landing timeout, send a disarm.  With ``--no-land`` hand over to the vehicle's hold
   mode instead (sim-vehicle STANDBY: holds the position and yaw it has on entry, armed).

The reference starts on the ground at the origin, so a flight starts only from a vehicle that
reports itself landed (EXTENDED_SYS_STATE ``ON_GROUND``; without one, a disarmed HEARTBEAT); an
airborne vehicle is refused before anything is sent to it.

Ctrl-C, a lost vehicle (no fresh telemetry for ``lost_timeout``) or any link failure switch the vehicle
to LAND (best effort), keep the log, and return a non-zero exit code.  Times are the vehicle's.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from quadlink import link
from quadlink.loop import run
from quadlink.model import ModelFileError, NominalModel
from quadlink.record import FlightRecord

#: Vehicle-time length of the setpoint stream before the switch to OFFBOARD [s] (PX4 enables
#: offboard only after more than 1 s of setpoints, docs.px4.io "Offboard Mode").
PRESTREAM_S = 1.2
#: Vehicle-time limit for the LAND phase beyond the descent itself [s].
LAND_MARGIN_S = 10.0
#: Descent speed assumed when the vehicle does not publish SIM_LAND_SPEED [m/s].
DEFAULT_LAND_SPEED = 0.7

EXIT_OK, EXIT_FLIGHT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


#: Lockstep watchdogs [wall s]: the companion gives up after LOCKSTEP_LOST_TIMEOUT without fresh
#: telemetry, the vehicle's offboard-loss failsafe (COM_OF_LOSS_T) fires LOCKSTEP_FAILSAFE_MARGIN later.
LOCKSTEP_LOST_TIMEOUT = 2.0
LOCKSTEP_FAILSAFE_MARGIN = 3.0


class FlightError(RuntimeError):
    """A user-facing, one-line failure of the flight (bad option value, vehicle problem)."""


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

    ctrl controller name; traj reference name; duration [s] (None → the reference's own duration);
    rate control rate [Hz]; udp port to listen on, host address to bind; output "actuator" or
    "attitude"; vehicle nominal-model TOML (None → Table 4.1); preset "digital" | "thesis";
    signing_key text (see :func:`quadlink.link.signing_key_bytes`); log_dir for the flight log;
    lockstep True (force) or None (detect); timeout [s] for the first heartbeat; lost_timeout [s] of
    wall time without fresh telemetry; autopilot "sim" | "px4" | "ardupilot" (mode numbers,
    :data:`quadlink.link.AUTOPILOTS`); land at the end; allow_unstable: fly even when the preset
    violates the discrete-time condition at this rate; quiet: no status output.
    """

    ctrl: str = "asmc"
    traj: str = "thesis"
    duration: float | None = None
    rate: float = 250.0
    udp: int = 14550
    host: str = "0.0.0.0"
    output: str = "actuator"
    vehicle: str | None = None
    preset: str = "digital"
    signing_key: str | None = None
    log_dir: str | None = None
    lockstep: bool | None = None
    timeout: float = 10.0
    lost_timeout: float = 0.5
    sysid: int | None = None
    autopilot: str = "sim"
    land: bool = True
    allow_unstable: bool = False
    quiet: bool = False

    @classmethod
    def from_args(cls, args: Any, **overrides: Any) -> FlyConfig:
        """From parsed ``quadlink fly`` / ``demo`` arguments; options a subcommand lacks keep the
        defaults above, and ``overrides`` win."""
        lockstep = getattr(args, "lockstep", False)
        kw: dict[str, Any] = {
            name: getattr(args, name)
            for name in cls.__dataclass_fields__
            if name not in ("log_dir", "lockstep", "land") and hasattr(args, name)
        }
        kw.update(
            log_dir=getattr(args, "log", None),
            lockstep=True if lockstep else None,
            land=not getattr(args, "no_land", False),
        )
        kw.update(overrides)
        return cls(**kw)


@dataclass
class FlyResult:
    """Outcome: exit code, one-line message, the flight record (may be partial), metrics table text,
    wall time [s], control cycles, garbage datagrams dropped, files written."""

    exit_code: int
    message: str
    record: Any = None
    table: str = ""
    wall_time: float = 0.0
    cycles: int = 0
    bad_datagrams: int = 0
    files: list[Path] = field(default_factory=list)
    lockstep: bool = False


def _check_config(cfg: FlyConfig) -> None:
    if not (math.isfinite(cfg.rate) and 10.0 <= cfg.rate <= 1000.0):
        raise FlightError(f"--rate must be in 10..1000 Hz, got {cfg.rate:g}")
    if cfg.duration is not None and not (math.isfinite(cfg.duration) and cfg.duration > 0):
        raise FlightError(f"--duration must be > 0 s, got {cfg.duration:g}")
    if cfg.output not in ("actuator", "attitude"):
        raise FlightError(f"--output must be actuator or attitude, got {cfg.output!r}")
    if not (math.isfinite(cfg.timeout) and cfg.timeout > 0):
        raise FlightError(f"--timeout must be > 0 s, got {cfg.timeout:g}")
    if not 0 < cfg.udp < 65536:
        raise FlightError(f"--udp port must be in 1..65535, got {cfg.udp}")
    if cfg.autopilot not in link.AUTOPILOTS:
        raise FlightError(f"--autopilot must be one of {', '.join(link.AUTOPILOTS)}, got {cfg.autopilot!r}")
    if cfg.autopilot != "sim" and cfg.output != "attitude":
        raise FlightError(f"--autopilot {cfg.autopilot} accepts --output attitude only (docs/porting.md)")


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


def build_controller(ctrl: str, model: NominalModel, preset: str) -> Any:
    """``quadlink.control.make_controller`` with its errors turned into :class:`FlightError`."""
    from quadlink.control import make_controller

    try:
        return make_controller(ctrl, model, preset=preset)
    except (ValueError, KeyError, FileNotFoundError, OSError) as exc:
        raise FlightError(f"controller {ctrl!r}: {_one_line(exc)}") from None


def build_reference(traj: str) -> Any:
    """``quadlink.reference.make_reference`` with its errors turned into :class:`FlightError`."""
    from quadlink.reference import make_reference

    try:
        return make_reference(traj)
    except (ValueError, KeyError) as exc:
        raise FlightError(f"trajectory {traj!r}: {_one_line(exc)}") from None


def discrete_loop_gains(ctrl: str, preset: str, rate: float) -> list[float] | None:
    """T·(μ_i + k_max,i/ε_i) per channel at period T = 1/rate for controllers whose k is bounded a
    priori (SMC: fixed k; ASMC with the tracking law: k ≤ k_max), else None.

    A sampled boundary-layer SMC channel is stable only if this is < 2
    (:func:`quadlink.control.params.discrete_pole_products`, docs/thesis.md).
    """
    from quadlink.control.params import resolve_params
    from quadlink.control.stability import discrete_loop_gains as loop_gains

    return loop_gains(ctrl, resolve_params(preset), rate)


def _check_discrete_stability(cfg: FlyConfig) -> None:
    gains = discrete_loop_gains(cfg.ctrl, cfg.preset, cfg.rate)
    if gains is None or cfg.allow_unstable:
        return
    # With --output attitude the φ/θ/ψ laws do not run here (the vehicle's inner loop does).
    channels = range(3) if cfg.output == "attitude" else range(6)
    worst = max(channels, key=lambda i: gains[i])
    if gains[worst] >= 2.0:
        from quadlink.control.params import CHANNELS

        advice = "a higher --rate" if cfg.preset == "digital" else "--preset digital"
        raise FlightError(
            f"preset {cfg.preset!r} with {cfg.ctrl} is unstable at {cfg.rate:g} Hz: T·(μ + k/ε) = "
            f"{gains[worst]:.3g} on channel {CHANNELS[worst]} (must be < 2, docs/thesis.md); "
            f"use {advice}, or --allow-unstable to fly it anyway"
        )


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


class StatusLine:
    """The live status (vehicle time, position error norm, mode): rewritten in place on a tty,
    one line every ``every`` seconds of vehicle time otherwise, nothing when quiet."""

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
            self.out.write(f"\r  t = {t:7.2f} s   |e_pos| = {err:7.3f} m   mode {mode:<9}")
            self.out.flush()
            self._shown = True
        elif t >= self._next_t:
            self._next_t = t + self.every
            self.out.write(f"  t = {t:7.2f} s   |e_pos| = {err:7.3f} m   mode {mode}\n")
            self.out.flush()

    def done(self) -> None:
        if self._shown:
            self.out.write("\n")
            self.out.flush()
            self._shown = False

    def say(self, text: str) -> None:
        if not self.quiet:
            self.done()
            self.out.write(text + "\n")
            self.out.flush()


def _detect_lockstep(session: link.MavlinkSession, window: float = 0.3) -> bool:
    """Lockstep if the vehicle says so (SIM_LOCKSTEP), else if its telemetry clock stands still."""
    try:
        return session.param_read("SIM_LOCKSTEP", timeout=0.2, retries=1) >= 0.5
    except link.CommandFailedError:
        pass
    stamps: list[int] = []
    end = time.monotonic() + window
    while (left := end - time.monotonic()) > 0:
        for m in session.receive(left):
            if m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED"):
                stamps.append(int(m.time_boot_ms))
    return len(stamps) < 2 or max(stamps) == min(stamps)


def _read_scales(session: link.MavlinkSession) -> link.ActuatorScales:
    vals = [session.param_read(f"SIM_U{i}_MAX") for i in range(1, 5)]
    return link.ActuatorScales(*vals)


def _position_error(state: np.ndarray, ref: Any) -> float:
    pos = np.array([state[0], state[2], state[4]])
    return float(np.linalg.norm(pos - np.asarray(ref.pos, dtype=float)))


class Flight:
    """One MAVLink flight: owns the session and the port; :meth:`run` returns a :class:`FlyResult`."""

    def __init__(self, cfg: FlyConfig, out: TextIO | None = None) -> None:
        self.cfg = cfg
        self.out = out if out is not None else sys.stdout
        self.status = StatusLine(self.out, cfg.quiet)
        self.session: link.MavlinkSession | None = None
        self.port: link.MavlinkPort | None = None
        self.record: Any = None
        self.lockstep = False
        self.land_speed = DEFAULT_LAND_SPEED
        self.modes = link.AUTOPILOTS.get(cfg.autopilot, link.AUTOPILOTS["sim"])
        self.model: NominalModel | None = None
        self.other_systems: set[int] = set()
        #: Set once the flight starts commanding the vehicle (a stop then switches it to LAND).
        self.commanding = False

    # ------------------------------------------------------------------ phases
    def _connect(self) -> None:
        cfg = self.cfg
        key = None
        if cfg.signing_key is not None:
            try:
                key = link.signing_key_bytes(cfg.signing_key)
            except ValueError as exc:
                raise FlightError(f"--signing-key: {exc}") from None
        tlog = Path(cfg.log_dir) / "flight.tlog" if cfg.log_dir else None
        try:
            self.session = link.MavlinkSession(cfg.udp, cfg.host, sysid=cfg.sysid, signing_key=key, tlog=tlog)
        except OSError as exc:  # the .tlog could not be opened
            raise FlightError(f"cannot write {tlog}: {exc.strerror or _one_line(exc)}") from None
        self.status.say(f"listening on udp {cfg.host}:{cfg.udp}, waiting for a vehicle heartbeat ...")
        info = self.session.wait_heartbeat(cfg.timeout)
        self.status.say(
            f"vehicle sysid {info.sysid} (MAV_TYPE {info.mav_type}, MAV_AUTOPILOT {info.autopilot})"
        )

    def _prepare(self, model: NominalModel) -> None:
        cfg, s = self.cfg, self.session
        assert s is not None
        self._check_landed()  # before anything is set on the vehicle
        scales = _read_scales(s) if cfg.output == "actuator" else None
        self.lockstep = True if cfg.lockstep else _detect_lockstep(s)
        if self.lockstep:
            dt = 1.0 / cfg.rate
            got = s.param_set("SIM_LOCKSTEP_DT", dt)
            if abs(got - dt) > 1e-6:
                raise FlightError(f"vehicle kept SIM_LOCKSTEP_DT = {got:g} s, wanted {dt:g} s")
            # In lockstep no simulated time passes while this host is busy, so a wall-clock stall is
            # not a link loss: widen both watchdogs (ours first, the vehicle's offboard-loss one after).
            lost_timeout = max(cfg.lost_timeout, LOCKSTEP_LOST_TIMEOUT)
            try:
                s.param_set("COM_OF_LOSS_T", lost_timeout + LOCKSTEP_FAILSAFE_MARGIN)
            except link.CommandFailedError as exc:
                self.status.say(f"warning: {exc} (keeping the vehicle's offboard-loss timeout)")
        else:
            lost_timeout = cfg.lost_timeout
        try:
            self.land_speed = s.param_read("SIM_LAND_SPEED", timeout=0.2, retries=2)
        except link.CommandFailedError:
            self.land_speed = DEFAULT_LAND_SPEED
        for msg_id in (link.mavlink.MAVLINK_MSG_ID_ATTITUDE, link.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            try:
                s.set_message_interval(msg_id, cfg.rate)
            except link.CommandFailedError as exc:
                self.status.say(f"warning: {exc} (flying with the vehicle's default rates)")
        self.port = link.MavlinkPort(
            s, cfg.output, model, scales=scales, lockstep=self.lockstep, lost_timeout=lost_timeout
        )
        self.status.say(
            f"{'lockstep' if self.lockstep else 'real-time'} vehicle; control at {cfg.rate:g} Hz, "
            f"output {cfg.output}"
        )

    def _check_landed(self) -> None:
        """Refuse an airborne vehicle: the reference starts on the ground at the origin, so flying it
        from the air would command a descent to z = 0 (MAV_LANDED_STATE via EXTENDED_SYS_STATE; a
        vehicle that does not report one must at least be disarmed)."""
        s = self.session
        assert s is not None
        state = s.landed_state()
        if state == link.mavlink.MAV_LANDED_STATE_ON_GROUND:
            return
        if state is None and not s.armed:
            return
        said = "no landed state, armed" if state is None else link.enum_name("MAV_LANDED_STATE", state)
        raise FlightError(
            f"vehicle is not on the ground ({said}); the trajectory starts from the ground — land it first"
        )

    def _idle_ticks(self, seconds: float) -> None:
        """Stream idle setpoints for ``seconds`` of vehicle time (one per fresh observation)."""
        port = self.port
        assert port is not None
        port.actuate_idle()
        t0 = port.observe().t
        while port.observe().t - t0 < seconds:
            port.actuate_idle()

    def _tick(self) -> None:
        """Keep the setpoint stream alive while waiting for an acknowledgement (real time only)."""
        assert self.port is not None and self.session is not None
        self.port.actuate_idle()
        self.session.receive(1.0 / self.cfg.rate)

    def _start_offboard(self) -> None:
        s = self.session
        assert s is not None
        self.commanding = True
        self._idle_ticks(PRESTREAM_S)
        tick = None if self.lockstep else self._tick
        modes = self.modes
        if modes.arm_first:
            s.arm(True, tick=tick)
        s.set_mode(*modes.offboard, what=f"{modes.decode(self._mode_value(modes.offboard))} mode", tick=tick)
        if not modes.arm_first:
            s.arm(True, tick=tick)
        self.status.say("offboard, armed")

    def _mode_value(self, mode: tuple[int, int]) -> int:
        """HEARTBEAT custom_mode value of a (main, sub) pair, for naming it."""
        return (mode[0] << 16 | mode[1] << 24) if self.modes.px4_packing else mode[0]

    def _fly(self, controller: Any, reference: Any, duration: float) -> None:
        port = self.port
        assert port is not None
        self.record = FlightRecord(meta=self._meta(None))
        status = self.status
        session = self.session
        modes = self.modes

        seen_offboard = False  # a real autopilot's HEARTBEAT may confirm the switch a little later

        def on_step(tau: float, obs: Any, ref: Any, out: Any) -> None:
            nonlocal seen_offboard
            mode = modes.decode(session.mode) if session is not None else "?"
            status.update(tau, _position_error(obs.state, ref), mode)
            if session is None or session.mode is None:
                return
            if modes.is_offboard(session.mode):
                seen_offboard = True
            elif seen_offboard:
                raise link.LinkError(f"vehicle left offboard control (now {mode}) at t = {tau:.2f} s")

        run(controller, reference, port, duration, record=self.record, on_step=on_step)
        status.done()

    def _land(self, interruptible: bool = True) -> None:
        """Hand over to the vehicle's LAND mode and wait (ticking in lockstep) until it disarms."""
        s, port = self.session, self.port
        assert s is not None and port is not None
        tick = None if self.lockstep else self._tick
        s.set_mode(*self.modes.land, what="LAND mode", tick=tick)
        self.status.say("LAND")
        height = max(0.0, float(port.last_state[4])) if port.last_state is not None else 0.0
        limit = height / max(self.land_speed, 0.05) + LAND_MARGIN_S
        t0 = port.vehicle_time
        wall_end = time.monotonic() + limit + 5.0
        while s.armed:
            if self.lockstep:
                port.actuate_idle()
                port.observe()
                if port.vehicle_time - t0 > limit:
                    break
            else:
                s.receive(0.05)
                if time.monotonic() > wall_end:
                    break
        if s.armed:
            s.arm(False, tick=tick)
        self.status.say("landed, disarmed")

    def _hold(self) -> None:
        """``--no-land``: hand over to the vehicle's hold mode (sim-vehicle STANDBY holds position)."""
        s = self.session
        assert s is not None
        tick = None if self.lockstep else self._tick
        hold = self.modes.hold
        s.set_mode(*hold, what=f"{self.modes.decode(self._mode_value(hold))} mode", tick=tick)
        self.status.say(f"{self.modes.decode(self._mode_value(hold))}: vehicle holds its position, armed")

    def _safe_stop(self, reason: str) -> None:
        """Best effort: switch the vehicle to LAND (no exception escapes) — only if this flight has
        been commanding it (a vehicle refused before the setpoint stream is left alone)."""
        s = self.session
        if s is None or s.last_heartbeat is None or not self.commanding:
            return
        try:
            s.set_mode(*self.modes.land, what="LAND mode", timeout=0.2, retries=2)
            self.status.say(f"{reason}: vehicle switched to LAND")
        except (link.LinkError, OSError):
            self.status.say(f"{reason}: could not switch the vehicle to LAND")

    # -------------------------------------------------------------------- run
    def run(self) -> FlyResult:
        cfg = self.cfg
        wall0 = time.perf_counter()
        result = FlyResult(EXIT_OK, "flight complete")
        try:
            _check_config(cfg)
            _check_discrete_stability(cfg)
            model = self.model = load_model(cfg.vehicle)
            reference = build_reference(cfg.traj)
            controller = build_controller(cfg.ctrl, model, cfg.preset)
            duration = float(cfg.duration if cfg.duration is not None else reference.duration)
            if cfg.log_dir:
                prepare_log_dir(cfg.log_dir)
            self._connect()
            self._prepare(model)
            self._start_offboard()
            self._fly(controller, reference, duration)
            if cfg.land:
                self._land()
            else:
                self._hold()
        except KeyboardInterrupt:
            self.status.done()
            result = FlyResult(EXIT_INTERRUPTED, "interrupted (Ctrl-C)")
            self._safe_stop("interrupted")
        except link.VehicleLostError as exc:
            self.status.done()
            result = FlyResult(EXIT_FLIGHT_ERROR, str(exc))
            self._safe_stop("vehicle lost")
        except (FlightError, link.LinkError) as exc:
            self.status.done()
            result = FlyResult(EXIT_USAGE if isinstance(exc, FlightError) else EXIT_FLIGHT_ERROR, str(exc))
            self._safe_stop("stopped")
        except OSError as exc:  # e.g. a socket or file error mid-flight: keep what was recorded
            self.status.done()
            result = FlyResult(EXIT_FLIGHT_ERROR, f"I/O error: {_one_line(exc)}")
            self._safe_stop("stopped")
        finally:
            result.wall_time = time.perf_counter() - wall0
            result.record = self.record
            result.lockstep = self.lockstep
            if self.port is not None:
                result.cycles = self.port.cycles
            if self.session is not None:
                result.bad_datagrams = self.session.bad_datagrams
                self.other_systems = set(self.session.other_systems)
                self.session.close()
                tlog = self.session.tlog
                if tlog is not None and tlog.error is not None:
                    self.status.say(f"warning: {tlog.path} is incomplete: {_one_line(tlog.error)}")
        self._report(result)
        return result

    def _report(self, result: FlyResult) -> None:
        from quadlink.flightlog import write_flight_log

        rec = self.record
        if rec is None or len(rec) == 0:
            return
        try:
            table, files = write_flight_log(rec, self.cfg.log_dir, meta=self._meta(result))
        except OSError as exc:
            # Never lose a flight to a full disk or a vanished directory: write it somewhere else.
            fallback = Path(tempfile.mkdtemp(prefix="quadlink-flight-"))
            self.status.say(
                f"warning: could not write the flight log to {self.cfg.log_dir}: {_one_line(exc)}; "
                f"writing it to {fallback}"
            )
            try:
                table, files = write_flight_log(rec, fallback)
            except (OSError, ValueError) as exc2:
                self.status.say(f"warning: could not write the flight log: {_one_line(exc2)}")
                return
            result.message += f" (log written to {fallback})"
        except ValueError as exc:
            self.status.say(f"warning: could not write the flight log: {_one_line(exc)}")
            return
        result.table = table
        result.files = files
        if not self.cfg.quiet:
            self.out.write(table + "\n")
            for f in files:
                self.out.write(f"  wrote {f}\n")
            self.out.write(
                f"{result.cycles} control cycles in {result.wall_time:.1f} s wall "
                f"({result.cycles / max(result.wall_time, 1e-9):.0f} cycles/s); "
                f"{result.bad_datagrams} bad datagrams dropped\n"
            )
            if self.other_systems:
                self.out.write(f"note: ignored messages of other systems {sorted(self.other_systems)}\n")
            self.out.flush()

    def _meta(self, result: FlyResult | None) -> dict[str, Any]:
        cfg = self.cfg
        meta: dict[str, Any] = {
            "ctrl": cfg.ctrl,
            "traj": cfg.traj,
            "preset": cfg.preset,
            "output": cfg.output,
            "rate_hz": cfg.rate,
            "lockstep": self.lockstep,
            "autopilot": cfg.autopilot,
            "vehicle_file": cfg.vehicle,
            "link": "mavlink",
        }
        if self.model is not None:
            meta["hover_thrust"] = self.model.hover_thrust
        if result is not None:
            meta.update(exit_code=result.exit_code, message=result.message, cycles=result.cycles)
        return meta


def fly(cfg: FlyConfig, out: TextIO | None = None) -> FlyResult:
    """Fly one trajectory over MAVLink as configured; never raises for user or vehicle errors."""
    return Flight(cfg, out).run()
