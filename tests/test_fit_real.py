"""Measured motors (fixtures/real/): the fitted model must predict a repeat run better than the
raw map does, say honestly how well, and line up runs whose encoder frame moved.

``cm.npy`` and ``cm1.npy`` are two ODrive anticogging maps of one motor (see fixtures/real/README.md).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavcal.analysis import analyze
from mavcal.errors import InputError
from mavcal.importers import read_npy

from .conftest import FIXTURES

ODRIVE = FIXTURES / "real" / "siteks-odrive"


def _map(name: str):
    return read_npy(ODRIVE / name, cpr=32768)


def repeat_error(model, repeat: np.ndarray) -> float:
    """RMS of (repeat - model), means removed, over the repeat's RMS: what a table made from the
    model leaves of the next measurement."""
    theta = np.arange(repeat.size) * 2 * math.pi / repeat.size
    r = repeat - model.evaluate(theta)
    return float(np.std(r) / np.std(repeat))


@pytest.mark.parametrize("fit_on, repeat", [("cm.npy", "cm1.npy"), ("cm1.npy", "cm.npy")])
def test_the_model_predicts_a_repeat_run_better_than_the_raw_map(fit_on, repeat):
    first, second = np.load(ODRIVE / fit_on), np.load(ODRIVE / repeat)
    model = analyze([_map(fit_on)], slots=12, poles=14).model
    raw = float(np.std(second - first) / np.std(second))  # the raw map as the table
    error = repeat_error(model, second)
    assert raw > 0.11
    # issue 10's figure, to the digit it is stated in: <= 0.095 (plain least squares 1..200: 0.093 / 0.097)
    assert round(error, 3) <= 0.095 and error < 0.88 * raw, f"model {error:.4f} vs raw map {raw:.4f}"
    # hundreds of small orders, not only the significant few
    assert len(model.harmonics) > 200 and model.quality["broadband"]["orders"] > 150


@pytest.mark.parametrize("fit_on, repeat", [("cm.npy", "cm1.npy"), ("cm1.npy", "cm.npy")])
def test_predicted_remaining_ripple_is_near_what_the_repeat_shows(fit_on, repeat):
    """Predicted: the model's expected RMS error against the motor's true map. Measured: the mean
    square difference to the repeat, less the repeat's own noise (half the variance of the
    difference of the two runs). One map cannot see how much the motor changes between runs,
    so the prediction from one map is low by up to about 1.6x here (bench/fit_real.py); the old
    significance-only model claimed half of what this one does."""
    first, second = np.load(ODRIVE / fit_on), np.load(ODRIVE / repeat)
    model = analyze([_map(fit_on)], slots=12, poles=14).model
    theta = np.arange(second.size) * 2 * math.pi / second.size
    mse = float(np.var(second - model.evaluate(theta)))
    measured = math.sqrt(max(mse - np.var(first - second) / 2.0, 0.0))
    predicted = model.quality["remaining_ripple_rms_predicted"]
    assert 0.6 * measured <= predicted <= 1.35 * measured
    low, high = model.quality["remaining_ripple_rms_interval"]
    assert low <= predicted <= high
    reduction = model.quality["ripple_reduction_predicted_percent"]
    assert reduction == pytest.approx(100 * (1 - predicted / model.quality["cogging_rms"]))


def test_sparse_map_still_predicts_the_repeat():
    sparse = _map("cm.npy")
    sparse = dataclasses.replace(sparse, angle_rad=sparse.angle_rad[::8], direction=sparse.direction[::8],
                                 effort=sparse.effort[::8])
    model = analyze([sparse], slots=12, poles=14).model
    assert repeat_error(model, np.load(ODRIVE / "cm1.npy")) < 0.11


@pytest.mark.parametrize("offset", [0, 8])
def test_a_map_too_sparse_to_show_its_noise_is_no_worse_than_the_raw_map(offset):
    """Every 16th point (256): the content fills every order the grid resolves, so a taper chosen
    by leave-one-out kept none of it (repeat error 0.177 and 0.181 against the raw map's 0.126 and
    0.122); judged by its error predicting a repeat at the same angles it keeps them."""
    first, second = np.load(ODRIVE / "cm.npy"), np.load(ODRIVE / "cm1.npy")
    sparse = _map("cm.npy")
    sparse = dataclasses.replace(sparse, angle_rad=sparse.angle_rad[offset::16],
                                 direction=sparse.direction[offset::16], effort=sparse.effort[offset::16])
    model = analyze([sparse], slots=12, poles=14).model
    theta = np.arange(second.size) * 2 * math.pi / second.size
    raw = np.interp(theta, theta[offset::16], first[offset::16], period=2 * math.pi)
    assert repeat_error(model, second) <= float(np.std(second - raw) / np.std(second))


def test_runs_from_different_sessions_are_aligned_before_they_are_combined():
    """cm1 re-indexed after a 'reboot': 0.3 revolution plus 5 counts. The fit finds the shift,
    aligns the run, says so, and the combined model is as good as with the true frame."""
    first, second = _map("cm.npy"), _map("cm1.npy")
    shift = 2 * math.pi * (0.3 + 5 / 32768)
    moved = dataclasses.replace(second, angle_rad=second.angle_rad - shift, source="cm1-reindexed.npy")
    as_recorded = analyze([first, second], slots=12, poles=14).model
    aligned = analyze([first, moved], slots=12, poles=14).model
    (found,) = aligned.provenance["alignment"]
    assert found["corrected"] and found["input"] == "cm1-reindexed.npy"
    own = as_recorded.provenance["alignment"][0]["shift_rad"]  # the two runs' own small offset
    assert found["shift_rad"] == pytest.approx(shift + own, abs=2 * math.pi / 32768)
    assert any("cm1-reindexed.npy (forward) is in a frame shifted by" in w for w in aligned.warnings)
    assert aligned.quality["residual_fraction"] == pytest.approx(as_recorded.quality["residual_fraction"], rel=0.05)
    blind = analyze([first, moved], slots=12, poles=14, align="off").model
    assert blind.quality["residual_fraction"] > 5 * aligned.quality["residual_fraction"]


def test_runs_that_do_not_line_up_are_refused(run_cli, tmp_path):
    rng = np.random.default_rng(4)
    theta = np.arange(4096) * 2 * math.pi / 4096
    other = sum(rng.uniform(0.1, 1.0) * np.cos(k * theta + rng.uniform(-3, 3)) for k in (9, 27, 45))
    path = tmp_path / "other-motor.npy"
    np.save(path, other)
    with pytest.raises(InputError, match="other-motor.npy and .*cm.npy do not line up in angle"):
        analyze([_map("cm.npy"), read_npy(path, cpr=32768)], slots=12, poles=14)
    result = run_cli("fit", ODRIVE / "cm.npy", path, "--cpr", "32768", "-o", tmp_path / "m.json")
    assert result.exit_code == 2 and "do not line up in angle" in result.output
    assert not (tmp_path / "m.json").exists()


def test_a_run_whose_angle_counts_the_other_way_is_refused(run_cli, tmp_path):
    """cm1 read by an encoder counting the other way (its map reversed): at its best shift it still
    differs from cm by 39 % of the cogging RMS, under the 50 % at which runs are refused, so it
    would be averaged in. Mirrored it lines up to 9 %: it is refused, and says why."""
    path = tmp_path / "cm1-reversed.npy"
    np.save(path, np.load(ODRIVE / "cm1.npy")[::-1])
    with pytest.raises(InputError, match="cm1-reversed.npy runs the other way round from .*cm.npy"):
        analyze([_map("cm.npy"), read_npy(path, cpr=32768)], slots=12, poles=14)
    result = run_cli("fit", ODRIVE / "cm.npy", path, "--cpr", "32768", "-o", tmp_path / "m.json")
    assert result.exit_code == 2 and "(an encoder or the phase order reversed)" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "m.json").exists()
    # the same run as recorded lines up as it is (a repeat of the motor, not its mirror image)
    assert analyze([_map("cm.npy"), _map("cm1.npy")], slots=12, poles=14).model.provenance["alignment"]


@pytest.mark.parametrize("scale, refused", [(1.2, False), (1.5, True)])
def test_runs_of_one_shape_and_another_scale_are_said_to_differ_in_scale(tmp_path, scale, refused):
    """cm1 in another effort scale: at 1.5x it differs from cm by 51 % of the cogging RMS and is refused,
    named as a scale (the shapes correlate 0.996), not as a frame that does not line up; at 1.2x it is
    averaged in, and the fit says so."""
    path = tmp_path / "cm1-scaled.npy"
    np.save(path, np.load(ODRIVE / "cm1.npy") * scale)
    runs = [_map("cm.npy"), read_npy(path, cpr=32768)]
    if refused:
        with pytest.raises(InputError, match=r"line up in angle \(correlation 0\.99\d\) but the cogging RMS of the "
                                             r"first is 1\.50x the second's"):
            analyze(runs, slots=12, poles=14)
    else:
        model = analyze(runs, slots=12, poles=14).model
        assert any("its cogging RMS is 1.20x" in w for w in model.warnings)
        assert model.provenance["alignment"][0]["scale"] == pytest.approx(1.2, rel=0.01)
        plain = analyze([_map("cm.npy"), _map("cm1.npy")], slots=12, poles=14).model
        assert not any("cogging RMS is" in w for w in plain.warnings)
