"""Profiles: every shipped one loads; every kind of bad field is named in a one-line error."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from mavcal.collect import HoldSettings, SweepSettings
from mavcal.collect.settings import FALLBACK_SWEEP_SPEED_RAD_S
from mavcal.errors import ProfileError
from mavcal.profiles import Harmonic, from_document, load_profile, shipped_profiles

from .conftest import REPO

SHIPPED = ["arm5208", "cm12n14p", "drone1306", "gbm2804", "joint24n22p"]


def test_realistic_profiles_ship():
    assert sorted(shipped_profiles()) == SHIPPED
    gimbal = load_profile("gbm2804")
    assert (gimbal.motor.slots, gimbal.motor.poles, gimbal.motor.cogging_fundamental) == (12, 14, 84)
    assert load_profile("drone1306").motor.cogging_fundamental == 36
    assert load_profile("joint24n22p").motor.cogging_fundamental == 264
    assert load_profile("arm5208").sim.load.gravity_moment_kg_m > 0
    measured = load_profile("cm12n14p")  # cogging taken from a measured ODrive map, plus broadband content
    assert measured.motor.cogging_fundamental == 84 and len(measured.sim.cogging) > 100
    assert measured.sim.broadband.share == pytest.approx(0.036) and measured.sim.broadband.max_order == 300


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


# --- real motors: no simulator physics needed (issue 13) -------------------------------------
REAL = """
[profile]
name = "bench"
[motor]
slots = 12
poles = 14
[encoder]
cpr = 16384
[limits]
current = "1.0 A"
temperature = "80 degC"
position_error = "0.5 rad"
"""


def test_a_real_motor_needs_only_slots_poles_encoder_and_limits(tmp_path, run_cli):
    path = tmp_path / "bench.toml"
    path.write_text(REAL)
    profile = load_profile(path)
    assert profile.sim is None and profile.motor.kt_nm_per_a is None
    hold = HoldSettings.for_profile(profile)
    assert hold.max_order == 3 * 84 and hold.points == 1024  # 3 x LCM(12, 14), >= 4x that
    assert SweepSettings.for_profile(profile).speed_rad_s == FALLBACK_SWEEP_SPEED_RAD_S  # no gains, Kt, inertia
    result = run_cli("sim", "run", "--profile", path, "--points", "1")
    assert result.exit_code == 2 and "no [sim] section" in result.output


@pytest.mark.parametrize("name", SHIPPED)
def test_collection_never_reads_the_simulator_section(name):
    """Grid, orders and sweep speed come from slots/poles, encoder and bandwidth, not from [sim]."""
    p = load_profile(name)
    other = dataclasses.replace(p.sim, cogging=(Harmonic(order=7, amplitude_nm=1.0),),
                                friction=dataclasses.replace(p.sim.friction, stribeck_velocity_rad_s=5.0))
    for make in (HoldSettings.for_profile, SweepSettings.for_profile):
        assert make(p) == make(dataclasses.replace(p, sim=other))
    assert make(p).max_order == 3 * p.motor.cogging_fundamental


def test_sweep_speed_follows_the_velocity_bandwidth_and_the_cogging_order():
    p = load_profile("gbm2804")  # vel_gain 0.02 A s/rad * Kt 0.095 / J 6e-6 = 316.7 rad/s; LCM 84
    # orders 84, 168, 252 at 1, 1/4, 1/9 of the amplitude: effective order 84 * (3 / 1.0748)**0.25 = 108.6
    assert SweepSettings.for_profile(p).speed_rad_s == pytest.approx(0.29)  # 0.1 * 316.7 / 108.6, 2 figures
    stiffer = dataclasses.replace(p, controller=dataclasses.replace(p.controller, vel_gain_a_s_per_rad=0.04))
    assert SweepSettings.for_profile(stiffer).speed_rad_s == pytest.approx(0.58)


BOUNDS = [
    ("poles = 14", "poles = 1000000000", "motor.poles: must be <= 1000"),
    ("slots = 12", "slots = 1000000", "motor.slots: must be <= 1000"),
    ("slots = 12\npoles = 14", "slots = 997\npoles = 998", "LCM(slots, poles) = 995006 is above 4096"),
    ("cpr = 16384", "cpr = 1073741824", "encoder.cpr: must be <= 1.67772e+07"),
    ('loop_rate = "8 kHz"', 'loop_rate = "1e12 Hz"', "controller.loop_rate: must be <= 100000"),
    ("order = 84", "order = 1000000000", "sim.cogging[0].order: must be <= 12288"),
]


@pytest.mark.parametrize("old,new,message", BOUNDS, ids=[b[2] for b in BOUNDS])
def test_fields_that_size_the_work_are_bounded(tmp_path, run_cli, old, new, message):
    bad = tmp_path / "big.toml"
    bad.write_text(_edit((REPO / "profiles" / "gbm2804.toml").read_text(), old, new))
    result = run_cli("profiles", "show", bad)
    assert result.exit_code == 2 and message in result.output and len(result.output.strip().splitlines()) == 1


def test_simulator_fields_are_required_only_with_a_sim_section(tmp_path):
    text = (REPO / "profiles" / "gbm2804.toml").read_text()
    bad = tmp_path / "nokt.toml"
    bad.write_text(_edit(text, 'kt = "0.095 Nm/A"\n', ""))
    with pytest.raises(ProfileError, match=re.escape("motor.kt: missing (the simulator's [sim] section needs it)")):
        load_profile(bad)
    real = tmp_path / "real.toml"
    real.write_text(_edit(text[:text.index("# Simulator physics")], 'kt = "0.095 Nm/A"\n', ""))
    assert load_profile(real).motor.kt_nm_per_a is None


def test_profiles_init_fills_in_what_the_device_reports(tmp_path, run_cli):
    out = tmp_path / "mine.toml"
    result = run_cli("profiles", "init", "mine", "--device", "sim://drone1306", "-o", out)
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert "cpr = 4096" in text and 'current = "4 A"' in text and "# slots = " in text
    missing = run_cli("profiles", "show", out)  # slots and poles are for the user to fill in
    assert missing.exit_code == 2 and "motor.slots: missing" in missing.output
    assert run_cli("profiles", "init", "mine", "-o", out).exit_code == 2  # exists: --force to overwrite
    result = run_cli("profiles", "init", "mine", "--device", "sim://drone1306", "--slots", "9", "--poles", "12",
                     "-o", out, "--force")
    assert result.exit_code == 0, result.output
    profile = load_profile(out)
    assert (profile.motor.slots, profile.motor.poles, profile.encoder.cpr) == (9, 12, 4096)
    assert profile.controller.vel_gain_a_s_per_rad == pytest.approx(0.10) and profile.sim is None


def test_a_profile_in_the_flat_layout_of_earlier_recordings_still_loads():
    """Recordings made before the [sim] section carry the flat layout; they load as the same motor."""
    old = load_profile(REPO / "fixtures" / "profiles" / "gbm2804-flat-layout.toml").to_document()
    new = load_profile("gbm2804").to_document()
    # they stated the Kt spread for the simulator only; the motor's kt_tolerance now states it for both
    assert old["sim"]["spread"].pop("kt") == new["motor"].pop("kt_tolerance") == "0.03 fraction"
    assert old["motor"].pop("kt_tolerance") == "0.05 fraction"  # the default: the fit's, not the simulator's
    assert old == new
