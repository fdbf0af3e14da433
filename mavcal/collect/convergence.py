"""Adaptive stop: has the estimated cogging stopped changing between passes?

After each pass the data so far is binned by angle per direction, the per-direction mean
(friction, mean load) is removed, and the physics-predicted orders are fitted with
:func:`mavcal.harmonics.fit_harmonics`. The change is the RMS difference between this
estimate and the previous one over a revolution, relative to the RMS of this one.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..harmonics import fit_harmonics, predicted_orders

TWO_PI = 2.0 * math.pi


class HarmonicConvergence:
    """Accumulates (angle, effort, direction) data and compares harmonic estimates."""

    def __init__(self, slots: int, poles: int, max_order: int, tolerance: float):
        self.orders = np.array(sorted(predicted_orders(slots, poles, max_order)), dtype=np.int64)
        self.tolerance = tolerance
        self.bins = 1 << max(6, math.ceil(math.log2(8 * max_order)))  # finer than any order fitted
        self._sums = {d: np.zeros((3, self.bins)) for d in (1, -1)}  # angle sum, effort sum, count
        self._grid = (np.arange(4 * self.bins) + 0.5) * TWO_PI / (4 * self.bins)
        self._last: np.ndarray | None = None
        self.changes: list[float | None] = []  # one entry per estimate: None for the first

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
        """Fit the data so far; return the relative change since the last estimate (None at first)."""
        angles, values, covered = [], [], 0
        for sums in self._sums.values():
            full = sums[2] > 0
            if not full.any():
                continue
            covered = max(covered, int(full.sum()))
            mean_effort = sums[1][full] / sums[2][full]
            angles.append(sums[0][full] / sums[2][full])
            values.append(mean_effort - mean_effort.mean())  # friction and mean load are per direction
        if not angles:
            return None
        orders = self.orders[self.orders < covered / 2]  # only what the coverage can resolve
        if orders.size == 0:
            return None
        curve = fit_harmonics(np.concatenate(angles), np.concatenate(values), orders).evaluate(self._grid)
        change = None
        if self._last is not None:
            scale = float(np.sqrt(np.mean(curve**2)))
            change = float(np.sqrt(np.mean((curve - self._last) ** 2)) / scale) if scale > 0 else 0.0
        self._last = curve
        self.changes.append(change)
        return change

    def converged(self, change: float | None) -> bool:
        return change is not None and change < self.tolerance

    def after_pass(self, pass_number: int, say: Callable[[str], None]) -> bool:
        """Estimate at the end of pass ``pass_number`` (1-based), ``say`` how much it changed,
        and return whether collection can stop."""
        change = self.estimate()
        say(f"pass {pass_number}: harmonic estimate " + ("first estimate" if change is None else
                                                         f"change {100 * change:.2f}%"))
        return self.converged(change)
