"""odrive-can:// against the simulator speaking ODrive CAN Simple on python-can's virtual
bus (real time): frame layout per ODrive's public protocol, collection primitives, the
watchdog, and "unsupported" for compensation."""

from __future__ import annotations

import itertools
import math
import struct
import time

import can
import numpy as np
import pytest
from click.testing import CliRunner

from mavcal.cli import cli
from mavcal.device import (
    CompensationTable,
    ControlMode,
    DeviceFault,
    DeviceTimeout,
    DeviceUnsupported,
    Fault,
    open_device,
)
from mavcal.errors import ExitCode, InputError
from mavcal.motion import move_to
from mavcal.profiles import load_profile
from mavcal.sim import SimMotor
from mavcal.sim.server_odrive import ODriveSimFirmware, RawCanTransport
from mavcal.sim.transport import SimServer

from .test_transport_fakes import wait_for

_channels = itertools.count()


@pytest.fixture
def odrive():
    """A simulated ODrive axis, node 3, on a fresh virtual channel; yields (url, firmware)."""
    channel = f"odrive-test-{next(_channels)}"
    fw = ODriveSimFirmware(SimMotor(load_profile("gbm2804"), unit=0, seed=3), node=3, watchdog_s=0.3)
    server = SimServer(fw, RawCanTransport(can.Bus(interface="virtual", channel=channel)), channel).start()
    yield f"odrive-can://{channel}?node=3&interface=virtual&cpr=16384&kt=0.05", fw, channel
    server.stop()


def test_hold_primitives_track_the_simulated_axis_in_radians(odrive):
    url, fw, _ = odrive
    with open_device(url) as device:
        assert device.info().vendor == "ODrive Robotics" and device.info().effort_unit == "A"
        device.set_mode(ControlMode.POSITION)
        device.arm()
        assert fw.motor.armed
        start = float(device.read_state()["angle_rad"])
        assert abs(start - fw.motor.last_sample()[1]) < 3e-3  # turns on the wire, radians here (a live axis)
        move_to(device, start, start + 0.4, speed_rad_s=2.0, rate_hz=200.0)
        started = time.monotonic()
        held = device.stream(0.4, rate_hz=200.0)
        # a real-time device: stream takes at least its duration (a busy machine makes it longer,
        # never shorter) and never bursts to catch up, so it returns at most one sample per period
        assert time.monotonic() - started >= 0.4
        assert held["time_s"][-1] - held["time_s"][0] >= 0.4 - 2 / 200.0
        assert 2 <= len(held) <= 0.4 * 200.0 + 1 and np.all(np.diff(held["time_s"]) > 0)
        assert abs(float(np.mean(held["angle_rad"][-10:])) - (start + 0.4)) < 0.01
        assert np.all(held["temperature_c"] > 0) and np.all(held["bus_voltage_v"] > 0)
    assert not fw.motor.armed  # leaving the context disarmed the axis


def test_a_stream_polls_as_fast_as_half_the_bus_carries(odrive):
    """CAN Simple has no sample stream: each sample is a poll (two requests, their answers and the
    setpoint, 515 bits). Asked for no rate, the polls take at most half the bus the URL's bitrate
    names: 121 a second at 125 kbit/s, which the decimation the link check reads says too, 971 at
    1 Mbit/s; where the URL names none (socketcan's is set outside it; ODrive's default is 250 kbit/s)
    200, as before."""
    url, _, _ = odrive
    with open_device(url + "&bitrate=125000") as device:
        assert device.poll_rate_hz(None) == pytest.approx(125000 / 2 / 515)
        assert device.decimation(None).rate_hz == pytest.approx(121, rel=0.01)
        assert not device.decimation(None).boxcar  # a poll reads one cycle's values
        started = time.monotonic()
        samples = device.stream(0.5)
        assert time.monotonic() - started >= 0.5 and 2 <= len(samples) <= 0.5 * 125000 / 2 / 515 + 1
        assert device.poll_rate_hz(50.0) == 50.0 and device.poll_rate_hz(500.0) == pytest.approx(121.4, rel=0.01)
    with open_device(url + "&bitrate=1000000") as device:
        assert device.poll_rate_hz(None) == pytest.approx(1e6 / 2 / 515)
    with open_device(url) as device:
        assert device.poll_rate_hz(None) == 200.0 and device.poll_rate_hz(800.0) == 800.0
    assert open_device("odrive-can://can0?interface=socketcan").poll_rate_hz(None) == 200.0  # not opened


def test_frames_follow_the_can_simple_layout(odrive):
    url, fw, channel = odrive
    sniffer = can.Bus(interface="virtual", channel=channel)
    try:
        with open_device(url) as device:
            device.set_mode(ControlMode.POSITION)
            device.arm()
            device.command_position(2 * math.pi * 1.5)
        frames = [f for f in iter(lambda: sniffer.recv(0), None) if not f.is_remote_frame]
    finally:
        sniffer.shutdown()
    by_cmd = {}
    for frame in frames:
        assert not frame.is_extended_id and frame.arbitration_id >> 5 == 3  # node_id << 5 | cmd_id
        by_cmd.setdefault(frame.arbitration_id & 0x1F, []).append(bytes(frame.data))
    assert struct.unpack("<II", by_cmd[0x0B][0]) == (3, 1)  # Set_Controller_Mode: position, passthrough
    assert struct.unpack("<I4x", by_cmd[0x07][0]) == (8,)  # Set_Axis_State (8 bytes, as the DBC): closed loop
    assert struct.unpack("<I4x", by_cmd[0x07][-1]) == (1,)  # ... then idle on exit
    assert struct.unpack("<fhh", by_cmd[0x0C][-1])[0] == pytest.approx(1.5)  # Set_Input_Pos in turns
    heartbeat = struct.unpack("<IBBBx", by_cmd[0x01][-1])
    assert heartbeat[1] in (1, 8)


def test_compensation_is_unsupported_with_its_exit_code(odrive):
    url, _, _ = odrive
    with open_device(url) as device:
        with pytest.raises(DeviceUnsupported, match="export") as caught:
            device.upload_table(CompensationTable(np.zeros(8), "A"))
        assert caught.value.exit_code == ExitCode.UNSUPPORTED
        assert device.compensation() == (None, False)


def test_the_axis_watchdog_trips_when_the_host_goes_silent_and_is_cleared(odrive):
    url, fw, channel = odrive
    host = can.Bus(interface="virtual", channel=channel)
    try:  # a host that arms the axis and then says nothing more
        host.send(can.Message(arbitration_id=3 << 5 | 0x0B, data=struct.pack("<II", 3, 1), is_extended_id=False))
        host.send(can.Message(arbitration_id=3 << 5 | 0x07, data=struct.pack("<I4x", 8), is_extended_id=False))
        assert wait_for(lambda: fw.motor.armed, 30.0)
        assert wait_for(lambda: not fw.motor.armed, 30.0)  # the 0.3 s watchdog, however busy the machine
    finally:
        host.shutdown()
    with open_device(url) as device:
        device.set_mode(ControlMode.POSITION)
        with pytest.raises(DeviceFault) as caught:
            device.arm()
        assert Fault.WATCHDOG in caught.value.faults
        device.clear_faults()
        device.arm()
        assert fw.motor.armed


def test_a_disarm_the_axis_never_gets_leaves_the_motor_to_its_watchdog(odrive):
    """The IDLE request is lost on the bus, so the axis never reports IDLE: disarm gives up
    without raising and stops feeding the axis watchdog, which then disarms the motor (with
    the feeder still running it would stay armed)."""
    url, fw, _ = odrive
    handle = fw.handle

    def lossy(frame):
        idle = frame.arbitration_id == 3 << 5 | 0x07 and bytes(frame.data[:4]) == struct.pack("<I", 1)
        return [] if idle else handle(frame)

    fw.handle = lossy
    with open_device(url + "&timeout=0.1") as device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        assert fw.motor.armed
        device.disarm()
        assert wait_for(lambda: not fw.motor.armed, 30.0)  # the 0.3 s watchdog, however busy the machine
        assert fw.axis_error


def test_no_axis_on_the_bus_times_out():
    with pytest.raises(DeviceTimeout, match="HEARTBEAT"):
        open_device("odrive-can://nobody-here?interface=virtual&timeout=0.05").open()


@pytest.mark.parametrize("url,message", [
    ("odrive-can://x?interface=virtual&node=64", "node must be 0..63"),
    ("odrive-can://x?interface=virtual&cpr=two", "cpr='two'"),
])
def test_bad_odrive_urls(url, message):
    with pytest.raises(InputError, match=message):
        open_device(url)


def test_torque_commands_need_kt(odrive):
    url, _, _ = odrive
    with open_device(url.replace("&kt=0.05", "")) as device:
        with pytest.raises(InputError, match="kt="):
            device.command_effort(0.1)


def test_calibrate_refuses_a_drive_that_cannot_take_a_table_before_anything_moves(odrive, tmp_path):
    """ODrive's CAN Simple cannot upload a table, so the calibration's verification could never run:
    calibrate exits 6 before the axis is energized (no device time spent) and names --no-verify."""
    url, fw, _ = odrive
    armed = []
    arm = fw.motor.arm
    fw.motor.arm = lambda mode: (armed.append(mode), arm(mode))
    out = tmp_path / "cal"
    result = CliRunner().invoke(cli, ["calibrate", "--device", url, "--profile", "gbm2804", "-o", str(out)])
    assert result.exit_code == ExitCode.UNSUPPORTED, result.output
    assert "cannot take a table" in result.output and "--no-verify" in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    assert armed == [] and not out.exists()


def test_the_served_url_names_the_simulated_encoder_and_torque_constant():
    """``mavcal sim serve --can ... --odrive`` prints the URL to open: CAN Simple carries neither the
    encoder's counts nor Kt, so the URL names the simulated motor's (a profile check would warn of an
    8192-count encoder, the ODrive default, on gbm2804's 16384)."""
    from mavcal.sim.servers import open_server

    profile = load_profile("gbm2804")
    server = open_server("gbm2804", can_interface="virtual", channel=f"odrive-url-{next(_channels)}", odrive=True,
                         speed=1.0).start()
    try:
        with open_device(server.url) as device:
            assert device.info().cpr == profile.encoder.cpr == 16384
            assert device.kt_nm_per_a == pytest.approx(profile.motor.kt_nm_per_a)
    finally:
        server.stop()
