"""ODrive 0.5 style: 3600 floats of torque [Nm], ``anticogging.cogging_map``.

ODrive 0.5 adds ``cogging_map[(int)(pos_estimate * 3600) mod 3600]`` newton-metres (the
encoder position in turns; no interpolation). Entries are sampled at bin centres, which
minimises the worst error of that nearest-bin lookup. The file is a JSON list of 3600 numbers.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..table import LookupTable
from .raw_frame import angle_to_raw_turns, raw_turns_to_angle

SIZE = 3600


@dataclass(frozen=True)
class OdriveMap:
    """The table as ODrive holds it, and ODrive's lookup of it."""

    torque_nm: np.ndarray  # float32, by encoder position bin
    table: LookupTable  # the table it was sampled from (for its angle frame)

    def evaluate(self, angle_rad: np.ndarray) -> np.ndarray:
        """Torque [Nm] ODrive adds at ``angle_rad`` (the table's frame, positions in [0, 1) turn)."""
        index = np.floor(angle_to_raw_turns(self.table, angle_rad) * SIZE).astype(np.int64) % SIZE
        return self.torque_nm.astype(np.float64)[index]


def sample(table: LookupTable) -> OdriveMap:
    """Resample ``table`` at the 3600 bin centres, in Nm (needs kt for an A table)."""
    angle = raw_turns_to_angle(table, (np.arange(SIZE) + 0.5) / SIZE)
    torque = table.evaluate(angle) * table.motor.factor(table.units, "Nm")
    return OdriveMap(torque_nm=torque.astype(np.float32), table=table)


def render(table: LookupTable) -> bytes:
    values = [float(str(v)) for v in sample(table).torque_nm]  # shortest text that reads back as float32
    return (json.dumps(values, indent=0) + "\n").encode("ascii")
