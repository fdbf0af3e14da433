"""Today's calibration methods, re-implemented faithfully on mavcal's Device interface.

These are the yardsticks of ``bench/calibration.py``; they are not part of mavcal.

- ODrive 0.5 (``Controller::anticogging_calibration``): step the position setpoint through 3600
  positions of one revolution, forward only; at each, wait until |position error| and |velocity|
  are below the calibration thresholds, record the velocity-integrator current (the holding
  effort) and move on. The map's mean is removed; firmware looks up the nearest entry. The
  thresholds are the 5 counts / 5 counts/s users set (the defaults, 1 and 1, rarely settle on a
  noisy velocity estimate); the firmware has no per-point timeout, this adds one of 1 s.
- moteus (``utils/compensate_cogging.py``): run at a constant speed of 2 electrical Hz in each
  direction, histogram the q-axis current into bins over one revolution, average forward and
  reverse per bin into 1024 bins and store them as int8 with ``scale = max|value| / 127``
  (``int()`` truncates); firmware interpolates linearly. Bin i is played back at its centre
  (i + 0.5), which is kinder to the baseline than indexing it at its edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavcal.device import CompensationTable, ControlMode, Device
from mavcal.motion import move_to

ODRIVE_POINTS = 3600
MOTEUS_BINS = 1024


@dataclass
class BaselineResult:
    table: CompensationTable  # ready to upload, physical values in the device's effort unit
    device_time_s: float
    table_bytes: int


def _time(device: Device) -> float:
    return float(device.read_state()["time_s"])


def odrive_style(device: Device, pos_threshold_counts: float = 5.0, vel_threshold_counts_s: float = 5.0,
                 check_s: float = 0.001, timeout_s: float = 1.0) -> BaselineResult:
    """ODrive 0.5 anticogging: 3600 holds, forward only, nearest-entry table of 3600 floats."""
    info = device.info()
    rad_per_count = 2 * math.pi / info.cpr
    device.set_mode(ControlMode.POSITION)
    device.arm()
    t0 = _time(device)
    base = 2 * math.pi * math.floor(float(device.read_state()["angle_rad"]) / (2 * math.pi))
    # Start at map index 0 (the encoder's zero) like the firmware does.
    here = float(device.read_state()["angle_rad"])
    move_to(device, here, base, speed_rad_s=1.0)
    device.stream(0.2)
    values = np.zeros(ODRIVE_POINTS)
    for index in range(ODRIVE_POINTS):
        target = base + 2 * math.pi * index / ODRIVE_POINTS
        device.command_position(target)
        waited = 0.0
        while True:
            s = device.stream(check_s)[-1]
            waited += check_s
            settled = abs(target - s["angle_rad"]) <= pos_threshold_counts * rad_per_count and \
                abs(s["velocity_rad_s"]) <= vel_threshold_counts_s * rad_per_count
            if settled or waited >= timeout_s:
                values[index] = s["effort"]
                break
    device_time = _time(device) - t0
    device.disarm()
    values -= values.mean()
    # Nearest-entry lookup, expressed as a table the linear-interpolating firmware plays back
    # identically: each entry repeated so interpolation happens only across entry boundaries
    # (10 sub-samples per entry keeps the steps sharp).
    nearest = np.repeat(values, 10)
    nearest = np.roll(nearest, 5)  # entry i covers [i-0.5, i+0.5) of its spacing
    return BaselineResult(CompensationTable(nearest, info.effort_unit), device_time, ODRIVE_POINTS * 4)


def moteus_style(device: Device, poles: int, electrical_hz: float = 2.0, revolutions: int = 8,
                 histogram_bins: int = 4096) -> BaselineResult:
    """moteus compensate_cogging: constant speed both ways, 1024 int8 bins + scale."""
    info = device.info()
    speed = 2 * math.pi * electrical_hz / poles  # rad/s mechanical
    device.set_mode(ControlMode.POSITION)
    device.arm()
    t0 = _time(device)
    per_direction = []
    for velocity in (-speed, speed):
        here = float(device.read_state()["setpoint_rad"])
        device.command_position(here, velocity)
        device.stream(2.0, rate_hz=1000)  # moteus waits 2 s to reach speed
        samples = device.stream(revolutions * 2 * math.pi / speed, rate_hz=1000)
        stop = float(device.read_state()["setpoint_rad"])
        device.command_position(stop)
        device.stream(2.0, rate_hz=1000)
        index = (np.mod(samples["angle_rad"], 2 * math.pi) / (2 * math.pi) * histogram_bins).astype(int)
        sums = np.bincount(index, samples["effort"], minlength=histogram_bins)
        counts = np.bincount(index, minlength=histogram_bins)
        per_direction.append((sums, counts))
    device_time = _time(device) - t0
    device.disarm()
    (rs, rc), (fs, fc) = per_direction
    split = histogram_bins // MOTEUS_BINS
    sums = (rs + fs).reshape(MOTEUS_BINS, split).sum(axis=1)
    counts = (rc + fc).reshape(MOTEUS_BINS, split).sum(axis=1)
    average = sums / np.maximum(counts, 1)
    scale = max(abs(average.max()), abs(average.min())) / 127
    scaled = np.trunc(average / scale).astype(np.int8)
    # Bin i averages [i, i+1) of the revolution: its centre is at i + 0.5.
    values = np.roll(scaled.astype(float) * scale, 0)
    centred = np.interp(np.arange(MOTEUS_BINS), np.arange(MOTEUS_BINS) + 0.5, values, period=MOTEUS_BINS)
    return BaselineResult(CompensationTable(centred, info.effort_unit), device_time, MOTEUS_BINS + 4)
