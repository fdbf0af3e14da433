"""mavcal verify: the ripple measured with compensation off and on, on the device itself."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mavcal.angles import AngleFrame
from mavcal.device import CompensationTable, open_device, register_backend
from mavcal.device.sim import SimDevice
from mavcal.device.values import Capability, DeviceInfo
from mavcal.export import write_table
from mavcal.model import CoggingModel, ModelHarmonic
from mavcal.profiles import load_profile
from mavcal.table import build_table
from mavcal.verify import VerifySettings, verify_table

GRID = 2 * np.pi * np.arange(4096) / 4096


def truth_table(url: str, scale: float = 1.0) -> CompensationTable:
    """The unit's own holding effort, sampled: what a perfect calibration would produce."""
    with open_device(url) as device:
        values = device.motor.truth.holding_effort_in_encoder_frame(GRID)
    return CompensationTable(scale * (values - values.mean()), "A")


def truth_model_file(tmp_path, url: str, scale: float = 1.0):
    """A model file whose harmonics are the unit's true cogging (encoder-frame sidebands included)."""
    with open_device(url) as device:
        effort = device.motor.truth.cogging_effort_in_encoder_frame(GRID)
    spectrum = np.fft.rfft(effort) / GRID.size * 2
    orders = np.flatnonzero(np.abs(spectrum) > 1e-5 * np.abs(spectrum).max())
    orders = orders[orders > 0]
    harmonics = [ModelHarmonic(int(k), scale * float(abs(spectrum[k])), float(np.angle(spectrum[k]))) for k in orders]
    model = CoggingModel(harmonics, "A", AngleFrame(cpr=16384), 12, 14, 0.095)
    path = tmp_path / "table.json"
    write_table(build_table(model, size=2048, dtype="float32"), path, "json")
    return path


URL = "sim://gbm2804?unit=2&seed=9"
THOROUGH = VerifySettings(thorough=True, points=31, sweep=False)


def test_a_perfect_table_removes_the_ripple(tmp_path):
    profile = load_profile("gbm2804")
    with open_device(URL) as device:
        result = verify_table(device, profile, truth_table(URL), THOROUGH, tmp_path)
        table, enabled = device.compensation()
    h = result.ripple
    assert result.passed and h["reduction_rms_percent"] > 90
    assert h["rms_on"] < 0.1 * h["rms_off"]
    assert h["noise_floor"] < 0.1 * h["rms_off"]
    assert enabled and table is not None  # --keep: a passing table stays enabled
    assert {"hold_off", "hold_on"} <= set(result.recordings)


def test_a_wrong_sign_table_makes_it_worse_and_is_restored(tmp_path):
    profile = load_profile("gbm2804")
    with open_device(URL) as device:
        result = verify_table(device, profile, truth_table(URL, -1.0), THOROUGH, tmp_path)
        _, enabled = device.compensation()
    assert not result.passed
    assert result.ripple["rms_on"] > 1.5 * result.ripple["rms_off"]
    assert result.ripple["reduction_rms_percent"] < -50
    assert not enabled  # compensation was off before verification: off after (the table stays, disabled)


def test_previous_compensation_is_restored_on_interruption(tmp_path, monkeypatch):
    profile = load_profile("gbm2804")
    previous = CompensationTable(np.full(8, 0.001), "A")
    with open_device(URL) as device:
        device.upload_table(previous)
        device.set_compensation(True)
        calls = []
        real_stream = SimDevice.stream

        def interrupt_later(self, duration_s, rate_hz=None):
            calls.append(1)
            if len(calls) == 400:
                raise KeyboardInterrupt
            return real_stream(self, duration_s, rate_hz)

        monkeypatch.setattr(SimDevice, "stream", interrupt_later)
        with pytest.raises(KeyboardInterrupt):
            verify_table(device, profile, truth_table(URL), THOROUGH, tmp_path)
        monkeypatch.undo()
        table, enabled = device.compensation()
        assert enabled and np.array_equal(table.values, previous.values)
        assert not device.motor.armed


def test_cli_pass_writes_the_result(tmp_path, run_cli):
    table = truth_model_file(tmp_path, URL)
    out = tmp_path / "verify.json"
    result = run_cli("verify", "--device", URL, table, "-o", out, "--thorough", "--points", "31")
    assert result.exit_code == 0, result.output
    assert "PASS" in result.output
    doc = json.loads(out.read_text())
    assert doc["schema"] == "mavcal.verify-result" and doc["pass"] is True
    assert doc["ripple"]["reduction_rms_percent"] > 90
    assert len(doc["ripple"]["effort_off"]) == len(doc["ripple"]["angle_rad"]) == doc["ripple"]["points"]
    assert doc["sweep"]["velocity_ripple_on"] < doc["sweep"]["velocity_ripple_off"]
    assert doc["sweep"]["tracking_error_rms_on"] < 0.5 * doc["sweep"]["tracking_error_rms_off"]


def test_cli_fail_exits_5(tmp_path, run_cli):
    table = truth_model_file(tmp_path, URL, scale=0.3)
    result = run_cli("verify", "--device", URL, table,
                     "--require-reduction", "90")
    assert result.exit_code == 5, result.output
    assert "FAIL" in result.output and "below the required 90 %" in result.output


class NoCompensation(SimDevice):
    """A device whose protocol has no table upload (like ODrive's CAN Simple)."""

    scheme = "nocomp"

    def info(self) -> DeviceInfo:
        info = super().info()
        return DeviceInfo(**{**info.__dict__, "capabilities": info.capabilities - {Capability.COMPENSATION}})


def test_unsupported_device_exits_6(tmp_path, run_cli):
    register_backend("nocomp", NoCompensation)
    table = truth_model_file(tmp_path, URL)
    result = run_cli("verify", "--device", "nocomp://gbm2804", "--profile", "gbm2804", table, "--quiet")
    assert result.exit_code == 6 and "cannot take a table, so nothing can be verified on it" in result.output
    assert "--format odrive or moteus" in result.output and "Traceback" not in result.output


def test_bad_table_file_exits_2(tmp_path, run_cli):
    bad = tmp_path / "t.json"
    bad.write_text("{}")
    result = run_cli("verify", "--device", URL, bad)
    assert result.exit_code == 2 and result.output.count("\n") == 1
    assert run_cli("verify", "--device", "serial:///dev/nonexistent", bad).exit_code == 2


def test_a_profile_for_another_motor_is_refused_with_strict_before_the_upload(tmp_path, run_cli, monkeypatch):
    from mavcal.device.sim import SimDevice

    uploads = []
    monkeypatch.setattr(SimDevice, "upload_table", lambda self, table: uploads.append(table))
    table = truth_model_file(tmp_path, URL)
    result = run_cli("verify", "--device", URL, "--profile", "drone1306", table, "--strict", "--points", "8")
    assert result.exit_code == 2 and "says 4096 encoder counts per revolution" in result.output
    assert uploads == []


# --- the short (default) measurement: one revolution forward, off and on -------------------

def _sweep(url, profile, path, *, compensation=None):
    """A calibration-like sweep on ``url`` (both directions, one pass), kept in memory."""
    from mavcal.collect import SweepSettings, collect
    with open_device(url) as device:
        if compensation is not None:
            device.upload_table(compensation)
            device.set_compensation(True)
        return collect(device, profile, SweepSettings.for_profile(profile, speed_rad_s=1.5), path).recording


def test_short_verify_measures_off_and_on_sweeps(tmp_path):
    profile = load_profile("gbm2804")
    with open_device(URL) as device:
        good = verify_table(device, profile, truth_table(URL), VerifySettings(sweep_speed_rad_s=1.5), tmp_path)
    with open_device(URL) as device:
        bad = verify_table(device, profile, truth_table(URL, -1.0), VerifySettings(sweep_speed_rad_s=1.5), tmp_path)
    assert good.passed and good.ripple["reduction_rms_percent"] > 90
    assert good.ripple["noise_floor"] < 0.1 * good.ripple["rms_off"]
    assert set(good.recordings) == {"sweep_off", "sweep_on"} and good.sweep is None
    assert good.ripple["reference"] == "measured" and "sweep forward at 1.5 rad/s" in good.ripple["measurement"]
    assert not bad.passed and bad.ripple["reduction_rms_percent"] < -50
    # one revolution each, with its run-ups: about 2 x 2 pi / 1.5 s of device time
    assert 2 * 2 * np.pi / 1.5 < good.device_time_s < 2 * 2 * np.pi / 1.5 + 3


def test_short_verify_uses_the_collection_as_off_reference(tmp_path):
    profile = load_profile("gbm2804")
    reference = _sweep(URL, profile, tmp_path / "collected.mcap")
    with open_device(URL) as device:
        reused = verify_table(device, profile, truth_table(URL), VerifySettings(), tmp_path, reference=reference)
    with open_device(URL) as device:
        measured = verify_table(device, profile, truth_table(URL), VerifySettings(sweep_speed_rad_s=1.5), tmp_path)
    assert set(reused.recordings) == {"sweep_on"} and reused.ripple["reference"] == "the calibration's own sweep"
    assert "at 1.5 rad/s" in reused.ripple["measurement"]  # the reference's speed
    assert reused.device_time_s < 0.6 * measured.device_time_s  # the off run is not repeated
    # the same figures as measuring "off" again on the same unit
    assert reused.ripple["rms_off"] == pytest.approx(measured.ripple["rms_off"], rel=0.02)
    assert reused.ripple["reduction_rms_percent"] == pytest.approx(measured.ripple["reduction_rms_percent"], abs=1.0)


@pytest.mark.parametrize("case", ["other unit", "compensation was on"])
def test_short_verify_measures_off_when_the_reference_does_not_match(tmp_path, case):
    profile = load_profile("gbm2804")
    if case == "other unit":
        reference = _sweep("sim://gbm2804?unit=3&seed=9", profile, tmp_path / "other.mcap")
    else:
        reference = _sweep(URL, profile, tmp_path / "on.mcap", compensation=truth_table(URL))
    with open_device(URL) as device:
        result = verify_table(device, profile, truth_table(URL), VerifySettings(), tmp_path, reference=reference)
    assert set(result.recordings) == {"sweep_off", "sweep_on"} and result.ripple["reference"] == "measured"
