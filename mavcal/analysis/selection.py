"""Which harmonic orders the model keeps: physics proposes, the data's evidence decides.

Orders cogging physics predicts from slots and poles are tested one by one at a false-alarm
rate of 1e-3; any other order must pass the same test corrected for the number of orders
searched (so the whole search has a 1e-3 false-alarm rate). Without slots and poles every
order is searched that way. An order's amplitude is compared with the noise floor at that
order, read from the spectrum of the fit residual. Orders the sampling cannot resolve are
never kept; they are reported with the number of points that would resolve them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..harmonics import HarmonicFit, fit_harmonics, predicted_orders
from .points import Points
from .spectrum import Sampling, amplitude_spectrum, noise_floor, rayleigh_threshold

FALSE_ALARM = 1e-3
EVIDENCE_ONLY = "evidence only (not predicted)"
_MAX_ROUNDS = 8


@dataclass(frozen=True)
class OrderEvidence:
    """The test of one order: its amplitude against the noise floor there [effort unit]."""

    order: int
    why: str  # physics reason, or EVIDENCE_ONLY
    amplitude: float
    floor: float  # Rayleigh scale of a no-signal amplitude at this order
    threshold: float  # amplitude needed to keep the order
    kept: bool

    @property
    def snr(self) -> float:
        return self.amplitude / self.floor if self.floor > 0 else float("inf")

    def as_dict(self) -> dict:
        return {"order": self.order, "why": self.why, "amplitude": self.amplitude, "noise_floor": self.floor,
                "threshold": self.threshold, "snr": self.snr if np.isfinite(self.snr) else None, "kept": self.kept}


@dataclass(frozen=True)
class Selection:
    orders: tuple[int, ...]  # kept, ascending
    evidence: tuple[OrderEvidence, ...]  # every kept order, and every predicted one tested (sidebands only if kept)
    fit: HarmonicFit  # the joint fit with the kept orders
    residual_spectrum: np.ndarray  # index = order, 0..searched_order
    floor: np.ndarray  # Rayleigh scale per order
    searched_order: int  # highest order tested
    unresolvable: dict[int, str]  # predicted orders the sampling cannot resolve -> why predicted
    aliases: dict[int, int]  # kept evidence-only order -> predicted unresolvable order it may alias


def candidate_orders(slots: int, poles: int, max_order: int) -> dict[int, str]:
    """Physics-predicted orders (:func:`~mavcal.harmonics.predicted_orders`) and, because the
    map is indexed by the *encoder* angle, their first sidebands: an eccentric encoder
    (an order-1 angle error) phase-modulates every cogging order k into k-1 and k+1."""
    orders = predicted_orders(slots, poles, max_order)
    for k, why in list(orders.items()):
        for side in (k - 1, k + 1):
            if k >= 3 and 1 <= side <= max_order and side not in orders:
                orders[side] = f"sideband of {k} ({why}) from encoder eccentricity"
    return dict(sorted(orders.items()))


def regressors(points: Points, orders) -> dict[str, np.ndarray]:
    """Extra columns of the joint fit when both directions exist: friction = direction times
    a constant plus the same harmonic orders (friction that varies with angle, hysteresis).
    Their coefficients describe half the forward/backward difference; the harmonic ones then
    are exactly the direction average's."""
    if not points.both_directions:
        return {}
    d = points.direction.astype(float)
    columns = {"direction": d}
    for k in orders:
        columns[f"direction*cos{k}"] = d * np.cos(k * points.angle_rad)
        columns[f"direction*sin{k}"] = d * np.sin(k * points.angle_rad)
    return columns


def joint_fit(points: Points, orders) -> HarmonicFit:
    """Cogging harmonics + offset (+ friction terms) by least squares, directions weighted equally."""
    return fit_harmonics(points.angle_rad, points.effort, orders, points.weights(), regressors(points, orders))


def residual(points: Points, fit: HarmonicFit) -> np.ndarray:
    """Data minus the joint fit (cogging harmonics, offset and friction terms)."""
    columns = regressors(points, fit.orders)
    friction = sum((fit.regressors[name] * column for name, column in columns.items()), np.zeros(len(points)))
    return points.effort - fit.offset - friction - fit.evaluate(points.angle_rad)


def select_orders(points: Points, sampling: Sampling, max_order: int, candidates: dict[int, str]) -> Selection:
    """Iterate fit -> residual spectrum -> noise floor -> keep significant orders until stable."""
    searched = min(max_order, sampling.resolvable_order)
    unresolvable = {k: why for k, why in sorted(candidates.items()) if k > sampling.resolvable_order}
    tested = {k: why for k, why in candidates.items() if k <= searched}
    others = searched - len(tested)
    strict = rayleigh_threshold(FALSE_ALARM / max(1, others))
    relaxed = rayleigh_threshold(FALSE_ALARM)
    weights = points.weights()
    kept: tuple[int, ...] = ()
    for _ in range(_MAX_ROUNDS):
        fit = joint_fit(points, kept)
        spectrum = amplitude_spectrum(points.angle_rad, residual(points, fit), searched, weights)
        floor = noise_floor(spectrum, exclude=set(kept))
        amplitude = spectrum.copy()
        amplitude[list(fit.orders)] = fit.amplitudes
        factor = np.array([relaxed if k in tested else strict for k in range(searched + 1)])
        significant = tuple(k for k in range(1, searched + 1) if amplitude[k] > factor[k] * floor[k])
        if significant == kept:
            break
        kept = significant
    fit = joint_fit(points, kept)
    spectrum = amplitude_spectrum(points.angle_rad, residual(points, fit), searched, weights)
    floor = noise_floor(spectrum, exclude=set(kept))
    amplitude = spectrum.copy()
    amplitude[list(fit.orders)] = fit.amplitudes
    evidence = tuple(
        OrderEvidence(k, tested.get(k, EVIDENCE_ONLY), float(amplitude[k]), float(floor[k]),
                      float((relaxed if k in tested else strict) * floor[k]), k in kept)
        for k in sorted(set(kept) | {k for k, why in tested.items() if not why.startswith("sideband")})
    )
    aliases = {}
    n = sampling.uniform_points or round(2 * np.pi / sampling.spacing_rad)
    for k in kept:
        if k in tested:
            continue
        for high in unresolvable:
            if abs(high - round(high / n) * n) == k:
                aliases[k] = high
                break
    return Selection(tuple(kept), evidence, fit, spectrum, floor, searched, unresolvable, aliases)
