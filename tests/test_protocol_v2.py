"""Protocol v2 against the lock-stepped simulator (fast and deterministic): MOVE runs on the
device clock and ends exactly on target, boxcar decimation is the mean of its cycles, HELLO
negotiates (v1 devices, strict ones included, keep working), the retry cache and a second
STREAM behave as docs/protocol.md says, and the line model queues and drops as hardware does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavcal.device import ControlMode, open_device
from mavcal.device.values import ramp_duration_s
from mavcal.protocol.messages import Command, ErrorCode, ErrorReply, Reply, Request, Sample, StreamEnd, StreamStatus
from mavcal.sim import SimMotor
from mavcal.sim.pacing import LineModel
from mavcal.sim.server import SimFirmware
from mavcal.sim.server_serial import PtyTransport

from .test_transport_fakes import exercise, firmware, serve


def _armed(url: str):
    device = open_device(url).__enter__()
    device.set_mode(ControlMode.POSITION)
    device.arm()
    return device


@pytest.mark.parametrize("accel", [0.0, 20.0])
def test_a_move_runs_on_the_device_and_lands_exactly_on_target(accel):
    device = _armed("sim://gbm2804?seed=2")
    try:
        start = float(device.read_state()["setpoint_rad"])
        target = start + 0.3 + 1e-7  # not a whole number of cycles at the speed
        samples = device.move(start, target, 2.0, accel_rad_s2=accel, rate_hz=8000.0)
        later = device.stream(0.05)
    finally:
        device.__exit__(None, None, None)
    assert later["setpoint_rad"][-1] == target  # exactly, not within a cycle's step
    speed = np.diff(samples["setpoint_rad"]) * 8000.0
    assert speed.max() <= 2.0 + 1e-9
    if accel:  # speeds up and slows down within the limit (the landing cycle brakes at most 2x)
        arrived = int(np.flatnonzero(samples["setpoint_rad"] == target)[0])
        assert arrived == pytest.approx(ramp_duration_s(0.3, 2.0, accel) * 8000.0, rel=0.01)
        change = np.abs(np.diff(speed[:arrived])) * 8000.0
        assert change[:-1].max() <= accel * 1.01 and change.max() <= 2 * accel


def test_ramp_duration_is_trapezoidal_or_triangular():
    assert ramp_duration_s(1.0, 2.0) == 0.5
    assert ramp_duration_s(1.0, 2.0, 4.0) == pytest.approx(0.5 + 0.5)  # 1 rad at 2 rad/s, 0.5 s of ramps
    assert ramp_duration_s(0.25, 2.0, 4.0) == pytest.approx(2 * math.sqrt(0.25 / 4.0))  # never reaches 2 rad/s


def test_a_boxcar_sample_is_the_mean_of_its_cycles():
    from mavcal.profiles import load_profile
    from mavcal.sim import kernel as k

    every, averaged = (SimMotor(load_profile("gbm2804"), seed=5) for _ in range(2))
    for m in (every, averaged):
        m.arm(k.MODE_POSITION)
        m.set_position(m.last_sample()[k.O_ANGLE], 1.0)
    rows = every.run_steps(80, 1)
    means = averaged.run_steps(80, 8, average=True)
    columns = [c for c in range(k.N_OUT) if c != k.O_FAULT]
    assert np.allclose(means[:, columns], rows.reshape(10, 8, k.N_OUT).mean(axis=1)[:, columns], rtol=0, atol=1e-12)


def test_a_boxcars_gain_is_the_mean_of_its_cycles_phasors():
    """The mean of 8 cycles at 8 kHz: order 84 at 0.5 rad/s (6.68 Hz) passes at about the sinc of half
    the window's phase (0.021 rad), 1 kHz (one period per window) not at all."""
    from mavcal.analysis.spectrum import boxcar_gain

    assert float(boxcar_gain(84 * 0.5 / (2 * math.pi), 8, 8000.0)) == pytest.approx(math.sin(0.021) / 0.021, rel=1e-4)
    assert float(boxcar_gain(1000.0, 8, 8000.0)) == pytest.approx(0.0, abs=1e-12)
    phases = 2 * math.pi * 300.0 * np.arange(8) / 8000.0
    assert float(boxcar_gain(300.0, 8, 8000.0)) == pytest.approx(abs(np.mean(np.exp(1j * phases))))


def test_a_v2_host_negotiates_down_to_a_v1_device_and_still_collects():
    transport = PtyTransport()
    with serve(firmware(protocol_version=1), transport, "pty"):
        with open_device(f"serial://{transport.path}") as device:
            assert device.protocol_version == 1
            assert not device.decimation(1000.0).boxcar  # v1: every k-th cycle
        over_v1 = exercise(open_device(f"serial://{transport.path}"))
    assert len(over_v1) > 100 and np.isfinite(over_v1["effort"]).all()


class StrictV1(SimFirmware):
    """A v1 device that refuses any HELLO but version 1 (as v1 allowed)."""

    def handle(self, message):
        if isinstance(message, Request) and message.command is Command.HELLO and message.args["protocol_version"] != 1:
            return [ErrorReply(int(Command.HELLO), message.tag, ErrorCode.BAD_ARGUMENT, 0, "version 1 only")]
        return super().handle(message)


def test_a_strict_v1_device_that_refuses_hello_v2_is_asked_again_for_v1():
    from mavcal.profiles import load_profile

    transport = PtyTransport()
    strict = StrictV1(SimMotor(load_profile("gbm2804"), seed=3), protocol_version=1)
    with serve(strict, transport, "pty"), open_device(f"serial://{transport.path}") as device:
        assert device.protocol_version == 1
        device.set_mode(ControlMode.POSITION)
        device.arm()
        start = float(device.read_state()["setpoint_rad"])
        device.move(start, start + 0.1, 1.0, rate_hz=1000.0)  # host-side stepping
        assert float(device.read_state()["setpoint_rad"]) == start + 0.1


def _hello(fw):
    fw.handle(Request(Command.HELLO, 1, {"protocol_version": 2}))


def test_a_resent_chunk_with_the_same_tag_but_other_values_is_executed_again():
    fw = firmware()
    _hello(fw)
    fw.handle(Request(Command.TABLE_BEGIN, 2, {"size": 2, "units": 0}))
    import zlib

    bad = np.array([1.0, 2.0], "<f4")
    first = fw.handle(Request(Command.TABLE_CHUNK, 3, {"offset": 0, "crc32": zlib.crc32(bad.tobytes()) ^ 1,
                                                        "values": bad}))
    assert isinstance(first[0], ErrorReply) and first[0].code == ErrorCode.BAD_CRC
    good = fw.handle(Request(Command.TABLE_CHUNK, 3, {"offset": 0, "crc32": zlib.crc32(bad.tobytes()), "values": bad}))
    assert isinstance(good[0], Reply)  # not the cached BAD_CRC
    assert fw.handle(Request(Command.TABLE_COMMIT, 4, {"crc32": zlib.crc32(bad.tobytes())}))[0].command is Command.TABLE_COMMIT


def test_a_stream_request_during_a_stream_stops_the_first():
    fw = firmware()
    _hello(fw)
    fw.handle(Request(Command.STREAM, 2, {"decimation": 8, "count": 1000, "average": 1}))
    out = fw.handle(Request(Command.STREAM, 3, {"decimation": 4, "count": 10, "average": 0}))
    assert isinstance(out[0], StreamEnd) and out[0].tag == 2 and out[0].status is StreamStatus.STOPPED
    assert out[1] == Reply(Command.STREAM, 3, {"cycles": 4, "average": 0})
    sent = [m for _ in range(3) for m in fw.poll()]
    assert [m.seq for m in sent if isinstance(m, Sample)] == list(range(10)) and all(m.tag == 3 for m in sent)


def test_the_line_model_sends_at_its_rate_queues_replies_and_drops_samples_that_do_not_fit():
    now = [0.0]
    line = LineModel(units_per_s=1000.0, queue_units=100.0, clock=lambda: now[0])
    for i in range(5):
        line.offer(f"sample {i}", 40.0, droppable=True)  # 40 ms each; the queue holds 100 units
    line.offer("reply", 40.0, droppable=False)
    assert line.dropped == 3  # samples 0 and 1 fit (80 of 100 units), 2..4 do not
    assert line.due() == []
    now[0] = 0.04
    assert line.due() == ["sample 0"]
    now[0] = 0.12
    assert line.due() == ["sample 1", "reply"]  # the reply waited for the line, it was not dropped


@pytest.mark.parametrize("cycles", [16, 755, 3200])
def test_a_paced_stream_sends_one_sample_per_period_however_many_cycles_each_averages(cycles):
    """On the wall clock (here a manual one, polled every 2 ms as the serve loop does), a paced stream
    sends a sample each ``cycles`` control cycles. Samples of more cycles than the pacer's burst cap
    (400: 50 ms) were never due; at the cap, each ran ahead of the reset clock and came every other
    period."""
    now = [0.0]
    fw = firmware(speed=1.0, clock=lambda: now[0])
    _hello(fw)
    fw.handle(Request(Command.STREAM, 2, {"decimation": cycles, "count": 1000, "average": 1}))
    period = cycles * fw.motor.dt_s
    times = []
    while now[0] < 20 * period:
        now[0] += 0.002
        times += [now[0] for m in fw.poll() if isinstance(m, Sample)]
    assert len(times) >= 19 and np.allclose(np.diff(times), period, atol=0.0021)
