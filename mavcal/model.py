"""The cogging model file: what ``fit`` writes and ``export-table`` / ``report`` read.

The model is a harmonic series in mechanical angle (encoder frame)::

    effort(angle) = sum_k amplitude_k * cos(order_k * angle + phase_k)

in the recording's effort unit: the feedforward effort that cancels cogging at that angle
(the mean is not part of it). JSON, versioned (``schema``/``version``); documented in
``docs/model.md``. Loading checks schema and version and reports a one-line error.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .angles import AngleFrame
from .errors import InputError
from .fileio import atomic_write, check_document, read_json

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
        check_document(data, SCHEMA, VERSION, source, "cogging model")
        try:
            harmonics = [
                ModelHarmonic(
                    order=int(h["order"]),
                    amplitude=float(h["amplitude"]),
                    phase_rad=float(h["phase_rad"]),
                    amplitude_stderr=float("nan") if h.get("amplitude_stderr") is None else float(h["amplitude_stderr"]),
                    phase_stderr_rad=float("nan") if h.get("phase_stderr_rad") is None else float(h["phase_stderr_rad"]),
                )
                for h in data["harmonics"]
            ]
            if any(h.order < 1 or not np.isfinite(h.amplitude) or not np.isfinite(h.phase_rad) for h in harmonics):
                raise ValueError("harmonic orders must be >= 1 and values finite")
            motor = data.get("motor") or {}
            return cls(
                harmonics=harmonics,
                effort_unit=str(data["effort_unit"]),
                frame=AngleFrame.from_dict(data.get("angle_frame") or {}),
                slots=motor.get("slots"),
                poles=motor.get("poles"),
                kt_nm_per_a=motor.get("kt_nm_per_a"),
                mean_effort=float(data.get("mean_effort", 0.0)),
                directions=str(data.get("directions", "both")),
                friction=dict(data.get("friction") or {}),
                quality=dict(data.get("quality") or {}),
                warnings=list(data.get("warnings") or []),
                provenance=dict(data.get("provenance") or {}),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{source}: malformed model ({exc})") from None

    @classmethod
    def load(cls, path: str | Path) -> CoggingModel:
        path = Path(path)
        data = read_json(path, "JSON model")
        return cls.from_dict(data, source=str(path))
