"""How far a vendor firmware's own lookup of its map is from the model.

moteus and ODrive hold maps of their own layout (1024 int8 by commutation position with
linear interpolation; 3600 floats by position bin, nearest bin), so the error that matters is
theirs, not the intermediate table's: it is measured here against the model on the table's
fine error grid, as a fraction of the cogging RMS, and compared with the table's own budget
(``--max-interp-error``, 1 % by default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ExitCode, MavcalError
from ..model import CoggingModel
from ..table import LookupTable, model_effort, remaining_with
from . import moteus, odrive

VENDOR_FORMATS = {"moteus": moteus, "odrive": odrive}
VENDOR_UNITS = {"moteus": "A", "odrive": "Nm"}


class LossyExport(MavcalError):
    """A vendor map misses the error budget (exit 5, as a failed verification; --allow-lossy accepts it)."""

    exit_code = ExitCode.VERIFY_FAILED


@dataclass(frozen=True)
class VendorMapError:
    fmt: str
    max_error: float  # max over angle of |vendor lookup - model| [units]
    units: str  # the vendor map's effort unit
    cogging_rms: float  # of the model [units]
    budget_fraction: float  # allowed max error, fraction of the cogging RMS
    rms_error: float  # RMS over angle of |vendor lookup - model| [units]
    model_remaining_rms: float | None  # the ripple the model predicts to leave [units]; None: no prediction

    @property
    def fraction(self) -> float:
        return self.max_error / self.cogging_rms if self.cogging_rms > 0 else 0.0

    @property
    def within_budget(self) -> bool:
        return self.fraction <= self.budget_fraction

    @property
    def remaining_with_map_rms(self) -> float | None:
        """What compensating through the vendor map is predicted to leave."""
        return remaining_with(self.model_remaining_rms, self.rms_error)

    def describe(self) -> str:
        text = (f"{self.fmt} map: error of the {self.fmt} firmware's lookup vs the model: max {self.max_error:.4g} "
                f"{self.units} = {100 * self.fraction:.2f} % of the cogging RMS (budget "
                f"{100 * self.budget_fraction:g} %), RMS {self.rms_error:.4g} {self.units}")
        if self.model_remaining_rms is not None:
            text += (f"; the model leaves {self.model_remaining_rms:.4g} {self.units} RMS, compensating through "
                     f"this map {self.remaining_with_map_rms:.4g}")
        return text

    def as_dict(self) -> dict:
        return {"max_error": self.max_error, "units": self.units, "fraction_of_cogging_rms": self.fraction,
                "budget_fraction": self.budget_fraction, "within_budget": self.within_budget,
                "rms_error": self.rms_error, "model_remaining_rms": self.model_remaining_rms,
                "remaining_with_map_rms": self.remaining_with_map_rms}


def vendor_map_error(model: CoggingModel, table: LookupTable, fmt: str) -> VendorMapError:
    """The ``fmt`` map sampled from ``table``, looked up as the vendor firmware does, vs ``model``."""
    units = VENDOR_UNITS[fmt]
    vendor = VENDOR_FORMATS[fmt].sample(table)
    angle = 2.0 * np.pi * np.arange(table.budget.grid_points) / table.budget.grid_points
    exact = model_effort(model, units, table.motor)(angle)
    rms = table.budget.cogging_rms * table.motor.factor(table.units, units)
    budget = float(table.provenance.get("max_interp_error_fraction") or 0.01)
    off = vendor.evaluate(angle) - exact
    remaining = table.budget.model_remaining_rms
    remaining = None if remaining is None else remaining * table.motor.factor(table.units, units)
    return VendorMapError(fmt, float(np.max(np.abs(off))), units, rms, budget, float(np.sqrt(np.mean(off**2))),
                          remaining)
