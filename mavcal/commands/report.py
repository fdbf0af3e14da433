"""``mavcal report``: a model (+ its recordings, + a verify result) -> HTML or Markdown + PNGs."""

from __future__ import annotations

from pathlib import Path

import click

from ..analysis.sweep import MotorConstants
from ..importers import ANGLE_UNITS, EFFORT_UNITS, read_input
from ..model import CoggingModel
from ..profiles import load_profile
from ..report import FORMATS, load_verify_result, render_report


@click.command(name="report")
@click.argument("model_path", metavar="MODEL.json", type=click.Path(path_type=Path))
@click.argument("recordings", metavar="[RECORDING]...", nargs=-1, type=click.Path(path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Report file to write; the PNGs go beside it as <stem>-<figure>.png.")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default="html", show_default=True)
@click.option("--verify", "verify_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Verify result JSON (from mavcal verify) for the before/after figure.")
@click.option("--profile", "profile_name", metavar="NAME|PATH", help="Profile for correcting CSV sweeps (inertia, Kt).")
@click.option("--angle-unit", type=click.Choice(ANGLE_UNITS), help="Unit of a CSV column named 'angle'.")
@click.option("--cpr", type=click.IntRange(min=2), help="Encoder counts per revolution (CSV counts, .npy).")
@click.option("--effort-unit", type=click.Choice(EFFORT_UNITS), help="Effort unit of CSV / .npy recordings.")
def command(model_path, recordings, output, fmt, verify_path, profile_name, angle_unit, cpr, effort_unit) -> None:
    """Render a calibration report: waveforms with the model, friction, harmonic spectrum with
    the noise floor and predicted orders, residual, and before/after ripple from --verify.

    Without RECORDINGs the report shows what the model file holds.
    """
    model = CoggingModel.load(model_path)
    verify = load_verify_result(verify_path) if verify_path else None
    waveforms = [read_input(p, angle_unit=angle_unit, cpr=cpr, effort_unit=effort_unit) for p in recordings]
    motor = MotorConstants.from_profile(load_profile(profile_name)) if profile_name else None
    written = render_report(model, waveforms, verify, output, fmt, motor)
    for path in written:
        click.echo(f"wrote {path}")
