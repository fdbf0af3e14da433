"""Read cogging data from files into :class:`~mavcal.waveform.Waveform` (the input of ``fit``).

Three sources: mavcal MCAP recordings (through :mod:`mavcal.recording`), CSV tables from
anywhere (the format is public and documented in ``docs/fit.md``), and numpy ``.npy`` maps
with one value per encoder position over a revolution (an ODrive anticogging map dump).
Every problem is an :class:`~mavcal.errors.InputError` that names the file; rows with
missing values are skipped and reported in ``waveform.metadata["notes"]``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from .angles import AngleFrame
from .errors import InputError
from .waveform import EFFORT_UNITS, MAX_ABS_EFFORT, Waveform

ANGLE_UNITS = ("rad", "deg", "rev", "counts")
MAX_REVOLUTIONS = 1000.0  # |angle| beyond this many turns is not a plausible measurement
MAX_SKIPPED_FRACTION = 0.5  # more rows with missing values than this and the file is rejected
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_NPY_MAGIC = b"\x93NUMPY"
_ANGLE_COLUMNS = {"angle_rad": "rad", "angle_deg": "deg", "angle_rev": "rev", "angle_counts": "counts", "angle": None}
_OPTIONAL = ("time_s", "velocity_rad_s", "temperature_c", "effort_std", "n_samples")
_MISSING_WORDS = ["", "nan", "NaN", "NAN", "na", "NA", "null", "NULL", "Null", "none", "None", "NONE"]
# |value| beyond these is no measurement (and would overflow the fit's sums): an error naming the row.
# Angles have their own, unit-dependent bound (MAX_REVOLUTIONS).
_BOUNDS = {"effort": MAX_ABS_EFFORT, "effort_std": MAX_ABS_EFFORT, "time_s": 1e11, "velocity_rad_s": 1e5,
           "temperature_c": 1e4, "n_samples": 1e12}


def read_input(path: str | Path, *, angle_unit: str | None = None, cpr: int | None = None,
               effort_unit: str | None = None) -> Waveform:
    """Read any supported file: MCAP recording, ``.npy`` map, or CSV (chosen by content, then
    by extension). The unit options apply to CSV and ``.npy`` inputs only."""
    path = Path(path)
    head = _head(path)
    if head.startswith(_MCAP_MAGIC) or path.suffix.lower() == ".mcap":
        return read_recording_waveform(path)  # a recording states its own units and frame
    if head.startswith(_NPY_MAGIC) or path.suffix.lower() == ".npy":
        if angle_unit:
            raise InputError(f"{path}: --angle-unit does not apply to a .npy map (one value per position)")
        return read_npy(path, cpr=cpr, effort_unit=effort_unit or "A")
    return read_csv(path, angle_unit=angle_unit, cpr=cpr, effort_unit=effort_unit or "A")


def _head(path: Path) -> bytes:
    try:
        with path.open("rb") as handle:
            return handle.read(16)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a data file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _sha256(raw: bytes) -> str:
    return hashlib.sha256(raw).hexdigest()


def _read_bytes(path: Path) -> bytes:
    _head(path)
    return path.read_bytes()


# --- MCAP ---------------------------------------------------------------------------------
def read_recording_waveform(path: str | Path) -> Waveform:
    """The waveform of a mavcal MCAP recording (hold points or sweep samples)."""
    path = Path(path)
    raw = _read_bytes(path)
    from .recording import read_recording  # the recording format lives with its writer

    try:
        rec = read_recording(path)
        waveform = rec.waveform()
    except InputError as exc:
        message = str(exc)
        raise InputError(message if str(path) in message or path.name in message else f"{path}: {message}") from None
    except Exception as exc:  # a damaged file can fail anywhere inside the MCAP library
        raise InputError(f"{path}: not a readable mavcal recording ({type(exc).__name__}: {exc})") from None
    # docs/recording.md: a value the device could not measure is null (NaN here); such points are skipped
    unmeasured = ~(np.isfinite(waveform.angle_rad) & np.isfinite(waveform.effort))
    keep, skipped = _drop_missing(path, unmeasured, "points" if waveform.kind == "hold" else "samples")
    waveform = waveform.subset(keep)
    notes = list(waveform.metadata.get("notes", [])) + skipped
    if not rec.complete:
        notes.append(f"{path.name}: recording is incomplete (collection was interrupted): fitting the "
                     f"{len(waveform)} points it has")
    waveform.source = str(path)
    waveform.metadata = {**waveform.metadata, "sha256": _sha256(raw), "notes": notes}
    if len(waveform) == 0:
        raise InputError(f"{path}: the recording holds no usable points")
    return waveform


# --- numpy maps ---------------------------------------------------------------------------
def read_npy(path: str | Path, *, cpr: int | None = None, effort_unit: str = "A") -> Waveform:
    """A map with one effort value per encoder position over one revolution (forward only).

    Entry ``i`` of ``n`` is at angle ``2*pi*i/n``; ``cpr`` (if given) must be a multiple of
    ``n`` (ODrive: 32768 cpr, 4096 entries, one every 8 counts) and sets the angle frame.
    """
    path = Path(path)
    _check_effort_unit(effort_unit)
    raw = _read_bytes(path)
    _check_npy_header(path, raw)
    try:
        values = np.load(io.BytesIO(raw), allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise InputError(f"{path}: holds Python objects, not a numeric array") from None
        raise InputError(f"{path}: not a readable .npy file ({exc})") from None
    except (OSError, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npy file ({exc})") from None
    if not isinstance(values, np.ndarray) or values.dtype.kind not in "iuf":
        raise InputError(f"{path}: expected a numeric array, got {getattr(values, 'dtype', type(values))}")
    if values.ndim != 1:
        raise InputError(f"{path}: expected one value per encoder position (a 1-D array), got shape {values.shape}")
    n = values.size
    if n < 2:
        raise InputError(f"{path}: only {n} value{'s' if n != 1 else ''}; a map needs one per encoder position")
    if cpr is not None and (cpr < n or cpr % n):
        raise InputError(f"{path}: --cpr {cpr} is not a multiple of the {n} map entries (entries that are not whole "
                         "counts apart, as ODrive 0.5's 3600 bins: leave --cpr out, they span one revolution evenly)")
    values = values.astype(float)
    extreme = np.flatnonzero(np.abs(values) > MAX_ABS_EFFORT)  # inf too; NaN is missing
    if extreme.size:
        value = values[extreme[0]]
        reason = "infinite" if np.isinf(value) else f"{value:g}, beyond +-{MAX_ABS_EFFORT:g}"
        raise InputError(f"{path}: entry {int(extreme[0])} is {reason}")
    angle = 2.0 * math.pi * np.arange(n) / n
    keep, notes = _drop_missing(path, np.isnan(values), "entries")
    return Waveform(angle_rad=angle[keep], direction=np.ones(int(keep.sum()), np.int8), effort=values[keep],
                    effort_unit=effort_unit, kind="map", source=str(path), frame=AngleFrame(cpr=cpr),
                    metadata={"sha256": _sha256(raw), "notes": notes, "method": "map"})


def _check_npy_header(path: Path, raw: bytes) -> None:
    """The header's shape and dtype must describe exactly the bytes that follow it: checked
    before numpy allocates what a (damaged or hostile) header claims."""
    handle = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(handle)
        read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                       (2, 0): np.lib.format.read_array_header_2_0}.get(version)
        if read_header is None:
            raise ValueError(f"format version {version[0]}.{version[1]} is not supported")
        shape, _fortran_order, dtype = read_header(handle)
    except (ValueError, SyntaxError, TypeError, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npy file ({str(exc).splitlines()[0]})") from None
    if dtype.hasobject:
        raise InputError(f"{path}: holds Python objects, not a numeric array")
    claimed = math.prod(shape) * dtype.itemsize
    present = len(raw) - handle.tell()
    if claimed != present:
        raise InputError(f"{path}: the .npy header claims shape {shape} of {dtype} ({claimed} bytes) but the "
                         f"file holds {present} bytes of data: truncated or corrupt")


# --- CSV ----------------------------------------------------------------------------------
def read_csv(path: str | Path, *, angle_unit: str | None = None, cpr: int | None = None,
             effort_unit: str = "A") -> Waveform:
    """A table with a header row: an angle column (``angle_rad``, ``angle_deg``, ``angle_rev``,
    ``angle_counts`` with ``cpr``, or ``angle`` in ``angle_unit``), ``direction`` (+1/-1) and
    ``effort``; optionally ``time_s``, ``velocity_rad_s``, ``temperature_c``, ``effort_std``,
    ``n_samples``. Comma, tab, semicolon or whitespace separated; ``#`` starts a comment."""
    path = Path(path)
    _check_effort_unit(effort_unit)
    if angle_unit is not None and angle_unit not in ANGLE_UNITS:
        raise InputError(f"angle unit must be one of {', '.join(ANGLE_UNITS)} (got {angle_unit!r})")
    raw = _read_bytes(path)
    header, sep = _header(path, raw)
    if all(_is_number(c) for c in header):
        raise InputError(f"{path}: no header row (the first line is numbers); name the columns, "
                         "e.g. angle_rad,direction,effort")
    angle_column, unit = _angle_column(path, header, angle_unit)
    for required in ("direction", "effort"):
        if required not in header:
            raise InputError(f"{path}: missing column {required!r} (found: {', '.join(header)})")
    used = [angle_column, "direction", "effort", *[c for c in _OPTIONAL if c in header]]
    try:  # pandas' C parser: numeric columns come back as float64 at once; the rest is checked below
        with warnings.catch_warnings():  # a row longer than the header is an error, not data silently cut
            warnings.simplefilter("error", pd.errors.ParserWarning)
            table = pd.read_csv(io.BytesIO(raw), sep=sep, comment="#", header=0, names=header,
                                encoding="utf-8-sig", skip_blank_lines=True, skipinitialspace=True,
                                keep_default_na=False, na_values=_MISSING_WORDS, index_col=False, engine="c")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text (CSV) file") from None
    except (pd.errors.ParserError, pd.errors.ParserWarning, ValueError) as exc:
        raise InputError(f"{path}: not a readable CSV table ({str(exc).strip().splitlines()[0]})") from None
    if table.empty:
        raise InputError(f"{path}: header only, no data rows")
    data = {c: _numbers(path, table[c], c) for c in used}
    missing = np.zeros(len(table), bool)
    for c, column in data.items():
        missing |= np.isnan(column)
        bound = _BOUNDS.get(c)
        outside = np.flatnonzero(np.isinf(column) if bound is None else (np.abs(column) > bound))
        if outside.size:
            value = column[outside[0]]
            reason = "is infinite" if np.isinf(value) else f"{value:g} is beyond +-{bound:g}"
            raise InputError(f"{path}: data row {int(outside[0]) + 1}: {c} {reason}")
    keep, notes = _drop_missing(path, missing, "rows")
    data = {c: v[keep] for c, v in data.items()}
    direction = data["direction"]
    bad = np.flatnonzero((direction != 1) & (direction != -1))
    if bad.size:
        raise InputError(f"{path}: data row {_row(keep, bad[0])}: direction must be +1 or -1, got {direction[bad[0]]:g}")
    angle = _to_rad(path, data[angle_column], unit, cpr, angle_column, keep)
    if "n_samples" in data and (data["n_samples"] < 1).any():
        raise InputError(f"{path}: data row {_row(keep, np.flatnonzero(data['n_samples'] < 1)[0])}: n_samples must be >= 1")
    return Waveform(
        angle_rad=angle, direction=direction.astype(np.int8), effort=data["effort"], effort_unit=effort_unit,
        kind="sweep" if "time_s" in data else "hold", source=str(path), frame=AngleFrame(cpr=cpr),
        time_s=data.get("time_s"), velocity_rad_s=data.get("velocity_rad_s"), effort_std=data.get("effort_std"),
        n_samples=data.get("n_samples"), temperature_c=data.get("temperature_c"),
        metadata={"sha256": _sha256(raw), "notes": notes, "method": "csv"},
    )


def _check_effort_unit(unit: str) -> None:
    if unit not in EFFORT_UNITS:
        raise InputError(f"effort unit must be one of {', '.join(EFFORT_UNITS)} (got {unit!r})")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _angle_column(path: Path, columns, angle_unit: str | None) -> tuple[str, str]:
    found = [c for c in _ANGLE_COLUMNS if c in columns]
    if not found:
        raise InputError(f"{path}: missing angle column: one of {', '.join(_ANGLE_COLUMNS)} "
                         f"(found: {', '.join(columns)})")
    if len(found) > 1:
        raise InputError(f"{path}: several angle columns ({', '.join(found)}): keep one")
    column = found[0]
    unit = _ANGLE_COLUMNS[column]
    if unit is None:
        return column, angle_unit or "rad"
    if angle_unit is not None and angle_unit != unit:
        raise InputError(f"{path}: column {column} is in {unit}, but --angle-unit says {angle_unit}")
    return column, unit


def _header(path: Path, raw: bytes) -> tuple[list[str], str]:
    """The column names (stripped, lower case) and the separator, from the first line that is
    neither blank nor a comment. Names are case-insensitive, so a repeated one is an error."""
    start = 0
    while start < len(raw):
        end = raw.find(b"\n", start)
        end = len(raw) if end < 0 else end
        line = raw[start:end]
        if line.strip() and not line.lstrip().startswith(b"#"):
            break
        start = end + 1
    else:
        raise InputError(f"{path}: empty file (no header, no data)")
    try:
        text = line.decode("utf-8-sig").strip()
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text (CSV) file") from None
    sep = next((s for s in (",", "\t", ";") if s in text), None)
    cells = next(csv.reader([text], delimiter=sep, skipinitialspace=True)) if sep else text.split()
    names = [c.strip().lower() for c in cells]
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise InputError(f"{path}: column {name!r} appears twice (column names are case-insensitive)")
        seen.add(name)
    return names, sep or r"\s+"


def _numbers(path: Path, column: pd.Series, name: str) -> np.ndarray:
    """Floats of a column: a numeric column as it is; in a text column empty cells and NaN are
    missing (nan) and anything else that is not a number is an error naming the row."""
    if column.dtype.kind in "fiu":
        return column.to_numpy(dtype=float)
    if column.dtype.kind == "b":
        raise InputError(f"{path}: data row 1: {name} {column.iloc[0]!r} is not a number")
    text = column.astype(object).where(column.notna(), "").astype(str).str.strip()
    values = pd.to_numeric(text, errors="coerce").to_numpy(dtype=float)
    missing_words = text.str.lower().isin(["", *{w.lower() for w in _MISSING_WORDS}])
    bad = np.flatnonzero(np.isnan(values) & ~missing_words.to_numpy())
    if bad.size:
        value = text.iloc[bad[0]]
        hint = " (+1 forward or -1 backward)" if name == "direction" else \
            " (a decimal comma? write 0.5, not 0,5)" if re.fullmatch(r"[-+]?\d*,\d+", value) else ""
        raise InputError(f"{path}: data row {bad[0] + 1}: {name} {value!r} is not a number{hint}")
    return values


def _drop_missing(path: Path, missing: np.ndarray, what: str) -> tuple[np.ndarray, list[str]]:
    """Keep-mask and a note for rows with missing values; too many of them is an error."""
    n_missing = int(missing.sum())
    if n_missing == 0:
        return ~missing, []
    first = ", ".join(str(i + 1) for i in np.flatnonzero(missing)[:5]) + (" ..." if n_missing > 5 else "")
    if n_missing > MAX_SKIPPED_FRACTION * missing.size:
        raise InputError(f"{path}: {n_missing} of {missing.size} {what} have missing or NaN values "
                         f"({first}): too many to skip")
    return ~missing, [f"{path.name}: skipped {n_missing} {what} with missing or NaN values ({first})"]


def _row(keep: np.ndarray, index: int) -> int:
    """1-based data row number in the file of the ``index``-th kept row."""
    return int(np.flatnonzero(keep)[index]) + 1


def _to_rad(path: Path, values: np.ndarray, unit: str, cpr: int | None, column: str, keep: np.ndarray) -> np.ndarray:
    if unit == "counts" and not cpr:
        raise InputError(f"{path}: {column} in encoder counts needs --cpr (counts per revolution)")
    per_rev = {"rad": 2 * math.pi, "deg": 360.0, "rev": 1.0, "counts": float(cpr or 1)}[unit]
    outside = np.flatnonzero(np.abs(values) > MAX_REVOLUTIONS * per_rev)
    if outside.size:
        i = outside[0]
        raise InputError(f"{path}: data row {_row(keep, i)}: {column} {values[i]:g} is outside any sensible range "
                         f"for {unit} (more than {MAX_REVOLUTIONS:g} revolutions)")
    return values * (2 * math.pi / per_rev)
