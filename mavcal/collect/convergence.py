"""Adaptive stop: is the estimated cogging good enough, or has it stopped changing?

After each pass the data so far is binned by angle per direction, the per-direction mean
(friction, mean load) is removed, and the physics-predicted orders are fitted with
:func:`mavcal.harmonics.fit_harmonics`, weighted by the samples in each bin. Two figures,
both relative to the RMS of the estimate over a revolution:

* the standard error of the estimate from the noise in this very pass: the fit's residual
  per direction, binned on the uniform angle grid, has Fourier coefficients Z_k; at orders
  the model does not fit they are noise (correlated noise included, as it is at those
  frequencies; with both directions, half their difference, which holds the noise of their mean
  and none of the cogging the model leaves out), so the median of |Z_k|^2 over those near each
  fitted order (divided by ln 2: the median of an exponential distribution) is that order's
  coefficient variance, and the curve's RMS error is ``sqrt(sum var_k / 2)`` over the orders it keeps: the predicted
  orders whose amplitude stands out of that noise at a false-alarm rate of 1e-3 (the others
  are refitted away, as the fit's order selection drops them; counting them, 68 orders up to
  3 x LCM on joint24n22p, made one pass look 2 % noisy where its kept orders are 0.6 %).
  Unexplained systematic orders are few, so the median ignores them. Below the noise budget
  the collection stops after the first pass: another pass would only average noise down.
* the change since the previous estimate (RMS of the difference), below the tolerance.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..harmonics import fit_harmonics, predicted_orders

TWO_PI = 2.0 * math.pi
# The noise of a sweep's effort rises with order (the controller's reaction to encoder noise is a
# derivative): each fitted order's noise is taken from the unfitted orders within this many of it.
NOISE_WINDOW = 24
FALSE_ALARM = 1e-3  # chance that a predicted order with no signal counts as kept
# distinct angles per unit of the highest tracked order before an estimate may stop collection: what
# collect's default grid holds (N >= 4x the highest order). Three of four interleaved hold passes of
# gbm2804 (768 of 1024 angles) fitted order 252 here, but the model's sampling does not resolve it
# (2-step gaps): it left 6.5 % of the cogging where one pass leaves 0.5-0.7 %
POINTS_PER_ORDER = 4
_KEEP = math.sqrt(-2.0 * math.log(FALSE_ALARM))  # that Rayleigh quantile, in units of the noise scale


class HarmonicConvergence:
    """Accumulates (angle, effort, direction) data and compares harmonic estimates."""

    def __init__(self, slots: int, poles: int, max_order: int, tolerance: float, noise_budget: float):
        self.orders = np.array(sorted(predicted_orders(slots, poles, max_order)), dtype=np.int64)
        self.max_order = max_order
        self.covered = 0  # distinct angle bins of the best-covered direction so far
        self.tolerance = tolerance
        self.noise_budget = noise_budget
        self.bins = 1 << max(6, math.ceil(math.log2(8 * max_order)))  # finer than any order fitted
        self._sums = {d: np.zeros((3, self.bins)) for d in (1, -1)}  # angle sum, effort sum, count
        self._grid = (np.arange(4 * self.bins) + 0.5) * TWO_PI / (4 * self.bins)
        self._last: np.ndarray | None = None
        self.changes: list[float | None] = []  # one entry per estimate: None for the first
        self.standard_errors: list[float | None] = []  # relative standard error per estimate (None: too few data)

    def add(self, angle_rad: np.ndarray, effort: np.ndarray, direction: np.ndarray | int) -> None:
        """Add measurements (single hold means or raw sweep samples) in mechanical rad."""
        angle = np.mod(np.atleast_1d(np.asarray(angle_rad, dtype=float)), TWO_PI)
        effort = np.atleast_1d(np.asarray(effort, dtype=float))
        direction = np.broadcast_to(np.asarray(direction), angle.shape)
        index = np.minimum((angle / TWO_PI * self.bins).astype(np.int64), self.bins - 1)
        for d, sums in self._sums.items():
            mine = direction == d
            sums[0] += np.bincount(index[mine], angle[mine], self.bins)
            sums[1] += np.bincount(index[mine], effort[mine], self.bins)
            sums[2] += np.bincount(index[mine], None, self.bins)

    def estimate(self) -> float | None:
        """Fit the data so far; return the relative change since the last estimate (None at
        first). The estimate's relative standard error is appended to ``standard_errors``."""
        angles, values, counts, covered = [], [], [], 0
        for sums in self._sums.values():
            full = sums[2] > 0
            if not full.any():
                continue
            covered = max(covered, int(full.sum()))
            mean_effort = sums[1][full] / sums[2][full]
            angles.append(sums[0][full] / sums[2][full])
            values.append(mean_effort - mean_effort.mean())  # friction and mean load are per direction
            counts.append(sums[2][full])
        self.covered = covered
        if not angles:
            return None
        orders = self.orders[self.orders < covered / 2]  # only what the coverage can resolve
        if orders.size == 0:
            return None
        angle, value, weight = np.concatenate(angles), np.concatenate(values), np.concatenate(counts)
        fit = fit_harmonics(angle, value, orders, weights=weight)
        variance = self._coefficient_variance(fit, orders)
        error = None
        if variance is not None:
            keep = fit.amplitudes > _KEEP * np.sqrt(variance / 2)
            if keep.any() and not keep.all():
                variance = variance[keep]
                orders = orders[keep]
                fit = fit_harmonics(angle, value, orders, weights=weight)
            error = math.sqrt(float(np.sum(variance)) / 2)
        curve = fit.evaluate(self._grid)
        scale = float(np.sqrt(np.mean(curve**2)))
        self.standard_errors.append(error / scale if error is not None and scale > 0 else None)
        change = None
        if self._last is not None:
            change = float(np.sqrt(np.mean((curve - self._last) ** 2)) / scale) if scale > 0 else 0.0
        self._last = curve
        self.changes.append(change)
        return change

    def _coefficient_variance(self, fit, orders: np.ndarray) -> np.ndarray | None:
        """Each fitted coefficient's noise variance [effort unit^2] (module docstring), from the
        unfitted orders within NOISE_WINDOW of it; None unless a direction covers half the
        angle bins."""
        centres = (np.arange(self.bins) + 0.5) * TWO_PI / self.bins
        spectra = []
        for sums in self._sums.values():
            full = sums[2] > 0
            if full.sum() < self.bins // 2:
                continue
            mean_effort = np.zeros(self.bins)
            mean_effort[full] = sums[1][full] / sums[2][full]
            residual = np.where(full, mean_effort - mean_effort[full].mean() - fit.offset - fit.evaluate(centres), 0.0)
            spectra.append(np.fft.rfft(residual) * 2 / self.bins)
        if not spectra:
            return None
        if len(spectra) == 2:
            # half the directions' difference: the noise of their mean, without the cogging the
            # fit leaves out (a broadband motor's small orders, the same in both directions)
            spectrum = np.abs((spectra[0] - spectra[1]) / 2) ** 2
        else:
            spectrum = np.abs(spectra[0]) ** 2
        fitted = np.zeros(spectrum.size, bool)
        fitted[np.clip(np.concatenate([orders - 1, orders, orders + 1]), 0, spectrum.size - 1)] = True
        fitted[0] = True
        unfitted = np.flatnonzero(~fitted)
        if not unfitted.size:
            return None
        variance = np.empty(orders.size)
        for i, k in enumerate(orders):
            near = unfitted[np.abs(unfitted - k) <= NOISE_WINDOW]
            if near.size < NOISE_WINDOW // 2:  # too few: the nearest ones
                near = unfitted[np.argsort(np.abs(unfitted - k), kind="stable")[: NOISE_WINDOW]]
            variance[i] = float(np.median(spectrum[near])) / math.log(2)
        return variance

    @property
    def resolves(self) -> bool:
        """Whether the angles so far are enough for the highest tracked order (POINTS_PER_ORDER)."""
        return self.covered >= POINTS_PER_ORDER * self.max_order

    def converged(self, change: float | None) -> bool:
        """Good enough: the angles so far resolve the highest tracked order, and the last estimate's
        standard error is within the noise budget or its change since the previous one within the
        tolerance."""
        if not self.resolves:
            return False
        if self.standard_errors and self.standard_errors[-1] is not None and self.standard_errors[-1] < self.noise_budget:
            return True
        return change is not None and change < self.tolerance

    def after_pass(self, pass_number: int, say: Callable[[str], None]) -> bool:
        """Estimate at the end of pass ``pass_number`` (1-based), ``say`` how good it is and
        how much it changed, and return whether collection can stop."""
        change = self.estimate()
        last = self.standard_errors[-1] if self.standard_errors else None
        error = "" if last is None else f", standard error {100 * last:.2f}%"
        short = "" if self.resolves else (f" ({self.covered} angles so far: order {self.max_order} needs "
                                          f"{POINTS_PER_ORDER * self.max_order})")
        say(f"pass {pass_number}: harmonic estimate " + ("first estimate" if change is None else
                                                         f"change {100 * change:.2f}%") + error + short)
        return self.converged(change)
