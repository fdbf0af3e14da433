"""mavcal characterize: ripple against PWM frequency, decomposed, checked against the
simulator's truth; the PWM frequency is restored on every exit path; devices that cannot
change it exit 6; the parameter command over serial and CAN; the pure analysis functions."""

from __future__ import annotations

import itertools
import json
import math
import re

import can
import numpy as np
import pytest
from click.testing import CliRunner

from mavcal.analysis import ripple
from mavcal.characterize import CharacterizeSettings, characterize, default_fast_speed
from mavcal.cli import cli
from mavcal.device import DeviceError, DeviceFault, DriverParameter, open_device
from mavcal.errors import ExitCode, InputError
from mavcal.harmonics import fit_harmonics
from mavcal.profiles import load_profile, shipped_profiles
from mavcal.progress import Progress
from mavcal.protocol.messages import ErrorCode
from mavcal.sim import SimMotor, draw_unit
from mavcal.sim.server import SimFirmware, _Refused
from mavcal.sim.server_can import CanTransport
from mavcal.sim.server_odrive import ODriveSimFirmware, RawCanTransport
from mavcal.sim.server_serial import PtyTransport
from mavcal.sim.transport import SimServer

from .test_transport_fakes import firmware, serve

PWM = DriverParameter.PWM_FREQUENCY_HZ
FREQS = (32e3, 64e3, 96e3, 128e3, 192e3)
_channels = itertools.count()


def _profile_with_deadtime(tmp_path, factor):
    """gbm2804 with its dead time scaled (same name: the same drawn unit)."""
    text = shipped_profiles()["gbm2804"].read_text()
    path = tmp_path / f"gbm2804-dt{factor:g}.toml"
    path.write_text(re.sub(r'deadtime = "100 ns"', f'deadtime = "{100 * factor:g} ns"', text))
    assert load_profile(path).sim.driver.deadtime_s == pytest.approx(100e-9 * factor)
    return path


def _run(profile_path, **overrides):
    profile = load_profile(str(profile_path))
    device = open_device(f"sim://{profile_path}")
    with device:
        result = characterize(device, profile, CharacterizeSettings(FREQS, friction_speeds_rad_s=(), **overrides))
    return result, device.motor


@pytest.fixture(scope="module")
def doubled(tmp_path_factory):
    """The same motor characterized with the profile's dead time and with it doubled."""
    tmp = tmp_path_factory.mktemp("deadtime")
    return _run(_profile_with_deadtime(tmp, 1)), _run(_profile_with_deadtime(tmp, 2))


def _components(result, name):
    return np.array([row["components"][name] for row in result.document["pwm_sweep"]])


def test_doubling_the_dead_time_doubles_its_component_and_leaves_cogging(doubled):
    (base, _), (double, _) = doubled
    ratio = _components(double, "dead_time") / _components(base, "dead_time")
    assert np.all((ratio > 1.6) & (ratio < 2.4)), ratio
    cogging = _components(double, "cogging") / _components(base, "cogging")
    assert np.all(np.abs(cogging - 1) < 0.15), cogging
    # the law behind it: the dead time fitted from the 6x residual's slope against the PWM frequency
    # is the simulated driver's (100 ns, then 200 ns; fitted 98.8 and 198 ns), within 5 %
    for result, dead_time_s in ((base, 100e-9), (double, 200e-9)):
        assert result.document["model"]["params"]["deadtime_effective_s"] == pytest.approx(dead_time_s, rel=0.05)


def test_the_recommendation_sits_at_or_next_to_the_measured_minimum_and_the_model_fits(doubled):
    for result, _ in doubled:
        doc = result.document
        f = np.array([row["pwm_hz"] for row in doc["pwm_sweep"]])
        i = int(np.argmin([row["ripple_rms"] for row in doc["pwm_sweep"]]))
        assert doc["measured_minimum_pwm_hz"] == f[i]
        assert f[max(i - 1, 0)] <= doc["recommended_pwm_hz"] <= f[min(i + 1, f.size - 1)]
        assert doc["model"]["r2"] >= 0.9
    # more dead time moves the optimum down: f* = sqrt(b / a) with a doubled -> / sqrt(2)
    (base, _), (double, _) = doubled
    assert 0.6 < double.recommended_pwm_hz / base.recommended_pwm_hz < 0.8


def test_components_match_the_simulators_truth(doubled):
    (result, motor), _ = doubled
    pr, truth, doc = motor.profile, motor.truth, result.document
    kt = doc["kt_nm_per_a"]["value"]
    keep = truth.cogging_orders > 1
    cogging_truth = math.sqrt(np.sum(truth.cogging_amplitudes_nm[keep] ** 2) / 2)
    assert np.allclose(_components(result, "cogging"), cogging_truth, rtol=0.1)
    fast = doc["speeds_rad_s"]["fast"]
    assert fast == default_fast_speed(pr)
    leak = min(1.0, 6 * pr.motor.pole_pairs * fast / (2 * math.pi * pr.controller.current_bandwidth_hz))
    f = np.array(FREQS)
    v, r, inductance = pr.driver.bus_voltage_v, pr.motor.phase_resistance_ohm, pr.motor.phase_inductance_h
    dead_time_truth = v * pr.sim.driver.deadtime_s * f / r * leak / math.sqrt(2) * kt  # 6x harmonic, RMS, Nm
    assert np.allclose(_components(result, "dead_time"), dead_time_truth, rtol=0.1)
    ripple_truth = v / (8 * math.sqrt(3) * inductance * f) * kt  # uniform within +-V/(8 L f)
    # near and below the sensor's noise the floor's own error dominates: within 3 sigma or 5 %
    error = np.array([row["uncertainties"]["current_ripple"] for row in doc["pwm_sweep"]])
    assert np.all(np.abs(_components(result, "current_ripple") - ripple_truth) < 3 * error + 0.05 * ripple_truth)
    params = doc["model"]["params"]
    assert params["inductance_effective_h"] == pytest.approx(inductance, rel=0.05)
    assert params["deadtime_effective_s"] == pytest.approx(pr.sim.driver.deadtime_s, rel=0.1)
    assert doc["encoder_eccentricity_rad"]["value"] == pytest.approx(truth.eccentricity_rad, rel=0.03)
    # every component comes with a finite, positive uncertainty
    for row in doc["pwm_sweep"]:
        assert all(u is not None and u > 0 for u in row["uncertainties"].values()), row["uncertainties"]


def test_the_pwm_frequency_is_restored_after_a_run(doubled):
    (result, motor), _ = doubled
    assert motor.pwm_frequency_hz == load_profile("gbm2804").sim.driver.pwm_frequency_hz
    assert not motor.armed
    assert result.document["provenance"]["original_pwm_hz"] == motor.pwm_frequency_hz


QUICK = dict(slow_speed_rad_s=2.0, fast_s=0.5, friction_speeds_rad_s=(), ramp_s=0.1)


class _InterruptAt(Progress):
    def __init__(self, at: int):
        self.at, self.count = at, 0

    def advance(self, done, detail=""):
        self.count += 1
        if self.count == self.at:
            raise KeyboardInterrupt


def test_a_failed_restore_says_so():
    device = open_device("sim://gbm2804?inject=disconnect@cmd30")
    with device:
        with pytest.raises(DeviceError, match="could not restore the PWM frequency to 24000 Hz"):
            characterize(device, device.motor.profile, CharacterizeSettings((32e3, 64e3), **QUICK))
        assert not device.motor.armed


@pytest.mark.parametrize("how", ["fault", "interrupt", "bad frequency"])
def test_the_pwm_frequency_is_restored_and_the_motor_disarmed_on_every_exit_path(how):
    url = "sim://gbm2804?inject=overcurrent@cmd30" if how == "fault" else "sim://gbm2804"
    freqs = (32e3, 900e3) if how == "bad frequency" else (32e3, 64e3)
    device = open_device(url)
    with device:
        motor = device.motor
        before = (motor.pwm_frequency_hz, motor.time_s)
        expected = {"fault": DeviceFault, "interrupt": KeyboardInterrupt, "bad frequency": InputError}[how]
        with pytest.raises(expected):
            characterize(device, motor.profile, CharacterizeSettings(freqs, **QUICK),
                         _InterruptAt(4) if how == "interrupt" else None)
        assert motor.pwm_frequency_hz == before[0]
        assert not motor.armed
        if how == "bad frequency":
            assert motor.time_s == before[1]  # refused before anything ran


def test_cli_writes_the_json_and_report_and_prints_json(tmp_path):
    out = tmp_path / "char"
    result = CliRunner().invoke(cli, ["characterize", "--device", "sim://gbm2804", "--pwm-frequencies", "32k,96k,192k",
                                      "-o", str(out), "--slow-speed", "2", "--fast-time", "0.5",
                                      "--friction-speeds", "1,4,16", "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc == json.loads((out / "characterize.json").read_text())
    assert [row["pwm_hz"] for row in doc["pwm_sweep"]] == [32e3, 96e3, 192e3]
    assert set(doc["pwm_sweep"][0]["components"]) == {"cogging", "friction", "dead_time", "current_ripple", "residual"}
    assert doc["unit"] == "Nm" and {"params", "uncertainties", "r2"} <= set(doc["model"])
    assert doc["friction_vs_speed"]["speeds_rad_s"] == [1.0, 4.0, 16.0]
    html = (out / "characterize.html").read_text()
    assert html.count("data:image/png;base64,") == 2 and "Torque ripple against PWM frequency" in html
    # the saved runs analyze again offline to the same document; analysis options still apply
    again = CliRunner().invoke(cli, ["characterize", "--input", str(out / "characterize-runs.npz"), "-o",
                                     str(tmp_path / "again"), "--json"])
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout) == doc
    weighted = CliRunner().invoke(cli, ["characterize", "--input", str(out / "characterize-runs.npz"), "-o",
                                        str(tmp_path / "weighted"), "--switching-weight", "2", "--json"])
    weighted_doc = json.loads(weighted.stdout)
    assert weighted_doc["recommended_pwm_hz"] < doc["recommended_pwm_hz"]
    assert weighted_doc["pwm_sweep"] == doc["pwm_sweep"]


@pytest.mark.parametrize("args, message", [
    (["--pwm-frequencies", "24k"], "at least two"),
    (["--pwm-frequencies", "24k,abc"], "not a number"),
    (["--pwm-frequencies", "24k,48k", "--pwm-range", "50k"], "LOW,HIGH"),
    (["--pwm-frequencies", "24k,1M"], "not a number"),
    (["--pwm-frequencies", "24k,500k"], "outside"),
    ([], "--pwm-frequencies is required"),
    (["--input", "nothing.npz"], "one of them"),
])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    result = CliRunner().invoke(cli, ["characterize", "--device", "sim://gbm2804", "-o", str(tmp_path / "x"), *args])
    assert result.exit_code == ExitCode.INPUT, result.output
    assert message in result.output and "Traceback" not in result.output


def test_odrive_over_can_simple_exits_6_before_anything_moves(tmp_path):
    channel = f"char-odrive-{next(_channels)}"
    fw = ODriveSimFirmware(SimMotor(load_profile("gbm2804"), unit=0, seed=3), node=3, watchdog_s=0.3)
    armed = []
    arm = fw.motor.arm
    fw.motor.arm = lambda mode: (armed.append(mode), arm(mode))
    with SimServer(fw, RawCanTransport(can.Bus(interface="virtual", channel=channel)), channel).start():
        result = CliRunner().invoke(cli, ["characterize", "--device", f"odrive-can://{channel}?node=3&interface=virtual",
                                          "--profile", "gbm2804", "--pwm-frequencies", "24k,48k", "-o", str(tmp_path)])
    assert armed == []  # refused before anything was energized
    assert result.exit_code == ExitCode.UNSUPPORTED, result.output
    assert "cannot read its PWM frequency" in result.output


def _parameters_round_trip(url, motor):
    with open_device(url) as device:
        assert device.driver_parameter(PWM) == 24e3
        assert device.set_driver_parameter(PWM, 48e3) == 48e3 == motor.pwm_frequency_hz
        assert device.set_driver_parameter(DriverParameter.DEADTIME_S, 2.5e-7) == 2.5e-7 == motor.deadtime_s
        with pytest.raises(InputError, match="outside|rejected"):  # CAN errors carry no text
            device.set_driver_parameter(PWM, 1e6)
        device.arm()
        with pytest.raises(InputError, match="disarm"):
            device.set_driver_parameter(PWM, 32e3)
        device.disarm()
        assert device.driver_parameter(PWM) == 48e3


def test_driver_parameters_over_serial():
    fw, transport = firmware(), PtyTransport()
    with serve(fw, transport, "pty"):
        _parameters_round_trip(f"serial://{transport.path}", fw.motor)


def test_driver_parameters_over_can():
    channel = f"char-can-{next(_channels)}"
    fw = firmware()
    with serve(fw, CanTransport(can.Bus(interface="virtual", channel=channel), 2), channel):
        _parameters_round_trip(f"can://virtual/{channel}?node=2", fw.motor)


def test_firmware_without_the_optional_parameter_command_exits_6(tmp_path, monkeypatch):
    def unknown(self, c, a):
        raise _Refused(ErrorCode.UNKNOWN_COMMAND, c.name)

    monkeypatch.setattr(SimFirmware, "_driver_parameter", unknown)
    fw, transport = firmware(), PtyTransport()
    with serve(fw, transport, "pty"):
        result = CliRunner().invoke(cli, ["characterize", "--device", f"serial://{transport.path}", "--profile",
                                          "gbm2804", "--pwm-frequencies", "24k,48k", "-o", str(tmp_path)])
    assert result.exit_code == ExitCode.UNSUPPORTED, result.output
    assert "GET_PARAM: not supported by the device" in result.output


def test_kt_from_a_known_gravity_load(tmp_path):
    truth = draw_unit(load_profile("arm5208"), 0)
    device = open_device("sim://arm5208")
    with device:
        result = characterize(device, device.motor.profile,
                              CharacterizeSettings((24e3, 48e3), load_nm=truth.gravity_torque_nm, **QUICK))
    kt = result.document["kt_nm_per_a"]
    assert kt["source"] == "load" and kt["value"] == pytest.approx(truth.kt_nm_per_a, rel=0.03)
    assert 0 < kt["stderr"] < 0.01 * kt["value"]
    load_rms = truth.gravity_torque_nm / math.sqrt(2)  # a load is not ripple: left out of the total
    assert all(row["ripple_rms"] < 0.5 * load_rms for row in result.document["pwm_sweep"])


def test_friction_against_speed_matches_the_truth():
    truth = draw_unit(load_profile("gbm2804"), 0)
    device = open_device("sim://gbm2804")
    with device:
        result = characterize(device, device.motor.profile, CharacterizeSettings(
            (24e3, 48e3), slow_speed_rad_s=2.0, fast_s=0.5, ramp_s=0.1, friction_speeds_rad_s=(0.5, 2, 8, 30, 54)))
    fr = result.document["friction_vs_speed"]
    assert fr["coulomb_nm"]["value"] == pytest.approx(truth.coulomb_nm, rel=0.15)
    viscous = fr["viscous_nm_s_per_rad"]
    assert abs(viscous["value"] - truth.viscous_nm_s_per_rad) < 3 * viscous["stderr"] + 0.3 * truth.viscous_nm_s_per_rad
    assert fr["stribeck_excess_nm"] is None and "not resolved" in fr["note"]  # 0.5 rad/s >> 0.05 rad/s


# --- the pure analysis functions on synthetic data ---------------------------------------------
def _synthetic(a=2e-9, b=30.0, c=1.5e-3, freqs=FREQS):
    out = []
    for f in freqs:
        comps = {"cogging": ripple.Estimate(c, 1e-6), "friction": ripple.Estimate(0.0, 1e-6),
                 "dead_time": ripple.Estimate(a * f, 1e-6), "current_ripple": ripple.Estimate(b / f, 1e-6),
                 "residual": ripple.Estimate(0.0, 1e-6)}
        out.append(ripple.Decomposition(f, math.sqrt(c**2 + (a * f) ** 2 + (b / f) ** 2), comps))
    return out


def test_the_model_recovers_exact_laws_and_recommends_their_optimum():
    model = ripple.fit_ripple_model(_synthetic())
    assert model.dead_time_per_hz.value == pytest.approx(2e-9)
    assert model.current_ripple_hz.value == pytest.approx(30.0)
    assert model.constant_rms.value == pytest.approx(1.5e-3)
    assert model.r2 == pytest.approx(1.0)
    assert model.recommend(32e3, 192e3) == pytest.approx(math.sqrt(30.0 / 2e-9))
    assert model.recommend(32e3, 100e3) == pytest.approx(100e3, rel=1e-3)  # clipped to the allowed range
    assert model.recommend(32e3, 192e3, switching_weight=1.0) < 0.9 * math.sqrt(30.0 / 2e-9)


def test_decompose_names_what_is_left_the_residual():
    fit = fit_harmonics(np.linspace(0, 2 * np.pi, 100, endpoint=False), np.zeros(100), [1])
    mech = ripple.MechanicalRipple(ripple.Estimate(3.0, 0.1), ripple.Estimate(4.0, 0.1), 6.0, fit)
    drv = ripple.DriverRipple(ripple.Estimate(1.0, 0.1), ripple.Estimate(2.0, 0.1), 0.5, 4.0, fit)
    d = ripple.decompose(24e3, mech, drv)
    assert d.ripple_rms == pytest.approx(math.hypot(6.0, 4.0))
    assert d.components["residual"].value == pytest.approx(math.sqrt(52 - 9 - 16 - 1 - 4))


def test_driver_ripple_separates_the_6x_harmonic_from_broadband_ripple_and_sensor_noise():
    rng = np.random.default_rng(5)
    n, pole_pairs = 200_000, 7
    angle = np.linspace(0, 40 * np.pi, n)
    noise = 0.004 * rng.standard_normal(n)
    current = 0.003 * np.cos(6 * pole_pairs * angle + 0.3) + 0.02 * rng.uniform(-1, 1, n) + noise
    floor = np.std(0.004 * rng.standard_normal(4000))
    d = ripple.driver_ripple(angle, current, pole_pairs, floor, 4000)
    assert d.dead_time_rms.value == pytest.approx(0.003 / math.sqrt(2), rel=0.05)
    assert d.current_ripple_rms.value == pytest.approx(0.02 / math.sqrt(3), rel=0.05)


def test_friction_vs_speed_resolves_stribeck_when_the_speeds_reach_down_to_it():
    v = np.array([0.01, 0.02, 0.04, 0.08, 0.16, 0.5, 2.0, 8.0])
    y = 0.3 + 0.15 * np.exp(-((v / 0.05) ** 2)) + 0.01 * v
    fr = ripple.friction_vs_speed(v, y + np.random.default_rng(1).normal(0, 1e-4, v.size), np.full(v.size, 1e-4))
    assert fr.coulomb.value == pytest.approx(0.3, rel=0.01)
    assert fr.stribeck_excess.value == pytest.approx(0.15, rel=0.05)
    assert fr.stribeck_velocity_rad_s.value == pytest.approx(0.05, rel=0.05)
    assert fr.viscous_per_rad_s.value == pytest.approx(0.01, rel=0.05)


def test_eccentricity_and_kt_from_a_synthetic_effort():
    theta = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    eps, k = 0.004, 84
    true_angle = theta - eps * np.sin(theta + 0.7)  # what a measured angle theta hides
    effort = 0.02 * np.cos(k * true_angle) + 0.05 * np.cos(true_angle + 0.2)
    fit = fit_harmonics(theta, effort, [1, k - 1, k, k + 1])
    assert ripple.eccentricity_from_sidebands(fit, k).value == pytest.approx(eps, rel=0.005)
    assert ripple.kt_from_load(fit, 0.05 * 0.3).value == pytest.approx(0.3, rel=0.01)


def test_mechanical_ripple_counts_every_periodic_order_and_separates_friction_and_load():
    rng = np.random.default_rng(2)
    n = 40_000
    theta = np.concatenate([np.linspace(0, 2 * np.pi, n // 2), np.linspace(2 * np.pi, 0, n // 2)])
    direction = np.repeat([1.0, -1.0], n // 2)
    orders = np.arange(2, 120)  # a measured motor: every order, not only the predicted ones
    amps = 0.01 / orders**0.7
    cogging = (amps[:, None] * np.cos(orders[:, None] * theta + 0.3 * orders[:, None])).sum(axis=0)
    effort = cogging + 0.004 * direction + 0.05 * np.cos(theta + 1.0) + 0.001 * rng.standard_normal(n)
    mech = ripple.mechanical_ripple(theta, effort, direction, predicted=[12, 14, 84], fundamental=84,
                                    max_order=252, load_order=True)
    assert mech.cogging_rms.value == pytest.approx(math.sqrt(np.sum(amps**2) / 2), rel=0.01)
    assert mech.friction.value == pytest.approx(0.004, rel=0.01)
    assert ripple.kt_from_load(mech.fit, 0.05 * 0.2).value == pytest.approx(0.2, rel=0.01)


def test_characterize_over_serial_matches_in_process():
    """Over a link that cannot carry every control cycle the fast runs arrive boxcar-averaged;
    corrected for the average, the components agree with the in-process (every-cycle) run."""
    settings = CharacterizeSettings((32e3, 96e3), slow_speed_rad_s=2.0, fast_s=1.0, ramp_s=0.05,
                                    friction_speeds_rad_s=())
    fw, transport = firmware(), PtyTransport()
    with serve(fw, transport, "pty"):
        with open_device(f"serial://{transport.path}") as device:
            over_serial = characterize(device, fw.motor.profile, settings).document
        assert fw.motor.pwm_frequency_hz == 24e3 and not fw.motor.armed
    with open_device("sim://gbm2804?seed=3") as device:
        in_process = characterize(device, device.motor.profile, settings).document
    assert over_serial["provenance"]["measured_with"] == in_process["provenance"]["measured_with"]
    for a, b in zip(over_serial["pwm_sweep"], in_process["pwm_sweep"]):
        for name in ("cogging", "friction", "dead_time", "current_ripple"):
            error = math.hypot(a["uncertainties"][name], b["uncertainties"][name])
            assert abs(a["components"][name] - b["components"][name]) < 3 * error + 0.03 * b["components"][name], \
                (a["pwm_hz"], name)


def test_input_that_is_not_a_measurement_file_is_exit_2(tmp_path):
    bogus = tmp_path / "runs.npz"
    bogus.write_bytes(b"not numpy")
    result = CliRunner().invoke(cli, ["characterize", "--input", str(bogus), "-o", str(tmp_path / "x")])
    assert result.exit_code == ExitCode.INPUT and "not a characterize measurement file" in result.output
