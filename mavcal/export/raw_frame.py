"""Vendor tables are indexed by the raw encoder position (a fraction of a turn), not by
mavcal's angle frame; these map between the two (zero offset and direction of the frame)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..table import LookupTable


def _zero_turns(table: LookupTable) -> float:
    if table.frame.zero_counts and not table.frame.cpr:
        raise InputError("the angle frame has a zero offset but no cpr: cannot index a vendor table by raw position")
    return table.frame.zero_counts / table.frame.cpr if table.frame.zero_counts else 0.0


def raw_turns_to_angle(table: LookupTable, turns: np.ndarray) -> np.ndarray:
    """Raw encoder position [turns] -> mechanical angle [rad] in the table's frame."""
    return table.frame.direction * 2.0 * np.pi * (np.asarray(turns, dtype=float) - _zero_turns(table))


def angle_to_raw_turns(table: LookupTable, angle_rad: np.ndarray) -> np.ndarray:
    """Mechanical angle [rad] in the table's frame -> raw encoder position in [0, 1) turns."""
    turns = table.frame.direction * np.asarray(angle_rad, dtype=float) / (2.0 * np.pi) + _zero_turns(table)
    return np.mod(turns, 1.0)
