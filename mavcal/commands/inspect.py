"""``mavcal inspect``."""

from ._pending import pending

command = pending("inspect", "Summarize an MCAP recording")
