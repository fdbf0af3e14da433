"""Velocity-sweep preprocessing: remove the inertial and drag terms, then thin long sweeps.

During a sweep the controller's effort is not only cogging and friction: it also accelerates
the rotor through the cogging-induced speed ripple (``J * dω/dt``) and overcomes viscous
drag (``b * ω``). Both are subtracted per sample, before the direction average, when the
motor's inertia, viscous coefficient and torque constant are known (from the profile). The
acceleration is the measured angle's second derivative, which needs a filter: too short a
window lets encoder noise in (it grows as frequency squared), too long a one misses part of
the inertial term at high orders; the data choose it (:func:`corrected_inertia`). Long
sweeps are then averaged into narrow angle bins (2π/16384 wide: order 500 loses 0.2 % of
its amplitude), so the analysis works on a bounded number of points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..angles import wrap_angle
from ..profiles import Profile
from ..waveform import Waveform
from .spectrum import noise_floor

SWEEP_BINS = 16384  # bins per revolution when a long sweep is thinned
_THIN_ABOVE = SWEEP_BINS  # samples per direction beyond which a sweep is thinned
BOXCAR_NOTE_ABOVE = 0.001  # boxcar attenuation of the highest order worth a note (0.1 %)
# The acceleration filter: a quintic Savitzky-Golay second derivative of the measured angle,
# within 0.7 % of the true one up to frequencies whose period is twice the window (a cubic
# one is 4 % low at four times the window and 10 % low at 2.7: at the old fixed window of a
# quarter period of max_order, gbm2804 unit 1's model was 0.4 rad off in phase at order 252,
# 3 % model error). The window, in periods of max_order at the sweep speed, is one of these:
# the one whose corrected forward and backward maps agree best. The part of the inertial term
# a long window misses in phase is the same in both directions and does not show there, so the
# longest window still passes max_order within 3 % (one period of max_order: 10 % low at it,
# which left a 1 % error at 2 x 264 on joint24n22p, an order the motor does not have).
ACCEL_POLYORDER = 5
ACCEL_WINDOWS = (0.125, 0.177, 0.25, 0.354, 0.5, 0.707)  # steps of sqrt(2)
DEFAULT_ACCEL_WINDOW = 0.25  # with one direction only (nothing to compare)
# Orders whose directions' difference of the inertial term is at least this share of its largest
# measure the inertial term's scale (:func:`inertia_scale`); below it their noise biases the estimate
INERTIA_SCALE_ORDERS = 0.1
MIN_SCALE_ORDERS = 3
SCALE_CONSISTENCY = 0.01  # p-value below which those orders disagree on one scale
SCALE_PRECISION = 3.0  # the scale's measurement must be this many times more precise than the profile's tolerance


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


def correct_sweep(waveform: Waveform, motor: MotorConstants, max_order: int,
                  accel_window: float | None = None, scale: tuple[float, float] | None = None) -> SweepPoints:
    """Subtract ``J*α`` and ``b*ω`` from a sweep's effort, place it at the fitted angle
    (:func:`fitted_motion`) and thin it to angle bins. ``accel_window`` [periods of
    ``max_order``]: the acceleration filter's window; None: chosen (:func:`corrected_inertia`).
    ``scale``: the factor on the inertial term and its 1 sigma; None: measured where both
    directions were swept (:func:`inertia_scale`)."""
    notes: list[str] = []
    stream = waveform.metadata.get("stream") or {}
    if stream.get("boxcar") and stream.get("cycles_per_sample", 1) > 1 and waveform.velocity_rad_s is not None:
        loss = 1.0 - float(boxcar_gain(max_order, float(np.median(np.abs(waveform.velocity_rad_s))),
                                       stream["cycles_per_sample"], stream["loop_rate_hz"]))
        if loss > BOXCAR_NOTE_ABOVE:
            notes.append(f"{waveform.source}: samples are means of {stream['cycles_per_sample']} control cycles; at "
                         f"the sweep speed that attenuates order {max_order} by {100 * loss:.2g} % at most (not corrected)")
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
    # a current command runs ahead of the torque it makes by the loop's delay (other efforts: not known),
    # at the sweep's mean speed (the share of its ripple is left out: the directions would not cancel it)
    delay = motor.current_delay_s if waveform.effort_unit == "A" else None
    speed = float(np.mean(np.abs(velocity))) if velocity is not None and delay else 0.0
    lag = waveform.direction * speed * (delay or 0.0)
    angle, direction, effort, temperature, stderr, lag = thin(wrap_angle(angle[keep]), waveform.direction[keep],
                                                              corrected[keep], temperature[keep], stderr[keep],
                                                              lag[keep])
    return SweepPoints(angle, direction, effort, temperature, notes, stderr, inertial_rms, viscous, window, factor,
                       lag)


def boxcar_gain(order: float | np.ndarray, speed_rad_s: float, cycles: int, loop_rate_hz: float) -> np.ndarray:
    """Amplitude gain of a boxcar mean over ``cycles`` control cycles at harmonic ``order`` of
    a sweep at ``speed_rad_s``: order n is a sine of n*speed rad/s, and the mean over a window
    T = cycles/loop_rate passes it with gain sinc(n*speed*T/2) (no phase shift: the window is
    centred on the sample's time)."""
    half_phase = np.asarray(order, dtype=float) * speed_rad_s * cycles / loop_rate_hz / 2.0
    return np.sinc(half_phase / np.pi)


def _segments(waveform: Waveform) -> list[slice]:
    """Runs of samples in one direction without a time gap (differentiation stays inside)."""
    n = len(waveform)
    breaks = np.flatnonzero(np.diff(waveform.direction) != 0) + 1
    if waveform.time_s is not None and n > 2:
        dt = np.diff(waveform.time_s)
        typical = float(np.median(dt))
        breaks = np.union1d(breaks, np.flatnonzero((dt > 10 * typical) | (dt <= 0)) + 1)
    edges = [0, *breaks.tolist(), n]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _velocity(waveform: Waveform) -> np.ndarray | None:
    """Velocity [rad/s] per sample: recorded, or the measured angle differentiated per segment."""
    if waveform.velocity_rad_s is not None:
        return waveform.velocity_rad_s.astype(float)
    if waveform.time_s is None:
        return None
    velocity = np.zeros(len(waveform))
    for seg in _segments(waveform):
        if seg.stop - seg.start >= 2:
            velocity[seg] = np.gradient(np.unwrap(waveform.angle_rad[seg]), waveform.time_s[seg])
    return velocity


def fitted_motion(waveform: Waveform, max_order: int, window: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angle [rad, unwrapped per segment] and acceleration [rad/s^2] per sample: the value and
    the second derivative of the quintic Savitzky-Golay polynomial fitted to the *measured
    angle* over ``window`` periods of ``max_order`` at the segment's speed; and the samples to
    drop, where that polynomial reaches past a segment's end while the collection recorded
    context beyond its revolution (mavcal.collect.sweep; older recordings hold none, and keep them).

    Not the derivative of the recorded velocity: that is the device's estimate (a PLL or filter)
    and lags the rotor at cogging frequencies, which leaves a share of the inertial term in the
    effort (on joint24n22p at 0.5 rad/s: 9 % model error from the velocity, 2 % from the angle).
    Near an end the polynomial is extrapolated: its acceleration there was up to 13 times the
    inertial term's RMS on joint24n22p, one bin whose error spread over every order.

    The effort is then placed at the fitted angle, not at the raw reading: the controller reacts
    at once to each reading's noise, and the rotor dwells longer where the cogging slows it, so
    the samples that land in an angle bin through noise carry a reaction that follows the speed
    ripple, in both directions alike (joint24n22p: order 264 was 2.5 % low). The fitted angle
    holds 1/window-length of that noise.
    """
    t = waveform.time_s
    angle_out = np.asarray(waveform.angle_rad, dtype=float).copy()
    accel_out = np.zeros(len(waveform))
    drop = np.zeros(len(waveform), dtype=bool)
    for seg in _segments(waveform):
        ts = t[seg]
        if ts.size < ACCEL_POLYORDER + 4:
            continue
        dt = float(np.median(np.diff(ts)))
        angle = np.unwrap(waveform.angle_rad[seg])
        span = abs(angle[-1] - angle[0])
        speed = max(span / max(ts[-1] - ts[0], 1e-12), 1e-9)
        period_s = 2 * math.pi / (speed * max(1, max_order))
        size = int(period_s * window / dt) | 1
        size = min(max(size, ACCEL_POLYORDER + 2 | 1), ts.size - (1 - ts.size % 2))
        angle_out[seg] = savgol_derivative(angle, size, ACCEL_POLYORDER, 0, dt)
        accel_out[seg] = savgol_derivative(angle, size, ACCEL_POLYORDER, 2, dt)
        context = int(max(0.0, span - 2 * math.pi) / 2 / (speed * dt))  # samples past each end of the revolution
        edge = min(size // 2, context, (ts.size - 1) // 2)
        if edge > 0:
            drop[seg.start : seg.start + edge] = True
            drop[seg.stop - edge : seg.stop] = True
    return angle_out, accel_out, drop


def savgol_derivative(values: np.ndarray, size: int, polyorder: int, deriv: int, dt: float) -> np.ndarray:
    """Savitzky-Golay ``deriv``-th derivative of evenly spaced ``values`` (spacing ``dt``; per
    dt^deriv): the least-squares polynomial of ``polyorder`` over ``size`` (odd) points around
    each, and, within half a window of either end, the one fitted to the first or last ``size``
    points (as scipy's ``savgol_filter(..., deriv=deriv, mode="interp")``; numpy alone, since
    importing ``scipy.signal`` costs half a second of every calibration)."""
    half = size // 2
    t = np.arange(-half, half + 1, dtype=float)
    fit = np.linalg.pinv(t[:, None] ** np.arange(polyorder + 1))  # polynomial coefficients from a window
    powers = np.arange(deriv, polyorder + 1)
    falling = np.array([math.perm(int(n), deriv) for n in powers], dtype=float)  # d^deriv t^n = n!/(n-deriv)! t^(n-deriv)
    out = np.convolve(values, falling[0] * fit[deriv][::-1], mode="same")

    def at(x: np.ndarray) -> np.ndarray:  # rows: the derivative at ``x`` of a window's polynomial
        return (falling * x[:, None] ** (powers - deriv)) @ fit[deriv:]

    out[:half] = at(t[:half]) @ values[:size]
    out[values.size - half:] = at(t[half + 1:]) @ values[values.size - size:]
    return out / dt**deriv


def corrected_inertia(waveform: Waveform, effort: np.ndarray, effort_per_accel: float, max_order: int,
                      windows: tuple[float, ...] = ACCEL_WINDOWS) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """The fitted angle [rad] and the inertial effort [effort unit] per sample:
    ``effort_per_accel`` (the inertia in effort per rad/s^2) times the acceleration of
    :func:`fitted_motion` over the window (of ``windows``) after whose removal the forward
    and backward maps differ least: the sum over orders 1..2 x ``max_order`` of the squared
    difference of their Fourier coefficients (cell means of each direction, by FFT: the
    comparison needs no exact amplitudes). Returns (window, angle, inertial effort, samples to
    drop: :func:`fitted_motion`).

    Both sides of the trade-off show in that difference: the inertial term a long window misses
    has opposite phase in the two directions, and the encoder noise a short one lets in is
    independent in them; cogging, drag and dead-time ripple are common to both or constant.
    One window given is taken as it is; with one direction only (nothing to compare) the
    window is DEFAULT_ACCEL_WINDOW.
    """
    forward, backward = waveform.direction > 0, waveform.direction < 0
    if len(windows) == 1 or not forward.any() or not backward.any():
        window = windows[0] if len(windows) == 1 else DEFAULT_ACCEL_WINDOW
        angle, accel, drop = fitted_motion(waveform, max_order, window)
        return window, angle, effort_per_accel * accel, drop
    orders = 2 * max_order
    best = (math.inf, DEFAULT_ACCEL_WINDOW, waveform.angle_rad, np.zeros(len(effort)), np.zeros(len(effort), bool))
    for window in windows:
        angle, accel, drop = fitted_motion(waveform, max_order, window)
        inertial = effort_per_accel * accel
        corrected = effort - inertial
        disagreement = float(np.sum(np.abs(_direction_difference(angle, (forward & ~drop, backward & ~drop),
                                                                 orders, corrected)[0][1:]) ** 2))
        if disagreement < best[0]:
            best = (disagreement, window, angle, inertial, drop)
    return best[1:]


def inertia_scale(waveform: Waveform, effort: np.ndarray, inertial: np.ndarray, angle: np.ndarray,
                  drop: np.ndarray, max_order: int, tolerance: float) -> tuple[float, float]:
    """The factor s on the inertial effort the profile's J / Kt gives, and its 1 sigma: the
    profile's (1 +- ``tolerance``), or that combined with what the two directions measure.

    A unit whose J / Kt is off leaves (s - 1) x the inertial term in the effort. The speed
    ripple's part out of phase with the cogging has opposite signs in the two directions, so at
    the orders where the inertial term's directions differ most (INERTIA_SCALE_ORDERS of the
    largest difference) the effort's difference is s times it plus noise: s by least squares
    weighted by the difference's noise there (its running floor over the other orders). Used only
    where those orders agree on one s within their noise (chi-square, p >= SCALE_CONSISTENCY) and
    measure it at least SCALE_PRECISION times more precisely than the profile states it: other
    ripple that differs between directions at the same orders (dead time at 12 x the pole pairs,
    gbm2804's LCM order) fails the first; weak estimates carry the filter's own errors (arm5208:
    standard errors 0.013-0.020 and 1.2-2.7 of them below the unit's Kt ratio; cm12n14p 0.03-0.04
    and 3-6 above). joint24n22p sweeps at 0.5 rad/s, units 0-14: s within 0.0002-0.013 (0.1-3.3
    standard errors of 0.003-0.004) of the unit's Kt ratio, which is up to 9.9 % off the profile's."""
    forward, backward = waveform.direction > 0, waveform.direction < 0
    if not forward.any() or not backward.any() or tolerance <= 0:
        return 1.0, tolerance
    measured, removed = _direction_difference(angle, (forward & ~drop, backward & ~drop), 2 * max_order,
                                              effort, inertial)
    measured[0] = removed[0] = 0.0
    strong = np.abs(removed) >= INERTIA_SCALE_ORDERS * np.abs(removed).max()
    strong[0] = False
    if strong.sum() < MIN_SCALE_ORDERS:
        return 1.0, tolerance
    noise = 2.0 * noise_floor(np.abs(measured), exclude=frozenset(np.flatnonzero(strong).tolist()))[strong] ** 2
    x, y = removed[strong], measured[strong]
    information = 2.0 * float(np.sum(np.abs(x) ** 2 / noise))  # of s: 1 / variance
    s = 2.0 * float(np.sum(np.real(np.conj(x) * y) / noise)) / information
    chi2 = 2.0 * float(np.sum(np.abs(y - s * x) ** 2 / noise))
    if chi2_survival(chi2, 2 * x.size - 1) < SCALE_CONSISTENCY or information < (SCALE_PRECISION / tolerance) ** 2:
        return 1.0, tolerance
    precision = 1.0 / tolerance**2 + information
    return (1.0 / tolerance**2 + s * information) / precision, math.sqrt(1.0 / precision)


def chi2_survival(value: float, dof: int) -> float:
    """P(chi-square with ``dof`` degrees of freedom > ``value``), by Wilson and Hilferty's cube-root
    normal approximation (within 0.01 of the exact tail from 3 degrees of freedom on)."""
    k = float(max(dof, 1))
    z = ((max(value, 0.0) / k) ** (1.0 / 3.0) - (1.0 - 2.0 / (9.0 * k))) / math.sqrt(2.0 / (9.0 * k))
    return 0.5 * math.erfc(z / math.sqrt(2.0))


def _direction_difference(angle: np.ndarray, masks: tuple[np.ndarray, np.ndarray], orders: int,
                          *values: np.ndarray) -> list[np.ndarray]:
    """For each of ``values``: the Fourier coefficients 0..``orders`` of its forward cell means
    (``masks[0]``) minus those of its backward ones, on the cells :func:`_common_cells` gives
    (FFT scaling: only compared with each other)."""
    cells = _common_cells(wrap_angle(angle), masks, orders)
    spectra = [[np.fft.rfft(_cell_means(cells, mask, v))[: orders + 1] for mask in masks] for v in values]
    return [forward - backward for forward, backward in spectra]


def _common_cells(angle: np.ndarray, masks: tuple[np.ndarray, ...], orders: int) -> tuple[np.ndarray, int]:
    """Uniform angle cells for comparing the directions' maps by FFT up to ``orders``: 8 per
    period of the highest order, or fewer (down to 2.5) until every direction fills every cell
    (a coarse encoder leaves fine cells empty). Returns (cell index per sample, cell count)."""
    size = 1 << math.ceil(math.log2(8 * orders))
    while True:
        index = np.minimum((angle / (2 * math.pi) * size).astype(np.int64), size - 1)
        full = all(np.bincount(index[m], minlength=size).min() > 0 for m in masks)
        if full or size // 2 <= 2.5 * orders:
            return index, size
        size //= 2


def _cell_means(cells: tuple[np.ndarray, int], mask: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Mean of ``values`` per cell over the samples in ``mask`` (empty cells: the overall mean)."""
    index, size = cells
    count = np.bincount(index[mask], minlength=size)
    total = np.bincount(index[mask], weights=values[mask], minlength=size)
    return np.where(count > 0, total / np.maximum(count, 1), values[mask].mean())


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
            index = np.minimum((a / (2 * math.pi) * SWEEP_BINS).astype(np.int64), SWEEP_BINS - 1)
            count = np.bincount(index, minlength=SWEEP_BINS)
            binned = _bin_means(index, count, a)
            parts = (binned, np.full(binned.size, d), *(_bin_means(index, count, v) for v in columns))
        for store, part in zip(out, parts):
            store.append(part)
    return tuple(np.concatenate(store) for store in out)


def _bin_means(index: np.ndarray, count: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Mean of ``values`` in each non-empty bin of ``index`` (``count`` per bin; all nan if any
    value is)."""
    full = count > 0
    if np.isnan(values).any():
        return np.full(int(full.sum()), np.nan)
    return np.bincount(index, weights=values, minlength=SWEEP_BINS)[full] / count[full]
