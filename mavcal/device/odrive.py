"""``odrive-can://CHANNEL?node=N&interface=socketcan`` — an ODrive axis over CAN Simple.

Collection needs only what ODrive's public CAN Simple protocol offers: axis state, control
mode, position/velocity/torque inputs, encoder estimates and Iq. CAN Simple has no sample
stream, so :meth:`ODriveCanDevice.stream` polls (RTR) the encoder estimates and Iq in real
time, at the requested rate or as fast as half the bus the URL's ``bitrate`` names carries
(:meth:`~ODriveCanDevice.poll_rate_hz`), and moves a moving position setpoint by sending
Set_Input_Pos at every poll. It has no way to upload a table: ``upload_table`` raises
DeviceUnsupported (``verify`` reports "unsupported"); the ODrive-style exported table is the deliverable.

Options: ``node`` (0..63, default 0), ``interface`` / ``bitrate`` and any other python-can
keyword as for ``can://``; ``cpr`` (the encoder's counts per turn, default 8192) and
``kt`` (Nm/A, needed only for torque commands and feedforward); ``current_limit`` (A,
default 10, what DeviceInfo reports); ``timeout`` (s, default 0.5); ``firmware=0.5|0.6``
to skip detection. Frames follow ODrive's DBC for the detected firmware line: an axis that
answers Get_Version is 0.6 (its version is what DeviceInfo reports), one that does not is
0.5 (no Get_Temperature: the motor temperature is NaN, unknown); error bits are read as
that line defines them. Effort is Iq in A (``Iq_Setpoint``); angles are converted from
turns to radians. A torque feedforward outside Set_Input_Pos's int16 range (±32.767 Nm in
0.001 Nm steps) is an input error, never clamped; note that 0.001 Nm steps are coarse for
a gimbal motor's cogging (order 84 of a 2804 is about 0.002 Nm).
"""

from __future__ import annotations

import math
import threading
import time

import can
import numpy as np

from ..errors import InputError
from ..protocol import odrive_can as cs
from ..protocol.can_codec import frame_bits
from ..protocol.odrive_can import TURN_RAD, Cmd
from .base import Device
from .can import bus_kwargs, open_bus
from .errors import DeviceDisconnected, DeviceError, DeviceFault, DeviceTimeout, DeviceUnsupported
from .registry import DeviceURL
from .values import (
    SAMPLE_DTYPE,
    Capability,
    CompensationTable,
    ControlMode,
    Decimation,
    DeviceInfo,
    Fault,
    Gains,
    cycles_for_rate,
)

OWN_PARAMS = {"node", "cpr", "kt", "current_limit", "timeout", "firmware"}
MAX_POLL_HZ = 1000.0  # each poll is two RTR round trips
DEFAULT_POLL_HZ = 200.0  # on a bus whose bitrate the URL does not name
# a stream polls as fast as half the bus carries: two requests (RTR), their answers and the setpoint
BUS_SHARE = 0.5
POLL_BITS = 2 * frame_bits(0) + 3 * frame_bits(8)
VERSION_WAIT_S = 0.2  # a 0.6 axis answers Get_Version at once; silence means 0.5
ARM_WAIT_S = 2.0  # entering closed-loop control may take a while (calibration checks)
_CONTROL = {ControlMode.POSITION: cs.ControlMode.POSITION, ControlMode.VELOCITY: cs.ControlMode.VELOCITY,
            ControlMode.EFFORT: cs.ControlMode.TORQUE}


class ODriveCanDevice(Device):
    scheme = "odrive-can"

    def __init__(self, bus_options: dict, node: int = 0, cpr: int = 8192, kt_nm_per_a: float | None = None,
                 current_limit_a: float = 10.0, timeout_s: float = 0.5, firmware: str | None = None,
                 description: str | None = None):
        self.bus_options = bus_options
        self.node = node
        self.cpr = cpr
        self.kt_nm_per_a = kt_nm_per_a
        self.current_limit_a = current_limit_a
        self.timeout_s = timeout_s
        self.firmware = firmware  # "0.5" or "0.6": which DBC the frames follow (None: detect on open)
        self.firmware_version = "unknown"
        self.description = description or f"odrive-can node {node}"
        self._bus: can.BusABC | None = None
        self._lock = threading.Lock()
        self._mode = ControlMode.IDLE
        self._gains: Gains | None = None
        self._latest: dict[Cmd, tuple] = {}
        self._fresh: set[Cmd] = set()
        self._arrived: dict[Cmd, float] = {}  # when each message's latest payload arrived [monotonic s]
        self._states_seen: set[int] = set()  # axis states in the heartbeats since arm() asked for closed loop
        self._setpoint = (0.0, 0.0, 0.0, 0.0)  # (angle rad, velocity rad/s, effort ff A, since monotonic s)
        self._t0 = 0.0

    @classmethod
    def from_url(cls, url: DeviceURL) -> ODriveCanDevice:
        node = url.number("node", int, 0, minimum=0)
        if node > cs.NODE_MAX:
            raise InputError(f"device URL {url.text!r}: node must be 0..{cs.NODE_MAX}")
        # odrive-can://CHANNEL?interface=I: the same python-can keywords as can://I/CHANNEL
        interface = url.params.get("interface", "")
        target = DeviceURL(url.text, url.scheme, f"{interface}/{url.target}",
                           {k: v for k, v in url.params.items() if k != "interface"})
        kwargs = bus_kwargs(target, OWN_PARAMS)
        kwargs.setdefault("can_filters", [{"can_id": node << 5, "can_mask": 0x7E0, "extended": False}])
        kt = url.number("kt", float, None, minimum=0.0)
        firmware = url.params.get("firmware")
        if firmware is not None and firmware not in cs.FIRMWARES:
            raise InputError(f"device URL {url.text!r}: firmware must be one of {', '.join(cs.FIRMWARES)}")
        return cls(kwargs, node=node, cpr=url.number("cpr", int, 8192, minimum=4), kt_nm_per_a=kt,
                   current_limit_a=url.number("current_limit", float, 10.0, minimum=0.0),
                   timeout_s=url.number("timeout", float, 0.5, minimum=0.001), firmware=firmware,
                   description=url.text)

    # --- link -------------------------------------------------------------------------
    def open(self) -> None:
        if self._bus is not None:
            return
        self._bus = open_bus(self.bus_options, self.description)
        try:
            self._t0 = time.monotonic()
            self._query(Cmd.HEARTBEAT)  # is the axis there at all?
            self._detect_firmware()
        except BaseException:
            self.close()
            raise
        # keep the axis watchdog fed while the host is alive: ask for a heartbeat every 100 ms
        self._start_keepalive(0.1, lambda: self._send(Cmd.HEARTBEAT, remote=True))

    def close(self) -> None:
        self._stop_keepalive()
        if self._bus is not None:
            bus, self._bus = self._bus, None
            try:
                bus.shutdown()
            except (can.CanError, OSError):
                pass

    def _detect_firmware(self) -> None:
        """Get_Version answers on 0.6 (the version it reports is DeviceInfo's firmware); 0.5 has none."""
        if self.firmware == "0.5":
            return
        try:
            self._query(Cmd.GET_VERSION, timeout_s=self.timeout_s if self.firmware else VERSION_WAIT_S)
        except DeviceTimeout:
            if self.firmware == "0.6":
                raise
            self.firmware = "0.5"
            self.firmware_version = "0.5 (no Get_Version)"
            return
        self.firmware = "0.6"
        protocol, hw_major, hw_minor, hw_variant, major, minor, revision, unreleased = self._latest[Cmd.GET_VERSION]
        self.firmware_version = (f"{major}.{minor}.{revision}{'-dev' if unreleased else ''} "
                                 f"(hardware {hw_major}.{hw_minor}-{hw_variant}, CAN protocol {protocol})")

    def _live(self) -> can.BusABC:
        if self._bus is None:
            raise DeviceDisconnected(f"{self.description}: not connected (open the device first)")
        return self._bus

    def _send(self, cmd: Cmd, *values, remote: bool = False) -> None:
        bus = self._live()
        shape = cs.layout(cmd, self.firmware or "0.6")
        data = b"" if remote else shape.pack(*values)
        frame = can.Message(arbitration_id=cs.frame_id(self.node, cmd), data=data, is_extended_id=False,
                            is_remote_frame=remote, dlc=shape.size)
        try:
            with self._lock:
                bus.send(frame, timeout=1.0)
        except (can.CanError, OSError) as exc:
            raise DeviceDisconnected(f"{self.description}: CAN send failed ({exc})") from None

    def _pump(self, timeout_s: float) -> None:
        """Receive for up to ``timeout_s`` (returns early once a frame arrived), keeping the latest
        payload of each message; a heartbeat carrying an axis error raises DeviceFault."""
        try:
            frame = self._live().recv(timeout_s)
        except (can.CanError, OSError) as exc:
            raise DeviceDisconnected(f"{self.description}: CAN bus error ({exc})") from None
        while frame is not None:
            node, cmd_id = cs.split_id(frame.arbitration_id)
            shapes = cs.LAYOUTS[self.firmware or "0.6"]
            if node == self.node and not frame.is_remote_frame and not frame.is_extended_id \
                    and cmd_id in cs.Cmd._value2member_map_ and Cmd(cmd_id) in shapes:
                cmd = Cmd(cmd_id)
                if len(frame.data) >= shapes[cmd].size:
                    self._latest[cmd] = shapes[cmd].unpack(bytes(frame.data[: shapes[cmd].size]))
                    self._arrived[cmd] = time.monotonic()
                    self._fresh.add(cmd)
                    if cmd is Cmd.HEARTBEAT:
                        self._states_seen.add(self._latest[cmd][1])
            frame = self._live().recv(0)

    def _query(self, *cmds: Cmd, timeout_s: float | None = None) -> None:
        """RTR-request ``cmds`` and wait until each has answered (or DeviceTimeout)."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        for cmd in cmds:
            self._fresh.discard(cmd)
            self._send(cmd, remote=True)
        deadline = time.monotonic() + timeout_s
        while not all(cmd in self._fresh for cmd in cmds):
            left = deadline - time.monotonic()
            if left <= 0:
                missing = ", ".join(c.name for c in cmds if c not in self._fresh)
                raise DeviceTimeout(f"{self.description}: no answer to {missing} within {timeout_s:g} s")
            self._pump(left)

    def _axis_faults(self) -> Fault:
        return cs.axis_faults(self._latest.get(Cmd.HEARTBEAT, (0,))[0], self.firmware or "0.6")

    # --- Device interface -------------------------------------------------------------
    def info(self) -> DeviceInfo:
        self._live()
        return DeviceInfo(vendor="ODrive Robotics", model="ODrive axis (CAN Simple)", firmware=self.firmware_version,
                          serial_number=f"can-node-{self.node}", cpr=self.cpr, effort_unit="A", loop_rate_hz=8000.0,
                          capabilities=frozenset({Capability.POSITION, Capability.VELOCITY, Capability.EFFORT,
                                                  Capability.GAINS, Capability.STREAM}),
                          effort_limit=self.current_limit_a)

    def arm(self) -> None:
        self._query(Cmd.HEARTBEAT, Cmd.GET_ENCODER_ESTIMATES)
        if self._axis_faults():
            raise DeviceFault(self._axis_faults(), "cannot arm: clear the axis error first")
        if self._mode is ControlMode.POSITION:
            here = self._latest[Cmd.GET_ENCODER_ESTIMATES][0] * TURN_RAD
            self._setpoint = (here, 0.0, 0.0, time.monotonic())
            self._send(Cmd.SET_INPUT_POS, here / TURN_RAD, 0, 0)
        self._states_seen.clear()
        self._send(Cmd.SET_AXIS_STATE, int(cs.AxisState.CLOSED_LOOP_CONTROL))
        deadline = time.monotonic() + max(self.timeout_s, ARM_WAIT_S)
        while cs.AxisState.CLOSED_LOOP_CONTROL not in self._states_seen:  # in any heartbeat since
            self._query(Cmd.HEARTBEAT)
            if self._axis_faults():
                raise DeviceFault(self._axis_faults(), "the axis refused closed-loop control")
            if time.monotonic() > deadline:
                raise DeviceTimeout(f"{self.description}: the axis did not enter closed-loop control")

    def disarm(self) -> None:
        """Request IDLE and wait for a heartbeat that reports it (a request on the bus is not yet
        a de-energized axis); with the link gone or no such heartbeat within the timeout, stop
        feeding the watchdog instead, which disarms an axis that runs one. Never raises."""
        if self._bus is None:
            return
        try:
            self._send(Cmd.SET_AXIS_STATE, int(cs.AxisState.IDLE))
            deadline = time.monotonic() + self.timeout_s
            while True:
                self._query(Cmd.HEARTBEAT, timeout_s=max(deadline - time.monotonic(), 0.0))
                if self._latest[Cmd.HEARTBEAT][1] == cs.AxisState.IDLE:
                    return
                if time.monotonic() > deadline:
                    raise DeviceTimeout(f"{self.description}: the axis did not report IDLE")
        except DeviceError:
            self._stop_keepalive()

    def set_mode(self, mode: ControlMode) -> None:
        self._mode = mode
        if mode is ControlMode.IDLE:
            self.disarm()
            return
        self._send(Cmd.SET_CONTROLLER_MODE, int(_CONTROL[mode]), cs.INPUT_MODE_PASSTHROUGH)

    def set_gains(self, gains: Gains) -> None:
        kt = self._kt("gains")
        self._send(Cmd.SET_POS_GAIN, gains.pos_gain_per_s)
        # ODrive's velocity gains are Nm per turn/s; mavcal's are A per rad/s.
        self._send(Cmd.SET_VEL_GAINS, gains.vel_gain * kt * TURN_RAD, gains.vel_integrator_gain * kt * TURN_RAD)
        self._gains = gains

    def gains(self) -> Gains:
        if self._gains is None:
            raise DeviceUnsupported("ODrive CAN Simple cannot read gains back: set them first")
        return self._gains

    def _kt(self, what: str) -> float:
        if not self.kt_nm_per_a:
            raise InputError(f"{self.description}: {what} over ODrive need the torque constant: add kt=<Nm/A> to the URL")
        return self.kt_nm_per_a

    def command_position(self, angle_rad: float, velocity_rad_s: float = 0.0, effort_ff: float = 0.0) -> None:
        torque_ff = effort_ff * self._kt("effort feedforward") if effort_ff else 0.0
        try:  # checked before anything is sent
            cs.feedforward_i16(velocity_rad_s / TURN_RAD, "velocity feedforward [turns/s]")
            cs.feedforward_i16(torque_ff, "torque feedforward [Nm]")
        except ValueError as exc:
            raise InputError(f"{self.description}: {exc}") from None
        self._setpoint = (float(angle_rad), float(velocity_rad_s), torque_ff, time.monotonic())
        self._send_setpoint(time.monotonic())

    def _send_setpoint(self, now: float) -> float:
        angle, velocity, torque_ff, since = self._setpoint
        target = angle + velocity * (now - since)
        self._send(Cmd.SET_INPUT_POS, target / TURN_RAD, cs.feedforward_i16(velocity / TURN_RAD, "velocity feedforward"),
                   cs.feedforward_i16(torque_ff, "torque feedforward"))
        return target

    def command_velocity(self, velocity_rad_s: float) -> None:
        self._send(Cmd.SET_INPUT_VEL, velocity_rad_s / TURN_RAD, 0.0)

    def command_effort(self, effort: float) -> None:
        self._send(Cmd.SET_INPUT_TORQUE, effort * self._kt("torque commands"))

    def _slow_readings(self) -> None:
        """Bus voltage and motor temperature: read once per call, not per sample."""
        self._query(Cmd.GET_BUS_VOLTAGE_CURRENT, *((Cmd.GET_TEMPERATURE,) if self.firmware == "0.6" else ()))

    def read_state(self) -> np.void:
        self._slow_readings()
        record = self._sample(self._setpoint[0])
        if record["faults"]:
            raise DeviceFault(Fault(int(record["faults"])), samples=np.array([record], SAMPLE_DTYPE))
        return record

    def _sample(self, setpoint_rad: float) -> np.void:
        self._query(Cmd.GET_ENCODER_ESTIMATES, Cmd.GET_IQ)
        pos, vel = self._latest[Cmd.GET_ENCODER_ESTIMATES]
        iq_setpoint, iq_measured = self._latest[Cmd.GET_IQ]
        record = np.zeros((), SAMPLE_DTYPE)
        # the angle's time: when its answer arrived, not after the next one's (the fit differentiates
        # it on these times; the Iq answer's wait made them jitter by 12 % of a poll at 125 kbit/s)
        record["time_s"] = self._arrived[Cmd.GET_ENCODER_ESTIMATES] - self._t0
        record["angle_rad"] = pos * TURN_RAD
        record["velocity_rad_s"] = vel * TURN_RAD
        record["effort"] = iq_setpoint
        record["current_a"] = iq_measured
        record["bus_voltage_v"] = self._latest.get(Cmd.GET_BUS_VOLTAGE_CURRENT, (math.nan,))[0]
        record["temperature_c"] = self._latest.get(Cmd.GET_TEMPERATURE, (math.nan, math.nan))[1]
        record["faults"] = int(self._axis_faults())
        record["setpoint_rad"] = setpoint_rad
        return record

    def poll_rate_hz(self, rate_hz: float | None) -> float:
        """The rate [Hz] :meth:`stream` polls at for a requested ``rate_hz`` (None: as fast as it
        may): at most what keeps the polls within BUS_SHARE of the bitrate the URL names (971 Hz at
        1 Mbit/s, 121 Hz at 125 kbit/s) and MAX_POLL_HZ. Where it names none, DEFAULT_POLL_HZ unless
        asked for more: socketcan sets the bitrate outside the URL, and ODrive's default is 250 kbit/s,
        which 971 polls a second would fill. A sample is one poll's: at 200 Hz on a 1 Mbit/s bus a
        real-time gbm2804 calibration took two passes to a model error of 1.9 %, at this rate (690
        polls/s there, the round trips' pace) one pass to 1.3 %."""
        bitrate = float(self.bus_options["bitrate"]) if "bitrate" in self.bus_options else None
        limit = min(MAX_POLL_HZ, BUS_SHARE * bitrate / POLL_BITS) if bitrate else MAX_POLL_HZ
        return min(rate_hz, limit) if rate_hz else (limit if bitrate else DEFAULT_POLL_HZ)

    def decimation(self, rate_hz: float | None) -> Decimation:
        """One sample per poll (:meth:`poll_rate_hz`), the values of the cycle it reads (no mean)."""
        loop = self.info().loop_rate_hz
        return Decimation(cycles_for_rate(loop, self.poll_rate_hz(rate_hz)), False, loop)

    def stream(self, duration_s: float, rate_hz: float | None = None) -> np.ndarray:
        """Poll for ``duration_s`` of wall-clock time at :meth:`poll_rate_hz` (fewer if the round
        trips are slower), moving the position setpoint."""
        period = 1.0 / self.poll_rate_hz(rate_hz)
        self._slow_readings()
        records = []
        start = time.monotonic()
        end = start + max(duration_s, period)
        tick = start
        while time.monotonic() < end or not records:
            tick += period
            while (left := min(tick, end) - time.monotonic()) > 0:
                self._pump(left)
            setpoint = self._setpoint[0]
            if self._mode is ControlMode.POSITION and self._setpoint[1]:
                setpoint = self._send_setpoint(time.monotonic())
            records.append(self._sample(setpoint))
            if records[-1]["faults"]:
                raise DeviceFault(Fault(int(records[-1]["faults"])), samples=np.array(records, SAMPLE_DTYPE))
            tick = max(tick, time.monotonic() - period)  # behind schedule: do not burst to catch up
        return np.array(records, SAMPLE_DTYPE)

    # --- compensation: not in CAN Simple ----------------------------------------------
    def upload_table(self, table: CompensationTable) -> None:
        raise DeviceUnsupported("ODrive CAN Simple has no compensation table upload: export an ODrive-style "
                                "table (mavcal export-table --format odrive) and load it with odrivetool")

    def set_compensation(self, enabled: bool) -> None:
        raise DeviceUnsupported("ODrive CAN Simple cannot switch anticogging compensation")

    def compensation(self) -> tuple[CompensationTable | None, bool]:
        return None, False

    def clear_faults(self) -> None:
        self._send(Cmd.CLEAR_ERRORS, *((0,) if self.firmware == "0.6" else ()))
        self._latest.pop(Cmd.HEARTBEAT, None)
