"""One unit's calibration, recorded: the work of ``calibrate`` for one device, alone or in a fleet."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

from ..calibrate import CalibrateSettings, CalibrationSummary, calibrate
from ..device import DeviceInfo, open_device
from ..profiles import Profile
from ..progress import Progress
from ..store import RunContext, RunLog, RunRecord, Store, calibration_record


@dataclass(frozen=True)
class CalibratedUnit:
    info: DeviceInfo
    summary: CalibrationSummary
    record: RunRecord  # the row written to the store (built even without one)


def unit_directory(outdir: Path, serial: str) -> Path:
    """``OUTDIR/<serial>/``, the serial made safe as one path component."""
    return outdir / (re.sub(r"[^A-Za-z0-9._-]", "_", serial).strip(".") or "unknown")


def calibrate_unit(device_url: str, profile: Profile, outdir: Path, settings: CalibrateSettings,
                   progress: Progress, store: Store | None, tags: Mapping[str, str],
                   per_serial: bool = False, opened: Callable[[DeviceInfo], None] | None = None) -> CalibratedUnit:
    """Open the device, calibrate it into ``outdir`` (or ``outdir/<serial>/``) and record the run.

    ``opened`` is told the device's identity as soon as it is known. The run is recorded in
    ``store`` whether it finishes or fails (see :class:`~mavcal.store.RunLog`); the device is
    closed (disarmed) on every path.
    """
    with open_device(device_url) as device:
        info = device.info()
        if opened is not None:
            opened(info)
        target = unit_directory(outdir, info.serial_number) if per_serial else outdir
        with RunLog(store, RunContext("calibrate", info, profile.name, tags)) as log:
            summary = calibrate(device, profile, target, settings, progress)
            record = calibration_record(log.context, summary)
            log.finish(record)
    return CalibratedUnit(info, summary, record)
