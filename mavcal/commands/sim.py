"""``mavcal sim``: the built-in motor + driver simulator."""

from __future__ import annotations

import json
import math

import click
import numpy as np

from ..device import ControlMode, open_device
from ..errors import InputError
from ..motion import move_to
from .options import json_option


@click.group(name="sim")
def command() -> None:
    """Run the built-in physics simulator of a motor and its driver.

    \b
    Example:
      mavcal sim run --profile gbm2804 --points 4
    """


_PROFILE = click.option("--profile", default="gbm2804", show_default=True, metavar="NAME|PATH",
                        help="Profile to simulate: shipped name or file (needs a [sim] section).")
_UNIT = click.option("--unit", default=0, show_default=True, type=click.IntRange(min=0),
                     help="Which simulated unit (its serial number and manufacturing spread).")
_SEED = click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="Noise seed.")


@command.command(name="run")
@_PROFILE
@_UNIT
@_SEED
@click.option("--points", default=8, show_default=True, type=click.IntRange(1, 360), help="Angles to hold.")
@click.option("--dwell", default=0.5, show_default=True, type=click.FloatRange(min=0.05),
              help="Time at each angle [s].")
@json_option
def run(profile: str, unit: int, seed: int, points: int, dwell: float, as_json: bool) -> None:
    """Hold the simulated motor at a few angles and print its holding effort.

    The effort is the controller's output once the rotor has settled, averaged over the
    second half of each dwell; the true cogging + load effort of the unit is printed beside it.

    \b
    Example:
      mavcal sim run --profile drone1306 --unit 3 --points 12
    """
    rows = []
    with open_device(f"sim://{profile}?unit={unit}&seed={seed}") as device:
        info = device.info()
        truth = device.motor.truth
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
            rows.append({"setpoint_rad": target, "angle_rad": angle, "effort": float(held["effort"].mean()),
                         "effort_std": float(held["effort"].std()),
                         "true_effort": float(truth.holding_effort_in_encoder_frame(angle))})
        device.disarm()
        simulated_s = float(samples["time_s"][-1])
    if as_json:
        click.echo(json.dumps({"device": info.as_dict(), "effort_unit": info.effort_unit, "holds": rows,
                               "simulated_time_s": simulated_s}, indent=2))
        return
    click.echo(f"{info.model}  serial {info.serial_number}  cpr {info.cpr}  loop {info.loop_rate_hz:g} Hz")
    click.echo(f"{'setpoint [rad]':>14} {'measured [rad]':>14} {'effort [' + info.effort_unit + ']':>12} "
               f"{'std':>9} {'true [' + info.effort_unit + ']':>10}")
    for r in rows:
        click.echo(f"{r['setpoint_rad']:14.4f} {r['angle_rad']:14.4f} {r['effort']:12.5f} "
                   f"{r['effort_std']:9.5f} {r['true_effort']:10.5f}")
    click.echo(f"simulated time {simulated_s:.2f} s; motor disarmed")


@command.command(name="serve")
@_PROFILE
@_UNIT
@_SEED
@click.option("--serial", "serial_line", is_flag=True, help="Serve serial protocol v1 on a new pseudo-terminal.")
@click.option("--socket", "socket_port", type=click.IntRange(0, 65535), default=None,
              help="With --serial: listen on socket://127.0.0.1:PORT instead of a pty (0 = any free port).")
@click.option("--can", "can_interface", metavar="INTERFACE", default=None,
              help="Serve CAN protocol v1 on a python-can interface; 'slcan' without --channel emulates "
                   "an slcan adapter on a new pseudo-terminal.")
@click.option("--channel", default=None, help="With --can: the python-can channel [default: a new pty for slcan].")
@click.option("--bitrate", default=1_000_000, show_default=True, type=click.IntRange(min=1),
              help="With --can: bit/s (with --pace, the modelled bus rate).")
@click.option("--baud", default=921600, show_default=True, type=click.IntRange(min=300),
              help="With --serial: the line rate modelled with --pace (8N1: baud/10 bytes/s).")
@click.option("--protocol", "protocol_version", default=2, show_default=True, type=click.IntRange(1, 2),
              help="Newest protocol revision the simulated device speaks (1: no MOVE, no averaging).")
@click.option("--node", default=1, show_default=True, type=click.IntRange(1, 31), help="With --can: node id.")
@click.option("--odrive", is_flag=True, help="With --can: speak ODrive CAN Simple instead of mavcal CAN v1.")
@click.option("--pace", "speed", type=click.FloatRange(min=0.0, min_open=True), default=None, metavar="PACE",
              help="Run the simulated clock continuously at PACE x real time (1 = real time), with the "
                   "line's rate and a bounded TX queue modelled (samples that do not fit are dropped). "
                   "Default: lockstep, the clock runs only while a stream or state request does.")
@click.option("--watchdog", default=1.0, show_default=True, type=click.FloatRange(min=0.05),
              help="Host silence after which the device disarms itself [s].")
@json_option
def serve(profile: str, unit: int, seed: int, serial_line: bool, socket_port: int | None, can_interface: str | None,
          channel: str | None, bitrate: int, baud: int, protocol_version: int, node: int, odrive: bool,
          speed: float | None, watchdog: float, as_json: bool) -> None:
    """Run the simulator behind a real transport until Ctrl-C.

    Prints the device URL to use (e.g. serial:///dev/pts/4) on the first line of stdout
    (with --json: {"url": ...}).

    \b
    Example:
      mavcal sim serve --serial --socket 5000     # then: --device serial://socket://127.0.0.1:5000
    """
    from ..sim.servers import open_server

    if serial_line == (can_interface is not None):
        raise InputError("choose one transport: --serial or --can INTERFACE")
    if socket_port is not None and not serial_line:
        raise InputError("--socket goes with --serial")
    if odrive and can_interface is None:
        raise InputError("--odrive goes with --can")
    with open_server(profile, unit=unit, seed=seed, serial=serial_line, socket_port=socket_port,
                     can_interface=can_interface, channel=channel, bitrate=bitrate, node=node, odrive=odrive,
                     speed=speed, watchdog_s=watchdog, baud=baud, protocol_version=protocol_version) as server:
        click.echo(json.dumps({"url": server.url}) if as_json else server.url)
        pacing = "lockstep" if speed is None else f"{speed:g}x real time"
        click.echo(f"mavcal sim serve: {profile} unit {unit} seed {seed}, {pacing}; Ctrl-C stops", err=True)
        server.serve_forever()
