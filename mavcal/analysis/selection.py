"""Which harmonic orders the model keeps: physics proposes, the data's evidence decides.

Orders cogging physics predicts from slots and poles are tested one by one at a false-alarm
rate of 1e-3. Every other order searched must pass a Benjamini-Hochberg test at a false
discovery rate of 1e-3: as strict as a family-wise test when few orders carry signal (no
order at all is kept from pure noise, 999 times in 1000), yet it keeps the many small
repeatable orders of a map that has them. Without slots and poles every order is searched
that way. An order's amplitude is compared with the noise floor at that order: from repeated
measurements when the data hold them (half the difference of two measurements at one angle
is pure noise, at the noise level of their average), otherwise from the spectrum of the fit
residual (which assumes that most orders carry no signal). Orders the sampling cannot
resolve are never kept; they are reported with the number of points that would resolve them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..harmonics import HarmonicFit, fit_harmonics, predicted_orders
from .points import REPEAT_TOLERANCE, Points
from .spectrum import (
    Sampling,
    amplitude_spectrum,
    floor_half_window,
    harmonic_coefficients,
    noise_floor,
    rayleigh_threshold,
)

FALSE_ALARM = 1e-3
ROUNDING = 1e-12  # of the largest effort: the smallest noise floor taken for real
REPEATED_FRACTION = 0.5  # share of points measured twice above which repeats give the noise floor
EVIDENCE_ONLY = "evidence only (not predicted)"
_MAX_ROUNDS = 30
LEAKAGE = 0.1  # new orders weaker than this fraction of the strongest new one wait a round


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
    residual_coefficients: np.ndarray  # complex, index = order, 0..searched_order: of the data minus ``fit``
    floor: np.ndarray  # Rayleigh scale per order
    searched_order: int  # highest order tested
    unresolvable: dict[int, str]  # predicted orders the sampling cannot resolve -> why predicted
    aliases: dict[int, int]  # kept evidence-only order -> predicted unresolvable order it may alias
    noise_source: str  # "repeat points" or "residual spectrum"

    @property
    def residual_spectrum(self) -> np.ndarray:
        """The residual's amplitude per order, 0..searched_order."""
        return np.abs(self.residual_coefficients)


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


def strong_candidates(slots: int, poles: int, candidates: dict[int, str]) -> frozenset[int]:
    """The candidates physics predicts firmly, each tested on its own evidence: multiples of
    LCM(slots, poles), slot and pole orders up to the LCM, orders 1 and 2, and their eccentricity
    sidebands. Higher slot and pole multiples that are no LCM multiple (a few hundred up to order
    512) are a weaker prior: tested as a family, or one fit in four keeps a noise order."""
    fundamental = math.lcm(slots, poles)
    base = {k for k in candidates if k % fundamental == 0 or k <= fundamental and (k % slots == 0 or k % poles == 0)}
    base |= {1, 2}
    return frozenset(k for k in candidates if k in base or k - 1 in base and k >= 4 or k + 1 in base and k >= 2)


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


def _significant(amplitude: np.ndarray, floor: np.ndarray, tested: dict[int, str],
                 strong: frozenset[int]) -> tuple[tuple[int, ...], np.ndarray]:
    """Orders (index >= 1) whose amplitude is significant, and the amplitude each needed.

    p-value of amplitude A over a Rayleigh floor s: exp(-A^2 / 2s^2). The firmly predicted orders
    (``strong``): p < FALSE_ALARM each. An eccentricity sideband is firm only beside a firm
    carrier (k - 1 or k + 1) that passes: its amplitude is the carrier's times k times the
    angle error, below the carrier's up to order 2 / error (about 760 at 0.15 deg), so without a
    carrier it is noise until proven otherwise (arm5208 unit 0 kept order 503, a sideband of 504
    that was not kept, on a noise peak: three quarters of its model error). The other predicted
    orders, such sidebands, and the orders no physics predicts: Benjamini-Hochberg at
    FALSE_ALARM within each of the three families (joined to another family they would change
    its test: the other predicted orders lost cm12n14p's order 300, the unpredicted ones gained
    arm5208's order 115, a noise order).
    """
    orders = np.arange(1, amplitude.size)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = np.where(floor[1:] > 0, amplitude[1:] / floor[1:], np.inf)
    p = np.exp(-0.5 * snr**2)
    firm = np.isin(orders, list(strong & set(tested)))
    sideband = np.array([tested.get(int(k), "").startswith("sideband") for k in orders], dtype=bool)
    carriers = set(orders[firm & ~sideband & (p < FALSE_ALARM)].tolist())
    orphan = firm & sideband & ~np.isin(orders - 1, list(carriers)) & ~np.isin(orders + 1, list(carriers))
    firm &= ~orphan
    predicted = np.isin(orders, list(tested)) & ~firm & ~orphan
    keep = firm & (p < FALSE_ALARM)
    threshold = np.zeros(amplitude.size)
    threshold[1:][firm] = floor[1:][firm] * rayleigh_threshold(FALSE_ALARM)
    for family in (predicted, orphan, ~predicted & ~firm & ~orphan):
        ranked = np.sort(p[family])
        passing = np.flatnonzero(ranked <= FALSE_ALARM * np.arange(1, ranked.size + 1) / max(1, ranked.size))
        cutoff = ranked[passing[-1]] if passing.size else -1.0
        keep[family] = p[family] <= cutoff
        # the amplitude one more order of the family would need: its next Benjamini-Hochberg rank
        next_rank = FALSE_ALARM * (passing.size + 1) / max(1, ranked.size)
        threshold[1:][family] = floor[1:][family] * rayleigh_threshold(min(next_rank, 1.0))
    return tuple(int(k) for k in orders[keep]), threshold


def _evaluate(points: Points, kept: tuple[int, ...], searched: int, weights: np.ndarray,
              repeat_floor: np.ndarray | None, beyond: int):
    """Fit the ``kept`` orders; return the fit, the residual's complex coefficients, the noise
    floor per order, and the amplitude per order (fitted where kept, residual elsewhere), all
    up to ``searched``. The floor's running median also sees the orders up to ``beyond``: at
    the top of the band a one-sided window takes the lower orders' noise, and a sweep's noise
    rises with order (drone1306 unit 7: order 510 of 512 kept on noise, 2.6 % model error)."""
    fit = joint_fit(points, kept)
    coefficients = harmonic_coefficients(points.angle_rad, residual(points, fit), max(searched, beyond), weights)
    floor = repeat_floor if repeat_floor is not None else noise_floor(
        np.abs(coefficients), exclude=set(kept), half_window=floor_half_window(searched))[: searched + 1]
    coefficients = coefficients[: searched + 1]
    # rounding is no signal: a flat map's residual is 1e-17, and would otherwise pass every test
    floor = np.maximum(floor, ROUNDING * float(np.max(np.abs(points.effort))))
    amplitude = np.abs(coefficients)
    amplitude[list(fit.orders)] = fit.amplitudes
    return fit, coefficients, floor, amplitude


def select_orders(points: Points, sampling: Sampling, max_order: int, candidates: dict[int, str],
                  start: tuple[int, ...] = (), strong: frozenset[int] | None = None) -> Selection:
    """Iterate fit -> residual spectrum -> noise floor -> keep significant orders until stable,
    beginning with the orders ``start`` (e.g. a previous selection on nearly the same data).
    ``strong``: the candidates tested on their own evidence (None: every candidate)."""
    strong = frozenset(candidates) if strong is None else strong
    searched = min(max_order, sampling.resolvable_order)
    unresolvable = {k: why for k, why in sorted(candidates.items()) if k > sampling.resolvable_order}
    tested = {k: why for k, why in candidates.items() if k <= searched}
    weights = points.weights()
    repeat_floor = _repeat_floor(points, sampling, searched)
    kept = tuple(k for k in start if k <= searched)
    beyond = min(searched + floor_half_window(searched), sampling.resolvable_order)
    seen: list[tuple[int, ...]] = [kept]
    for _ in range(_MAX_ROUNDS):
        fit, coefficients, floor, amplitude = _evaluate(points, kept, searched, weights, repeat_floor, beyond)
        significant, _ = _significant(amplitude, floor, tested, strong)
        new = [k for k in significant if k not in kept]
        if not new and set(significant) == set(kept):
            break
        # on non-uniform angles a strong order leaks into others until it is fitted, and that
        # leakage must not be taken for signal: add the strong new orders first
        strongest = max((amplitude[k] for k in new), default=0.0) if sampling.uniform_points is None else 0.0
        kept = tuple(sorted({k for k in kept if k in significant} | {k for k in new if amplitude[k] >= LEAKAGE * strongest}))
        if kept in seen:  # an order on the edge flips in and out: keep what every state of the cycle keeps
            cycle = seen[seen.index(kept):]
            kept = tuple(sorted(set.intersection(*map(set, cycle))))
            break
        seen.append(kept)
    if tuple(fit.orders) != kept:  # the loop ended on a changed set: evaluate that one
        fit, coefficients, floor, amplitude = _evaluate(points, kept, searched, weights, repeat_floor, beyond)
    _, threshold = _significant(amplitude, floor, tested, strong)
    evidence = tuple(
        OrderEvidence(k, tested.get(k, EVIDENCE_ONLY), float(amplitude[k]), float(floor[k]), float(threshold[k]), k in kept)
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
    source = "repeat points" if repeat_floor is not None else "residual spectrum"
    return Selection(tuple(kept), evidence, fit, coefficients, floor, searched, unresolvable, aliases, source)


def _repeat_floor(points: Points, sampling: Sampling, searched: int) -> np.ndarray | None:
    """Noise floor from repeated measurements, or None if too few points were measured twice.

    The spectrum of half the pair differences has the Rayleigh scale of noise in the pairs'
    averages; scaled by sqrt(2 * pairs / points) to the whole data set."""
    i, j = points.repeat_pairs(REPEAT_TOLERANCE * sampling.spacing_rad)
    if 2 * i.size < REPEATED_FRACTION * len(points) or searched < 1:
        return None
    half_difference = (points.effort[i] - points.effort[j]) / 2.0
    spectrum = amplitude_spectrum(points.angle_rad[i], half_difference, searched)
    return noise_floor(spectrum) * np.sqrt(2.0 * i.size / len(points))
