"""End to end on the simulator: a default ``mavcal collect`` recording, fitted by ``mavcal fit``,
recovers the simulated unit's true cogging (the gravity arm: its whole holding effort) with an
RMS error of at most 5 % of the true RMS. Fixed seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavcal.device.sim import SimDevice
from mavcal.model import CoggingModel
from mavcal.profiles import load_profile
from mavcal.sim import SimMotor

TOLERANCE = 0.05


@pytest.mark.parametrize("profile, seed", [("gbm2804", 11), ("arm5208", 12)])
def test_fit_of_default_collect_recovers_the_true_cogging(run_cli, tmp_path, profile, seed):
    recording, model_path = tmp_path / "run.mcap", tmp_path / "model.json"
    result = run_cli("collect", "--device", f"sim://{profile}?seed={seed}", "-o", recording, "--quiet")
    assert result.exit_code == 0, result.output
    result = run_cli("fit", recording, "-o", model_path)
    assert result.exit_code == 0, result.output
    model = CoggingModel.load(model_path)
    truth = SimDevice(SimMotor(load_profile(profile), unit=0, seed=seed)).motor.truth
    theta = np.linspace(0, 2 * math.pi, 1 << 15, endpoint=False)
    true = (truth.holding_effort_in_encoder_frame(theta) if profile == "arm5208"
            else truth.cogging_effort_in_encoder_frame(theta))
    true = true - true.mean()
    error = np.sqrt(np.mean((model.evaluate(theta) - true) ** 2)) / np.sqrt(np.mean(true**2))
    assert error <= TOLERANCE, f"{profile}: RMS error {100 * error:.1f}% of the true RMS"
    # the model says where it came from and what it is worth
    assert model.provenance["profile"] == profile
    assert model.provenance["device_serial_number"] == truth.serial_number
    assert model.directions == "both" and model.friction["separated"]
    assert model.quality["ripple_reduction_predicted_percent"] > 80
    assert {"cogging_rms", "residual_rms", "remaining_ripple_rms_predicted", "torque_ripple_ratio"} <= set(model.quality)


def test_holds_are_taken_back_to_the_end_of_their_approach(run_cli, tmp_path):
    """A hold's rotor sticks in the friction band with a position error that follows the cogging
    it fought, and the velocity integrator makes the effort drift with it through the averaging
    window, alike in both directions: joint24n22p's order 264 read 5.5 % high. Taken back to the
    end of the approach along the drift law of all windows, it reads within 2 %."""
    recording, model_path = tmp_path / "run.mcap", tmp_path / "model.json"
    result = run_cli("collect", "--device", "sim://joint24n22p?seed=1", "-o", recording, "--method", "hold",
                     "--points", "1024", "--quiet")
    assert result.exit_code == 0, result.output
    result = run_cli("fit", recording, "-o", model_path)
    assert result.exit_code == 0, result.output
    assert "hold drift: " in result.output and "each hold taken back to the end of its approach" in result.output
    model = CoggingModel.load(model_path)
    truth = SimDevice(SimMotor(load_profile("joint24n22p"), unit=0, seed=1)).motor.truth
    theta = np.linspace(0, 2 * math.pi, 1 << 13, endpoint=False)
    true = np.fft.rfft(truth.cogging_effort_in_encoder_frame(theta))[264]
    fitted = np.fft.rfft(model.evaluate(theta))[264]
    assert abs(fitted / true - 1) < 0.02, f"order 264: {fitted / true:.4f} of the truth"
    (drift,) = model.friction["hold_drift"].values()
    # the controller's integrator: vel_integrator_gain 20 A/rad x pos_gain 40 1/s = 800 A/(s rad), seen
    # through the position estimator and the stuck rotor's slips
    assert drift["applied"] and 300 < drift["gain_per_s_per_rad"] < 1000



def test_forward_only_sweep_predicts_its_remaining_ripple(run_cli, tmp_path):
    """A sweep's noise rises with order, so the least-squares standard errors of the selected
    orders, which rest on the residual's mean level, overstate the noise where the cogging
    sits. Measured in one direction, nothing else measures it: the running floor of the
    residual spectrum at each order bounds it too (a forward-only arm5208 sweep predicted 14x
    its true model error before). The prediction comes within a factor 2 of the truth, and the
    model says what one direction leaves uncounted."""
    recording, model_path = tmp_path / "fwd.mcap", tmp_path / "model.json"
    result = run_cli("collect", "--device", "sim://arm5208?seed=5", "--method", "sweep", "--directions", "fwd",
                     "-o", recording, "--quiet")
    assert result.exit_code == 0, result.output
    result = run_cli("fit", recording, "-o", model_path)
    assert result.exit_code == 0, result.output
    model = CoggingModel.load(model_path)
    truth = SimDevice(SimMotor(load_profile("arm5208"), unit=0, seed=5)).motor.truth
    theta = np.linspace(0, 2 * math.pi, 1 << 13, endpoint=False)
    true = truth.holding_effort_in_encoder_frame(theta)
    fitted = model.evaluate(theta)
    error = float(np.sqrt(np.mean((fitted - fitted.mean() - true + true.mean()) ** 2)))
    ratio = model.quality["remaining_ripple_rms_predicted"] / error
    assert 0.5 <= ratio <= 2.0, f"predicted / true model error {ratio:.2f}"
    assert any("lag or approach offset" in w and "does not count" in w for w in model.warnings)


def test_sweep_measures_the_inertial_scale_where_its_orders_agree(run_cli, tmp_path):
    """A unit whose Kt is off the profile's leaves part of the inertial term in the model; the
    two directions' difference at the orders where the inertial term differs most measures the
    factor. joint24n22p's unit 4 has a Kt 5.5 % below the profile's: the measured factor comes
    within 0.01 of the unit's ratio. On gbm2804 the driver's dead-time ripple at its LCM order
    (12 x the pole pairs) differs between directions too, those orders disagree, and the
    profile's constants stand (factor 1, uncertainty its Kt tolerance)."""
    found = {}
    for profile, unit in (("joint24n22p", 4), ("gbm2804", 0)):
        recording, model_path = tmp_path / f"{profile}.mcap", tmp_path / f"{profile}.json"
        result = run_cli("collect", "--device", f"sim://{profile}?seed=7&unit={unit}", "--method", "sweep",
                         "--speed", "0.5", "-o", recording, "--quiet")
        assert result.exit_code == 0, result.output
        result = run_cli("fit", recording, "-o", model_path)
        assert result.exit_code == 0, result.output
        (correction,) = CoggingModel.load(model_path).friction["sweep_correction"].values()
        prof = load_profile(profile)
        ratio = prof.motor.kt_nm_per_a / SimMotor(prof, unit=unit, seed=7).truth.kt_nm_per_a
        found[profile] = (correction["inertia_scale"], correction["inertia_scale_stderr"], ratio, prof.motor.kt_tolerance)
    scale, stderr, ratio, _ = found["joint24n22p"]
    assert abs(ratio - 1) > 0.05 and abs(scale - ratio) < 0.01 and stderr < 0.01, found
    scale, stderr, _, tolerance = found["gbm2804"]
    assert scale == 1.0 and stderr == tolerance, found


def test_a_sweep_of_a_dense_map_predicts_its_error(run_cli, tmp_path):
    """cm12n14p's cogging has content at every order, and its eccentric encoder's sidebands are
    modelled before the broadband stage refits what they leave: that stage's held-out error then
    measures their error too, and counting the sidebands' own as well read 2.7-4.5x the model's
    error on five units of six (``bench/results/2026-12-25/fit_sim-eccentricity.md``)."""
    recording, model_path = tmp_path / "run.mcap", tmp_path / "model.json"
    result = run_cli("collect", "--device", "sim://cm12n14p?seed=1&unit=1", "-o", recording, "--quiet",
                     "--method", "sweep", "--speed", "0.5", "--until-converged")
    assert result.exit_code == 0, result.output
    result = run_cli("fit", recording, "-o", model_path)
    assert result.exit_code == 0, result.output
    model = CoggingModel.load(model_path)
    assert next(s for s in model.quality["sidebands"]["shifts"] if s["order_shift"] == 1)["weight"] > 0
    truth = SimDevice(SimMotor(load_profile("cm12n14p"), unit=1, seed=1)).motor.truth
    theta = np.linspace(0, 2 * math.pi, 1 << 15, endpoint=False)
    true = truth.cogging_effort_in_encoder_frame(theta)
    fitted = model.evaluate(theta)
    error = np.std(fitted - fitted.mean() - (true - true.mean()))
    assert 0.65 < model.remaining_rms_predicted() / error < 1.35
