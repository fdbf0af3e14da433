"""The sweep's inertial correction: the acceleration filter and the choice of its window.

Synthetic sweeps with a known position ripple (so the true acceleration is known exactly),
an encoder that quantizes and adds noise, and cogging whose high orders the rotor's inertia
dominates. The corrected, direction-averaged map must match the cogging order by order.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavcal.analysis.inertia import ACCEL_WINDOWS, savgol_derivative
from mavcal.analysis.sweep import MotorConstants, correct_sweep
from mavcal.harmonics import fit_harmonics
from mavcal.waveform import Waveform

RATE_HZ = 8000.0
CPR = 16384
KT = 0.1  # Nm/A
ORDERS = np.array([84, 168, 252])
COGGING_A = np.array([0.02, 0.005, 0.001])  # effort amplitude per order [A]
COGGING_PHASE = np.array([0.4, 1.7, -2.2])


def sweep(speed_rad_s: float, inertia: float, ripple_rad: np.ndarray, noise_counts: float, seed: int = 0,
          lag_rad: float = 0.6, reaction_a_per_rad: float = 0.0, context_rad: float = 0.0,
          delay_s: float = 0.0, rate_hz: float = RATE_HZ, uneven: bool = False, boxcar_cycles: int = 1,
          shape: float = 2.0) -> Waveform:
    """One revolution forward and one back at ``speed_rad_s`` (and ``context_rad`` more at each
    end, as mavcal records). The rotor's position ripple at each order (``ripple_rad``) lags by
    ``lag_rad``, a phase that flips with the direction, as behind a controller; the effort is
    cogging + inertia * true acceleration / KT + friction, minus ``reaction_a_per_rad`` times
    each reading's error (a controller reacting at once); its cogging is the torque ``delay_s``
    later (a current command ahead of its current). ``uneven``: samples ``rate_hz`` a second on
    average, their spacing a gamma of ``shape`` (a host's timestamps: 2 spreads them widely), else
    evenly spaced.
    ``boxcar_cycles`` > 1: each sample is the mean of that many control cycles (a link-limited
    protocol v2 stream, its ``stream`` metadata as a recording has it)."""
    rng = np.random.default_rng(seed)
    parts = []
    for d in (1, -1):
        n = int((2 * math.pi + 2 * context_rad) / speed_rad_s * rate_hz) * boxcar_cycles
        step = 1.0 / (rate_hz * boxcar_cycles)
        t = np.cumsum(rng.gamma(shape, step / shape, n)) if uneven else np.arange(n) * step

        def position(time):
            nominal = d * (speed_rad_s * time - context_rad)
            phase = ORDERS[:, None] * nominal + d * lag_rad
            return nominal + np.sum(ripple_rad[:, None] * np.sin(phase), axis=0), phase

        theta, phase = position(t)
        rate = (ORDERS * speed_rad_s)[:, None]
        accel = -np.sum(ripple_rad[:, None] * rate**2 * np.sin(phase), axis=0)
        ahead = position(t + delay_s)[0]
        cogging = np.sum(COGGING_A[:, None] * np.cos(ORDERS[:, None] * ahead + COGGING_PHASE[:, None]), axis=0)
        counts = np.floor(theta / (2 * math.pi) * CPR + noise_counts * rng.standard_normal(t.size) + 0.5)
        reading = counts * 2 * math.pi / CPR
        effort = cogging + inertia * accel / KT + d * 0.01 - reaction_a_per_rad * (reading - theta)
        t, reading, effort = (x.reshape(-1, boxcar_cycles).mean(axis=1) for x in (t, reading, effort))
        parts.append((t + (0 if d > 0 else t[-1] + 1.0), reading, np.full(t.size, d), effort))
    time, angle, direction, effort = (np.concatenate(c) for c in zip(*parts))
    stream = {"cycles_per_sample": boxcar_cycles, "boxcar": boxcar_cycles > 1, "loop_rate_hz": rate_hz * boxcar_cycles}
    return Waveform(angle, direction, effort, "A", "sweep", "synthetic", time_s=time, metadata={"stream": stream})


def order_errors(wave: Waveform, inertia: float, max_order: int = 168) -> np.ndarray:
    """|fitted - true| of each cogging order in the corrected direction average, over its amplitude."""
    out = correct_sweep(wave, MotorConstants(kt_nm_per_a=KT, inertia_kg_m2=inertia, viscous_nm_s_per_rad=None),
                        max_order)
    fits = [fit_harmonics(out.angle_rad[out.direction == d], out.effort[out.direction == d], ORDERS) for d in (1, -1)]
    mean = sum(f.amplitudes * np.exp(1j * f.phases_rad) for f in fits) / 2
    return np.abs(mean - COGGING_A * np.exp(1j * COGGING_PHASE)) / COGGING_A


def test_inertial_term_at_orders_above_the_design_order_is_removed():
    # gbm2804-like: light rotor, fine encoder; the inertial effort at order 252 (1.5 x the
    # filter's design order) is 3 times the cogging there. A cubic filter over a quarter period
    # of 168 (the earlier fixed choice) passes 90 % of it and more of the
    # noise: 13 % error at that order.
    inertia = 6e-6
    ripple = np.array([5e-3, 1e-3, 1.6e-3])
    wave = sweep(0.7, inertia, ripple, noise_counts=0.3)
    inertial_252 = inertia * ripple[2] * (252 * 0.7) ** 2 / KT
    assert inertial_252 > 2.5 * COGGING_A[2]
    errors = order_errors(wave, inertia)
    assert errors[0] < 0.002 and errors[1] < 0.01  # the cubic filter: 0.3 % and 3 %
    assert errors[2] < 0.02  # the cubic filter: 13 % (3 % with the window chosen for it)


def test_window_follows_the_encoder_noise():
    # joint24n22p-like: heavy rotor and a noisy encoder, where the shortest window's noise
    # swamps the small orders; a longer one is chosen and the map stays accurate.
    inertia = 1.5e-4
    ripple = np.array([2e-5, 2e-6, 2e-7])
    wave = sweep(0.5, inertia, ripple, noise_counts=1.5, seed=3)
    out = correct_sweep(wave, MotorConstants(kt_nm_per_a=KT, inertia_kg_m2=inertia, viscous_nm_s_per_rad=None), 168)
    assert out.accel_window > min(ACCEL_WINDOWS)
    errors = order_errors(wave, inertia)
    assert errors[0] < 0.005 and errors[1] < 0.03 and errors[2] < 0.1  # the shortest window: 1.4, 10, 46 %


def test_window_is_chosen_by_the_forward_backward_difference():
    # a ripple in quadrature (the inertial term has opposite sign in the two directions) and
    # little noise: only the difference of the directions shows what a long window misses
    inertia = 6e-6
    wave = sweep(0.7, inertia, np.array([5e-3, 1e-3, 1.6e-3]), noise_counts=0.1, lag_rad=math.pi / 2)
    out = correct_sweep(wave, MotorConstants(kt_nm_per_a=KT, inertia_kg_m2=inertia, viscous_nm_s_per_rad=None), 168)
    assert out.accel_window <= 0.354


@pytest.mark.parametrize("deriv", [0, 2])
@pytest.mark.parametrize(("points", "size"), [(12, 11), (50, 7), (333, 101), (1000, 31)])
def test_the_angle_and_acceleration_filters_are_scipys_savitzky_golay(points, size, deriv):
    """The numpy Savitzky-Golay value and second derivative match scipy's, edges included (mode "interp")."""
    from scipy.signal import savgol_filter

    rng = np.random.default_rng(points)
    y = np.cumsum(rng.standard_normal(points)) + np.sin(np.arange(points) / 5.0)
    expected = savgol_filter(y, size, 5, deriv=deriv, delta=0.01)
    got = savgol_derivative(y, size, 5, deriv, 0.01)
    assert np.allclose(got, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


@pytest.mark.parametrize("seed", [1, 2])
def test_unevenly_timed_samples_are_differentiated_on_their_own_times(seed):
    """A device the host timestamps (ODrive over CAN, 200-700 samples a second) delivers samples
    unevenly. Differentiated as if evenly spaced at their median spacing, the acceleration was
    wrong wherever the spacing differs from it: 1.7-2.0 % of order 84 left (its inertial term is
    5 % of its cogging), against 0.03 %."""
    inertia = 1.5e-5
    ripple = np.array([3.6e-3, 1e-5, 1e-6])  # 30 % speed ripple at order 84
    wave = sweep(0.5, inertia, ripple, noise_counts=0.3, seed=seed, rate_hz=700.0, uneven=True)
    assert np.ptp(np.diff(wave.time_s[wave.direction > 0])) > np.median(np.diff(wave.time_s))
    assert order_errors(wave, inertia)[0] < 0.002


def test_a_link_limited_streams_boxcar_and_sparse_samples_are_undone():
    """Over a slow link a v2 device sends each sample as the mean of its control cycles (88 a
    second, 91 cycles each: a 125 kbit/s CAN link), and the sweep is as slow as the link resolves
    (4 samples a period of order 252). The mean keeps order 84 at 0.989 and 252 at 0.906, and a
    quintic filter over its shortest 7 samples, longer than the window asked for, finds 64 % of
    the acceleration at 252, where the inertial term is 0.44 times the cogging. Orders 84, 168 and
    252 come within 0.20 %, 0.95 % and 2.5 %; without undoing the mean 1.2 %, 4.3 % and 8.5 %, and
    with that quintic filter's acceleration 0.22 %, 1.6 % and 13 %."""
    inertia = 6e-6
    ripple = np.array([2e-3, 2e-4, 4e-4])
    wave = sweep(0.54, inertia, ripple, noise_counts=0.3, rate_hz=RATE_HZ / 91, boxcar_cycles=91)
    assert inertia * ripple[2] * (252 * 0.54) ** 2 / KT > 0.4 * COGGING_A[2]
    errors = order_errors(wave, inertia)
    assert errors[0] < 0.005 and errors[1] < 0.012 and errors[2] < 0.04, errors


@pytest.mark.parametrize("seed", [1, 2])
def test_sparse_samples_a_host_timestamps_are_differentiated_on_an_even_grid(seed):
    """ODrive over a slow CAN bus: about 100 polls a second, each stamped by the host (spacing
    spread +-35 %), 3.4 samples a period of order 252 at 0.54 rad/s. The shortest quintic fit on
    the samples' own times left order 252 6.8-9.4 % off (seeds 1-4); the exact derivative on an
    even grid, the angles put there by a cubic spline, 1.1-2.3 %."""
    inertia = 6e-6
    wave = sweep(0.54, inertia, np.array([2e-3, 2e-4, 4e-4]), noise_counts=0.3, seed=seed, rate_hz=100.0,
                 uneven=True, shape=30.0)
    assert np.ptp(np.diff(wave.time_s[wave.direction > 0])) > 0.5 / 100.0
    assert order_errors(wave, inertia)[2] < 0.03


def test_effort_is_placed_at_the_fitted_angle_not_the_noisy_reading():
    # The controller reacts at once to each reading's noise (as the sim's PLL and velocity
    # loop do: about 60 A/rad), and the rotor dwells longer where the speed ripple slows it:
    # the samples a noisy reading puts into an angle bin carry a reaction that follows the
    # speed ripple in both directions alike. Placed at the raw readings, order 84 comes out
    # 0.8 % off (joint24n22p: order 264 2.5 % low); at the fitted angle 0.3 %.
    inertia = 1.5e-5
    ripple = np.array([3.6e-3, 1e-5, 1e-6])  # 30 % speed ripple at order 84
    wave = sweep(0.5, inertia, ripple, noise_counts=1.0, seed=5, reaction_a_per_rad=60.0)
    errors = order_errors(wave, inertia)
    assert errors[0] < 0.005


def test_the_filters_ends_fall_on_recorded_context_not_on_the_revolution():
    # Where the polynomial reaches past a traverse's end its acceleration is an extrapolation
    # (joint24n22p: up to 13 x the inertial term's RMS in one bin, whose error spread over every
    # order). mavcal records a little of the run-up beyond the revolution; the fit drops what the
    # filter cannot see both sides of, and the revolution stays whole.
    inertia = 1.5e-4
    ripple = np.array([2e-5, 2e-6, 2e-7])
    motor = MotorConstants(kt_nm_per_a=KT, inertia_kg_m2=inertia, viscous_nm_s_per_rad=None)

    def worst_bin(wave):
        out = correct_sweep(wave, motor, 168)
        truth = np.sum(COGGING_A[:, None] * np.cos(ORDERS[:, None] * out.angle_rad + COGGING_PHASE[:, None]), axis=0)
        error = out.effort - truth - 0.01 * out.direction
        return out, float(np.max(np.abs(error))), float(np.std(error))

    bare, bare_max, bare_std = worst_bin(sweep(3.0, inertia, ripple, noise_counts=1.5, seed=3))
    ctx, ctx_max, ctx_std = worst_bin(sweep(3.0, inertia, ripple, noise_counts=1.5, seed=3, context_rad=0.1))
    assert bare_max > 12 * bare_std  # the ends of an exact revolution: an extrapolated acceleration (19 x)
    assert ctx_max < 6 * ctx_std  # 4.5 x; kept, the context's own ends would give 19 x again
    for d in (1, -1):
        angle = np.sort(ctx.angle_rad[ctx.direction == d])
        gaps = np.diff(np.concatenate([angle, [angle[0] + 2 * math.pi]]))
        assert gaps.max() < 3 * 2 * math.pi / CPR  # every count of the revolution is still there


def _gbm_like(kt_nm_per_a: float, inertia: float, kt_tolerance: float):
    import dataclasses

    from mavcal.profiles import load_profile

    profile = load_profile("gbm2804")
    motor = dataclasses.replace(profile.motor, kt_nm_per_a=kt_nm_per_a, inertia_kg_m2=inertia,
                                viscous_nm_s_per_rad=None, kt_tolerance=kt_tolerance)
    return dataclasses.replace(profile, motor=motor)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_predicted_error_holds_a_torque_constant_off_by_its_tolerance(seed):
    """The inertial effort removed from a sweep is J * acceleration / Kt, with the profile's Kt;
    a unit's own Kt is off by up to its tolerance, and that error is the same at every point, so
    the predicted remaining ripple must hold it (gbm2804 sweeps: it was most of their error)."""
    from mavcal.analysis.fit import analyze

    inertia, tolerance = 6e-6, 0.05
    wave = sweep(0.7, inertia, np.array([5e-3, 1e-3, 1.6e-3]), noise_counts=0.1, seed=seed)
    theta = np.linspace(0, 2 * math.pi, 4096, endpoint=False)
    true = np.sum(COGGING_A[:, None] * np.cos(ORDERS[:, None] * theta + COGGING_PHASE[:, None]), axis=0)

    def fitted(kt: float, kt_tolerance: float) -> tuple[float, float, float, list[float]]:
        model = analyze([wave], profile=_gbm_like(kt, inertia, kt_tolerance)).model
        cogging = model.evaluate(theta)
        error = float(np.sqrt(np.mean((cogging - cogging.mean() - true) ** 2)))
        q = model.quality
        return error, q["remaining_ripple_rms_predicted"], q["correction_uncertainty_rms"], q["remaining_ripple_rms_interval"]

    exact, _, none, _ = fitted(KT, 0.0)
    assert none == 0.0
    off, predicted, constants, (low, high) = fitted(KT * (1 + tolerance), tolerance)  # the unit's Kt a tolerance below the profile's
    assert off > 5 * exact  # the constant's error dominates
    assert 0.65 < constants / off < 1.35
    assert 0.65 < predicted / off < 1.35
    # one unknown factor sets it: the interval runs from near 0 (the unit's Kt may be the profile's)
    # to 2.2x (a chi-square of one degree of freedom), not the few % its many orders' noise would give
    assert low < 0.1 * predicted and high > 1.8 * predicted
    assert low <= off <= high


def test_the_current_loops_delay_is_the_group_delay_of_its_update():
    """A first-order loop updated once per control cycle, ``i += a (command - i)``, follows a ramp
    command that many seconds behind; without a loop rate, the continuous loop's 1 / (2π f)."""
    from mavcal.analysis.sweep import current_loop_delay

    for bandwidth, rate in ((1000.0, 8000.0), (2000.0, 8000.0), (300.0, 20000.0)):
        a = 1.0 - math.exp(-2 * math.pi * bandwidth / rate)
        current, command = 0.0, 0.0
        for step in range(2000):  # a ramp of one unit per second
            command = step / rate
            current += a * (command - current)
        assert current_loop_delay(bandwidth, rate) == pytest.approx(command - current, rel=1e-9)
    assert current_loop_delay(1000.0, 8000.0) == pytest.approx(104.75e-6, rel=1e-3)
    assert current_loop_delay(1000.0, None) == pytest.approx(1.0 / (2 * math.pi * 1000.0))
    assert current_loop_delay(None, 8000.0) is None


def test_a_sweeps_noise_far_above_the_band_stays_out_of_the_model():
    """A sweep's samples can hold noise far above any order a fit uses (an inertial correction's
    rises with frequency squared). A bin's mean of the seven or eight samples that fall in it, their
    count varying from bin to bin, lets it through and folds it into the band: with blue noise of
    0.05 A per sample, swept once each way, the model's error was 8.1e-6 to 1.6e-5 A (seeds 0-3).
    Where both directions were swept the samples are low-passed before they are binned, flat far
    above the band: 2.5e-7 to 1.3e-6 A. A sweep in one direction is binned as it comes."""
    from mavcal.analysis.fit import analyze
    from mavcal.analysis.sweep import ANTI_ALIAS_PASS

    from .test_fit import TRUTH, cogging

    rate_hz, speed_rad_s = 8000.0, 0.4
    each = int(2 * math.pi / speed_rad_s * rate_hz)  # samples per revolution
    time_s = np.arange(2 * each) / rate_hz
    forward = np.arange(2 * each) < each
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        travel = np.where(forward, speed_rad_s * time_s, 2 * math.pi - speed_rad_s * (time_s - each / rate_hz))
        angle = 0.3 + travel + 1e-4 * np.sin(84 * speed_rad_s * time_s)  # a little speed ripple
        direction = np.where(forward, 1, -1).astype(np.int8)
        effort = cogging(angle, TRUTH) + 0.01 * direction + 0.05 * np.diff(rng.standard_normal(time_s.size + 1))
        wave = Waveform(angle, direction, effort, "A", "sweep", f"blue{seed}", time_s=time_s)
        model = analyze([wave], slots=12, poles=14).model
        error = float(np.std(model.evaluate(theta) - cogging(theta, TRUTH)))
        assert error < 3e-6, f"seed {seed}: model error {error:.2e} A"
        assert model.friction["sweep_correction"][f"blue{seed}"]["low_pass_full_to_order"] == ANTI_ALIAS_PASS
    one_way = Waveform(angle[forward], direction[forward], effort[forward], "A", "sweep", "forward",
                       time_s=time_s[forward])
    (correction,) = analyze([one_way], slots=12, poles=14).model.friction["sweep_correction"].values()
    assert correction["low_pass_full_to_order"] is None


def test_one_direction_sweeps_count_the_current_loops_delay_in_the_predicted_error():
    """The effort a driver reports is its current command, which runs ahead of the current (and
    the torque) by the current loop's delay: at 0.7 rad/s and gbm2804's 105 us, 73 urad. The two
    directions cancel it; one direction cannot tell that shift from the cogging, so the
    predicted remaining ripple must hold it (the simulator's forward gbm2804 sweeps: 0.6 x their
    error without it)."""
    import dataclasses

    from mavcal.analysis.fit import analyze
    from mavcal.analysis.sweep import current_loop_delay

    inertia = 6e-6
    ripple = np.array([5e-3, 1e-3, 1.6e-3])
    theta = np.linspace(0, 2 * math.pi, 4096, endpoint=False)
    true = np.sum(COGGING_A[:, None] * np.cos(ORDERS[:, None] * theta + COGGING_PHASE[:, None]), axis=0)
    profile = _gbm_like(KT, inertia, 0.0)  # its current loop: 1 kHz, run at 8 kHz
    blind = dataclasses.replace(profile, controller=dataclasses.replace(profile.controller, current_bandwidth_hz=None))

    def fitted(wave: Waveform, profile) -> tuple[float, float]:
        model = analyze([wave], profile=profile).model
        cogging = model.evaluate(theta)
        return float(np.sqrt(np.mean((cogging - cogging.mean() - true) ** 2))), model.quality[
            "remaining_ripple_rms_predicted"]

    delay = current_loop_delay(1000.0, 8000.0)
    ahead = sweep(0.7, inertia, ripple, noise_counts=0.1, delay_s=delay)
    forward = ahead.subset(ahead.direction == 1)
    on_time, _ = fitted(sweep(0.7, inertia, ripple, noise_counts=0.1).subset(ahead.direction == 1), profile)
    error, predicted = fitted(forward, profile)
    assert error > 5 * on_time  # the delay's shift is most of the error
    assert 0.65 < predicted / error < 1.35
    assert fitted(forward, blind)[1] < 0.5 * error  # nothing else in the budget holds it
    # a torque sensor's reading has no current loop to lag behind (error and prediction in Nm)
    sensed = analyze([dataclasses.replace(forward, effort=forward.effort * KT, effort_unit="Nm")], profile=profile)
    assert sensed.model.quality["remaining_ripple_rms_predicted"] < 0.5 * error * KT
    both, both_predicted = fitted(ahead, profile)
    assert both < 0.2 * error  # the direction average cancels it
    assert both_predicted == fitted(ahead, blind)[1]  # and so does the budget
