"""The nominal model (quadlink.model): allocation inverse, and the airframe file's [airframe] table."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from quadlink.model import ModelFileError, NominalModel

REPO = Path(__file__).resolve().parents[1]


def test_rotor_speeds_invert_the_allocation():
    m = NominalModel()
    rng = np.random.default_rng(1)
    for _ in range(20):
        w = rng.uniform(0.2, 0.95, 4) * m.omega_max
        u = m.allocation_matrix() @ (w * w)  # Eq. 3.19/3.23
        np.testing.assert_allclose(m.rotor_speeds(u), w, rtol=1e-9)
        assert m.relative_rotor_speed(u) == pytest.approx(-w[0] + w[1] - w[2] + w[3], rel=1e-9, abs=1e-9)
    assert np.all(m.rotor_speeds([0.0, 0.0, 0.0, 50.0]) >= 0)  # clipped, never NaN


AIRFRAME = """
[airframe]
mass = 1.5
Ix = 0.01
[truth]
mass_scale = 1.2
motor_tau = 0.02
[sim]
dt = 1e-4
disturbance = "thesis"
"""


def test_airframe_table_read_truth_and_sim_ignored(tmp_path):
    f = tmp_path / "a.toml"
    f.write_text(AIRFRAME)
    m = NominalModel.from_toml(f)
    assert (m.mass, m.Ix, m.Iy) == (1.5, 0.01, NominalModel().Iy)  # unset keys: Table 4.1
    # full thrust 2·m·g of *this* airframe (omega_max derived from its mass, not Table 4.1's)
    assert m.max_thrust == pytest.approx(2 * 1.5 * 9.81)
    assert m.omega_max == pytest.approx(math.sqrt(2 * 1.5 * 9.81 / (4 * m.b)))


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("[vehicle]\nmass = 1.0\n", r"\[vehicle\] table is the old format; put the nominal parameters in "),
        ("mass = 1.0\n", r"unknown key or table 'mass'; known tables: \[airframe\], \[truth\], \[sim\]"),
        ("[truth]\nmass_scale = 1.0\n", r"no \[airframe\] table"),
        ("[airframe]\nmas = 1.0\n", r"unknown key \[airframe\] mas; known: "),
        ("[airframe]\nmass = -1.0\n", r"mass must be positive"),
        ("[airframe]\nmass = true\n", r"mass must be a finite number"),
        ("[airframe]\nmass = \n", r"not valid TOML"),
    ],
)  # fmt: skip
def test_bad_airframe_files_one_line(tmp_path, text, pattern):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ModelFileError, match=pattern) as exc:
        NominalModel.from_toml(f)
    assert "\n" not in str(exc.value)
    with pytest.raises(ModelFileError, match="not found"):
        NominalModel.from_toml(tmp_path / "none.toml")


@pytest.mark.parametrize(
    "path", sorted((REPO / "examples" / "airframes").glob("*.toml")), ids=lambda p: p.name
)
def test_shipped_airframes_read(path):
    m = NominalModel.from_toml(path)
    assert m.mass > 0 and m.max_thrust > m.hover_thrust
