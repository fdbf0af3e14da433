"""``mavcal calibrate``: collect, fit, export, verify and report in one run (one unit or many)."""

from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

import click

from ..calibrate import FORMATS, CalibrateSettings, prepare_output_dir
from ..errors import InputError
from ..export import LossyExport
from ..export.trace import describe
from ..progress import make_progress
from ..verify import DEFAULT_POINTS, VerificationFailed, VerifySettings
from .options import (
    collection_options,
    collection_overrides,
    db_option,
    given_options,
    json_option,
    profile_for_device,
    profile_option,
    quiet_option,
    store_url,
    strict_option,
    tag_option,
)


@click.command(name="calibrate")
@click.option("--device", "device_urls", multiple=True, metavar="URL",
              help="Device URL, required (no default: name the simulator explicitly, sim://gbm2804); repeat for "
                   "several units.")
@click.option("--devices", "devices_file", type=click.Path(dir_okay=False),
              help="File listing devices, one 'URL [key=value ...]' per line; each unit goes into OUTPUT/<serial>/.")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True,
              help="Units calibrated at once (one process each) when there are several devices.")
@profile_option()
@click.option("-o", "--output", "outdir", default="calibration", show_default=True,
              type=click.Path(file_okay=False), help="Directory for every file the run produces; must be new or "
              "empty unless --force.")
@click.option("--force", is_flag=True, help="Use a non-empty output directory: first remove the files an earlier "
              "calibration wrote there (recording, model, tables, verify, report, summary).")
@collection_options("sweep", True, "from the velocity-loop bandwidth and the encoder, at least 0.5")
@click.option("--format", "formats", multiple=True, type=click.Choice(sorted(FORMATS)),
              help="Table formats to write (repeat) [default: c, json, csv, bin].")
@click.option("--dtype", type=click.Choice(["auto", "float32", "int16", "int8"]), default="auto", show_default=True,
              help="Table entry type; auto: the narrowest whose interpolation + quantization error stays "
                   "within 2 % of the cogging RMS.")
@click.option("--size", default="auto", show_default=True, help="Table entries, a power of two, or auto (the "
              "smallest meeting 1 % of the cogging RMS).")
@click.option("--name", default="mavcal_cogging", show_default=True, help="C identifier prefix.")
@click.option("--c-source", is_flag=True, help="table.h declares the table extern and table.c defines it once, so "
              "several files including the header share one copy in flash.")
@click.option("--allow-lossy", is_flag=True, help="Accept a moteus/ODrive map whose own lookup error exceeds "
              "1 % of the cogging RMS (default: exit 5, files kept).")
@click.option("--verify/--no-verify", default=True, show_default=True, help="Verify the table on the device.")
@click.option("--thorough", is_flag=True,
              help="Verify with the long measurement (holds both ways and slow sweeps, off and on).")
@click.option("--verify-points", type=click.IntRange(min=8), default=DEFAULT_POINTS, show_default=True,
              help="--thorough: hold points per direction.")
@click.option("--require-reduction", type=click.FloatRange(0, 100), default=80.0, show_default=True,
              help="Verification passes at this RMS ripple reduction [%].")
@click.option("--report/--no-report", default=True, show_default=True, help="Write report.html with plots.")
@db_option
@tag_option
@strict_option
@quiet_option
@json_option
@click.pass_context
def command(ctx, device_urls, devices_file, jobs, profile, outdir, force, formats, dtype, size, name, c_source,
            allow_lossy, verify, thorough, verify_points, require_reduction, report, db, tags, strict, quiet, as_json,
            **options) -> None:
    """Calibrate a motor end to end and print a summary table.

    Writes OUTPUT/recording.mcap, model.json, table.h/.json/.csv/.bin, verify.json,
    report.html and summary.json. Exit 5 when verification misses --require-reduction.
    Collection takes collect's method, convergence and safety-limit options. With several
    devices (--device repeated, --devices FILE) each unit runs in its own process into
    OUTPUT/<serial>/, --jobs at a time; the exit code is the first failing unit's.

    \b
    Example (the built-in simulator of a 12N14P gimbal motor):
      mavcal calibrate --device sim://gbm2804 -o calibration
    A real motor with a load attached, gentler limits:
      mavcal calibrate --device serial:///dev/ttyACM0 --profile mymotor.toml --effort-limit 0.5 -o cal
    """
    from ..fleet import calibrate_fleet, calibrate_unit, check_all_passed, read_device_list, summary_table
    from ..store import open_store, parse_tags

    if size != "auto":
        try:
            size = int(size)
        except ValueError:
            raise click.BadParameter("must be a power of two or auto", param_hint="--size") from None
    units = [(url, {}) for url in device_urls] + (read_device_list(devices_file) if devices_file else [])
    if not units:
        raise InputError("--device: name the device to calibrate (the built-in simulator: --device sim://gbm2804)")
    motor = profile_for_device(units[0][0], profile)
    settings = CalibrateSettings(
        method=options["method"], until_converged=options["until_converged"],
        formats=tuple(formats) or CalibrateSettings.formats, size=size, dtype=dtype, name=name, verify=verify,
        report=report, collect_overrides=collection_overrides(motor, options, given_options(ctx)), strict=strict,
        c_source=c_source,
        verify_settings=VerifySettings(thorough=thorough, points=verify_points,
                                       require_reduction_percent=require_reduction),
    )
    prepare_output_dir(outdir, force)
    tags = parse_tags(tags)
    if len(units) > 1:
        results = calibrate_fleet(units, functools.partial(profile_for_device, profile=profile), outdir, settings,
                                  store_url(db), tags, jobs, quiet)
        click.echo("\n".join(summary_table(results)))
        check_all_passed(results)
        return
    device_url, unit_tags = units[0]
    progress = make_progress(quiet or as_json, sys.stderr)
    with open_store(store_url(db)) as store:  # a bad database is reported before the motor moves
        try:
            unit = calibrate_unit(device_url, motor, Path(outdir), settings, progress, store, tags | unit_tags)
        finally:
            progress.close()
    summary = unit.summary
    if as_json:
        click.echo(json.dumps(summary.as_dict(), indent=2, default=float))
    elif not quiet:
        _print_summary(summary, unit.info)
    for warning in summary.warnings:
        click.echo(f"warning: {warning}", err=True)
    if summary.verify is not None and not summary.verify.passed:
        raise VerificationFailed(f"{summary.verify.reduction_rms_percent:.1f} % reduction is below the required "
                                 f"{require_reduction:g} %")
    if summary.lossy and not allow_lossy:
        raise LossyExport("; ".join(summary.lossy) + " (files kept; --allow-lossy accepts it)")


def _print_summary(summary, info) -> None:
    q, c, t = summary.model.quality, summary.collect, summary.table
    speed = f" at {summary.sweep_speed_rad_s:g} rad/s" if summary.sweep_speed_rad_s else ""
    if summary.probe_speed_rad_s:
        speed += f" + speed probe at {summary.probe_speed_rad_s:g} rad/s"
    unit = summary.model.effort_unit
    rows = [
        ("device", f"{info.model}, serial {info.serial_number}, {info.cpr} cpr"),
        ("trace", describe(summary.trace)),
        ("collect", f"{c['method']}{speed}, {c['finished']}/{c['planned']} "
                    f"{'points' if c['method'] == 'hold' else 'traverses'}, {c['reason']}, "
                    f"device time {c['device_time_s']:.1f} s"),
        ("fit", f"{len(summary.model.harmonics)} harmonics, cogging RMS {q['cogging_rms']:.4g} {unit}, "
                f"residual {100 * (q['residual_fraction'] or 0):.1f} %, predicted reduction "
                f"{q['ripple_reduction_predicted_percent']:.1f} %"),
        ("table", f"{t['size']} x {t['dtype']} = {t['bytes']} bytes, CRC-32 {t['crc32']}, "
                  f"adds {t['error_rms']:.3g} {unit} RMS to the model"
                  + ("" if t["remaining_with_table_rms"] is None
                     else f" (predicted left with it: {t['remaining_with_table_rms']:.3g} {unit})")),
    ]
    rows += [("vendor map", line) for line in summary.lossy]
    if summary.verify is not None:
        v = summary.verify
        rows.append(("verify", f"{'PASS' if v.passed else 'FAIL'}: RMS ripple {v.ripple['rms_off']:.4g} -> "
                               f"{v.ripple['rms_on']:.4g} {unit} ({v.reduction_rms_percent:.1f} % removed, noise floor "
                               f"{v.ripple['noise_floor']:.2g}; {v.ripple['measurement']}), "
                               f"device time {v.device_time_s:.1f} s"))
    d = summary.device_time
    rows.append(("device time", f"collect {d['collect_s']:.1f} s + verify {d['verify_s']:.1f} s = {d['total_s']:.1f} s"))
    rows.append(("files", f"{summary.outdir}/ " + " ".join(summary.files.values())))
    rows.append(("wall time", f"{summary.wall_s:.1f} s"))
    width = max(len(k) for k, _ in rows)
    click.echo("")
    for key, value in rows:
        click.echo(f"{key:<{width}}  {value}")
