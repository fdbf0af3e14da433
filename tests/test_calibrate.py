"""mavcal calibrate: the whole chain on the simulator, end to end through the CLI."""

from __future__ import annotations

import json

import pytest

from mavcal.model import CoggingModel
from mavcal.table import load_table


@pytest.mark.parametrize("profile,seed", [("gbm2804", 11), ("drone1306", 12)])
def test_calibrate_removes_at_least_85_percent_of_the_ripple(tmp_path, run_cli, profile, seed):
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", f"sim://{profile}?unit=1&seed={seed}", "-o", out,
                     "--verify-points", "61")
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
    for row in ("device", "collect", "fit", "table", "verify", "files"):
        assert any(line.startswith(row) for line in result.output.splitlines()), row


def test_calibrate_fails_verification_with_exit_5(tmp_path, run_cli):
    """An impossible requirement is reported as a failed verification, with the files kept."""
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", "sim://gbm2804?seed=13", "-o", out, "--quiet", "--no-until-converged",
                     "--no-report", "--verify-points", "31", "--require-reduction", "100")
    assert result.exit_code == 5, result.output
    assert "below the required 100 %" in result.output
    assert (out / "verify.json").exists() and (out / "table.h").exists()


def test_calibrate_needs_a_profile_for_real_devices(run_cli, tmp_path):
    result = run_cli("calibrate", "--device", "serial:///dev/ttyNOPE", "-o", tmp_path / "x")
    assert result.exit_code == 2 and "--profile is required" in result.output
