"""The angle frame a waveform, model or table is indexed in.

A cogging map is only valid in a repeatable absolute frame: the encoder's own. mavcal keeps
angles as mechanical radians in that frame, ``angle_rad = direction * 2*pi*(counts -
zero_counts)/cpr``; every recording, model and table says which frame it uses.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

MAX_CPR = 2**31 - 1  # counts per revolution and zero offsets must fit the int32 fields of the exports


def _is_int(value) -> bool:
    """A JSON integer (not a bool, not 1.5, not "16384")."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


@dataclass(frozen=True)
class AngleFrame:
    cpr: int | None = None  # encoder counts per mechanical revolution (None: not known)
    zero_counts: int = 0  # encoder reading that is angle 0
    direction: int = 1  # +1: angle grows with encoder counts; -1: the opposite

    def as_dict(self) -> dict:
        return {**asdict(self), "description": "mechanical rad = direction * 2*pi*(counts - zero_counts)/cpr"}

    @classmethod
    def from_dict(cls, data: dict) -> AngleFrame:
        """The frame a file states; a ValueError names the field that is not a valid frame."""
        if not isinstance(data, dict):
            raise ValueError(f"angle_frame must be an object, got {type(data).__name__}")
        cpr = data.get("cpr")
        if cpr is not None and not (_is_int(cpr) and 1 <= cpr <= MAX_CPR):
            raise ValueError(f"angle_frame.cpr must be an integer in [1, {MAX_CPR}] or null, got {cpr!r}")
        zero = data.get("zero_counts", 0)
        if not (_is_int(zero) and abs(zero) <= MAX_CPR):
            raise ValueError(f"angle_frame.zero_counts must be an integer within +-{MAX_CPR}, got {zero!r}")
        direction = data.get("direction", 1)
        if not (_is_int(direction) and direction in (1, -1)):
            raise ValueError(f"angle_frame.direction must be +1 or -1, got {direction!r}")
        return cls(cpr=None if cpr is None else int(cpr), zero_counts=int(zero), direction=int(direction))

    def counts_to_rad(self, counts: np.ndarray) -> np.ndarray:
        if not self.cpr:
            raise ValueError("the angle frame has no cpr")
        return self.direction * 2.0 * np.pi * (np.asarray(counts, dtype=float) - self.zero_counts) / self.cpr


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """Angle in [0, 2*pi)."""
    return np.mod(angle_rad, 2.0 * np.pi)
