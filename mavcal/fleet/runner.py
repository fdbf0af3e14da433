"""Parallel calibration: one process per device, the parent only schedules and listens.

Each unit runs :func:`~mavcal.fleet.unit.calibrate_unit` in its own process (forked from a
server that has mavcal loaded, so a unit starts in milliseconds), writes its own files and
its own row to the store, and reports progress and its result over a pipe. The parent waits
on the pipes and the processes' sentinels (no polling), starts the next unit when one ends,
and never stops the others because one failed. When the parent is interrupted or terminated,
every running unit gets SIGTERM, which unwinds it through its ``finally`` blocks: disarmed.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Mapping, Sequence

from .. import interrupts
from ..calibrate import CalibrateSettings
from ..errors import ExitCode, MavcalError, Terminated
from ..profiles import Profile
from ..progress import Progress
from ..store import open_store
from .display import FleetDisplayBase
from .unit import calibrate_unit, unit_directory

STOP_WAIT_S = 30.0  # how long a terminated unit may take to disarm and exit before it is killed


@dataclass(frozen=True)
class UnitJob:
    index: int  # 1-based position in the device list
    device_url: str
    profile: Profile
    tags: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class UnitResult:
    index: int
    device_url: str
    exit_code: int  # what `mavcal calibrate` on this device alone would have exited with
    outcome: str  # pass | fail | unverified | error
    serial: str | None = None
    outdir: str | None = None
    error: str | None = None
    reduction_rms_percent: float | None = None
    trr_before: float | None = None
    trr_after: float | None = None
    device_time_s: float | None = None
    wall_s: float | None = None


class PipeProgress(Progress):
    """A unit's progress, sent to the parent as (kind, *args) messages."""

    def __init__(self, conn: Connection):
        self.conn = conn

    def begin(self, title: str, total: int) -> None:
        self.conn.send(("begin", title, total))

    def advance(self, done: int, detail: str = "") -> None:
        self.conn.send(("advance", done, detail))

    def end(self, result: str) -> None:
        self.conn.send(("end", result))

    def note(self, text: str) -> None:
        self.conn.send(("note", text))


def _unit_main(job: UnitJob, outdir: str, settings: CalibrateSettings, db: str | None, conn: Connection) -> None:
    """A unit process: calibrate one device, send ("result", UnitResult) last."""
    interrupts.install()
    base = {"index": job.index, "device_url": job.device_url}

    def opened(info) -> None:
        base.update(serial=info.serial_number, outdir=str(unit_directory(Path(outdir), info.serial_number).resolve()))
        conn.send(("serial", info.serial_number))

    try:
        with open_store(db) as store:
            unit = calibrate_unit(job.device_url, job.profile, Path(outdir), settings, PipeProgress(conn), store,
                                  job.tags, per_serial=True, opened=opened)
        r = unit.record
        result = UnitResult(**base, exit_code=r.exit_code, outcome=r.outcome,
                            reduction_rms_percent=r.reduction_rms_percent, trr_before=r.trr_before,
                            trr_after=r.trr_after, device_time_s=r.device_time_s, wall_s=r.wall_s)
    except MavcalError as exc:
        result = UnitResult(**base, exit_code=exc.exit_code, outcome="error", error=str(exc))
    except KeyboardInterrupt:
        result = UnitResult(**base, exit_code=ExitCode.INTERRUPTED, outcome="error", error="interrupted (disarmed)")
    except Terminated:
        result = UnitResult(**base, exit_code=ExitCode.TERMINATED, outcome="error", error="terminated (disarmed)")
    except Exception as exc:  # a bug: this unit reports it, the others go on
        result = UnitResult(**base, exit_code=ExitCode.INTERNAL, outcome="error",
                            error=f"internal error: {type(exc).__name__}: {exc}")
    conn.send(("result", result))
    conn.close()


@dataclass
class _Running:
    job: UnitJob
    process: multiprocessing.process.BaseProcess
    conn: Connection
    open: bool = True  # the pipe has not reached end-of-file
    result: UnitResult | None = None


def run_fleet(jobs: Sequence[UnitJob], outdir: str | Path, settings: CalibrateSettings, db: str | None,
              parallel: int, display: FleetDisplayBase) -> list[UnitResult]:
    """Calibrate every job's device, at most ``parallel`` at once; results in job order."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])
    waiting = list(reversed(jobs))
    running: dict[int, _Running] = {}
    results: dict[int, UnitResult] = {}
    try:
        while waiting or running:
            while waiting and len(running) < parallel:
                job = waiting.pop()
                reader, writer = context.Pipe(duplex=False)
                process = context.Process(target=_unit_main, args=(job, str(outdir), settings, db, writer),
                                          name=f"mavcal-unit-{job.index}")
                process.start()
                writer.close()
                running[job.index] = _Running(job, process, reader)
                display.event(job.index, "start")
            handles = [u.conn for u in running.values() if u.open] + [u.process.sentinel for u in running.values()]
            ready = set(wait(handles))
            for index, unit in list(running.items()):
                if unit.open and unit.conn in ready:
                    _drain(unit, display)
                if unit.process.sentinel in ready:
                    unit.process.join()
                    if unit.open:
                        _drain(unit, display)
                    results[index] = unit.result or UnitResult(
                        index, unit.job.device_url, ExitCode.INTERNAL, "error",
                        error=f"unit process ended without a result (exit code {unit.process.exitcode})")
                    if unit.result is None:
                        display.event(index, "result", results[index])
                    unit.conn.close()
                    del running[index]
    finally:
        for unit in running.values():
            unit.process.terminate()  # SIGTERM: the unit unwinds through its finally blocks, disarmed
        for unit in running.values():
            unit.process.join(STOP_WAIT_S)
            if unit.process.is_alive():
                unit.process.kill()
                unit.process.join()
            if unit.open:
                _drain(unit, display)  # each unit's last word: "terminated (disarmed)"
            unit.conn.close()
        display.close()
    return [results[job.index] for job in jobs]


def _drain(unit: _Running, display: FleetDisplayBase) -> None:
    """Every message the unit has sent so far, to the display; notes end-of-file."""
    try:
        while unit.conn.poll():
            # a message is read whole: a signal between its length and its body would leave the pipe
            # out of step, and the unit's last word ("terminated (disarmed)") unread
            with interrupts.deferred():
                kind, *args = unit.conn.recv()
                if kind == "result":
                    unit.result = args[0]
                display.event(unit.job.index, kind, *args)
    except (EOFError, OSError):
        unit.open = False
