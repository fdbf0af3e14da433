"""mavcal calibrate: the whole chain on the simulator, end to end through the CLI."""

from __future__ import annotations

import json

import pytest

from mavcal.model import CoggingModel
from mavcal.table import load_table


@pytest.mark.parametrize("profile,seed", [("gbm2804", 11), ("drone1306", 12)])
def test_calibrate_removes_at_least_85_percent_of_the_ripple(tmp_path, run_cli, profile, seed):
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", f"sim://{profile}?unit=1&seed={seed}", "-o", out, "--quiet")
    assert result.exit_code == 0, result.output
    for name in ("recording.mcap", "model.json", "table.h", "table.json", "table.csv", "table.bin",
                 "verify.json", "report.html", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["verify"]["pass"] is True
    assert summary["verify"]["reduction_rms_percent"] >= 85.0
    model = CoggingModel.load(out / "model.json")
    assert model.directions == "both" and model.harmonics
    assert load_table(out / "table.json").size >= 256
    for row in ("device", "collect", "fit", "table", "verify", "device time", "files"):
        assert any(line.startswith(row) for line in result.output.splitlines()), row
    # device time: collect + verify = total, in the summary and printed; the verification reused
    # the collection as its "off" run and measured only "on", one revolution at the same speed
    device = summary["device_time"]
    assert device["collect_s"] == pytest.approx(summary["collect"]["device_time_s"])
    assert device["verify_s"] == pytest.approx(summary["verify"]["device_time_s"])
    assert device["total_s"] == pytest.approx(device["collect_s"] + device["verify_s"]) and device["total_s"] < 40
    assert f"verify {device['verify_s']:.1f} s = {device['total_s']:.1f} s" in result.output
    speed = summary["collect"]["sweep_speed_rad_s"]
    assert f"sweep at {speed:g} rad/s" in result.output
    assert summary["verify"]["reference"] == "the calibration's own sweep"
    assert f"at {speed:g} rad/s" in summary["verify"]["measurement"]
    assert device["verify_s"] < 0.6 * device["collect_s"]
    verify_doc = json.loads((out / "verify.json").read_text())
    assert set(verify_doc["recordings"]) == {"sweep_on"}


def test_calibrate_fails_verification_with_exit_5(tmp_path, run_cli):
    """An impossible requirement is reported as a failed verification, with the files kept."""
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", "sim://gbm2804?seed=13", "-o", out, "--quiet", "--full",
                     "--no-report", "--thorough", "--verify-points", "31", "--require-reduction", "100")
    assert result.exit_code == 5, result.output
    assert "below the required 100 %" in result.output
    assert (out / "verify.json").exists() and (out / "table.h").exists()
    doc = json.loads((out / "verify.json").read_text())
    assert doc["ripple"]["measurement"].startswith("holds, 31 points") and "hold_off" in doc["recordings"]


def test_calibrate_needs_a_profile_for_real_devices(run_cli, tmp_path):
    result = run_cli("calibrate", "--device", "serial:///dev/ttyNOPE", "-o", tmp_path / "x")
    assert result.exit_code == 2 and "--profile is required" in result.output
