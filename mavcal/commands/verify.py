"""``mavcal verify``: prove on the device that a table removes the ripple."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import click

from ..device import open_device
from ..fileio import make_dir
from ..preflight import preflight
from ..profile_checks import profile_vs_device, settle
from ..progress import make_progress
from ..table import load_table
from ..verify import (
    DEFAULT_POINTS,
    VerificationFailed,
    VerifyResult,
    VerifySettings,
    verify_table,
)
from .options import (
    db_option,
    device_option,
    json_option,
    profile_for_device,
    profile_option,
    quiet_option,
    store_url,
    strict_option,
    tag_option,
)


def print_verify(result: VerifyResult, echo=click.echo) -> None:
    """The human summary of a verification (also used by ``calibrate``)."""
    h, unit = result.ripple, result.effort_unit
    echo(f"effort ripple, {h['measurement']}, off: {h['reference']} [{unit}]:")
    echo(f"  RMS  {h['rms_off']:.4g} -> {h['rms_on']:.4g}   reduction {h['reduction_rms_percent']:.1f} %")
    echo(f"  p2p  {h['p2p_off']:.4g} -> {h['p2p_on']:.4g}   reduction {h['reduction_p2p_percent']:.1f} %")
    echo(f"  noise floor (from the data) {h['noise_floor']:.3g} {unit}; "
         f"reduction above it {h['reduction_rms_above_floor_percent']:.1f} %")
    if result.sweep:
        s = result.sweep
        echo(f"slow run at {s['speed_rad_s']:g} rad/s:")
        echo(f"  velocity ripple {s['velocity_ripple_off']:.4g} -> {s['velocity_ripple_on']:.4g} rad/s "
             f"({s['reduction_velocity_ripple_percent']:.1f} %)")
        echo(f"  tracking error RMS {s['tracking_error_rms_off']:.4g} -> {s['tracking_error_rms_on']:.4g} rad "
             f"({s['reduction_tracking_error_rms_percent']:.1f} %)")
    verdict = "PASS" if result.passed else "FAIL"
    echo(f"{verdict}: {h['reduction_rms_percent']:.1f} % of the RMS ripple removed "
         f"(required {result.require_reduction_percent:g} %); device time {result.device_time_s:.1f} s")


@click.command(name="verify")
@click.argument("table_path", metavar="TABLE.json", type=click.Path(dir_okay=False))
@device_option()
@profile_option()
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Write the result as JSON here [default: "
              "not written].")
@click.option("--thorough", is_flag=True,
              help="The long measurement: holds both ways and slow sweeps, compensation off and on "
                   "(default: one revolution at constant velocity, off and on).")
@click.option("--points", type=click.IntRange(min=8), default=DEFAULT_POINTS, show_default=True,
              help="--thorough: hold points per direction (a prime spreads them over every harmonic's phase).")
@click.option("--require-reduction", type=click.FloatRange(0, 100), default=80.0, show_default=True,
              help="Pass when the RMS holding-effort ripple falls by at least this much [%].")
@click.option("--sweep/--no-sweep", default=True, show_default=True,
              help="--thorough: also run the slow constant-velocity check.")
@click.option("--sweep-speed", type=click.FloatRange(min=0, min_open=True),
              help="Speed of the constant-velocity run [rad/s; default: calibrate's, or the slow one with "
                   "--thorough].")
@click.option("--keep/--restore", default=True, show_default=True,
              help="On a pass, leave the table enabled (--keep) or put the previous compensation back.")
@click.option("--record-dir", type=click.Path(file_okay=False), help="Keep the verification recordings here "
              "[default: a temporary directory, removed].")
@db_option
@tag_option
@strict_option
@quiet_option
@json_option
def command(table_path, device_url, profile, output, thorough, points, require_reduction, sweep, sweep_speed, keep,
            record_dir, db, tags, strict, quiet, as_json) -> None:
    """Upload TABLE.json to the device, measure ripple with compensation off and on, report.

    Exit 5 when the reduction misses --require-reduction; the device's previous compensation
    is restored on failure or interruption.

    \b
    Example:
      mavcal verify --device sim://gbm2804 calibration/table.json -o verify.json
    """
    from ..analysis.quality import rated_effort
    from ..store import RunContext, RunLog, open_store, parse_tags, verify_record

    tags = parse_tags(tags)
    table = load_table(table_path)
    motor = profile_for_device(device_url, profile)
    settings = VerifySettings(thorough=thorough, points=points, require_reduction_percent=require_reduction,
                              sweep_speed_rad_s=sweep_speed, sweep=sweep, keep=keep)
    progress = make_progress(quiet or as_json, sys.stderr)
    # a bad database is reported before the motor moves
    with open_store(store_url(db)) as store, tempfile.TemporaryDirectory(prefix="mavcal-verify-") as scratch:
        workdir = make_dir(record_dir) if record_dir else Path(scratch)
        with open_device(device_url) as device:
            for warning in settle(profile_vs_device(motor, device.info()), strict):
                click.echo(f"warning: {warning}", err=True)
            context = RunContext("verify", device.info(), motor.name, tags)
            checked = preflight(table, context.info, motor, strict=strict, source=table_path)
            for warning in checked.warnings:
                click.echo(f"warning: {warning}", err=True)
            try:
                with RunLog(store, context) as log:
                    result = verify_table(device, motor, checked.upload, settings, workdir, progress)
                    reference = rated_effort(motor, result.effort_unit).effort
                    log.finish(verify_record(context, result, reference, str(Path(table_path).resolve())))
            finally:
                progress.close()
    if output:
        result.save(output)
    if as_json:
        click.echo(json.dumps({k: v for k, v in result.as_dict().items() if k not in ("ripple", "sweep")}
                              | {"reduction_rms_percent": result.reduction_rms_percent}, default=float))
    elif not quiet:
        print_verify(result)
    if not result.passed:
        raise VerificationFailed(f"{result.reduction_rms_percent:.1f} % reduction is below the required "
                                 f"{require_reduction:g} %")
