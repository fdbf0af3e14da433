"""``mavcal fit``: recordings / CSV / .npy maps -> cogging model JSON (or a comparison)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..analysis import analyze
from ..analysis.align import ALIGN_MODES
from ..analysis.compare import compare_models, describe_comparison
from ..analysis.fit import OFFSET_MODES
from ..analysis.quality import describe
from ..errors import InputError
from ..fileio import atomic_write
from ..importers import ANGLE_UNITS, EFFORT_UNITS, read_input
from ..model import CoggingModel
from ..profile_checks import spectrum_vs_profile
from ..profiles import load_profile
from .options import json_option, profile_option, quiet_option


@click.command(name="fit")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Model JSON to write (with --compare: the comparison JSON).")
@profile_option("Motor profile: slots, poles, Kt, inertia, rated current [default: the one recorded in an "
                "MCAP input; none for CSV/.npy].")
@click.option("--slots", type=click.IntRange(min=1), help="Stator slots (with --poles; overrides the profile) "
              "[default: the profile's; without either, orders are chosen from the data alone].")
@click.option("--poles", type=click.IntRange(min=2), help="Magnet poles (with --slots) [default: the profile's].")
@click.option("--max-order", type=click.IntRange(min=1), help="Highest harmonic order to consider [default: what "
              "the sampling resolves, >= 3x LCM(slots, poles)].")
@click.option("--angle-unit", type=click.Choice(ANGLE_UNITS), help="Unit of a CSV column named 'angle' [default: rad].")
@click.option("--cpr", type=click.IntRange(min=2), help="Encoder counts per revolution (angle_counts columns, .npy "
              "maps) [default: none].")
@click.option("--effort-unit", type=click.Choice(EFFORT_UNITS), help="Effort unit of CSV / .npy inputs [default: A].")
@click.option("--offset-correction", type=click.Choice(OFFSET_MODES), default="auto", show_default=True,
              help="Correct a forward/backward angle offset: auto = for sweeps, when significant.")
@click.option("--align", type=click.Choice(ALIGN_MODES), default="auto", show_default=True,
              help="Line several inputs up in angle before combining them (runs from different sessions: a "
                   "re-indexed encoder); off = take their frames as one.")
@click.option("--compare", is_flag=True, help="Fit two inputs separately (or load two model JSONs) and compare them.")
@json_option
@quiet_option
def command(inputs, output, profile, slots, poles, max_order, angle_unit, cpr, effort_unit,
            offset_correction, align, compare, as_json, quiet) -> None:
    """Fit a harmonic cogging model to recordings, CSV files or .npy maps.

    Several INPUTS are combined (e.g. a forward and a backward file). Friction is separated
    where both directions exist; harmonic orders are chosen from physics (slots/poles) and
    the data's own noise floor. Bad input exits 2 with a one-line error.

    \b
    Example:
      mavcal fit calibration/recording.mcap -o model.json
      mavcal fit map.npy --cpr 32768 --slots 12 --poles 14 -o model.json
    """
    profile = load_profile(profile) if profile else None
    options = dict(slots=slots, poles=poles, max_order=max_order, profile=profile, offset_correction=offset_correction,
                   align=align)
    units = dict(angle_unit=angle_unit, cpr=cpr, effort_unit=effort_unit)
    if compare:
        _compare(inputs, output, options, units, as_json, quiet)
        return
    if output is None:
        raise InputError("give -o MODEL.json (where to write the model)")
    waveforms = [read_input(path, **units) for path in inputs]
    model = analyze(waveforms, **options).model
    model.save(output)
    warnings = list(model.warnings)
    if profile is not None and slots is None:  # does the measured spectrum fit the profile's slots and poles?
        warnings += spectrum_vs_profile([h.order for h in model.harmonics], [h.amplitude for h in model.harmonics],
                                        profile)
    _report(model.to_json() if as_json else "\n".join(describe(model)), warnings, quiet and not as_json)
    if not quiet and not as_json:
        click.echo(f"wrote {output}")


def _compare(inputs, output, options, units, as_json, quiet) -> None:
    if len(inputs) != 2:
        raise InputError(f"--compare needs exactly two inputs (got {len(inputs)})")
    models, notes = [], []
    for path in inputs:
        if path.suffix.lower() == ".json":
            models.append(CoggingModel.load(path))
        else:
            model = analyze([read_input(path, **units)], **options).model
            notes += [f"{path.name}: {w}" for w in model.warnings]
            models.append(model)
    labels = [p.stem for p in inputs] if inputs[0].stem != inputs[1].stem else ["A", "B"]
    doc = compare_models(*models, *labels)
    if output is not None:
        atomic_write(output, json.dumps(doc, indent=2, allow_nan=False) + "\n")
    _report(json.dumps(doc, indent=2) if as_json else "\n".join(describe_comparison(doc)), notes,
            quiet and not as_json)


def _report(text: str, warnings: list[str], quiet: bool) -> None:
    for line in warnings:
        click.echo(f"warning: {line}", err=True)
    if not quiet:
        click.echo(text)
