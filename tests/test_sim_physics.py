"""The simulator's physics against its own ground truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavcal.device import ControlMode, open_device
from mavcal.device.sim import SimDevice
from mavcal.motion import move_to
from mavcal.profiles import load_profile
from mavcal.sim import SimMotor, draw_unit


def _effort_mode(url):
    device = open_device(url)
    device.open()
    device.set_mode(ControlMode.EFFORT)
    device.arm()
    return device


@pytest.mark.parametrize("profile", ["gbm2804", "joint24n22p"])
def test_stiction_holds_the_rotor_still_inside_its_band(profile):
    device = _effort_mode(f"sim://{profile}?seed=4")
    motor, truth = device.motor, device.motor.truth
    theta0 = motor.true_angle_rad
    hold = float(truth.holding_torque_nm(theta0))
    device.command_effort((hold + 0.5 * truth.stiction_nm) / truth.kt_nm_per_a)
    device.stream(1.0, rate_hz=100)
    assert motor.true_angle_rad == theta0 and motor.true_velocity_rad_s == 0.0
    device.command_effort((hold - 0.5 * truth.stiction_nm) / truth.kt_nm_per_a)
    device.stream(1.0, rate_hz=100)
    assert motor.true_angle_rad == theta0
    # Beyond the band the rotor breaks free.
    device.command_effort((hold + 1.5 * truth.stiction_nm) / truth.kt_nm_per_a)
    device.stream(0.2, rate_hz=100)
    assert motor.true_angle_rad != theta0
    device.close()


@pytest.mark.parametrize("profile", ["gbm2804", "drone1306", "joint24n22p", "arm5208"])
def test_holding_effort_equals_true_cogging_within_friction_and_noise(profile):
    with open_device(f"sim://{profile}?seed=2&unit=1") as device:
        truth = device.motor.truth
        device.set_mode(ControlMode.POSITION)
        device.arm()
        start = float(device.read_state()["angle_rad"])
        target = start
        errors, bands = [], []
        for i in range(12):
            previous, target = target, start + 2 * math.pi * (i + 0.37) / 12
            move_to(device, previous, target, speed_rad_s=2.0)
            samples = device.stream(0.6, rate_hz=1000)[300:]
            angle = samples["angle_rad"].mean()
            errors.append(samples["effort"].mean() - truth.holding_effort_in_encoder_frame(angle))
            bands.append(truth.stiction_nm / truth.kt_nm_per_a + 4 * samples["effort"].std() / math.sqrt(30))
    errors, bands = np.abs(errors), np.array(bands)
    assert np.all(errors <= bands), (errors, bands)
    # ...and the error is real friction, not a bias of the whole method: it changes sign with approach.
    # (Boxcar-averaged samples: drone1306 rests at about a tenth of its band here.)
    assert errors.max() > 0.05 * truth.stiction_nm / truth.kt_nm_per_a


def test_same_seed_same_samples_other_seed_other_noise():
    def run(url):
        with open_device(url) as device:
            device.set_mode(ControlMode.POSITION)
            device.arm()
            return device.stream(0.3)

    a, b = run("sim://gbm2804?seed=5"), run("sim://gbm2804?seed=5")
    assert a.tobytes() == b.tobytes()
    c = run("sim://gbm2804?seed=6")
    assert not np.array_equal(a["effort"], c["effort"])


def test_units_differ_like_a_fleet():
    profile = load_profile("gbm2804")
    units = [draw_unit(profile, u) for u in range(12)]
    assert len({u.serial_number for u in units}) == 12
    assert np.array_equal(draw_unit(profile, 3).cogging_amplitudes_nm, units[3].cogging_amplitudes_nm)
    main = np.array([u.cogging_amplitudes_nm[list(u.cogging_orders).index(84)] for u in units])
    spread = main.std() / main.mean()
    assert 0.04 < spread < 0.3  # the profile's 12 % unit-to-unit spread, drawn
    assert abs(main.mean() / 1.8e-3 - 1) < 0.15  # around the nominal 1.8 mNm
    frictions = np.array([u.coulomb_nm for u in units])
    assert frictions.std() > 0


def test_back_emf_limits_speed_and_heating_weakens_magnets():
    device = _effort_mode("sim://gbm2804")
    device.command_effort(0.6)
    samples = device.stream(3.0, rate_hz=200)
    truth = device.motor.truth
    top_speed = abs(samples["velocity_rad_s"][-50:]).mean()
    no_load_limit = 12.0 / math.sqrt(3) * 1.5 / truth.kt_nm_per_a
    assert 0.5 * no_load_limit < top_speed < no_load_limit
    assert samples["temperature_c"][-1] > samples["temperature_c"][0]
    device.close()


@pytest.mark.parametrize("profile", ["gbm2804", "drone1306", "joint24n22p", "arm5208"])
def test_every_unit_starts_at_rest(profile):
    """A motor on the bench is still before it is armed: in a detent, or an arm hanging down."""
    for unit in range(3):
        with open_device(f"sim://{profile}?unit={unit}") as device:
            assert device.motor.true_velocity_rad_s == 0.0
            samples = device.stream(0.2, rate_hz=100)
            assert np.ptp(samples["angle_rad"]) < 1e-2


@pytest.mark.parametrize("seed", [0, 1])
def test_holding_current_includes_the_torque_ripple(seed):
    """The truth a calibration is judged against is the current that holds the rotor: cogging
    over Kt times the driver's torque ripple (here exaggerated to 30 % at 6 x electrical; at
    these rest angles it scales Kt by 0.74 and 1.27). Just inside the stiction band by that
    current the rotor stays; just outside it breaks free."""
    profile = load_profile("joint24n22p")
    sim = profile.require_sim()
    rippled = dataclasses.replace(profile, sim=dataclasses.replace(
        sim, driver=dataclasses.replace(sim.driver, torque_ripple_6x_fraction=0.3)))
    with SimDevice(SimMotor(rippled, unit=0, seed=seed)) as device:
        device.set_mode(ControlMode.EFFORT)
        device.arm()
        motor, truth = device.motor, device.motor.truth
        theta0 = motor.true_angle_rad
        hold = float(truth.holding_torque_nm(theta0))
        per_amp = float(truth.kt_nm_per_a * truth.torque_ripple_factor(theta0))
        assert abs(per_amp / truth.kt_nm_per_a - 1) > 0.2
        assert truth.holding_effort_in_encoder_frame(truth.encoder_angle(theta0)) == pytest.approx(hold / per_amp)
        for inside in (0.85, -0.85):
            device.command_effort((hold + inside * truth.stiction_nm) / per_amp)
            device.stream(0.5, rate_hz=100)
            assert motor.true_angle_rad == theta0
        device.command_effort((hold + 1.15 * truth.stiction_nm) / per_amp)
        device.stream(0.2, rate_hz=100)
        assert motor.true_angle_rad != theta0
