"""The angle frame a waveform, model or table is indexed in.

A cogging map is only valid in a repeatable absolute frame: the encoder's own. mavcal keeps
angles as mechanical radians in that frame, ``angle_rad = direction * 2*pi*(counts -
zero_counts)/cpr``; every recording, model and table says which frame it uses.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class AngleFrame:
    cpr: int | None = None  # encoder counts per mechanical revolution (None: not known)
    zero_counts: int = 0  # encoder reading that is angle 0
    direction: int = 1  # +1: angle grows with encoder counts; -1: the opposite

    def as_dict(self) -> dict:
        return {**asdict(self), "description": "mechanical rad = direction * 2*pi*(counts - zero_counts)/cpr"}

    @classmethod
    def from_dict(cls, data: dict) -> AngleFrame:
        return cls(cpr=data.get("cpr"), zero_counts=int(data.get("zero_counts", 0)), direction=int(data.get("direction", 1)))

    def counts_to_rad(self, counts: np.ndarray) -> np.ndarray:
        if not self.cpr:
            raise ValueError("the angle frame has no cpr")
        return self.direction * 2.0 * np.pi * (np.asarray(counts, dtype=float) - self.zero_counts) / self.cpr


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """Angle in [0, 2*pi)."""
    return np.mod(angle_rad, 2.0 * np.pi)
