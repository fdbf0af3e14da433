"""Today's calibration methods, re-implemented faithfully on mavcal's Device interface.

These are the yardsticks of ``bench/calibration.py``; they are not part of mavcal.

- ODrive 0.5 (``Controller::anticogging_calibration``): step the position setpoint through 3600
  positions of one revolution, forward only; at each, wait until |position error| and |velocity|
  are below the calibration thresholds -- checked every control cycle, as the firmware does --
  record the velocity integrator's torque (``vel_integrator_torque``, read from the simulated
  firmware: not the total effort, which adds the proportional terms of the remaining errors)
  and move on. The map's mean is removed; firmware looks up the nearest entry. Two threshold
  settings: 5 counts / 5 counts/s (what users set) and the firmware defaults, 1 count /
  1 count/s. The firmware has no per-point timeout; this adds one of 1 s. The simulator is
  streamed 1 ms at a time and every sample checked; device time is counted to the first
  settled sample of each point (the firmware moves on there), so the chunking costs nothing.
- moteus (``utils/compensate_cogging.py``): run at a constant speed of 2/poles rev/s in each
  direction for ``split_count`` (8) revolutions, where the script's histogram capture gives
  each eighth of the revolution one of those revolutions: position bin b is filled only
  during revolution floor(8 b / bins). Forward and reverse are averaged per bin into 1024
  bins and stored as int8 with ``scale = max|value| / 127`` (``int()`` truncates); firmware
  interpolates linearly. Bin i is played back at its centre (i + 0.5), which is kinder to
  the baseline than indexing it at its edge.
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


# ODrive 0.5 calibration thresholds [counts, counts/s]: what users set, and the firmware's defaults
ODRIVE_BENCH_THRESHOLDS = (5.0, 5.0)
ODRIVE_DEFAULT_THRESHOLDS = (1.0, 1.0)


def odrive_style(device: Device, pos_threshold_counts: float = 5.0, vel_threshold_counts_s: float = 5.0,
                 chunk_s: float = 0.001, timeout_s: float = 1.0) -> BaselineResult:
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
    device_time = _time(device) - t0
    values = np.zeros(ODRIVE_POINTS)
    for index in range(ODRIVE_POINTS):
        target = base + 2 * math.pi * index / ODRIVE_POINTS
        device.command_position(target)
        started = None
        while True:
            chunk = device.stream(chunk_s)
            started = float(chunk["time_s"][0]) - 1.0 / info.loop_rate_hz if started is None else started
            settled = (np.abs(target - chunk["angle_rad"]) <= pos_threshold_counts * rad_per_count) & \
                      (np.abs(chunk["velocity_rad_s"]) <= vel_threshold_counts_s * rad_per_count)
            waited = float(chunk["time_s"][-1]) - started
            if settled.any() or waited >= timeout_s:
                first = int(np.argmax(settled)) if settled.any() else len(chunk) - 1
                device_time += float(chunk["time_s"][first]) - started
                values[index] = device.motor.velocity_integrator  # within one chunk of the settled cycle
                break
    device.disarm()
    values -= values.mean()
    # Nearest-entry lookup, expressed as a table the linear-interpolating firmware plays back
    # identically: each entry repeated so interpolation happens only across entry boundaries
    # (10 sub-samples per entry keeps the steps sharp).
    nearest = np.repeat(values, 10)
    nearest = np.roll(nearest, 5)  # entry i covers [i-0.5, i+0.5) of its spacing
    return BaselineResult(CompensationTable(nearest, info.effort_unit), device_time, ODRIVE_POINTS * 4)


def moteus_style(device: Device, poles: int, electrical_hz: float = 2.0, split_count: int = 8,
                 histogram_bins: int = 4096) -> BaselineResult:
    """moteus compensate_cogging: constant speed both ways, 1024 int8 bins + scale."""
    info = device.info()
    speed = 2 * math.pi * electrical_hz / poles  # rad/s mechanical (the script: 2/poles rev/s)
    revolution_s = 2 * math.pi / speed
    device.set_mode(ControlMode.POSITION)
    device.arm()
    t0 = _time(device)
    per_direction = []
    split = np.arange(histogram_bins) * split_count // histogram_bins  # which capture fills each bin
    for velocity in (-speed, speed):
        here = float(device.read_state()["setpoint_rad"])
        device.command_position(here, velocity)
        device.stream(2.0, rate_hz=1000)  # moteus waits 2 s to reach speed
        samples = device.stream(split_count * revolution_s, rate_hz=1000)
        stop = float(device.read_state()["setpoint_rad"])
        device.command_position(stop)
        device.stream(2.0, rate_hz=1000)
        index = (np.mod(samples["angle_rad"], 2 * math.pi) / (2 * math.pi) * histogram_bins).astype(int)
        index = np.minimum(index, histogram_bins - 1)
        capture = ((samples["time_s"] - samples["time_s"][0]) // revolution_s).astype(int)
        mine = capture == split[index]  # each position only during its own capture revolution
        sums = np.bincount(index[mine], samples["effort"][mine], minlength=histogram_bins)
        counts = np.bincount(index[mine], minlength=histogram_bins)
        per_direction.append((sums, counts))
    device_time = _time(device) - t0
    device.disarm()
    (rs, rc), (fs, fc) = per_direction
    group = histogram_bins // MOTEUS_BINS
    sums = (rs + fs).reshape(MOTEUS_BINS, group).sum(axis=1)
    counts = (rc + fc).reshape(MOTEUS_BINS, group).sum(axis=1)
    average = sums / np.maximum(counts, 1)
    scale = max(abs(average.max()), abs(average.min())) / 127
    scaled = np.trunc(average / scale).astype(np.int8)
    # Bin i averages [i, i+1) of the revolution: its centre is at i + 0.5.
    values = scaled.astype(float) * scale
    centred = np.interp(np.arange(MOTEUS_BINS), np.arange(MOTEUS_BINS) + 0.5, values, period=MOTEUS_BINS)
    return BaselineResult(CompensationTable(centred, info.effort_unit), device_time, MOTEUS_BINS + 4)
