"""``mavcal verify``."""

from ._pending import pending

command = pending("verify", "Verify a compensation table on the device")
