"""Comparing two calibrations: a re-indexed encoder is a frame shift, not a different motor."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mavcal.analysis import fit_waveforms
from mavcal.analysis.compare import compare_models
from mavcal.angles import AngleFrame

from .conftest import FIXTURES
from .test_fit import TRUTH, hold_waveform

CPR = 16384


def _model(shift_counts=0, truth=TRUTH, seed=0):
    wave = hold_waveform(truth=truth, seed=seed)
    wave.frame = AngleFrame(cpr=CPR)
    # the same rotor read by an encoder whose zero moved by shift_counts: angle_b = angle_a - shift
    wave.angle_rad = wave.angle_rad - 2 * math.pi * shift_counts / CPR
    return fit_waveforms([wave], slots=12, poles=14)


def test_re_indexed_encoder_is_a_frame_shift():
    doc = compare_models(_model(seed=1), _model(shift_counts=37, seed=2), "before", "after")
    assert doc["shift_counts"] == pytest.approx(37, abs=0.5)
    assert doc["verdict"].startswith("same motor, frame shifted by")
    assert doc["relative_rms_difference_before_shift"] > 0.5
    assert doc["relative_rms_difference_after_shift"] < 0.05
    assert not doc["shift_ambiguous"]


def test_repeat_calibration_in_the_same_frame():
    doc = compare_models(_model(seed=1), _model(seed=2))
    assert doc["verdict"].startswith("same motor, same frame")
    assert abs(doc["shift_counts"]) < 0.5


def test_a_different_motor_is_different():
    other = {84: (0.012, 1.9), 12: (0.007, 0.3), 28: (0.004, -1.0)}
    doc = compare_models(_model(seed=1), _model(truth=other, seed=2))
    assert doc["verdict"].startswith("different")


def test_cli_compare_two_inputs_and_models(run_cli, tmp_path):
    csv = FIXTURES / "csv" / "hold_both.csv"
    shifted = tmp_path / "shifted.csv"
    lines = csv.read_text().splitlines()
    out = []
    for line in lines:
        if line[:1].isdigit():
            a, d, e = line.split(",")
            line = f"{float(a) + 0.01:.6f},{d},{e}"
        out.append(line)
    shifted.write_text("\n".join(out) + "\n")
    result = run_cli("fit", csv, shifted, "--slots", "12", "--poles", "14", "--compare", "-o", tmp_path / "cmp.json")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "cmp.json").read_text())
    assert doc["schema"] == "mavcal.model-comparison"
    assert doc["shift_rad"] == pytest.approx(-0.01, abs=2e-4)  # shifted(angle) = original(angle - 0.01)
    assert "same motor, frame shifted" in result.output
    model = tmp_path / "m.json"
    assert run_cli("fit", csv, "--slots", "12", "--poles", "14", "-o", model, "-q").exit_code == 0
    result = run_cli("fit", model, csv, "--slots", "12", "--poles", "14", "--compare", "--json")
    assert result.exit_code == 0
    assert json.loads(result.stdout)["relative_rms_difference_after_shift"] == pytest.approx(0, abs=1e-9)


def test_cli_compare_needs_two_inputs(run_cli):
    result = run_cli("fit", FIXTURES / "csv" / "hold_both.csv", "--compare")
    assert result.exit_code == 2 and "--compare needs exactly two inputs (got 1)" in result.output


def test_compare_refuses_different_effort_units():
    a = _model()
    b = _model(seed=3)
    b.effort_unit = "Nm"
    from mavcal.errors import InputError

    with pytest.raises(InputError, match="effort units differ"):
        compare_models(a, b)
    assert np.isfinite(compare_models(a, a)["correlation"])


@pytest.mark.parametrize("directions", ["both", "fwd"])
def test_two_sweeps_of_one_motor_differ_by_their_standard_errors(run_cli, tmp_path, directions):
    """Two sweeps of one simulated unit (different noise) differ, at the orders both models
    select, as their standard errors say: |difference| / combined standard error is Rayleigh,
    mean square 2. A sweep's least-squares standard errors rest on the residual's mean level,
    which the orders left out raise, and read 3-10x high (gbm2804: mean square / 2 of 0.07 with
    both directions, 0.10 forward only). With both, the noise the two directions' difference
    measures at each order is the one a repeat shows; with one, the residual spectrum's running
    floor there."""
    models = []
    for seed in (1, 2):
        recording, model_path = tmp_path / f"s{seed}.mcap", tmp_path / f"s{seed}.json"
        result = run_cli("collect", "--device", f"sim://gbm2804?seed={seed}", "--method", "sweep", "--speed", "0.5",
                         "--directions", directions, "-o", recording, "--quiet")
        assert result.exit_code == 0, result.output
        result = run_cli("fit", recording, "-o", model_path, "--quiet")
        assert result.exit_code == 0, result.output
        models.append(model_path)
    result = run_cli("fit", "--compare", *models, "-o", tmp_path / "compare.json", "--quiet")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "compare.json").read_text())
    kept = [{e["order"] for e in json.loads(m.read_text())["quality"]["orders"] if e["kept"]} for m in models]
    z = np.array([row["difference_sigma"] for row in doc["orders"] if row["order"] in kept[0] & kept[1]])
    assert z.size >= 20 and np.all(np.isfinite(z))
    half_mean_square = float(np.mean(z**2)) / 2
    assert 0.5 <= half_mean_square <= 2.0, f"mean square / 2 {half_mean_square:.2f} over {z.size} orders"
    assert doc["verdict"].startswith("same motor, same frame")


def test_a_model_whose_angle_counts_the_other_way_is_mirrored():
    wave = hold_waveform(truth=TRUTH, seed=2)
    wave.frame = AngleFrame(cpr=CPR)
    wave.angle_rad = -wave.angle_rad  # the same rotor, its encoder counting the other way
    doc = compare_models(_model(seed=1), fit_waveforms([wave], slots=12, poles=14))
    assert doc["verdict"].startswith("mirrored"), doc["verdict"]
    # order 84 dominates, so the best plain shift leaves only its smaller orders' mismatch
    assert doc["relative_rms_difference_mirrored"] < 0.02 < 0.5 * doc["relative_rms_difference_after_shift"]
    same = compare_models(_model(seed=1), _model(seed=2))  # as recorded, the mirror image fits worse
    assert same["relative_rms_difference_mirrored"] > 2 * same["relative_rms_difference_after_shift"]
