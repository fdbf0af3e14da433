"""Constant-velocity sweep collection: one revolution forward then back, every sample the link carries.

The position setpoint moves at the sweep speed (position mode with velocity feedforward, so
the rotor is held on the moving setpoint rather than left to stall on cogging), over the
revolution plus a run-up at each end; only samples whose setpoint lies inside the
revolution are marked as measured. Averaging forward and backward cancels Coulomb and
viscous friction and, to first order, the controller's phase lag; what is left is the
inertial share (see :func:`mavcal.collect.settings.default_sweep_speed`), which the raw
angle, velocity and time samples let the analysis correct offline.

With ``probe_speed_rad_s`` the passes are followed by one revolution at that speed in each
direction the sweep runs, whatever the convergence said: the speed probe, from which the
analysis tells the ripple that grows with speed (the driver's dead time, at 6 x pole pairs) from
cogging (:mod:`mavcal.analysis.speed`). Both ways, so that the probe's direction average cancels
what the sweep's does (the current loop's lag, the speed ripple's inertial effort out of phase
with the cogging): at the cogging's own orders those are larger than the ripple sought.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from ..device.values import Decimation
from ..errors import InputError
from ..progress import Progress
from .convergence import POINTS_PER_ORDER, HarmonicConvergence
from .recorder import Recorder
from .settings import SWEEP_CONTEXT_SHARE, SweepSettings, round_down

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Traverse:
    """One revolution of pass ``pass_index`` in ``direction``, over [start, start + 2*pi) (plan frame)."""

    pass_index: int
    direction: int
    start_rad: float  # lower end of the measured revolution, multi-turn, relative to the plan's start
    speed_rad_s: float  # commanded speed of the setpoint [rad/s, > 0]
    probe: bool = False  # the speed probe: run even after the passes converged

    @property
    def key(self) -> tuple[int, int]:
        return (self.pass_index, self.direction)


def plan_sweep(settings: SweepSettings) -> list[Traverse]:
    """Every traverse in order. Both directions: up then back over one revolution; one
    direction: each pass continues onto the next turn instead of travelling back. The speed
    probe, if any, last: over the first pass's revolution in each of the sweep's directions
    (pass index = revolutions)."""
    signs = settings.direction_signs
    plan = []
    lower = 0.0 if signs != (-1,) else -TWO_PI
    for p in range(settings.revolutions):
        for d in signs:
            plan.append(Traverse(p, d, lower, settings.speed_rad_s))
        if len(signs) == 1:
            lower += signs[0] * TWO_PI
    if settings.probe_speed_rad_s:
        first = 0.0 if signs != (-1,) else -TWO_PI
        plan += [Traverse(settings.revolutions, d, first, settings.probe_speed_rad_s, probe=True) for d in signs]
    return plan


def link_speed_limit(decimation: Decimation, max_order: int, revolutions: int) -> float:
    """The fastest sweep [rad/s] whose samples, at the rate ``decimation`` delivers, give order
    ``max_order`` POINTS_PER_ORDER angles a cycle: in each revolution where each sample is the mean of
    its cycles, else over all ``revolutions``."""
    passes = 1 if decimation.boxcar else revolutions
    return decimation.rate_hz * TWO_PI * passes / (POINTS_PER_ORDER * max_order)


def check_link_rate(settings: SweepSettings, decimation: Decimation) -> None:
    """Refuse, before anything moves, a sweep whose samples at the rate the link carries cannot
    give its highest order the POINTS_PER_ORDER angles per cycle the fit and the convergence check
    need: in each revolution where the device averages each sample over its cycles (a mean over
    1/(4 k) of a revolution keeps order k at 0.90, over 1/k at none), else over all its passes
    (at 9600 baud: 10.6 samples/s, each the mean of 755 cycles, 94 a revolution at 0.71 rad/s,
    where order 252 needs 1008)."""
    fastest = link_speed_limit(decimation, settings.max_order, settings.revolutions)
    if settings.speed_rad_s > fastest * (1 + 1e-9):
        rate_hz, needed = decimation.rate_hz, POINTS_PER_ORDER * settings.max_order
        per_revolution = rate_hz * TWO_PI / settings.speed_rad_s
        got = (f"{per_revolution:.0f} per revolution, each the mean of {decimation.cycles} control cycles"
               if decimation.boxcar else f"{per_revolution * settings.revolutions:.0f} over its "
               f"{settings.revolutions} pass(es)")
        raise InputError(f"the link carries {rate_hz:.3g} samples/s: a sweep at {settings.speed_rad_s:g} rad/s gets "
                         f"{got}, where order {settings.max_order} needs {needed}; sweep at {round_down(fastest):g} "
                         "rad/s or slower (--speed), lower --max-order, use a faster link, or --method hold")


def run_sweep(rec: Recorder, settings: SweepSettings, traverses: Iterable[Traverse], *, origin_rad: float,
              position_rad: float, progress: Progress, convergence: HarmonicConvergence | None,
              on_traverse: Callable[[dict], None], say: Callable[[str], None]) -> bool | None:
    """Run the traverses (``origin_rad`` maps the plan onto the device angle; ``say`` reports
    convergence estimates); returns converged (None without ``until_converged``)."""
    traverses = list(traverses)
    converged: bool | None = False if settings.until_converged else None
    for i, trav in enumerate(traverses):
        if converged and not trav.probe:
            continue
        runup = trav.speed_rad_s * settings.runup_s
        lower = origin_rad + trav.start_rad
        upper = lower + TWO_PI
        start, end = (lower - runup, upper + runup) if trav.direction > 0 else (upper + runup, lower - runup)
        if abs(position_rad - start) > 1e-12:
            rec.move(position_rad, start, settings.move_speed_rad_s, direction=trav.direction,
                     pass_index=trav.pass_index)
        way = "fwd" if trav.direction > 0 else "bwd"
        title = (f"sweep {way} speed probe" if trav.probe else
                 f"sweep {way} pass {trav.pass_index + 1}/{settings.revolutions}")
        summary = _traverse(rec, settings, trav, start, end, lower, upper, progress, title,
                            None if trav.probe else convergence)
        position_rad = end
        on_traverse(summary)
        progress.end(f"{summary['n_samples']} samples at {trav.speed_rad_s:g} rad/s, "
                     f"speed ripple {summary['velocity_std_rad_s']:.3g} rad/s, device time {rec.device_time_s:.1f} s")
        last_of_pass = i + 1 == len(traverses) or traverses[i + 1].pass_index != trav.pass_index
        if convergence is not None and not trav.probe and last_of_pass and convergence.after_pass(trav.pass_index + 1, say):
            converged = True
    return converged


def _traverse(rec: Recorder, settings: SweepSettings, trav: Traverse, start: float, end: float, lower: float,
              upper: float, progress: Progress, title: str, convergence: HarmonicConvergence | None) -> dict:
    """Move the setpoint from ``start`` to ``end`` at the sweep speed (on the device's clock
    where it can: :meth:`Device.start_move`) as one stream, checked and recorded in chunks;
    the traverse's summary."""
    duration = rec.device.start_move(start, end, trav.speed_rad_s)
    chunks = max(1, math.ceil(duration / settings.chunk_s - 1e-9))
    progress.begin(title, chunks)

    # the revolution and, each side, the last SWEEP_CONTEXT_SHARE of the run-up: context for the
    # analysis's filters at the ends, which it drops again (analysis.inertia.fitted_motion)
    margin = trav.speed_rad_s * settings.runup_s * SWEEP_CONTEXT_SHARE

    def in_revolution(samples: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return (samples["setpoint_rad"] >= lower - margin) & (samples["setpoint_rad"] <= upper + margin)

    def recorded(samples: np.ndarray) -> np.ndarray:
        return in_revolution(samples, margin)

    measured = []
    chunk_samples = rec.stream_chunks(duration, settings.chunk_s, direction=trav.direction, pass_index=trav.pass_index,
                                      measure=recorded)
    for c, samples in enumerate(chunk_samples):
        inside = in_revolution(samples)
        measured.append(samples[inside])
        if convergence is not None:
            convergence.add(samples["angle_rad"][inside], samples["effort"][inside], trav.direction)
        progress.advance(min(c + 1, chunks), f"effort {rec.last_effort:+.4f} {rec.effort_unit}")
    rec.device.end_move(end)
    window = np.concatenate(measured)
    return {
        "pass": trav.pass_index,
        "direction": trav.direction,
        "session": rec.session,
        "speed_rad_s": trav.speed_rad_s,
        "n_samples": int(len(window)),
        "velocity_mean_rad_s": float(np.mean(window["velocity_rad_s"])),
        "velocity_std_rad_s": float(np.std(window["velocity_rad_s"])),
        "effort_mean": float(np.mean(window["effort"])),
        "temperature_c": float(np.mean(window["temperature_c"])),
        "window_start_s": float(window["time_s"][0]),
        "window_end_s": float(window["time_s"][-1]),
    }
