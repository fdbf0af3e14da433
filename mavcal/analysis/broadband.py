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
taken lower than the level in the top half of the searched band, where signal is sparse, and for
the predicted error the mean's power there, above the chosen taper, is its noise (no signal is
counted there). A sweep in one direction over two revolutions or more measures every angle in
the first and in the second half of its travel: half their difference serves the same way (what
repeats every revolution cancels in it, as the cogging does between directions), and so do two or
more one-direction inputs (maps of one motor), each with its coefficients on its own angles.
Otherwise (one direction, one pass: an ODrive map, holds), :mod:`.broadband_cells` chooses the
taper by cross-validation. Which way the data take: :mod:`.broadband_stage`.

Pure functions on arrays; no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .interval import ErrorPart, rms_interval
from .spectrum import series

TAPER_RATIOS = (1.5, 2.0, 3.0)  # k2 / k1 of the candidate tapers
TAPER_STARTS = 32  # candidate k1 values, geometric from 1 to the fold's limit
FINE_TAPER_RATIOS = (1.1, 1.5, 2.0, 3.0)  # the same where the noise spectrum is measured (risk estimate)
FINE_TAPER_STARTS = 96
LINE = 20.0  # a power above this many times its neighbours' median is content, not noise
# Evidence an octave of orders physics does not predict needs before its content counts: half of it
# counts at this many times the sum's noise-only spread (predicted orders: at once). An octave of
# noise alone reads one spread above zero one time in six, and a sweep's top octaves hold the most
# noise: on joint24n22p's unit 0 sweep 0.68 % of the cogging RMS counted as content left out where
# the truth leaves 0.09 %, most of it from orders 256-511, whose noise read about one spread high.
UNPREDICTED_BAR = 2.0
HALVES = {"directions": "difference of the two directions",  # what measures the noise (least-risk taper)
          "passes": "difference of the first and the second half of the sweep's travel",
          "repeats": "difference of the inputs, each of which measured every angle"}


@dataclass(frozen=True)
class Broadband:
    """Orders added after selection, with their shrunk coefficients and the cross-validation
    that chose them. Efforts are in the data's effort unit."""

    orders: np.ndarray  # int, ascending, weight > 0
    coefficients: np.ndarray  # complex: amplitude * exp(i phase) after the taper weight
    coefficient_stderr: np.ndarray  # standard error of each coefficient's amplitude, after weighting
    taper: tuple[float, float]  # (k1, k2): weight 1 up to order k1, 0 from k2; (0, 0): none kept
    cells: int  # uniform angle cells the residual was averaged into (0: each direction's coefficients)
    folds: int  # m: training sub-grid is every m-th cell; 1: the full grid (error at a repeat); 0: least estimated risk
    neighbour_noise_correlation: float  # of held-out errors of neighbouring cells (nan: not measured)
    noise_rms: float  # RMS of the noise in the orders this stage may weight (what keeping them all would cost)
    cv_error_rms: float  # held-out RMS error of the chosen taper (trained on 1/m of the cells; nan: no CV)
    cv_error_rms_none: float  # the same without any broadband order
    error_parts: tuple[ErrorPart, ...]  # of predicted_error_rms^2: kept orders' noise, content left out
    selected_noise_rms: float = math.nan  # RMS noise of the selected orders, measured with the broadband's (nan: not measured)
    # per order 0..max_order: the noise power E|n|^2 of the complex coefficient: the mean's, as the
    # difference of the two directions (or of a sweep's two halves, or of the inputs) measures it;
    # with cells whose noise is their own, the trend of the floor under the taper (nan above it);
    # None: nothing measures it under the signal
    noise_power: np.ndarray | None = None
    halves: str = ""  # what measured the noise by their difference: "directions", "passes", "repeats" (folds == 0)

    @property
    def predicted_error_rms(self) -> float:
        """Expected RMS of (this stage's part of the model - truth), full data [effort unit]."""
        return math.sqrt(sum(part.mean_square for part in self.error_parts))

    @property
    def predicted_error_interval(self) -> tuple[float, float]:
        """About 95 % interval of the RMS error one fit realizes (:mod:`.interval`)."""
        return rms_interval(self.error_parts)

    def evaluate(self, angle_rad: np.ndarray) -> np.ndarray:
        """The broadband part of the model at ``angle_rad`` [effort unit]."""
        return series(self.orders, self.coefficients, angle_rad)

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
                       + HALVES[self.halves] if self.folds == 0 else
                       "taper over all orders chosen by cross-validation over angle cells (fit every m-th "
                       "cell, predict the cells between; m = 1: the full grid, scored by its error predicting a "
                       "repeat at the same angles in the searched band)"),
        }


def fit_broadband_halves(first: np.ndarray, second: np.ndarray, max_order: int, exclude=(),
                         predicted=(), halves: str = "directions") -> Broadband:
    """The broadband part from the residual's coefficients in two halves of the data that each
    measured every angle (complex, index = order, 0..max_order, as
    :func:`.spectrum.harmonic_coefficients` gives them): the two directions, the first and the
    second half of a one-direction sweep's travel, or several inputs' mean plus and minus the
    noise of that mean (:func:`.broadband_stage._halves`). The model takes their mean, and half
    their difference, which holds none of the cogging (the same in both), measures the mean's
    noise order by order. The taper is the one of least expected error against the truth (an
    unbiased risk estimate with the one-standard-error rule): cross-validation over cells is
    biased where neighbouring cells share noise, as a sweep's do, and cells alias the noise above
    their count into the band, which rises with order in a sweep; and where the noise rises toward
    low orders, the floor's trend above the taper reads it low under the signal.
    ``predicted``: orders physics predicts (the content left out is estimated family by family);
    ``halves``: what the two are ("directions", "passes" or "repeats"), for the model's description."""
    coeff = (first + second) / 2.0
    excluded = excluded_orders(coeff.size - 1, exclude)
    orders = np.arange(coeff.size)
    free = ~excluded
    difference_power = np.abs((first - second) / 2.0) ** 2
    measured, n_band = running_noise(difference_power, excluded, mean=True)
    # noise common to both directions (drift, direction-independent dynamics) is missing from
    # their difference, but shows in the top half of the searched band, where signal is sparse:
    # no order's noise is taken as lower than that level
    top = free & (orders > max_order / 2)
    top_power = np.abs(coeff[top]) ** 2
    floor = float(np.median(top_power)) / math.log(2.0) if top.sum() >= 16 else 0.0
    noise = np.maximum(measured, floor)
    # the risk estimate has no training-size bias and little variance: it can choose among finer tapers
    tapers = candidate_tapers(max_order, FINE_TAPER_STARTS, FINE_TAPER_RATIOS)
    best = _least_risk(coeff, noise, [taper_weights(orders, k1, k2) * ~excluded for k1, k2 in tapers], free, tapers)
    # for the predicted error, on the same premise: in the top half the mean's power is its noise, so
    # the difference's noise is scaled up (or down) to it there and no signal is counted there. What
    # both directions share in a sweep's top half (joint24n22p: their errors correlate by +0.055 over
    # orders 528-1056) otherwise read as left-out content the truth lacks, 2-4x the true error. Only
    # above the chosen taper, though: where it still holds orders the premise fails (a cm12n14p sweep
    # at 0.3 rad/s keeps orders to 332 of 512: the mean's power in the top half was 14x its noise, and
    # scaled up by that the prediction read 2.0x the true error)
    signal_to = math.inf
    quiet = top & (orders > tapers[best][1])
    if quiet.sum() >= 16:
        difference = float(np.sum(difference_power[quiet]))
        ratio = float(np.sum(np.abs(coeff[quiet]) ** 2)) / difference if difference > 0 else 1.0
        signal_to = max(max_order / 2, tapers[best][1])
        measured = np.where(orders > signal_to, measured * ratio, measured)
    result = tapered(coeff, np.ones(coeff.size), measured, n_band, tapers[best], excluded, free, 0, 0, math.nan,
                      math.nan, math.nan, predicted, signal_to,
                      lambda weights: running_sum_variance(measured, excluded, weights))
    if not free[1:max_order].any():
        # the selected orders fill the band: the halves' difference, fitted away at each of them,
        # measured no order's noise (it would read as none: every standard error 0, a 100 % reduction)
        return dataclasses.replace(result, halves=halves)
    held = excluded.copy()
    held[0] = False
    return dataclasses.replace(result, selected_noise_rms=math.sqrt(float(np.sum(measured[held])) / 2.0),
                               noise_power=measured, halves=halves)


def excluded_orders(top: int, exclude) -> np.ndarray:
    """Orders 0..top that get no broadband weight: the offset and the orders the model holds."""
    excluded = np.zeros(top + 1, dtype=bool)
    excluded[[k for k in exclude if k <= top]] = True
    excluded[0] = True
    return excluded


def tapered(coeff, frame, noise, n_band, taper, excluded, free, cells, folds, shared, cv_error, cv_none,
            predicted=(), signal_to: float = math.inf,
            noise_sum_variance: Callable[[np.ndarray], float] | None = None) -> Broadband:
    """The chosen taper applied to ``coeff`` (``frame``: the factor that puts them in the angle
    frame), with the expected error of the result against the truth.

    The signal the taper shrinks or leaves out is estimated in two families: the orders physics
    predicts (``predicted``), where a motor's small content sits, and all others. Summed as one,
    the noise of a thousand empty orders hides the content of a few dozen predicted ones (a
    joint24n22p hold: 0.57 % of the cogging RMS outside the selected orders, none of it predicted).
    Within a family each octave of orders counts by its own evidence (:func:`left_out_power`),
    the orders physics does not predict at a higher bar (UNPREDICTED_BAR).
    Above ``signal_to`` no signal is counted (where the data say signal is sparse).
    ``noise_sum_variance``: where ``noise`` is itself measured, the variance [power^2] of
    ``sum_k weights_k noise_k`` for given weights (:func:`running_sum_variance`), which each
    octave's evidence counts too; None: the noise is taken as known."""
    k1, k2 = taper
    orders = np.arange(coeff.size)
    weight = taper_weights(orders, k1, k2) * ~excluded
    # expected error of the tapered coefficients against the true ones (order by order, /2 for RMS):
    # their noise where kept, the signal (power above the noise) where shrunk or left out
    # signal power = observed minus noise, unbiased order by order (clipping each at 0 would count
    # every noise excursion as signal); only sums over many orders are judged
    counted = orders <= signal_to
    signal = np.where(counted, (1.0 - weight) ** 2 * (np.abs(coeff) ** 2 - noise), 0.0)
    # each order's signal estimate's standard deviation: |c|^2 of a coefficient c = t + n (n complex
    # Gaussian of power N) varies by N^2 + 2 |t|^2 N; N alone were the order noise only
    null = np.where(counted, (1.0 - weight) ** 2 * noise, 0.0)
    content = np.maximum(np.abs(coeff) ** 2 - noise, 0.0)
    spread = np.where(counted, (1.0 - weight) ** 2 * np.sqrt(noise**2 + 2.0 * content * noise), 0.0)
    prior = np.zeros(coeff.size, dtype=bool)
    prior[[k for k in predicted if k < coeff.size]] = True
    estimate = None
    if noise_sum_variance is not None:
        def estimate(octave):
            return noise_sum_variance(np.where(octave & counted, (1.0 - weight) ** 2, 0.0))
    left_out = [left_out_power(signal, null, spread, free & prior, estimate=estimate),
                left_out_power(signal, null, spread, free & ~prior, bar=UNPREDICTED_BAR, estimate=estimate)]
    # the kept orders' noise; its level is a mean of about n_band exponential powers (relative
    # standard error 1/sqrt(n_band)), shared by all of them
    kept = ErrorPart.orders((weight**2 * noise)[free] / 2.0)
    kept = ErrorPart(kept.mean_square, kept.variance + kept.mean_square**2 / max(n_band, 1))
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
        error_parts=(kept, *left_out),
    )


def left_out_power(signal: np.ndarray, null: np.ndarray, spread: np.ndarray, mask: np.ndarray,
                   bar: float = 1.0, estimate: Callable[[np.ndarray], float] | None = None) -> ErrorPart:
    """Mean square [effort unit^2] of the content a model leaves out at the ``mask`` orders,
    and its uncertainty: ``signal`` (each order's observed power less its noise, 2x the mean
    square) summed octave by octave (orders 2^j .. 2^(j+1) - 1), each octave's sum s weighted
    by its evidence, w = s^2 / (s^2 + (bar sd0)^2), where sd0 is the sum's standard deviation were
    the octave noise only (``null``: each order's); a negative sum counts 0.

    One sum over a family's thousand orders is unbiased but as noisy as the content it seeks: on
    joint24n22p sweeps (units 0, 1, 2, 9) the content below order 528 outside the selected and
    predicted orders, 0.33-0.55 % of the cogging RMS, read as -0.8 to +0.9 %, most of the spread
    from the top octaves, where a sweep's noise is highest. An octave whose sum stands clear of
    its noise counts in full, one within it counts little. The variance is what that leaves
    uncertain: w sd^2 per octave, sd the sum's standard deviation with its content (``spread``),
    and w (1 - w) s^2, for the octave holds its content or none (a two-point mix, most uncertain
    where w is a half): an octave counted in full is uncertain by its sd, one counted as empty not
    at all. ``estimate``: where the noise is itself measured, the variance [power^2] of an octave's
    sum of it (given the octave's mask), added to both: a sum of noise levels read from a few
    hundred powers errs as much as the sum of the octave's own powers (joint24n22p sweeps, orders
    256-511 outside the model, four recordings: the octave's power over its measured noise read
    0.77-1.30 where its powers alone spread it by +-0.07-0.13; noise alone, 100 seeds: counted
    beyond two of its stated standard deviations on 6 without this, on 1 with it)."""
    orders = np.arange(signal.size)
    total = variance = 0.0
    for low in 2 ** np.arange(int(math.log2(max(signal.size - 1, 1))) + 1):
        octave = mask & (orders >= low) & (orders < 2 * low)
        s = float(np.sum(signal[octave])) / 2.0
        if s > 0:
            level = estimate(octave) / 4.0 if estimate is not None else 0.0
            weight = s**2 / (s**2 + bar**2 * (float(np.sum(null[octave] ** 2)) / 4.0 + level))
            total += weight * s
            variance += weight * (float(np.sum(spread[octave] ** 2)) / 4.0 + level) + weight * (1.0 - weight) * s**2
    return ErrorPart(total, variance)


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


def running_noise(power: np.ndarray, excluded: np.ndarray, mean: bool = False) -> tuple[np.ndarray, int]:
    """Running median of ``power`` over nearby usable orders / ln 2 (the median of an exponential
    distribution, the power of complex Gaussian noise, is ln 2 times its mean), and the orders
    one value rests on. ``mean``: the running mean of the powers below LINE x that median
    instead, what a sum of noise powers needs: where the noise level varies from order to order
    the median under-reads the mean (arm5208 sweeps: by 27 % in the top half of the band), and
    the cut keeps out the lines of real content (an exponential passes it once in 10^6)."""
    orders, lo, hi, span = _windows(excluded)
    noise = np.empty(power.size)
    values = power[orders]
    for k in range(power.size):
        window = values[lo[k] : hi[k]] if orders.size else np.zeros(1)
        median = np.median(window)
        noise[k] = np.mean(window[window <= LINE * median]) if mean and median > 0 else median / math.log(2.0)
    return noise, span


def _windows(excluded: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The usable orders (not ``excluded``, below the top) and, per order 0..top, the index range
    ``[lo, hi)`` into them of the window :func:`running_noise` takes its level from; and the
    window's span in orders."""
    size = excluded.size
    usable = ~excluded
    usable[size - 1] = False
    orders = np.flatnonzero(usable)
    half = _window(size) // 2
    # an order whose window holds no usable order (all of them more than half a window below it)
    # takes the nearest one, not the median of nothing (a calibrate of cm12n14p at 115200 baud)
    lo = np.minimum(np.searchsorted(orders, np.arange(size) - half), max(orders.size - 1, 0))
    hi = np.maximum(np.searchsorted(orders, np.arange(size) + half + 1), lo + 1)
    return orders, lo, hi, 2 * half


def running_sum_variance(noise: np.ndarray, excluded: np.ndarray, weights: np.ndarray) -> float:
    """Variance [power^2] of ``sum_k weights_k noise_k`` where ``noise`` is the running mean
    (:func:`running_noise`, ``mean=True``) of exponential powers of means ``noise`` at the usable
    orders: each usable order's power enters every window that holds it, 1/len of each, so
    nearby orders' levels share their errors, and an octave's sum of them is uncertain about as
    much as the sum of its own powers (where the octave spans a window or more) or more."""
    orders, lo, hi, _ = _windows(excluded)
    if not orders.size:
        return 0.0
    share = np.zeros(orders.size + 1)
    k = np.flatnonzero(weights)
    per = weights[k] / (hi[k] - lo[k])
    np.add.at(share, lo[k], per)
    np.add.at(share, hi[k], -per)
    share = np.cumsum(share[:-1])
    return float(np.sum(share**2 * noise[orders] ** 2))


def _window(size: int) -> int:
    """Orders one running noise level spans, for a spectrum of ``size`` orders (0..size-1)."""
    return 2 * max(24, (size - 1) // 32)


def taper_weights(orders: np.ndarray, k1: float, k2: float) -> np.ndarray:
    if k2 <= 0:
        return np.zeros(orders.shape)
    return np.clip((k2 - orders) / (k2 - k1), 0.0, 1.0)


def candidate_tapers(limit: int, starts: int = TAPER_STARTS, ratios=TAPER_RATIOS) -> list[tuple[float, float]]:
    """(0, 0) (no broadband order) first, then tapers whose zero lies within ``limit``."""
    out: list[tuple[float, float]] = [(0.0, 0.0)]
    if limit < 2:
        return out
    for k1 in np.unique(np.geomspace(1, limit, starts).astype(int)):
        for ratio in ratios:
            if k1 * ratio <= limit + 1:
                out.append((float(k1), float(k1 * ratio)))
    return out


