"""Profiles: every shipped one loads; every kind of bad field is named in a one-line error."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from mavcal.errors import ProfileError
from mavcal.profiles import from_document, load_profile, shipped_profiles

from .conftest import REPO

SHIPPED = ["arm5208", "drone1306", "gbm2804", "joint24n22p"]


def test_four_realistic_profiles_ship():
    assert sorted(shipped_profiles()) == SHIPPED
    gimbal = load_profile("gbm2804")
    assert (gimbal.motor.slots, gimbal.motor.poles, gimbal.motor.cogging_fundamental) == (12, 14, 84)
    assert load_profile("drone1306").motor.cogging_fundamental == 36
    assert load_profile("joint24n22p").motor.cogging_fundamental == 264
    assert load_profile("arm5208").sim.load.gravity_moment_kg_m > 0


def test_units_are_converted_to_si():
    p = load_profile("gbm2804")
    assert p.motor.phase_inductance_h == pytest.approx(2.5e-3)
    assert p.sim.friction.stiction_nm == pytest.approx(0.45e-3)
    assert p.controller.loop_rate_hz == 8000.0
    assert p.sim.encoder.eccentricity_rad == pytest.approx(0.25 * 3.141592653589793 / 180)


@pytest.mark.parametrize("name", SHIPPED)
def test_document_round_trip(name):
    p = load_profile(name)
    again = from_document(p.to_document())
    assert again.motor == p.motor and again.sim == p.sim


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


BAD = [
    ("poles = 14", "poles = -14", "motor.poles: must be >= 2"),
    ("poles = 14", "poles = 13", "motor.poles: must be even"),
    ("slots = 12", "slots = 2", "motor.slots: must be >= 3"),
    ("slots = 12", "slots = 12\nsprockets = 3", "motor.sprockets: unknown key"),
    ('kt = "0.095 Nm/A"', "kt = 0.095", "motor.kt: missing unit"),
    ('kt = "0.095 Nm/A"', 'kt = "0.095"', "motor.kt: missing unit"),
    ('kt = "0.095 Nm/A"', 'kt = "0.095 V/rpm"', "motor.kt: unit 'V/rpm' is not one of"),
    ('kt = "0.095 Nm/A"', 'kt = "-0.095 Nm/A"', "motor.kt: must be > 0"),
    ('kt = "0.095 Nm/A"', "", "motor.kt: missing"),
    ("cpr = 16384", 'cpr = "16384"', "encoder.cpr: expected a whole number"),
    ("[sim.thermal]", "[sim.thermals]", "sim.thermals: unknown section"),
    ('amplitude = "1.80 mNm"', 'amplitude = "1.80 mNm"\nphse = 1', "sim.cogging[0].phse: unknown key"),
    ('name = "gbm2804"', 'name = ""', "profile.name: missing"),
    ('overcurrent_trip = "1.5 A"', 'overcurrent_trip = "0.5 A"', "limits.overcurrent_trip: must be >= limits.current"),
    ("[profile]", "[profile", "not valid TOML"),
]


@pytest.mark.parametrize("old,new,message", BAD, ids=[b[2] for b in BAD])
def test_bad_profile_is_one_line_exit_2(tmp_path, run_cli, old, new, message):
    text = (REPO / "profiles" / "gbm2804.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(_edit(text, old, new))
    with pytest.raises(ProfileError, match=re.escape(message)):
        load_profile(bad)
    result = run_cli("profiles", "show", bad)
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.output


def test_unknown_profile_name(run_cli):
    result = run_cli("profiles", "show", "nosuchmotor")
    assert result.exit_code == 2
    assert "no profile named 'nosuchmotor'" in result.output and "gbm2804" in result.output


def test_profiles_list_and_show(run_cli):
    listing = run_cli("profiles", "list")
    assert listing.exit_code == 0
    assert [line.split()[0] for line in listing.output.splitlines()] == SHIPPED
    shown = run_cli("profiles", "show", "joint24n22p")
    assert shown.exit_code == 0 and "slots = 24" in shown.output and "[[sim.cogging]]" in shown.output


def test_wheel_ships_the_profiles(tmp_path):
    """After a plain `pip install .` the profiles are inside the package, not only in a checkout."""
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(REPO)],
        check=True, capture_output=True,
    )
    wheel = next(Path(tmp_path).glob("mavcal-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for name in SHIPPED:
        assert f"mavcal/profiles/{name}.toml" in names
