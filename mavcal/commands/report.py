"""``mavcal report``."""

from ._pending import pending

command = pending("report", "Render an HTML or Markdown report of a calibration")
