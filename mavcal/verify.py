"""Closed-loop verification: does the table remove the ripple on the device itself?

With compensation off and then on, on the same device: a hold collection (both directions,
so friction cancels in the direction average) and a slow constant-velocity run. Reports the
ripple of the holding effort before/after (RMS, peak-to-peak, reduction, and the noise floor
measured from the data, beside it), and the velocity ripple and position-tracking error of
the slow run. The device's previous compensation state is restored on failure or interruption.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .collect import HoldSettings, SweepSettings, collect
from .device import Capability, CompensationTable, Device
from .errors import ExitCode, MavcalError
from .fileio import atomic_write
from .profiles import Profile
from .progress import Progress
from .recording import read_recording
from .verify_metrics import hold_ripple, reduction_percent, tracking_ripple

SCHEMA = "mavcal.verify-result"
VERSION = 1
# A prime number of hold points: its grid is not commensurate with any cogging order, so the
# points sample every harmonic's phase evenly (a power of two could sit on a detent pattern).
DEFAULT_POINTS = 127
SWEEP_SAMPLE_RATE_HZ = 1000.0


class VerificationFailed(MavcalError):
    """The table was verified and did not reach the required reduction."""

    exit_code = ExitCode.VERIFY_FAILED


@dataclass(frozen=True)
class VerifySettings:
    points: int = DEFAULT_POINTS  # hold points per direction
    require_reduction_percent: float = 80.0  # of the RMS holding-effort ripple
    sweep_speed_rad_s: float | None = None  # None: the profile's default sweep speed
    sweep: bool = True  # also run the slow constant-velocity check
    keep: bool = True  # leave the verified table enabled when it passes


@dataclass
class VerifyResult:
    passed: bool
    effort_unit: str
    require_reduction_percent: float
    hold: dict[str, Any]
    sweep: dict[str, Any] | None
    device_time_s: float
    table: dict[str, Any]
    device: dict[str, Any]
    recordings: dict[str, str] = field(default_factory=dict)

    @property
    def reduction_rms_percent(self) -> float:
        return float(self.hold["reduction_rms_percent"])

    def as_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "version": VERSION,
            "pass": self.passed,
            "effort_unit": self.effort_unit,
            "require_reduction_percent": self.require_reduction_percent,
            "hold": self.hold,
            "sweep": self.sweep,
            "device_time_s": self.device_time_s,
            "table": self.table,
            "device": self.device,
            "recordings": self.recordings,
        }

    def save(self, path: str | Path) -> Path:
        return atomic_write(path, json.dumps(_jsonable(self.as_dict()), indent=2) + "\n")


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def verify_table(device: Device, profile: Profile, table: CompensationTable, settings: VerifySettings,
                 workdir: str | Path, progress: Progress | None = None) -> VerifyResult:
    """Upload ``table`` to the open ``device`` and measure ripple with compensation off and on.

    Recordings of every run are kept in ``workdir``. Returns the result whether or not it
    passes; the caller decides what a failure means (``mavcal verify`` exits 5).
    """
    progress = progress or Progress()
    device.require(Capability.COMPENSATION)
    info = device.info()
    workdir = Path(workdir)
    previous_table, previous_enabled = device.compensation()
    hold_settings = HoldSettings.for_profile(profile, points=settings.points)
    # The slow run's figures are ripple statistics: 1 kHz samples are plenty and keep it light.
    sweep_settings = SweepSettings.for_profile(profile, speed_rad_s=settings.sweep_speed_rad_s,
                                               sample_rate_hz=SWEEP_SAMPLE_RATE_HZ)
    runs: dict[str, str] = {}
    device_time = 0.0
    passed = False
    try:
        device.upload_table(table)
        measured = {}
        for state in ("off", "on"):
            device.set_compensation(state == "on")
            progress.note(f"verify: compensation {state}")
            path = workdir / f"verify-hold-{state}.mcap"
            device_time += collect(device, profile, hold_settings, path, progress).device_time_s
            runs[f"hold_{state}"] = path.name
            measured[f"hold_{state}"] = hold_ripple(read_recording(path).forward_backward())
            if settings.sweep:
                path = workdir / f"verify-sweep-{state}.mcap"
                device_time += collect(device, profile, sweep_settings, path, progress).device_time_s
                runs[f"sweep_{state}"] = path.name
                measured[f"sweep_{state}"] = read_recording(path).sweep_samples()
        off, on = measured["hold_off"], measured["hold_on"]
        hold = {
            "points": int(len(off.angle_rad)),
            "angle_rad": off.angle_rad,
            "effort_off": off.effort,
            "effort_on": _on_the_same_points(off.angle_rad, on),
            "rms_off": off.rms,
            "rms_on": on.rms,
            "p2p_off": off.p2p,
            "p2p_on": on.p2p,
            "reduction_rms_percent": reduction_percent(off.rms, on.rms),
            "reduction_p2p_percent": reduction_percent(off.p2p, on.p2p),
            "noise_floor": float(np.hypot(off.noise_floor, on.noise_floor) / np.sqrt(2)),
            # The same reduction with the noise floor taken out of both RMS values in quadrature:
            # the part of the ripple that is cogging, not noise or friction left in the average.
            "reduction_rms_above_floor_percent": reduction_percent(_above(off.rms, off.noise_floor),
                                                                   _above(on.rms, on.noise_floor)),
            "noise_floor_off": off.noise_floor,
            "noise_floor_on": on.noise_floor,
        }
        sweep = _sweep_figures(measured, sweep_settings.speed_rad_s) if settings.sweep else None
        passed = hold["reduction_rms_percent"] >= settings.require_reduction_percent
    finally:
        if not (passed and settings.keep):
            _restore(device, previous_table, previous_enabled)
    return VerifyResult(
        passed=passed,
        effort_unit=info.effort_unit,
        require_reduction_percent=settings.require_reduction_percent,
        hold=hold,
        sweep=sweep,
        device_time_s=device_time,
        table={"size": table.size, "units": table.units, "crc32_float32": table.crc32},
        device=info.as_dict(),
        recordings=runs,
    )


def _above(rms: float, floor: float) -> float:
    return float(np.sqrt(max(0.0, rms**2 - floor**2)))


def _on_the_same_points(angles: np.ndarray, on) -> np.ndarray:
    """The compensated run's ripple at the uncompensated run's points (same grid, paired)."""
    order = np.argsort(np.mod(on.angle_rad, 2 * np.pi))
    wrapped = np.mod(on.angle_rad[order], 2 * np.pi)
    return np.interp(np.mod(angles, 2 * np.pi), wrapped, on.effort[order], period=2 * np.pi)


SWEEP_TRACE_BINS = 1024  # velocity traces are kept binned by angle: same grid off and on


def _sweep_figures(measured: dict, speed_rad_s: float) -> dict[str, Any]:
    """Velocity ripple and tracking error of the slow runs, averaged over both directions,
    and the forward run's velocity against angle (binned) for the report."""
    figures: dict[str, Any] = {"speed_rad_s": speed_rad_s}
    grid = (np.arange(SWEEP_TRACE_BINS) + 0.5) * 2 * np.pi / SWEEP_TRACE_BINS
    figures["angle_rad"] = grid
    figures["time_s"] = grid / speed_rad_s
    for state in ("off", "on"):
        samples = measured[f"sweep_{state}"]
        runs = [tracking_ripple(samples[samples["direction"] == d]) for d in (1, -1) if np.any(samples["direction"] == d)]
        figures[f"velocity_ripple_{state}"] = float(np.mean([r.velocity_ripple_rms for r in runs]))
        figures[f"tracking_error_rms_{state}"] = float(np.mean([r.tracking_error_rms for r in runs]))
        figures[f"tracking_error_p2p_{state}"] = float(np.mean([r.tracking_error_p2p for r in runs]))
        figures[f"effort_ripple_rms_{state}"] = float(np.mean([r.effort_ripple_rms for r in runs]))
        forward = samples[samples["direction"] == 1]
        index = (np.mod(forward["angle_rad"], 2 * np.pi) / (2 * np.pi) * SWEEP_TRACE_BINS).astype(int) % SWEEP_TRACE_BINS
        counts = np.bincount(index, minlength=SWEEP_TRACE_BINS)
        sums = np.bincount(index, forward["velocity_rad_s"], minlength=SWEEP_TRACE_BINS)
        figures[f"velocity_{state}"] = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    for name in ("velocity_ripple", "tracking_error_rms"):
        figures[f"reduction_{name}_percent"] = reduction_percent(figures[f"{name}_off"], figures[f"{name}_on"])
    return figures


def _restore(device: Device, table: CompensationTable | None, enabled: bool) -> None:
    """Put back the compensation the device had before verification started."""
    if table is not None:
        device.upload_table(table)
    device.set_compensation(enabled and table is not None)
