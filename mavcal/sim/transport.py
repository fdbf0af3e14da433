"""The device end of a simulated link: what any simulated firmware is served over.

A firmware (:class:`~mavcal.sim.server.SimFirmware` for mavcal's protocol,
:class:`~mavcal.sim.server_odrive.ODriveSimFirmware` for ODrive's CAN protocol) answers
messages; a :class:`FirmwareTransport` (serial, CAN; :mod:`.server_serial`, :mod:`.server_can`)
carries them. :func:`serve` joins the two until stopped, :class:`SimServer` runs that on a
thread and disarms the motor when it ends.
"""

from __future__ import annotations

import abc
import threading
from dataclasses import dataclass

from ..protocol.messages import DeviceMessage, HostMessage


@dataclass
class Malformed:
    """A host frame that arrived intact but does not parse: answered with BAD_REQUEST."""

    tag: int
    command: int
    reason: str


class FirmwareTransport(abc.ABC):
    """The device end of a link: decoded host messages in, device messages out."""

    @abc.abstractmethod
    def receive(self, timeout_s: float) -> HostMessage | Malformed | None: ...

    @abc.abstractmethod
    def send(self, messages: list[DeviceMessage]) -> None: ...

    def pump(self) -> None:
        """Put on the line what its rate lets go by now (transports with a :class:`LineModel`)."""

    def close(self) -> None:
        pass


def serve(firmware, transport: FirmwareTransport, stop: threading.Event) -> None:
    """Run ``firmware`` (``handle``/``poll``/``idle_timeout_s``) over ``transport`` until ``stop``."""
    transport.send(firmware.startup())
    while not stop.is_set():
        message = transport.receive(firmware.idle_timeout_s())
        out = firmware.handle(message) if message is not None else []
        out += firmware.poll()
        if out:
            transport.send(out)
        transport.pump()


class SimServer:
    """A firmware served over a transport, on this thread (:meth:`serve_forever`) or a daemon
    thread (:meth:`start`). Leaving it (or :meth:`stop`) closes the transport and disarms."""

    def __init__(self, firmware, transport: FirmwareTransport, url: str):
        self.firmware = firmware
        self.transport = transport
        self.url = url  # what a host passes to open_device
        self.error: BaseException | None = None  # what ended a background server early
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def serve_forever(self) -> None:
        serve(self.firmware, self.transport, self._stop)

    def _run(self) -> None:
        try:
            self.serve_forever()
        except BaseException as exc:  # surfaced to the owner through .error
            self.error = exc

    def start(self) -> SimServer:
        self._thread = threading.Thread(target=self._run, name=f"mavcal sim server {self.url}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.firmware.motor.disarm()
        self.transport.close()

    def __enter__(self) -> SimServer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
