"""``mavcal calibrate``: collect, fit, export, verify and report in one run."""

from __future__ import annotations

import json
import sys

import click

from ..calibrate import (
    CALIBRATE_SWEEP_SPEED_RAD_S,
    FORMATS,
    CalibrateSettings,
    calibrate,
    prepare_output_dir,
)
from ..device import open_device
from ..export import LossyExport
from ..export.trace import describe
from ..progress import make_progress
from ..verify import DEFAULT_POINTS, VerificationFailed, VerifySettings
from .options import (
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


@click.command(name="calibrate")
@device_option()
@profile_option()
@click.option("-o", "--output", "outdir", default="calibration", show_default=True,
              type=click.Path(file_okay=False), help="Directory for every file the run produces; must be new or "
              "empty unless --force.")
@click.option("--force", is_flag=True, help="Use a non-empty output directory: first remove the files an earlier "
              "calibration wrote there (recording, model, tables, verify, report, summary).")
@collection_options("sweep", True, f"{CALIBRATE_SWEEP_SPEED_RAD_S:g}")
@click.option("--format", "formats", multiple=True, type=click.Choice(sorted(FORMATS)),
              help="Table formats to write (repeat) [default: c, json, csv, bin].")
@click.option("--dtype", type=click.Choice(["auto", "float32", "int16", "int8"]), default="auto", show_default=True,
              help="Table entry type; auto: the narrowest whose interpolation + quantization error stays "
                   "within 2 % of the cogging RMS.")
@click.option("--size", default="auto", show_default=True, help="Table entries, a power of two, or auto (the "
              "smallest meeting 1 % of the cogging RMS).")
@click.option("--name", default="mavcal_cogging", show_default=True, help="C identifier prefix.")
@click.option("--split", is_flag=True, help="table.h declares the table extern and table.c defines it once, so "
              "several files including the header share one copy in flash.")
@click.option("--allow-lossy", is_flag=True, help="Accept a moteus/ODrive map whose own lookup error exceeds "
              "1 % of the cogging RMS (default: exit 5, files kept).")
@click.option("--verify/--no-verify", default=True, show_default=True, help="Verify the table on the device.")
@click.option("--verify-points", type=click.IntRange(min=8), default=DEFAULT_POINTS, show_default=True,
              help="Verification hold points per direction (a prime spreads them over every harmonic's phase).")
@click.option("--require-reduction", type=click.FloatRange(0, 100), default=80.0, show_default=True,
              help="Verification passes at this RMS ripple reduction [%].")
@click.option("--report/--no-report", default=True, show_default=True, help="Write report.html with plots.")
@strict_option
@quiet_option
@json_option
@click.pass_context
def command(ctx, device_url, profile, outdir, force, formats, dtype, size, name, split, allow_lossy, verify, verify_points,
            require_reduction, report, strict, quiet, as_json, **options) -> None:
    """Calibrate a motor end to end and print a summary table.

    Writes OUTPUT/recording.mcap, model.json, table.h/.json/.csv/.bin, verify.json,
    report.html and summary.json. Exit 5 when verification misses --require-reduction.
    Collection takes collect's method, convergence and safety-limit options.

    \b
    Example (the built-in simulator of a 12N14P gimbal motor):
      mavcal calibrate --device sim://gbm2804 -o calibration
    A real motor with a load attached, gentler limits:
      mavcal calibrate --device serial:///dev/ttyACM0 --profile mymotor.toml --effort-limit 0.5 -o cal
    """
    if size != "auto":
        try:
            size = int(size)
        except ValueError:
            raise click.BadParameter("must be a power of two or auto", param_hint="--size") from None
    motor = profile_for_device(device_url, profile)
    overrides = collection_overrides(motor, options, given_options(ctx))
    settings = CalibrateSettings(
        method=options["method"], until_converged=options["until_converged"],
        formats=tuple(formats) or CalibrateSettings.formats, size=size, dtype=dtype, name=name, verify=verify,
        report=report, collect_overrides=overrides, strict=strict, split_c=split,
        verify_settings=VerifySettings(points=verify_points, require_reduction_percent=require_reduction),
    )
    prepare_output_dir(outdir, force)
    progress = make_progress(quiet or as_json, sys.stderr)
    with open_device(device_url) as device:
        info = device.info()
        try:
            summary = calibrate(device, motor, outdir, settings, progress)
        finally:
            progress.close()
    if as_json:
        click.echo(json.dumps(summary.as_dict(), indent=2, default=float))
    elif not quiet:
        _print_summary(summary, info)
    if summary.verify is not None and not summary.verify.passed:
        raise VerificationFailed(f"{summary.verify.reduction_rms_percent:.1f} % reduction is below the required "
                                 f"{require_reduction:g} %")
    if summary.lossy and not allow_lossy:
        raise LossyExport("; ".join(summary.lossy) + " (files kept; --allow-lossy accepts it)")


def _print_summary(summary, info) -> None:
    q, c, t = summary.model.quality, summary.collect, summary.table
    unit = summary.model.effort_unit
    rows = [
        ("device", f"{info.model}, serial {info.serial_number}, {info.cpr} cpr"),
        ("trace", describe(summary.trace)),
        ("collect", f"{c['method']}, {c['finished']}/{c['planned']} {'points' if c['method'] == 'hold' else 'traverses'}"
                    f", {c['reason']}, device time {c['device_time_s']:.1f} s"),
        ("fit", f"{len(summary.model.harmonics)} harmonics, cogging RMS {q['cogging_rms']:.4g} {unit}, "
                f"residual {100 * (q['residual_fraction'] or 0):.1f} %, predicted reduction "
                f"{q['ripple_reduction_predicted_percent']:.1f} %"),
        ("table", f"{t['size']} x {t['dtype']} = {t['bytes']} bytes, CRC-32 {t['crc32']}"),
    ]
    rows += [("vendor map", line) for line in summary.lossy]
    if summary.verify is not None:
        v = summary.verify
        rows.append(("verify", f"{'PASS' if v.passed else 'FAIL'}: RMS ripple {v.hold['rms_off']:.4g} -> "
                               f"{v.hold['rms_on']:.4g} {unit} ({v.reduction_rms_percent:.1f} % removed, noise floor "
                               f"{v.hold['noise_floor']:.2g}), device time {v.device_time_s:.1f} s"))
    rows.append(("files", f"{summary.outdir}/ " + " ".join(summary.files.values())))
    rows.append(("wall time", f"{summary.wall_s:.1f} s"))
    width = max(len(k) for k, _ in rows)
    click.echo("")
    for key, value in rows:
        click.echo(f"{key:<{width}}  {value}")
    for warning in summary.warnings:
        click.echo(f"warning: {warning}", err=True)
