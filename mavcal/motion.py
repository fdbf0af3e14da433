"""Moves built from the Device interface's moving position setpoint."""

from __future__ import annotations

import numpy as np

from .device import Device


def move_to(device: Device, start_rad: float, target_rad: float, speed_rad_s: float,
            rate_hz: float | None = 1000.0) -> np.ndarray:
    """Ramp the position setpoint from ``start_rad`` to ``target_rad`` at ``speed_rad_s``,
    then hold ``target_rad``. Large steps would trip the position-error limit; a ramp never
    leads the rotor by more than the tracking lag. Returns the samples of the ramp."""
    distance = target_rad - start_rad
    if distance == 0.0:
        device.command_position(target_rad)
        return device.stream(0.0, rate_hz)[:0]
    velocity = float(np.copysign(speed_rad_s, distance))
    device.command_position(start_rad, velocity)
    samples = device.stream(abs(distance) / speed_rad_s, rate_hz)
    device.command_position(target_rad)
    return samples
