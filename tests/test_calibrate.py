"""mavcal calibrate: the whole chain on the simulator, end to end through the CLI."""

from __future__ import annotations

import json

import pytest

from mavcal.model import CoggingModel
from mavcal.table import load_table
from mavcal.table.build import model_sha256


@pytest.mark.parametrize("profile,seed", [("gbm2804", 11), ("drone1306", 12)])
def test_calibrate_removes_at_least_85_percent_of_the_ripple(tmp_path, run_cli, profile, seed):
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", f"sim://{profile}?unit=1&seed={seed}", "-o", out)
    assert result.exit_code == 0, result.output
    for name in ("recording.mcap", "model.json", "table.h", "table.json", "table.csv", "table.bin",
                 "verify.json", "report.html", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["verify"]["pass"] is True
    assert summary["verify"]["reduction_rms_percent"] >= 85.0
    model = CoggingModel.load(out / "model.json")
    assert model.directions == "both" and model.harmonics
    table = load_table(out / "table.json")
    assert table.size >= 256
    # the table keeps within its allowance of what the model leaves, and says what is left with it
    b = table.budget
    assert b.model_remaining_rms == pytest.approx(model.quality["remaining_ripple_rms_predicted"], rel=1e-12)
    assert b.total_rms <= b.allowance and summary["table"]["error_rms"] == pytest.approx(b.total_rms)
    assert summary["table"]["remaining_with_table_rms"] <= 1.06 * b.model_remaining_rms
    assert f"(predicted left with it: {summary['table']['remaining_with_table_rms']:.3g} A)" in result.output
    for row in ("device", "collect", "fit", "table", "verify", "device time", "files"):
        assert any(line.startswith(row) for line in result.output.splitlines()), row
    # device time: collect + verify = total, in the summary and printed; the verification reused
    # the collection as its "off" run and measured only "on", one revolution at the same speed:
    # the speed probe's forward revolution (it runs a revolution each way at twice the sweep speed)
    # where the motor has an order to probe that is no LCM multiple (gbm2804: 42 = 6 x 7 pole pairs),
    # else the sweep's (drone1306: 36 and 72 are LCM multiples)
    device = summary["device_time"]
    assert device["collect_s"] == pytest.approx(summary["collect"]["device_time_s"])
    assert device["verify_s"] == pytest.approx(summary["verify"]["device_time_s"])
    assert device["total_s"] == pytest.approx(device["collect_s"] + device["verify_s"]) and device["total_s"] < 40
    assert f"verify {device['verify_s']:.1f} s = {device['total_s']:.1f} s" in result.output
    speed = summary["collect"]["sweep_speed_rad_s"]
    assert f"sweep at {speed:g} rad/s" in result.output
    assert summary["verify"]["reference"] == "the calibration's own sweep"
    probe = summary["collect"]["probe_speed_rad_s"]
    assert probe == (2 * speed if profile == "gbm2804" else None)
    assert ("then one revolution each way at" in result.output) == (probe is not None)
    assert f"at {probe or speed:g} rad/s" in summary["verify"]["measurement"]
    assert ("<th>Speed probe</th>" in (out / "report.html").read_text()) == (probe is not None)
    assert device["verify_s"] < (0.35 if probe else 0.6) * device["collect_s"]
    verify_doc = json.loads((out / "verify.json").read_text())
    assert set(verify_doc["recordings"]) == {"sweep_on"}


def test_calibrate_fails_verification_with_exit_5(tmp_path, run_cli):
    """An impossible requirement is reported as a failed verification, with the files kept."""
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", "sim://gbm2804?seed=13", "-o", out, "--quiet", "--no-until-converged",
                     "--no-report", "--thorough", "--verify-points", "31", "--require-reduction", "100")
    assert result.exit_code == 5, result.output
    assert "below the required 100 %" in result.output
    assert (out / "verify.json").exists() and (out / "table.h").exists()
    doc = json.loads((out / "verify.json").read_text())
    assert doc["ripple"]["measurement"].startswith("holds, 31 points") and "hold_off" in doc["recordings"]


def test_calibrate_needs_a_profile_for_real_devices(run_cli, tmp_path):
    result = run_cli("calibrate", "--device", "serial:///dev/ttyNOPE", "-o", tmp_path / "x")
    assert result.exit_code == 2 and "--profile is required" in result.output


# --- no footguns, checks, traceability (issue 13) -------------------------------------------
# A short calibration: one pass of one revolution each way at 2 rad/s, no speed probe, no verify, no report.
FAST = ["--speed", "2", "--no-until-converged", "--revolutions", "1", "--probe-speed", "0", "--no-verify", "--no-report"]


def test_calibrate_requires_a_device(run_cli, tmp_path):
    result = run_cli("calibrate", "-o", tmp_path / "x")
    assert result.exit_code == 2 and "--device" in result.output
    assert not (tmp_path / "x").exists()


def test_a_used_output_directory_needs_force_which_clears_the_earlier_run(run_cli, tmp_path):
    out = tmp_path / "cal"
    out.mkdir()
    stale = {name: out / name for name in ("verify.json", "report.html", "report-spectrum.png", "table.moteus.txt")}
    for path in stale.values():
        path.write_text("from another motor\n")
    (out / "notes.txt").write_text("mine\n")
    refused = run_cli("calibrate", "--device", "sim://gbm2804", "-o", out, *FAST)
    assert refused.exit_code == 2 and "not empty" in refused.output and "--force" in refused.output
    assert all(p.exists() for p in stale.values()) and not (out / "recording.mcap").exists()
    result = run_cli("calibrate", "--device", "sim://gbm2804", "-o", out, "--force", *FAST, "--json")
    assert result.exit_code == 0, result.output
    assert not any(p.exists() for p in stale.values())  # nothing of the earlier run beside the new table
    assert (out / "notes.txt").read_text() == "mine\n" and (out / "table.h").exists()
    summary = json.loads(result.stdout)
    assert summary["collect"]["planned"] == 2 and summary["collect"]["method"] == "sweep"  # collect's options


def test_summary_and_tables_say_which_motor_they_belong_to(run_cli, tmp_path):
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", "sim://gbm2804?unit=4", "-o", out, *FAST, "-q", "--c-source")
    assert result.exit_code == 0, result.output
    trace = json.loads((out / "summary.json").read_text())["trace"]
    model_doc = CoggingModel.load(out / "model.json")
    assert trace["serial_number"] == "SIM-GBM2804-00004"
    assert trace["model_sha256"] == model_sha256(model_doc)
    assert 20.0 < trace["temperature_c"] < 40.0 and trace["mavcal_version"]
    assert trace["calibrated_utc"] is None  # the simulator has no wall clock (byte-stable recordings)
    header = (out / "table.h").read_text()
    assert '#define MAVCAL_COGGING_SERIAL "SIM-GBM2804-00004"' in header
    assert f'#define MAVCAL_COGGING_MODEL_SHA256 "{trace["model_sha256"]}"' in header
    assert json.loads((out / "table.json").read_text())["trace"] == trace
    assert "extern const int8_t mavcal_cogging_table[" in header  # --c-source: one definition, in table.c
    assert "const int8_t mavcal_cogging_table[MAVCAL_COGGING_SIZE] = {" in (out / "table.c").read_text()


def test_a_profile_for_another_motor_is_warned_about_and_refused_with_strict(run_cli, tmp_path):
    result = run_cli("calibrate", "--device", "sim://gbm2804", "--profile", "drone1306", "-o", tmp_path / "a", *FAST)
    assert result.exit_code == 0, result.output
    assert "says 4096 encoder counts per revolution, the device (simulator/gbm2804" in result.output
    assert "the measured cogging peaks at order 84; a 9N12P motor" in result.output
    strict = run_cli("calibrate", "--device", "sim://gbm2804", "--profile", "drone1306", "-o", tmp_path / "b",
                     *FAST, "--strict")
    assert strict.exit_code == 2 and "refused with --strict" in strict.output
    assert not (tmp_path / "b" / "recording.mcap").exists()  # refused before the motor moved


def test_a_lossy_vendor_map_fails_calibrate_with_exit_5_and_keeps_the_files(run_cli, tmp_path):
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", "sim://gbm2804", "-o", out, *FAST, "--format", "json",
                     "--format", "moteus")
    assert result.exit_code == 5 and "moteus map" in result.output and "--allow-lossy" in result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["table"]["moteus_map"]["within_budget"] is False
    assert (out / "table.moteus.txt").exists() and (out / "table.json").exists()
