"""Harmonic amplitude spectra of effort vs angle, the noise floor, and what sampling resolves.

The spectrum is how order selection sees the data: an exact FFT where the angles lie on a
uniform grid or are many enough to bin, otherwise a per-order least-squares projection on the
actual angles (a Lomb-Scargle periodogram in angle). The noise floor is read off the residual spectrum itself: for white
noise the amplitude found at an order with no signal is Rayleigh distributed, so a local
median of the spectrum estimates its scale without knowing the noise in advance.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..angles import wrap_angle

_GRID_TOLERANCE = 0.02  # fraction of the grid spacing a point may sit off a uniform grid
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))  # median / scale of a Rayleigh distribution
_MIN_WINDOW = 40  # usable orders the running median of the noise floor spans at least
# points x orders up to which the spectrum projects on the actual angles (exact): bin means alias
# the noise above half the bin count into the band, and a sweep's noise rises with order (blue),
# so binning overstates the floor the joint fit's coefficients actually have (drone1306: 1.6x)
EXACT_POINT_ORDERS = 5e7
RESOLVED_PER_SAMPLE = 0.25  # cycles per sample a sweep's sampling resolves (:func:`undone`)
# holes (gaps over 8 typical spacings) a revolution may have; more are the spacing of clustered angles
MAX_HOLES = 8


@dataclass(frozen=True)
class Sampling:
    """How a set of angles covers one revolution."""

    n_distinct: int  # distinct angles
    uniform_points: int | None  # N if the angles lie on a uniform N-point grid, else None
    spacing_rad: float  # typical spacing that limits resolution (95th percentile of gaps)
    resolvable_order: int  # highest order this sampling can resolve (order < pi / spacing)
    coverage: float  # fraction of the revolution not inside a hole
    holes_rad: tuple[tuple[float, float], ...]  # (start, end) of each gap much wider than the spacing


def sampling(angle_rad: np.ndarray) -> Sampling:
    """Describe how ``angle_rad`` (any turns) samples a revolution."""
    wrapped = wrap_angle(angle_rad)
    wrapped = np.where(wrapped > 2 * math.pi - 5e-13, wrapped - 2 * math.pi, wrapped)  # a full turn is 0
    theta = np.unique(np.round(wrapped, 12))
    n = theta.size
    if n < 2:
        return Sampling(n, None, 2 * math.pi, 0, 0.0, ())
    gaps = np.diff(np.concatenate([theta, [theta[0] + 2 * math.pi]]))
    grid = _uniform_grid_size(theta)
    if grid is not None:
        return Sampling(n, grid, 2 * math.pi / grid, math.ceil(grid / 2) - 1, 1.0, ())
    typical = float(np.percentile(gaps, 75))
    theta, gaps, is_hole = _merged(theta, typical)
    if np.count_nonzero(is_hole) > MAX_HOLES:
        # gaps this many are no stretches the data missed but the spacing of clusters (passes that
        # each sample a little off the last, 3/4 of the gaps inside a cluster): a cluster is one angle
        theta, gaps, is_hole = _merged(theta, float(np.median(gaps[is_hole])))
    holes = tuple((float(theta[i]), float(wrap_angle(theta[i] + gaps[i]))) for i in np.flatnonzero(is_hole))
    spacing = float(np.percentile(gaps[~is_hole], 95)) if np.any(~is_hole) else 2 * math.pi
    resolvable = max(0, math.ceil(math.pi / spacing * (1 - 1e-9)) - 1)
    coverage = 1.0 - float(gaps[is_hole].sum()) / (2 * math.pi)
    return Sampling(n, None, spacing, resolvable, coverage, holes)


def _merged(theta: np.ndarray, typical: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sorted distinct angles ``theta`` with near-duplicates merged, their gaps to the next,
    and which gaps are holes, for the ``typical`` spacing [rad]. Near-duplicates (the forward and
    backward visit of one commanded angle, repeats) add no resolution: an angle closer than a third
    of the typical spacing to the last one kept is that one. Not to its neighbour: a chain of close
    angles would merge into its first however long it runs (a 125 kbit/s sweep, both directions:
    each resolved order 197, the two together 112). A hole is a gap over 8 typical spacings."""
    width = typical / 3.0
    keep = np.ones(theta.size, dtype=bool)
    last, previous = -math.inf, -2
    for i in (np.flatnonzero(np.diff(theta) < width) + 1).tolist():  # an angle further from its neighbour stays
        if i != previous + 1:  # its neighbour stayed
            last = theta[i - 1]
        if theta[i] - last >= width:
            last = theta[i]
        else:
            keep[i] = False
        previous = i
    theta = theta[keep]
    gaps = np.diff(np.concatenate([theta, [theta[0] + 2 * math.pi]]))
    return theta, gaps, gaps > 8.0 * typical


def _uniform_grid_size(theta: np.ndarray) -> int | None:
    """N if the sorted distinct angles ``theta`` are the N points of a uniform grid."""
    n = theta.size
    step = 2 * math.pi / n
    offset = (theta - theta[0]) / step
    return n if np.all(np.abs(offset - np.round(offset)) < _GRID_TOLERANCE) else None


def series(orders, coefficients, angle_rad: np.ndarray) -> np.ndarray:
    """``sum_k Re(c_k exp(i k angle))`` at ``angle_rad``: the waveform of complex coefficients
    ``coefficients`` at ``orders`` (:func:`harmonic_coefficients`' convention) [their unit]."""
    theta = np.asarray(angle_rad, dtype=float)
    out = np.zeros(theta.shape)
    for k, c in zip(orders, coefficients):
        out += np.real(c * np.exp(1j * k * theta))
    return out


def harmonic_coefficients(angle_rad: np.ndarray, values: np.ndarray, max_order: int,
                          weights: np.ndarray | None = None) -> np.ndarray:
    """Complex coefficients ``c_k`` of orders 0..max_order [unit of ``values``] with
    ``values ~ mean + sum_k Re(c_k exp(i k angle))``, i.e. amplitude ``|c_k|`` and phase
    ``arg(c_k)`` of ``|c_k| cos(k angle + arg c_k)``; entry 0 is unused (0).

    Exact FFT of the per-angle means when the angles lie on a uniform grid, or of uniform
    bin means (divided by the bins' sinc attenuation) when there are many more points than
    the orders need; otherwise, order by order, the weighted least-squares projection on
    ``cos``/``sin`` at the actual angles after removing the weighted mean.
    """
    theta = wrap_angle(np.asarray(angle_rad, dtype=float))
    y = np.asarray(values, dtype=float)
    w = np.ones_like(y) if weights is None else np.asarray(weights, dtype=float)
    y = y - np.sum(w * y) / np.sum(w)
    out = np.zeros(max_order + 1, dtype=complex)
    if max_order < 1 or theta.size == 0:
        return out
    cells = 1 << math.ceil(math.log2(8 * max_order))
    if theta.size > cells and theta.size * max_order > EXACT_POINT_ORDERS:
        return _binned_coefficients(theta, y, w, max_order, cells)
    grid = sampling(theta).uniform_points
    if grid is not None and max_order < grid / 2:
        start = float(theta.min())
        index = np.round((theta - start) / (2 * math.pi / grid)).astype(np.int64) % grid
        cell_weight = np.bincount(index, weights=w, minlength=grid)
        if cell_weight.min() > 0:  # a grid with an empty cell is no uniform sampling: project below
            cell_mean = np.bincount(index, weights=w * y, minlength=grid) / cell_weight
            # cell i sits at start + 2*pi*i/grid: rotate each order's phase by k*start
            k = np.arange(1, max_order + 1)
            out[1:] = 2.0 * np.fft.rfft(cell_mean)[1 : max_order + 1] / grid * np.exp(-1j * k * start)
            return out
    # Per order, the weighted LS fit of a*cos + b*sin needs Z_k = sum w*y*e^{ik θ} and the
    # normal matrix, which follows from S_2k = sum w*e^{i2k θ}: a11 = (W + Re S)/2,
    # a22 = (W - Re S)/2, a12 = Im S/2. e^{im θ} is built by repeated multiplication, up to
    # m = 2 max_order; both sums come from one real (2 x N) @ (N x 2) product per m.
    total = float(np.sum(w))
    weights_2 = np.stack([w * y, w])  # rows: w*y (for Z), w (for S)
    step = np.exp(1j * theta)
    e = np.ones_like(step)
    e_real = e.view(np.float64).reshape(-1, 2)  # columns: cos, sin of m θ (a view of e)
    z = np.zeros(max_order + 1, dtype=complex)
    s = np.zeros(2 * max_order + 1, dtype=complex)
    for m in range(1, 2 * max_order + 1):
        e *= step
        sums = weights_2 @ e_real
        s[m] = complex(sums[1, 0], sums[1, 1])
        if m <= max_order:
            z[m] = complex(sums[0, 0], sums[0, 1])
    k = np.arange(1, max_order + 1)
    s2 = s[2 * k]
    a11, a22, a12 = (total + s2.real) / 2, (total - s2.real) / 2, s2.imag / 2
    det = a11 * a22 - a12 * a12
    ok = det > 1e-12 * total * total
    safe = np.where(ok, det, 1.0)
    cc = (a22 * z[k].real - a12 * z[k].imag) / safe
    ss = (a11 * z[k].imag - a12 * z[k].real) / safe
    out[1:] = np.where(ok, cc - 1j * ss, 0.0)  # cc cos + ss sin = Re((cc - i ss) e^{ik θ})
    return out


def amplitude_spectrum(angle_rad: np.ndarray, values: np.ndarray, max_order: int,
                       weights: np.ndarray | None = None) -> np.ndarray:
    """Amplitude [unit of ``values``] of orders 0..max_order (index = order; entry 0 unused):
    the magnitude of :func:`harmonic_coefficients`."""
    return np.abs(harmonic_coefficients(angle_rad, values, max_order, weights))


def _binned_coefficients(theta, y, w, max_order: int, cells: int) -> np.ndarray:
    """Coefficients of many points through uniform angle bins: ``cells`` of them (8 per period of
    ``max_order``), or as many fewer (down to 2.5 per period) as it takes for every bin to hold
    data; then the bin means' exact FFT, divided by the bins' sinc attenuation. Only where even
    that leaves bins empty, the projection on the bin centres."""
    while True:
        index = np.minimum((theta / (2 * math.pi) * cells).astype(np.int64), cells - 1)
        weight = np.bincount(index, weights=w, minlength=cells)
        if weight.min() > 0 or cells // 2 <= 2.5 * max_order:
            break
        cells //= 2
    full = weight > 0
    mean = np.bincount(index, weights=w * y, minlength=cells)[full] / weight[full]
    centres = (np.flatnonzero(full) + 0.5) * 2 * math.pi / cells
    out = harmonic_coefficients(centres, mean, max_order, weight[full])
    out[1:] /= np.sinc(np.arange(1, max_order + 1) / cells)
    return out


def noise_floor(spectrum: np.ndarray, exclude: set[int] | frozenset[int] = frozenset(),
                half_window: int | None = None) -> np.ndarray:
    """Rayleigh scale [effort] of a no-signal harmonic at each order (index = order).

    A running median of the spectrum over nearby orders, leaving out ``exclude`` (orders
    that carry signal), divided by the Rayleigh median factor. The local window follows
    noise that is not white (more at low orders, for instance); it spans at least
    ``_MIN_WINDOW`` usable orders, since a median of few values would often underestimate
    the floor and let noise through as signal.
    """
    max_order = spectrum.size - 1
    floor = np.zeros_like(spectrum)
    if max_order < 1:
        return floor
    half = half_window or floor_half_window(max_order)
    usable = np.array([k not in exclude for k in range(max_order + 1)])
    usable[0] = False
    if not usable.any():
        usable[1:] = True
    orders = np.flatnonzero(usable)
    values = spectrum[orders]
    for k in range(1, max_order + 1):
        lo, hi = np.searchsorted(orders, [k - half, k + half + 1])
        while hi - lo < min(_MIN_WINDOW, orders.size):  # widen toward the side that has orders
            lo, hi = max(0, lo - 1), min(orders.size, hi + 1)
        floor[k] = float(np.median(values[lo:hi])) / _RAYLEIGH_MEDIAN
    return floor


def floor_half_window(max_order: int) -> int:
    """Orders each side of an order whose running median gives its noise floor."""
    return max(24, max_order // 16)


def rayleigh_threshold(false_alarm: float) -> float:
    """Multiple of the Rayleigh scale a no-signal amplitude exceeds with probability ``false_alarm``."""
    return math.sqrt(-2.0 * math.log(false_alarm))


def boxcar_gain(frequency_hz, cycles: int, loop_rate_hz: float) -> np.ndarray:
    """Amplitude gain of the mean of ``cycles`` consecutive control cycles at ``frequency_hz``."""
    x = np.pi * np.asarray(frequency_hz, dtype=float) / loop_rate_hz
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = np.abs(np.sin(cycles * x) / (cycles * np.sin(x)))
    return np.where(x == 0, 1.0, gain)


def undone(gain: np.ndarray, per_sample: np.ndarray) -> np.ndarray:
    """The factor that undoes a sampling filter's ``gain`` (> 0) at ``per_sample`` cycles per
    sample over the band a sweep's samples resolve (to RESOLVED_PER_SAMPLE: four samples a
    period, what a link-limited collection asks for its highest order), fading to none (1) by
    1.5x that with a raised cosine: above the band the samples hold mostly noise, and restored
    it was kept as content (cm12n14p at 88 samples/s: 25 noise orders above 260, model error
    0.55 % -> 0.80 %)."""
    fade = np.clip((np.asarray(per_sample) / RESOLVED_PER_SAMPLE - 1.0) * 2.0, 0.0, 1.0)
    share = 0.5 + 0.5 * np.cos(math.pi * fade)  # of the correction: 1 in the band, 0 from 1.5x
    return np.exp(-share * np.log(gain))


def zero_phase(values: np.ndarray, gain: Callable[[np.ndarray], np.ndarray], pad: int,
               odd: bool = False) -> np.ndarray:
    """Evenly spaced ``values`` through a zero-phase filter whose amplitude gain is
    ``gain(frequency)`` [frequency in cycles per sample, 0..0.5]. The run is mirrored ``pad``
    samples at each end (the filter's impulse response should fit in it), and further at the far
    one up to a power of two (a run's own length may factor badly: 5x slower); ``odd``: the mirror
    image turned over about each end value, so the run's slope goes on too (for derivatives)."""
    x = np.asarray(values, dtype=float)
    pad = min(x.size - 1, pad)
    extra = min((1 << (x.size + 2 * pad - 1).bit_length()) - x.size - 2 * pad, x.size - 1 - pad)
    y = np.pad(x, (pad, pad + extra), mode="reflect", reflect_type="odd" if odd else "even")
    return np.fft.irfft(np.fft.rfft(y) * gain(np.fft.rfftfreq(y.size)), y.size)[pad : pad + x.size]
