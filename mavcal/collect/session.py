"""One collection on an already open device: metadata, recording, arming, safe exit, resume.

:func:`collect` is the library entry point (``mavcal collect``, ``calibrate`` and ``verify``
call it). It arms the device in position mode and disarms it on every way out; it never
touches the compensation table or its enable flag, so ``verify`` can run it with
compensation off and on. The recording is finished in a ``finally``: after an abort it is a
valid MCAP file marked incomplete, and ``resume`` continues it without redoing finished work.
"""

from __future__ import annotations

import copy
import datetime
import json
import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .. import __version__
from ..angles import AngleFrame
from ..device.base import Device
from ..device.values import Capability, ControlMode, DeviceInfo
from ..errors import InputError, MavcalError, Terminated
from ..fileio import check_replaceable
from ..profiles import Profile
from ..progress import Progress
from ..recording import FORMAT_VERSION, Recording, RecordingWriter, read_recording
from .convergence import HarmonicConvergence
from .hold import plan_holds, run_holds
from .recorder import Recorder
from .settings import HoldSettings, SweepSettings
from .sweep import check_link_rate, plan_sweep, run_sweep

TWO_PI = 2.0 * math.pi
ARM_SETTLE_S = 0.25  # held after arming, before the start position is read
Settings = HoldSettings | SweepSettings


@dataclass
class CollectSummary:
    """What a collection did. ``device_time_s`` is this run's; ``total_device_time_s`` includes
    the sessions of a resumed recording."""

    path: str
    method: str
    complete: bool
    reason: str  # "done", "converged", "already complete", or why it stopped
    converged: bool | None  # None unless until_converged
    device_time_s: float
    total_device_time_s: float
    planned: int  # hold points or sweep traverses
    finished: int
    bad_points: list[dict] = field(default_factory=list)
    convergence: list[float | None] = field(default_factory=list)  # relative change per estimate
    standard_errors: list[float | None] = field(default_factory=list)  # relative standard error per estimate
    sessions: int = 1
    # the recording as written (in memory: no need to read the file back); None after a resume
    recording: Recording | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: copy.deepcopy(getattr(self, f.name)) for f in fields(self) if f.name != "recording"}


def settings_from_recording(rec: Recording) -> Settings:
    """The settings a recording was made with (for ``--resume``)."""
    method = rec.metadata["method"]
    cls = {"hold": HoldSettings, "sweep": SweepSettings}.get(method.get("name"))
    if cls is None:
        raise InputError(f"{rec.path}: unknown collection method {method.get('name')!r}")
    return cls.from_dict(method)


def is_simulator(info: DeviceInfo) -> bool:
    """mavcal's own simulator, in-process or served over a transport: no wall-clock times."""
    return info.firmware.startswith("mavcal-sim") or info.model.startswith("simulator/")


def collect(device: Device, profile: Profile, settings: Settings, path: str | Path,
            progress: Progress | None = None, resume: bool | str | Path = False) -> CollectSummary:
    """Collect a cogging waveform from an open ``device`` into the recording ``path``.

    ``resume``: True continues the interrupted recording at ``path`` in place; a path
    continues that recording and writes the result to ``path``. Raises InputError (nothing
    energized) for an unwritable path or a recording that does not match; the device's own
    errors (DeviceFault, DeviceDisconnected...), SafetyAbort, KeyboardInterrupt and
    Terminated propagate after the motor is disarmed and the recording finished.
    """
    progress = progress or Progress()
    path = check_replaceable(path)  # before anything moves
    info = device.info()
    for capability in (Capability.POSITION, Capability.STREAM):
        device.require(capability)
    try:  # the frame every sample will be recorded in: checked before the motor moves
        AngleFrame.from_dict({"cpr": info.cpr})
    except ValueError as exc:
        raise InputError(f"{info.vendor} {info.model}: the device reports an unusable encoder ({exc})") from None
    if isinstance(settings, SweepSettings):
        check_link_rate(settings, device.decimation(settings.sample_rate_hz))
    previous = None
    if resume:
        source = path if resume is True else Path(resume)
        previous = read_recording(source, recover=True)
        _check_resumable(previous, profile, settings, info)
        if previous.complete:
            return _summary(previous, path, device_time_s=0.0, reason="already complete")
    convergence = _convergence(profile, settings, previous)  # before the file exists: nothing to clean up
    state = device.read_state()
    # Written beside ``path`` and renamed over it at the end: a file already at ``path`` (--force,
    # --resume) is replaced only by a finished recording, or an interrupted one that continues it.
    scratch = path.with_name(f".{path.name}.tmp")
    replaces = path.exists() and not (previous is not None and source.resolve() == path.resolve())
    try:
        if previous is None:
            metadata = _metadata(profile, info, settings, float(state["time_s"]))
            metadata["stream"] = device.decimation(settings.sample_rate_hz).as_dict()  # for the fit's boxcar bound
            writer = RecordingWriter(scratch, metadata)
            session = 0
        else:
            writer = RecordingWriter(scratch, previous.metadata)
            writer.copy_from(previous)
            session = int(previous.samples["session"].max()) + 1 if len(previous.samples) else 1
    except OSError as exc:
        _discard(scratch)
        raise _write_error(path, exc) from None
    writer.begin_session(float(state["time_s"]))
    rec = Recorder(device, writer, settings.limits, info.effort_unit, settings.sample_rate_hz, session)
    holds = [] if previous is None or previous.holds is None else previous.holds.to_dict("records")
    traverses = [] if previous is None or previous.traverses is None else previous.traverses.to_dict("records")
    status: dict[str, Any] = {"complete": False, "reason": "not started"}
    converged = None

    def keep_hold(summary: dict) -> None:
        writer.write_hold(summary)
        holds.append(summary)

    def keep_traverse(summary: dict) -> None:
        writer.write_traverse(summary)
        traverses.append(summary)

    def say(text: str) -> None:
        rec.log("info", text)
        progress.note(text)

    write_failure: OSError | None = None
    try:
        rec.log("info", f"{'resumed' if previous else 'started'} {settings.name} collection, session {session}: "
                        f"{info.vendor} {info.model} serial {info.serial_number}")
        device.set_mode(ControlMode.POSITION)
        device.arm()
        # Let the controller catch the rotor (a loaded arm may be falling) before planning from it.
        position = float(rec.stream(ARM_SETTLE_S, direction=1, pass_index=0)["setpoint_rad"][-1])
        plan = None if previous is None else previous.metadata.get("plan")
        if plan is None:  # a fresh run, or one stopped before it got this far
            plan = _new_plan(settings, position)
            writer.add_plan(plan)
        if settings.name == "hold":
            done = {(int(h["pass"]), int(h["direction"]), int(h["point"])) for h in holds}
            todo = [t for t in plan_holds(settings, plan["start_index"]) if t.key not in done]
            turn = 0 if not todo else round((position - TWO_PI * todo[0].index / settings.points) / TWO_PI)
            converged = run_holds(rec, settings, todo, position_rad=position, turn_offset=turn, progress=progress,
                                  convergence=convergence, on_point=keep_hold, say=say)
        else:
            done = {(int(t["pass"]), int(t["direction"])) for t in traverses}
            todo = [t for t in plan_sweep(settings) if t.key not in done]
            origin = plan["start_rad"]
            if todo:
                origin += TWO_PI * round((position - (origin + todo[0].start_rad)) / TWO_PI)
            converged = run_sweep(rec, settings, todo, origin_rad=origin, position_rad=position, progress=progress,
                                  convergence=convergence, on_traverse=keep_traverse, say=say)
        status = {"complete": True, "reason": "converged" if converged else "done"}
        rec.log("info", f"{settings.name} collection {status['reason']}: device time {rec.device_time_s:.3f} s")
    except KeyboardInterrupt:
        status = {"complete": False, "reason": "interrupted (Ctrl-C)"}
        raise
    except Terminated:
        status = {"complete": False, "reason": "terminated (SIGTERM)"}
        raise
    except MavcalError as exc:
        status = {"complete": False, "reason": f"{type(exc).__name__}: {exc}"}
        kept = _incomplete_path(path) if replaces else path
        exc.args = (f"{exc}; {kept} kept, incomplete (continue with --resume {kept})"
                    + (f"; {path} is unchanged" if replaces else ""),)
        raise
    except OSError as exc:  # the backends turn link errors into DeviceError: this is the recording's file
        status = {"complete": False, "reason": f"cannot write the recording ({exc.strerror or exc})"}
        write_failure = exc
    except BaseException as exc:
        status = {"complete": False, "reason": f"{type(exc).__name__}: {exc}"}
        raise
    finally:
        try:
            device.disarm()
        finally:
            try:
                rec.flush()
                if not status["complete"]:
                    rec.log("error", f"collection stopped: {status['reason']}; motor disarmed")
                status.update(converged=converged, device_time_s=rec.device_time_s,
                              convergence=convergence.changes if convergence else [],
                              standard_errors=convergence.standard_errors if convergence else [])
                writer.close(status)
            except OSError as exc:
                write_failure = write_failure or exc
            finally:  # even if finishing failed otherwise: an unfinished file is a truncated one, resumable
                if write_failure is not None:
                    writer.abandon()
                    _discard(scratch)
                else:
                    writer.path = path if status["complete"] or not replaces else _incomplete_path(path)
                    os.replace(scratch, writer.path)  # the in-memory recording names the file it is now
    if write_failure is not None:
        raise _write_error(path, write_failure) from None
    bad = [{"point": int(h["point"]), "direction": int(h["direction"]), "pass": int(h["pass"]),
            "commanded_rad": float(h["commanded_rad"])} for h in holds if not h["ok"]]
    return CollectSummary(
        path=str(path), method=settings.name, complete=True, reason=status["reason"], converged=converged,
        device_time_s=rec.device_time_s,
        total_device_time_s=rec.device_time_s + (previous.device_time_s if previous is not None else 0.0),
        planned=int(plan["planned"]), finished=len(holds) if settings.name == "hold" else len(traverses),
        bad_points=bad, convergence=list(convergence.changes if convergence else []),
        standard_errors=list(convergence.standard_errors if convergence else []), sessions=session + 1,
        recording=writer.recording() if previous is None else None)


def _incomplete_path(path: Path) -> Path:
    """Where an interrupted collection goes when a finished recording at ``path`` must stay."""
    return path.with_name(f"{path.stem}.incomplete{path.suffix}")


def _discard(scratch: Path) -> None:
    try:
        scratch.unlink(missing_ok=True)
    except OSError:
        pass


def _write_error(path: Path, exc: OSError) -> InputError:
    kept = f"{path} is unchanged" if path.exists() else f"nothing was written to {path}"
    return InputError(f"{path}: cannot write the recording ({exc.strerror or exc}); motor disarmed, {kept}")


def _new_plan(settings: Settings, position_rad: float) -> dict[str, Any]:
    """What the method derives from where the rotor starts (kept for --resume)."""
    if settings.name == "hold":
        start_index = math.ceil(position_rad / TWO_PI * settings.points - 1e-9)
        planned = len(plan_holds(settings, start_index))
        return {"start_index": start_index, "planned": planned}
    return {"start_rad": position_rad, "planned": len(plan_sweep(settings))}


def _metadata(profile: Profile, info: DeviceInfo, settings: Settings, device_time_s: float) -> dict:
    wall = None if is_simulator(info) else datetime.datetime.now(datetime.timezone.utc).isoformat()
    return {
        "mavcal": {"version": __version__, "recording_format": FORMAT_VERSION},
        "profile": profile.to_document(),
        "device": info.as_dict(),
        "method": settings.as_dict(),
        "angle_frame": AngleFrame(cpr=info.cpr, zero_counts=0, direction=1).as_dict(),
        "start_time": {"utc": wall, "device_time_s": device_time_s,
                       "note": "utc is null for the simulator so its recordings are byte-stable per seed"},
    }


def _check_resumable(rec: Recording, profile: Profile, settings: Settings, info: DeviceInfo) -> None:
    meta = rec.metadata
    wanted = json.loads(json.dumps(settings.as_dict()))
    for key in sorted(set(wanted) | set(meta["method"])):
        if wanted.get(key) != meta["method"].get(key):
            raise InputError(f"{rec.path}: was collected with {key}={meta['method'].get(key)!r}, "
                             f"not {wanted.get(key)!r}: resume with the recording's settings")
    if json.loads(json.dumps(profile.to_document())) != meta["profile"]:
        raise InputError(f"{rec.path}: was collected with a different profile ({meta['profile']['profile']['name']})")
    serial = meta["device"].get("serial_number")
    if serial != info.serial_number:
        raise InputError(f"{rec.path}: was collected on device {serial}, this is {info.serial_number}")


def _convergence(profile: Profile, settings: Settings, previous: Recording | None) -> HarmonicConvergence | None:
    """The adaptive-stop tracker, fed with what an interrupted run already measured."""
    if not settings.until_converged:
        return None
    tracker = HarmonicConvergence(profile.motor.slots, profile.motor.poles, settings.max_order, settings.tolerance,
                                 settings.noise_budget)
    if previous is not None and len(previous.samples):
        wave = previous.waveform(probe=False)
        tracker.add(wave.angle_rad, wave.effort, wave.direction)
    return tracker


def _summary(rec: Recording, path: Path, device_time_s: float, reason: str) -> CollectSummary:
    """The summary of a recording that needs no more collection."""
    info = rec.summary()
    finished = info["points"]["recorded"] if rec.method == "hold" else len(rec.traverses)
    return CollectSummary(
        path=str(path), method=rec.method, complete=rec.complete, reason=reason,
        converged=rec.status.get("converged"), device_time_s=device_time_s, total_device_time_s=rec.device_time_s,
        planned=int(rec.metadata["plan"]["planned"]), finished=finished, bad_points=info["bad_points"],
        convergence=list(rec.status.get("convergence", [])),
        standard_errors=list(rec.status.get("standard_errors", [])), sessions=info["sessions"])
