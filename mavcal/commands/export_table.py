"""``mavcal export-table``: a cogging model -> a firmware lookup table file."""

from __future__ import annotations

import json
from dataclasses import asdict

import click

from ..errors import InputError
from ..export import (
    DEFAULT_NAME,
    FORMATS,
    SERIES_FORMATS,
    VENDOR_FORMATS,
    VENDOR_UNITS,
    LossyExport,
    format_for_path,
    vendor_map_error,
    write_series,
    write_table,
)
from ..export.c_header import check_name
from ..export.c_series import build_series, summary_lines
from ..export.trace import describe, table_trace
from ..model import CoggingModel
from ..table import DTYPES, UNITS, EffortConversion, build_smallest_table, build_table
from .options import POSITIVE, json_option, quiet_option


def _choice(value: str | None, choices, flag: str) -> str | None:
    """Validate here, not with click.Choice, so a bad value is one line and exit 2."""
    if value is not None and value not in choices:
        raise InputError(f"{flag} {value!r} is not one of {', '.join(choices)}")
    return value


def _size(text: str | None) -> int | str:
    if text is None or text == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise InputError(f"--size {text!r} is not a number or 'auto'") from None


def _fraction(text: str) -> float:
    """``1%`` or ``0.01``: a fraction of the cogging RMS, in (0, 1)."""
    try:
        value = float(text[:-1]) / 100.0 if text.endswith("%") else float(text)
    except ValueError:
        raise InputError(f"--max-interp-error {text!r} is not a fraction (0.01) or a percentage (1%)") from None
    if not 0.0 < value < 1.0:
        raise InputError(f"--max-interp-error {text!r} must be between 0 and 100%")
    return value


def _number(text: str | None, flag: str) -> float | None:
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{flag} {text!r} is not a number") from None


def _series(model_path, output, units, name, max_interp_error, c_source, size, dtype, scale, bus_voltage,
            phase_resistance, kt) -> None:
    """``--format c-series``: the harmonic series header (and .c)."""
    fixed = {"--size": size, "--dtype": None if dtype == "auto" else dtype, "--scale": scale}
    given = [flag for flag, value in fixed.items() if value is not None]
    if given:
        raise InputError(f"c-series is not a table: drop {', '.join(given)}")
    model = CoggingModel.load(model_path)
    motor = EffortConversion.of(model.kt_nm_per_a, kt, bus_voltage, phase_resistance)
    series = build_series(model, units=units, motor=motor, max_error=_fraction(max_interp_error))
    click.echo(f"model: {model_path} ({len(model.harmonics)} harmonics, cogging RMS {series.cogging_rms:.4g} {series.units})")
    for line in summary_lines(series):
        click.echo(line)
    for path in write_series(series, output, name, source=c_source):
        click.echo(f"wrote {path} (c-series)")


@click.command(name="export-table")
@click.argument("model_path", metavar="MODEL.json")
@click.option("-o", "--output", required=True, metavar="OUT", help="File to write (atomically).")
@click.option("--format", "fmt", metavar="|".join(FORMATS),
              help="Output format [default: from OUT's suffix: .h c, .json, .csv, .bin].")
@click.option("--size", metavar="N|auto", help="Entries, a power of two [default: auto, the smallest meeting "
              "--max-interp-error whose RMS error is within a third of the ripple the model predicts to leave].")
@click.option("--dtype", metavar="auto|" + "|".join(DTYPES), default="auto", show_default=True,
              help="Entry type; auto: with --size auto, the table of fewest bytes whose interpolation + "
                   "quantization error stays within 2 % of the cogging RMS and, RMS, within a third of the ripple "
                   "the model predicts to leave (as calibrate picks it); integers carry a scale.")
@click.option("--units", metavar="|".join(UNITS), help="Effort unit of the table [default: the model's].")
@click.option("--name", default=DEFAULT_NAME, show_default=True, help="C identifier prefix (formats c, c-series).")
@click.option("--c-source", is_flag=True, help="Formats c and c-series: also write OUT with .c, the single "
              "definition (the header declares it extern), so several files including the header share one copy "
              "in flash.")
@click.option("--max-interp-error", default="1%", show_default=True,
              help="Error budget: interpolation error target for --size auto, the most a moteus/ODrive map may "
                   "lose, c-series: the series' budget; fraction or % of the cogging RMS (max over angle).")
@click.option("--allow-lossy", is_flag=True, help="Write a moteus/ODrive map even when its own lookup error exceeds "
              "--max-interp-error [default: exit 5, nothing written].")
@click.option("--scale", metavar="LSB", help="LSB of an integer table [--units per LSB; default: the finest that "
              "holds the range].")
@click.option("--bus-voltage", type=POSITIVE, help="Bus voltage, for duty tables [V].")
@click.option("--phase-resistance", type=POSITIVE, help="Phase resistance, for duty tables [ohm].")
@click.option("--kt", type=POSITIVE, help="Torque constant, for Nm tables of an A model or A tables of an Nm model "
              "that records none (fitted without a profile's kt) [Nm/A].")
@quiet_option
@json_option
def command(model_path, output, fmt, size, dtype, units, name, c_source, max_interp_error, allow_lossy, scale,
            bus_voltage, phase_resistance, kt, quiet, as_json):
    """Export a firmware lookup table from a cogging model.

    values[i] is the feedforward effort firmware ADDS at measured mechanical angle
    2*pi*i/size (model's encoder frame), interpolated linearly, wrapping at one revolution.
    Prints the chosen size and the error budget. Formats: c, json, csv, bin, moteus, odrive
    (vendor maps: their own lookup's error against the model is the budget; exit 5 over it);
    c-series writes the model's fewest orders within the budget as C code instead of a table.

    \b
    Example:
      mavcal export-table calibration/model.json -o cogging.h --c-source
      mavcal export-table calibration/model.json -o moteus.cfg --format moteus --allow-lossy
    """
    fmt = _choice(fmt, FORMATS, "--format") or format_for_path(output)
    _choice(dtype, ("auto", *DTYPES), "--dtype")
    _choice(units, UNITS, "--units")
    if fmt in ("c", *SERIES_FORMATS):
        check_name(name)
    if fmt in SERIES_FORMATS:
        _series(model_path, output, units, name, max_interp_error, c_source, size, dtype, scale,
                bus_voltage, phase_resistance, kt)
        return
    if c_source and fmt != "c":
        raise InputError(f"--c-source goes with --format c or c-series, not {fmt}")
    if fmt in VENDOR_FORMATS:
        fixed = {"--size": size, "--dtype": None if dtype == "auto" else dtype, "--scale": scale}
        given = [flag for flag, value in fixed.items() if value is not None]
        if given:
            raise InputError(f"{fmt} tables have a fixed layout: drop {', '.join(given)}")
        if units not in (None, VENDOR_UNITS[fmt]):
            raise InputError(f"{fmt} tables are in {VENDOR_UNITS[fmt]}: drop --units {units}")
        dtype = "float32"  # the vendor map is resampled from it: no quantization before that
    if scale is not None and dtype in ("auto", "float32"):
        raise InputError("--scale goes with an integer --dtype (int16, int8)")
    model = CoggingModel.load(model_path)
    options = dict(size=_size(size), units=units, max_interp_error=_fraction(max_interp_error),
                   bus_voltage_v=bus_voltage, phase_resistance_ohm=phase_resistance, kt_nm_per_a=kt)
    table = build_smallest_table(model, **options) if dtype == "auto" else \
        build_table(model, dtype=dtype, scale=_number(scale, "--scale"), **options)
    b = table.budget
    lines = [f"model: {model_path} ({len(model.harmonics)} harmonics, cogging RMS {b.cogging_rms:.4g} {table.units})",
             f"trace: {describe(table_trace(table))}"]
    if size in (None, "auto"):
        allowance = "" if b.allowance is None else f" and RMS <= {b.allowance:.3g} {table.units}"
        lines.append(f"size: auto -> {table.size}, the smallest power of two with interpolation error "
                     f"<= {100.0 * table.provenance['max_interp_error_fraction']:g}% of cogging RMS{allowance}"
                     + (f" ({table.dtype}: the fewest bytes within the allowance)" if dtype == "auto" else ""))
    vendor = vendor_map_error(model, table, fmt) if fmt in VENDOR_FORMATS else None
    if vendor is None:
        lines.append(f"table: {table.size} x {table.dtype} ({table.size * table.storage.itemsize} bytes), units "
                     f"{table.units}, scale {table.scale:.6g} {table.units}/LSB, crc32 0x{table.crc32:08x}")
        lines += b.summary_lines(table.units)
        if b.interpolation_max > b.target:
            lines.append(f"note: at {table.size} entries interpolation misses the target ({b.target:.3g} {table.units}); "
                         "--size auto picks the smallest size that meets it")
        elif b.total_max > b.target:
            lines.append(f"note: total error exceeds the interpolation target ({b.target:.3g} {table.units}): "
                         f"{table.dtype} quantization adds {b.quantization_max:.3g}; a wider dtype avoids it")
        if b.allowance is not None and b.total_rms > b.allowance:
            lines.append(f"note: the table adds {b.total_rms:.3g} {table.units} RMS to the {b.model_remaining_rms:.3g} "
                         f"the model predicts to leave, more than its allowance ({b.allowance:.3g}): "
                         "--size auto --dtype auto keep within it")
    else:
        lines.append(vendor.describe())
    if vendor is not None and not vendor.within_budget and not allow_lossy:
        _print(lines, quiet, as_json, table, output, fmt, vendor, written=False)
        raise LossyExport(f"{fmt} map over the error budget: nothing written (--allow-lossy writes it anyway; "
                          "docs/tables.md says what each device loses)")
    written = [write_table(table, output, fmt, name, source=c_source)]
    if c_source:
        written.append(written[0].with_suffix(".c"))
    _print(lines + [f"wrote {' and '.join(str(p) for p in written)} ({fmt})"], quiet, as_json, table, output, fmt,
           vendor, written=True, paths=written)


def _print(lines, quiet, as_json, table, output, fmt, vendor, written: bool, paths=()) -> None:
    if as_json:
        doc = {"output": str(output), "format": fmt, "written": written, "files": [str(p) for p in paths],
               "size": table.size, "dtype": table.dtype, "units": table.units, "scale": table.scale,
               "crc32": f"0x{table.crc32:08x}", "trace": table_trace(table),
               "error_budget": asdict(table.budget),
               "vendor_map": None if vendor is None else vendor.as_dict()}
        click.echo(json.dumps(doc, indent=2, default=float))
    elif not quiet:
        click.echo("\n".join(lines))
