"""Building a :class:`~mavcal.table.lookup.LookupTable` from a cogging model: size, quantization
and the error budget each choice costs."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import __version__
from ..device.values import CompensationTable
from ..errors import InputError
from ..model import CoggingModel
from .lookup import (
    DEFAULT_MAX_INTERP_ERROR,
    DTYPES,
    FLOAT32_EPS,
    MAX_SIZE,
    MIN_GRID_POINTS,
    MIN_SIZE,
    UNITS,
    EffortConversion,
    ErrorBudget,
    LookupTable,
    check_size,
    ripple_allowance,
)


def model_effort(model: CoggingModel, units: str, motor: EffortConversion) -> Callable[[np.ndarray], np.ndarray]:
    """The model's cogging feedforward [units] as a function of angle [rad]."""
    factor = motor.factor(model.effort_unit, units)
    return lambda angle_rad: model.evaluate(angle_rad) * factor


class _Grid:
    """The model evaluated on dense grids of angles, each computed once, and the entries of each
    table size."""

    def __init__(self, effort: Callable[[np.ndarray], np.ndarray]):
        self.effort = effort
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._entries: dict[int, np.ndarray] = {}

    def for_size(self, size: int) -> tuple[np.ndarray, np.ndarray, int]:
        """(angles, model effort, points per table interval) with >= 8 points per interval."""
        points = max(8 * size, MIN_GRID_POINTS)
        if points not in self._cache:
            angle = 2.0 * np.pi * np.arange(points) / points
            self._cache[points] = (angle, self.effort(angle))
        angle, effort = self._cache[points]
        return angle, effort, points // size

    def entries(self, size: int) -> np.ndarray:
        """The ``size`` entries whose linear interpolation is closest to the model [units]."""
        if size not in self._entries:
            _, exact, step = self.for_size(size)
            self._entries[size] = least_squares_entries(exact, step)
        return self._entries[size]


def least_squares_entries(exact: np.ndarray, step: int) -> np.ndarray:
    """Periodic table entries whose linear interpolation is closest to ``exact`` (a curve at
    ``step`` evenly spaced points per table interval, starting on an entry) in least squares.

    Samples of the curve are not: interpolating between them cuts every arc short by about
    (h/2)^2/2 of its curvature, the same sign all round a lobe, which adds coherently to the
    model's own shrinkage (arm5208: table vs truth 0.184 % against the model's 0.160 %). The
    least-squares entries cut the interpolation error's RMS about 2.4x at a given size (0.038 -> 0.016 %
    of the cogging RMS there). The normal equations of the hat functions are circulant, so an FFT
    solves them exactly, aliased orders included."""
    size = exact.size // step
    t = np.arange(step) / step  # where each point lies between entry i (weight 1 - t) and i + 1 (t)
    curve = exact.reshape(size, step)
    rhs = curve @ (1.0 - t) + np.roll(curve @ t, 1)
    diagonal = float(np.sum((1.0 - t) ** 2) + np.sum(t**2))
    neighbour = float(np.sum((1.0 - t) * t))
    eigen = diagonal + 2.0 * neighbour * np.cos(2.0 * np.pi * np.arange(size // 2 + 1) / size)
    return np.fft.irfft(np.fft.rfft(rhs) / eigen, size)


def _interpolation_error(grid: _Grid, size: int) -> tuple[float, float]:
    """(max, rms) of linear interpolation between the table's exact entries, against the model."""
    angle, exact, _ = grid.for_size(size)
    err = CompensationTable(grid.entries(size)).evaluate(angle) - exact
    return float(np.max(np.abs(err))), float(np.sqrt(np.mean(err**2)))


def choose_size(grid: _Grid, target: float, allowance: float | None = None, largest: int = MAX_SIZE) -> int:
    """The smallest power of two up to ``largest`` whose interpolation error stays within
    ``target`` (max) and ``allowance`` (RMS); ``largest`` if the target is met there but the
    allowance is not met up to it (a device that holds no more)."""
    size = MIN_SIZE
    while size <= largest:
        worst, rms = _interpolation_error(grid, size)
        if worst <= target and (allowance is None or rms <= allowance):
            return size
        size *= 2
    worst = _interpolation_error(grid, largest)[0]
    if worst <= target:
        return largest
    raise InputError(f"no table size up to {largest} meets the interpolation target {target:.3g} "
                     f"(at {largest}: {worst:.3g}); raise --max-interp-error")


def _float32_scale(scale: float) -> float:
    """The scale as firmware holds it (float32), never smaller than asked (so the range fits)."""
    s = np.float32(scale)
    if float(s) < scale:
        s = np.nextafter(s, np.float32(np.inf))
    return float(s)


def quantize(values: np.ndarray, dtype: str, scale: float | None = None) -> tuple[np.ndarray, float]:
    """``values`` [units] -> (stored entries, scale [units/LSB]).

    float32: stored as is, scale 1. Integers: symmetric range ``+-int_max``; ``scale=None``
    picks the finest LSB that holds the range; a given ``scale`` that cannot hold it is an error.
    """
    storage = DTYPES[dtype]
    peak = float(np.max(np.abs(values)))
    if storage.int_max is None:
        if scale is not None:
            raise InputError("--scale applies to integer tables only (int16, int8)")
        if peak > float(np.finfo(np.float32).max):
            raise InputError(f"float32 cannot hold the table's range (+-{peak:.3g})")
        return values.astype(storage.numpy), 1.0
    if scale is None:
        scale = _float32_scale(peak / storage.int_max)
    elif not (math.isfinite(scale) and scale > 0.0):
        raise InputError(f"--scale must be a positive number, got {scale!r}")
    else:
        scale = float(np.float32(scale))
    counts = np.rint(values / scale)
    if np.max(np.abs(counts)) > storage.int_max:
        raise InputError(f"{dtype} with scale {scale:.6g} cannot hold the table's range +-{peak:.6g} "
                         f"(largest entry {int(np.max(np.abs(counts)))} > {storage.int_max}; "
                         f"needs scale >= {peak / storage.int_max:.6g})")
    return counts.astype(storage.numpy), scale


def _budget(table_values: np.ndarray, stored_values: np.ndarray, scale: float, dtype: str,
            grid: _Grid, cogging_rms: float, target: float, model_remaining: float | None) -> ErrorBudget:
    size = table_values.size
    angle, exact, _ = grid.for_size(size)
    interp_max, interp_rms = _interpolation_error(grid, size)
    total = CompensationTable(stored_values).evaluate(angle) - exact
    peak = float(np.max(np.abs(stored_values)))
    max_step = float(np.max(np.abs(np.roll(stored_values, -1) - stored_values)))
    # float path: angle -> turns -> index costs <= 3 float32 roundoffs of a turn (x size in
    # index units, times the largest step between entries); interpolation and scaling <= 4 of the value.
    float_eval = max_step * 3.0 * size * FLOAT32_EPS + 4.0 * FLOAT32_EPS * peak
    return ErrorBudget(
        cogging_rms=cogging_rms,
        target=target,
        interpolation_max=interp_max,
        interpolation_rms=interp_rms,
        quantization_max=float(np.max(np.abs(stored_values - table_values))),
        float_evaluation_max=float_eval,
        count_rounding_max=0.0 if DTYPES[dtype].int_max is None else 0.5 * scale,
        total_max=float(np.max(np.abs(total))),
        total_rms=float(np.sqrt(np.mean(total**2))),
        grid_points=int(angle.size),
        model_remaining_rms=model_remaining,
    )


def model_sha256(model: CoggingModel) -> str:
    """Content hash of a model (its canonical JSON), independent of where the file lives."""
    return hashlib.sha256(model.to_json().encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class _Request:
    """What every table of one export shares: the model, its sampled effort and the targets."""

    model: CoggingModel
    units: str
    motor: EffortConversion
    grid: _Grid
    cogging_rms: float  # [units]
    target: float  # interpolation target, max [units]
    model_remaining: float | None  # the model's predicted remaining ripple, RMS [units]
    max_interp_error: float
    size_choice: str
    model_sha256: str

    @classmethod
    def of(cls, model: CoggingModel, size, units: str | None, max_interp_error: float, bus_voltage_v,
           phase_resistance_ohm, kt_nm_per_a=None) -> _Request:
        units = units or model.effort_unit
        if units not in UNITS:
            raise InputError(f"units {units!r} is not one of {', '.join(UNITS)}")
        if not (math.isfinite(max_interp_error) and max_interp_error > 0.0):
            raise InputError(f"--max-interp-error must be a positive fraction, got {max_interp_error!r}")
        if not model.harmonics or model.rms() == 0.0:
            raise InputError("the model has no cogging harmonics: there is nothing to put in a table")
        motor = EffortConversion.of(model.kt_nm_per_a, kt_nm_per_a, bus_voltage_v, phase_resistance_ohm)
        factor = motor.factor(model.effort_unit, units)
        cogging_rms = model.rms() * factor
        remaining = model.remaining_rms_predicted()
        remaining = None if remaining is None else remaining * factor
        return cls(model, units, motor, _Grid(model_effort(model, units, motor)), cogging_rms,
                   max_interp_error * cogging_rms, remaining, max_interp_error,
                   "auto" if size == "auto" else "fixed", model_sha256(model))

    @property
    def allowance(self) -> float | None:
        return ripple_allowance(self.model_remaining, self.cogging_rms)

    def auto_size(self, largest: int) -> int:
        return choose_size(self.grid, self.target, self.allowance, largest)

    def table(self, size: int, dtype: str, scale: float | None = None) -> LookupTable:
        table_values = self.grid.entries(size)
        stored, scale = quantize(table_values, dtype, scale)
        budget = _budget(table_values, stored.astype(np.float64) * scale, scale, dtype, self.grid, self.cogging_rms,
                         self.target, self.model_remaining)
        provenance = {
            "model_sha256": self.model_sha256,
            "model": self.model.provenance,
            "size_choice": self.size_choice,
            "max_interp_error_fraction": self.max_interp_error,
            "mavcal_version": __version__,
        }
        return LookupTable(stored=stored, dtype=dtype, scale=scale, units=self.units, frame=self.model.frame,
                           motor=self.motor, budget=budget, quality=dict(self.model.quality), provenance=provenance)


def build_table(
    model: CoggingModel,
    size: int | str = "auto",
    dtype: str = "float32",
    units: str | None = None,
    max_interp_error: float = DEFAULT_MAX_INTERP_ERROR,
    scale: float | None = None,
    bus_voltage_v: float | None = None,
    phase_resistance_ohm: float | None = None,
    max_size: int = MAX_SIZE,
    kt_nm_per_a: float | None = None,
) -> LookupTable:
    """``model`` as a firmware table: the entries whose linear interpolation is closest to it
    (:func:`least_squares_entries`), rounded to ``dtype``.

    ``size="auto"``: the smallest power of two (up to ``max_size``, what the device holds) whose
    linear-interpolation error (max over a dense grid) is at most ``max_interp_error`` x the
    cogging RMS and whose RMS is within the budget's :attr:`~ErrorBudget.allowance` (a share of
    the model's predicted remaining ripple). ``units`` defaults to the model's effort unit;
    converting needs kt (A <-> Nm: the model's, else ``kt_nm_per_a``) or bus voltage and phase
    resistance (duty). ``scale`` fixes
    the LSB of an integer table [units]; by default the finest that holds the range.
    """
    if dtype not in DTYPES:
        raise InputError(f"dtype {dtype!r} is not one of {', '.join(DTYPES)}")
    request = _Request.of(model, size, units, max_interp_error, bus_voltage_v, phase_resistance_ohm, kt_nm_per_a)
    n = request.auto_size(_largest_size(max_size)) if size == "auto" else check_size(int(size))
    return request.table(n, dtype, scale)


def _largest_size(max_size: int) -> int:
    """The largest table size (a power of two) of at most ``max_size`` entries."""
    if max_size < MIN_SIZE:
        raise InputError(f"a table needs at least {MIN_SIZE} entries; at most {max_size} allowed")
    return min(1 << (int(max_size).bit_length() - 1), MAX_SIZE)


DEFAULT_MAX_TOTAL_ERROR = 0.02  # of cogging RMS: interpolation + quantization, worst case


def build_smallest_table(model: CoggingModel, size: int | str = "auto", units: str | None = None,
                         max_total_error: float = DEFAULT_MAX_TOTAL_ERROR,
                         max_interp_error: float = DEFAULT_MAX_INTERP_ERROR,
                         bus_voltage_v: float | None = None, phase_resistance_ohm: float | None = None,
                         max_size: int = MAX_SIZE, kt_nm_per_a: float | None = None) -> LookupTable:
    """The table of fewest bytes whose total error (interpolation plus quantization) stays within
    ``max_total_error`` of the cogging RMS (max over angle) and within the budget's allowance
    (RMS, a share of the model's predicted remaining ripple): each dtype at the auto size, or
    larger up to ``max_size`` where that meets the allowance; at a given ``size``, the narrowest
    dtype that meets both. float32 at the auto size if none does. Of equal bytes, the more accurate."""
    request = _Request.of(model, size, units, max_interp_error, bus_voltage_v, phase_resistance_ohm, kt_nm_per_a)
    largest = _largest_size(max_size)
    start = request.auto_size(largest) if size == "auto" else check_size(int(size))
    allowance = request.allowance

    def within(table: LookupTable) -> bool:
        b = table.budget
        return b.total_max <= max_total_error * b.cogging_rms and (allowance is None or b.total_rms <= allowance)

    best = None
    for dtype in sorted(DTYPES, key=lambda d: DTYPES[d].itemsize):
        n = start
        while True:
            table = request.table(n, dtype)
            if best is not None and (table.stored.nbytes, table.budget.total_rms) >= (best.stored.nbytes,
                                                                                      best.budget.total_rms):
                break  # no fewer bytes to be had with this dtype
            if within(table):
                best = table
                break
            # rounding does not shrink with the size: the interpolated rounding error of independent
            # entries is sqrt(2/3) of theirs; a dtype whose rounding alone misses the allowance is done
            rounding = float(np.sqrt(np.mean((table.values - request.grid.entries(n)) ** 2)))
            if size != "auto" or n >= largest or allowance is None or math.sqrt(2.0 / 3.0) * rounding > allowance:
                break
            n *= 2
    return best if best is not None else request.table(start, "float32")
