"""``mavcal sim``: the built-in motor + driver simulator."""

from __future__ import annotations

import math

import click
import numpy as np

from ..device import ControlMode, open_device
from ..motion import move_to


@click.group(name="sim")
def command() -> None:
    """Run the built-in physics simulator of a motor and its driver."""


@command.command(name="run")
@click.option("--profile", default="gbm2804", show_default=True, help="Shipped profile name or profile file.")
@click.option("--unit", default=0, show_default=True, type=click.IntRange(min=0), help="Which simulated unit.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="Noise seed.")
@click.option("--points", default=8, show_default=True, type=click.IntRange(1, 360), help="Angles to hold.")
@click.option("--dwell", default=0.5, show_default=True, type=click.FloatRange(min=0.05), help="Seconds per angle.")
def run(profile: str, unit: int, seed: int, points: int, dwell: float) -> None:
    """Hold the simulated motor at a few angles and print its holding effort.

    The effort is the controller's output once the rotor has settled, averaged over the
    second half of each dwell; the true cogging + load effort of the unit is printed beside it.
    """
    with open_device(f"sim://{profile}?unit={unit}&seed={seed}") as device:
        info = device.info()
        truth = device.motor.truth
        click.echo(f"{info.model}  serial {info.serial_number}  cpr {info.cpr}  loop {info.loop_rate_hz:g} Hz")
        click.echo(f"{'setpoint [rad]':>14} {'measured [rad]':>14} {'effort [' + info.effort_unit + ']':>12} "
                   f"{'std':>9} {'true [' + info.effort_unit + ']':>10}")
        device.set_mode(ControlMode.POSITION)
        device.arm()
        start = float(device.read_state()["angle_rad"])
        target = start
        for i in range(points):
            previous, target = target, start + 2.0 * math.pi * i / points
            move_to(device, previous, target, speed_rad_s=2.0)
            samples = device.stream(dwell, rate_hz=1000.0)
            held = samples[len(samples) // 2 :]
            angle = float(np.mean(held["angle_rad"]))
            true = float(truth.holding_effort_in_encoder_frame(angle))
            click.echo(f"{target:14.4f} {angle:14.4f} {held['effort'].mean():12.5f} "
                       f"{held['effort'].std():9.5f} {true:10.5f}")
        device.disarm()
        click.echo(f"simulated time {samples['time_s'][-1]:.2f} s; motor disarmed")
