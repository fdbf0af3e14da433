"""``mavcal export-table``: a cogging model -> a firmware lookup table file."""

from __future__ import annotations

import click
import numpy as np

from ..errors import InputError
from ..export import DEFAULT_NAME, FORMATS, SERIES_FORMATS, VENDOR_FORMATS, format_for_path, write_series, write_table
from ..export.c_header import check_name
from ..export.c_series import build_series, summary_lines
from ..model import CoggingModel
from ..table import DTYPES, UNITS, EffortConversion, LookupTable, build_table, model_effort
from ..units import parse_quantity

_VENDOR_UNITS = {"moteus": "A", "odrive": "Nm"}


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


def _quantity(text: str | None, unit: str, flag: str) -> float | None:
    if text is None:
        return None
    try:
        value = parse_quantity(text, unit)
    except ValueError as exc:
        raise InputError(f"{flag}: {exc}") from None
    if value <= 0.0:
        raise InputError(f"{flag} must be positive")
    return value


def _vendor_error(model: CoggingModel, table: LookupTable, fmt: str) -> tuple[float, str]:
    """Max error [vendor units] of the vendor firmware's lookup of its map against the model."""
    units = _VENDOR_UNITS[fmt]
    vendor = VENDOR_FORMATS[fmt].sample(table)
    angle = 2.0 * np.pi * np.arange(table.budget.grid_points) / table.budget.grid_points
    exact = model_effort(model, units, table.motor)(angle)
    return float(np.max(np.abs(vendor.evaluate(angle) - exact))), units


def _series(model_path, output, units, name, max_interp_error, c_source, size, dtype, scale, bus_voltage,
            phase_resistance) -> None:
    """``--format c-series``: the harmonic series header (and .c)."""
    given = [flag for flag, value in {"--size": size, "--dtype": dtype, "--scale": scale}.items() if value is not None]
    if given:
        raise InputError(f"c-series is not a table: drop {', '.join(given)}")
    model = CoggingModel.load(model_path)
    motor = EffortConversion(model.kt_nm_per_a, _quantity(bus_voltage, "V", "--bus-voltage"),
                             _quantity(phase_resistance, "ohm", "--phase-resistance"))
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
              help="Output format; by default from OUT's suffix (.h, .json, .csv, .bin).")
@click.option("--size", metavar="N|auto", help="Entries, a power of two; auto (default): the smallest meeting "
              "--max-interp-error.")
@click.option("--dtype", metavar="|".join(DTYPES), help="Entry type (default float32); integers carry a scale.")
@click.option("--units", metavar="|".join(UNITS), help="Effort unit of the table (default: the model's).")
@click.option("--name", default=DEFAULT_NAME, show_default=True, help="C identifier prefix (formats c, c-series).")
@click.option("--max-interp-error", default="1%", show_default=True,
              help="Interpolation error target for --size auto: fraction or % of cogging RMS (max over angle); "
                   "c-series: the series' error budget.")
@click.option("--c-source", is_flag=True, help="c-series: also write OUT with .c, the single definition.")
@click.option("--scale", metavar="LSB", help="LSB of an integer table in --units (default: finest that holds the range).")
@click.option("--bus-voltage", metavar="'12 V'", help="Bus voltage, for duty tables.")
@click.option("--phase-resistance", metavar="'10 ohm'", help="Phase resistance, for duty tables.")
def command(model_path, output, fmt, size, dtype, units, name, max_interp_error, c_source, scale, bus_voltage,
            phase_resistance):
    """Export a firmware lookup table from a cogging model.

    values[i] is the feedforward effort firmware ADDS at measured mechanical angle
    2*pi*i/size (model's encoder frame), interpolated linearly, wrapping at one revolution.
    Prints the chosen size and the error budget. Formats: c, json, csv, bin, moteus, odrive;
    c-series writes the model's fewest orders within the budget as C code instead of a table.
    """
    fmt = _choice(fmt, FORMATS, "--format") or format_for_path(output)
    _choice(dtype, DTYPES, "--dtype")
    _choice(units, UNITS, "--units")
    if fmt in ("c", *SERIES_FORMATS):
        check_name(name)
    if fmt in SERIES_FORMATS:
        _series(model_path, output, units, name, max_interp_error, c_source, size, dtype, scale,
                bus_voltage, phase_resistance)
        return
    if c_source:
        raise InputError("--c-source is for --format c-series")
    if fmt in VENDOR_FORMATS:
        fixed = {"--size": size, "--dtype": dtype, "--scale": scale}
        given = [flag for flag, value in fixed.items() if value is not None]
        if given:
            raise InputError(f"{fmt} tables have a fixed layout: drop {', '.join(given)}")
        if units not in (None, _VENDOR_UNITS[fmt]):
            raise InputError(f"{fmt} tables are in {_VENDOR_UNITS[fmt]}: drop --units {units}")
    model = CoggingModel.load(model_path)
    table = build_table(
        model,
        size=_size(size),
        dtype=dtype or "float32",
        units=units,
        max_interp_error=_fraction(max_interp_error),
        scale=_number(scale, "--scale"),
        bus_voltage_v=_quantity(bus_voltage, "V", "--bus-voltage"),
        phase_resistance_ohm=_quantity(phase_resistance, "ohm", "--phase-resistance"),
    )
    b = table.budget
    click.echo(f"model: {model_path} ({len(model.harmonics)} harmonics, cogging RMS {b.cogging_rms:.4g} {table.units})")
    if size in (None, "auto"):
        click.echo(f"size: auto -> {table.size}, the smallest power of two with interpolation error "
                   f"<= {100.0 * table.provenance['max_interp_error_fraction']:g}% of cogging RMS")
    role = f"table (resampled into the {fmt} map)" if fmt in VENDOR_FORMATS else "table"
    click.echo(f"{role}: {table.size} x {table.dtype} ({table.size * table.storage.itemsize} bytes), units {table.units}, "
               f"scale {table.scale:.6g} {table.units}/LSB, crc32 0x{table.crc32:08x}")
    for line in b.summary_lines(table.units):
        click.echo(line)
    if b.interpolation_max > b.target:
        click.echo(f"note: at {table.size} entries interpolation misses the target ({b.target:.3g} {table.units}); "
                   "--size auto picks the smallest size that meets it")
    elif b.total_max > b.target:
        click.echo(f"note: total error exceeds the interpolation target ({b.target:.3g} {table.units}): "
                   f"{table.dtype} quantization adds {b.quantization_max:.3g}; a wider dtype avoids it")
    if fmt in VENDOR_FORMATS:
        error, vendor_units = _vendor_error(model, table, fmt)
        rms = b.cogging_rms * table.motor.factor(table.units, vendor_units)
        click.echo(f"{fmt} map: error of the {fmt} firmware's lookup vs model: max {error:.4g} {vendor_units} "
                   f"({100.0 * error / rms:.3f} % of cogging RMS)")
    write_table(table, output, fmt, name)
    click.echo(f"wrote {output} ({fmt})")
