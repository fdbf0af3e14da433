"""All inputs of one fit as one set of points: the data the analysis works on.

Several waveforms (a forward file and a backward file, holds and sweeps, repeated passes)
are combined here after each is brought to the same footing: sweeps corrected for inertia
and drag (:mod:`.sweep`), holds taken back to the end of their approach (:mod:`.hold`),
angles wrapped to one revolution of the shared encoder frame, and one effort unit for all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..angles import AngleFrame, wrap_angle
from ..errors import InputError
from ..waveform import Waveform
from .hold import LAW_UNCERTAINTY, arrival_travel, at_arrival
from .inertia import ACCEL_WINDOWS
from .sweep import SWEEP_BINS, MotorConstants, correct_sweep, thin

MIN_POINTS = 8  # distinct angles below which no harmonic model is attempted
THIN_POINTS_ABOVE = 4 * SWEEP_BINS  # points per direction beyond which non-sweep inputs are binned too
REPEAT_TOLERANCE = 0.1  # of the sampling's spacing: two points closer than this measured one angle twice


@dataclass
class Points:
    """Effort at wrapped mechanical angles [rad, 0..2π, encoder frame], with travel direction."""

    angle_rad: np.ndarray
    direction: np.ndarray  # +1 forward, -1 backward
    effort: np.ndarray  # effort_unit; sweeps already corrected for inertia and drag
    effort_unit: str
    frame: AngleFrame
    temperature_c: np.ndarray  # nan where not recorded
    hold_sem: np.ndarray  # standard error of each hold's mean effort [effort_unit]; nan if unknown
    notes: list[str] = field(default_factory=list)
    sweep: dict = field(default_factory=dict)  # what the sweep correction removed
    hold: dict = field(default_factory=dict)  # the holds' integrator drift taken out, per input
    probe: Points | None = None  # the sweeps' speed probe, corrected alike (see .speed)
    probe_speeds_rad_s: tuple[float, float] | None = None  # (sweep speed, probe speed)
    # [effort_unit] per point: how far a correction may be off, one error shared by every point: a
    # sweep's by its constants' tolerances (:class:`.sweep.SweepPoints`), a hold's drift law by
    # :data:`.hold.LAW_UNCERTAINTY`; 0 where nothing was corrected; None: not known
    correction_stderr: np.ndarray | None = None
    # [rad] per point: how far a sweep's rotor turned in the current loop's delay, signed with its
    # travel (the effort there is the torque that far on); 0 for holds and where not known; None: none
    lag_rad: np.ndarray | None = None
    # [effort_unit] per point: half the difference of a sweep's two halves in the point's angle bin
    # (:func:`.sweep.pass_half_difference`): the noise of their mean; nan where not measured; None: none
    pass_half_difference: np.ndarray | None = None
    run: np.ndarray | None = None  # per point: which input it came from (0, 1, ...); None: not known

    def __len__(self) -> int:
        return int(self.angle_rad.size)

    @property
    def both_directions(self) -> bool:
        return bool((self.direction > 0).any() and (self.direction < 0).any())

    @property
    def direction_label(self) -> str:
        if self.both_directions:
            return "both"
        return "forward" if (self.direction > 0).all() else "backward"

    def weights(self) -> np.ndarray:
        """Weights that give each direction half the say, however many points it has:
        the least-squares fit then is the fit of the direction average."""
        w = np.ones(len(self))
        if self.both_directions:
            for d in (1, -1):
                mask = self.direction == d
                w[mask] = len(self) / (2.0 * mask.sum())
        return w

    def repeat_pairs(self, tolerance_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Index pairs (i, j) of points measured twice: same direction, angles closer than
        ``tolerance_rad`` (a repeated measurement, e.g. a second map or pass). Each point is
        in at most one pair."""
        order = np.lexsort((self.angle_rad, self.direction))
        a, d = self.angle_rad[order], self.direction[order]
        close = (np.diff(a) < tolerance_rad) & (d[1:] == d[:-1])
        first, second = [], []
        k = 0
        while k < close.size:
            if close[k]:
                first.append(order[k])
                second.append(order[k + 1])
                k += 2
            else:
                k += 1
        return np.asarray(first, dtype=np.int64), np.asarray(second, dtype=np.int64)

    def shifted(self, offset_rad: float) -> Points:
        """A copy with each direction's angles moved by half of ``offset_rad`` toward the other:
        ``angle + direction * offset/2`` (corrects a forward/backward angle offset)."""
        copy = Points(**{**self.__dict__})
        copy.angle_rad = wrap_angle(self.angle_rad + self.direction * offset_rad / 2.0)
        if self.probe is not None:
            copy.probe = self.probe.shifted(offset_rad)
        return copy


def build_points(waveforms: list[Waveform], motor: MotorConstants, max_order: int,
                 probe_order: int | None = None) -> Points:
    """Combine ``waveforms`` into :class:`Points`; raise :class:`InputError` naming the file
    when inputs cannot be combined or are too few to fit. A sweep's speed probe goes into
    ``probe``, its acceleration filter set for orders up to ``probe_order`` (the longest
    window: one direction has nothing to choose it by); without ``probe_order`` it is left out."""
    if not waveforms:
        raise InputError("no input waveforms")
    units = {w.effort_unit for w in waveforms}
    if len(units) > 1:
        listing = ", ".join(f"{w.source} ({w.effort_unit})" for w in waveforms)
        raise InputError(f"inputs mix effort units: {listing}; convert them to one unit first")
    frames = {(w.frame.zero_counts, w.frame.direction) for w in waveforms}
    if len(frames) > 1:
        raise InputError("inputs are in different angle frames (encoder zero or direction differ): "
                         "fit them separately and use --compare")
    cprs = {w.frame.cpr for w in waveforms if w.frame.cpr}
    if len(cprs) > 1:
        raise InputError(f"inputs disagree on the encoder resolution ({', '.join(map(str, sorted(cprs)))} cpr)")
    frame = next((w.frame for w in waveforms if w.frame.cpr), waveforms[0].frame)
    parts: list[tuple[np.ndarray, ...]] = []
    probes: list[tuple[np.ndarray, ...]] = []
    speeds: set[tuple[float, float]] = set()
    notes: list[str] = []
    sweep: dict = {}
    hold: dict = {}
    # the low-pass before binning (.sweep.filter_samples) where both directions were swept: their difference
    # measures the filtered noise under the signal. One direction's estimates of the content a model leaves
    # out over-count once that noise is lower (forward sweeps predicted within +-35 %: 29 -> 24 of 30), so
    # its sweeps are binned as they come
    both = {1, -1} <= {int(d) for w in waveforms if w.kind == "sweep" for d in np.unique(w.direction)}
    for w in waveforms:
        if len(w) == 0:
            raise InputError(f"{w.source}: no data points")
        bad = set(np.unique(w.direction).tolist()) - {1, -1}
        if bad:
            raise InputError(f"{w.source}: direction must be +1 or -1 (found {sorted(bad)[0]})")
        nan = np.full(len(w), np.nan)
        if w.kind == "sweep":
            w, probe = w.split_speed_probe()
            s = correct_sweep(w, motor, max_order, low_pass=both)
            if probe is not None and probe_order:  # it takes the sweep's inertial scale: one factor error for both
                # low-passed as the sweep is where it ran both ways (the forward-only probe older recordings
                # hold: as it was); drone1306 unit 0: the change's noise at order 36 7.7e-5 -> 3.8e-5 A
                p = correct_sweep(probe, motor, probe_order, accel_window=max(ACCEL_WINDOWS), scale=s.inertia_scale,
                                  low_pass=both and {1, -1} <= set(np.unique(probe.direction).tolist()))
                probes.append((p.angle_rad, p.direction, p.effort, p.correction_stderr))
                speeds.add((float(w.sweep_speed_rad_s[0]), float(probe.sweep_speed_rad_s[0])))
            elif probe is not None:
                notes.append(f"{w.source}: its speed probe is not used: no order to test for ripple that grows with "
                             "speed without slots and poles")
            notes += s.notes
            sweep[w.source] = {"inertial_rms_removed": None if math.isnan(s.inertial_rms) else s.inertial_rms,
                               "viscous_per_rad_s": s.viscous_per_rad_s, "points_after_thinning": int(s.angle_rad.size),
                               "acceleration_window_periods": s.accel_window,
                               "inertia_scale": s.inertia_scale[0], "inertia_scale_stderr": s.inertia_scale[1],
                               "current_loop_lag_rad": float(np.max(np.abs(s.lag_rad), initial=0.0)),
                               "low_pass_full_to_order": s.low_pass_order}
            parts.append((s.angle_rad, s.direction, s.effort, s.temperature_c, np.full(s.angle_rad.size, np.nan),
                          s.correction_stderr, np.zeros(s.angle_rad.size), s.lag_rad, s.half_difference))
        else:
            sem = nan
            if w.effort_std is not None and w.n_samples is not None:
                sem = np.asarray(w.effort_std, float) / np.sqrt(np.maximum(np.asarray(w.n_samples, float), 1.0))
            temperature = nan if w.temperature_c is None else np.asarray(w.temperature_c, float)
            effort, stderr, travel = w.effort, np.zeros(len(w)), np.zeros(len(w))
            if w.effort_rate_per_s is not None and w.position_error_rad is not None and w.since_arrival_s is not None:
                effort, drift = at_arrival(w.effort, w.effort_rate_per_s, w.position_error_rad, w.direction,
                                           w.since_arrival_s)
                if drift is not None:
                    hold[w.source] = drift.as_dict()
                    stderr = LAW_UNCERTAINTY * (w.effort - effort)
                    travel = arrival_travel(w.velocity_rad_s, w.since_arrival_s, drift)
            if max((w.direction == d).sum() for d in (1, -1)) > THIN_POINTS_ABOVE:
                # millions of points (a torque-sensor log): their means in fine angle bins, as for sweeps
                angle, direction, effort, temperature, stderr = thin(wrap_angle(w.angle_rad), w.direction,
                                                                     effort.astype(float), temperature, stderr)
                notes.append(f"{w.source}: {len(w)} points averaged into {angle.size} angle bins")
                parts.append((angle, direction.astype(np.int8), effort, temperature, np.full(angle.size, np.nan),
                              stderr, np.zeros(angle.size), np.zeros(angle.size), np.full(angle.size, np.nan)))
            else:
                parts.append((wrap_angle(w.angle_rad), w.direction.astype(np.int8), effort, temperature, sem, stderr,
                              travel, np.zeros(len(w)), nan))
        notes += list(w.metadata.get("notes", []))
    angle, direction, effort, temperature, sem, stderr, travel, lag, halves = (np.concatenate(column)
                                                                              for column in zip(*parts))
    if np.any(travel) and len(np.unique(direction)) == 1:
        # one direction: nothing cancels the travel since arrival (see .hold); both: their average does
        angle = wrap_angle(angle - travel)
        moved = travel[travel != 0]
        notes.append(f"one direction: each hold taken back to the angle its rotor arrived at (it crept on by "
                     f"{1e3 * float(np.sqrt(np.mean(moved**2))):.3g} mrad RMS before the window's centre)")
    if np.any(lag) and len(np.unique(direction)) == 1:
        # both: the lag is opposite in the two directions, and their average cancels it (see .quality.delay_uncertainty)
        notes.append(f"one direction: the sweep's effort runs ahead of the torque by the current loop's delay (the "
                     f"rotor turns {1e6 * float(np.max(np.abs(lag))):.3g} urad in it), a shift one direction "
                     "cannot tell from the cogging: the error it may leave is in the predicted remaining ripple")
    points = Points(angle, direction.astype(np.int8), effort, units.pop(), frame, temperature, sem, notes, sweep, hold,
                    correction_stderr=stderr, lag_rad=lag, pass_half_difference=halves,
                    run=np.concatenate([np.full(part[0].size, i) for i, part in enumerate(parts)]))
    if len(speeds) > 1:
        notes.append("the inputs' speed probes ran at different speeds: none is used")
    elif probes:
        p_angle, p_direction, p_effort, p_stderr = (np.concatenate(column) for column in zip(*probes))
        nan = np.full(p_angle.size, np.nan)
        points.probe = Points(p_angle, p_direction.astype(np.int8), p_effort, points.effort_unit, frame, nan, nan,
                              correction_stderr=p_stderr)
        points.probe_speeds_rad_s = speeds.pop()
    distinct = np.unique(np.round(points.angle_rad, 9)).size
    if distinct < MIN_POINTS:
        names = ", ".join(w.source for w in waveforms)
        raise InputError(f"{names}: only {distinct} distinct angle{'s' if distinct != 1 else ''}; "
                         f"a cogging fit needs at least {MIN_POINTS}")
    return points
