"""A link-limited sweep's sampling bias, measured by replaying the model through the sampling.

A device that sends each sample as the mean of its control cycles (a boxcar, ``stream``
metadata) averages the effort over the angles the rotor passed in those cycles. Undoing the
boxcar as a filter in time (:func:`.sweep.filter_samples`) is exact for a rotor at constant
speed; the cogging's own speed ripple modulates the angle, and the effort's time series then
carries sidebands (orders k +- the ripple's) up to and past what the samples resolve, which the
fade of the undo and the placement of each sample at its smoothed angle do not restore. On a
noise-free simulated gbm2804 at 0.54 rad/s and 88 samples/s that leaves 1.0 % model error where
every control cycle gives 0.1 %.

The error is a property of the sampling and the motion, both recorded: the model's cogging is
played through the recording's own motion (each sample's cycles at its angles, the boxcar
undone on the angle and a cubic spline between the samples) and averaged as the device
averages, the result prepared as the recording was and fitted at the model's orders, and
the difference (the sampling's bias at each of them) taken off the model.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from ..harmonics import fit_harmonics
from ..model import ModelHarmonic
from ..profiles import Profile
from ..waveform import Waveform
from .inertia import segments
from .points import Points, build_points
from .spectrum import boxcar_gain, undone
from .speed import probe_change
from .sweep import FILTERED_SEGMENT, MotorConstants, filter_samples, stream_boxcar

# Gauss-Legendre nodes for a sample's mean over its cycles: what the samples resolve turns at most half a
# cycle in a sample's span, where 8 nodes give the mean of the cycles within 1e-4 of its amplitude
MEAN_NODES = 8


def instantaneous_angle(waveform: Waveform, boxcar: tuple[int, float]) -> np.ndarray:
    """Per sample [rad, unwrapped per segment]: the angle at the sample's time, from the boxcar
    means of the angle (``boxcar``: cycles per sample, loop rate [Hz]): their quadratic trend
    kept, the mean undone on the ripple about it as on the effort (:func:`.sweep.filter_samples`)."""
    angle = np.asarray(waveform.angle_rad, dtype=float).copy()
    trend = np.zeros(angle.size)
    for seg in segments(waveform):
        angle[seg] = np.unwrap(angle[seg])
        k = np.arange(angle[seg].size, dtype=float)
        trend[seg] = np.polyval(np.polyfit(k, angle[seg], min(2, k.size - 1)), k)
    ripple, _ = filter_samples(angle - trend, waveform, angle, 1, low_pass=False, boxcar=boxcar)
    return trend + ripple


def boxcar_replay(waveform: Waveform, effort_of_angle: Callable[[np.ndarray], np.ndarray]) -> np.ndarray | None:
    """The effort [the waveform's unit] a boxcar device sends for ``effort_of_angle`` along the
    recording's own motion: each sample the mean over its control cycles' span (MEAN_NODES-point
    Gauss-Legendre, angles by a cubic spline through :func:`instantaneous_angle`). None where the
    recording is not a boxcar stream."""
    boxcar = stream_boxcar(waveform)
    if boxcar is None or waveform.time_s is None:
        return None
    from scipy.interpolate import CubicSpline  # only here: its import costs every fit otherwise

    cycles, loop_rate_hz = boxcar
    angle = instantaneous_angle(waveform, boxcar)
    nodes, weights = np.polynomial.legendre.leggauss(MEAN_NODES)
    offsets = nodes * cycles / (2.0 * loop_rate_hz)  # about the sample's time, over its cycles' span
    out = np.empty(len(waveform))
    for seg in segments(waveform):
        t = waveform.time_s[seg]
        if t.size < FILTERED_SEGMENT:
            out[seg] = effort_of_angle(angle[seg])
            continue
        times = np.clip(t[:, None] + offsets[None, :], t[0], t[-1])
        out[seg] = effort_of_angle(CubicSpline(t, angle[seg])(times)) @ weights / 2.0
    return out


def replayed(waveform: Waveform, effort_of_angle: Callable[[np.ndarray], np.ndarray]) -> Waveform | None:
    """The waveform's slow traverses (not a speed probe: its comparison asks for the real effort
    at two speeds) with the effort :func:`boxcar_replay` gives; None where it is not a boxcar stream."""
    main = waveform.split_speed_probe()[0]
    effort = boxcar_replay(main, effort_of_angle)
    return None if effort is None else dataclasses.replace(main, effort=effort)


def replay_constants(profile: Profile | None) -> MotorConstants:
    """The sweep correction's constants for a replayed effort: the profile's without the rotor
    inertia (the replay holds no inertial term to correct)."""
    if profile is not None:
        profile = dataclasses.replace(profile, motor=dataclasses.replace(profile.motor, inertia_kg_m2=None))
    return MotorConstants.from_profile(profile)


def probe_sampling_change(effort_of_angle: Callable[[np.ndarray], np.ndarray], waveforms: list[Waveform],
                          profile: Profile | None, sweep_order: int, probe_order: int, shift_rad: float,
                          top: int) -> np.ndarray | None:
    """Where every input is a boxcar-averaged sweep: the change between the speed probe and the
    sweep (orders 0..``top``, :func:`.speed.probe_change`) that the sampling alone makes, from
    ``effort_of_angle`` replayed through each input's whole motion and boxcar, probe included,
    prepared as the inputs were (``shift_rad``: their direction offset's shift); else None. The
    boxcar at twice the speed spans twice the angle, so its bias differs between the two: gbm2804
    unit 2 at 88 samples/s, 0.85e-5 + 4.72e-5j A at order 42, beside a dead-time ripple of
    -2.24e-5 A there."""
    efforts = [boxcar_replay(w, effort_of_angle) if w.kind == "sweep" else None for w in waveforms]
    if not efforts or any(e is None for e in efforts):
        return None
    plays = [dataclasses.replace(w, effort=e) for w, e in zip(waveforms, efforts)]
    points = build_points(plays, replay_constants(profile), sweep_order, probe_order=probe_order)
    if points.probe is None:
        return None
    if shift_rad:
        points = points.shifted(shift_rad)
    return probe_change(points.angle_rad, points.direction, points.effort, points.probe.angle_rad,
                        points.probe.direction, points.probe.effort, top)


def linear_gain(waveform: Waveform, orders: np.ndarray) -> np.ndarray:
    """What the fit keeps of each of ``orders`` where the rotor turns at constant speed: the
    boxcar's gain times its undo at the order's cycles per sample on the slow traverses (1 in the
    band the undo restores, the boxcar's own gain above it: the undo fades out there on purpose,
    for the noise it would raise). The replay's fit shows that as well as the bias; only the bias
    is taken off."""
    main = waveform.split_speed_probe()[0]
    cycles, loop_rate_hz = stream_boxcar(main)
    steps = np.concatenate([np.abs(np.diff(np.unwrap(main.angle_rad[seg]))) for seg in segments(main)])
    per_sample = np.asarray(orders, dtype=float) * (float(np.median(steps)) if steps.size else 0.0) / (2 * math.pi)
    gain = boxcar_gain(per_sample * loop_rate_hz / cycles, cycles, loop_rate_hz)
    return gain * undone(gain, per_sample)


def sampling_bias(points: Points, harmonics: list[ModelHarmonic], gain: np.ndarray) -> np.ndarray:
    """Per harmonic, the sampling's bias at its order [effort unit, complex ``c``: ``|c| cos(k angle
    + arg c)``]: the replay's ``points`` (:func:`replayed`, prepared as the recording's were) fitted
    at the harmonics' orders as the selection fits them (the mean of each direction's least
    squares, which :func:`.selection.joint_fit`'s friction terms make its harmonics), less ``gain``
    (:func:`linear_gain`) times each harmonic. No order is selected again: the replay has no
    noise, so a selection would keep hundreds more orders (cm12n14p at 88 samples/s: the fit 22 s,
    5.3 s this way, 4.4 s with no replay), and the model's own orders are what it corrects."""
    orders = [h.order for h in harmonics]
    fitted = np.zeros(len(orders), dtype=complex)
    sides = [points.direction == d for d in (1, -1) if (points.direction == d).any()]
    for side in sides:
        fit = fit_harmonics(points.angle_rad[side], points.effort[side], orders, points.weights()[side])
        by_order = dict(zip(fit.orders.tolist(), fit.amplitudes * np.exp(1j * fit.phases_rad)))
        fitted += np.array([by_order[k] for k in orders]) / len(sides)
    model = np.array([h.amplitude * np.exp(1j * h.phase_rad) for h in harmonics])
    return fitted - gain * model


def less_bias(harmonics: list[ModelHarmonic], bias: np.ndarray) -> tuple[list[ModelHarmonic], float]:
    """The model's ``harmonics`` with ``bias`` (:func:`sampling_bias`, one per harmonic) taken off,
    and the RMS of what was taken off [effort unit]."""
    out = []
    for h, b in zip(harmonics, bias):
        corrected = h.amplitude * np.exp(1j * h.phase_rad) - b
        out.append(dataclasses.replace(h, amplitude=float(abs(corrected)), phase_rad=float(np.angle(corrected))))
    return out, math.sqrt(float(np.sum(np.abs(bias) ** 2)) / 2.0)
