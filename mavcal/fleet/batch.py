"""``calibrate`` with several devices: check everything, then run the units in parallel."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

from ..calibrate import CalibrateSettings
from ..errors import InputError
from ..store import open_store
from .display import make_fleet_display
from .runner import UnitJob, UnitResult, run_fleet


def calibrate_fleet(units: Sequence[tuple[str, Mapping[str, str]]], profile_for, outdir: str | Path,
                    settings: CalibrateSettings, db: str | None, tags: Mapping[str, str], parallel: int,
                    quiet: bool = False) -> list[UnitResult]:
    """Calibrate every ``(device URL, unit tags)`` into ``outdir/<serial>/``, ``parallel`` at once.

    Nothing starts before every URL has a profile (``profile_for(url)``) and the database
    opens, so a typo in the device list moves no motor.
    """
    urls = [url for url, _ in units]
    repeated = sorted({url for url in urls if urls.count(url) > 1})
    if repeated:
        raise InputError(f"device listed more than once: {', '.join(repeated)}")
    jobs = [UnitJob(i, url, profile_for(url), dict(tags) | dict(unit_tags))
            for i, (url, unit_tags) in enumerate(units, 1)]
    with open_store(db):  # creates or upgrades the schema once, before the units race to
        pass
    Path(outdir).mkdir(parents=True, exist_ok=True)
    display = make_fleet_display({job.index: job.device_url for job in jobs}, quiet)
    return run_fleet(jobs, outdir, settings, db, min(parallel, len(jobs)), display)
