"""ODrive's public "CAN Simple" protocol, firmware 0.5.x and 0.6.x: ids, payload layouts, error bits.

Frame id = ``node_id << 5 | cmd_id`` (11 bits, node 0..63); payloads are little-endian and
as long as ODrive's DBC files say (``odrive-cansimple-0.5.6.dbc``, ``-0.6.10.dbc``, shipped
with the ``odrive-can`` package): commands with one 32-bit value are still 8-byte frames.
Reads are remote (RTR) frames of the same id, answered with a data frame. Positions are in
turns and velocities in turns/s on the wire: mavcal converts to radians at this boundary.

The two firmware lines differ where mavcal cares: 0.6 has Get_Version (0x00) and
Get_Temperature (0x15, which 0.5 uses for sensorless estimates), a one-byte Clear_Errors
(0.5: none), and other axis error bits (the watchdog is 0x800 on 0.5, 0x01000000 on 0.6,
where 0x800 is DC-bus over-regen current).
"""

from __future__ import annotations

import enum
import math
import struct

from ..device.values import Fault

TURN_RAD = 2.0 * math.pi
NODE_MAX = 0x3F
FIRMWARES = ("0.5", "0.6")
FF_SCALE = 1000  # Set_Input_Pos feedforwards: int16 in 0.001 turns/s and 0.001 Nm


class Cmd(enum.IntEnum):
    GET_VERSION = 0x00  # firmware 0.6
    HEARTBEAT = 0x01
    SET_AXIS_STATE = 0x07
    GET_ENCODER_ESTIMATES = 0x09
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_POS = 0x0C
    SET_INPUT_VEL = 0x0D
    SET_INPUT_TORQUE = 0x0E
    GET_IQ = 0x14
    GET_TEMPERATURE = 0x15  # firmware 0.6 (0.5: Get_Sensorless_Estimates)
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

_COMMON = {
    # axis_error u32, axis_state u8, then 0.6: procedure_result u8, trajectory_done (bit 0) u8;
    # 0.5: motor/encoder error flags, controller flag + trajectory done (bit 7). mavcal reads
    # only the first two, which both lines share.
    Cmd.HEARTBEAT: struct.Struct("<IBBBB"),
    Cmd.SET_AXIS_STATE: struct.Struct("<I4x"),  # requested state
    Cmd.GET_ENCODER_ESTIMATES: struct.Struct("<ff"),  # pos [turns], vel [turns/s]
    Cmd.SET_CONTROLLER_MODE: struct.Struct("<II"),  # control mode, input mode
    Cmd.SET_INPUT_POS: struct.Struct("<fhh"),  # pos [turns], vel_ff [0.001 turns/s], torque_ff [0.001 Nm]
    Cmd.SET_INPUT_VEL: struct.Struct("<ff"),  # vel [turns/s], torque_ff [Nm]
    Cmd.SET_INPUT_TORQUE: struct.Struct("<f4x"),  # torque [Nm]
    Cmd.GET_IQ: struct.Struct("<ff"),  # iq_setpoint [A], iq_measured [A]
    Cmd.GET_BUS_VOLTAGE_CURRENT: struct.Struct("<ff"),  # bus voltage [V], bus current [A]
    Cmd.SET_POS_GAIN: struct.Struct("<f4x"),  # [(turns/s)/turn] = [1/s]
    Cmd.SET_VEL_GAINS: struct.Struct("<ff"),  # vel_gain [Nm/(turns/s)], vel_integrator_gain [Nm/turn]
}
# cmd -> payload layout, per firmware line
LAYOUTS: dict[str, dict[Cmd, struct.Struct]] = {
    "0.5": {**_COMMON, Cmd.CLEAR_ERRORS: struct.Struct("")},
    "0.6": {**_COMMON, Cmd.CLEAR_ERRORS: struct.Struct("<B"),  # identify (0: no LED blink)
            # protocol, hw major/minor/variant, fw major/minor/revision/unreleased
            Cmd.GET_VERSION: struct.Struct("<8B"),
            Cmd.GET_TEMPERATURE: struct.Struct("<ff")},  # FET [degC], motor [degC]
}

# Axis error bits -> mavcal faults, per firmware line (the rest: Fault.OTHER).
AXIS_FAULT_BITS: dict[str, dict[int, Fault]] = {
    "0.5": {0x800: Fault.WATCHDOG, 0x40000: Fault.OVERTEMPERATURE},
    "0.6": {0x01000000: Fault.WATCHDOG, 0x200: Fault.UNDERVOLTAGE, 0x400: Fault.OVERCURRENT,
            0x1000: Fault.OVERCURRENT, 0x2000: Fault.OVERTEMPERATURE, 0x4000: Fault.OVERTEMPERATURE},
}
WATCHDOG_BIT = {"0.5": 0x800, "0.6": 0x01000000}


def frame_id(node: int, cmd: Cmd) -> int:
    return (node << 5) | int(cmd)


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(node, cmd id) of a CAN Simple frame id."""
    return arbitration_id >> 5, arbitration_id & 0x1F


def layout(cmd: Cmd, firmware: str = "0.6") -> struct.Struct:
    """The payload of ``cmd`` on ``firmware``; KeyError if that line has no such command."""
    return LAYOUTS[firmware][cmd]


def pack(cmd: Cmd, *values, firmware: str = "0.6") -> bytes:
    return layout(cmd, firmware).pack(*values)


def unpack(cmd: Cmd, data: bytes, firmware: str = "0.6") -> tuple:
    shape = layout(cmd, firmware)
    return shape.unpack(bytes(data[: shape.size]))


def axis_faults(axis_error: int, firmware: str) -> Fault:
    """mavcal faults of an axis error word as ``firmware`` defines its bits."""
    fault = Fault.NONE
    for bit, meaning in AXIS_FAULT_BITS[firmware].items():
        if axis_error & bit:
            fault |= meaning
    if axis_error & ~sum(AXIS_FAULT_BITS[firmware]):
        fault |= Fault.OTHER
    return fault


def feedforward_i16(value: float, what: str) -> int:
    """A Set_Input_Pos feedforward (in turns/s or Nm) in its 0.001 steps; ValueError when it
    does not fit the int16 (never clamped: a clamped feedforward is a wrong torque)."""
    scaled = int(round(value * FF_SCALE))
    if not -32768 <= scaled <= 32767:
        raise ValueError(f"{what} {value:g} is outside Set_Input_Pos's range (±32.767 in 0.001 steps)")
    return scaled
