"""ODrive CAN Simple exactly as ODrive defines it: every layout mavcal uses checked against both
DBC files of the ``odrive-can`` package (0.5.6 and 0.6.10), firmware detection and the
version-dependent error bits, feedforward range, the package's own ODriveCANMock driven by
mavcal's backend, and CAN Simple's RTR reads through the slcan emulation."""

from __future__ import annotations

import asyncio
import itertools
import math
import re
import threading
from importlib import resources

import can
import cantools
import numpy as np
import pytest

from mavcal.device import CompensationTable, ControlMode, DeviceUnsupported, Fault, open_device
from mavcal.errors import ExitCode, InputError
from mavcal.profiles import load_profile
from mavcal.protocol import odrive_can as cs
from mavcal.protocol.odrive_can import Cmd
from mavcal.sim import SimMotor
from mavcal.sim.server_can import SlcanPty
from mavcal.sim.server_odrive import ODriveSimFirmware, RawCanTransport
from mavcal.sim.transport import SimServer

odrive_can = pytest.importorskip("odrive_can", reason="odrive-can (a test extra) needs Python >= 3.11")

DBC_FILES = {"0.5": "odrive-cansimple-0.5.6.dbc", "0.6": "odrive-cansimple-0.6.10.dbc"}
# mavcal's payload fields, in its layout's order -> the DBC's signal names
SIGNALS = {
    Cmd.GET_VERSION: ["Protocol_Version", "Hw_Version_Major", "Hw_Version_Minor", "Hw_Version_Variant",
                      "Fw_Version_Major", "Fw_Version_Minor", "Fw_Version_Revision", "Fw_Version_Unreleased"],
    Cmd.SET_AXIS_STATE: ["Axis_Requested_State"],
    Cmd.GET_ENCODER_ESTIMATES: ["Pos_Estimate", "Vel_Estimate"],
    Cmd.SET_CONTROLLER_MODE: ["Control_Mode", "Input_Mode"],
    Cmd.SET_INPUT_POS: ["Input_Pos", "Vel_FF", "Torque_FF"],
    Cmd.SET_INPUT_VEL: ["Input_Vel", "Input_Torque_FF"],
    Cmd.SET_INPUT_TORQUE: ["Input_Torque"],
    Cmd.GET_IQ: ["Iq_Setpoint", "Iq_Measured"],
    Cmd.GET_TEMPERATURE: ["FET_Temperature", "Motor_Temperature"],
    Cmd.GET_BUS_VOLTAGE_CURRENT: ["Bus_Voltage", "Bus_Current"],
    Cmd.CLEAR_ERRORS: ["Identify"],
    Cmd.SET_POS_GAIN: ["Pos_Gain"],
    Cmd.SET_VEL_GAINS: ["Vel_Gain", "Vel_Integrator_Gain"],
}
SCALED = {"Vel_FF": 0.001, "Torque_FF": 0.001}  # int16 in 0.001 units
_channels = itertools.count()


@pytest.fixture(scope="module", params=sorted(DBC_FILES))
def dbc(request):
    with resources.as_file(resources.files("odrive_can") / "dbc" / DBC_FILES[request.param]) as path:
        return request.param, cantools.database.load_file(str(path))


def _message(db, cmd: Cmd):
    return next((m for m in db.messages if m.frame_id == int(cmd)), None)  # node 0


def test_every_layout_has_the_dbc_length_layout_and_scale(dbc):
    firmware, db = dbc
    for cmd, shape in cs.LAYOUTS[firmware].items():
        message = _message(db, cmd)
        assert message is not None and message.name.endswith(cmd.name.title().replace(" ", "_")), (firmware, cmd)
        assert shape.size == message.length, (firmware, cmd.name)  # e.g. Set_Axis_State: 8 bytes, not 4
        if cmd is Cmd.HEARTBEAT:
            decoded = message.decode(shape.pack(0x01000800, 8, 0, 1 if firmware == "0.6" else 0,
                                                0x80 if firmware == "0.5" else 0), decode_choices=False)
            assert (decoded["Axis_Error"], decoded["Axis_State"], decoded["Trajectory_Done_Flag"]) == (0x01000800, 8, 1)
            continue
        names = SIGNALS[cmd] if shape.size else []
        codes = [c for n, c in re.findall(r"(\d*)([a-zA-Z])", shape.format) if c != "x" for _ in range(int(n or 1))]
        assert len(codes) == len(names), (firmware, cmd.name)
        values = [(i + 2) * (0.5 if code == "f" else 1) for i, code in enumerate(codes)]
        decoded = message.decode(shape.pack(*values), decode_choices=False)
        assert sorted(decoded) == sorted(names), (firmware, cmd.name)
        for name, value in zip(names, values):
            assert decoded[name] == pytest.approx(value * SCALED.get(name, 1.0)), (firmware, cmd.name, name)


def test_commands_one_line_lacks_are_something_else_there(dbc):
    firmware, db = dbc
    if firmware == "0.5":
        assert _message(db, Cmd.GET_VERSION) is None
        assert _message(db, Cmd.GET_TEMPERATURE).name == "Axis0_Get_Sensorless_Estimates"
        assert Cmd.GET_VERSION not in cs.LAYOUTS["0.5"] and Cmd.GET_TEMPERATURE not in cs.LAYOUTS["0.5"]
    else:
        assert _message(db, Cmd.GET_TEMPERATURE).name == "Axis0_Get_Temperature"


def test_error_bits_follow_the_firmware_line(dbc):
    firmware, db = dbc
    heartbeat = _message(db, Cmd.HEARTBEAT)
    bits = {str(name): value for value, name in heartbeat.get_signal_by_name("Axis_Error").choices.items()}
    assert cs.WATCHDOG_BIT[firmware] == bits["WATCHDOG_TIMER_EXPIRED"]
    assert cs.axis_faults(bits["WATCHDOG_TIMER_EXPIRED"], firmware) == Fault.WATCHDOG
    other = "0.6" if firmware == "0.5" else "0.5"
    # the other line's watchdog bit is something else here (0.6: 0x800 is DC-bus over-regen current)
    assert Fault.WATCHDOG not in cs.axis_faults(cs.WATCHDOG_BIT[other], firmware)
    for meaning in cs.AXIS_FAULT_BITS[firmware].items():
        assert meaning[0] in bits.values(), meaning


def test_out_of_range_feedforward_is_an_error_not_a_clamp():
    assert cs.feedforward_i16(-32.767, "x") == -32767
    with pytest.raises(ValueError, match="outside"):
        cs.feedforward_i16(32.768, "torque feedforward [Nm]")


@pytest.fixture(params=["0.5", "0.6"])
def served(request):
    """The simulated axis speaking one firmware line on a virtual channel: (url, firmware, channel)."""
    channel = f"odrive-dbc-{next(_channels)}"
    fw = ODriveSimFirmware(SimMotor(load_profile("gbm2804"), unit=0, seed=3), node=2, watchdog_s=0.3,
                           firmware=request.param)
    server = SimServer(fw, RawCanTransport(can.Bus(interface="virtual", channel=channel)), channel).start()
    yield f"odrive-can://{channel}?node=2&interface=virtual&cpr=16384&kt=0.05", fw, channel
    server.stop()


def test_the_backend_detects_the_firmware_and_every_frame_has_its_dbc_length(served):
    url, fw, channel = served
    sniffer = can.Bus(interface="virtual", channel=channel)
    with resources.as_file(resources.files("odrive_can") / "dbc" / DBC_FILES[fw.firmware]) as path:
        db = cantools.database.load_file(str(path))
    try:
        with open_device(url) as device:
            assert device.firmware == fw.firmware
            assert device.info().firmware.startswith("0.6.10" if fw.firmware == "0.6" else "0.5")
            device.set_mode(ControlMode.POSITION)
            device.arm()
            here = float(device.read_state()["angle_rad"])
            device.command_position(here + 0.01, 0.1, effort_ff=0.01)
            samples = device.stream(0.05, rate_hz=200.0)
            device.clear_faults()
        frames = list(iter(lambda: sniffer.recv(0), None))
    finally:
        sniffer.shutdown()
    assert np.isnan(samples["temperature_c"]).all() == (fw.firmware == "0.5")  # 0.5 has no Get_Temperature
    seen = set()
    probes = [f for f in frames if f.arbitration_id & 0x1F == Cmd.GET_VERSION and f.is_remote_frame]
    assert len(probes) == 1  # the detection: one Get_Version read
    for frame in frames:
        if fw.firmware == "0.5" and frame in probes:
            continue  # 0.5 has no Get_Version: the probe goes unanswered
        message = db.get_message_by_frame_id(frame.arbitration_id)
        assert frame.dlc == message.length, (message.name, frame.dlc)
        seen.add(message.name.split("_", 1)[1])
    assert {"Set_Axis_State", "Set_Input_Pos", "Clear_Errors", "Heartbeat", "Get_Iq"} <= seen


def test_the_watchdog_bit_of_each_line_reads_as_the_watchdog(served):
    url, fw, _ = served
    fw.axis_error = cs.WATCHDOG_BIT[fw.firmware]
    with open_device(url) as device:
        device.set_mode(ControlMode.POSITION)
        with pytest.raises(Exception) as caught:
            device.arm()
        assert caught.value.faults == Fault.WATCHDOG


def test_an_out_of_range_feedforward_is_refused_before_anything_is_sent(served):
    url, fw, channel = served
    with open_device(url) as device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        sniffer = can.Bus(interface="virtual", channel=channel)
        try:
            with pytest.raises(InputError, match="torque feedforward"):
                device.command_position(0.0, effort_ff=40.0 / 0.05)  # 40 Nm at kt 0.05
            sent = [f for f in iter(lambda: sniffer.recv(0), None) if f.arbitration_id == 2 << 5 | Cmd.SET_INPUT_POS]
        finally:
            sniffer.shutdown()
        assert sent == []


def test_odrive_can_over_slcan_reads_with_rtr_frames():
    """CAN Simple reads are RTR frames: the slcan emulation must forward them (it once dropped them)."""
    adapter = SlcanPty()
    fw = ODriveSimFirmware(SimMotor(load_profile("gbm2804"), unit=0, seed=3), node=1)
    with SimServer(fw, RawCanTransport(adapter), adapter.path).start():
        with open_device(f"odrive-can://{adapter.path}?node=1&interface=slcan&bitrate=1000000&sleep_after_open=0"
                         "&cpr=16384") as device:
            state = device.read_state()
            assert state["bus_voltage_v"] > 0 and np.isfinite(state["angle_rad"])


def test_mavcal_drives_the_odrive_can_packages_mock():
    """ODriveCANMock (odrive-can's own rough model) on python-can's virtual bus: mavcal connects,
    reads the version, arms, moves and streams; what the mock does not model is stated here:
    it answers every RTR read with zeros (version 0.0.0, Iq 0 A: no cogging to measure), and
    there is no table upload over CAN Simple (exit code 6)."""
    from odrive_can.mock import ODriveCANMock

    channel = f"odrive-mock-{next(_channels)}"
    mock = ODriveCANMock(axis_id=0, can_bus=can.Bus(interface="virtual", channel=channel))
    loop = asyncio.new_event_loop()
    task = loop.create_task(mock.main())
    runner = threading.Thread(target=lambda: loop.run_until_complete(asyncio.gather(task, return_exceptions=True)),
                              daemon=True)
    runner.start()
    try:
        with open_device(f"odrive-can://{channel}?node=0&interface=virtual&cpr=8192&timeout=1") as device:
            assert device.firmware == "0.6" and device.info().firmware.startswith("0.0.0")
            device.set_mode(ControlMode.POSITION)
            device.arm()  # the mock takes 0.5 s to enter closed loop
            device.command_position(2 * math.pi * 0.25)
            samples = device.stream(0.2, rate_hz=50.0)
            assert len(samples) > 0 and np.all(samples["effort"] == 0.0)  # the mock has no current
            with pytest.raises(DeviceUnsupported) as caught:
                device.upload_table(CompensationTable(np.zeros(8), "A"))
            assert caught.value.exit_code == ExitCode.UNSUPPORTED
    finally:
        loop.call_soon_threadsafe(task.cancel)
        runner.join(timeout=5)
        mock.notifier.stop()
        mock.bus.shutdown()
