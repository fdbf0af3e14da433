"""``mavcal collect``: position-hold or velocity-sweep collection into an MCAP recording."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..collect import HoldSettings, SweepSettings, collect, settings_from_recording
from ..device import open_device
from ..errors import InputError
from ..profile_checks import profile_vs_device, serial_vs_device, settle
from ..profiles import from_document, load_profile
from ..progress import make_progress
from ..recording import read_recording
from .options import (
    COMMON_FLAGS,
    HOLD_FLAGS,
    SWEEP_FLAGS,
    collection_options,
    collection_overrides,
    device_option,
    given_options,
    json_option,
    profile_for_device,
    profile_option,
    quiet_option,
    strict_option,
)


@click.command(name="collect")
@device_option()
@profile_option()
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Recording to write (.mcap) [default with --resume: the resumed file].")
@collection_options("hold", False, "from the velocity-loop bandwidth and LCM(slots, poles), 0.2-2 rad/s")
@click.option("--resume", "resume_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Continue this interrupted recording (its own settings) without redoing finished points.")
@click.option("--force", is_flag=True, help="Replace an existing output recording (only once the new one is complete).")
@strict_option
@quiet_option
@json_option
@click.pass_context
def command(ctx: click.Context, device_url: str, profile: str | None, output: Path | None, resume_path: Path | None,
            force: bool, strict: bool, quiet: bool, as_json: bool, **options) -> None:
    """Collect a cogging waveform from a device into an MCAP recording.

    Exit codes: 2 bad input, 3 device timeout/disconnect, 4 device fault or safety abort,
    130 Ctrl-C, 143 SIGTERM. The motor is disarmed and the recording finished (marked
    incomplete) on every one of them; continue it with --resume.

    \b
    Example:
      mavcal collect --device sim://gbm2804 --method sweep --until-converged -o sweep.mcap
    """
    given = given_options(ctx)
    if resume_path is not None:
        stray = sorted(COMMON_FLAGS.get(n) or HOLD_FLAGS.get(n) or SWEEP_FLAGS[n] for n in given)
        if stray:
            raise InputError(f"--resume continues with the recording's own settings: drop {', '.join(stray)}")
        previous = read_recording(resume_path, recover=True)
        settings = settings_from_recording(previous)
        prof = from_document(previous.metadata["profile"], source=str(resume_path))
        recorded_serial = previous.metadata["device"].get("serial_number")
        if profile is not None and load_profile(profile).to_document() != prof.to_document():
            raise InputError(f"--profile {profile}: differs from the profile {resume_path} was collected with")
        output = output or resume_path
        if output != resume_path and output.exists() and not force:
            raise InputError(f"{output}: exists (use --force to overwrite it)")
    else:
        if output is None:
            raise InputError("-o/--output: name the recording to write")
        if output.exists() and not force:
            raise InputError(f"{output}: exists (use --force to overwrite it, or --resume to continue it)")
        prof = profile_for_device(device_url, profile)
        settings = recorded_serial = None
    progress = make_progress(quiet or as_json)
    try:
        with open_device(device_url) as device:
            info = device.info()
            for warning in settle(profile_vs_device(prof, info) +
                                  serial_vs_device(recorded_serial, info, f"the recording {resume_path}"), strict):
                click.echo(f"warning: {warning}", err=True)
            if settings is None:
                overrides = collection_overrides(prof, options, given)
                if options["method"] == "hold":
                    settings = HoldSettings.for_profile(prof, until_converged=options["until_converged"], **overrides)
                else:
                    settings = SweepSettings.for_profile(prof, gains=device.gains(), speed_probe=True,
                                                         until_converged=options["until_converged"], **overrides)
            summary = collect(device, prof, settings, output, progress=progress,
                              resume=False if resume_path is None else resume_path)
    finally:
        progress.close()
    if as_json:
        click.echo(json.dumps(summary.as_dict(), indent=2))
    elif not quiet:
        state = "complete" if summary.complete else "INCOMPLETE"
        unit = "points" if summary.method == "hold" else "traverses"
        converged = "" if summary.converged is None else f", converged: {'yes' if summary.converged else 'no'}"
        click.echo(f"{summary.path}: {summary.method}, {summary.finished}/{summary.planned} {unit}, "
                   f"{len(summary.bad_points)} bad, device time {summary.device_time_s:.1f} s{converged} "
                   f"({state}: {summary.reason})", err=True)
