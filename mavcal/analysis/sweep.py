"""Velocity-sweep preprocessing: remove the inertial and drag terms, then thin long sweeps.

During a sweep the controller's effort is not only cogging and friction: it also accelerates
the rotor through the cogging-induced speed ripple (``J * dω/dt``) and overcomes viscous
drag (``b * ω``). Both are subtracted per sample, before the direction average, when the
motor's inertia, viscous coefficient and torque constant are known (from the profile). The
acceleration is the measured angle's second derivative through a filter whose window the
two directions choose (:mod:`.inertia`). Samples that are means of their control cycles (a
link-limited stream) have that boxcar's gain undone, and where both directions were swept they
are low-passed far above the fit's orders (:func:`filter_samples`). Long sweeps are then averaged into
narrow angle bins (2π/16384 wide: order 500 loses 0.2 % of its amplitude), so the analysis
works on a bounded number of points.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..angles import wrap_angle
from ..profiles import Profile
from ..waveform import Waveform
from .inertia import ACCEL_WINDOWS, DEFAULT_ACCEL_WINDOW, corrected_inertia, fitted_motion, inertia_scale, segments
from .spectrum import boxcar_gain, undone, zero_phase

SWEEP_BINS = 16384  # bins per revolution when a long sweep is thinned
_THIN_ABOVE = SWEEP_BINS  # samples per direction beyond which a sweep is thinned
ANTI_ALIAS_PASS = SWEEP_BINS // 8  # orders a sweep's samples keep in full before binning (:func:`filter_samples`)
FILTERED_SEGMENT = 64  # samples: shorter segments are left as they are by :func:`filter_samples`


@dataclass(frozen=True)
class MotorConstants:
    """What the sweep correction needs to turn torques into effort; None where unknown."""

    kt_nm_per_a: float | None = None
    inertia_kg_m2: float | None = None
    viscous_nm_s_per_rad: float | None = None
    kt_tolerance: float = 0.0  # 1-sigma relative uncertainty of the unit's torque constant
    inertia_tolerance: float = 0.0  # and of the inertia
    current_delay_s: float | None = None  # of the current behind its command (:func:`current_loop_delay`)

    @classmethod
    def from_profile(cls, profile: Profile | None) -> MotorConstants:
        """The profile's torque constant, inertia and viscous drag, with their tolerances, and its
        current loop's delay (nothing known without one)."""
        if profile is None:
            return cls()
        m, c = profile.motor, profile.controller
        return cls(m.kt_nm_per_a, m.inertia_kg_m2, m.viscous_nm_s_per_rad, m.kt_tolerance, m.inertia_tolerance,
                   current_loop_delay(c.current_bandwidth_hz, c.loop_rate_hz))

    def correction_tolerance(self, effort_unit: str) -> float:
        """1-sigma relative uncertainty of the inertial and drag effort removed from a sweep in
        ``effort_unit``: both are torques divided by the torque constant (for current), and the
        inertial one is the inertia times the measured acceleration."""
        kt = self.kt_tolerance if effort_unit == "A" else 0.0
        return math.hypot(kt, self.inertia_tolerance)

    def effort_per_nm(self, effort_unit: str) -> float | None:
        """Effort [effort_unit] that makes one Nm, or None if the unit cannot be converted."""
        if effort_unit == "Nm":
            return 1.0
        if effort_unit == "A" and self.kt_nm_per_a:
            return 1.0 / self.kt_nm_per_a
        return None


def current_loop_delay(bandwidth_hz: float | None, loop_rate_hz: float | None) -> float | None:
    """How long [s] the current lags its command (the effort a device reports) at low frequency:
    a first-order loop at ``bandwidth_hz`` updated once per control cycle, ``i += a (command - i)``
    with ``a = 1 - exp(-2π f / loop rate)``, has the group delay ``(1 - a) / a`` cycles (105 µs at
    1 kHz and 8 kHz; ``1 / (2π f)`` without a loop rate). A driver's own transport delay (the PWM
    update) adds to it and is not known here. None without a bandwidth."""
    if not bandwidth_hz:
        return None
    if not loop_rate_hz:
        return 1.0 / (2.0 * math.pi * bandwidth_hz)
    a = -math.expm1(-2.0 * math.pi * bandwidth_hz / loop_rate_hz)
    return (1.0 - a) / a / loop_rate_hz


@dataclass
class SweepPoints:
    """A sweep's samples after correction (and thinning): angle wrapped to [0, 2π)."""

    angle_rad: np.ndarray
    direction: np.ndarray
    effort: np.ndarray
    temperature_c: np.ndarray
    notes: list[str]
    correction_stderr: np.ndarray  # [effort unit] per point: the removed inertial effort times its factor's
    # uncertainty, and the drag times the constants' tolerance (one error for all points: fully correlated)
    inertial_rms: float  # RMS of the inertial effort removed [effort unit]; nan if not corrected
    viscous_per_rad_s: float | None  # drag coefficient removed [effort unit per rad/s]
    accel_window: float | None  # acceleration filter window [periods of max_order]; None if not corrected
    inertia_scale: tuple[float, float]  # factor on the profile's J / Kt and its 1 sigma (:func:`inertia_scale`)
    lag_rad: np.ndarray  # per point [rad]: how far the rotor turns in the current loop's delay, signed with
    # the direction (0: not known)
    half_difference: np.ndarray  # per point [effort unit]: :func:`pass_half_difference` (nan: not measured)
    low_pass_order: int | None = None  # orders the samples kept in full before binning (None: not low-passed)


def correct_sweep(waveform: Waveform, motor: MotorConstants, max_order: int,
                  accel_window: float | None = None, scale: tuple[float, float] | None = None,
                  low_pass: bool = False) -> SweepPoints:
    """Subtract ``J*α`` and ``b*ω`` from a sweep's effort, place it at the fitted angle
    (:func:`fitted_motion`) and thin it to angle bins. ``accel_window`` [periods of
    ``max_order``]: the acceleration filter's window; None: chosen (:func:`corrected_inertia`).
    ``scale``: the factor on the inertial term and its 1 sigma; None: measured where both
    directions were swept (:func:`inertia_scale`). ``low_pass``: low-pass the samples before
    they are binned; samples the recording's ``stream`` metadata says are boxcar means are
    corrected for it either way (:func:`filter_samples`)."""
    notes: list[str] = []
    boxcar = stream_boxcar(waveform)
    effort = waveform.effort.astype(float)
    tolerance = motor.correction_tolerance(waveform.effort_unit)
    unscaled, drag = np.zeros(effort.size), np.zeros(effort.size)  # the profile's inertial effort, the drag
    factor = (1.0, tolerance)  # on the inertial effort, and its 1 sigma
    per_nm = motor.effort_per_nm(waveform.effort_unit)
    velocity, inertia = _velocity(waveform), motor.inertia_kg_m2
    inertial_rms = float("nan")
    viscous = window = None
    angle, drop = waveform.angle_rad, np.zeros(len(waveform), dtype=bool)
    if waveform.time_s is not None and not (inertia and per_nm is not None):
        angle, _, drop = fitted_motion(waveform, max_order, accel_window or DEFAULT_ACCEL_WINDOW)  # off the noise
    if velocity is None:
        notes.append(f"{waveform.source}: sweep has no time or velocity: inertial and drag terms not corrected")
    elif per_nm is None:
        notes.append(f"{waveform.source}: effort unit {waveform.effort_unit} cannot be converted from Nm "
                     "(no torque constant): inertial and drag terms not corrected")
    else:
        if inertia and waveform.time_s is not None:
            windows = ACCEL_WINDOWS if accel_window is None else (accel_window,)
            window, angle, unscaled, drop = corrected_inertia(waveform, effort, inertia * per_nm, max_order, windows)
            factor = scale if scale is not None else inertia_scale(waveform, effort, unscaled, angle, drop, max_order,
                                                                     tolerance)
            inertial_rms = factor[0] * float(np.sqrt(np.mean(unscaled**2)))
        elif inertia:
            notes.append(f"{waveform.source}: sweep has no time: inertial term not corrected")
        else:
            notes.append(f"{waveform.source}: rotor inertia unknown (give --profile): inertial term not corrected")
        if motor.viscous_nm_s_per_rad is not None:
            viscous = motor.viscous_nm_s_per_rad * per_nm
            drag = viscous * velocity
        else:
            notes.append(f"{waveform.source}: viscous drag unknown (give --profile): it stays in the friction estimate")
    temperature = waveform.temperature_c if waveform.temperature_c is not None else np.full(len(waveform), np.nan)
    keep = ~drop
    stderr = unscaled * factor[1] + drag * tolerance
    corrected = effort - factor[0] * unscaled - drag
    # a current command runs ahead of the torque it makes by the loop's delay (other efforts: not known):
    # the lag is that delay at the sweep's mean speed, signed with its travel (.quality.delay_uncertainty)
    delay = motor.current_delay_s if waveform.effort_unit == "A" else None
    speed = float(np.mean(np.abs(velocity))) if velocity is not None and delay else 0.0
    lag = waveform.direction * speed * (delay or 0.0)
    corrected, low_pass_order = corrected[keep], None
    if low_pass or boxcar:
        corrected, low_pass_order = filter_samples(corrected, waveform.subset(keep), angle[keep], max_order, low_pass,
                                                   boxcar)
    wrapped = wrap_angle(angle[keep])
    half = pass_half_difference(wrapped, waveform.direction[keep], corrected)
    angle, direction, effort, temperature, stderr, lag = thin(wrapped, waveform.direction[keep], corrected,
                                                              temperature[keep], stderr[keep], lag[keep])
    return SweepPoints(angle, direction, effort, temperature, notes, stderr, inertial_rms, viscous, window, factor,
                       lag, half, low_pass_order)


def filter_samples(values: np.ndarray, waveform: Waveform, angle_rad: np.ndarray, max_order: int,
                   low_pass: bool = True, boxcar: tuple[int, float] | None = None) -> tuple[np.ndarray, int | None]:
    """``values`` (one per sample) through one zero-phase filter per segment
    (:func:`.inertia.segments`), and the order they keep in full (None: none was low-passed).

    ``boxcar`` (cycles per sample, loop rate [Hz]): each sample is the mean of the control
    cycles since the last one (a link-limited v2 stream), which passes f Hz with
    :func:`.spectrum.boxcar_gain` (order 252 at 0.54 rad/s and 88 samples/s: 0.91): that gain is
    undone, so the samples read as the effort at their times (a 125 kbit/s CAN calibration of
    gbm2804's unit 0 had order 84 0.9 % low without it, 0.3 % high with it and :func:`.inertia.spectral_acceleration`).

    ``low_pass``: what lies above twice the orders a fit may use is taken out before the samples
    are averaged into angle bins: flat to ``ANTI_ALIAS_PASS`` or 2 x ``max_order`` (whichever is
    higher), zero from twice that, a raised cosine between, in orders of the segment's mean travel
    per sample. A bin's mean is a boxcar of a handful of samples whose count varies with where they
    fall: it lets through, and folds into the band, the noise a sweep holds far above it (its
    inertial correction rises with order^2): measured on forward sweeps, 70-80 % of the bins' noise
    power at orders 4-255 on joint24n22p, 25-35 % on cm12n14p (:func:`.points.build_points` asks
    for it where both directions were swept). Segments sampled too coarsely for any order above
    the pass band are not low-passed; segments under 64 samples are left as they are.
    ``waveform``: the samples ``values`` belong to (those kept: a dropped sample's correction,
    smeared by the filter, would reach its neighbours)."""
    out = np.asarray(values, dtype=float).copy()
    pass_order = max(ANTI_ALIAS_PASS, 2 * max_order)
    filtered = False
    for seg in segments(waveform):
        x = out[seg]
        step = float(np.median(np.abs(np.diff(angle_rad[seg])))) if x.size > 1 else 0.0
        cut = low_pass and step > 0 and math.pi / step > pass_order
        if x.size < FILTERED_SEGMENT or not (cut or boxcar):
            continue
        gain = functools.partial(_sample_gain, low_pass_step=step if cut else None, pass_order=pass_order,
                                 boxcar=boxcar)
        # the low-pass's impulse response spans a few periods of its transition
        out[seg] = zero_phase(x, gain, (int(8 * math.pi / (step * pass_order)) if cut else 0) + 16)
        filtered |= cut
    return out, pass_order if filtered else None


def _sample_gain(per_sample: np.ndarray, low_pass_step: float | None, pass_order: int,
                 boxcar: tuple[int, float] | None) -> np.ndarray:
    """:func:`filter_samples`' gain at ``per_sample`` cycles per sample: the low-pass (samples
    ``low_pass_step`` rad apart; None: none) over the boxcar's gain (None: none)."""
    gain = np.ones(per_sample.size)
    if low_pass_step is not None:
        order = per_sample * 2 * math.pi / low_pass_step
        gain = 0.5 + 0.5 * np.cos(math.pi * np.clip(order / pass_order - 1.0, 0.0, 1.0))
    if boxcar is not None:
        cycles, loop_rate_hz = boxcar
        gain = gain * undone(boxcar_gain(per_sample * loop_rate_hz / cycles, cycles, loop_rate_hz), per_sample)
    return gain


def stream_boxcar(waveform: Waveform) -> tuple[int, float] | None:
    """(cycles per sample, loop rate [Hz]) where the recording's ``stream`` metadata says each
    sample is the mean of more than one control cycle; else None."""
    stream = waveform.metadata.get("stream") or {}
    cycles, loop = int(stream.get("cycles_per_sample") or 1), stream.get("loop_rate_hz")
    return (cycles, float(loop)) if stream.get("boxcar") and cycles > 1 and loop else None


def _velocity(waveform: Waveform) -> np.ndarray | None:
    """Velocity [rad/s] per sample: recorded, or the measured angle differentiated per segment."""
    if waveform.velocity_rad_s is not None:
        return waveform.velocity_rad_s.astype(float)
    if waveform.time_s is None:
        return None
    velocity = np.zeros(len(waveform))
    for seg in segments(waveform):
        if seg.stop - seg.start >= 2:
            velocity[seg] = np.gradient(np.unwrap(waveform.angle_rad[seg]), waveform.time_s[seg])
    return velocity




def thin(angle, direction, *values):
    """Average each direction of many points into ``SWEEP_BINS`` angle bins (empty bins dropped):
    (angle, direction, *values), each of ``values`` a per-point array (one with a nan anywhere
    gives nan bins)."""
    out: tuple[list, ...] = tuple([] for _ in range(2 + len(values)))
    for d in (1, -1):
        mask = direction == d
        if not mask.any():
            continue
        a, columns = angle[mask], [v[mask] for v in values]
        if a.size <= _THIN_ABOVE:
            parts = (a, np.full(a.size, d), *columns)
        else:
            index, count = _bins(a)
            binned = _bin_means(index, count, a)
            parts = (binned, np.full(binned.size, d), *(_bin_means(index, count, v) for v in columns))
        for store, part in zip(out, parts):
            store.append(part)
    return tuple(np.concatenate(store) for store in out)


def pass_half_difference(angle, direction, effort):
    """Per point as :func:`thin` gives them: half the difference of the mean ``effort`` over the
    first and over the second half of each direction's travel, in the point's bin [unit of
    ``effort``]. A sweep of two or more revolutions measures each angle in both halves, and what
    repeats every revolution (the cogging, its corrections' errors) cancels: what is left is the
    noise of their mean at that angle, whose spectrum is the mean's noise order by order, under
    the signal too (:func:`.broadband.fit_broadband_halves`). nan where a bin lacks one half, and
    for a direction :func:`thin` keeps as it is (too few points to bin).

    It reads a little high where a sweep's noise sits mostly at the highest orders: the halves'
    counts in a bin differ as the samples fall, and that modulation carries some of it down into
    the band, more than it does into the mean of all points (cm12n14p's forward sweeps: 1.1-1.9x
    the mean's noise at orders 64-511; weighting each sample as the mean does leaves content that
    repeats at the highest orders undone, 5-20x on joint24n22p)."""
    out = []
    for d in (1, -1):
        mask = direction == d
        if not mask.any():
            continue
        a, values = angle[mask], effort[mask]
        if a.size <= _THIN_ABOVE:
            out.append(np.full(a.size, np.nan))
            continue
        travel = np.concatenate(([0.0], np.cumsum(np.abs(wrap_angle(np.diff(a) + math.pi) - math.pi))))
        first = travel < travel[-1] / 2.0
        index, count = _bins(a)
        means = []
        for half in (first, ~first):
            n = np.bincount(index[half], minlength=SWEEP_BINS)
            total = np.bincount(index[half], weights=values[half], minlength=SWEEP_BINS)
            means.append(np.where(n > 0, total / np.maximum(n, 1), np.nan))
        out.append(((means[0] - means[1]) / 2.0)[count > 0])
    return np.concatenate(out) if out else np.zeros(0)


def _bins(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each angle's bin of ``SWEEP_BINS`` per revolution, and the points in each bin."""
    index = np.minimum((a / (2 * math.pi) * SWEEP_BINS).astype(np.int64), SWEEP_BINS - 1)
    return index, np.bincount(index, minlength=SWEEP_BINS)


def _bin_means(index: np.ndarray, count: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Mean of ``values`` in each non-empty bin of ``index`` (``count`` per bin; all nan if any
    value is)."""
    full = count > 0
    if np.isnan(values).any():
        return np.full(int(full.sum()), np.nan)
    return np.bincount(index, weights=values, minlength=SWEEP_BINS)[full] / count[full]
