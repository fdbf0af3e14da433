"""Ctrl-C and SIGTERM as exceptions that never land inside a file write.

Python raises a signal's exception between any two bytecodes, so one that arrives while the MCAP
writer is half-way through a record leaves a record that is half the old message and half the
log line the abort then writes: the recording no longer reads. :func:`handle` (the handler the
CLI and the fleet's unit processes install) raises ``KeyboardInterrupt`` / :class:`Terminated`
at once, except inside :func:`deferred`, where it is held until the block is done.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

from .errors import Terminated

_depth = 0  # how deep in deferred() blocks the main thread is
_pending: BaseException | None = None  # what arrived there, raised when the outermost block ends


def _exception(signum: int) -> BaseException:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated()


def handle(signum, frame) -> None:
    """The SIGINT / SIGTERM handler: raise now, or once the write under way is whole."""
    global _pending
    if _depth:
        _pending = _pending or _exception(signum)
        return
    raise _exception(signum)


def install() -> dict[int, object]:
    """Install :func:`handle` for SIGINT and SIGTERM; the previous handlers, to restore.
    Only the main thread may install handlers: elsewhere this does nothing. A SIGINT the process
    was started ignoring (``nohup``, a background job) stays ignored, as Python itself leaves it."""
    previous = {}
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            if signum == signal.SIGINT and signal.getsignal(signum) is signal.SIG_IGN:
                continue
            previous[signum] = signal.signal(signum, handle)
    except ValueError:  # not the main thread: leave signals alone
        pass
    return previous


def restore(previous: dict[int, object]) -> None:
    for signum, handler in previous.items():
        signal.signal(signum, handler)


@contextmanager
def deferred() -> Iterator[None]:
    """A block a signal does not interrupt: its exception is raised when the block ends (if the
    block raised, that propagates and the signal's waits for the next block). Only the main
    thread counts: signals are handled there, and another thread's block must not hold them."""
    global _depth, _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
    if not _depth and _pending is not None:
        pending, _pending = _pending, None
        raise pending
