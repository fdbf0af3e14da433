"""The holds' integrator drift (mavcal.analysis.hold): one law from every window, each hold's
effort taken back to the end of its approach, and nothing changed where no drift shows."""

from __future__ import annotations

import numpy as np
import pytest

from mavcal.analysis.hold import at_arrival


def _windows(gain: float, n: int = 2000, seed: int = 0):
    rng = np.random.default_rng(seed)
    direction = np.repeat([1, -1], n // 2)
    error = rng.normal(0.0, 1e-3, n)  # position error [rad]
    since = rng.choice([0.025, 0.04], n)  # arrival -> window centre [s]
    true = rng.normal(0.0, 0.05, n)  # the effort at arrival [A]
    rate = 0.2 * direction + gain * error  # [A/s]: friction relaxing, and the integrator
    measured_rate = rate + rng.normal(0.0, 0.4, n)  # one window's slope is noisy
    return true + rate * since, measured_rate, error, direction, since, true


def test_the_drift_law_takes_each_hold_back_to_its_arrival():
    effort, rate, error, direction, since, true = _windows(gain=600.0)
    corrected, drift = at_arrival(effort, rate, error, direction, since)
    assert drift.applied and drift.gain_per_s_rad == pytest.approx(600.0, abs=4 * drift.gain_stderr)
    assert drift.per_direction_per_s == pytest.approx(0.2, abs=0.03)
    # the law, not each window's noisy slope: what varies from hold to hold is taken out, down to the
    # law's own error, far below the drift's ...
    for d in (1, -1):
        side = direction == d
        left, drifted = (corrected - true)[side], (effort - true)[side]
        assert np.std(left) < 0.1 * np.std(drifted)
        # ... and each direction's mean (friction, offset) stays as measured
        assert corrected[side].mean() == pytest.approx(effort[side].mean(), abs=1e-12)


def test_no_drift_leaves_the_holds_as_measured():
    effort, rate, error, direction, since, _ = _windows(gain=0.0)
    rate = rate - 0.2 * direction  # no friction relaxing either
    corrected, drift = at_arrival(effort, rate, error, direction, since)
    assert not drift.applied and np.array_equal(corrected, effort)


def test_too_few_windows_give_no_law():
    effort, rate, error, direction, since, _ = _windows(gain=600.0, n=10)
    corrected, drift = at_arrival(effort, rate, error, direction, since)
    assert drift is None and np.array_equal(corrected, effort)


def test_a_law_against_the_integrator_is_not_the_stuck_rotors_drift():
    """The integrator raises the effort toward the position error: a clearly negative gain is a
    rotor that moves and closes its error (no friction to stick in), not drift; left as measured."""
    effort, rate, error, direction, since, _ = _windows(gain=-600.0)
    corrected, drift = at_arrival(effort, rate, error, direction, since)
    assert drift.gain_per_s_rad < -3 * drift.gain_stderr
    assert not drift.applied and np.array_equal(corrected, effort)


def _stuck_holds(gain: float, law_columns: bool = True):
    """Holds on a 1024-point grid each way of cogging at order 84 (0.05 A): each rotor stuck
    with a position error that follows the cogging it fought (alike both ways) and noise, the
    effort drifting at ``gain`` x that error for 30-60 ms before its window."""
    from mavcal.waveform import Waveform

    rng = np.random.default_rng(5)
    grid = np.arange(1024) * 2 * np.pi / 1024
    angle, direction = np.tile(grid, 2), np.repeat([1, -1], grid.size)
    cogging = 0.05 * np.cos(84 * angle + 0.3)
    error = 2e-5 * np.cos(84 * angle + 0.3) + rng.normal(0.0, 2e-5, angle.size)  # [rad]
    since = rng.uniform(0.03, 0.06, angle.size)
    effort = cogging + 0.01 * direction + gain * error * since + rng.normal(0.0, 2e-4, angle.size)
    rate = gain * error + rng.normal(0.0, 0.01, angle.size)
    columns = dict(effort_rate_per_s=rate, position_error_rad=error, since_arrival_s=since) if law_columns else {}
    return Waveform(angle, direction, effort, "A", "hold", "synthetic", **columns), gain * 2e-5 * since.mean()


def test_the_prediction_carries_a_share_of_the_drift_laws_effect_on_the_selected_orders():
    """What the law takes out of the strongest orders rests on its form, which one run cannot
    check: LAW_UNCERTAINTY of it is the uncertainty the predicted remaining ripple carries."""
    from mavcal.analysis.fit import analyze
    from mavcal.analysis.hold import LAW_UNCERTAINTY

    wave, law_at_84 = _stuck_holds(gain=600.0)  # the law's change at order 84: amplitude [A]
    quality = analyze([wave], slots=12, poles=14).model.quality
    assert quality["correction_uncertainty_rms"] == pytest.approx(LAW_UNCERTAINTY * law_at_84 / np.sqrt(2), rel=0.1)
    assert quality["remaining_ripple_rms_predicted"] >= quality["correction_uncertainty_rms"]
    without, _ = _stuck_holds(gain=600.0, law_columns=False)  # no drift measured: no law, nothing to carry
    assert analyze([without], slots=12, poles=14).model.quality["correction_uncertainty_rms"] == 0.0


def _creeping_holds(directions: tuple[int, ...], velocity: bool = True):
    """Holds of cogging at order 84 (0.05 A) whose rotors crept on in the approach direction at
    3-8 mrad/s after arriving: the effort taken back to the arrival is the cogging where the
    rotor arrived, the window's mean angle is 0.1-0.5 mrad further on."""
    from mavcal.waveform import Waveform

    rng = np.random.default_rng(6)
    grid = np.arange(1024) * 2 * np.pi / 1024
    arrived, direction = np.tile(grid, len(directions)), np.repeat(directions, grid.size)
    since = rng.uniform(0.03, 0.06, arrived.size)
    speed = direction * rng.uniform(3e-3, 8e-3, arrived.size)  # the window's mean velocity [rad/s]
    error = 2e-5 * np.cos(84 * arrived + 0.3) + rng.normal(0.0, 2e-5, arrived.size)  # [rad]
    effort = 0.05 * np.cos(84 * arrived + 0.3) + 0.01 * direction + 600.0 * error * since
    effort += rng.normal(0.0, 2e-4, arrived.size)
    rate = 600.0 * error + rng.normal(0.0, 0.01, arrived.size)
    return Waveform(arrived + speed * since, direction, effort, "A", "hold", "creeping",
                    velocity_rad_s=speed if velocity else None, effort_rate_per_s=rate, position_error_rad=error,
                    since_arrival_s=since)


def _phase_84(model) -> float:
    theta = np.arange(4096) * 2 * np.pi / 4096
    return float(np.angle(np.fft.rfft(model.evaluate(theta))[84])) - 0.3


def test_one_direction_puts_each_hold_where_its_rotor_arrived():
    """With one direction nothing cancels the creep since arrival: read at the window's angle the
    cogging is shifted by it (order 84: 84 x 0.25 mrad = 0.02 rad of phase). Taken back to the
    arrival angle as well as to the arrival effort, the phase reads true, and the fit says so."""
    from mavcal.analysis.fit import analyze

    creeping = analyze([_creeping_holds((1,))], slots=12, poles=14)
    assert abs(_phase_84(creeping.model)) < 0.003
    assert any("taken back to the angle its rotor arrived at" in note for note in creeping.points.notes)
    unknown = analyze([_creeping_holds((1,), velocity=False)], slots=12, poles=14).model
    assert _phase_84(unknown) < -0.015  # no velocity recorded: the shift stays


def test_both_directions_leave_the_angles_to_the_direction_average():
    """Both ways the two creeps are opposite and the direction average cancels them; each hold's
    estimate would only add its noise, so the angles stay as measured."""
    from mavcal.analysis.fit import analyze

    both = analyze([_creeping_holds((1, -1))], slots=12, poles=14)
    blind = analyze([_creeping_holds((1, -1), velocity=False)], slots=12, poles=14)
    assert both.model.harmonics == blind.model.harmonics
    assert abs(_phase_84(both.model)) < 0.003
