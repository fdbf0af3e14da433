"""``mavcal calibrate``."""

from ._pending import pending

command = pending("calibrate", "Collect, fit, export, verify and report in one run")
