"""Build a simulator server for a transport: what ``mavcal sim serve`` and tests start.

:func:`open_server` draws the motor, wraps it in the firmware for the chosen protocol and
opens the transport; the returned :class:`~mavcal.sim.transport.SimServer` knows the URL a host
opens (``serial:///dev/pts/N``, ``serial://socket://127.0.0.1:P``, ``can://slcan//dev/pts/N?...``).
"""

from __future__ import annotations

from ..errors import InputError
from ..profiles import load_profile
from ..protocol.messages import PROTOCOL_VERSION
from .motor import SimMotor
from .server import SimFirmware
from .transport import SimServer

DEFAULT_BAUD = 921600


def open_server(profile: str = "gbm2804", unit: int = 0, seed: int = 0, *, serial: bool = False,
                socket_port: int | None = None, can_interface: str | None = None, channel: str | None = None,
                bitrate: int = 1_000_000, node: int = 1, odrive: bool = False, speed: float | None = None,
                watchdog_s: float = 1.0, baud: int = DEFAULT_BAUD, protocol_version: int = PROTOCOL_VERSION) -> SimServer:
    """A server (not yet running: call ``start()`` or ``serve_forever()``) for one simulated unit.

    ``speed=None`` is lockstep (deterministic; see :mod:`mavcal.sim.server`), else the clock
    runs at ``speed`` x real time and the line is modelled at ``baud`` (serial) or
    ``bitrate`` (CAN). ``protocol_version=1`` serves a v1 device (no MOVE, no boxcar).
    """
    motor = SimMotor(load_profile(profile), unit=unit, seed=seed)
    firmware = SimFirmware(motor, speed=speed, watchdog_s=watchdog_s, protocol_version=protocol_version)
    if serial:
        from .server_serial import PtyTransport, SocketTransport, serial_line

        line = None if speed is None else serial_line(baud)
        query = "" if baud == DEFAULT_BAUD else f"?baud={baud}"
        if socket_port is None:
            transport = PtyTransport(line)
            url = f"serial://{transport.path}{query}"
        else:
            transport = SocketTransport(socket_port, line=line)
            url = f"serial://{transport.url}{query}"
        return SimServer(firmware, transport, url)
    if can_interface is None:
        raise InputError("choose a transport: serial or a CAN interface")
    from ..device.can import open_bus
    from .server_can import SlcanPty

    options = f"bitrate={bitrate}"
    if can_interface == "slcan" and channel is None:
        bus = SlcanPty()
        channel = bus.path
        options += "&sleep_after_open=0"
    else:
        kwargs = {"interface": can_interface, "bitrate": bitrate}
        if channel is not None:
            kwargs["channel"] = channel
        bus = open_bus(kwargs, f"CAN interface {can_interface}")
    if odrive:
        from .server_odrive import ODriveSimFirmware, RawCanTransport

        # the simulated motor's encoder and torque constant, as a real axis's URL would name them
        motor_options = f"cpr={motor.profile.encoder.cpr}" + (
            f"&kt={motor.profile.motor.kt_nm_per_a:g}" if motor.profile.motor.kt_nm_per_a else "")
        url = f"odrive-can://{channel or ''}?node={node}&interface={can_interface}&{motor_options}&{options}"
        return SimServer(ODriveSimFirmware(motor, node=node, speed=speed, watchdog_s=watchdog_s),
                         RawCanTransport(bus), url)
    from .server_can import CanTransport, can_line

    url = f"can://{can_interface}/{channel or ''}?node={node}&{options}"
    line = None if speed is None else can_line(bitrate)
    return SimServer(firmware, CanTransport(bus, node, line=line), url)
