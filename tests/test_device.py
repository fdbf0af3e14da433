"""open_device: URL parsing, backend choice, clear errors; disarm on every exit path."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from mavcal.device import (
    ControlMode,
    DeviceDisconnected,
    DeviceFault,
    Fault,
    open_device,
)
from mavcal.device.sim import SimDevice
from mavcal.errors import InputError


def test_sim_url_picks_the_simulator_backend():
    device = open_device("sim://gbm2804?seed=3&unit=2")
    assert isinstance(device, SimDevice)
    with device:
        info = device.info()
    assert info.serial_number == "SIM-GBM2804-00002"
    assert info.cpr == 16384 and info.effort_unit == "A"


@pytest.mark.parametrize(
    "url,message",
    [
        ("gbm2804", "expected SCHEME://TARGET"),
        ("warp://x", "unknown scheme 'warp'"),
        ("sim://", "name a profile"),
        ("sim://nosuch", "no profile named 'nosuch'"),
        ("sim://gbm2804?seed=abc", "seed='abc' is not an integer"),
        ("sim://gbm2804?unit=-1", "unit must be >= 0"),
        ("sim://gbm2804?sed=1", "unknown option 'sed'"),
        ("sim://gbm2804?inject=explode", "inject must look like"),
        ("sim://gbm2804?seed=1&seed=2", "repeated"),
    ],
)
def test_bad_urls_are_input_errors(url, message):
    with pytest.raises(InputError, match=message):
        open_device(url)


def test_bad_url_on_the_cli_is_one_line_exit_2(run_cli):
    result = run_cli("sim", "run", "--profile", "nosuch")
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and "no profile named" in result.output


def _armed_holding(device):
    device.set_mode(ControlMode.POSITION)
    device.arm()
    device.stream(0.05)
    assert device.motor.armed


def test_disarm_on_exception():
    device = open_device("sim://gbm2804")
    with pytest.raises(RuntimeError):
        with device:
            _armed_holding(device)
            raise RuntimeError("boom")
    assert not device.motor.armed


def test_disarm_on_keyboard_interrupt():
    device = open_device("sim://gbm2804")
    with pytest.raises(KeyboardInterrupt):
        with device:
            _armed_holding(device)
            raise KeyboardInterrupt
    assert not device.motor.armed


def test_ctrl_c_and_sigterm_in_the_cli_disarm(run_cli, monkeypatch):
    """The CLI maps Ctrl-C to exit 130 and SIGTERM to 143, and the motor ends disarmed."""
    before = signal.getsignal(signal.SIGTERM)
    seen = []
    real_stream = SimDevice.stream

    def interrupted(self, duration_s, rate_hz=None):
        seen.append(self)
        real_stream(self, duration_s, rate_hz)
        raise KeyboardInterrupt

    monkeypatch.setattr(SimDevice, "stream", interrupted)
    result = run_cli("sim", "run", "--points", "4")
    assert result.exit_code == 130 and "interrupted" in result.output
    assert seen and not seen[-1].motor.armed

    def terminated(self, duration_s, rate_hz=None):
        seen.append(self)
        real_stream(self, duration_s, rate_hz)
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM handler did not raise")

    monkeypatch.setattr(SimDevice, "stream", terminated)
    result = run_cli("sim", "run", "--points", "4")
    assert result.exit_code == 143 and "terminated" in result.output
    assert not seen[-1].motor.armed
    assert signal.getsignal(signal.SIGTERM) is before  # the CLI put the caller's handler back


def test_injected_overcurrent_faults_and_disarms():
    with open_device("sim://gbm2804?inject=overcurrent@cmd2") as device:
        _armed_holding(device)
        start = float(device.read_state()["angle_rad"])
        device.command_position(start)
        device.stream(0.01)
        device.command_position(start)
        with pytest.raises(DeviceFault) as caught:
            device.stream(0.05)
        assert Fault.OVERCURRENT in caught.value.faults
        assert caught.value.samples.size > 0
        assert not device.motor.armed
        with pytest.raises(DeviceFault):
            device.arm()
        device.clear_faults()
        device.arm()
        assert device.motor.armed


def test_injected_disconnect():
    with open_device("sim://gbm2804?inject=disconnect@cmd1") as device:
        _armed_holding(device)
        with pytest.raises(DeviceDisconnected):
            device.command_position(0.0)
        assert not device.motor.armed
        with pytest.raises(DeviceDisconnected):
            device.stream(0.01)


def test_large_setpoint_step_trips_position_error():
    with open_device("sim://gbm2804") as device:
        _armed_holding(device)
        here = float(device.read_state()["angle_rad"])
        device.command_position(here + 1.0)
        with pytest.raises(DeviceFault) as caught:
            device.stream(0.1)
        assert Fault.POSITION_ERROR in caught.value.faults
        assert not device.motor.armed


def test_stream_rate_and_simulated_clock():
    with open_device("sim://drone1306") as device:
        t0 = float(device.read_state()["time_s"])
        samples = device.stream(0.5, rate_hz=1000.0)
        cycles = device.decimation(1000.0).cycles
        dt = 1.0 / device.info().loop_rate_hz
    assert samples.size == 500
    assert np.allclose(np.diff(samples["time_s"]), 1e-3)
    # a sample is the mean of its cycles: its time is the middle of its window
    assert samples["time_s"][-1] == pytest.approx(t0 + 0.5 - (cycles - 1) / 2 * dt, abs=1e-9)
