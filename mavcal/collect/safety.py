"""Host-side safety limits, checked on every sample a collection sees.

The device trips on its own limits too; these catch a motor that is saturated, slipping
or hot before the data (or the motor) is ruined, with a message that says which limit.
Position error and temperature abort at once; the effort limit aborts when exceeded for
longer than ``EFFORT_OVERLOAD_S`` without a break, so catching a falling arm on arming or
a sweep's turnaround (short, normal saturation) does not stop a run, but a stalled or
overloaded motor does.
"""

from __future__ import annotations

import numpy as np

from ..errors import ExitCode, MavcalError
from .settings import SafetyLimits

EFFORT_OVERLOAD_S = 0.1


class SafetyAbort(MavcalError):
    """A host-side safety limit stopped the collection (the motor is disarmed)."""

    exit_code = ExitCode.FAULT


class SafetyMonitor:
    """Checks consecutive chunks of samples; remembers an effort overload across chunks."""

    def __init__(self, limits: SafetyLimits, effort_unit: str):
        self.limits = limits
        self.effort_unit = effort_unit
        self._over_since_s: float | None = None  # device time the current effort overload began

    def check(self, samples: np.ndarray) -> None:
        """Raise :class:`SafetyAbort` naming the first limit the samples exceed."""
        if len(samples) == 0:
            return
        lim, t = self.limits, samples["time_s"]
        for name, values, limit, unit in (
            ("position error", np.abs(samples["setpoint_rad"] - samples["angle_rad"]), lim.position_error_rad, "rad"),
            ("temperature", samples["temperature_c"], lim.temperature_c, "degC"),
        ):
            over = np.nonzero(values > limit)[0]
            if over.size:
                i = int(over[0])
                raise SafetyAbort(f"{name} {values[i]:.4g} {unit} exceeded the limit {limit:.4g} {unit} "
                                  f"at device time {t[i]:.3f} s")
        effort = np.abs(samples["effort"])
        over = effort > lim.effort
        # device time each sample's overload run began (NaN where within the limit)
        starts = np.where(over & ~np.concatenate(([False], over[:-1])), t, np.nan)
        if over[0] and self._over_since_s is not None:
            starts[0] = self._over_since_s
        run_start = np.fmax.accumulate(np.where(over, starts, -np.inf))
        run_start[~over] = np.nan
        too_long = np.nonzero(over & (t - run_start >= EFFORT_OVERLOAD_S))[0]
        if too_long.size:
            i = int(too_long[0])
            raise SafetyAbort(f"effort {effort[i]:.4g} {self.effort_unit} above the limit {lim.effort:.4g} "
                              f"{self.effort_unit} for {EFFORT_OVERLOAD_S:g} s (device time {t[i]:.3f} s): "
                              "motor overloaded or stalled")
        self._over_since_s = float(run_start[-1]) if over[-1] else None
