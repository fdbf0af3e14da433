"""A link-limited sweep's sampling bias, taken off by replaying the model through the sampling.

Noise-free synthetic sweeps of gbm2804-like cogging (orders 84, 168, 252) by a rotor whose
speed ripples at those orders, each sample the mean of 91 control cycles at 8 kHz (88 samples a
second, a 125 kbit/s CAN link) at the speed such a link allows (0.54 rad/s): the effort's time
series carries sidebands of the cogging that undoing the mean in time does not restore.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavcal.analysis.fit import analyze
from mavcal.waveform import Waveform

LOOP_HZ = 8000.0
CYCLES = 91
ORDERS = np.array([84, 168, 252])
COGGING_A = np.array([0.017, 0.003, 0.0009])
COGGING_PHASE = np.array([0.4, 1.9, -2.3])
COGGING_RMS = float(np.sqrt(np.sum(COGGING_A**2) / 2))  # [A]


def cogging(angle: np.ndarray, fade_order_a: float = 0.0) -> np.ndarray:
    """The cogging [A]; ``fade_order_a``: and order 336 (a third cycle per sample at 0.54 rad/s)."""
    flat = np.ravel(angle)
    out = np.sum(COGGING_A[:, None] * np.cos(ORDERS[:, None] * flat + COGGING_PHASE[:, None]), axis=0)
    return (out + fade_order_a * np.cos(336 * flat + 1.0)).reshape(np.shape(angle))


def boxcar_sweep(ripple_rad: np.ndarray, speed_rad_s: float = 0.54, boxcar: bool = True,
                 fade_order_a: float = 0.0) -> Waveform:
    """One revolution (and a little context each end) forward, then back, sampled every control
    cycle and averaged CYCLES by CYCLES; the rotor's angle ripples by ``ripple_rad`` at ORDERS
    (lagging by 0.6 rad, flipped with the direction), the effort is the cogging at the true angle
    plus 0.003 A of friction against the motion."""
    parts = []
    t0 = 0.0
    for direction in (1, -1):
        duration = (2 * math.pi + 0.1) / speed_rad_s
        t = np.arange(int(duration * LOOP_HZ) // CYCLES * CYCLES) / LOOP_HZ
        start = -0.05 if direction > 0 else 2 * math.pi + 0.05
        nominal = start + direction * speed_rad_s * t
        angle = nominal + np.sum(ripple_rad[:, None] * np.sin(ORDERS[:, None] * nominal + 0.6 * direction), axis=0)
        effort = cogging(angle, fade_order_a) + 0.003 * direction
        mean = (lambda x: x.reshape(-1, CYCLES).mean(axis=1)) if boxcar else (lambda x: x[::CYCLES])
        parts.append((mean(angle), mean(t) + t0, mean(effort), np.full(t.size // CYCLES, direction)))
        t0 += t[-1] + 1.0
    angle, time_s, effort, direction = (np.concatenate(p) for p in zip(*parts))
    return Waveform(angle_rad=angle, direction=direction, effort=effort, effort_unit="A", kind="sweep",
                    source="synthetic", time_s=time_s,
                    metadata={"stream": {"cycles_per_sample": CYCLES, "boxcar": boxcar, "loop_rate_hz": LOOP_HZ}})


def model_error(wave: Waveform, replay: bool) -> tuple[float, dict]:
    """RMS of (model - cogging) over the cogging's RMS, means removed; and the model's quality."""
    model = analyze([wave], slots=12, poles=14, replay=replay).model
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    fitted, true = model.evaluate(theta), cogging(theta)
    return float(np.std(fitted - fitted.mean() - true) / np.std(true)), model.quality


@pytest.mark.parametrize("ripple_rad", [np.array([1e-3, 1e-4, 2e-5]), np.array([2e-3, 2e-4, 4e-4])])
def test_the_sampling_bias_of_a_boxcar_stream_is_taken_off(ripple_rad):
    """Model error 0.085 % and 0.42 % as fitted, 0.003 % and 0.028 % with the replay's bias off."""
    before, _ = model_error(boxcar_sweep(ripple_rad), replay=False)
    after, quality = model_error(boxcar_sweep(ripple_rad), replay=True)
    assert before > 0.0008  # the bias is there to take off
    assert after < 0.2 * before, (before, after)
    assert quality["boxcar_replay"]["correction_rms"] > 0.5 * before * COGGING_RMS


def test_a_rotor_at_constant_speed_needs_little_correction_and_other_streams_are_not_replayed():
    """At constant speed the undo is exact in time: the replay moves the model by 0.08 % of the cogging
    (its error 0.107 % -> 0.049 %)."""
    still, quality = model_error(boxcar_sweep(np.zeros(3)), replay=True)
    assert still < 0.002 and quality["boxcar_replay"]["correction_rms"] < 0.003 * COGGING_RMS
    _, quality = model_error(boxcar_sweep(np.array([2e-4, 2e-5, 4e-6]), boxcar=False), replay=True)
    assert "boxcar_replay" not in quality


def test_what_the_undo_fades_out_on_purpose_is_not_restored():
    """Order 336 at a third cycle per sample lies where the undo of the mean fades out (for the
    noise it would raise): the fit keeps 0.88 of it (the boxcar's 0.83, a quarter of it undone).
    The replay's fit shows that fade too, and it is not taken for a bias: with the replay 0.88 of
    it as well (restored to 0.99 if it were)."""
    wave = boxcar_sweep(np.zeros(3), fade_order_a=0.002)

    def kept(replay: bool) -> float:
        model = analyze([wave], slots=12, poles=14, replay=replay).model
        return next(h.amplitude for h in model.harmonics if h.order == 336) / 0.002

    as_fitted = kept(False)
    assert 0.8 < as_fitted < 0.95
    assert abs(kept(True) - as_fitted) < 0.01
