"""``sim://PROFILE?seed=N&unit=K`` — the physics simulator as an in-process device.

PROFILE is a shipped profile name or a path to a profile file. ``unit`` picks which motor
of the profile's population (its serial number); ``seed`` picks the noise sequence.
``inject=KIND@cmdN`` (KIND: overcurrent, disconnect) makes the N-th position command
trigger that failure, for testing how callers cope (a move counts as a position command). The simulated clock only advances
inside :meth:`SimDevice.stream` and :meth:`SimDevice.read_state`.
"""

from __future__ import annotations

import re

import numpy as np

from .. import __version__
from ..errors import InputError
from ..profiles import load_profile
from ..sim import SimMotor
from ..sim import kernel as k
from ..sim.motor import MAX_TABLE_SIZE, samples_from_rows
from .base import Device
from .errors import DeviceDisconnected, DeviceFault
from .registry import DeviceURL
from .values import (
    Capability,
    CompensationTable,
    ControlMode,
    Decimation,
    DeviceInfo,
    DriverParameter,
    Fault,
    Gains,
    cycles_for_rate,
    ramp_duration_s,
)

_MODES = {
    ControlMode.IDLE: k.MODE_IDLE,
    ControlMode.POSITION: k.MODE_POSITION,
    ControlMode.VELOCITY: k.MODE_VELOCITY,
    ControlMode.EFFORT: k.MODE_EFFORT,
}
_INJECT = re.compile(r"^(overcurrent|disconnect)@cmd(\d+)$")


class SimDevice(Device):
    scheme = "sim"

    def __init__(self, motor: SimMotor, inject: tuple[str, int] | None = None):
        self.motor = motor  # ground truth lives in motor.truth: for tests, not for calibration
        self._inject = inject
        self._position_commands = 0
        self._connected = False
        self._table: CompensationTable | None = None
        self._mode = ControlMode.IDLE

    @classmethod
    def from_url(cls, url: DeviceURL) -> SimDevice:
        url.check_params({"seed", "unit", "inject"})
        if not url.target:
            raise InputError(f"device URL {url.text!r}: name a profile, e.g. sim://gbm2804")
        seed = url.number("seed", int, 0, minimum=0)
        unit = url.number("unit", int, 0, minimum=0)
        inject = None
        if "inject" in url.params:
            match = _INJECT.match(url.params["inject"])
            if not match or int(match.group(2)) < 1:  # commands count from 1: @cmd0 would never fire
                raise InputError(f"device URL {url.text!r}: inject must look like overcurrent@cmd40 or disconnect@cmd40 "
                                 "(the N-th position command, N >= 1)")
            inject = (match.group(1), int(match.group(2)))
        return cls(SimMotor(load_profile(url.target), unit=unit, seed=seed), inject)

    # --- link -----------------------------------------------------------------------
    def open(self) -> None:
        self._connected = True

    def close(self) -> None:
        self.motor.disarm()
        self._connected = False

    def _link(self) -> SimMotor:
        if not self._connected:
            raise DeviceDisconnected(f"simulated {self.motor.profile.name}: not connected")
        return self.motor

    def info(self) -> DeviceInfo:
        pr = self._link().profile
        return DeviceInfo(
            vendor="mavcal",
            model=f"simulator/{pr.name}",
            firmware=f"mavcal-sim {__version__}",
            serial_number=self.motor.truth.serial_number,
            cpr=pr.encoder.cpr,
            effort_unit=pr.controller.effort_unit,
            loop_rate_hz=pr.controller.loop_rate_hz,
            capabilities=frozenset(Capability),
            effort_limit=pr.limits.current_a,
            max_table_size=MAX_TABLE_SIZE,
        )

    # --- control --------------------------------------------------------------------
    def arm(self) -> None:
        motor = self._link()
        if motor.faults:
            raise DeviceFault(Fault(motor.faults), "cannot arm: clear the device fault first")
        motor.arm(_MODES[self._mode])

    def disarm(self) -> None:
        self.motor.disarm()  # works even when the link is down: the firmware's watchdog would

    def set_mode(self, mode: ControlMode) -> None:
        self._link().set_mode(_MODES[mode])
        self._mode = mode

    def set_gains(self, gains: Gains) -> None:
        self._link().set_gains(gains.pos_gain_per_s, gains.vel_gain, gains.vel_integrator_gain)

    def gains(self) -> Gains:
        return Gains(*self._link().gains)

    def command_position(self, angle_rad: float, velocity_rad_s: float = 0.0, effort_ff: float = 0.0) -> None:
        self._count_position_command()
        self._link().set_position(angle_rad, velocity_rad_s, effort_ff)

    def _count_position_command(self) -> None:
        """Position commands and moves count for ``inject=KIND@cmdN``."""
        motor = self._link()
        self._position_commands += 1
        if self._inject and self._inject[1] == self._position_commands:
            if self._inject[0] == "disconnect":
                motor.disarm()  # the firmware's host watchdog
                self._connected = False
                raise DeviceDisconnected(f"simulated {motor.profile.name}: link lost (injected)")
            motor.inject_overcurrent()

    def command_velocity(self, velocity_rad_s: float) -> None:
        self._link().set_velocity(velocity_rad_s)

    def command_effort(self, effort: float) -> None:
        self._link().set_effort(effort)

    runs_moves = True

    def start_move(self, start_rad: float, target_rad: float, speed_rad_s: float, accel_rad_s2: float = 0.0) -> float:
        """The firmware runs the ramp (from its setpoint, ending exactly on target)."""
        self._count_position_command()
        self._link().move(target_rad, speed_rad_s, accel_rad_s2)
        return ramp_duration_s(target_rad - start_rad, speed_rad_s, accel_rad_s2)

    def end_move(self, target_rad: float) -> None:
        pass  # the firmware ends the move on target by itself

    def read_state(self) -> np.void:
        return self.stream(self.motor.dt_s)[-1]

    def decimation(self, rate_hz: float | None) -> Decimation:
        loop = self._link().profile.controller.loop_rate_hz
        return Decimation(cycles_for_rate(loop, rate_hz), True, loop)

    def stream(self, duration_s: float, rate_hz: float | None = None) -> np.ndarray:
        """Boxcar-averaged samples (:meth:`decimation`) over ``duration_s`` of simulated time."""
        motor = self._link()
        decimation = self.decimation(rate_hz).cycles
        steps = max(decimation, int(round(duration_s * motor.profile.controller.loop_rate_hz / decimation)) * decimation)
        samples = samples_from_rows(motor.run_steps(steps, decimation, average=True))
        if motor.faults:
            raise DeviceFault(Fault(motor.faults), samples=samples)
        return samples

    # --- compensation ---------------------------------------------------------------
    def upload_table(self, table: CompensationTable) -> None:
        if table.size > MAX_TABLE_SIZE:
            raise InputError(f"compensation table has {table.size} values; the device holds at most {MAX_TABLE_SIZE}")
        self._link().set_table(table.values)
        self._table = table

    def set_compensation(self, enabled: bool) -> None:
        motor = self._link()
        if enabled and self._table is None:
            raise InputError("no compensation table on the device: upload one first")
        motor.set_compensation(enabled)

    def compensation(self) -> tuple[CompensationTable | None, bool]:
        return self._table, self._link().compensation_enabled

    def clear_faults(self) -> None:
        self._link().clear_faults()

    # --- driver parameters ------------------------------------------------------------
    def driver_parameter(self, parameter: DriverParameter) -> float:
        return float(getattr(self._link(), parameter.value))  # SimMotor.pwm_frequency_hz, .deadtime_s

    def set_driver_parameter(self, parameter: DriverParameter, value: float) -> float:
        motor = self._link()
        if motor.armed:
            raise InputError(f"simulated {motor.profile.name}: disarm before changing the {parameter.label}")
        try:
            motor.set_driver(**{parameter.value: value})
        except ValueError as exc:
            raise InputError(f"simulated {motor.profile.name}: {exc}") from None
        return self.driver_parameter(parameter)
