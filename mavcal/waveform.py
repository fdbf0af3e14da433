"""A cogging waveform: effort measured against rotor angle, the common input of ``fit``.

Every source (mavcal MCAP recordings of holds or sweeps, CSV from a torque sensor, an ODrive
``.npy`` map dump) is read into :class:`Waveform`; the analysis never sees file formats.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .angles import AngleFrame

EFFORT_UNITS = ("A", "Nm", "duty")
# A sweep's traverses at a speed at least this multiple of its slowest are a speed probe (see
# mavcal.analysis.speed); closer speeds would amplify the probe's noise in the extrapolation.
MIN_PROBE_SPEED_RATIO = 1.5
# |effort| beyond this in any effort unit (A, Nm, duty) is no measurement of a small motor: inputs
# and models holding one are refused, so squares and sums of efforts stay finite.
MAX_ABS_EFFORT = 1e6


@dataclass
class Waveform:
    """Samples of effort vs angle. All arrays have one entry per sample (or hold point).

    ``direction`` is the approach / travel direction (+1 forward, -1 backward) and is what
    separates friction from cogging. For hold data, ``effort_std`` and ``n_samples`` carry
    the spread inside each hold, and ``velocity_rad_s`` its window's mean velocity (a creeping
    rotor's, see analysis.hold); for sweeps, ``velocity_rad_s`` and ``time_s`` allow correcting
    the inertial and viscous terms.
    """

    angle_rad: np.ndarray  # measured mechanical angle in ``frame`` (may be multi-turn)
    direction: np.ndarray  # +1 / -1
    effort: np.ndarray  # in ``effort_unit``
    effort_unit: str  # "A", "Nm" or "duty"
    kind: str  # "hold" or "sweep" (or "map" for a one-value-per-position import)
    source: str  # file the data came from
    frame: AngleFrame = field(default_factory=AngleFrame)
    time_s: np.ndarray | None = None
    velocity_rad_s: np.ndarray | None = None
    effort_std: np.ndarray | None = None
    n_samples: np.ndarray | None = None
    temperature_c: np.ndarray | None = None
    # sweeps: the commanded speed [rad/s, > 0] of the traverse each sample belongs to; a sweep
    # may hold traverses at two speeds (the faster one a speed probe, see analysis.speed)
    sweep_speed_rad_s: np.ndarray | None = None
    # holds: how the effort drifted through each averaging window [effort unit / s, least-squares
    # slope], the mean position error (setpoint - angle) [rad] from the end of the approach to the
    # window's end, and the time from the end of the approach to the window's centre [s] (see
    # analysis.hold)
    effort_rate_per_s: np.ndarray | None = None
    position_error_rad: np.ndarray | None = None
    since_arrival_s: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)  # profile, device info, method... if known

    def __post_init__(self):
        self.angle_rad = np.asarray(self.angle_rad, dtype=float)
        self.direction = np.asarray(self.direction, dtype=np.int8)
        self.effort = np.asarray(self.effort, dtype=float)
        n = self.angle_rad.size
        for name in _PER_SAMPLE[1:]:
            value = getattr(self, name)
            if value is not None and np.asarray(value).shape != (n,):
                raise ValueError(f"waveform {name} has {np.asarray(value).size} entries, angle has {n}")

    def __len__(self) -> int:
        return int(self.angle_rad.size)

    @property
    def directions(self) -> set[int]:
        return set(np.unique(self.direction).tolist())

    def split_speed_probe(self) -> tuple[Waveform, Waveform | None]:
        """(the samples at the slowest commanded speed, those at the fastest if it is a speed
        probe, else None). Samples at a third speed between them are in neither."""
        speed = self.sweep_speed_rad_s
        if speed is None or len(self) == 0:
            return self, None
        slow, fast = float(np.min(speed)), float(np.max(speed))
        if fast < MIN_PROBE_SPEED_RATIO * slow:
            return self, None
        return self.subset(speed == slow), self.subset(speed == fast)

    def subset(self, keep: np.ndarray) -> Waveform:
        """The samples where the boolean mask ``keep`` is true (every per-sample array cut alike)."""
        arrays = {name: None if getattr(self, name) is None else np.asarray(getattr(self, name))[keep]
                  for name in _PER_SAMPLE}
        return replace(self, **arrays)


_PER_SAMPLE = ("angle_rad", "direction", "effort", "time_s", "velocity_rad_s", "effort_std", "n_samples",
               "temperature_c", "sweep_speed_rad_s", "effort_rate_per_s", "position_error_rad", "since_arrival_s")
