"""The many small orders a measured motor carries, kept where they predict a repeat run.

Order selection (:mod:`.selection`) keeps the orders whose evidence is strong. Real motors
also carry hundreds of small, repeatable orders (magnet-to-magnet spread, eccentricities,
sidebands), each near the noise. Testing them one by one asks "is this order real?"; the
table needs "which model predicts the next revolution best?". So after selection every
remaining order of the residual is given a weight from a taper: full weight up to order
``k1``, falling linearly to zero at ``k2``, never beyond what the sampling resolves.

Where both directions were measured (holds and sweeps), half the difference of the two
directions' coefficients holds no direction-independent cogging: its spectrum is the noise of
their mean, order by order, even under dense signal. The taper is then the one of least
estimated error against the truth (Stein's unbiased risk estimate: w^2 noise + (1 - w)^2
(|c|^2 - noise) summed over orders), with the one-standard-error rule, and that same sum is the
predicted error. Noise both directions share is not in their difference; no order's noise is
taken lower than the level in the top half of the searched band, where signal is sparse.

With one direction only (an ODrive map), the residual is averaged into uniform angle cells and
the taper chosen by cross-validation: fit one sub-grid (every ``m``-th cell), predict the cells
in between. Neighbouring points of a measured map often share their noise (a slow integrator
or estimator), so a model fitted to a cell's neighbours predicts it unusually well; leaving
out ``m - 1`` cells between training cells weakens that bias (``m`` = 4 where a quarter of the
cells still resolve 256 orders, else 2). Training on fewer cells also makes each coefficient
noisier, which biases the choice toward short tapers; so where the held-out errors of
neighbouring cells show no shared noise, the full grid's leave-one-out is used. The noise under
the signal band is taken as the level just above the taper.

Pure functions on arrays; no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..angles import wrap_angle
from .spectrum import Sampling

MIN_CELLS = 64  # fewer uniform cells give too coarse a view for this stage
WIDE_FOLD_CELLS = 2048  # from this many cells on, train on every 4th cell (else every 2nd)
TAPER_RATIOS = (1.5, 2.0, 3.0)  # k2 / k1 of the candidate tapers
TAPER_STARTS = 32  # candidate k1 values, geometric from 1 to the fold's limit
FINE_TAPER_RATIOS = (1.1, 1.5, 2.0, 3.0)  # the same where the noise spectrum is measured (risk estimate)
FINE_TAPER_STARTS = 96
SHARED_NOISE = 0.25  # held-out errors of neighbouring cells correlating less than this share no noise
EDGE = 0.9  # a chosen taper ending above this fraction of what the sub-grid resolves wants more orders


@dataclass(frozen=True)
class Broadband:
    """Orders added after selection, with their shrunk coefficients and the cross-validation
    that chose them. Efforts are in the data's effort unit."""

    orders: np.ndarray  # int, ascending, weight > 0
    coefficients: np.ndarray  # complex: amplitude * exp(i phase) after the taper weight
    coefficient_stderr: np.ndarray  # standard error of each coefficient's amplitude, after weighting
    taper: tuple[float, float]  # (k1, k2): weight 1 up to order k1, 0 from k2; (0, 0): none kept
    cells: int  # uniform angle cells the residual was averaged into (0: each direction's coefficients)
    folds: int  # m: training sub-grid is every m-th cell; 1: leave-one-out; 0: least estimated risk
    neighbour_noise_correlation: float  # of held-out errors of neighbouring cells (nan: not measured)
    noise_rms: float  # RMS of the noise in the orders this stage may weight (what keeping them all would cost)
    cv_error_rms: float  # held-out RMS error of the chosen taper (trained on 1/m of the cells; nan: no CV)
    cv_error_rms_none: float  # the same without any broadband order
    predicted_error_rms: float  # expected RMS of (this stage's part of the model - truth), full data
    predicted_error_interval: tuple[float, float]  # about 95 %, from the uncertainty of the noise level
    selected_noise_rms: float = math.nan  # RMS noise of the selected orders, measured with the broadband's (nan: not measured)

    def evaluate(self, angle_rad: np.ndarray) -> np.ndarray:
        """The broadband part of the model at ``angle_rad`` [effort unit]."""
        theta = np.asarray(angle_rad, dtype=float)
        out = np.zeros(theta.shape)
        for k, c in zip(self.orders, self.coefficients):
            out += np.real(c * np.exp(1j * k * theta))
        return out

    def as_dict(self) -> dict:
        lo, hi = self.predicted_error_interval
        return {
            "orders": int(self.orders.size),
            "highest_order": int(self.orders.max()) if self.orders.size else None,
            "taper_full_weight_to_order": self.taper[0],
            "taper_zero_from_order": self.taper[1],
            "rms": float(np.sqrt(np.sum(np.abs(self.coefficients) ** 2) / 2.0)),
            "cells": self.cells,
            "cv_training_every_nth_cell": self.folds,
            "neighbour_noise_correlation": None if math.isnan(self.neighbour_noise_correlation)
            else self.neighbour_noise_correlation,
            "noise_rms": self.noise_rms,
            "cv_error_rms": None if math.isnan(self.cv_error_rms) else self.cv_error_rms,
            "cv_error_rms_without": None if math.isnan(self.cv_error_rms_none) else self.cv_error_rms_none,
            "predicted_error_rms": self.predicted_error_rms,
            "predicted_error_interval": [lo, hi],
            "selected_orders_noise_rms": None if math.isnan(self.selected_noise_rms) else self.selected_noise_rms,
            "method": ("taper over all orders chosen by least estimated error, the noise measured by the "
                       "difference of the two directions" if self.folds == 0 else
                       "taper over all orders chosen by cross-validation over angle cells (fit every m-th "
                       "cell, predict the cells between; m = 1: leave-one-out)"),
        }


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
    """Average ``values`` into uniform cells: the data's own grid where the angles lie on one,
    else the most power-of-two bins (at most 8 per period of ``max_order``) in which every bin
    has data. Each direction is averaged on its own and the cell is the mean of its
    directions, so what differs between directions cancels as in the model. None if no such
    grid of at least MIN_CELLS exists."""
    theta = wrap_angle(np.asarray(angle_rad, dtype=float))
    if sampling.uniform_points is not None and sampling.uniform_points >= MIN_CELLS:
        n = sampling.uniform_points
        start = float(theta.min())
        index = np.round((theta - start) / (2 * math.pi / n)).astype(np.int64) % n
        if np.bincount(index, minlength=n).min() > 0:
            return _grid(index, values, direction, n, start, binned=False)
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


def fit_broadband(grid: CellGrid, max_order: int, exclude=()) -> Broadband:
    """Choose and fit the broadband part of the model from the residual ``grid`` (the data
    minus the selected orders, offset and friction terms) by cross-validation over its cells.
    ``exclude``: orders the model already holds (they get no broadband weight)."""
    r = grid.mean - np.average(grid.mean, weights=grid.weight)
    excluded = _excluded(grid.size // 2, exclude)
    coeff = 2.0 * np.fft.rfft(r) / grid.size
    m, shared, tapers, best, cv_error, cv_none = _cross_validated_taper(r, grid, max_order, excluded)
    noise, n_band = _coefficient_noise(coeff, tapers[best][1], excluded)
    orders = np.arange(coeff.size)
    # coefficients in the angle frame: cell 0 sits at start_rad, and a cell's width attenuates order k
    frame = np.exp(-1j * orders * grid.start_rad) / (np.sinc(orders / grid.size) if grid.binned else 1.0)
    free = ~excluded & (orders < grid.size // 2) & (orders <= max_order)
    return _tapered(coeff, frame, noise, n_band, tapers[best], excluded, free, grid.size, m, shared, cv_error, cv_none)


def fit_broadband_directions(forward: np.ndarray, backward: np.ndarray, max_order: int, exclude=()) -> Broadband:
    """The broadband part from the residual's coefficients in each direction (complex, index =
    order, 0..max_order, as :func:`.spectrum.harmonic_coefficients` gives them): the model takes
    their mean, and half their difference, which holds none of the direction-independent
    cogging, measures the mean's noise order by order. The taper is the one of least expected
    error against the truth (an unbiased risk estimate with the one-standard-error rule):
    cross-validation over cells is biased where neighbouring cells share noise, as a sweep's do,
    and cells alias the noise above their count into the band, which rises with order in a sweep."""
    coeff = (forward + backward) / 2.0
    excluded = _excluded(coeff.size - 1, exclude)
    orders = np.arange(coeff.size)
    free = ~excluded
    measured, n_band = _running_noise(np.abs((forward - backward) / 2.0) ** 2, excluded)
    # noise common to both directions (drift, direction-independent dynamics) is missing from
    # their difference, but shows in the top half of the searched band, where signal is sparse:
    # no order's noise is taken as lower than that level
    top = free & (orders > max_order / 2)
    floor = float(np.median(np.abs(coeff[top]) ** 2)) / math.log(2.0) if top.sum() >= 16 else 0.0
    noise = np.maximum(measured, floor)
    # the risk estimate has no training-size bias and little variance: it can choose among finer tapers
    tapers = _candidate_tapers(max_order, FINE_TAPER_STARTS, FINE_TAPER_RATIOS)
    best = _least_risk(coeff, noise, [_taper(orders, k1, k2) * ~excluded for k1, k2 in tapers], free, tapers)
    # the predicted error counts what both directions share as error: it is not noise of the mean
    # but content the truth may not have (the floor only keeps the choice from fitting it)
    result = _tapered(coeff, np.ones(coeff.size), measured, n_band, tapers[best], excluded, free, 0, 0, math.nan,
                      math.nan, math.nan)
    held = excluded.copy()
    held[0] = False
    return dataclasses.replace(result, selected_noise_rms=math.sqrt(float(np.sum(measured[held])) / 2.0))


def _excluded(top: int, exclude) -> np.ndarray:
    """Orders 0..top that get no broadband weight: the offset and the orders the model holds."""
    excluded = np.zeros(top + 1, dtype=bool)
    excluded[[k for k in exclude if k <= top]] = True
    excluded[0] = True
    return excluded


def _tapered(coeff, frame, noise, n_band, taper, excluded, free, cells, folds, shared, cv_error, cv_none) -> Broadband:
    """The chosen taper applied to ``coeff`` (``frame``: the factor that puts them in the angle
    frame), with the expected error of the result against the truth."""
    k1, k2 = taper
    orders = np.arange(coeff.size)
    weight = _taper(orders, k1, k2) * ~excluded
    # expected error of the tapered coefficients against the true ones (order by order, /2 for RMS):
    # their noise where kept, the signal (power above the noise) where shrunk or left out
    # signal power = observed minus noise, unbiased order by order (clipping each at 0 would count
    # every noise excursion as signal); only the sum is kept non-negative
    signal = np.abs(coeff) ** 2 - noise
    variance2 = float(np.sum((weight**2 * noise)[free])) / 2.0
    bias2 = max(float(np.sum(((1.0 - weight) ** 2 * signal)[free])) / 2.0, 0.0)
    # the noise level is a mean of about n_band exponential powers: relative standard error 1/sqrt(n_band)
    rel = 2.0 / math.sqrt(max(n_band, 1))
    interval = (math.sqrt(max(variance2 * (1 - rel), 0.0) + bias2 * max(1 - rel, 0.0)),
                math.sqrt(variance2 * (1 + rel) + bias2 * (1 + rel)))
    keep = weight > 0
    return Broadband(
        orders=orders[keep].astype(np.int64),
        coefficients=(coeff * weight * frame)[keep],
        coefficient_stderr=weight[keep] * np.sqrt(noise[keep] / 2.0),
        taper=(float(k1), float(k2)),
        cells=cells,
        folds=folds,
        neighbour_noise_correlation=shared,
        noise_rms=math.sqrt(float(np.sum(noise[free])) / 2.0),
        cv_error_rms=cv_error,
        cv_error_rms_none=cv_none,
        predicted_error_rms=math.sqrt(variance2 + bias2),
        predicted_error_interval=interval,
    )


def _least_risk(coeff: np.ndarray, noise: np.ndarray, weights, free: np.ndarray, tapers) -> int:
    """The candidate to use by estimated risk (sum over the free orders of |w c - c_true|^2,
    unbiased given each coefficient's noise power: w^2 noise + (1 - w)^2 (|c|^2 - noise)), with
    the one-standard-error rule: the shortest taper within one standard error of the least risk.
    The risk's randomness is in |c|^2 (exponential: standard deviation = its mean, about |c|^2)."""
    power = np.abs(coeff[free]) ** 2
    risks = np.array([float(np.sum(w[free] ** 2 * noise[free] + (1.0 - w[free]) ** 2 * (power - noise[free])))
                      for w in weights])
    best = int(np.argmin(risks))
    shrink = [(1.0 - w[free]) ** 2 for w in weights]
    se = np.array([math.sqrt(float(np.sum(((b - shrink[best]) * power) ** 2))) for b in shrink])
    close = np.flatnonzero(risks <= risks[best] + se)
    return int(min(close, key=lambda c: (tapers[c][1], tapers[c][0])))


def _cross_validated_taper(r: np.ndarray, grid: CellGrid, max_order: int, excluded: np.ndarray):
    """The taper chosen by held-out error over cells: (m, neighbour correlation, candidates,
    chosen index, its held-out RMS error, that of no broadband order)."""
    cell_w = grid.weight / grid.weight.sum()
    # are the cells' noises their own? ask the held-out errors of neighbouring cells (every 4th cell fitted)
    tapers = _candidate_tapers(min(max_order, grid.size // 8 - 1))
    probe = _one_standard_error(_cell_errors(r, 4, tapers, excluded), cell_w, tapers)
    shared = _neighbour_correlation(r, 4, tapers[probe], excluded)
    if shared < SHARED_NOISE:
        # independent noise: the full grid's leave-one-out error is unbiased and sees every order
        m = 1
        tapers = _candidate_tapers(min(max_order, grid.size // 2 - 1))
        errors = _loo_errors(r, tapers, excluded)
        best = _one_standard_error(errors, cell_w, tapers)
    else:
        # shared noise: fit every m-th cell, predict the ones between
        m = 4 if grid.size >= WIDE_FOLD_CELLS else 2
        limit = min(max_order, grid.size // (2 * m) - 1)  # highest order one training sub-grid resolves
        tapers = _candidate_tapers(limit)
        errors = _cell_errors(r, m, tapers, excluded)
        best = _one_standard_error(errors, cell_w, tapers)
        if tapers[best][1] >= EDGE * limit:  # sparse data want more orders than a sub-grid resolves
            top = min(max_order, grid.size // 2 - 1)
            wider = [tapers[best]] + [(float(k1), float(k1 * ratio)) for k1 in np.unique(np.geomspace(limit / 3, top, TAPER_STARTS).astype(int))
                                      for ratio in TAPER_RATIOS if limit < k1 * ratio <= top + 1]
            loo = _loo_errors(r, wider, excluded)
            tapers, errors, best = wider, loo, int(np.argmin(cell_w @ loo))
    mean_error = cell_w @ errors
    return m, shared, tapers, best, math.sqrt(mean_error[best]), math.sqrt(mean_error[0])


def _coefficient_noise(coeff: np.ndarray, k2: float, excluded: np.ndarray) -> tuple[np.ndarray, int]:
    """Noise power E|c_k|^2 of each coefficient, and how many orders its level near ``k2`` rests on.

    Above the taper: a running median of the residual's power over nearby orders (signal there
    is sparse). At and below ``k2``, where signal fills the spectrum, the noise cannot be seen:
    it is taken as the level just above the taper (orders k2..2 k2), assuming, as in measured
    maps, that noise does not fall toward low orders (a slow integrator or estimator makes
    neighbouring points share their noise, which raises it there).
    """
    power = np.abs(coeff) ** 2
    noise, n_window = _running_noise(power, excluded)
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


def _running_noise(power: np.ndarray, excluded: np.ndarray) -> tuple[np.ndarray, int]:
    """Running median of ``power`` over nearby usable orders / ln 2 (the median of an exponential
    distribution, the power of complex Gaussian noise, is ln 2 times its mean), and the orders
    one value rests on."""
    top = power.size - 1
    usable = ~excluded
    usable[top] = False
    orders = np.flatnonzero(usable)
    half = _window(power.size) // 2
    noise = np.empty(power.size)
    lo = np.searchsorted(orders, np.arange(power.size) - half)
    hi = np.searchsorted(orders, np.arange(power.size) + half + 1)
    values = power[orders]
    for k in range(power.size):
        noise[k] = np.median(values[lo[k] : max(hi[k], lo[k] + 1)]) if orders.size else 0.0
    return noise / math.log(2.0), 2 * half


def _window(size: int) -> int:
    """Orders one running noise level spans, for a spectrum of ``size`` orders (0..size-1)."""
    return 2 * max(24, (size - 1) // 32)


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


def _loo_errors(r: np.ndarray, tapers, excluded: np.ndarray) -> np.ndarray:
    """Squared leave-one-out error per cell and candidate taper on the full grid: exact for this
    linear, circulant smoother (held-out residual = residual / (1 - h0), h0 its diagonal), and
    unbiased where each cell's noise is its own; flattering where neighbours share noise."""
    n = r.size
    coeff = np.fft.rfft(r)
    orders = np.arange(coeff.size)
    fitted = excluded.astype(float)  # the offset and the selected orders are fitted too
    errors = np.empty((n, len(tapers)))
    for c, (k1, k2) in enumerate(tapers):
        w = _taper(orders, k1, k2) * ~excluded
        smooth = np.fft.irfft(coeff * w, n)
        diagonal = np.maximum(w, fitted)
        h0 = (diagonal[0] + 2.0 * diagonal[1 : (n + 1) // 2].sum() + (diagonal[n // 2] if n % 2 == 0 else 0.0)) / n
        errors[:, c] = ((r - smooth) / (1.0 - h0)) ** 2 if h0 < 1 else np.inf
    return errors


def _taper(orders: np.ndarray, k1: float, k2: float) -> np.ndarray:
    if k2 <= 0:
        return np.zeros(orders.shape)
    return np.clip((k2 - orders) / (k2 - k1), 0.0, 1.0)


def _candidate_tapers(limit: int, starts: int = TAPER_STARTS, ratios=TAPER_RATIOS) -> list[tuple[float, float]]:
    """(0, 0) (no broadband order) first, then tapers whose zero lies within ``limit``."""
    out: list[tuple[float, float]] = [(0.0, 0.0)]
    if limit < 2:
        return out
    for k1 in np.unique(np.geomspace(1, limit, starts).astype(int)):
        for ratio in ratios:
            if k1 * ratio <= limit + 1:
                out.append((float(k1), float(k1 * ratio)))
    return out


def _neighbour_correlation(r: np.ndarray, m: int, taper: tuple[float, float], excluded: np.ndarray) -> float:
    """Correlation of the held-out errors of neighbouring cells (both held out, m >= 3) for one
    taper: near 0 when each cell's noise is its own, clearly positive when neighbours share it."""
    n = r.size
    sub = n // m
    orders = np.arange(sub // 2 + 1)
    weight = _taper(orders, *taper) * ~excluded[: orders.size]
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
    """Squared held-out error per cell and candidate taper, averaged over the folds that hold the
    cell out: fit on cells j, j+m, ... (an exact FFT on that sub-grid), predict every other cell."""
    n = r.size
    sub = n // m
    errors = np.zeros((n, len(tapers)))
    orders = np.arange(sub // 2 + 1)
    weights = np.stack([_taper(orders, k1, k2) for k1, k2 in tapers]) * ~excluded[: orders.size]
    for j in range(m):
        coeff = np.fft.rfft(r[j::m]) / sub * np.exp(-2j * np.pi * orders * j / n)  # the sub-grid starts at cell j
        spectra = np.zeros((len(tapers), n // 2 + 1), dtype=complex)
        spectra[:, : orders.size] = weights * coeff
        predicted = np.fft.irfft(spectra * n, n)
        held = np.ones(n, dtype=bool)
        held[j::m] = False
        errors[held] += ((r[held] - predicted[:, held]) ** 2).T
    return errors / (m - 1)
