"""``mavcal collect``: position-hold or velocity-sweep collection into an MCAP recording."""

from __future__ import annotations

import json
from pathlib import Path

import click
from click.core import ParameterSource

from ..collect import (
    HoldSettings,
    SafetyLimits,
    SweepSettings,
    collect,
    settings_from_recording,
)
from ..device import DeviceURL, open_device
from ..errors import InputError
from ..profiles import from_document, load_profile
from ..progress import make_progress
from ..recording import read_recording

# Flags that only one method takes (the rest apply to both).
HOLD_FLAGS = {"points": "--points", "passes": "--passes", "approach_speed": "--approach-speed",
              "creep_speed": "--creep-speed", "creep": "--creep",
              "settle_velocity": "--settle-velocity",
              "settle_position": "--settle-position", "dwell": "--dwell", "timeout": "--timeout",
              "average": "--average"}
SWEEP_FLAGS = {"speed": "--speed", "revolutions": "--revolutions", "runup": "--runup"}
COMMON_FLAGS = {"method": "--method", "directions": "--directions", "until_converged": "--until-converged",
                "tolerance": "--tolerance", "max_order": "--max-order", "move_speed": "--move-speed",
                "sample_rate": "--sample-rate", "effort_limit": "--effort-limit",
                "position_error_limit": "--position-error-limit", "temperature_limit": "--temperature-limit",
                "profile": "--profile"}


@click.command(name="collect")
@click.option("--device", "device_url", required=True, metavar="URL", help="Device URL, e.g. sim://gbm2804?seed=1.")
@click.option("--profile", default=None, metavar="NAME|PATH",
              help="Motor profile (default for sim://: the simulated profile).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Recording to write (.mcap). With --resume: default the resumed file.")
@click.option("--method", default="hold", show_default=True, help="hold (Piccoli & Yim) or sweep.")
@click.option("--points", type=int, default=None, help="Hold: grid size N [default: >= 4x the profile's highest order, a power of 2].")
@click.option("--directions", default="both", show_default=True, help="both, fwd or bwd.")
@click.option("--passes", type=int, default=None, help="Hold: visit the grid in this many interleaved passes [1; 4 with --until-converged].")
@click.option("--speed", type=float, default=None, help="Sweep: speed in rad/s [default: from the profile's gains and cogging].")
@click.option("--revolutions", type=int, default=None, help="Sweep: passes of one revolution each way [1; at most 4 with --until-converged].")
@click.option("--runup", type=float, default=None, help="Sweep: seconds at speed before and after each revolution [0.3].")
@click.option("--until-converged/--no-until-converged", default=False, show_default=True,
              help="Stop once the harmonic estimate's in-pass standard error is within 0.75 % (sweeps: often "
                   "after one pass) or it changes less than --tolerance between passes.")
@click.option("--tolerance", type=float, default=None, help="Relative change that counts as converged [0.02].")
@click.option("--max-order", type=int, default=None, help="Highest cogging order to resolve [the profile's highest].")
@click.option("--approach-speed", type=float, default=None, help="Hold: ramp speed onto each point, rad/s [0.5].")
@click.option("--creep-speed", type=float, default=None, help="Hold: speed of the final creep onto each point, rad/s [0.03].")
@click.option("--creep", type=float, default=None, help="Hold: seconds of final creep onto each point [0.15].")
@click.option("--settle-velocity", type=float, default=None, help="Hold: settled below this |mean velocity|, rad/s.")
@click.option("--settle-position", type=float, default=None, help="Hold: settled below this |mean position error|, rad [4 counts].")
@click.option("--dwell", type=float, default=None, help="Hold: seconds the settle thresholds must hold.")
@click.option("--timeout", type=float, default=None, help="Hold: seconds per attempt to settle (retried once, then marked bad).")
@click.option("--average", type=float, default=None, help="Hold: averaging window, seconds.")
@click.option("--move-speed", type=float, default=None, help="Speed of moves between measurements, rad/s.")
@click.option("--sample-rate", type=float, default=None, help="Recorded sample rate, Hz [hold 1000; sweep every control cycle, at most what the link carries].")
@click.option("--effort-limit", type=float, default=None, help="Abort above this |effort| [the profile's current limit].")
@click.option("--position-error-limit", type=float, default=None, help="Abort above this |position error|, rad [the profile's].")
@click.option("--temperature-limit", type=float, default=None, help="Abort above this winding temperature, degC [the profile's].")
@click.option("--resume", "resume_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Continue this interrupted recording (its own settings) without redoing finished points.")
@click.option("--force", is_flag=True, help="Overwrite an existing output recording.")
@click.option("-q", "--quiet", is_flag=True, help="No progress output.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@click.pass_context
def command(ctx: click.Context, device_url: str, profile: str | None, output: Path | None, resume_path: Path | None,
            force: bool, quiet: bool, as_json: bool, **options) -> None:
    """Collect a cogging waveform from a device into an MCAP recording.

    Exit codes: 2 bad input, 3 device timeout/disconnect, 4 device fault or safety abort,
    130 Ctrl-C, 143 SIGTERM. The motor is disarmed and the recording finished (marked
    incomplete) on every one of them; continue it with --resume.
    """
    given = {name for name in [*HOLD_FLAGS, *SWEEP_FLAGS, *COMMON_FLAGS]
             if ctx.get_parameter_source(name) == ParameterSource.COMMANDLINE}
    if resume_path is not None:
        stray = sorted(COMMON_FLAGS.get(n) or HOLD_FLAGS.get(n) or SWEEP_FLAGS[n] for n in given - {"profile"})
        if stray:
            raise InputError(f"--resume continues with the recording's own settings: drop {', '.join(stray)}")
        previous = read_recording(resume_path, recover=True)
        settings = settings_from_recording(previous)
        prof = from_document(previous.metadata["profile"], source=str(resume_path))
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
        prof = load_profile(profile or _simulated_profile(device_url))
        settings = None
    progress = make_progress(quiet)
    try:
        with open_device(device_url) as device:
            if settings is None:
                settings = _settings(prof, options, given, device)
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
                   f"{len(summary.bad_points)} bad, device time {summary.device_time_s:.1f} s{converged} ({state}: {summary.reason})",
                   err=True)


def _simulated_profile(device_url: str) -> str:
    url = DeviceURL.parse(device_url)
    if url.scheme != "sim" or not url.target:
        raise InputError("--profile: required for a real device (the simulator's URL names its profile)")
    return url.target


def _settings(profile, options: dict, given: set[str], device) -> HoldSettings | SweepSettings:
    method = options["method"]
    if method not in ("hold", "sweep"):
        raise InputError(f"--method: must be hold or sweep, got {method!r}")
    foreign = HOLD_FLAGS if method == "sweep" else SWEEP_FLAGS
    stray = sorted(foreign[n] for n in given if n in foreign)
    if stray:
        raise InputError(f"{', '.join(stray)}: not an option of --method {method}")
    limits = SafetyLimits.for_profile(profile, effort=options["effort_limit"],
                                      position_error_rad=options["position_error_limit"],
                                      temperature_c=options["temperature_limit"])
    common = dict(directions=options["directions"], tolerance=options["tolerance"], max_order=options["max_order"],
                  move_speed_rad_s=options["move_speed"], sample_rate_hz=options["sample_rate"])
    if method == "hold":
        return HoldSettings.for_profile(
            profile, until_converged=options["until_converged"], limits=limits, points=options["points"],
            passes=options["passes"], approach_speed_rad_s=options["approach_speed"],
            creep_speed_rad_s=options["creep_speed"], creep_s=options["creep"],
            settle_velocity_rad_s=options["settle_velocity"],
            settle_position_rad=options["settle_position"], dwell_s=options["dwell"], timeout_s=options["timeout"],
            average_s=options["average"], **common)
    return SweepSettings.for_profile(
        profile, gains=device.gains(), until_converged=options["until_converged"], limits=limits,
        speed_rad_s=options["speed"], revolutions=options["revolutions"], runup_s=options["runup"], **common)
