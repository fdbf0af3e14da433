"""moteus: ``motor.cogging_dq_comp`` (1024 int8) + ``motor.cogging_dq_scale`` as ``conf set`` lines.

In position mode moteus adds ``cogging_dq_comp[i] * cogging_dq_scale`` amperes of q-axis
current, where ``i`` is the commutation encoder's position (fraction of a turn) x 1024,
interpolating linearly between ``i`` and ``i + 1`` (wrapping). The file is a list of console
commands ending in ``conf write`` (persist to flash), e.g. for ``moteus_tool --write-config``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..table import LookupTable, least_squares_entries, quantize
from .raw_frame import angle_to_raw_turns, raw_turns_to_angle

SIZE = 1024
DENSE = 16  # points per moteus interval its entries are fitted on


@dataclass(frozen=True)
class MoteusMap:
    """The table as moteus holds it, and moteus's lookup of it."""

    comp: np.ndarray  # int8 entries, by commutation encoder position
    scale_a: float  # A per entry unit (float32)
    table: LookupTable  # the table it was sampled from (for its angle frame)

    def evaluate(self, angle_rad: np.ndarray) -> np.ndarray:
        """q-axis current [A] moteus adds at ``angle_rad`` (the table's frame)."""
        x = angle_to_raw_turns(self.table, angle_rad) * SIZE
        left = np.minimum(np.floor(x).astype(np.int64), SIZE - 1)
        frac = x - left
        comp = self.comp.astype(np.float64) * self.scale_a
        return comp[left] + frac * (comp[(left + 1) % SIZE] - comp[left])


def sample(table: LookupTable) -> MoteusMap:
    """``table`` on moteus's 1024 positions, in A (needs kt for an Nm table): the entries whose
    linear interpolation is closest to the table's curve (least squares, as the table's own are
    to the model), then int8."""
    angle = raw_turns_to_angle(table, np.arange(SIZE * DENSE) / (SIZE * DENSE))
    amps = least_squares_entries(table.evaluate(angle), DENSE) * table.motor.factor(table.units, "A")
    comp, scale = quantize(amps, "int8")
    return MoteusMap(comp=comp, scale_a=scale, table=table)


def render(table: LookupTable) -> bytes:
    m = sample(table)
    lines = [f"conf set motor.cogging_dq_scale {m.scale_a:.9g}"]
    lines += [f"conf set motor.cogging_dq_comp.{i} {int(v)}" for i, v in enumerate(m.comp)]
    lines.append("conf write")
    return ("\n".join(lines) + "\n").encode("ascii")
