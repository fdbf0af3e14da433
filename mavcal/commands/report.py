"""``mavcal report``: a model (+ its recordings, + a verify result) -> HTML or Markdown + PNGs."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..analysis.sweep import MotorConstants
from ..importers import ANGLE_UNITS, EFFORT_UNITS, read_input
from ..model import CoggingModel
from ..profiles import load_profile
from ..report import FORMATS, load_verify_result, render_report
from ..table import load_table
from .options import json_option, profile_option, quiet_option


@click.command(name="report")
@click.argument("model_path", metavar="MODEL.json", type=click.Path(path_type=Path))
@click.argument("recordings", metavar="[RECORDING]...", nargs=-1, type=click.Path(path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Report file to write; the PNGs go beside it as <stem>-<figure>.png.")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default="html", show_default=True,
              help="html (figures embedded) or md (Markdown linking the PNGs).")
@click.option("--verify", "verify_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Verify result JSON (from mavcal verify) for the before/after figure.")
@click.option("--table", "table_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Exported table JSON (from export-table or calibrate) for the table-error figure.")
@profile_option("Profile for correcting CSV sweeps (inertia, Kt) and for Nm axes [default: the model's Kt].")
@click.option("--angle-unit", type=click.Choice(ANGLE_UNITS), help="Unit of a CSV column named 'angle' [default: rad].")
@click.option("--cpr", type=click.IntRange(min=2), help="Encoder counts per revolution (CSV counts, .npy) "
              "[default: none].")
@click.option("--effort-unit", type=click.Choice(EFFORT_UNITS), help="Effort unit of CSV / .npy recordings "
              "[default: A].")
@quiet_option
@json_option
def command(model_path, recordings, output, fmt, verify_path, table_path, profile, angle_unit, cpr, effort_unit,
            quiet, as_json) -> None:
    """Render a calibration report with plots, from a model, recordings and a verify result.

    Waveforms with the model, friction, harmonic spectrum with the noise floor and predicted
    orders, residual, the table's own error, and before/after ripple from --verify.

    Without RECORDINGs the report shows what the model file holds.

    \b
    Example:
      mavcal report calibration/model.json calibration/recording.mcap \\
          --verify calibration/verify.json --table calibration/table.json -o report.html
    """
    model = CoggingModel.load(model_path)
    verify = load_verify_result(verify_path) if verify_path else None
    waveforms = [read_input(p, angle_unit=angle_unit, cpr=cpr, effort_unit=effort_unit) for p in recordings]
    motor = MotorConstants.from_profile(load_profile(profile)) if profile else None
    table = load_table(table_path) if table_path else None
    written = render_report(model, waveforms, verify, output, fmt, motor, table=table)
    if as_json:
        click.echo(json.dumps({"files": [str(p) for p in written]}, indent=2))
    elif not quiet:
        for path in written:
            click.echo(f"wrote {path}")
