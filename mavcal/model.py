"""The cogging model file: what ``fit`` writes and ``export-table`` / ``report`` read.

The model is a harmonic series in mechanical angle (encoder frame)::

    effort(angle) = sum_k amplitude_k * cos(order_k * angle + phase_k)

in the recording's effort unit: the feedforward effort that cancels cogging at that angle
(the mean is not part of it). JSON, versioned (``schema``/``version``); documented in
``docs/model.md``. Loading checks schema and version and reports a one-line error.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .angles import AngleFrame
from .errors import InputError
from .fileio import atomic_write, check_document, read_json
from .waveform import EFFORT_UNITS, MAX_ABS_EFFORT

SCHEMA = "mavcal.cogging-model"
VERSION = 1


@dataclass(frozen=True)
class ModelHarmonic:
    order: int  # cycles per mechanical revolution
    amplitude: float  # effort unit
    phase_rad: float
    amplitude_stderr: float = float("nan")
    phase_stderr_rad: float = float("nan")

    def as_dict(self) -> dict:
        return {
            "order": self.order,
            "amplitude": self.amplitude,
            "phase_rad": self.phase_rad,
            "amplitude_stderr": _num(self.amplitude_stderr),
            "phase_stderr_rad": _num(self.phase_stderr_rad),
        }


DIRECTIONS = ("both", "forward", "backward")
# A table holds at most 65536 entries per revolution, so it represents orders below 32768.
MAX_ORDER = 32768


def _what(exc: Exception) -> str:
    return f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _finite(value: Any, name: str) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _effort(value: Any, name: str) -> float:
    """An effort [effort unit]: finite and within +-MAX_ABS_EFFORT."""
    x = _finite(value, name)
    if abs(x) > MAX_ABS_EFFORT:
        raise ValueError(f"{name} {x:g} is beyond +-{MAX_ABS_EFFORT:g} effort units")
    return x


def _optional(value: Any, name: str) -> float:
    """A standard error: a finite number, or null for unknown (nan inside)."""
    return float("nan") if value is None else _finite(value, name)


def _count(value: Any, name: str) -> int | None:
    if value is not None and not (_is_int(value) and value >= 1):
        raise ValueError(f"{name} must be a positive integer or null, got {value!r}")
    return value


def _positive(value: Any, name: str) -> float | None:
    if value is not None and _finite(value, name) <= 0:
        raise ValueError(f"{name} must be positive or null, got {value!r}")
    return None if value is None else float(value)


def _harmonic(h: Any, i: int) -> ModelHarmonic:
    name = f"harmonics[{i}]"
    if not isinstance(h, dict):
        raise ValueError(f"{name} must be an object")
    order = h["order"]
    if not (_is_int(order) and 1 <= order <= MAX_ORDER):
        raise ValueError(f"{name}.order must be an integer in [1, {MAX_ORDER}], got {order!r}")
    return ModelHarmonic(order=order, amplitude=_effort(h["amplitude"], f"{name}.amplitude"),
                         phase_rad=_finite(h["phase_rad"], f"{name}.phase_rad"),
                         amplitude_stderr=_optional(h.get("amplitude_stderr"), f"{name}.amplitude_stderr"),
                         phase_stderr_rad=_optional(h.get("phase_stderr_rad"), f"{name}.phase_stderr_rad"))


def _num(x: float) -> float | None:
    """JSON has no NaN: unknown numbers are null."""
    return None if x is None or not np.isfinite(x) else float(x)


@dataclass
class CoggingModel:
    harmonics: list[ModelHarmonic]
    effort_unit: str
    frame: AngleFrame = field(default_factory=AngleFrame)
    slots: int | None = None
    poles: int | None = None
    kt_nm_per_a: float | None = None
    mean_effort: float = 0.0  # direction-averaged mean of the data, not part of the table
    directions: str = "both"  # "both", "forward" or "backward"
    friction: dict[str, Any] = field(default_factory=dict)
    quality: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)

    def evaluate(self, angle_rad: np.ndarray | float) -> np.ndarray:
        """Cogging effort [effort_unit] at mechanical angle(s) ``angle_rad``."""
        theta = np.asarray(angle_rad, dtype=float)
        if not self.harmonics:
            return np.zeros_like(theta)
        orders = np.array([h.order for h in self.harmonics], dtype=float)
        amps = np.array([h.amplitude for h in self.harmonics])
        phases = np.array([h.phase_rad for h in self.harmonics])
        return (amps * np.cos(orders * theta[..., None] + phases)).sum(axis=-1)

    def rms(self) -> float:
        """RMS over one revolution of the modelled cogging (orthogonal harmonics)."""
        return float(np.sqrt(sum(h.amplitude**2 for h in self.harmonics) / 2.0))

    def remaining_rms_predicted(self) -> float | None:
        """The ripple the fit predicts to remain after compensation with this model, RMS [effort
        unit] (``quality.remaining_ripple_rms_predicted``); None where it predicts none."""
        value = self.quality.get("remaining_ripple_rms_predicted")
        known = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0
        return float(value) if known else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "version": VERSION,
            "convention": "effort(angle) = sum amplitude*cos(order*angle + phase_rad); angle in mechanical rad, frame below",
            "effort_unit": self.effort_unit,
            "angle_frame": self.frame.as_dict(),
            "motor": {"slots": self.slots, "poles": self.poles, "kt_nm_per_a": self.kt_nm_per_a},
            "mean_effort": self.mean_effort,
            "directions": self.directions,
            "harmonics": [h.as_dict() for h in sorted(self.harmonics, key=lambda h: h.order)],
            "friction": self.friction,
            "quality": self.quality,
            "warnings": self.warnings,
            "provenance": self.provenance,
        }

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2, sort_keys=False, allow_nan=False) + "\n"

    def save(self, path: str | Path) -> Path:
        return atomic_write(path, self.to_json())

    @classmethod
    def from_dict(cls, data: Any, source: str = "model") -> CoggingModel:
        """A model from its JSON form; every field is checked (frame, units, integer orders,
        finite values) and the first bad one is a one-line InputError naming it."""
        check_document(data, SCHEMA, VERSION, source, "cogging model")
        try:
            effort_unit = data["effort_unit"]
            if effort_unit not in EFFORT_UNITS:
                raise ValueError(f"effort_unit must be one of {', '.join(EFFORT_UNITS)}, got {effort_unit!r}")
            if not isinstance(data["harmonics"], list):
                raise ValueError("harmonics must be a list")
            harmonics = [_harmonic(h, i) for i, h in enumerate(data["harmonics"])]
            motor = data.get("motor") or {}
            directions = data.get("directions", "both")
            if directions not in DIRECTIONS:
                raise ValueError(f"directions must be one of {', '.join(DIRECTIONS)}, got {directions!r}")
            return cls(
                harmonics=harmonics,
                effort_unit=effort_unit,
                frame=AngleFrame.from_dict(data.get("angle_frame") or {}),
                slots=_count(motor.get("slots"), "motor.slots"),
                poles=_count(motor.get("poles"), "motor.poles"),
                kt_nm_per_a=_positive(motor.get("kt_nm_per_a"), "motor.kt_nm_per_a"),
                mean_effort=_effort(data.get("mean_effort", 0.0), "mean_effort"),
                directions=directions,
                friction=dict(data.get("friction") or {}),
                quality=dict(data.get("quality") or {}),
                warnings=list(data.get("warnings") or []),
                provenance=dict(data.get("provenance") or {}),
            )
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"{source}: malformed model ({_what(exc)})") from None

    @classmethod
    def load(cls, path: str | Path) -> CoggingModel:
        path = Path(path)
        data = read_json(path, "JSON model")
        return cls.from_dict(data, source=str(path))
