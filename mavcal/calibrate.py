"""``calibrate``: the one-shot chain collect -> fit -> export -> verify -> report.

Every stage writes its file into one directory, so each can be re-run offline:
``recording.mcap``, ``model.json``, ``table.{h,json,csv,bin}``, ``verify.json`` (+ its
recordings), ``report.html`` (+ PNGs) and ``summary.json``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .analysis.fit import analyze
from .analysis.sweep import MotorConstants
from .collect import HoldSettings, SweepSettings, collect
from .collect.settings import (
    CALIBRATION_RUNUP_S,
    MIN_CALIBRATION_SPEED_RAD_S,
    calibration_sweep_speed,
    known_gains,
    round_down,
    velocity_bandwidth_rad_s,
)
from .collect.sweep import link_speed_limit
from .device import Device
from .device.values import Decimation, Gains
from .errors import InputError
from .export import VENDOR_FORMATS, vendor_map_error, write_table
from .export.trace import model_trace
from .fileio import atomic_write, make_dir
from .model import CoggingModel
from .preflight import preflight
from .profile_checks import profile_vs_device, settle, spectrum_vs_profile
from .profiles import Profile
from .progress import Progress
from .report import render_report
from .table import MAX_SIZE, build_smallest_table, build_table
from .verify import VerifyResult, VerifySettings, require_table, verify_table

FORMATS = {"c": "table.h", "json": "table.json", "csv": "table.csv", "bin": "table.bin",
           "moteus": "table.moteus.txt", "odrive": "table.odrive.json"}
DEFAULT_FORMATS = ("c", "json", "csv", "bin")
# Every file a calibration writes into its directory: what --force clears before a new run.
OUTPUT_PATTERNS = ("recording.mcap", "model.json", "table.*", "verify.json",
                   "verify-*.mcap", "report.html", "report-*.png", "summary.json")


def prepare_output_dir(outdir: str | Path, force: bool) -> list[Path]:
    """Refuse a non-empty output directory (exit 2) unless ``force``; with ``force`` remove the
    files an earlier calibration wrote there (nothing else), so no stale verify.json or report
    sits beside the new table. Returns the files removed."""
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise InputError(f"-o {outdir}: exists and is not a directory")
    present = sorted(outdir.iterdir()) if outdir.is_dir() else []
    if present and not force:
        raise InputError(f"-o {outdir}: not empty ({len(present)} entries; --force replaces an earlier "
                         "calibration's files)")
    stale = sorted({p for pattern in OUTPUT_PATTERNS for p in outdir.glob(pattern) if p.is_file()}) if present else []
    for path in stale:
        path.unlink()
    return stale


@dataclass(frozen=True)
class CalibrateSettings:
    # A slow constant-velocity sweep collects the waveform in less device time than holds
    # (every control cycle is a sample; kinetic friction is steady, so it cancels exactly).
    method: str = "sweep"
    until_converged: bool = True
    formats: tuple[str, ...] = DEFAULT_FORMATS
    size: int | str = "auto"
    dtype: str = "auto"  # "auto": the narrowest dtype within the table error target
    name: str = "mavcal_cogging"
    c_source: bool = False  # table.h declares the table extern; table.c defines it once
    verify: bool = True
    verify_settings: VerifySettings = field(default_factory=VerifySettings)
    report: bool = True
    collect_overrides: dict[str, Any] = field(default_factory=dict)
    # profile/spectrum mismatches and pre-flight doubts (serial, frame cpr, effort limit) are errors
    # (exit 2), not warnings
    strict: bool = False


@dataclass
class CalibrationSummary:
    outdir: Path
    files: dict[str, str]
    collect: dict[str, Any]
    model: CoggingModel
    table: dict[str, Any]
    verify: VerifyResult | None
    wall_s: float
    sweep_speed_rad_s: float | None = None  # the collection's sweep speed (None for holds)
    probe_speed_rad_s: float | None = None  # its speed probe's (None: none ran)
    trace: dict[str, Any] = field(default_factory=dict)  # serial, UTC time, temperature, version, model sha256
    warnings: list[str] = field(default_factory=list)  # model warnings and profile/device mismatches
    lossy: list[str] = field(default_factory=list)  # vendor maps over the error budget

    @property
    def device_time(self) -> dict[str, float]:
        """Device time [s] of the collection, the verification and both."""
        collect_s = float(self.collect["device_time_s"])
        verify_s = 0.0 if self.verify is None else float(self.verify.device_time_s)
        return {"collect_s": collect_s, "verify_s": verify_s, "total_s": collect_s + verify_s}

    def as_dict(self) -> dict[str, Any]:
        q = self.model.quality
        return {
            "trace": self.trace,
            "files": self.files,
            "device_time": self.device_time,
            "collect": self.collect | {"sweep_speed_rad_s": self.sweep_speed_rad_s,
                                       "probe_speed_rad_s": self.probe_speed_rad_s},
            "model": {"orders": [h.order for h in self.model.harmonics], "effort_unit": self.model.effort_unit,
                      "quality": q, "warnings": self.model.warnings},
            "table": self.table,
            "verify": None if self.verify is None else {
                "pass": self.verify.passed,
                "reduction_rms_percent": self.verify.reduction_rms_percent,
                "reduction_p2p_percent": self.verify.ripple["reduction_p2p_percent"],
                "noise_floor": self.verify.ripple["noise_floor"],
                "measurement": self.verify.ripple["measurement"],
                "reference": self.verify.ripple["reference"],
                "device_time_s": self.verify.device_time_s,
            },
            "warnings": self.warnings,
            "wall_s": self.wall_s,
        }


def collect_settings(profile: Profile, settings: CalibrateSettings, gains: Gains | None = None,
                     decimation: Decimation | None = None) -> tuple[HoldSettings | SweepSettings, float | None]:
    """The collection ``calibrate`` runs: sweeps at :func:`calibration_sweep_speed` (from the
    velocity-loop bandwidth and the encoder; the fit corrects the dynamics), or slower where the
    link's samples (``decimation``) would not resolve the highest order at that speed
    (:func:`~.collect.sweep.link_speed_limit`; never below MIN_CALIBRATION_SPEED_RAD_S, where
    collect refuses instead), unless overridden; then the speed probe
    :meth:`SweepSettings.for_profile` adds where the motor needs one (:mod:`.analysis.speed`; the
    verification then runs at the probe's speed: the two revolutions at twice the speed take the
    time of one at the sweep speed). Returns the settings and, where the link lowered the speed,
    the sample rate it carries [Hz] (else None)."""
    overrides = dict(settings.collect_overrides)
    if settings.method != "sweep":
        return HoldSettings.for_profile(profile, until_converged=settings.until_converged, **overrides), None
    given = "speed_rad_s" in overrides
    overrides.setdefault("speed_rad_s", calibration_sweep_speed(profile, gains))
    overrides.setdefault("runup_s", CALIBRATION_RUNUP_S)
    chosen = SweepSettings.for_profile(profile, gains=gains, until_converged=settings.until_converged,
                                       speed_probe=True, **overrides)
    if given or decimation is None:
        return chosen, None
    limit = round_down(link_speed_limit(decimation, chosen.max_order, chosen.revolutions))
    if limit >= chosen.speed_rad_s:
        return chosen, None
    overrides["speed_rad_s"] = max(MIN_CALIBRATION_SPEED_RAD_S, limit)
    return SweepSettings.for_profile(profile, gains=gains, until_converged=settings.until_converged,
                                     speed_probe=True, **overrides), decimation.rate_hz


def describe_collection(profile: Profile, chosen: HoldSettings | SweepSettings, gains: Gains | None,
                        link_rate_hz: float | None = None) -> str:
    """One line saying what the collection does and why (printed before it starts); ``link_rate_hz``:
    the link's sample rate, where it lowered the speed."""
    if chosen.name != "sweep":
        return f"collect: holds at {chosen.points} points"
    bandwidth = velocity_bandwidth_rad_s(profile, gains)
    link = f", the link's {link_rate_hz:.3g} samples/s" if link_rate_hz else ""
    line = (f"collect: sweep at {chosen.speed_rad_s:g} rad/s"
            + (f" (velocity-loop bandwidth {bandwidth:.0f} rad/s, {profile.encoder.cpr}-count encoder{link})"
               if bandwidth else "")
            + (f", until the estimate's noise is within {100 * chosen.noise_budget:g} % (at most "
               f"{chosen.revolutions} passes)" if chosen.until_converged else f", {chosen.revolutions} pass(es)"))
    if chosen.probe_speed_rad_s:
        signs = chosen.direction_signs
        ways = "each way" if len(signs) == 2 else "forward" if signs == (1,) else "backward"
        line += (f"; then one revolution {ways} at {chosen.probe_speed_rad_s:g} rad/s (speed probe: tells "
                 "ripple that grows with speed from cogging)")
    return line


def calibrate(device: Device, profile: Profile, outdir: str | Path, settings: CalibrateSettings,
              progress: Progress | None = None) -> CalibrationSummary:
    """Run the whole chain on an open device; returns what each stage produced."""
    progress = progress or Progress()
    started = time.monotonic()
    info = device.info()
    if settings.verify:  # refused before the motor moves: the table could be made but never verified here
        require_table(info, "calibrate cannot verify one; --no-verify calibrates without")
    outdir = make_dir(outdir)
    files: dict[str, str] = {}
    warnings = settle(profile_vs_device(profile, info), settings.strict)
    # the table will be verified on this device: a fixed size it cannot hold is refused before the motor moves
    largest = info.max_table_size or MAX_SIZE
    if settings.verify and settings.size != "auto" and int(settings.size) > largest:
        raise InputError(f"--size {settings.size}: the device holds at most {largest} table entries")

    recording_path = outdir / "recording.mcap"
    gains = known_gains(device)
    decimation = device.decimation(settings.collect_overrides.get("sample_rate_hz"))
    chosen, link_rate_hz = collect_settings(profile, settings, gains, decimation)
    progress.note(describe_collection(profile, chosen, gains, link_rate_hz))
    collected = collect(device, profile, chosen, recording_path, progress)
    files["recording"] = recording_path.name

    progress.note("fit: harmonic model")
    waveform = collected.recording.waveform()
    fit = analyze([waveform], profile=profile)
    model = fit.model
    model.save(outdir / "model.json")
    files["model"] = "model.json"
    warnings = model.warnings + warnings + settle(spectrum_vs_profile(
        [h.order for h in model.harmonics], [h.amplitude for h in model.harmonics], profile), settings.strict)

    if settings.dtype == "auto":
        table = build_smallest_table(model, size=settings.size, max_size=largest)
    else:
        table = build_table(model, size=settings.size, dtype=settings.dtype, max_size=largest)
    lossy = []
    table_info = {"size": table.size, "dtype": table.dtype, "bytes": int(table.stored.nbytes),
                  "crc32": f"0x{table.crc32:08x}", "budget": table.budget.summary_lines(table.units),
                  "error_rms": table.budget.total_rms,
                  "remaining_with_table_rms": table.budget.remaining_with_table_rms}
    for fmt in settings.formats:
        source = settings.c_source and fmt == "c"
        write_table(table, outdir / FORMATS[fmt], fmt, name=settings.name, source=source)
        files[f"table_{fmt}"] = FORMATS[fmt]
        if source:
            files["table_c_source"] = Path(FORMATS[fmt]).with_suffix(".c").name
        if fmt in VENDOR_FORMATS:
            error = vendor_map_error(model, table, fmt)
            table_info[f"{fmt}_map"] = error.as_dict()
            if not error.within_budget:
                lossy.append(error.describe())

    verified = None
    if settings.verify:
        checked = preflight(table, info, profile, strict=settings.strict, source="calibration table")
        warnings += checked.warnings  # printed with the summary, kept in summary.json
        verified = verify_table(device, profile, checked.upload, settings.verify_settings, outdir, progress,
                                reference=collected.recording)
        verified.save(outdir / "verify.json")
        files["verify"] = "verify.json"

    if settings.report:
        motor = MotorConstants.from_profile(profile)
        verify_doc = None if verified is None else verified.as_document()
        written = render_report(model, [waveform], verify_doc, outdir / "report.html", "html", motor, fit=fit,
                                table=table)
        files["report"] = written[0].name

    summary = CalibrationSummary(outdir, files, collected.as_dict(), model, table_info, verified,
                                 time.monotonic() - started, getattr(chosen, "speed_rad_s", None),
                                 getattr(chosen, "probe_speed_rad_s", None), model_trace(model), warnings, lossy)
    atomic_write(outdir / "summary.json", json.dumps(summary.as_dict(), indent=2, default=float) + "\n")
    files["summary"] = "summary.json"
    return summary
