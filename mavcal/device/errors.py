"""The device error family: what a backend raises when it cannot do as asked, each with its
exit code (python-can's ``CanError`` family is the model)."""

from __future__ import annotations

import numpy as np

from ..errors import ExitCode, MavcalError
from .values import SAMPLE_DTYPE, Fault


class DeviceError(MavcalError):
    """Cannot talk to the device as expected."""

    exit_code = ExitCode.DEVICE


class DeviceTimeout(DeviceError):
    """The device did not answer in time."""


class DeviceDisconnected(DeviceError):
    """The link to the device is gone."""


class DeviceProtocolError(DeviceError):
    """The device answered something the protocol does not allow."""


class DeviceUnsupported(DeviceError):
    """The device cannot do what was asked."""

    exit_code = ExitCode.UNSUPPORTED


class DeviceFault(DeviceError):
    """The device reported a fault and disarmed itself."""

    exit_code = ExitCode.FAULT

    def __init__(self, faults: Fault, message: str | None = None, samples: np.ndarray | None = None):
        self.faults = Fault(faults)
        self.samples = samples if samples is not None else np.empty(0, SAMPLE_DTYPE)
        super().__init__(message or f"device fault: {self.faults.describe()}")
