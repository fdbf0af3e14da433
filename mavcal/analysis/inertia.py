"""The inertial term of a sweep's effort, ``J * dω/dt``, from the measured angle.

The acceleration is the measured angle's second derivative, which needs a filter: too short a
window lets encoder noise in (it grows as frequency squared), too long a one misses part of the
inertial term at high orders. The two directions choose the window (:func:`corrected_inertia`)
and, where they measure it well enough, the scale on the profile's J / Kt (:func:`inertia_scale`).
:mod:`.sweep` subtracts the result.

Pure functions on arrays; no I/O.
"""

from __future__ import annotations

import math

import numpy as np

from ..angles import wrap_angle
from ..waveform import Waveform
from .spectrum import noise_floor, zero_phase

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
# sample times whose spacing varies by at most this share of its median are evenly spaced (a
# device's clock; the host's are not): the filter is then a convolution (:func:`local_derivative`)
EVEN_TIMES = 1e-3
BLOCK_ELEMENTS = 1 << 21  # samples x window x coefficients the uneven filter solves at once
ACCEL_WINDOWS = (0.125, 0.177, 0.25, 0.354, 0.5, 0.707)  # steps of sqrt(2)
DEFAULT_ACCEL_WINDOW = 0.25  # with one direction only (nothing to compare)
# Orders whose directions' difference of the inertial term is at least this share of its largest
# measure the inertial term's scale (:func:`inertia_scale`); below it their noise biases the estimate
INERTIA_SCALE_ORDERS = 0.1
MIN_SCALE_ORDERS = 3
SCALE_CONSISTENCY = 0.01  # p-value below which those orders disagree on one scale
SCALE_PRECISION = 3.0  # the scale's measurement must be this many times more precise than the profile's tolerance


def segments(waveform: Waveform) -> list[slice]:
    """Runs of samples in one direction without a time gap (differentiation stays inside)."""
    n = len(waveform)
    breaks = np.flatnonzero(np.diff(waveform.direction) != 0) + 1
    if waveform.time_s is not None and n > 2:
        dt = np.diff(waveform.time_s)
        typical = float(np.median(dt))
        breaks = np.union1d(breaks, np.flatnonzero((dt > 10 * typical) | (dt <= 0)) + 1)
    edges = [0, *breaks.tolist(), n]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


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
    for seg in segments(waveform):
        ts = t[seg]
        if ts.size < ACCEL_POLYORDER + 4:
            continue
        dt = float(np.median(np.diff(ts)))
        angle = np.unwrap(waveform.angle_rad[seg])
        span = abs(angle[-1] - angle[0])
        speed = max(span / max(ts[-1] - ts[0], 1e-12), 1e-9)
        period_s = 2 * math.pi / (speed * max(1, max_order))
        asked = int(period_s * window / dt) | 1
        size = min(max(asked, ACCEL_POLYORDER + 2 | 1), ts.size - (1 - ts.size % 2))
        if size > asked:  # too sparse for the window asked: the fit smooths the angle only
            angle_out[seg] = local_derivative(ts, angle, size, ACCEL_POLYORDER, (0,))[0]
            accel_out[seg] = spectral_acceleration(ts, angle)
        else:
            angle_out[seg], accel_out[seg] = local_derivative(ts, angle, size, ACCEL_POLYORDER, (0, 2))
        context = int(max(0.0, span - 2 * math.pi) / 2 / (speed * dt))  # samples past each end of the revolution
        edge = min(size // 2, context, (ts.size - 1) // 2)
        if edge > 0:
            drop[seg.start : seg.start + edge] = True
            drop[seg.stop - edge : seg.stop] = True
    return angle_out, accel_out, drop


def local_derivative(time_s: np.ndarray, values: np.ndarray, size: int, polyorder: int,
                     derivs: tuple[int, ...]) -> np.ndarray:
    """Each of the ``derivs``-th derivatives [per s^deriv] (one row each), at each sample's own
    time, of the least-squares polynomial of ``polyorder`` over the ``size`` (odd) samples around
    it (within half a window of either end, the first or last ``size``). Evenly spaced times (a
    device's clock): Savitzky-Golay's convolution, :func:`savgol_derivative`. Otherwise each window
    is solved on its own times: the samples of a device the host timestamps are not evenly spaced
    (ODrive over CAN at 690 samples/s: the spread of their spacing 2.7x its median), and read as if
    they were, the acceleration missed 1 % of a gbm2804's order 84 and doubled the model error
    (1.85 % against 0.91 %)."""
    if evenly_spaced(time_s):
        step = float(np.median(np.diff(time_s)))
        return np.array([savgol_derivative(values, size, polyorder, d, step) for d in derivs])
    n, half = values.size, size // 2
    powers = np.arange(polyorder + 1)
    factor = np.array([math.factorial(d) for d in derivs], dtype=float)
    out = np.empty((len(derivs), n))
    block = max(1, BLOCK_ELEMENTS // (size * powers.size))
    for lo in range(0, n, block):
        centre = np.arange(lo, min(n, lo + block))
        window = np.clip(centre - half, 0, n - size)[:, None] + np.arange(size)
        scale = (time_s[window[:, -1]] - time_s[window[:, 0]]) / 2.0  # > 0: a segment's times increase
        design = ((time_s[window] - time_s[centre][:, None]) / scale[:, None])[:, :, None] ** powers
        across = design.transpose(0, 2, 1)
        coefficients = np.linalg.solve(across @ design, across @ values[window][:, :, None])[:, :, 0]
        out[:, centre] = (coefficients[:, list(derivs)] * factor / scale[:, None] ** np.array(derivs)).T
    return out


def evenly_spaced(time_s: np.ndarray) -> bool:
    """Whether sample times are a device's clock: their spacing varies by at most EVEN_TIMES of its median."""
    dt = np.diff(time_s)
    return bool(np.ptp(dt) <= EVEN_TIMES * float(np.median(dt)))


def spectral_acceleration(time_s: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Second derivative [rad/s^2] of the angles at ``time_s``, exact for what lies below half
    the sample rate: for samples too sparse for the window asked for, where the shortest quintic
    fit (7 samples) is longer (a link-limited stream, 88 samples/s at 0.54 rad/s: 4 a period of
    order 252). That fit finds 64 % of the acceleration at a quarter cycle per sample and none
    from 0.4, where the velocity loop's own response can sit (gbm2804: about 51 Hz, 0.40 cycles
    per sample at 127 samples/s): uncancelled there, the effort's share of it stays in the
    corrected effort and the fit takes it for cogging (the unit 1 sweep at 8 kHz, averaged 63
    samples by 63: 2.20 % model error, 0.63 % with this; at 8 kHz 0.36 %). Samples a host
    timestamps (ODrive over CAN at 122 polls/s) are first put on an even grid at their median
    spacing by a cubic spline, and the result read back at their own times (gbm2804 units 0-2:
    2.63/5.25/2.32 % -> 2.93/2.90/1.49 %; unit 0 lost sideband 170 from its selection)."""
    dt = float(np.median(np.diff(time_s)))
    if evenly_spaced(time_s):
        return _even_acceleration(angle_rad, dt)
    from scipy.interpolate import CubicSpline  # only here: its import costs every fit otherwise

    grid = time_s[0] + dt * np.arange(int(round((time_s[-1] - time_s[0]) / dt)) + 1)
    accel = _even_acceleration(CubicSpline(time_s, angle_rad)(np.minimum(grid, time_s[-1])), dt)
    return CubicSpline(grid, accel)(time_s)


def _even_acceleration(angle_rad: np.ndarray, dt: float) -> np.ndarray:
    """:func:`spectral_acceleration` of angles ``dt`` s apart: the quadratic trend out, the rest
    extended past each end by its odd mirror image (value and slope run on), differentiated by FFT."""
    k = np.arange(angle_rad.size, dtype=float)
    trend = np.polyfit(k, angle_rad, 2)
    ripple = angle_rad - np.polyval(trend, k)
    curvature = zero_phase(ripple, lambda per_sample: -((2 * math.pi * per_sample) ** 2), 64, odd=True)
    return (curvature + 2.0 * trend[0]) / dt**2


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
    # d^deriv t^n = n! / (n - deriv)! t^(n - deriv)
    falling = np.array([math.perm(int(n), deriv) for n in powers], dtype=float)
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
