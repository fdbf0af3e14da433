"""``--devices FILE``: the device list of a fleet run."""

from __future__ import annotations

import shlex
from pathlib import Path

from ..errors import InputError
from ..store import parse_tags


def read_device_list(path: str | Path) -> list[tuple[str, dict[str, str]]]:
    """One device per line: ``URL [key=value ...]``; the tags (e.g. ``price=12.50``) are that
    unit's, added to every ``--tag``. Blank lines and ``#`` comments are skipped."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the device list ({exc})") from None
    devices = []
    for number, line in enumerate(lines, 1):
        try:
            words = shlex.split(line, comments=True)
        except ValueError as exc:
            raise InputError(f"{path}:{number}: {exc}") from None
        if words:
            devices.append((words[0], parse_tags(words[1:], what=f"{path}:{number}: tag")))
    if not devices:
        raise InputError(f"{path}: no devices listed")
    return devices
