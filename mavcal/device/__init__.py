"""Devices: the transport-independent interface and the URL -> backend registry."""

from .base import Device
from .errors import DeviceDisconnected, DeviceError, DeviceFault, DeviceProtocolError, DeviceTimeout, DeviceUnsupported
from .registry import DeviceURL, backend, open_device, register_backend, schemes
from .values import SAMPLE_DTYPE, Capability, CompensationTable, ControlMode, DeviceInfo, DriverParameter, Fault, Gains

__all__ = [
    "SAMPLE_DTYPE", "Capability", "CompensationTable", "ControlMode", "Device", "DeviceDisconnected",
    "DeviceError", "DeviceFault", "DeviceInfo", "DeviceProtocolError", "DeviceTimeout",
    "DeviceUnsupported", "DriverParameter", "DeviceURL", "Fault", "Gains", "backend", "open_device", "register_backend", "schemes",
]
