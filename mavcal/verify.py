"""Closed-loop verification: does the table remove the ripple on the device itself?

The default measurement is short: one revolution forward at constant velocity with
compensation on, against the same run with compensation off. When the caller hands over the
calibration's own sweep (``reference``: same device, compensation off, forward traverse) that
is the "off" run and is not measured again; otherwise it is measured first. The feedback
effort is averaged into angle bins (friction is constant at constant speed) and its ripple
before/after reported (RMS, peak-to-peak, reduction, noise floor from the data).

``thorough`` keeps the long procedure: with compensation off and then on, a hold collection
(both directions, so friction cancels in the direction average) and a slow constant-velocity
run each way, adding the velocity ripple and position-tracking error of the slow run.

The device's previous compensation state is restored on failure or interruption.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .collect import HoldSettings, SweepSettings, collect
from .collect.settings import CALIBRATION_RUNUP_S, calibration_sweep_speed, known_gains
from .device import Capability, CompensationTable, Device, DeviceInfo, DeviceUnsupported
from .errors import ExitCode, MavcalError
from .fileio import atomic_write
from .profiles import Profile
from .progress import Progress
from .recording import Recording
from .verify_metrics import Ripple, hold_ripple, reduction_percent, sweep_ripple, tracking_ripple

SCHEMA = "mavcal.verify-result"
VERSION = 2  # 2: the ripple section is "ripple" (hold or sweep measurement), was "hold"
# A prime number of hold points: its grid is not commensurate with any cogging order, so the
# points sample every harmonic's phase evenly (a power of two could sit on a detent pattern).
DEFAULT_POINTS = 127
SWEEP_SAMPLE_RATE_HZ = 1000.0
RIPPLE_BINS = 1024  # angle bins of the short (sweep) measurement's ripple average


class VerificationFailed(MavcalError):
    """The table was verified and did not reach the required reduction."""

    exit_code = ExitCode.VERIFY_FAILED


@dataclass(frozen=True)
class VerifySettings:
    thorough: bool = False  # holds + slow sweeps, off and on (the long procedure)
    points: int = DEFAULT_POINTS  # thorough: hold points per direction
    require_reduction_percent: float = 80.0  # of the RMS effort ripple
    sweep_speed_rad_s: float | None = None  # None: the reference's speed, or calibrate's; thorough: the profile's slow one
    sweep: bool = True  # thorough: also run the slow constant-velocity check
    keep: bool = True  # leave the verified table enabled when it passes


@dataclass
class VerifyResult:
    passed: bool
    effort_unit: str
    require_reduction_percent: float
    ripple: dict[str, Any]  # effort ripple off/on: "measurement" says hold or sweep, "reference" where "off" came from
    sweep: dict[str, Any] | None
    device_time_s: float
    table: dict[str, Any]
    device: dict[str, Any]
    recordings: dict[str, str] = field(default_factory=dict)

    @property
    def reduction_rms_percent(self) -> float:
        return float(self.ripple["reduction_rms_percent"])

    def as_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "version": VERSION,
            "pass": self.passed,
            "effort_unit": self.effort_unit,
            "require_reduction_percent": self.require_reduction_percent,
            "ripple": self.ripple,
            "sweep": self.sweep,
            "device_time_s": self.device_time_s,
            "table": self.table,
            "device": self.device,
            "recordings": self.recordings,
        }

    def as_document(self) -> dict[str, Any]:
        """The result as :func:`mavcal.report.load_verify_result` reads it back (series as arrays)."""
        doc = _jsonable(self.as_dict())
        for section, names in (("ripple", ("angle_rad", "effort_off", "effort_on")),
                               ("sweep", ("time_s", "velocity_off", "velocity_on"))):
            if doc.get(section):
                doc[section].update({n: np.asarray(doc[section][n], dtype=float) for n in names})
        return doc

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


def require_table(info: DeviceInfo, consequence: str) -> None:
    """Raise DeviceUnsupported (exit 6) unless the device can take a compensation table, saying the
    ``consequence`` and where the drive's own map comes from (checked before anything moves)."""
    if Capability.COMPENSATION not in info.capabilities:
        raise DeviceUnsupported(f"{info.vendor} {info.model} cannot take a table, so {consequence} (--format "
                                "odrive or moteus writes the drive's own map: docs/tables.md)")


def verify_table(device: Device, profile: Profile, table: CompensationTable, settings: VerifySettings,
                 workdir: str | Path, progress: Progress | None = None, reference: Recording | None = None) -> VerifyResult:
    """Upload ``table`` to the open ``device`` and measure ripple with compensation off and on.

    ``reference``: a sweep collected on this device with compensation off (``calibrate``'s),
    used as the "off" run of the short measurement. Recordings of every run are kept in
    ``workdir``. Returns the result whether or not it passes; the caller decides what a
    failure means (``mavcal verify`` exits 5).
    """
    progress = progress or Progress()
    info = device.info()
    require_table(info, "nothing can be verified on it")
    workdir = Path(workdir)
    previous_table, previous_enabled = device.compensation()
    runs: dict[str, str] = {}
    passed = False
    try:
        device.upload_table(table)
        if settings.thorough:
            ripple, sweep, device_time = _thorough(device, profile, settings, workdir, progress, runs)
        else:
            ripple, device_time = _short(device, profile, settings, workdir, progress, runs,
                                         _reference_off(reference, info, settings.sweep_speed_rad_s))
            sweep = None
        passed = ripple["reduction_rms_percent"] >= settings.require_reduction_percent
    finally:
        if not (passed and settings.keep):
            _restore(device, previous_table, previous_enabled)
    return VerifyResult(
        passed=passed,
        effort_unit=info.effort_unit,
        require_reduction_percent=settings.require_reduction_percent,
        ripple=ripple,
        sweep=sweep,
        device_time_s=device_time,
        table={"size": table.size, "units": table.units, "crc32_float32": table.crc32},
        device=info.as_dict(),
        recordings=runs,
    )


def _reference_off(reference: Recording | None, info, speed_rad_s: float | None) -> tuple[np.ndarray, float] | None:
    """The "off" run a compensation-off sweep of this very device (same serial, no feedforward
    in any sample) offers: its fastest forward revolution (the speed probe's, if it ran one: the
    shortest "on" run to match) and that traverse's speed [rad/s], at ``speed_rad_s`` if given;
    None if ``reference`` offers none."""
    if reference is None or reference.method != "sweep" or reference.traverses is None:
        return None
    if reference.metadata["device"].get("serial_number") != info.serial_number:
        return None
    forward = reference.traverses[reference.traverses["direction"] == 1]
    samples = reference.sweep_samples(probe=None)
    if forward.empty or np.any(samples["feedforward"] != 0):
        return None
    fastest = forward.sort_values(["speed_rad_s", "pass"], ascending=[False, True]).iloc[0]
    speed = float(fastest["speed_rad_s"])
    if speed_rad_s is not None and not math.isclose(speed, speed_rad_s):
        return None
    mine = ((samples["session"] == fastest["session"]) & (samples["pass"] == fastest["pass"])
            & (samples["direction"] == 1))
    return samples[mine], speed


def _short(device: Device, profile: Profile, settings: VerifySettings, workdir: Path, progress: Progress,
           runs: dict[str, str], reference: tuple[np.ndarray, float] | None) -> tuple[dict[str, Any], float]:
    """One forward revolution on (and off, without a reference: :func:`_reference_off`) at the
    reference's speed."""
    measured = {}
    if reference is not None:
        measured["off"], speed = reference
    else:
        speed = settings.sweep_speed_rad_s or calibration_sweep_speed(profile, known_gains(device))
    # a ripple measurement: it resolves the cogging's fundamental (what the link must carry), not the fit's top
    sweep_settings = SweepSettings.for_profile(profile, speed_rad_s=speed, directions="fwd", revolutions=1,
                                               runup_s=CALIBRATION_RUNUP_S, max_order=profile.motor.cogging_fundamental)
    device_time = 0.0
    for state in ("off", "on"):
        if state in measured:
            continue
        device.set_compensation(state == "on")
        progress.note(f"verify: compensation {state}, one revolution at {speed:g} rad/s")
        path = workdir / f"verify-sweep-{state}.mcap"
        collected = collect(device, profile, sweep_settings, path, progress)
        device_time += collected.device_time_s
        runs[f"sweep_{state}"] = path.name
        measured[state] = collected.recording.sweep_samples()
    off, on = (sweep_ripple(measured[state], RIPPLE_BINS) for state in ("off", "on"))
    ripple = _ripple_figures(off, on)
    ripple.update(measurement=f"sweep forward at {speed:g} rad/s, {RIPPLE_BINS} angle bins",
                  reference="the calibration's own sweep" if reference is not None else "measured")
    return ripple, device_time


def _thorough(device: Device, profile: Profile, settings: VerifySettings, workdir: Path, progress: Progress,
              runs: dict[str, str]) -> tuple[dict[str, Any], dict[str, Any] | None, float]:
    """Holds in both directions and slow sweeps each way, compensation off then on."""
    hold_settings = HoldSettings.for_profile(profile, points=settings.points)
    # The slow run's figures are ripple statistics: 1 kHz samples are plenty and keep it light.
    sweep_settings = SweepSettings.for_profile(profile, speed_rad_s=settings.sweep_speed_rad_s,
                                               sample_rate_hz=SWEEP_SAMPLE_RATE_HZ,
                                               max_order=profile.motor.cogging_fundamental)
    device_time = 0.0
    measured = {}
    for state in ("off", "on"):
        device.set_compensation(state == "on")
        progress.note(f"verify: compensation {state}")
        path = workdir / f"verify-hold-{state}.mcap"
        collected = collect(device, profile, hold_settings, path, progress)
        device_time += collected.device_time_s
        runs[f"hold_{state}"] = path.name
        measured[f"hold_{state}"] = hold_ripple(collected.recording.forward_backward())
        if settings.sweep:
            path = workdir / f"verify-sweep-{state}.mcap"
            collected = collect(device, profile, sweep_settings, path, progress)
            device_time += collected.device_time_s
            runs[f"sweep_{state}"] = path.name
            measured[f"sweep_{state}"] = collected.recording.sweep_samples()
    ripple = _ripple_figures(measured["hold_off"], measured["hold_on"])
    ripple.update(measurement=f"holds, {settings.points} points x 2 directions", reference="measured")
    sweep = _sweep_figures(measured, sweep_settings.speed_rad_s) if settings.sweep else None
    return ripple, sweep, device_time


def _ripple_figures(off: Ripple, on: Ripple) -> dict[str, Any]:
    """Before/after figures on the "off" run's angles."""
    return {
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
