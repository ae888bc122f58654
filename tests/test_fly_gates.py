"""Real autopilot behaviour and the pre-flight gates, against the real ``sim-vehicle`` process.

* ``quadlink fly --autopilot px4|ardupilot --output attitude`` flies ``sim-vehicle --personality
  px4|ardupilot`` (PX4 OFFBOARD / ArduCopter GUIDED_NOGPS as their docs describe them for a companion)
  to the end of a short trajectory and through the autopilot's LAND;
* every pre-flight gate refuses with one line and exit code 3: no valid estimate
  (``--fail estimate``), slow telemetry (``--max-stream-rate``), a mode switch the HEARTBEAT never
  confirms (``--fail mode-confirm``), ArduPilot with GUID_OPTIONS bit 3 clear;
* the abort envelope hands the vehicle to LAND (exit 4) and it lands.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_fly_support import config, fly_quiet, needs, outcome, vehicle


@needs("personalities")
def test_px4_personality_flies_offboard_and_lands(tmp_path):
    with vehicle("--personality", "px4") as v:
        res = fly_quiet(config(v.url, tmp_path, lockstep=False, autopilot="px4", output="attitude"))
    assert res.exit_code == 0, res.message
    assert res.outcome.status == "complete" and res.record.t[-1] > 2.9
    assert res.record.state[-1, 4] > 1.0
    meta = res.record.meta
    assert meta["autopilot"] == "px4" and set(meta["anchor"]) == {"x0", "y0", "z0", "yaw0"}  # --anchor start
    assert "Landed" in v.output or "disarm" in v.output.lower()


@needs("personalities")
def test_ardupilot_personality_flies_guided_nogps_and_lands(tmp_path):
    with vehicle("--personality", "ardupilot", "--param", "GUID_OPTIONS=8") as v:
        res = fly_quiet(config(v.url, tmp_path, lockstep=False, autopilot="ardupilot", output="attitude"))
    assert res.exit_code == 0, res.message
    assert outcome(tmp_path) == {"status": "complete", "cause": "flight complete", "exit_code": 0}
    assert res.record.state[-1, 4] > 1.0


@needs("personalities")
def test_ardupilot_without_guid_options_bit_3_is_refused(tmp_path):
    """Copter's default GUID_OPTIONS reads SET_ATTITUDE_TARGET.thrust as a climb rate: refused
    before anything is armed."""
    with vehicle("--personality", "ardupilot") as v:
        res = fly_quiet(config(v.url, tmp_path, lockstep=False, autopilot="ardupilot", output="attitude"))
    assert res.exit_code == 3 and "GUID_OPTIONS = 0 lacks bit 3" in res.message, res.message
    assert "set GUID_OPTIONS = 8" in res.message and res.record is None


@needs("fail")
def test_no_valid_estimate_is_refused(tmp_path):
    with vehicle("--lockstep", "--fail", "estimate") as v:
        res = fly_quiet(config(v.url, tmp_path, health_timeout=1.5))
    assert res.exit_code == 3, res.message
    assert "no valid attitude and local-position estimate after 1.5 s" in res.message
    assert res.record is None and "Armed" not in v.output


@needs("max_stream_rate")
def test_slow_telemetry_is_refused(tmp_path):
    """The vehicle caps its streams at 30 Hz (a UART-bound autopilot); quadlink asked for 250 Hz:
    ASMC's attitude channels are unstable at the measured rate, so the flight is refused."""
    with vehicle("--max-stream-rate", "30") as v:
        res = fly_quiet(config(v.url, tmp_path, lockstep=False))
    assert res.exit_code == 3, res.message
    assert "telemetry arrives at" in res.message and "below 0.8 × --rate 250 Hz" in res.message
    assert "unstable at" in res.message


@needs("fail")
def test_mode_switch_not_confirmed_is_refused(tmp_path):
    with vehicle("--lockstep", "--fail", "mode-confirm") as v:
        res = fly_quiet(config(v.url, tmp_path))
    assert res.exit_code == 3, res.message
    assert "the switch to OFFBOARD was acknowledged but not confirmed by HEARTBEAT" in res.message
    assert res.record is None


def test_abort_envelope_lands_the_vehicle(tmp_path):
    """The hover climbs to 2 m; ``--max-alt 1`` aborts it at 1 m: LAND, exit 4, the log says why,
    and the vehicle lands and disarms (watched to the end)."""
    with vehicle("--lockstep") as v:
        res = fly_quiet(config(v.url, tmp_path, duration=8.0, max_alt=1.0))
    assert res.exit_code == 4, res.message
    assert res.message.startswith("abort envelope: altitude 1.0") and "> --max-alt 1 m" in res.message
    assert outcome(tmp_path)["status"] == "aborted"
    z = res.record.state[:, 4]
    assert 1.0 < z.max() < 1.1 and len(res.record) < 8 * 250
    assert "Mode LAND" in v.output and "Landed: disarmed" in v.output
    assert np.isfinite(res.record.u).all()


@needs("personalities")
@pytest.mark.parametrize(("max_alt", "status"), [(1.0, "aborted"), (2.5, "complete")])
def test_the_tethered_first_flight_commands_of_the_porting_guide(tmp_path, max_alt, status):
    """docs/porting.md, "A tethered first flight", steps 4 and 5, against ``--personality px4``
    (real time): ``--traj hover`` climbs to 2 m, so ``--max-alt 1.0`` is the envelope check (exit 4,
    LAND, landed) and ``--max-alt 2.5`` the hover that must end "complete"."""
    with vehicle("--personality", "px4") as v:
        res = fly_quiet(
            config(
                v.url,
                tmp_path,
                lockstep=False,
                autopilot="px4",
                output="attitude",
                traj="hover",
                duration=10.0,
                max_alt=max_alt,
                max_tilt=25.0,
                max_pos_error=0.5,
                lost_timeout=0.5,
            )
        )
    assert res.outcome.status == status, res.message
    assert res.exit_code == {"aborted": 4, "complete": 0}[status]
    if status == "aborted":
        assert res.message.startswith("abort envelope: altitude") and "> --max-alt 1 m" in res.message
    else:
        assert res.record.t[-1] > 9.9
    assert "Crash" not in v.output and ("Landed" in v.output or "disarm" in v.output.lower())
