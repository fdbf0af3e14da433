"""Simulator speed: simulated seconds per wall-clock second, per shipped profile.

Runs each profile's simulated motor at its firmware loop rate through a calibration-like
workload (position holds, then a slow velocity sweep, sampled at the full loop rate) on one
core, after the JIT has compiled. Target: >= 50x real time.

    python bench/simulator.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import math
import time

from mavcal.device import ControlMode, open_device
from mavcal.profiles import shipped_profiles


def workload(url: str, sim_seconds: float) -> tuple[float, float, int]:
    """Returns (simulated s, wall s, samples) for holds + a sweep lasting ``sim_seconds``."""
    with open_device(url) as device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        loop_hz = device.info().loop_rate_hz
        start = float(device.read_state()["angle_rad"])
        t0_sim = float(device.read_state()["time_s"])
        samples = 0
        wall = time.perf_counter()
        half = sim_seconds / 2
        points = int(half / 0.05)
        for i in range(points):  # holds: small steps, 50 ms each, streamed in 10 ms blocks
            device.command_position(start + 2 * math.pi * i / 4096)
            for _ in range(5):
                samples += device.stream(0.01).size
        here = float(device.read_state()["angle_rad"])
        device.command_position(here, 1.0)  # sweep at 1 rad/s
        for _ in range(int(half / 0.1)):
            samples += device.stream(0.1).size
        wall = time.perf_counter() - wall
        sim = float(device.read_state()["time_s"]) - t0_sim
    assert samples >= 0.99 * sim * loop_hz
    return sim, wall, samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per profile")
    args = parser.parse_args()
    compile_wall = time.perf_counter()
    workload("sim://gbm2804", 0.2)  # JIT warm-up (cached on disk after the first run)
    compile_wall = time.perf_counter() - compile_wall
    print(f"warm-up (JIT load or compile): {compile_wall:.2f} s wall\n")
    print("| profile | loop rate [Hz] | simulated [s] | wall [s] | samples | real-time factor |")
    print("|---|---:|---:|---:|---:|---:|")
    for name in shipped_profiles():
        with open_device(f"sim://{name}") as device:
            loop = device.info().loop_rate_hz
        sim, wall, samples = workload(f"sim://{name}", args.seconds)
        print(f"| {name} | {loop:.0f} | {sim:.1f} | {wall:.2f} | {samples} | {sim / wall:.0f}x |")


if __name__ == "__main__":
    main()
