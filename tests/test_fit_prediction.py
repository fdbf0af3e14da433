"""mavcal fit: the predicted remaining ripple, the noise it rests on and its interval.

The noise the two directions' difference measures under dense small orders, the content a model
leaves out (octave by octave, predicted orders first), and the 95 % interval of the error one
fit realizes. Synthetic waveforms with known harmonics and seeded noise go through the library
API; every expectation follows from the truth that built them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavcal.analysis import analyze
from mavcal.waveform import Waveform

from .test_fit import TRUTH, cogging


def _oracle_rms(angle, effort, truth: dict, theta, true, *extra_columns) -> float:
    """RMS error at ``theta`` of least squares on exactly the true orders (the oracle), fitted to
    ``effort`` with an offset and ``extra_columns`` (a direction's friction) beside them."""
    orders = sorted(truth)
    columns = [np.ones(angle.size), *extra_columns] + [f(order * angle) for order in orders for f in (np.cos, np.sin)]
    coef, *_ = np.linalg.lstsq(np.stack(columns, 1), effort, rcond=None)
    first = 1 + len(extra_columns)
    oracle = sum(coef[first + 2 * i] * np.cos(order * theta) + coef[first + 1 + 2 * i] * np.sin(order * theta)
                 for i, order in enumerate(orders))
    return float(np.sqrt(np.mean((oracle - true) ** 2)))


def test_both_directions_measure_the_noise_under_dense_small_orders():
    """A sweep-like recording (one sample per angle step, jittered, both directions) of a motor with dense small
    orders up to 150, whose noise rises with order (differenced white noise, as a velocity
    estimate makes it): the residual spectrum's floor and cross-validation over cells both
    mistake it; half the two directions' difference measures it order by order. The model then
    comes within 3x of least squares on exactly the true orders (the taper's slope costs the
    orders just below the spectrum's sharp end), and predicts its own error within 35 %."""
    rng = np.random.default_rng(4)
    dense = {**TRUTH, **{k: (float(0.0015 * (k / 30.0) ** -0.7 * rng.rayleigh(1.0)), float(rng.uniform(-3, 3)))
                         for k in range(2, 151) if k not in TRUTH}}
    n = 4000
    angle, direction, effort, noise = [], [], [], []
    for d in (1, -1):
        a = (np.arange(n) + 0.5 + rng.normal(0, 0.05, n)) * 2 * math.pi / n  # a sample every ~count
        white = rng.normal(0, 0.0015, n + 1)
        angle.append(a)
        direction.append(np.full(n, d))
        noise.append(np.diff(white))
        effort.append(cogging(a, dense) + d * 0.004 + noise[-1])
    w = Waveform(angle_rad=np.concatenate(angle), direction=np.concatenate(direction),
                 effort=np.concatenate(effort), effort_unit="A", kind="sweep", source="synthetic")
    result = analyze([w], slots=12, poles=14, max_order=400)
    bb = result.model.quality["broadband"]
    assert bb["cv_training_every_nth_cell"] == 0 and bb["orders"] > 100
    # the noise it measured in the orders it may weight: that of the two directions' mean
    free = [k for k in range(1, 401) if k not in result.selection.orders]
    mean_noise = (np.fft.rfft(noise[0]) + np.fft.rfft(noise[1])) / n  # both on one grid of n angles, 2/n x 1/2
    assert bb["noise_rms"] == pytest.approx(math.sqrt(np.sum(np.abs(mean_noise[free]) ** 2) / 2.0), rel=0.2)
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    true = cogging(theta, dense)
    error = float(np.sqrt(np.mean((result.model.evaluate(theta) - true) ** 2)))
    # the oracle: least squares on exactly the true orders, with both directions' friction
    assert error < 3.0 * _oracle_rms(w.angle_rad, w.effort, dense, theta, true, w.direction.astype(float))
    assert result.model.quality["remaining_ripple_rms_predicted"] == pytest.approx(error, rel=0.35)


def test_a_one_direction_sweep_over_two_revolutions_measures_its_noise_in_its_two_halves():
    """A forward sweep over two revolutions of a motor with dense small orders up to 300, whose noise
    rises toward low orders (a slow wander of the effort in time, low-passed white noise with its
    corner at order 38 of the revolution, beside white sample noise): the residual spectrum's floor
    above the taper reads it low under the signal (the cells' prediction: 0.64-0.69 of the true
    error in seeds 0-7). Each angle is measured once in the first and once in the second half of
    the travel, and half their difference is the noise of their mean, order by order: the model
    then predicts its own error within 35 % (0.87-1.05 in those seeds) and says what measured it."""
    from scipy.signal import lfilter

    rate_hz, speed_rad_s, corner_hz = 8000.0, 1.0, 6.0
    time_s = np.arange(int(2 * 2 * math.pi / speed_rad_s * rate_hz)) / rate_hz
    angle = speed_rad_s * time_s + 0.3
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    pole = math.exp(-2 * math.pi * corner_hz / rate_hz)
    for seed in (0, 1, 2):
        rng = np.random.default_rng(seed)
        dense = {**TRUTH, **{k: (float(2e-3 * (20.0 / k) * rng.rayleigh(1.0)), float(rng.uniform(-3, 3)))
                             for k in range(2, 301) if k not in TRUTH}}
        wander = lfilter([1 - pole], [1, -pole], rng.standard_normal(time_s.size)) * 3e-3 / math.sqrt(
            (1 - pole) / (1 + pole))  # 3 mA RMS
        effort = cogging(angle, dense) + 0.05 + wander + rng.normal(0, 0.02, time_s.size)
        wave = Waveform(angle, np.ones(time_s.size, np.int8), effort, "A", "sweep", f"forward{seed}", time_s=time_s)
        model = analyze([wave], slots=12, poles=14).model
        assert "half of the sweep's travel" in model.quality["broadband"]["method"]
        error = float(np.std(model.evaluate(theta) - cogging(theta, dense)))
        assert model.quality["remaining_ripple_rms_predicted"] == pytest.approx(error, rel=0.35), seed


@pytest.mark.parametrize("maps", [2, 3])
def test_maps_measured_again_measure_the_noise_their_neighbouring_points_share(maps):
    """Two or three one-direction maps of 4096 points (as an ODrive calibration writes them) of a motor with
    dense small orders up to 300, whose noise neighbouring points share (white noise low-passed along
    the map, its corner at order 30, beside white noise): one map repeats that noise as if it were
    cogging, and its prediction reads 0.30-0.34 of its true error (seeds 0-7). Fitted together (each
    run's points 0.4 of a step off the one before, as in a frame re-found after a reboot), each run's
    coefficients on its own angles, their differences measure the noise of their mean, order by order
    under the signal: the prediction comes within 35 % (two maps: 0.76-1.18 in those seeds, 0.16-0.20
    when the cells chose the taper; three: 0.89-1.11, against 0.20-0.24; model errors 0.99-1.00x)."""
    from scipy.signal import lfilter

    n = 4096
    angle = np.arange(n) * 2 * math.pi / n
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    pole = math.exp(-2 * math.pi * 30 / n)
    for seed in (0, 1, 2):
        rng = np.random.default_rng(seed)
        dense = {**TRUTH, **{k: (float(2e-3 * (20.0 / k) * rng.rayleigh(1.0)), float(rng.uniform(-3, 3)))
                             for k in range(2, 301) if k not in TRUTH}}
        runs = []
        for run in range(maps):
            shared = lfilter([1 - pole], [1, -pole], rng.standard_normal(2 * n))[n:] * 3e-3 / math.sqrt(
                (1 - pole) / (1 + pole))  # 3 mA RMS, settled
            at = angle + run * 0.4 * 2 * math.pi / n  # each run's points 0.4 of a step off the one before
            effort = cogging(at, dense) + shared + rng.normal(0, 1e-3, n)
            runs.append(Waveform(at, np.ones(n, np.int8), effort, "A", "map", f"run{run}"))
        model = analyze(runs, slots=12, poles=14).model
        assert "difference of the inputs" in model.quality["broadband"]["method"]
        error = float(np.std(model.evaluate(theta) - cogging(theta, dense)))
        assert model.quality["remaining_ripple_rms_predicted"] == pytest.approx(error, rel=0.35), seed


def test_one_direction_keeps_the_small_orders_under_noise_that_rises_past_the_band():
    """A one-direction map with small orders up to 300 near its noise, whose noise power rises as
    order^4 (a sweep's inertial correction): over 4096 cells the orders above the searched band (512)
    hold nearly all the residual's noise. Scoring tapers by the error at a repeat with that noise as
    the penalty's level kept no small order (8-18x least squares on the true orders); scored in the
    band it keeps them, comes within 3x of that oracle and predicts its own error within 35 %."""
    rng = np.random.default_rng(1)
    dense = {**TRUTH, **{k: (float(1e-4 * (30.0 / k) * rng.rayleigh(1.0)), float(rng.uniform(-3, 3)))
                         for k in range(2, 301) if k not in TRUTH}}
    n = 4096
    angle = np.arange(n) * 2 * math.pi / n
    k = np.arange(1, n // 2)
    noise = 1e-5 * (k / 300.0) ** 2 * (rng.standard_normal(k.size) + 1j * rng.standard_normal(k.size)) / math.sqrt(2)
    effort = cogging(angle, dense) + np.real(noise[:, None] * np.exp(1j * k[:, None] * angle)).sum(axis=0)
    wave = Waveform(angle, np.ones(n, np.int8), effort, "A", "map", "rising-noise map")
    model = analyze([wave], slots=12, poles=14, max_order=512).model
    assert model.quality["broadband"]["taper_zero_from_order"] > 200
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    true = cogging(theta, dense)
    error = float(np.std(model.evaluate(theta) - true))
    assert error < 3.0 * _oracle_rms(angle, effort, dense, theta, true)
    assert model.quality["remaining_ripple_rms_predicted"] == pytest.approx(error, rel=0.35)
    # the selected orders' noise follows the floor's trend down under the taper (the level just above
    # it would read the noise at order 12 a thousand times too high)
    for harmonic in (h for h in model.harmonics if h.order in (12, 14)):
        true_stderr = 1e-5 * (harmonic.order / 300.0) ** 2 / math.sqrt(2)  # per component
        assert 0.25 < harmonic.amplitude_stderr / true_stderr < 4.0


def test_noise_rising_past_the_band_top_is_no_signal_at_the_top():
    """A sweep's noise can peak just above the searched band (the velocity loop's resonance:
    drone1306 unit 7 kept order 510 of 512 on noise, 2.6 % model error). The floor at the top
    orders must see the orders above them too, not only the quieter ones below."""
    n, kept_at_top = 4096, 0
    theta = 2 * np.pi * np.arange(n) / n
    k = np.arange(1, 600)
    amp = 1e-4 * (1 + 20 * np.exp(-(((k - 290) / 30.0) ** 2)))  # noise amplitude per order, peaking at 290
    for seed in range(12):
        rng = np.random.default_rng(seed)
        noise = amp * (rng.standard_normal(k.size) + 1j * rng.standard_normal(k.size)) / np.sqrt(2)
        effort = 0.05 * np.cos(12 * theta + 0.4) + 0.02 * np.cos(24 * theta)
        effort += np.real(noise[:, None] * np.exp(1j * k[:, None] * theta)).sum(axis=0)
        wave = Waveform(theta, np.ones(n, np.int8), effort, "A", "map", f"map{seed}")
        orders = analyze([wave], max_order=256).selection.orders
        assert {12, 24} <= set(orders)
        kept_at_top += sum(1 for order in orders if order > 240)
    assert kept_at_top <= 1  # a one-sided floor there: 38 orders kept in these 12 fits


def test_content_at_the_predicted_orders_is_counted_in_the_predicted_error():
    """Small content at the 35 orders physics predicts in the lower half of a 1000-order band
    (multiples of 14 up to 500; the top half is where signal is sparse), each below its noise,
    among 965 empty orders: summed with the empty ones, the content left out can read as nothing
    (the sum's noise is larger than it, and it is kept non-negative), and the model would call
    itself perfect. Estimated family by family, over 40 seeds the predicted error of the
    broadband part is never below half of its actual error."""
    from mavcal.analysis.broadband import fit_broadband_halves

    top = 1000
    predicted = tuple(range(14, top + 1, 14))
    k = np.array([order for order in predicted if order <= top // 2])

    def ratio(seed: int, prior) -> float:
        rng = np.random.default_rng(seed)
        truth = np.zeros(top + 1, complex)
        truth[k] = 5e-4 * k**-0.3 * np.exp(1j * rng.uniform(-math.pi, math.pi, k.size))
        fw, bw = (truth + 1e-4 * (rng.standard_normal(top + 1) + 1j * rng.standard_normal(top + 1)) for _ in range(2))
        fw[0] = bw[0] = 0.0
        bb = fit_broadband_halves(fw, bw, top, predicted=prior)
        model = np.zeros(top + 1, complex)
        model[bb.orders] = bb.coefficients
        return bb.predicted_error_rms / math.sqrt(np.sum(np.abs(model - truth)[1:] ** 2) / 2.0)

    assert min(ratio(seed, predicted) for seed in range(40)) > 0.5
    assert min(ratio(seed, ()) for seed in range(40)) < 0.1  # as one sum it reads nothing on some seeds


def test_selected_orders_filling_the_band_leave_their_noise_unmeasured_not_zero():
    """Where the selection keeps every order of the band (94 angles a revolution resolve orders to
    46, and a coarse sweep's aliases fill them all), the directions' difference is fitted away at
    each: it measures no order's noise. Read as a measurement it said none, every standard error 0
    and a 100 % reduction; unmeasured, the selected orders keep their own standard errors."""
    from mavcal.analysis.broadband import fit_broadband_halves

    top = 46
    rng = np.random.default_rng(0)
    fw, bw = (1e-4 * (rng.standard_normal(top + 1) + 1j * rng.standard_normal(top + 1)) for _ in range(2))
    bb = fit_broadband_halves(fw, bw, top, exclude=range(1, top + 1))
    assert bb.noise_power is None and math.isnan(bb.selected_noise_rms) and bb.orders.size == 0
    one_left = [k for k in range(1, top + 1) if k != 20]  # that one order measures the noise
    some = fit_broadband_halves(fw, bw, top, exclude=one_left)
    assert some.noise_power is not None and some.noise_power[1] > 0


def test_orders_physics_does_not_predict_need_more_evidence_to_count_as_content_left_out():
    """Noise alone in both directions (1000 orders, 40 seeds): an octave's sum reads about one
    spread above zero one time in six, and at the evidence a predicted order needs part of that
    counts as content the model left out (median 0.135 of the noise RMS here). Orders nobody
    predicts need twice the evidence: the median falls to 0.094; declared predicted, the same
    noise still counts as before."""
    from mavcal.analysis.broadband import fit_broadband_halves

    top = 1000
    sigma = 1e-4
    noise_rms = math.sqrt(top // 2 * sigma**2 / 2.0)  # of the directions' mean, the orders content may count at

    def counted(seed: int, predicted) -> float:
        rng = np.random.default_rng(seed)
        fw, bw = (sigma * (rng.standard_normal(top + 1) + 1j * rng.standard_normal(top + 1)) for _ in range(2))
        fw[0] = bw[0] = 0.0
        bb = fit_broadband_halves(fw, bw, top, predicted=predicted)
        return math.sqrt(sum(part.mean_square for part in bb.error_parts[1:])) / noise_rms

    unpredicted = np.median([counted(seed, ()) for seed in range(40)])
    predicted = np.median([counted(seed, tuple(range(1, top + 1))) for seed in range(40)])
    assert unpredicted < 0.11
    assert predicted > 1.25 * unpredicted


def test_the_noise_level_a_sum_is_measured_against_errs_as_its_powers_do():
    """The running mean of a halves' difference powers, summed over an octave (256-511, orders 66,
    132 and 264 held out, noise rising with order) varies over 400 seeds as
    :func:`running_sum_variance` says, within 20 %, and about as much as the octave's own powers:
    the evidence an octave's sum needs counts both."""
    from mavcal.analysis.broadband import (
        excluded_orders,
        running_noise,
        running_sum_variance,
    )

    top = 1000
    k = np.arange(top + 1)
    excluded = excluded_orders(top, (66, 132, 264))
    level = 1e-8 * (1 + (k / 300.0) ** 2)
    weights = np.where((k >= 256) & (k < 512) & ~excluded, 1.0, 0.0)
    sums = [float(np.sum(weights * running_noise(level * np.random.default_rng(seed).exponential(1.0, top + 1),
                                                 excluded, mean=True)[0])) for seed in range(400)]
    stated = running_sum_variance(level, excluded, weights)
    assert np.var(sums) == pytest.approx(stated, rel=0.2)
    assert stated == pytest.approx(float(np.sum(weights * level**2)), rel=0.3)


def test_noise_alone_is_rarely_counted_beyond_its_stated_spread_as_content_left_out():
    """Noise alone in both directions (1000 orders, all predicted, 100 seeds): the content the
    predicted error counts as left out stands more than two of its own standard deviations above
    zero on at most 3 seeds (measured: 1). Against the octaves' powers alone, without the error of
    the noise level they are measured against, it did on 6."""
    from mavcal.analysis.broadband import fit_broadband_halves

    top = 1000
    sigma = 1e-4

    def beyond(seed: int) -> bool:
        rng = np.random.default_rng(seed)
        fw, bw = (sigma * (rng.standard_normal(top + 1) + 1j * rng.standard_normal(top + 1)) for _ in range(2))
        fw[0] = bw[0] = 0.0
        part = fit_broadband_halves(fw, bw, top, predicted=tuple(range(1, top + 1))).error_parts[1]
        return part.mean_square > 2.0 * math.sqrt(part.variance)

    assert sum(beyond(seed) for seed in range(100)) <= 3


def test_an_octave_half_counted_is_uncertain_by_its_content_or_none():
    """An octave whose sum stands at its bar counts half its content; the variance it leaves is at
    least w (1 - w) s^2, the spread of a content that is there or not."""
    from mavcal.analysis.broadband import left_out_power

    orders = 200  # within one octave, 256-455
    null = np.zeros(512)
    null[256:256 + orders] = 1.0  # each order's noise-only power
    sd0 = math.sqrt(orders) / 2.0  # the octave sum's standard deviation were it noise only
    signal = np.where(null > 0, 2.0 * 2.0 * sd0 / orders, 0.0)  # the octave's sum: s = 2 sd0
    part = left_out_power(signal, null, null.copy(), null > 0, bar=2.0)
    s = 2.0 * sd0
    assert part.mean_square == pytest.approx(0.5 * s)
    assert part.variance >= 0.25 * s**2


def test_content_left_out_under_noise_rising_with_order_is_estimated_octave_by_octave():
    """Content at orders 8-127, each 2-4x its noise, in a 1000-order band whose noise rises as
    order squared (a sweep's: the acceleration it is corrected by grows so): the floor from the
    top half keeps every order out. Summed over the band at once, the top orders' noise swamps
    the content left out (on 3 of these 40 seeds it read as none, on 4 more it was over 35 %
    low); octave by octave, each counted by its own evidence, the predicted error is within
    35 % of the actual one on at least 38 of 40 seeds and never under 0.65 of it."""
    from mavcal.analysis.broadband import fit_broadband_halves

    top = 1000
    k = np.arange(top + 1)
    sigma = 2e-5 * (1 + (k / 150.0) ** 2)

    def ratio(seed: int) -> float:
        rng = np.random.default_rng(seed)
        truth = np.zeros(top + 1, complex)
        low = (k >= 8) & (k < 128)
        truth[low] = 1e-4 * np.exp(1j * rng.uniform(-math.pi, math.pi, low.sum()))
        fw, bw = (truth + sigma * (rng.standard_normal(top + 1) + 1j * rng.standard_normal(top + 1)) for _ in range(2))
        fw[0] = bw[0] = 0.0
        bb = fit_broadband_halves(fw, bw, top)
        model = np.zeros(top + 1, complex)
        model[bb.orders] = bb.coefficients
        return bb.predicted_error_rms / math.sqrt(np.sum(np.abs(model - truth)[1:] ** 2) / 2.0)

    ratios = np.array([ratio(seed) for seed in range(40)])
    assert np.sum(np.abs(ratios - 1) <= 0.35) >= 38
    assert ratios.min() > 0.65


@pytest.mark.parametrize("noise_rise, amplitude", [
    (150.0, 1e-3),  # noise rising as order squared: every order left out, the content well above its noise
    (300.0, 1e-3),  # a taper keeps the lowest orders
    (math.inf, 3e-4),  # flat noise: a taper keeps about 140 orders
])
def test_the_interval_of_the_predicted_error_holds_the_actual_error(noise_rise, amplitude):
    """Content at orders 8-127 (amplitude / sqrt(order)) under noise of both directions, 40 seeds:
    the 95 % interval of the broadband part's predicted error holds its actual error on at least
    34 of them, and is no wider than needed (median upper / lower under 1.6). An interval from the
    noise level's uncertainty alone held it on 19-23 of 40 in the first two cases, one that took a
    content estimate's spread as its noise's alone on 23 in the first."""
    from mavcal.analysis.broadband import fit_broadband_halves

    top = 1000
    k = np.arange(top + 1)
    sigma = 2e-5 * (1 + (k / noise_rise) ** 2)
    held, widths = 0, []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        truth = np.zeros(top + 1, complex)
        low = (k >= 8) & (k < 128)
        truth[low] = amplitude * k[low] ** -0.5 * np.exp(1j * rng.uniform(-math.pi, math.pi, low.sum()))
        fw, bw = (truth + sigma * (rng.standard_normal(top + 1) + 1j * rng.standard_normal(top + 1)) for _ in range(2))
        fw[0] = bw[0] = 0.0
        bb = fit_broadband_halves(fw, bw, top)
        model = np.zeros(top + 1, complex)
        model[bb.orders] = bb.coefficients
        actual = math.sqrt(np.sum(np.abs(model - truth)[1:] ** 2) / 2.0)
        low_end, high_end = bb.predicted_error_interval
        held += low_end <= actual <= high_end
        widths.append(high_end / low_end)
    assert held >= 34
    assert np.median(widths) < 1.6


def test_the_interval_of_an_error_is_its_chi_square_quantiles():
    """One shared factor (a constant off by its tolerance): chi-square of 1 degree of freedom,
    95 % quantiles 0.00098 and 5.024; 100 independent complex orders: 200 degrees of freedom,
    162.73 and 241.06 (tables); a mix has the mean of its parts."""
    from mavcal.analysis.interval import ErrorPart, rms_interval

    low, high = rms_interval([ErrorPart.shared(2.0)])
    assert low == pytest.approx(0.0, abs=0.07) and high == pytest.approx(2.0 * math.sqrt(5.024), rel=0.01)
    low, high = rms_interval([ErrorPart.orders(np.full(100, 0.01))])
    assert (low, high) == pytest.approx((math.sqrt(162.73 / 200), math.sqrt(241.06 / 200)), rel=0.005)
    parts = [ErrorPart.orders(np.full(100, 0.01)), ErrorPart.shared(0.5)]
    low, high = rms_interval(parts)
    assert low < math.sqrt(1.25) < high and high / low > 1.0 / 0.902 * 1.098


def test_the_noise_a_sum_needs_is_the_mean_power_with_the_lines_left_out():
    """Noise whose level changes from order to order (every third order 3x the power, as a
    sweep's can be): the running median under-reads the mean power that a sum of noise powers
    needs, the running mean reads it; one order of real content 1000x the noise does not
    raise it."""
    from mavcal.analysis.broadband import running_noise

    rng = np.random.default_rng(2)
    orders = np.arange(2001)
    level = np.where(orders % 3 == 0, 3.0, 1.0)
    power = level * rng.exponential(1.0, orders.size)
    power[1000] = 1000.0
    excluded = np.zeros(orders.size, dtype=bool)
    excluded[0] = True
    mean, _ = running_noise(power, excluded, mean=True)
    median, _ = running_noise(power, excluded)
    band = slice(100, 1900)
    assert np.mean(mean[band]) == pytest.approx(np.mean(level), rel=0.05)
    assert np.mean(median[band]) < 0.9 * np.mean(level)
    assert mean[1000] < 1.5 * np.mean(level)  # with it the window's mean would be 8 higher


def test_what_both_directions_share_in_the_top_half_is_not_counted_as_left_out_content():
    """A sweep's two directions can share noise where signal is sparse (the top half of the band:
    deterministic dynamics at one speed), which their difference cannot see. Counted as content
    the model left out, it made the prediction 4-6x the error here (joint24n22p sweeps: 2-4x).
    Taken as noise there, the median over 20 seeds is within 35 % of the actual error, and no
    seed reads more than 2.5x."""
    from mavcal.analysis.broadband import fit_broadband_halves

    top = 1000
    orders = np.arange(top + 1)

    def ratio(seed: int) -> float:
        rng = np.random.default_rng(seed)

        def complex_noise(scale):
            return scale * (rng.standard_normal(top + 1) + 1j * rng.standard_normal(top + 1)) / math.sqrt(2)

        truth = np.zeros(top + 1, complex)
        truth[1:200] = 4e-4 * orders[1:200] ** -0.5 * np.exp(1j * rng.uniform(-math.pi, math.pi, 199))
        level = 1e-4 * (1 + orders / 250.0)  # noise rising with order, as a sweep's does
        shared = complex_noise(0.5) * level * (orders > 500)
        fw, bw = (truth + complex_noise(1.0) * level + shared for _ in range(2))
        fw[0] = bw[0] = 0.0
        bb = fit_broadband_halves(fw, bw, top)
        model = np.zeros(top + 1, complex)
        model[bb.orders] = bb.coefficients
        return bb.predicted_error_rms / math.sqrt(np.sum(np.abs(model - truth)[1:] ** 2) / 2.0)

    ratios = [ratio(seed) for seed in range(20)]
    assert np.median(ratios) == pytest.approx(1.0, abs=0.35)
    assert max(ratios) < 2.5


def test_holds_a_little_off_their_grid_fill_a_cell_each():
    """One-direction holds on a 1024-point commanded grid, their measured angles a little to either
    side of it, with small orders up to 300: bins with an edge at angle 0 split the holds, so only
    512 filled every bin, and the orders from 256 were out of reach (2.3x least squares on the true
    orders). Cells centred on the grid hold one each and resolve them."""
    rng = np.random.default_rng(0)
    dense = {**TRUTH, **{k: (float(2e-4 * (30.0 / k) * rng.rayleigh(1.0)), float(rng.uniform(-3, 3)))
                         for k in range(2, 301) if k not in TRUTH}}
    n = 1024
    angle = (np.arange(n) + rng.normal(0.0, 0.05, n)) * 2 * math.pi / n
    effort = cogging(angle, dense) + rng.normal(0.0, 2e-4, n)
    model = analyze([Waveform(angle, np.ones(n, np.int8), effort, "A", "hold", "jittered holds")],
                    slots=12, poles=14).model
    assert model.quality["broadband"]["cells"] == n
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    true = cogging(theta, dense)
    error = float(np.std(model.evaluate(theta) - true))
    assert error < 2.0 * _oracle_rms(angle, effort, dense, theta, true)
    assert model.quality["remaining_ripple_rms_predicted"] == pytest.approx(error, rel=0.35)


def test_the_noise_under_a_taper_follows_a_trend_only_where_enough_orders_show_it():
    """Under the broadband taper content hides the noise, so its level there is carried down from
    the floor above the taper. A trend of that floor is followed where TREND_ORDERS or more orders
    show it; a taper six orders under a 512-cell grid's top leaves six, whose noisy slope once put
    the noise at order 1 a thousand times under its level at 250 (cm12n14p over a 115200-baud
    link: the prediction 0.69 of the error). Those are taken flat."""
    from mavcal.analysis.broadband_cells import TREND_ORDERS, trend_below

    rng = np.random.default_rng(5)
    orders = np.arange(257)
    excluded = np.zeros(257, dtype=bool)
    excluded[0] = True
    rising = 1e-6 * np.maximum(orders, 1) / 100.0  # noise power growing with order, as a sweep's does
    floor = rising * rng.exponential(1.0, orders.size)
    few, n_few = trend_below(floor, 249.0, excluded)  # six orders above: 250..255 (256 is the grid's Nyquist)
    assert n_few == 6 < TREND_ORDERS
    np.testing.assert_allclose(few[1:250], np.exp(np.mean(np.log(floor[250:256]))))  # their level, flat
    np.testing.assert_array_equal(few[250:], floor[250:])
    many, n_many = trend_below(rising, 100.0, excluded)  # a clean trend over orders 101..256
    assert n_many >= TREND_ORDERS
    np.testing.assert_allclose(many[1:101], rising[1:101], rtol=1e-9)  # followed down to order 1
