"""Writing files so that a crash never leaves a half-written one behind."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .errors import InputError


def check_replaceable(path: str | Path) -> Path:
    """``path`` as an output mavcal may replace whole (a temporary file renamed over it): it must
    not be a device, pipe or directory. Renaming over ``/dev/null`` as root would destroy the
    device node for every program on the machine."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise InputError(f"{path}: not a regular file (mavcal writes its outputs whole, by renaming a finished "
                         "file over the old one); give a file path")
    return path


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename over ``path``."""
    path = check_replaceable(path)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise write_error(path, exc) from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; finished files follow the umask
        with os.fdopen(fd, "wb") as handle:
            handle.write(raw)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise write_error(path, exc) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


MAX_JSON_DEPTH = 64  # mavcal's documents nest a few levels; far deeper is a hostile or broken file


def write_error(path: str | Path, exc: OSError) -> InputError:
    """The one-line error for a file or directory that cannot be written: path and OS reason."""
    return InputError(f"{path}: cannot write ({exc.strerror or exc})")


def make_dir(path: str | Path) -> Path:
    """``mkdir -p`` with a one-line InputError (read-only file system, permission...)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise write_error(path, exc) from None
    return path


def read_json(path: str | Path, what: str):
    """Parse the JSON file ``path``; a missing or unreadable file, or one nested deeper than
    MAX_JSON_DEPTH, is a one-line InputError naming the file and ``what`` it should have been."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except RecursionError:
        raise InputError(f"{path}: not a readable {what} (nested deeper than {MAX_JSON_DEPTH} levels)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not a readable {what} ({exc})") from None
    if json_depth(data) > MAX_JSON_DEPTH:
        raise InputError(f"{path}: not a readable {what} (nested deeper than {MAX_JSON_DEPTH} levels)")
    return data


def json_depth(data) -> int:
    """Nesting depth of parsed JSON (a scalar is 0, ``[1]`` is 1), without recursion."""
    depth, level = 0, [data]
    while True:
        containers = [node for node in level if isinstance(node, (dict, list))]
        if not containers:
            return depth
        depth += 1
        level = [child for node in containers for child in (node.values() if isinstance(node, dict) else node)]


def check_document(data, schema: str, version: int, source: str, what: str) -> None:
    """A versioned mavcal JSON document: the right ``schema`` name and a ``version`` this
    mavcal reads, or a one-line InputError naming ``source``."""
    if not isinstance(data, dict) or data.get("schema") != schema:
        raise InputError(f"{source}: not a mavcal {what} (schema {schema!r} expected)")
    if data.get("version") != version:
        raise InputError(f"{source}: {what} version {data.get('version')!r} is not supported (this mavcal reads {version})")
