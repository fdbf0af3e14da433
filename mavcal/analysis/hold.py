"""Holds: the drift a stuck rotor's velocity integrator adds while the effort is averaged.

A rotor held by static friction does not move, so the position error it stopped with stays,
and the velocity loop's integrator integrates it (through the position gain): the effort drifts
at ``gain * position error`` [effort unit / s] until the rotor slips. The error a creeping rotor
stops with follows the cogging it was fighting (the loop's dynamic compliance), alike in both
directions, so the drift adds to the cogging where the direction average cannot cancel it:
on joint24n22p order 264 read 5.5 % high, most of a 2.9 % model error. Without friction there
is no such drift (the rotor moves and the error closes), and the same order reads true.

Every hold's window gives its drift rate; against the position error since the approach ended
(and the direction, for the friction that relaxes) that is one linear law for the whole
recording, known far better than any single window's slope. The error over that whole stretch,
not the window's alone, is what the integrator integrated, and it carries less of the
encoder's noise (gbm2804 unit 1: 1.12 % model error with the window's error, 0.79 % with it).
Each hold's effort is then taken back along that law to the moment its approach ended, before
the drift began, less each direction's mean change: the friction and the offset stay as
measured (they would otherwise depend on how long each hold took to settle). The correction
uses the law, not the window's own slope, which would triple the noise of each point; and only
where the gain stands out of its standard error on the integrator's side: an error ahead of
the rotor raises the effort toward it, so the gain is positive. A device whose integrator is
still shows none, and a rotor that does not stick can show a negative one (the loop closing
its error as the rotor moves: gbm2804 without friction, -18 +- 1.5, which taken out raised the
model error from 0.20 to 0.31 %); their holds are left as measured.

A rotor that creeps through its window (a few mrad/s on the simulator's gimbal and joint profiles)
is no longer where it arrived: the effort taken back to the arrival belongs to the angle it had
then, the window's mean angle less its mean velocity times the time since arrival
(:func:`arrival_travel`). With both directions the two travels are opposite and the direction
average cancels them to first order; each hold's estimate (the window's mean velocity) would only
add its noise (cm12n14p holds: model errors 4-12 % higher with it, units 0-5). With one direction
nothing cancels them, and the effort read at the window's angle is the cogging shifted by the
travel: a shift of 0.2-0.3 mrad explained most of forward-only hold errors (gbm2804, joint24n22p).

Pure functions on arrays; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_HOLDS = 16  # fewer windows with a measured drift rate give no law worth applying
MIN_GAIN_T = 3.0  # the gain must be this many standard errors above zero to be taken out
# What is known of the law's effect on the selected orders, 1 sigma, as a fraction of it. The law
# is linear in the stuck rotor's position error, and what the integrator did since the approach
# ended is not measured, so one run cannot check it. On the simulator the error it leaves differs
# by motor and by the directions measured: the share of its effect that the measured model error
# implies (sqrt((measured^2 - predicted without it^2) / effect^2), bench/fit_sim.py) is 0.07-0.34
# on the forward-only holds of gbm2804 and joint24n22p and up to 0.72 on gbm2804's two-direction
# holds, whose effect the direction average mostly cancels. The value was chosen on units 0-2 of
# every profile (both directions and forward only, sweeps and holds: the most rows predicted
# within +-35 %, then the least worst ratio; 0.13-0.21 tie at 54 of 60) and checked on held-out
# units: 3-5, 58 of 60 within (54 with the third chosen before the friction-ripple step of
# :mod:`.sidebands` lowered the forward holds' errors), and units 6-8 of the three profiles whose
# law applies (gbm2804, joint24n22p, cm12n14p; holds), 18 of 18 (15). gbm2804's two-direction holds
# stay under-predicted (0.58-0.83x): their law error does not cancel in the direction average as its
# effect does, and no one share fits them and the forward holds alike.
LAW_UNCERTAINTY = 0.2


@dataclass(frozen=True)
class IntegratorDrift:
    """The drift law fitted to the holds' windows: rate = offset + per_direction * direction +
    gain * position error. Rates in the effort unit per second."""

    gain_per_s_rad: float  # drift rate per rad of position error [effort unit / (s rad)]
    gain_stderr: float
    offset_per_s: float
    per_direction_per_s: float  # + forward, - backward: friction relaxing in the friction band
    explained: float  # share of the windows' drift-rate variance the law explains (R^2)
    holds: int  # windows it rests on
    correction_rms: float  # RMS of what taking every hold back to its arrival changed [effort unit]
    applied: bool  # False: the gain did not stand above its standard error; the holds are as measured

    def as_dict(self) -> dict:
        return {"gain_per_s_per_rad": self.gain_per_s_rad, "gain_stderr": self.gain_stderr,
                "offset_per_s": self.offset_per_s, "per_direction_per_s": self.per_direction_per_s,
                "explained": self.explained, "holds": self.holds, "correction_rms": self.correction_rms,
                "applied": self.applied,
                "method": "effort taken back to the end of each hold's approach along the drift rate the windows "
                          "show against their position error (the velocity integrator of a rotor stuck in the "
                          "friction band)"}


def at_arrival(effort: np.ndarray, rate_per_s: np.ndarray, position_error_rad: np.ndarray, direction: np.ndarray,
               since_arrival_s: np.ndarray) -> tuple[np.ndarray, IntegratorDrift | None]:
    """Each hold's mean ``effort`` taken back to the end of its approach (``since_arrival_s``
    before the window's centre) along the drift law fitted to every window's ``rate_per_s``
    against its ``position_error_rad`` and ``direction``; with the law. Unchanged when the law's
    gain is less than MIN_GAIN_T standard errors above zero, and (with None) when fewer than
    MIN_HOLDS windows have every value finite."""
    effort = np.asarray(effort, dtype=float)
    columns = np.column_stack([np.ones(effort.size), np.asarray(direction, float),
                               np.asarray(position_error_rad, float)])
    rate = np.asarray(rate_per_s, dtype=float)
    since = np.asarray(since_arrival_s, dtype=float)
    usable = np.isfinite(rate) & np.isfinite(columns).all(axis=1) & np.isfinite(since)
    if usable.sum() < MIN_HOLDS or np.ptp(columns[usable, 2]) == 0:
        return effort, None
    x, y = columns[usable], rate[usable]
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    residual = y - x @ coef
    dof = max(int(usable.sum()) - 3, 1)
    covariance = np.linalg.pinv(x.T @ x) * float(residual @ residual) / dof
    variance = float(np.var(y))
    stderr = math.sqrt(max(float(covariance[2, 2]), 0.0))
    applied = float(coef[2]) >= MIN_GAIN_T * stderr
    change = np.where(usable & applied, (columns @ coef) * since, 0.0)
    # only what varies with angle: each direction's mean stays as measured, so the friction and the
    # offset do not depend on how long the holds took to settle (real-time and lock-stepped runs of
    # one motor settle differently)
    for d in np.unique(columns[:, 1]):
        side = (columns[:, 1] == d) & usable & applied
        if side.any():
            change[side] -= change[side].mean()
    drift = IntegratorDrift(
        gain_per_s_rad=float(coef[2]), gain_stderr=stderr, offset_per_s=float(coef[0]),
        per_direction_per_s=float(coef[1]), explained=1.0 - float(np.var(residual)) / variance if variance > 0 else 0.0,
        holds=int(usable.sum()), correction_rms=float(np.sqrt(np.mean(change**2))), applied=applied)
    return effort - change, drift


def arrival_travel(velocity_rad_s: np.ndarray | None, since_arrival_s: np.ndarray,
                   drift: IntegratorDrift | None) -> np.ndarray:
    """How far [rad] each hold's rotor moved from the end of its approach to its window's centre:
    the window's mean ``velocity_rad_s`` times ``since_arrival_s``, where the drift law took the
    effort back to the arrival (0 elsewhere, and where either is not finite)."""
    size = np.asarray(since_arrival_s).size
    if velocity_rad_s is None or drift is None or not drift.applied:
        return np.zeros(size)
    travel = np.asarray(velocity_rad_s, dtype=float) * np.asarray(since_arrival_s, dtype=float)
    return np.where(np.isfinite(travel), travel, 0.0)
