"""Moves built from the Device interface: a ramp from one angle to another."""

from __future__ import annotations

import numpy as np

from .device import Device


def move_to(device: Device, start_rad: float, target_rad: float, speed_rad_s: float,
            rate_hz: float | None = 1000.0, accel_rad_s2: float = 0.0) -> np.ndarray:
    """Ramp the position setpoint from ``start_rad`` to ``target_rad`` at ``speed_rad_s``,
    then hold ``target_rad`` (:meth:`Device.move`: on the device's clock where it can).
    Large steps would trip the position-error limit; a ramp never leads the rotor by more
    than the tracking lag. Returns the samples of the ramp."""
    return device.move(start_rad, target_rad, speed_rad_s, accel_rad_s2, rate_hz)
