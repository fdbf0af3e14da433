"""mavcal verify: the ripple measured with compensation off and on, on the device itself."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mavcal.angles import AngleFrame
from mavcal.device import CompensationTable, open_device, register_backend
from mavcal.device.base import Capability, DeviceInfo
from mavcal.device.sim import SimDevice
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
FAST = VerifySettings(points=31, sweep=False)


def test_a_perfect_table_removes_the_ripple(tmp_path):
    profile = load_profile("gbm2804")
    with open_device(URL) as device:
        result = verify_table(device, profile, truth_table(URL), FAST, tmp_path)
        table, enabled = device.compensation()
    h = result.hold
    assert result.passed and h["reduction_rms_percent"] > 90
    assert h["rms_on"] < 0.1 * h["rms_off"]
    assert h["noise_floor"] < 0.1 * h["rms_off"]
    assert enabled and table is not None  # --keep: a passing table stays enabled
    assert {"hold_off", "hold_on"} <= set(result.recordings)


def test_a_wrong_sign_table_makes_it_worse_and_is_restored(tmp_path):
    profile = load_profile("gbm2804")
    with open_device(URL) as device:
        result = verify_table(device, profile, truth_table(URL, -1.0), FAST, tmp_path)
        _, enabled = device.compensation()
    assert not result.passed
    assert result.hold["rms_on"] > 1.5 * result.hold["rms_off"]
    assert result.hold["reduction_rms_percent"] < -50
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
            verify_table(device, profile, truth_table(URL), FAST, tmp_path)
        monkeypatch.undo()
        table, enabled = device.compensation()
        assert enabled and np.array_equal(table.values, previous.values)
        assert not device.motor.armed


def test_cli_pass_writes_the_result(tmp_path, run_cli):
    table = truth_model_file(tmp_path, URL)
    out = tmp_path / "verify.json"
    result = run_cli("verify", "--device", URL, table, "-o", out, "--points", "31")
    assert result.exit_code == 0, result.output
    assert "PASS" in result.output
    doc = json.loads(out.read_text())
    assert doc["schema"] == "mavcal.verify-result" and doc["pass"] is True
    assert doc["hold"]["reduction_rms_percent"] > 90
    assert len(doc["hold"]["effort_off"]) == len(doc["hold"]["angle_rad"]) == doc["hold"]["points"]
    assert doc["sweep"]["velocity_ripple_on"] < doc["sweep"]["velocity_ripple_off"]
    assert doc["sweep"]["tracking_error_rms_on"] < 0.5 * doc["sweep"]["tracking_error_rms_off"]


def test_cli_fail_exits_5(tmp_path, run_cli):
    table = truth_model_file(tmp_path, URL, scale=0.3)
    result = run_cli("verify", "--device", URL, table, "--points", "31", "--no-sweep",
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
    assert result.exit_code == 6 and "does not support compensation" in result.output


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
