"""Devices: the transport-independent interface and the URL -> backend registry."""

from .base import (
    SAMPLE_DTYPE,
    Capability,
    CompensationTable,
    ControlMode,
    Device,
    DeviceDisconnected,
    DeviceError,
    DeviceFault,
    DeviceInfo,
    DeviceProtocolError,
    DeviceTimeout,
    DeviceUnsupported,
    DriverParameter,
    Fault,
    Gains,
)
from .registry import DeviceURL, backend, open_device, register_backend, schemes

__all__ = [
    "SAMPLE_DTYPE", "Capability", "CompensationTable", "ControlMode", "Device", "DeviceDisconnected",
    "DeviceError", "DeviceFault", "DeviceInfo", "DeviceProtocolError", "DeviceTimeout",
    "DeviceUnsupported", "DriverParameter", "DeviceURL", "Fault", "Gains", "backend", "open_device", "register_backend", "schemes",
]
