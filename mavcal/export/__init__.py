"""Table writers, one module per format; every file is written atomically.

``write_table(table, path, fmt)`` with ``fmt`` one of :data:`FORMATS`: ``c`` (header),
``json`` (what ``load_table`` reads), ``csv``, ``bin`` (bootloader image), ``moteus``
(``conf set`` lines), ``odrive`` (3600-float list). The vendor formats resample the table
at the vendor's own positions and units (see ``docs/tables.md`` for what each loses).

``c-series`` is not a table: :func:`write_series` writes the model's fewest orders that meet an
error budget as a C harmonic series (:mod:`mavcal.export.c_series`, ``docs/c-series.md``).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..fileio import atomic_write
from ..table import LookupTable
from . import binary, c_header, c_series, csv_table, json_table
from .c_header import DEFAULT_NAME
from .vendor_error import (
    VENDOR_FORMATS,
    VENDOR_UNITS,
    LossyExport,
    VendorMapError,
    vendor_map_error,
)

FORMATS = ("c", "json", "csv", "bin", "moteus", "odrive", "c-series")
SERIES_FORMATS = ("c-series",)  # written from the model, not from a table
_BY_SUFFIX = {".h": "c", ".json": "json", ".csv": "csv", ".bin": "bin"}


def format_for_path(path: str | Path) -> str:
    """The format a file name implies (``.h``, ``.json``, ``.csv``, ``.bin``)."""
    fmt = _BY_SUFFIX.get(Path(path).suffix.lower())
    if fmt is None:
        raise InputError(f"{path}: cannot tell the format from the file name; pass --format ({', '.join(FORMATS)})")
    return fmt


def render_table(table: LookupTable, fmt: str, name: str = DEFAULT_NAME) -> bytes:
    """The file contents of ``table`` in ``fmt`` (``name``: the C identifier prefix)."""
    if fmt == "c":
        return c_header.render(table, name)
    writers = {"json": json_table, "csv": csv_table, "bin": binary, **VENDOR_FORMATS}
    if fmt not in writers:
        raise InputError(f"unknown table format {fmt!r} (one of {', '.join(FORMATS)})")
    return writers[fmt].render(table)


def write_table(table: LookupTable, path: str | Path, fmt: str, name: str = DEFAULT_NAME,
                source: bool = False) -> Path:
    """Render, then write atomically: never a half-written table on disk. ``source`` (format c):
    also write the table's single definition beside the header, as ``<path stem>.c``, the header
    declaring it ``extern``."""
    if fmt in SERIES_FORMATS:
        raise InputError(f"{fmt} is written from the model (write_series), not from a table")
    if not source:
        return atomic_write(path, render_table(table, fmt, name))
    if fmt != "c":
        raise InputError(f"a .c source is for format c (or c-series), not {fmt}")
    path = Path(path)
    atomic_write(path.with_suffix(".c"), c_header.render_source(table, name, path.name))
    return atomic_write(path, c_header.render(table, name, split=True))


def write_series(series: c_series.HarmonicSeries, path: str | Path, name: str = DEFAULT_NAME,
                 source: bool = False) -> list[Path]:
    """The c-series header at ``path`` and, with ``source``, the ``.c`` of one definition beside it."""
    path = Path(path)
    written = [atomic_write(path, c_series.render(series, name))]
    if source:
        written.append(atomic_write(path.with_suffix(".c"), c_series.render_source(name, path.name)))
    return written


__all__ = ["DEFAULT_NAME", "FORMATS", "LossyExport", "SERIES_FORMATS", "VENDOR_FORMATS", "VENDOR_UNITS",
           "VendorMapError", "format_for_path", "render_table", "vendor_map_error", "write_series", "write_table"]
