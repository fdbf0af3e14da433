"""can:// against the simulator firmware on python-can's virtual bus and on an emulated
slcan adapter (a pty): the Device interface end to end, and lost frames, bus errors,
foreign traffic and python-can's configuration conventions."""

from __future__ import annotations

import itertools

import can
import numpy as np
import pytest

from mavcal.device import (
    CompensationTable,
    DeviceDisconnected,
    DeviceProtocolError,
    open_device,
)
from mavcal.device.can import CanDevice
from mavcal.errors import InputError
from mavcal.protocol.messages import Sample
from mavcal.sim.server_can import CanTransport, SlcanPty

from .test_transport_fakes import MangledCan, exercise, firmware, serve

_channels = itertools.count()


@pytest.fixture
def channel():
    return f"mavcal-test-{next(_channels)}"


def _virtual_server(channel, node=1, **kwargs):
    return serve(firmware(**kwargs), CanTransport(can.Bus(interface="virtual", channel=channel), node), channel)


def test_a_session_over_the_virtual_bus_equals_the_in_process_simulator(channel):
    with _virtual_server(channel, node=4):
        over_can = exercise(open_device(f"can://virtual/{channel}?node=4"))
    assert over_can.tobytes() == exercise(open_device("sim://gbm2804?seed=3")).tobytes()


def test_a_session_over_slcan_on_a_pty_equals_the_in_process_simulator():
    adapter = SlcanPty()
    with serve(firmware(), CanTransport(adapter, 1), adapter.path):
        over_slcan = exercise(open_device(f"can://slcan/{adapter.path}?node=1&bitrate=1000000&sleep_after_open=0"))
    assert over_slcan.tobytes() == exercise(open_device("sim://gbm2804?seed=3")).tobytes()


@pytest.mark.parametrize("size", [2, 33, 101])
def test_segmented_table_upload_and_read_back(channel, size):
    values = np.cos(np.arange(size) * 0.3) * 0.05
    with _virtual_server(channel), open_device(f"can://virtual/{channel}") as device:
        table = CompensationTable(values, "A")
        device.upload_table(table)
        device.set_compensation(True)
        back, enabled = device.compensation()
        assert enabled and back.size == size and back.crc32 == table.crc32


def test_the_host_sends_only_standard_ids(channel):
    sniffer = can.Bus(interface="virtual", channel=channel)
    try:
        with _virtual_server(channel, node=9):
            exercise(open_device(f"can://virtual/{channel}?node=9"))
        frames = list(iter(lambda: sniffer.recv(0), None))
    finally:
        sniffer.shutdown()
    assert frames and not any(f.is_extended_id for f in frames)
    assert all(f.arbitration_id <= 0x7FF and f.arbitration_id & 0x1F == 9 for f in frames)


def test_two_devices_on_one_bus_are_told_apart_by_node_id(channel):
    with _virtual_server(channel, node=1, unit=1), _virtual_server(channel, node=2, unit=2):
        with open_device(f"can://virtual/{channel}?node=1") as one, open_device(f"can://virtual/{channel}?node=2") as two:
            assert one.info().serial_number == "SIM-GBM2804-00001"
            assert two.info().serial_number == "SIM-GBM2804-00002"
            assert len(one.stream(0.01, rate_hz=1000.0)) == len(two.stream(0.02, rate_hz=1000.0)) // 2 == 10


def test_a_lost_frame_loses_the_sample_and_is_detected(channel):
    dropped = []

    def mangle(message, frames):
        if isinstance(message, Sample) and message.seq == 3 and not dropped:
            dropped.append(frames.pop(4))  # one field frame of sample 3 never reaches the host
        return frames

    with serve(firmware(), MangledCan(channel, 1, mangle), channel):
        with open_device(f"can://virtual/{channel}?timeout=0.05&retries=1") as device:
            with pytest.raises(DeviceProtocolError, match="received 9 of 10 samples.*1 lost"):
                device.stream(0.01, rate_hz=1000.0)
            assert device.link_noise()["incomplete sample"] == 1


def test_a_bus_error_is_a_disconnect():
    adapter = SlcanPty()
    server = serve(firmware(), CanTransport(adapter, 1), adapter.path)
    device = open_device(f"can://slcan/{adapter.path}?bitrate=500000&sleep_after_open=0&timeout=0.05&retries=1")
    with pytest.raises(DeviceDisconnected, match="CAN"):
        with device:
            device.stream(0.005)
            server.stop()  # the adapter is unplugged
            device.stream(0.005)


def test_interface_and_channel_come_from_python_can_config_when_omitted(channel, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", channel)
    with _virtual_server(channel, node=3):
        with open_device("can://?node=3") as device:
            assert device.info().model == "simulator/gbm2804"


def test_extra_options_pass_to_python_can():
    device = open_device("can://slcan//dev/ttyACM0?node=7&bitrate=500000&sleep_after_open=0&rtscts=true")
    assert isinstance(device, CanDevice) and device.node == 7
    assert device.bus_options["interface"] == "slcan" and device.bus_options["channel"] == "/dev/ttyACM0"
    assert device.bus_options["bitrate"] == 500000 and device.bus_options["rtscts"] is True


@pytest.mark.parametrize("url,error,message", [
    ("can://virtual/x?node=40", InputError, "node must be 1..31"),
    ("can://virtual/x?node=zero", InputError, "node='zero'"),
    ("can://no-such-interface/x", InputError, "python-can cannot use"),
])
def test_bad_can_urls(url, error, message):
    with pytest.raises(error, match=message):
        open_device(url).open()
