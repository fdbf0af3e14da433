"""The broadband stage for maps measured in one direction (an ODrive map): the residual of the
selected orders averaged into uniform angle cells, the taper (:mod:`.broadband`) chosen by
cross-validation over them.

First the held-out errors of neighbouring cells (every 4th cell fitted) tell whether the cells
share their noise. Where they do not (a simulator's hold or sweep, a sparse map), the full grid is
used, scored by its error predicting a repeat at the same angles in the searched band; the noise
under the taper is then taken along the trend of the residual spectrum's floor above it (a power
law, never falling with order: white, or rising as a sweep's noise does).

Where neighbouring cells share their noise (a slow integrator or estimator), a model fitted to a
cell's neighbours predicts it unusually well: the cross-validation then fits one sub-grid (every
``m``-th cell) and predicts the cells in between (``m`` = 4 where a quarter of the cells still
resolve 256 orders, else 2), which weakens that bias. Training on fewer cells also makes each
coefficient noisier, which biases the choice toward short tapers, hence the full grid where the
noise allows it. The noise under the signal band is taken as the level just above the taper (noise
that neighbours share does not fall toward low orders).

Pure functions on arrays; no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..angles import wrap_angle
from .broadband import (
    TAPER_RATIOS,
    TAPER_STARTS,
    Broadband,
    candidate_tapers,
    excluded_orders,
    running_noise,
    taper_weights,
    tapered,
)
from .spectrum import Sampling

MIN_CELLS = 64  # fewer uniform cells give too coarse a view for this stage
WIDE_FOLD_CELLS = 2048  # from this many cells on, train on every 4th cell (else every 2nd)
SHARED_NOISE = 0.25  # held-out errors of neighbouring cells correlating less than this share no noise
TREND_ORDERS = 32  # fewest orders above the taper the noise's trend under it is fitted to
EDGE = 0.9  # a chosen taper ending above this fraction of what the sub-grid resolves wants more orders


@dataclass(frozen=True)
class CellGrid:
    """Weighted means of values in ``size`` uniform angle cells; cell i is centred at
    ``start + 2 pi i / size`` [rad]. ``binned``: cells average a spread of angles (their
    width attenuates order k by sinc(k / size)); otherwise each holds points of one grid angle."""

    mean: np.ndarray
    weight: np.ndarray
    start_rad: float
    binned: bool

    @property
    def size(self) -> int:
        return int(self.mean.size)


def cell_grid(angle_rad: np.ndarray, values: np.ndarray, direction: np.ndarray, sampling: Sampling,
              max_order: int) -> CellGrid | None:
    """Average ``values`` into uniform cells: the data's own grid where the angles lie on one or
    each direction's lie a little off one of 2^k angles, else the most power-of-two bins (at most 8
    per period of ``max_order``) in which every bin has data. Each direction is averaged on its own
    and the cell is the mean of its directions, so what differs between directions cancels as in
    the model. None if no such grid of at least MIN_CELLS exists."""
    theta = wrap_angle(np.asarray(angle_rad, dtype=float))
    if sampling.uniform_points is not None and sampling.uniform_points >= MIN_CELLS:
        n = sampling.uniform_points
        start = float(theta.min())
        index = np.round((theta - start) / (2 * math.pi / n)).astype(np.int64) % n
        if np.bincount(index, minlength=n).min() > 0:
            return _grid(index, values, direction, n, start, binned=False)
    # holds on a commanded grid of 2^k angles, measured a little off it: cells centred on the grid
    # hold one point of each direction (bins with an edge at angle 0 would split them, and half as
    # many cells would be all that every bin fills: cm12n14p's forward holds lost orders 256-511)
    counts = [int(np.sum(direction == d)) for d in np.unique(direction)]
    n = counts[0]
    if len(set(counts)) == 1 and n >= MIN_CELLS and n & (n - 1) == 0:
        index = np.floor(theta / (2 * math.pi) * n + 0.5).astype(np.int64) % n
        if all(np.bincount(index[direction == d], minlength=n).max() == 1 for d in np.unique(direction)):
            return _grid(index, values, direction, n, 0.0, binned=False)
    size = 1 << max(0, int(math.floor(math.log2(max(1, sampling.n_distinct // 2)))))
    size = min(size, 1 << math.ceil(math.log2(max(MIN_CELLS, 8 * max_order))))
    while size >= MIN_CELLS:
        index = np.minimum((theta / (2 * math.pi) * size).astype(np.int64), size - 1)
        if np.bincount(index, minlength=size).min() > 0:
            return _grid(index, values, direction, size, math.pi / size, binned=True)
        size //= 2
    return None


def _grid(index: np.ndarray, values: np.ndarray, direction: np.ndarray, size: int, start: float,
          binned: bool) -> CellGrid:
    means, counts = [], []
    for d in np.unique(direction):
        mask = direction == d
        count = np.bincount(index[mask], minlength=size).astype(float)
        total = np.bincount(index[mask], weights=values[mask], minlength=size)
        means.append(np.where(count > 0, total / np.where(count > 0, count, 1.0), 0.0))
        counts.append(count)
    present = np.array([c > 0 for c in counts], dtype=float)
    mean = np.sum(np.array(means) * present, axis=0) / present.sum(axis=0)
    # the weight of a cell: how many points its direction average rests on (harmonic for two)
    weight = present.sum(axis=0) ** 2 / np.sum(present / np.where(np.array(counts) > 0, np.array(counts), 1.0), axis=0)
    return CellGrid(mean, weight, start, binned)


def fit_broadband(grid: CellGrid, max_order: int, exclude=(), predicted=()) -> Broadband:
    """Choose and fit the broadband part of the model from the residual ``grid`` (the data
    minus the selected orders, offset and friction terms). ``exclude``: orders the model already
    holds (they get no broadband weight); ``predicted``: the orders physics predicts
    (:func:`.broadband.tapered`). Where the cells' noise is their own, the result's
    ``noise_power`` holds the noise under the taper (nan above it) for the selected orders there."""
    r = grid.mean - np.average(grid.mean, weights=grid.weight)
    excluded = excluded_orders(grid.size // 2, exclude)
    coeff = 2.0 * np.fft.rfft(r) / grid.size
    orders = np.arange(coeff.size)
    free = ~excluded & (orders < grid.size // 2) & (orders <= max_order)
    cell_w = grid.weight / grid.weight.sum()
    # are the cells' noises their own? ask the held-out errors of neighbouring cells (every 4th cell fitted)
    tapers = candidate_tapers(min(max_order, grid.size // 8 - 1))
    probe = _one_standard_error(_cell_errors(r, 4, tapers, excluded), cell_w, tapers)
    shared = _neighbour_correlation(r, 4, tapers[probe], excluded)
    under = None
    if shared < SHARED_NOISE:
        # each cell's noise its own: the full grid's error predicting a repeat at the same angles
        m, tapers = 1, candidate_tapers(min(max_order, grid.size // 2 - 1))
        errors = _held_out_errors(r, tapers, excluded, band=max_order)
        best = _one_standard_error(errors, cell_w, tapers)
        cv_error, cv_none = (math.sqrt(e) for e in (cell_w @ errors)[[best, 0]])
        floor, _ = running_noise(np.abs(coeff) ** 2, excluded)
        noise, n_band = trend_below(floor, tapers[best][1], excluded)
        under = np.where(orders <= tapers[best][1], noise, np.nan)[: max_order + 1]
    else:
        m, tapers, best, cv_error, cv_none = _cross_validated_taper(r, cell_w, max_order, excluded)
        noise, n_band = _coefficient_noise(coeff, tapers[best][1], excluded)
    # coefficients in the angle frame: cell 0 sits at start_rad, and a cell's width attenuates order k
    frame = np.exp(-1j * orders * grid.start_rad) / (np.sinc(orders / grid.size) if grid.binned else 1.0)
    result = tapered(coeff, frame, noise, n_band, tapers[best], excluded, free, grid.size, m, shared, cv_error,
                     cv_none, predicted)
    return result if under is None else dataclasses.replace(result, noise_power=under)


def _cross_validated_taper(r: np.ndarray, cell_w: np.ndarray, max_order: int, excluded: np.ndarray):
    """The taper chosen by held-out error over cells whose noise neighbours share: (m, candidates,
    chosen index, its held-out RMS error, that of no broadband order)."""
    # fit every m-th cell, predict the ones between
    n = r.size
    m = 4 if n >= WIDE_FOLD_CELLS else 2
    limit = min(max_order, n // (2 * m) - 1)  # highest order one training sub-grid resolves
    tapers = candidate_tapers(limit)
    errors = _cell_errors(r, m, tapers, excluded)
    # next to a training cell (m = 2) the shared noise still flatters long tapers: guard with the
    # one-standard-error rule; scored midway (m = 4) that bias is gone, and the rule's own bias
    # toward short tapers would cost (cm1.npy -> cm.npy: 0.0962 against 0.0953 at the least error)
    best = _one_standard_error(errors, cell_w, tapers) if m < 4 else int(np.argmin(cell_w @ errors))
    # sparse data want more orders than a sub-grid resolves: leave-one-out judges the longer
    # tapers; its bias against them offsets what the shared noise flatters (the repeat's error
    # would flatter twice: every 8th point of cm1.npy -> cm.npy, 0.1129 against 0.1072)
    if tapers[best][1] >= EDGE * limit:
        top = min(max_order, n // 2 - 1)
        wider = [tapers[best]] + [(float(k1), float(k1 * ratio))
                                  for k1 in np.unique(np.geomspace(limit / 3, top, TAPER_STARTS).astype(int))
                                  for ratio in TAPER_RATIOS if limit < k1 * ratio <= top + 1]
        loo = _held_out_errors(r, wider, excluded)
        tapers, errors, best = wider, loo, int(np.argmin(cell_w @ loo))
    mean_error = cell_w @ errors
    return m, tapers, best, math.sqrt(mean_error[best]), math.sqrt(mean_error[0])


def trend_below(floor: np.ndarray, k2: float, excluded: np.ndarray) -> tuple[np.ndarray, int]:
    """``floor`` (noise power per order, read where signal is sparse) with the orders at and below
    ``k2``, where content raises it, taken along its trend above: a power law fitted to the orders
    k2..4 k2 (at least TREND_ORDERS of them), never falling with order; flat at their level where
    fewer than TREND_ORDERS lie above ``k2`` (a taper near the grid's top: a slope fitted to six
    noisy orders put cm12n14p's noise at order 1 a thousand times under its level at 250, and
    the selected orders' standard errors with it). With it, the orders the level rests on."""
    usable = np.flatnonzero(~excluded[: floor.size - 1])
    above = usable[usable > k2]
    band = above[(above <= 4 * k2) | (np.arange(above.size) < TREND_ORDERS)]
    if k2 < 1 or band.size < 2:
        return floor, int(band.size)
    x, y = np.log(band), np.log(np.maximum(floor[band], np.finfo(float).tiny))
    slope = max(0.0, float(np.polyfit(x, y, 1)[0])) if band.size >= TREND_ORDERS else 0.0
    level = float(np.exp(np.mean(y) - slope * np.mean(x)))
    orders = np.arange(floor.size)
    return np.where(orders <= k2, level * np.maximum(orders, 1) ** slope, floor), int(band.size)


def _coefficient_noise(coeff: np.ndarray, k2: float, excluded: np.ndarray) -> tuple[np.ndarray, int]:
    """Noise power E|c_k|^2 of each coefficient, and how many orders its level near ``k2`` rests on.

    Above the taper: a running median of the residual's power over nearby orders (signal there
    is sparse). At and below ``k2``, where signal fills the spectrum, the noise cannot be seen:
    it is taken as the level just above the taper (orders k2..2 k2), assuming, as in measured
    maps, that noise does not fall toward low orders (a slow integrator or estimator makes
    neighbouring points share their noise, which raises it there).
    """
    power = np.abs(coeff) ** 2
    noise, n_window = running_noise(power, excluded)
    if k2 <= 0:
        return noise, n_window
    top = power.size - 1
    usable = ~excluded
    usable[top] = False
    orders = np.flatnonzero(usable)
    band = orders[(orders > k2) & (orders <= min(2 * k2, top))]
    if band.size:
        noise[: int(k2) + 1] = float(np.median(power[band])) / math.log(2.0)
    return noise, int(band.size)


def _one_standard_error(errors: np.ndarray, cell_w: np.ndarray, tapers) -> int:
    """The candidate to use: the shortest taper (smallest k2; no broadband order at all is the
    shortest) whose held-out error is within one standard error of the best one's (the usual
    one-standard-error rule: among models the data cannot tell apart, take the simplest). The
    standard error is that of the cell-by-cell difference to the best."""
    mean_error = cell_w @ errors
    best = int(np.argmin(mean_error))
    difference = errors - errors[:, [best]]
    n_eff = 1.0 / float(np.sum(cell_w**2))
    se = np.sqrt(np.maximum(cell_w @ difference**2 - (cell_w @ difference) ** 2, 0.0) / n_eff)
    close = np.flatnonzero(mean_error <= mean_error[best] + se)
    return int(min(close, key=lambda c: (tapers[c][1], tapers[c][0])))


def _held_out_errors(r: np.ndarray, tapers, excluded: np.ndarray, band: int | None = None) -> np.ndarray:
    """Squared held-out error per cell and candidate taper on the full grid, for this linear,
    circulant smoother (its diagonal's share h0 of the dimensions it works in): leave-one-out,
    residual / (1 - h0), exact; or, with ``band``, the error predicting a repeat measurement at the
    same angles, residual^2 (1 + h0) / (1 - h0) (Akaike's final prediction error: Mallows' Cp with
    the noise read off the residual), in the orders up to ``band``. Both are unbiased where each
    cell's noise is its own, flattering where neighbours share it.

    They differ where a taper holds most of what the grid resolves: leave-one-out then asks a
    near-interpolation to predict a point it never saw, which no table has to do. A 256-point map
    whose content fills every order it resolves (every 16th point of ``cm.npy``): leave-one-out kept
    no broadband order, repeat error 0.177, the raw map 0.126; the repeat's error chooses orders to
    126, 0.122. The band keeps the penalty's noise where the tapers are: over every order the cells
    resolve, a sweep's noise (rising with order, two orders of magnitude higher near the top of 4096
    cells than at the cogging's orders) made each kept order look too costly (cm12n14p forward sweeps:
    orders to 153 of the 311 that carry content, 4.6-5.8x the error of least squares on the true
    orders)."""
    n = r.size
    coeff = np.fft.rfft(r)
    orders = np.arange(coeff.size)
    dims = n
    if band is not None and band < n // 2:
        coeff = np.where(orders <= band, coeff, 0.0)
        r = np.fft.irfft(coeff, n)
        dims = 2 * band + 1
    fitted = excluded.astype(float)  # the offset and the selected orders are fitted too
    errors = np.empty((n, len(tapers)))
    for c, (k1, k2) in enumerate(tapers):
        w = taper_weights(orders, k1, k2) * ~excluded
        smooth = np.fft.irfft(coeff * w, n)
        diagonal = np.maximum(w, fitted)
        h0 = (diagonal[0] + 2.0 * diagonal[1 : (n + 1) // 2].sum() + (diagonal[n // 2] if n % 2 == 0 else 0.0)) / dims
        inflation = (1.0 + h0) / (1.0 - h0) if band is not None else 1.0 / (1.0 - h0) ** 2
        errors[:, c] = (r - smooth) ** 2 * inflation if h0 < 1 else np.inf
    return errors


def _neighbour_correlation(r: np.ndarray, m: int, taper: tuple[float, float], excluded: np.ndarray) -> float:
    """Correlation of the held-out errors of neighbouring cells (both held out, m >= 3) for one
    taper: near 0 when each cell's noise is its own, clearly positive when neighbours share it."""
    n = r.size
    sub = n // m
    orders = np.arange(sub // 2 + 1)
    weight = taper_weights(orders, *taper) * ~excluded[: orders.size]
    first, second = [], []
    for j in range(m):
        coeff = np.fft.rfft(r[j::m]) / sub * np.exp(-2j * np.pi * orders * j / n)
        spectrum = np.zeros(n // 2 + 1, dtype=complex)
        spectrum[: orders.size] = weight * coeff
        error = r - np.fft.irfft(spectrum * n, n)
        first.append(np.roll(error, -(j + 1))[::m])
        second.append(np.roll(error, -(j + 2))[::m])
    a, b = np.concatenate(first), np.concatenate(second)
    return float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else 0.0


def _cell_errors(r: np.ndarray, m: int, tapers, excluded: np.ndarray) -> np.ndarray:
    """Squared held-out error per cell and candidate taper: fit on cells j, j+m, ... (an exact
    FFT on that sub-grid) and score the cells midway between them, m // 2 cells from the nearest
    training cell. Each cell is scored once, by the fold that puts it there. A cell next to a
    training cell shares its noise where neighbours do, and that flatters the long tapers that
    follow the training cells' noise: on an ODrive map scoring every held-out cell chose orders
    to 456 where 306 predicts the repeat run better (cm1.npy -> cm.npy: 0.0966 against 0.0953)."""
    n = r.size
    sub = n // m
    errors = np.zeros((n, len(tapers)))
    orders = np.arange(sub // 2 + 1)
    weights = np.stack([taper_weights(orders, k1, k2) for k1, k2 in tapers]) * ~excluded[: orders.size]
    for j in range(m):
        coeff = np.fft.rfft(r[j::m]) / sub * np.exp(-2j * np.pi * orders * j / n)  # the sub-grid starts at cell j
        spectra = np.zeros((len(tapers), n // 2 + 1), dtype=complex)
        spectra[:, : orders.size] = weights * coeff
        predicted = np.fft.irfft(spectra * n, n)
        held = np.arange(j + m // 2, j + m // 2 + n, m) % n
        errors[held] = ((r[held] - predicted[:, held]) ** 2).T
    return errors
