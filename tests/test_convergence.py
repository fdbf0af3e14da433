"""The adaptive stop's in-pass noise estimate: it predicts the estimate's real error."""

from __future__ import annotations

import numpy as np
import pytest

from mavcal.collect import SweepSettings, collect
from mavcal.collect.convergence import HarmonicConvergence
from mavcal.collect.settings import NOISE_BUDGET
from mavcal.device import open_device
from mavcal.harmonics import predicted_orders
from mavcal.profiles import load_profile


def _pass(tracker, rng, noise, n=60_000):
    angle = rng.uniform(0, 2 * np.pi, n)
    cogging = 0.02 * np.cos(84 * angle + 0.3) + 0.008 * np.cos(168 * angle) + 0.004 * np.cos(14 * angle + 2)
    for direction, friction in ((1, 0.05), (-1, -0.05)):
        tracker.add(angle, cogging + friction + noise * rng.standard_normal(n), direction)
    return lambda a: 0.02 * np.cos(84 * a + 0.3) + 0.008 * np.cos(168 * a) + 0.004 * np.cos(14 * a + 2)


@pytest.mark.parametrize("noise", [0.02, 0.1])
def test_standard_error_predicts_the_error_of_the_estimate(noise):
    predicted, actual = [], []
    for seed in range(6):
        tracker = HarmonicConvergence(12, 14, 252, tolerance=0.02, noise_budget=0.005)
        truth = _pass(tracker, np.random.default_rng(seed), noise)
        tracker.estimate()
        curve, reference = tracker._last, truth(tracker._grid)
        actual.append(np.sqrt(np.mean((curve - reference) ** 2)) / np.sqrt(np.mean(curve**2)))
        predicted.append(tracker.standard_errors[-1])
    ratio = np.sqrt(np.mean(np.square(predicted)) / np.mean(np.square(actual)))
    assert 0.7 < ratio < 1.4, (predicted, actual)


def test_standard_error_halves_with_four_times_the_data():
    rng = np.random.default_rng(1)
    tracker = HarmonicConvergence(12, 14, 252, tolerance=1e-9, noise_budget=1e-9)
    for _ in range(4):
        _pass(tracker, rng, 0.05)
        tracker.estimate()
    first, last = tracker.standard_errors[0], tracker.standard_errors[-1]
    assert last == pytest.approx(first / 2, rel=0.2)


def test_sweep_stops_after_one_pass_when_the_noise_is_within_budget(tmp_path):
    profile = load_profile("gbm2804")
    with open_device("sim://gbm2804?seed=2") as device:
        quick = collect(device, profile, SweepSettings.for_profile(profile, speed_rad_s=0.76, until_converged=True),
                        tmp_path / "a.mcap")
    with open_device("sim://gbm2804?seed=2") as device:
        strict = SweepSettings.for_profile(profile, speed_rad_s=1.5, until_converged=True, noise_budget=1e-4,
                                           tolerance=1e-6, revolutions=2)
        full = collect(device, profile, strict, tmp_path / "b.mcap")
    assert quick.converged and quick.finished == 2 and quick.standard_errors[0] < NOISE_BUDGET
    assert quick.convergence == [None]
    assert full.finished == 4 and not full.converged
    assert full.standard_errors[1] < full.standard_errors[0]


def test_standard_error_counts_the_orders_the_estimate_keeps():
    """Predicted orders without signal drop out of the estimate (as the fit's selection drops
    them), so searching up to 3 x LCM instead of LCM does not inflate the noise estimate, and
    the estimate still predicts its own error."""
    errors, actual = {}, []
    for max_order in (84, 252, 420):
        tracker = HarmonicConvergence(12, 14, max_order, tolerance=0.02, noise_budget=0.005)
        truth = _pass(tracker, np.random.default_rng(4), 0.1)
        tracker.estimate()
        errors[max_order] = tracker.standard_errors[-1]
        curve = tracker._last
        actual.append(np.sqrt(np.mean((curve - truth(tracker._grid)) ** 2)) / np.sqrt(np.mean(curve**2)))
    assert errors[420] == pytest.approx(errors[252], rel=0.1)
    assert errors[420] < 1.4 * max(actual)


def test_content_both_directions_share_is_no_noise():
    """A broadband motor's small orders (the same in both directions, none of them fitted): the
    standard error still predicts the estimate's error. Taken from the residual spectrum over
    all orders, it counted them as noise (cm12n14p: 3.8 % in one pass, which is 0.25 %)."""
    predicted, actual = [], []
    predicted_here = predicted_orders(12, 14, 252)
    small = np.array([k for k in range(1, 253) if k not in predicted_here])  # no order the tracker fits
    for seed in range(6):
        rng = np.random.default_rng(seed)
        tracker = HarmonicConvergence(12, 14, 252, tolerance=0.02, noise_budget=0.005)
        phases = rng.uniform(0, 2 * np.pi, small.size)
        n = 60_000
        angle = rng.uniform(0, 2 * np.pi, n)
        cogging = 0.02 * np.cos(84 * angle + 0.3) + 0.008 * np.cos(168 * angle) + 0.004 * np.cos(14 * angle + 2)
        broadband = np.cos(small[:, None] * angle + phases[:, None]).sum(axis=0) * 0.0015
        for direction in (1, -1):
            tracker.add(angle, cogging + broadband + 0.05 * direction + 0.05 * rng.standard_normal(n), direction)
        tracker.estimate()
        curve = tracker._last
        reference = (0.02 * np.cos(84 * tracker._grid + 0.3) + 0.008 * np.cos(168 * tracker._grid)
                     + 0.004 * np.cos(14 * tracker._grid + 2))
        actual.append(np.sqrt(np.mean((curve - reference) ** 2)) / np.sqrt(np.mean(curve**2)))
        predicted.append(tracker.standard_errors[-1])
    ratio = np.sqrt(np.mean(np.square(predicted)) / np.mean(np.square(actual)))
    assert 0.7 < ratio < 1.4, (predicted, actual)


def test_interleaved_holds_do_not_stop_before_their_angles_resolve_the_highest_order():
    """Three of four interleaved passes of a 1024-point grid (768 angles, 2-step gaps) do not
    resolve order 252 (3 x LCM) for the fit, however little the estimate changes: collection goes
    on to the fourth (it stopped after the third, and the model left 6.5 % of the cogging)."""
    rng = np.random.default_rng(0)
    tracker = HarmonicConvergence(12, 14, 252, tolerance=0.5, noise_budget=0.005)
    stops, said = [], []
    for offset in (0, 2, 1, 3):  # collect's bit-reversed pass order
        angle = (np.arange(offset, 1024, 4) + 0.5) * 2 * np.pi / 1024
        cogging = 0.02 * np.cos(84 * angle + 0.3) + 0.006 * np.cos(168 * angle) + 0.003 * np.cos(252 * angle + 1)
        for direction, friction in ((1, 0.003), (-1, -0.003)):
            tracker.add(angle, cogging + friction + 2e-4 * rng.standard_normal(angle.size), direction)
        stops.append(tracker.after_pass(len(stops) + 1, said.append))
    assert stops == [False, False, False, True]
    assert "768 angles so far: order 252 needs 1008" in said[2]
