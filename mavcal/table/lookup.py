"""The lookup table as a value: storage types, unit conversion, error budget, the
:class:`LookupTable` with its evaluation and serialisation, and loading (semantics: :mod:`mavcal.table`)."""

from __future__ import annotations

import math
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..angles import AngleFrame
from ..device.values import CompensationTable
from ..errors import InputError
from ..fileio import check_document, read_json

SCHEMA = "mavcal.cogging-table"
VERSION = 1
SEMANTICS = (
    "values[i] = stored[i] * scale is the feedforward effort [units] added to the controller output "
    "at measured mechanical angle 2*pi*i/size rad in angle_frame; linear interpolation, wrapping at one revolution"
)
UNITS = ("A", "Nm", "duty")
MIN_SIZE = 2
MAX_SIZE = 65536  # 256 kB as float32: larger than any motor-driver table needs
DEFAULT_MAX_INTERP_ERROR = 0.01  # of cogging RMS
# A table adds its own error to the ripple the model leaves. The auto choices keep the table's RMS
# error against the model within this share of the model's predicted remaining ripple, so that
# compensating with the table leaves at most sqrt(1 + 1/9) = 1.054x what the model would ...
ADDED_RIPPLE_SHARE = 1.0 / 3.0
# ... but never ask less than this share of the cogging RMS: a model that predicts almost nothing
# left (noise-free data) would otherwise want the largest table for no measurable gain
MIN_ADDED_RIPPLE = 3e-4
MIN_GRID_POINTS = 65536  # dense grid per revolution the errors are measured on
FLOAT32_EPS = 2.0**-24  # unit roundoff of float32
FLOAT32_MAX = float(np.finfo(np.float32).max)


def _is_real(value: Any) -> bool:
    """A JSON number (not a bool, not a string); NaN and inf included, checked separately."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class StorageType:
    """How the table entries are stored: numpy dtype (little-endian), C type, binary code."""

    name: str
    numpy: str
    c_type: str
    code: int
    int_max: int | None  # symmetric integer range +-int_max; None for floating point

    @property
    def itemsize(self) -> int:
        return np.dtype(self.numpy).itemsize


DTYPES = {
    "float32": StorageType("float32", "<f4", "float", 1, None),
    "int16": StorageType("int16", "<i2", "int16_t", 2, 32767),
    "int8": StorageType("int8", "i1", "int8_t", 3, 127),
}


@dataclass(frozen=True)
class EffortConversion:
    """What converting between effort units needs.

    A <-> Nm: ``Nm = A * kt``. duty is the fraction of bus voltage a voltage-mode driver
    applies; at low speed the winding is resistive, so ``duty = A * R / V_bus`` (back-EMF and
    inductance neglected: a duty table is a standstill/low-speed table).
    """

    kt_nm_per_a: float | None = None
    bus_voltage_v: float | None = None
    phase_resistance_ohm: float | None = None

    @classmethod
    def of(cls, recorded_kt: float | None, kt_nm_per_a: float | None = None, bus_voltage_v: float | None = None,
           phase_resistance_ohm: float | None = None) -> EffortConversion:
        """The conversion for a model that records ``recorded_kt`` [Nm/A] (None: its profile gave none),
        with ``kt_nm_per_a`` given where it records none; one that differs from the recorded kt is refused."""
        if kt_nm_per_a is not None and recorded_kt and not math.isclose(kt_nm_per_a, recorded_kt, rel_tol=1e-9):
            raise InputError(f"--kt {kt_nm_per_a:g} Nm/A differs from the model's kt, {recorded_kt:g} Nm/A (its "
                             "profile's)")
        return cls(recorded_kt or kt_nm_per_a, bus_voltage_v, phase_resistance_ohm)

    def amps_per(self, unit: str) -> float:
        """Current [A] that one ``unit`` of effort stands for."""
        if unit == "A":
            return 1.0
        if unit == "Nm":
            if not self.kt_nm_per_a:
                raise InputError("converting between A and Nm needs the torque constant kt, which the model does not "
                                 "record: give --kt [Nm/A], or fit with a --profile that has the motor's kt")
            return 1.0 / self.kt_nm_per_a
        if unit == "duty":
            if not (self.bus_voltage_v and self.phase_resistance_ohm):
                raise InputError("converting to or from duty needs the bus voltage and the phase resistance: "
                                 "pass --bus-voltage and --phase-resistance")
            return self.bus_voltage_v / self.phase_resistance_ohm
        raise InputError(f"unknown effort unit {unit!r} (one of {', '.join(UNITS)})")

    def factor(self, from_unit: str, to_unit: str) -> float:
        """Multiply an effort in ``from_unit`` by this to get it in ``to_unit``."""
        if from_unit == to_unit:
            return 1.0
        return self.amps_per(from_unit) / self.amps_per(to_unit)


def ripple_allowance(model_remaining_rms: float | None, cogging_rms: float) -> float | None:
    """The RMS error the auto size and dtype allow a table [units]: ADDED_RIPPLE_SHARE of the
    model's predicted remaining ripple, at least MIN_ADDED_RIPPLE of the cogging RMS; None when
    the model predicts none."""
    if model_remaining_rms is None:
        return None
    return max(ADDED_RIPPLE_SHARE * model_remaining_rms, MIN_ADDED_RIPPLE * cogging_rms)


def remaining_with(model_remaining_rms: float | None, added_rms: float) -> float | None:
    """The ripple predicted to remain when compensating through a table or map that adds
    ``added_rms`` to the model's own: the two, independent, in quadrature (None: no prediction)."""
    return None if model_remaining_rms is None else math.hypot(model_remaining_rms, added_rms)


@dataclass(frozen=True)
class ErrorBudget:
    """Errors of the table against the cogging model, in the table's units.

    ``interpolation_*``: linear interpolation between exact samples (the size's cost).
    ``quantization_max``: storage rounding at the entries (the dtype's cost).
    ``float_evaluation_max``: bound on the float32 arithmetic of the generated C float path
    (angles within one revolution either side of zero). ``count_rounding_max``: the C integer
    count path rounds its result to the nearest LSB. ``total_*``: measured ``|table - model|``.
    All maxima and RMS are over ``grid_points`` evenly spaced angles per revolution.
    ``model_remaining_rms``: the ripple the model itself predicts to leave (RMS; None if it
    predicts none), against which :attr:`allowance` measures what the table adds.
    """

    cogging_rms: float
    target: float  # interpolation target: max_interp_error * cogging_rms
    interpolation_max: float
    interpolation_rms: float
    quantization_max: float
    float_evaluation_max: float
    count_rounding_max: float
    total_max: float
    total_rms: float
    grid_points: int
    model_remaining_rms: float | None = None

    @property
    def allowance(self) -> float | None:
        return ripple_allowance(self.model_remaining_rms, self.cogging_rms)

    @property
    def remaining_with_table_rms(self) -> float | None:
        return remaining_with(self.model_remaining_rms, self.total_rms)

    @property
    def c_float_tolerance(self) -> float:
        """Stated bound between the C float path and :meth:`LookupTable.evaluate`."""
        return self.float_evaluation_max

    @property
    def c_counts_tolerance(self) -> float:
        """Stated bound between the C count path and :meth:`LookupTable.evaluate`."""
        return self.float_evaluation_max + self.count_rounding_max

    def summary_lines(self, units: str) -> list[str]:
        """A small table for people: each error, absolute and as % of cogging RMS."""
        rms = self.cogging_rms or float("nan")

        def row(name: str, value: float) -> str:
            return f"  {name:<28} {value:11.4g} {units:<4} {100.0 * value / rms:8.3f} %"

        lines = [
            f"error budget vs model (max over {self.grid_points} angles; cogging RMS {self.cogging_rms:.4g} {units})",
            row("interpolation", self.interpolation_max),
            row("interpolation target", self.target),
            row("quantization (storage)", self.quantization_max),
            row("float32 evaluation (bound)", self.float_evaluation_max),
            row("integer path rounding", self.count_rounding_max),
            row("total, measured", self.total_max),
            row("total RMS, measured", self.total_rms),
        ]
        if self.model_remaining_rms is not None:
            lines += [row("total RMS allowance", self.allowance),
                      row("model leaves (predicted RMS)", self.model_remaining_rms),
                      row("with this table (RMS)", self.remaining_with_table_rms)]
        return lines


@dataclass(frozen=True)
class LookupTable:
    """A cogging feedforward table as firmware stores it (see the module docstring)."""

    stored: np.ndarray = field(repr=False)  # entries in ``dtype``: integers for int dtypes
    dtype: str
    scale: float  # units per LSB: values = stored * scale (1.0 for float32)
    units: str
    frame: AngleFrame
    motor: EffortConversion
    budget: ErrorBudget
    quality: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def storage(self) -> StorageType:
        return DTYPES[self.dtype]

    @property
    def size(self) -> int:
        return int(self.stored.size)

    @property
    def values(self) -> np.ndarray:
        """Physical entries [units], float64."""
        return self.stored.astype(np.float64) * self.scale

    @property
    def payload(self) -> bytes:
        """The entries as little-endian bytes of ``dtype``: what the CRC covers."""
        return self.stored.astype(self.storage.numpy).tobytes()

    @property
    def crc32(self) -> int:
        """CRC-32 (IEEE 802.3, as zlib) of :attr:`payload`."""
        return zlib.crc32(self.payload)

    def to_compensation_table(self, effort_unit: str) -> CompensationTable:
        """The physical table in ``effort_unit`` (the device's), for ``Device.upload_table``."""
        return CompensationTable(self.values * self.motor.factor(self.units, effort_unit), units=effort_unit)

    def evaluate(self, angle_rad: np.ndarray | float) -> np.ndarray:
        """Feedforward effort [units] at ``angle_rad``: the one interpolation firmware and simulator use."""
        return self.to_compensation_table(self.units).evaluate(angle_rad)

    @property
    def cpr(self) -> int:
        """Encoder counts per revolution of the table's frame (the raw-count lookup needs it)."""
        if not self.frame.cpr:
            raise InputError("the table's angle frame has no cpr: the raw-count lookup needs it")
        return int(self.frame.cpr)

    def count_index(self) -> tuple[int, int]:
        """``(multiplier, divisor)``: ``index = counts * multiplier / divisor`` in lowest terms."""
        g = math.gcd(self.size, self.cpr)
        return self.size // g, self.cpr // g

    def frame_counts(self, raw_counts: np.ndarray | int) -> np.ndarray:
        """Raw encoder counts -> counts in the table's frame, in ``[0, cpr)`` (zero and direction applied)."""
        cpr = self.cpr
        c = np.mod(np.asarray(raw_counts, dtype=np.int64) - self.frame.zero_counts, cpr)
        return np.mod(-c, cpr) if self.frame.direction < 0 else c

    def lookup_counts(self, raw_counts: np.ndarray | int) -> np.ndarray:
        """What the generated C ``*_lookup_counts`` returns for ``raw_counts``.

        Integer tables: the interpolated entry in LSB (int64), rounded half away from zero,
        integer arithmetic only (multiply by ``scale`` for the physical value). float32 tables:
        the physical value, with integer index and fraction.
        """
        mul, div = self.count_index()
        pos = self.frame_counts(raw_counts) * mul
        i0, rem = pos // div, pos % div
        i1 = (i0 + 1) % self.size
        if self.storage.int_max is None:
            v = self.stored.astype(np.float64)
            return v[i0] + (rem / div) * (v[i1] - v[i0])
        v = self.stored.astype(np.int64)
        n = (v[i1] - v[i0]) * rem
        q = (np.abs(n) + div // 2) // div
        return v[i0] + np.where(n >= 0, q, -q)

    def as_dict(self) -> dict[str, Any]:
        """The JSON export form (``docs/tables.md``)."""
        if self.storage.int_max is None:
            values: list = [float(str(v)) for v in self.stored.astype(np.float32)]  # shortest float32 text
        else:
            values = [int(v) for v in self.stored]
        return {
            "schema": SCHEMA,
            "version": VERSION,
            "semantics": SEMANTICS,
            "size": self.size,
            "dtype": self.dtype,
            "scale": self.scale,
            "units": self.units,
            "angle_frame": self.frame.as_dict(),
            "motor": asdict(self.motor),
            "error_budget": asdict(self.budget),
            "quality": self.quality,
            "provenance": self.provenance,
            "crc32": self.crc32,
            "values": values,
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "table") -> LookupTable:
        check_document(data, SCHEMA, VERSION, source, "table")
        try:
            dtype = str(data["dtype"])
            if dtype not in DTYPES:
                raise ValueError(f"dtype {dtype!r} is not one of {', '.join(DTYPES)}")
            units = str(data["units"])
            if units not in UNITS:
                raise ValueError(f"units {units!r} is not one of {', '.join(UNITS)}")
            storage = DTYPES[dtype]
            values = data["values"]
            if not isinstance(values, list) or not all(_is_real(v) for v in values):
                raise ValueError("values must be a list of numbers")
            raw = np.asarray(values, dtype=np.float64)
            check_size(raw.size)
            if raw.size != data["size"]:
                raise ValueError(f"size {data['size']} but {raw.size} values")
            bad = np.flatnonzero(~np.isfinite(raw) | (np.abs(raw) > (storage.int_max or FLOAT32_MAX)))
            if bad.size:
                raise ValueError(f"values[{bad[0]}] is {float(raw[bad[0]])!r}: not a finite {dtype} value")
            if storage.int_max is not None and np.any(raw != np.rint(raw)):
                raise ValueError(f"values are not {dtype} integers within +-{storage.int_max}")
            scale = data["scale"]
            if not (_is_real(scale) and 0.0 < scale and (storage.int_max or 1) * scale <= FLOAT32_MAX):
                raise ValueError(f"scale must be a positive number within float32 range, got {scale!r}")
            scale = float(scale)
            motor = EffortConversion(**(data.get("motor") or {}))
            for name, value in asdict(motor).items():
                if value is not None and not (_is_real(value) and math.isfinite(value) and value > 0):
                    raise ValueError(f"motor.{name} must be a positive number or null, got {value!r}")
            table = cls(
                stored=raw.astype(storage.numpy),
                dtype=dtype,
                scale=scale,
                units=units,
                frame=AngleFrame.from_dict(data.get("angle_frame") or {}),
                motor=motor,
                budget=ErrorBudget(**data["error_budget"]),
                quality=dict(data.get("quality") or {}),
                provenance=dict(data.get("provenance") or {}),
            )
            crc = int(data["crc32"])
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"{source}: malformed table ({f'missing field {exc}' if isinstance(exc, KeyError) else exc})") from None
        if crc != table.crc32:
            raise InputError(f"{source}: crc32 mismatch (file says 0x{crc:08x}, values give 0x{table.crc32:08x}): corrupt or edited table")
        return table


def load_table(path: str | Path) -> LookupTable:
    """Read a table written with ``--format json``; checks schema, version, ranges and crc32."""
    path = Path(path)
    data = read_json(path, "JSON table")
    return LookupTable.from_dict(data, source=str(path))


def check_size(size: int) -> int:
    """A table size must be a power of two in [MIN_SIZE, MAX_SIZE] (cheap wrapping in firmware)."""
    if size < MIN_SIZE or size & (size - 1):
        raise InputError(f"table size {size} is not a power of two >= {MIN_SIZE}")
    if size > MAX_SIZE:
        raise InputError(f"table size {size} is too large (at most {MAX_SIZE} entries)")
    return size


