"""Piccoli & Yim's position-hold collection: hold the rotor at many angles, both directions.

The grid is N angles ``2*pi*k/N`` in the encoder frame. Each pass visits its points in
order of travel, forward then backward, so every point is approached from one side by one
grid step: the holding effort then carries the friction with one sign, and the forward /
backward average cancels it; interleaved passes creep over the extra grid steps to the next
point, so each approach ends as on a one-pass grid. At each point: ramp there, wait until
settled (|mean velocity| and |mean position error| below thresholds for a dwell; per-attempt timeout),
average the effort over a window and record the **measured** angle. The approach ends
with a slow creep: a PI controller overshoots a ramp that stops abruptly, and a rotor that
came back last rests with the friction of the wrong sign. A point that does not
settle is re-approached once, then kept but marked bad.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from ..device.errors import DeviceFault
from ..device.values import SAMPLE_DTYPE
from ..progress import Progress
from .convergence import HarmonicConvergence
from .recorder import Recorder
from .settings import HoldSettings

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class HoldTarget:
    """One planned hold: grid point ``point`` of ``pass_index``, approached in ``direction``.

    ``index`` is the grid index continued across turns (``point = index mod N``), so the
    commanded angle ``2*pi*index/N`` follows the travel without wrapping.
    """

    pass_index: int
    direction: int
    point: int
    index: int

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.pass_index, self.direction, self.point)


def _bit_reversed(i: int, n: int) -> int:
    """Visit order of interleaved subsets: 0, n/2, n/4, 3n/4, ... (plain order unless n is 2^m)."""
    if n & (n - 1):
        return i
    bits = n.bit_length() - 1
    return int(format(i, f"0{bits}b")[::-1], 2) if bits else 0


def plan_holds(settings: HoldSettings, start_index: int) -> list[HoldTarget]:
    """Every hold of the collection in order, starting near grid index ``start_index``.

    With both directions a pass goes up then comes back; a one-direction pass continues
    onto the next turn instead of travelling back.
    """
    n, passes = settings.points, settings.passes
    per_pass = n // passes
    signs = settings.direction_signs
    plan: list[HoldTarget] = []
    base = start_index
    for p in range(passes):
        offset = _bit_reversed(p, passes)
        first = base + (offset - base) % passes
        indices = [first + passes * i for i in range(per_pass)]
        if signs == (-1,):
            indices = [i - n for i in indices]
        for d in signs:
            for index in indices if d > 0 else indices[::-1]:
                plan.append(HoldTarget(p, d, index % n, index))
        if len(signs) == 1:
            base += signs[0] * n
    return plan


def run_holds(rec: Recorder, settings: HoldSettings, targets: Iterable[HoldTarget], *, position_rad: float,
              turn_offset: int, progress: Progress, convergence: HarmonicConvergence | None,
              on_point: Callable[[dict], None], say: Callable[[str], None]) -> bool | None:
    """Hold at each target in order; ``on_point(summary)`` gets each point's summary.

    ``turn_offset`` (whole turns) maps the plan onto the device's multi-turn angle; ``say``
    reports convergence estimates. Returns converged (None without ``until_converged``).
    """
    n = settings.points
    step_index = settings.passes
    targets = list(targets)
    previous: HoldTarget | None = None
    phase: tuple[int, int] | None = None
    converged: bool | None = False if settings.until_converged else None
    bad_in_phase = 0
    for i, target in enumerate(targets):
        if (target.pass_index, target.direction) != phase:
            phase = (target.pass_index, target.direction)
            total = sum(1 for t in targets if (t.pass_index, t.direction) == phase)
            progress.begin(f"hold {_name(target.direction)} pass {target.pass_index + 1}/{settings.passes}", total)
            done_in_phase, bad_in_phase = 0, 0
        goal = TWO_PI * (target.index + turn_offset * n) / n
        contiguous = (previous is not None and (previous.pass_index, previous.direction) == phase
                      and target.index - previous.index == target.direction * step_index)
        if not contiguous:  # approach from one grid step before, in the pass direction
            before = goal - target.direction * settings.step_rad
            rec.move(position_rad, before, settings.move_speed_rad_s, direction=target.direction,
                     pass_index=target.pass_index, point=target.point)
            position_rad = before
        summary = _hold_point(rec, settings, target, position_rad, goal, turn=(target.index + turn_offset * n) // n)
        position_rad = goal
        previous = target
        on_point(summary)
        done_in_phase += 1
        bad_in_phase += not summary["ok"]
        if not summary["ok"]:
            progress.note(f"point {target.point} ({_name(target.direction)}) did not settle twice: marked bad")
        progress.advance(done_in_phase, f"effort {summary['effort_mean']:+.4f} {rec.effort_unit}")
        last_of_phase = i + 1 == len(targets) or (targets[i + 1].pass_index, targets[i + 1].direction) != phase
        if last_of_phase:
            progress.end(f"{done_in_phase} points, {bad_in_phase} bad, device time {rec.device_time_s:.1f} s")
        if convergence is not None:
            if summary["ok"]:
                convergence.add(summary["angle_rad"], summary["effort_mean"], summary["direction"])
            last_of_pass = i + 1 == len(targets) or targets[i + 1].pass_index != target.pass_index
            if last_of_pass and convergence.after_pass(target.pass_index + 1, say):
                converged = True
                break
    return converged


def _hold_point(rec: Recorder, settings: HoldSettings, target: HoldTarget, position_rad: float,
                goal_rad: float, turn: int) -> dict:
    """Move onto one point, settle (retry once), average; the point's summary."""
    tags = dict(direction=target.direction, pass_index=target.pass_index, point=target.point)
    settled, settle_s, window = _approach_and_hold(rec, settings, position_rad, goal_rad, tags)
    attempts = 1
    if not settled:
        rec.log("warning", f"point {target.point} ({_name(target.direction)}, pass {target.pass_index + 1}) "
                           f"did not settle in {settings.timeout_s:g} s: retrying")
        before = goal_rad - target.direction * settings.step_rad
        rec.move(goal_rad, before, settings.move_speed_rad_s, **tags)
        settled, settle_s, window = _approach_and_hold(rec, settings, before, goal_rad, tags)
        attempts = 2
        if not settled:
            rec.log("error", f"point {target.point} ({_name(target.direction)}, pass {target.pass_index + 1}) "
                             "did not settle twice: marked bad")
    rec.flush()
    angle = window["angle_rad"]
    return {
        "point": target.point,
        "direction": target.direction,
        "pass": target.pass_index,
        "session": rec.session,
        "commanded_rad": TWO_PI * target.point / settings.points,
        "angle_rad": float(np.mean(angle)) - TWO_PI * turn,  # on the commanded angle's turn
        "angle_std_rad": float(np.std(angle)),
        "effort_mean": float(np.mean(window["effort"])),
        "effort_std": float(np.std(window["effort"], ddof=1)) if len(window) > 1 else float("nan"),
        "n_samples": int(len(window)),
        "settle_s": settle_s,
        "attempts": attempts,
        "ok": settled,
        "velocity_mean_rad_s": float(np.mean(window["velocity_rad_s"])),
        "position_error_mean_rad": float(np.mean(window["setpoint_rad"] - angle)),
        "temperature_c": float(np.mean(window["temperature_c"])),
        "time_s": float(0.5 * (window["time_s"][0] + window["time_s"][-1])),
        "window_start_s": float(window["time_s"][0]),
        "window_end_s": float(window["time_s"][-1]),
    }


def _approach_and_hold(rec: Recorder, settings: HoldSettings, start_rad: float, goal_rad: float,
                       tags: dict) -> tuple[bool, float, np.ndarray]:
    """Ramp onto a point, creeping over the last stretch (the rotor arrives moving slowly in
    the approach direction and stops without overshooting, so the effort it rests at carries
    the friction with the pass's sign), then settle and average: "ramp to target, dwell,
    report". The creep, the dwell and the averaging window are one device stream (no gaps
    on a real-time device); the settle criterion is checked every ``check_s`` of it: the
    last ``dwell_s`` still (|mean velocity|) and on target (|mean position error|).
    Returns (settled, seconds from arrival to settled or to the timeout, the window).

    A move longer than one grid step (interleaved passes: P steps) creeps its extra steps too, so
    the fast part of every approach is the one-pass grid's: ramped over P steps, the rotor was
    still faster than the creep when it arrived, and a gbm2804 unit rested with the friction of the
    wrong sign at 9 % of its points (2 passes: holds 2.7-5.9 % off the true cogging, 1.7-1.9 % in one)."""
    distance, step = abs(goal_rad - start_rad), settings.step_rad
    extra = distance - step if distance > step * (1 + 1e-9) else 0.0
    creep = min(distance, settings.creep_speed_rad_s * settings.creep_s + extra)
    before = goal_rad - np.copysign(creep, goal_rad - start_rad)
    if before != start_rad:
        rec.move(start_rad, before, settings.approach_speed_rad_s, **tags)
    rate = rec.device.decimation(rec.rate_hz).rate_hz
    ramp_s = rec.device.start_move(before, goal_rad, settings.creep_speed_rad_s) if goal_rad != before else 0.0

    def count(seconds: float) -> int:  # samples in a stream of that length (as Device.stream counts)
        return max(1, int(round(seconds * rate)))

    n_ramp = int(round(ramp_s * rate))
    n_check, n_window = count(settings.check_s), count(settings.average_s)
    need = max(1, math.ceil(settings.dwell_s / settings.check_s - 1e-9))
    recent: deque[np.ndarray] = deque(maxlen=need)
    pending = np.empty(0, SAMPLE_DTYPE)
    window: list[np.ndarray] = []
    settled, arrival_s, elapsed = False, None, 0.0

    def take(samples: np.ndarray) -> None:
        """Cut what arrived into the ramp, check-sized pieces, then the window; record each."""
        nonlocal pending, settled, arrival_s, elapsed
        pending = np.concatenate([pending, samples])
        while True:
            if arrival_s is None:  # the ramp
                if len(pending) < n_ramp:
                    return
                part, pending = pending[:n_ramp], pending[n_ramp:]
                rec.record(part, **tags)
                arrival_s = rec.last_time_s
                continue
            done = sum(map(len, window))
            if settled or elapsed >= settings.timeout_s - 1e-9:  # the window
                size = n_window - done
                if size <= 0 or len(pending) < size:
                    return
                part, pending = pending[:size], pending[size:]
                rec.record(part, measure=True, **tags)
                window.append(part)
                continue
            if len(pending) < n_check:
                return
            part, pending = pending[:n_check], pending[n_check:]
            rec.record(part, **tags)
            elapsed = float(part["time_s"][-1]) - arrival_s
            recent.append(part)
            if len(recent) == need:
                dwell = np.concatenate(recent)
                still = abs(float(np.mean(dwell["velocity_rad_s"]))) < settings.settle_velocity_rad_s
                on_target = abs(float(np.mean(dwell["setpoint_rad"] - dwell["angle_rad"]))) < settings.settle_position_rad
                settled = still and on_target

    def run(samples_s: float) -> None:
        try:
            for samples in rec.device.stream_chunks(samples_s, rec.rate_hz, settings.check_s):
                take(samples)
        except DeviceFault as exc:
            rec.record(np.concatenate([pending, exc.samples]), **tags)
            raise

    if rec.device.runs_moves:  # ramp, dwell, window: the common case in one stream
        run((n_ramp + need * n_check + n_window) / rate)
    else:  # host-side stepping: the host stops the setpoint on the goal before the dwell
        if n_ramp:
            run(n_ramp / rate)
        rec.device.end_move(goal_rad)
        run((need * n_check + n_window) / rate)
    while sum(map(len, window)) < n_window:  # not settled at the first check: go on piece by piece
        due = n_check if not settled and elapsed < settings.timeout_s - 1e-9 else n_window - sum(map(len, window))
        run((due - len(pending)) / rate)
    return settled, elapsed, np.concatenate(window)


def _name(direction: int) -> str:
    return "fwd" if direction > 0 else "bwd"
