"""``mavcal fit``."""

from ._pending import pending

command = pending("fit", "Fit a harmonic cogging model to recordings")
