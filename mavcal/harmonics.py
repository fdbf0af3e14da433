"""Harmonic series in mechanical angle: physics-predicted orders and least-squares fits.

Shared by collection (convergence checks between passes) and by the analysis (the model).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np


def predicted_orders(slots: int, poles: int, max_order: int) -> dict[int, str]:
    """Orders cogging physics predicts, each with why: multiples of LCM(slots, poles) for the
    ideal motor; slot and pole orders and their multiples and low orders (1, 2) from
    imperfection and eccentricity."""
    reasons: dict[int, str] = {}
    fundamental = math.lcm(slots, poles)

    def add(order: int, why: str) -> None:
        if 1 <= order <= max_order and order not in reasons:
            reasons[order] = why

    for m in range(1, max_order // fundamental + 1):
        add(m * fundamental, f"{m}x LCM({slots},{poles})")
    for m in range(1, max_order // slots + 1):
        add(m * slots, f"{m}x slots")
    for m in range(1, max_order // poles + 1):
        add(m * poles, f"{m}x poles")
    add(1, "eccentricity")
    add(2, "ellipticity")
    return dict(sorted(reasons.items()))


ELECTRICAL_MULTIPLES = (6, 12)  # x pole pairs: dead-time and back-EMF ripple of a sine-commutated drive


def electrical_orders(poles: int) -> tuple[int, ...]:
    """The mechanical orders of ELECTRICAL_MULTIPLES of the electrical angle: the drive's ripple
    (dead time, :mod:`mavcal.analysis.speed`; torque per amp, :mod:`mavcal.analysis.sidebands`)."""
    return tuple(m * (poles // 2) for m in ELECTRICAL_MULTIPLES)


def speed_orders(poles: int, max_order: int) -> tuple[int, ...]:
    """Orders where ripple that grows with speed is sought (:mod:`mavcal.analysis.speed`): 6 and
    12 x pole pairs up to ``max_order``, multiples of LCM(slots, poles) among them (drone1306,
    9N12P: 6 x 6 pole pairs = 36 = LCM(9, 12)), which a probe can test where it ran both
    directions (:func:`mavcal.analysis.speed.testable_orders`)."""
    return tuple(k for k in electrical_orders(poles) if k <= max_order)


@dataclass(frozen=True)
class HarmonicFit:
    """``values ~ offset + sum a_k cos(k*angle + phi_k)`` by weighted least squares."""

    orders: np.ndarray  # int
    amplitudes: np.ndarray
    phases_rad: np.ndarray
    amplitude_stderr: np.ndarray
    phase_stderr_rad: np.ndarray
    offset: float
    residual_rms: float
    dof: int
    # coefficients (and standard errors) of the extra ``regressors`` columns, by name
    regressors: dict[str, float] = field(default_factory=dict)
    regressor_stderr: dict[str, float] = field(default_factory=dict)

    def evaluate(self, angle_rad: np.ndarray) -> np.ndarray:
        theta = np.asarray(angle_rad, dtype=float)[..., None]
        return (self.amplitudes * np.cos(self.orders * theta + self.phases_rad)).sum(axis=-1)


def fit_harmonics(angle_rad: np.ndarray, values: np.ndarray, orders, weights: np.ndarray | None = None,
                  regressors: Mapping[str, np.ndarray] | None = None) -> HarmonicFit:
    """Least-squares harmonic amplitudes and phases on arbitrary (non-uniform) angles.

    Standard errors come from the residual variance and the normal matrix; with ``weights``
    (1/sigma^2 per point) they are scaled by the reduced chi-square. ``regressors`` are extra
    columns fitted jointly (e.g. the travel direction, whose coefficient is the friction).
    """
    theta = np.asarray(angle_rad, dtype=float)
    y = np.asarray(values, dtype=float)
    orders = np.asarray(sorted(set(int(k) for k in orders)), dtype=np.int64)
    columns = [np.ones_like(theta)]
    for k in orders:
        columns += [np.cos(k * theta), np.sin(k * theta)]
    extra = dict(regressors or {})
    columns += [np.asarray(column, dtype=float) for column in extra.values()]
    design = np.stack(columns, axis=1)
    w = np.ones_like(y) if weights is None else np.asarray(weights, dtype=float)
    # normal equations (fast for many points and columns); SVD least squares if ill-conditioned
    normal = (design * w[:, None]).T @ design
    eig = np.linalg.eigvalsh(normal)
    if eig[0] > 1e-12 * eig[-1]:
        coef = np.linalg.solve(normal, design.T @ (w * y))
        cov = np.linalg.inv(normal)
    else:
        sw = np.sqrt(w)
        coef, *_ = np.linalg.lstsq(design * sw[:, None], y * sw, rcond=None)
        cov = np.full((design.shape[1], design.shape[1]), np.nan)
    residual = y - design @ coef
    dof = max(1, y.size - design.shape[1])
    sigma2 = float(np.sum(w * residual**2) / dof)
    cov = cov * sigma2
    n_harm = 1 + 2 * orders.size
    extra_coef = dict(zip(extra, coef[n_harm:].tolist()))
    with np.errstate(invalid="ignore"):
        extra_se = dict(zip(extra, np.sqrt(np.diag(cov)[n_harm:]).tolist()))
    coef, cov = coef[:n_harm], cov[:n_harm, :n_harm]
    c, s = coef[1::2], coef[2::2]
    # a*cos(k t + phi) = a cos(phi) cos(k t) - a sin(phi) sin(k t)  =>  c = a cos phi, s = -a sin phi
    amps = np.hypot(c, s)
    phases = np.arctan2(-s, c)
    var_c, var_s = np.diag(cov)[1::2], np.diag(cov)[2::2]
    with np.errstate(invalid="ignore", divide="ignore"):
        amp_se = np.sqrt((c**2 * var_c + s**2 * var_s) / np.maximum(amps**2, 1e-300))
        phase_se = np.sqrt((s**2 * var_c + c**2 * var_s) / np.maximum(amps**4, 1e-300))
    return HarmonicFit(
        orders=orders,
        amplitudes=amps,
        phases_rad=phases,
        amplitude_stderr=amp_se,
        phase_stderr_rad=phase_se,
        offset=float(coef[0]),
        residual_rms=float(np.sqrt(np.mean(residual**2))),
        dof=dof,
        regressors=extra_coef,
        regressor_stderr=extra_se,
    )
