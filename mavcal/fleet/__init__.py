"""Calibrating many units: one process per device, a combined display, a summary table."""

from .batch import calibrate_fleet
from .devices import read_device_list
from .display import FleetFailed, check_all_passed, make_fleet_display, summary_table
from .runner import UnitJob, UnitResult, run_fleet
from .unit import CalibratedUnit, calibrate_unit, unit_directory

__all__ = [
    "CalibratedUnit", "FleetFailed", "calibrate_fleet", "UnitJob", "UnitResult", "calibrate_unit", "check_all_passed",
    "make_fleet_display", "read_device_list", "run_fleet", "summary_table", "unit_directory",
]
