"""serial:// against the simulator firmware on a pty: the Device interface end to end, and
how the backend copes with a misbehaving line (garbage, partial frames, bad CRC, timeouts,
stale replies, lost samples, a device reset, a vanished port)."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from mavcal.device import (
    CompensationTable,
    ControlMode,
    DeviceDisconnected,
    DeviceFault,
    DeviceProtocolError,
    DeviceTimeout,
    Fault,
    open_device,
    protocol_device,
)
from mavcal.device.link import DeviceReset
from mavcal.device.serial import SerialDevice
from mavcal.errors import InputError
from mavcal.protocol.framing import encode_frame
from mavcal.protocol.messages import Command, Heartbeat, Reply, Request, Sample
from mavcal.protocol.serial_codec import encode_device, encode_host
from mavcal.sim.server_serial import PtyTransport, SocketTransport

from .test_transport_fakes import MangledPty, ManualClock, exercise, firmware, serve, wait_for

FAST = "timeout=0.05&retries=2"


def test_a_session_over_a_pty_equals_the_in_process_simulator():
    transport = PtyTransport()
    with serve(firmware(), transport, "pty"):
        over_serial = exercise(open_device(f"serial://{transport.path}"))
    in_process = exercise(open_device("sim://gbm2804?seed=3"))
    assert over_serial.tobytes() == in_process.tobytes()


def test_socket_url_reaches_the_simulator():
    transport = SocketTransport(0)
    with serve(firmware(), transport, transport.url):
        with open_device(f"serial://{transport.url}") as device:
            assert device.info().model == "simulator/gbm2804"
            assert device.info().max_table_size == 16384  # from HELLO: calibrate sizes its table within it
            assert len(device.stream(0.01, rate_hz=1000.0)) == 10


def test_table_upload_read_back_and_compensation():
    transport = PtyTransport()
    fw = firmware()
    values = 0.1 * np.sin(np.arange(200) * 0.07)  # 200 values: several chunks, the last partial
    with serve(fw, transport, "pty"), open_device(f"serial://{transport.path}") as device:
        with pytest.raises(InputError, match="upload one first"):
            device.set_compensation(True)
        assert device.compensation() == (None, False)
        table = CompensationTable(values, "A")
        device.upload_table(table)
        device.set_compensation(True)
        back, enabled = device.compensation()
        assert enabled and back.size == 200
        assert back.crc32 == table.crc32  # float32 on the wire, bit-identical back
        assert fw.motor.compensation_enabled
        with pytest.raises(InputError, match="units"):
            device.upload_table(CompensationTable(values, "Nm"))
        with pytest.raises(InputError, match="at most"):
            device.upload_table(CompensationTable(np.zeros(20000), "A"))


def test_gains_round_trip_exactly():
    transport = PtyTransport()
    with serve(firmware(), transport, "pty"), open_device(f"serial://{transport.path}") as device:
        gains = device.gains()
        device.set_gains(type(gains)(12.345678901234567, 0.0123, 0.5))
        assert device.gains() == type(gains)(12.345678901234567, 0.0123, 0.5)


def test_a_fault_mid_stream_raises_with_the_samples_and_blocks_arming():
    transport = PtyTransport()
    fw = firmware()
    with serve(fw, transport, "pty"), open_device(f"serial://{transport.path}") as device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        fw.motor.inject_overcurrent()
        with pytest.raises(DeviceFault) as caught:
            device.stream(0.02, rate_hz=1000.0)
        assert Fault.OVERCURRENT in caught.value.faults and len(caught.value.samples) == 20
        with pytest.raises(DeviceFault, match="overcurrent"):
            device.arm()
        device.clear_faults()
        device.arm()


def test_the_device_disarms_itself_when_the_host_goes_silent():
    transport = PtyTransport()
    clock = ManualClock()
    fw = firmware(watchdog_s=0.2, clock=clock)
    with serve(fw, transport, "pty"):
        import serial

        port = serial.serial_for_url(transport.path, timeout=0.05)
        for tag, request in enumerate([Request(Command.HELLO, 1, {"protocol_version": 1}),
                                       Request(Command.SET_MODE, 2, {"mode": 1}), Request(Command.ARM, 3)]):
            port.write(encode_frame(encode_host(request)))
        assert wait_for(lambda: fw.motor.armed, 30.0)
        clock.advance(0.19)  # silent, but not yet for a whole watchdog period
        time.sleep(0.1)  # serve-loop polls happen meanwhile (on a busy machine perhaps none: still no trip)
        assert fw.motor.armed and fw.watchdog_trips == 0
        clock.advance(0.02)  # now 0.21 s without a word from the host
        assert wait_for(lambda: not fw.motor.armed, 30.0)
        assert fw.faults & Fault.WATCHDOG and fw.watchdog_trips == 1
        port.close()


def test_heartbeats_keep_an_idle_host_armed():
    transport = MangledPty()
    clock = ManualClock()
    fw = firmware(watchdog_s=0.2, clock=clock)
    with serve(fw, transport, "pty"), open_device(f"serial://{transport.path}") as device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        for _ in range(6):  # 0.6 s of device time, three watchdog periods, with no request but heartbeats
            heard = sum(isinstance(m, Heartbeat) for m in transport.requests)
            clock.advance(0.1)
            assert wait_for(lambda: sum(isinstance(m, Heartbeat) for m in transport.requests) > heard, 30.0)
        assert fw.motor.armed and fw.watchdog_trips == 0


def test_a_disarm_lost_on_the_line_stops_the_heartbeats_and_the_watchdog_disarms_the_motor():
    """DISARM never reaches the device (its replies time out): the host stops feeding the
    watchdog, so the device disarms itself one watchdog period later. No heartbeat follows the
    failed DISARM (a negative, so a window: 0.5 s, ten heartbeat periods; a busy machine can only
    hide a failure here, never invent one)."""
    transport = MangledPty()
    clock = ManualClock()
    fw = firmware(watchdog_s=0.2, clock=clock)
    handle = fw.handle
    fw.handle = lambda message: [] if getattr(message, "command", None) is Command.DISARM else handle(message)
    with serve(fw, transport, "pty"), open_device(f"serial://{transport.path}?{FAST}") as device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        assert wait_for(lambda: any(isinstance(m, Heartbeat) for m in transport.requests), 30.0)
        device.disarm()  # times out: never raises for a dead link
        assert fw.motor.armed
        heard = sum(isinstance(m, Heartbeat) for m in transport.requests)
        assert not wait_for(lambda: sum(isinstance(m, Heartbeat) for m in transport.requests) > heard, 0.5)
        clock.advance(0.21)
        assert wait_for(lambda: not fw.motor.armed, 30.0)
        assert fw.faults & Fault.WATCHDOG


def test_garbage_and_frames_split_across_writes_are_survived():
    def mangle(message, frame):
        if isinstance(message, Sample) and message.seq % 3:
            return [frame[:5], frame[5:]]  # a frame arriving in two reads
        return b"\x00\xde\xad\xbe\xef\x00" + frame  # noise first: a malformed run, then the frame

    transport = MangledPty(mangle)
    with serve(firmware(), transport, "pty"):
        device = open_device(f"serial://{transport.path}")
        samples = exercise(device)
    assert len(samples) > 0
    assert device.link_noise()["malformed"] + device.link_noise()["bad_crc"] > 0


def test_a_bad_checksum_is_dropped_and_the_request_retried_once():
    corrupted = []

    def mangle(message, frame):
        if isinstance(message, Reply) and message.command is Command.ARM and not corrupted:
            corrupted.append(message)
            frame = bytearray(frame)
            frame[3] ^= 0x40
            return bytes(frame)
        return frame

    transport = MangledPty(mangle)
    fw = firmware()
    with serve(fw, transport, "pty"), open_device(f"serial://{transport.path}?{FAST}") as device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        arms = [r for r in transport.requests if getattr(r, "command", None) is Command.ARM]
        assert len(arms) == 2 and arms[0].tag == arms[1].tag  # resent with the same tag...
        assert fw.motor.armed  # ...and answered from the device's reply cache, not run twice
        assert device.link_noise()["bad_crc"] == 1


def test_no_reply_retries_with_backoff_then_times_out(monkeypatch):
    transport = MangledPty(lambda message, frame: b"" if getattr(message, "command", None) is Command.GET_GAINS else frame)
    with serve(firmware(), transport, "pty"), open_device(f"serial://{transport.path}?{FAST}") as device:
        # the request loop's clock moves by exactly what each wait asked for: the schedule, not the machine's speed
        clock, waits = ManualClock(), []
        receive = device._link.receive

        def timed_receive(timeout_s):
            waits.append(timeout_s)
            message = receive(timeout_s)
            if message is None:
                clock.advance(timeout_s)
            return message

        monkeypatch.setattr(protocol_device, "time", SimpleNamespace(monotonic=clock))
        monkeypatch.setattr(device._link, "receive", timed_receive)
        with pytest.raises(DeviceTimeout, match=r"GET_GAINS after 3 attempts \(0.35 s\)"):
            device.gains()
        assert waits == pytest.approx([0.05, 0.1, 0.2], abs=1e-12)  # 50, 100, 200 ms: doubling timeouts
        assert clock.now == pytest.approx(0.35)
    tries = [r for r in transport.requests if getattr(r, "command", None) is Command.GET_GAINS]
    assert len(tries) == 3 and len({r.tag for r in tries}) == 1


def test_a_reply_with_an_unexpected_tag_is_ignored():
    def mangle(message, frame):
        if isinstance(message, Reply) and message.command is Command.GET_GAINS:
            stale = Reply(message.command, (message.tag + 100) & 0xFF, {"pos_gain_per_s": -1.0, "vel_gain": -1.0,
                                                                        "vel_integrator_gain": -1.0})
            return encode_frame(encode_device(stale)) + frame
        return frame

    transport = MangledPty(mangle)
    with serve(firmware(), transport, "pty"), open_device(f"serial://{transport.path}?{FAST}") as device:
        assert device.gains().pos_gain_per_s > 0  # the genuine reply, not the stale one
        assert device.link_noise()["ignored Reply"] == 1


def test_a_lost_sample_is_detected_not_ignored():
    dropped = []

    def mangle(message, frame):
        if isinstance(message, Sample) and message.seq == 7 and not dropped:
            dropped.append(message)
            return b""
        return frame

    transport = MangledPty(mangle)
    with serve(firmware(), transport, "pty"), open_device(f"serial://{transport.path}?{FAST}") as device:
        with pytest.raises(DeviceProtocolError, match="received 19 of 20 samples.*1 lost"):
            device.stream(0.02, rate_hz=1000.0)
        assert len(device.stream(0.02, rate_hz=1000.0)) == 20  # the link carries on


def test_a_device_reset_mid_run_aborts_cleanly_and_the_link_recovers():
    transport = PtyTransport()
    fw = firmware()
    with serve(fw, transport, "pty"), open_device(f"serial://{transport.path}?{FAST}") as device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        fw.request_reset()
        with pytest.raises(DeviceReset, match="restarted"):
            for _ in range(50):
                device.stream(0.01, rate_hz=1000.0)
        assert not fw.motor.armed and fw.session  # handshake done again
        assert len(device.stream(0.01, rate_hz=1000.0)) == 10


def test_closing_the_pty_is_a_disconnect_and_exit_still_works():
    transport = PtyTransport()
    server = serve(firmware(), transport, "pty")
    device = open_device(f"serial://{transport.path}?{FAST}")
    with pytest.raises(DeviceDisconnected):
        with device:
            device.stream(0.01)
            server.stop()  # the adapter is unplugged: reads fail with EIO
            device.stream(0.01)


def test_loop_url_hears_only_its_own_requests_and_times_out():
    with pytest.raises(DeviceTimeout, match="HELLO"):
        open_device("serial://loop://?timeout=0.02&retries=1").open()


@pytest.mark.parametrize("url,error,message", [
    ("serial://", InputError, "name a port"),
    ("serial:///dev/pts/1?baud=fast", InputError, "baud='fast'"),
    ("serial:///dev/pts/1?parity=E", InputError, "unknown option 'parity'"),
    ("serial:///dev/nonexistent-port", DeviceDisconnected, "cannot open the port"),
])
def test_bad_serial_urls(url, error, message):
    with pytest.raises(error, match=message):
        open_device(url).open()


def test_url_options_reach_the_backend():
    device = open_device("serial://socket://127.0.0.1:9?baud=115200&timeout=0.2&retries=5")
    assert isinstance(device, SerialDevice)
    assert (device.port_url, device.baud, device.timeout_s, device.retries) == ("socket://127.0.0.1:9", 115200, 0.2, 5)
