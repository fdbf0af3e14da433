"""The broadband stage's way through the data: which measurement tells the noise under the signal.

Two directions, a one-direction sweep's two halves, or several one-direction inputs each measure
every angle, and their differences hold none of the cogging: the noise of their mean, order by
order (:func:`.broadband.fit_broadband_halves`). Data that measured each angle once go to uniform
angle cells and cross-validation (:mod:`.broadband_cells`). Then the selected orders' standard
errors are the noise so measured at them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .broadband import Broadband, fit_broadband_halves
from .broadband_cells import cell_grid, fit_broadband
from .points import Points
from .selection import Selection, joint_fit, residual
from .spectrum import Sampling, harmonic_coefficients, sampling

RESOLVED_SHARE = 63 / 64  # of the searched band each part must resolve for the broadband stage by parts


def broadband_stage(points: Points, samp: Sampling, selection: Selection,
                    predicted: tuple[int, ...] = ()) -> tuple[Selection, Broadband | None]:
    """The residual of the selected orders (and friction terms), with its small orders kept
    where they are expected to bring the model closer to the truth (:mod:`.broadband`): from
    each direction's coefficients where each direction resolves RESOLVED_SHARE of the searched
    orders (up to what both resolve), or from the two halves of a one-direction sweep's travel
    where they measured that share of its points and resolve as much, or from each of several
    one-direction inputs' coefficients where each resolves as much, else from uniform angle cells
    by cross-validation.
    ``predicted``: the orders physics predicts.

    On non-uniform angles (sweeps) the orders left out leak into the fitted ones, so the selected
    orders are fitted once more with the broadband part taken out of the data, and the broadband
    part again from that fit's residual (backfitting: one round removes nearly all of the leak).

    The selected orders' standard errors are then the noise at each of them (:func:`noise_stderr`)."""
    broadband = _broadband(points, samp, selection, predicted)
    if broadband is None:
        points.notes.append("the angles fill no uniform grid of 64 or more cells with orders the selection "
                            "left free: only the orders selected by evidence are modelled")
    elif samp.uniform_points is None and broadband.orders.size:  # on a uniform grid the parts are orthogonal
        cleaned = dataclasses.replace(points, effort=points.effort - broadband.evaluate(points.angle_rad))
        selection = dataclasses.replace(selection, fit=joint_fit(cleaned, selection.orders))
        broadband = _broadband(points, samp, selection, predicted)
    return noise_stderr(selection, broadband), broadband


def noise_stderr(selection: Selection, broadband: Broadband | None) -> Selection:
    """``selection`` with each selected order's standard errors (amplitude, and phase as amplitude
    stderr / amplitude) set to the noise at that order: the noise the two directions' difference
    (or a one-direction sweep's two halves') measured there, or with one direction under the
    broadband taper the trend of the floor above it (``broadband.noise_power``: E|n|^2 of the
    complex coefficient, sqrt(E|n|^2 / 2) per component); where nothing measured it (nan there,
    or no ``noise_power``), the lower of the least-squares standard error and the residual
    spectrum's running floor there (Rayleigh scale: the same per component). Content raises
    both: the least-squares one rests on the residual's mean level, which the orders left out
    raise, and a sweep's noise rises with order, so it overstates the noise where the cogging
    sits; the floor is the level nearby, which a map whose content fills every order raises
    instead. Two sweeps of one simulated unit differed, at the orders both fits select, by a
    mean square / 2 of 0.01-0.10 of their combined least-squares standard errors (every profile,
    both directions; 1 if right), 0.01-0.12 forward only; by 0.64-1.35 and (but for cm12n14p's
    dense map, still 0.01) 0.82-1.01 of these (``bench/compare_repeat.py``)."""
    fit = selection.fit
    stderr = fit.amplitude_stderr.copy()
    noise = np.full(selection.floor.size, np.nan) if broadband is None or broadband.noise_power is None \
        else broadband.noise_power
    inside = fit.orders < min(noise.size, selection.floor.size)
    at = fit.orders[inside]
    stderr[inside] = np.where(np.isfinite(noise[at]), np.sqrt(noise[at] / 2.0),
                              np.minimum(stderr[inside], selection.floor[at]))
    with np.errstate(divide="ignore", invalid="ignore"):
        phase = np.where(fit.amplitudes > 0, stderr / fit.amplitudes, np.inf)
    phase = np.where(inside, phase, fit.phase_stderr_rad)
    return dataclasses.replace(selection, fit=dataclasses.replace(fit, amplitude_stderr=stderr, phase_stderr_rad=phase))


def _broadband(points: Points, samp: Sampling, selection: Selection, predicted: tuple[int, ...]) -> Broadband | None:
    resid = residual(points, selection.fit)
    top = selection.searched_order
    # each direction on its own where each resolves all but the band's last few orders (holds on one
    # grid per direction resolve a little less than the two together: cm12n14p 494 of 496, where
    # cells of both would stop at 255 and the model read 1.4-1.6x the oracle); further below the band
    # top (jittered angles), the cells' exact FFT leaks less
    halves = _halves(points, resid, [points.direction == d for d in (1, -1)], top)
    if halves is not None:
        return fit_broadband_halves(*halves, exclude=selection.orders, predicted=predicted)
    # one direction swept twice or more: the two halves of its travel measure the noise as two directions do
    half = points.pass_half_difference
    measured = np.isfinite(half) if half is not None else np.zeros(len(points), dtype=bool)
    if not points.both_directions and measured.mean() >= RESOLVED_SHARE:
        each = sampling(points.angle_rad[measured]).resolvable_order
        if each >= RESOLVED_SHARE * top:
            each = min(each, top)
            mean = harmonic_coefficients(points.angle_rad, resid, each)
            difference = harmonic_coefficients(points.angle_rad[measured], half[measured], each)
            return fit_broadband_halves(mean + difference, mean - difference, each, exclude=selection.orders,
                                        predicted=predicted, halves="passes")
    # one direction measured by two inputs or more (maps of one motor, lined up in step 0): likewise,
    # each input's coefficients on its own angles, which need not be another's (a frame shifted by a
    # fraction of a count)
    runs = np.unique(points.run) if points.run is not None else ()
    if not points.both_directions and len(runs) >= 2:
        halves = _halves(points, resid, [points.run == r for r in runs], top)
        if halves is not None:
            return fit_broadband_halves(*halves, exclude=selection.orders, predicted=predicted, halves="repeats")
    grid = cell_grid(points.angle_rad, resid, points.direction, samp, top)
    # a grid whose orders below its half the selection holds already has none to fit or hold out
    # (clustered angles, 94 a revolution, on 64 cells: every held-out error infinite)
    if grid is None or set(range(1, min(top, grid.size // 2 - 1) + 1)) <= set(selection.orders):
        return None
    return fit_broadband(grid, top, exclude=selection.orders, predicted=predicted)


def _halves(points: Points, resid: np.ndarray, masks: list[np.ndarray], top: int):
    """The residual's coefficients in the parts ``masks`` select (two directions, or two inputs or
    more), each on its own angles, as the two halves :func:`.broadband.fit_broadband_halves` takes:
    their mean plus and minus the RMS noise of that mean, order by order, sum |c_r - mean|^2 /
    (k (k - 1)) over the k parts (for two, half their difference's power); with the order every
    part resolves. None where a part resolves less than all but the last 1/64 of the searched
    orders ``top``."""
    each = min((sampling(points.angle_rad[mask]).resolvable_order if mask.any() else 0) for mask in masks)
    if each < RESOLVED_SHARE * top:
        return None
    each = min(each, top)
    parts = np.stack([harmonic_coefficients(points.angle_rad[mask], resid[mask], each) for mask in masks])
    mean = parts.mean(axis=0)
    noise = np.sqrt(np.sum(np.abs(parts - mean) ** 2, axis=0) / (len(masks) * (len(masks) - 1)))
    return mean + noise, mean - noise, each
