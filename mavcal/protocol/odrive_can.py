"""ODrive's public "CAN Simple" protocol (firmware 0.5.x/0.6.x): ids and payload layouts.

Frame id = ``node_id << 5 | cmd_id`` (11 bits, node 0..63); payloads are little-endian.
Reads are remote (RTR) frames of the same id, answered with a data frame. Positions are in
turns and velocities in turns/s on the wire: mavcal converts to radians at this boundary.
"""

from __future__ import annotations

import enum
import math
import struct

TURN_RAD = 2.0 * math.pi
NODE_MAX = 0x3F


class Cmd(enum.IntEnum):
    HEARTBEAT = 0x01
    SET_AXIS_STATE = 0x07
    GET_ENCODER_ESTIMATES = 0x09
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_POS = 0x0C
    SET_INPUT_VEL = 0x0D
    SET_INPUT_TORQUE = 0x0E
    GET_IQ = 0x14
    GET_TEMPERATURE = 0x15  # firmware 0.6 (0.5 used this id for sensorless estimates)
    GET_BUS_VOLTAGE_CURRENT = 0x17
    CLEAR_ERRORS = 0x18
    SET_POS_GAIN = 0x1A
    SET_VEL_GAINS = 0x1B


class AxisState(enum.IntEnum):
    UNDEFINED = 0
    IDLE = 1
    CLOSED_LOOP_CONTROL = 8


class ControlMode(enum.IntEnum):
    VOLTAGE = 0
    TORQUE = 1
    VELOCITY = 2
    POSITION = 3


INPUT_MODE_PASSTHROUGH = 1
AXIS_ERROR_MOTOR_FAILED = 0x40
AXIS_ERROR_WATCHDOG_TIMER_EXPIRED = 0x800

# cmd -> struct layout of its data payload
LAYOUT = {
    Cmd.HEARTBEAT: struct.Struct("<IBBBx"),  # axis_error, axis_state, procedure_result, trajectory_done
    Cmd.SET_AXIS_STATE: struct.Struct("<I"),  # requested state
    Cmd.GET_ENCODER_ESTIMATES: struct.Struct("<ff"),  # pos [turns], vel [turns/s]
    Cmd.SET_CONTROLLER_MODE: struct.Struct("<II"),  # control mode, input mode
    Cmd.SET_INPUT_POS: struct.Struct("<fhh"),  # pos [turns], vel_ff [0.001 turns/s], torque_ff [0.001 Nm]
    Cmd.SET_INPUT_VEL: struct.Struct("<ff"),  # vel [turns/s], torque_ff [Nm]
    Cmd.SET_INPUT_TORQUE: struct.Struct("<f"),  # torque [Nm]
    Cmd.GET_IQ: struct.Struct("<ff"),  # iq_setpoint [A], iq_measured [A]
    Cmd.GET_TEMPERATURE: struct.Struct("<ff"),  # FET temperature [degC], motor temperature [degC]
    Cmd.GET_BUS_VOLTAGE_CURRENT: struct.Struct("<ff"),  # bus voltage [V], bus current [A]
    Cmd.CLEAR_ERRORS: struct.Struct(""),
    Cmd.SET_POS_GAIN: struct.Struct("<f"),  # [(turns/s)/turn] = [1/s]
    Cmd.SET_VEL_GAINS: struct.Struct("<ff"),  # vel_gain [Nm/(turns/s)], vel_integrator_gain [Nm/turn]
}


def frame_id(node: int, cmd: Cmd) -> int:
    return (node << 5) | int(cmd)


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(node, cmd id) of a CAN Simple frame id."""
    return arbitration_id >> 5, arbitration_id & 0x1F


def pack(cmd: Cmd, *values) -> bytes:
    return LAYOUT[cmd].pack(*values)


def unpack(cmd: Cmd, data: bytes) -> tuple:
    layout = LAYOUT[cmd]
    return layout.unpack(bytes(data[: layout.size]))


def clamp_i16(value: float) -> int:
    return max(-32768, min(32767, int(round(value))))
