"""The simulator speaking ODrive CAN Simple, as one ODrive axis on a CAN bus (for tests).

Like an ODrive it sends a heartbeat every 100 ms and encoder estimates every 10 ms, answers
RTR reads, and runs in real time (or ``speed`` x real time): CAN Simple has no stream
request, so there is no lockstep. Its watchdog disarms the axis (axis error
WATCHDOG_TIMER_EXPIRED) when the host is silent. Differences from a real ODrive: the
Set_Input_Pos velocity feedforward is not applied (the host moves the setpoint itself),
torques are converted to current with the unit's true torque constant.
"""

from __future__ import annotations

import time

import can

from ..protocol import odrive_can as cs
from ..protocol.odrive_can import TURN_RAD, Cmd
from . import kernel as k
from .motor import SimMotor
from .pacing import Pacer
from .transport import FirmwareTransport

HEARTBEAT_S = 0.1
ENCODER_S = 0.01
_KERNEL_MODES = {cs.ControlMode.TORQUE: k.MODE_EFFORT, cs.ControlMode.VELOCITY: k.MODE_VELOCITY,
                 cs.ControlMode.POSITION: k.MODE_POSITION}


class RawCanTransport(FirmwareTransport):
    """Standard-id data and remote frames in and out of a python-can bus, undecoded."""

    def __init__(self, bus):
        self.bus = bus

    def receive(self, timeout_s: float) -> can.Message | None:
        frame = self.bus.recv(timeout_s)
        return frame if frame is not None and not frame.is_extended_id and not frame.is_error_frame else None

    def send(self, messages: list[can.Message]) -> None:
        for message in messages:
            self.bus.send(message)

    def close(self) -> None:
        self.bus.shutdown()


# Kernel faults -> axis error bits, per firmware line (0.5: MOTOR_FAILED, OVER_TEMP, CONTROLLER_FAILED;
# 0.6: CURRENT_LIMIT_VIOLATION, MOTOR_OVER_TEMP, POSITION_LIMIT_VIOLATION).
_KERNEL_FAULT_BITS = {
    "0.5": {k.FAULT_OVERCURRENT: 0x40, k.FAULT_OVERTEMPERATURE: 0x40000, k.FAULT_POSITION_ERROR: 0x200},
    "0.6": {k.FAULT_OVERCURRENT: 0x1000, k.FAULT_OVERTEMPERATURE: 0x2000, k.FAULT_POSITION_ERROR: 0x10000},
}
SIM_VERSION = (0, 6, 10)  # what Get_Version reports on the 0.6 line


class ODriveSimFirmware:
    """One simulated ODrive axis; the same handle/poll/idle_timeout_s shape as SimFirmware.
    ``firmware`` picks the CAN Simple line it speaks ("0.5": no Get_Version, no Get_Temperature,
    0.5's error bits)."""

    def __init__(self, motor: SimMotor, node: int = 0, speed: float | None = 1.0, watchdog_s: float = 1.0,
                 clock=time.monotonic, firmware: str = "0.6"):
        self.motor = motor
        self.node = node
        self.firmware = firmware
        self._layouts = cs.LAYOUTS[firmware]
        self.speed = 1.0 if speed is None else speed  # no lockstep in CAN Simple
        self.watchdog_s = watchdog_s
        self._clock = clock
        self.axis_error = 0
        self._mode = k.MODE_POSITION
        self._heard = clock()
        self._pacer = Pacer(motor, self.speed, clock())
        self._next_heartbeat = self._next_encoder = clock()

    def startup(self) -> list[can.Message]:
        return [self._heartbeat()]

    def idle_timeout_s(self) -> float:
        return 0.002

    def _frame(self, cmd: Cmd, *values) -> can.Message:
        return can.Message(arbitration_id=cs.frame_id(self.node, cmd), data=self._layouts[cmd].pack(*values),
                           is_extended_id=False)

    def _state(self) -> int:
        return int(cs.AxisState.CLOSED_LOOP_CONTROL if self.motor.armed else cs.AxisState.IDLE)

    def _heartbeat(self) -> can.Message:
        error = self.axis_error
        for fault, bit in _KERNEL_FAULT_BITS[self.firmware].items():
            error |= bit if self.motor.faults & fault else 0
        # then 0.6: procedure result 0, trajectory done (bit 0); 0.5: no error flags, trajectory done (bit 7)
        flags = (0, 1, 0) if self.firmware == "0.6" else (0, 0, 0x80)
        return self._frame(Cmd.HEARTBEAT, error, self._state(), *flags)

    def _read(self, cmd: Cmd) -> can.Message | None:
        last = self.motor.last_sample()
        if cmd not in self._layouts:
            return None  # not a command of this firmware line: no answer
        if cmd is Cmd.HEARTBEAT:
            return self._heartbeat()
        if cmd is Cmd.GET_VERSION:
            return self._frame(cmd, 2, 3, 6, 56, *SIM_VERSION, 0)
        if cmd is Cmd.GET_ENCODER_ESTIMATES:
            return self._frame(cmd, last[k.O_ANGLE] / TURN_RAD, last[k.O_VELOCITY] / TURN_RAD)
        if cmd is Cmd.GET_IQ:
            return self._frame(cmd, last[k.O_EFFORT] + last[k.O_FEEDFORWARD], last[k.O_CURRENT])
        if cmd is Cmd.GET_BUS_VOLTAGE_CURRENT:
            return self._frame(cmd, last[k.O_VBUS], 0.0)
        if cmd is Cmd.GET_TEMPERATURE:  # the simulated FET runs at the winding temperature
            return self._frame(cmd, last[k.O_TEMP], last[k.O_TEMP])
        return None

    def handle(self, frame: can.Message) -> list[can.Message]:
        node, cmd_id = cs.split_id(frame.arbitration_id)
        if node != self.node or cmd_id not in Cmd._value2member_map_:
            return []
        self._heard = self._clock()
        cmd, m = Cmd(cmd_id), self.motor
        if frame.is_remote_frame:
            reply = self._read(cmd)
            return [reply] if reply is not None else []
        if cmd not in self._layouts or len(frame.data) != self._layouts[cmd].size:
            return []  # ODrive ignores a frame whose length is not its DBC length
        values = self._layouts[cmd].unpack(bytes(frame.data))
        kt = m.truth.kt_nm_per_a
        if cmd is Cmd.SET_AXIS_STATE:
            if values[0] == cs.AxisState.CLOSED_LOOP_CONTROL and not (m.faults or self.axis_error):
                m.arm(self._mode)
            elif values[0] == cs.AxisState.IDLE:
                m.disarm()
        elif cmd is Cmd.SET_CONTROLLER_MODE:
            if values[0] in _KERNEL_MODES.keys():
                self._mode = _KERNEL_MODES[cs.ControlMode(values[0])]
                m.set_mode(self._mode)
        elif cmd is Cmd.SET_INPUT_POS:
            m.set_position(values[0] * TURN_RAD, 0.0, values[2] / 1000.0 / kt)
        elif cmd is Cmd.SET_INPUT_VEL:
            m.set_velocity(values[0] * TURN_RAD)
        elif cmd is Cmd.SET_INPUT_TORQUE:
            m.set_effort(values[0] / kt)
        elif cmd is Cmd.CLEAR_ERRORS:
            m.clear_faults()
            self.axis_error = 0
        elif cmd is Cmd.SET_POS_GAIN:
            m.set_gains(values[0], *m.gains[1:])
        elif cmd is Cmd.SET_VEL_GAINS:
            m.set_gains(m.gains[0], values[0] / kt / TURN_RAD, values[1] / kt / TURN_RAD)
        return []

    def poll(self) -> list[can.Message]:
        now = self._clock()
        if self.motor.armed and now - self._heard > self.watchdog_s:
            self.motor.disarm()
            self.axis_error |= cs.WATCHDOG_BIT[self.firmware]
        due = self._pacer.due(now)
        if due > 0:
            self.motor.run_steps(due, due)
        out = []
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_S
            out.append(self._heartbeat())
        if now >= self._next_encoder:
            self._next_encoder = now + ENCODER_S
            out.append(self._read(Cmd.GET_ENCODER_ESTIMATES))
        return out
