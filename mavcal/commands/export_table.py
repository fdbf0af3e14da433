"""``mavcal export-table``."""

from ._pending import pending

command = pending("export-table", "Export a firmware lookup table from a cogging model")
