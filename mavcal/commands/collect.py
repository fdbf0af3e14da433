"""``mavcal collect``."""

from ._pending import pending

command = pending("collect", "Collect a cogging waveform from a device into an MCAP recording")
