"""Progress display for long device procedures (collect, calibrate, verify).

A procedure reports phases (``begin`` with a total, ``advance``, ``end`` with a one-line
result) and notes (events worth a line). :func:`make_progress` picks the display: a
redrawn bar with ETA on a terminal, one line per finished phase otherwise, nothing with
``quiet``. Output goes to stderr so stdout stays free for ``--json``.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """The silent display; the base of the others."""

    def begin(self, title: str, total: int) -> None:
        """A phase of ``total`` steps starts."""

    def advance(self, done: int, detail: str = "") -> None:
        """``done`` of the phase's steps are finished; ``detail`` is a short status (e.g. the effort)."""

    def end(self, result: str) -> None:
        """The phase finished; ``result`` says how it went."""

    def note(self, text: str) -> None:
        """Something worth its own line (a bad point, a convergence estimate)."""

    def close(self) -> None:
        """No more output: finish any partly drawn line."""


class LineProgress(Progress):
    """One line per finished phase, and one per note (logs, pipes, CI)."""

    def __init__(self, stream: TextIO):
        self.stream = stream
        self.title = ""

    def begin(self, title: str, total: int) -> None:
        self.title = title

    def end(self, result: str) -> None:
        print(f"{self.title}: {result}", file=self.stream, flush=True)

    def note(self, text: str) -> None:
        print(f"  {text}", file=self.stream, flush=True)


class BarProgress(LineProgress):
    """A bar redrawn in place: steps done, phase title, detail, ETA from the wall clock."""

    width = 24

    def __init__(self, stream: TextIO, clock=time.monotonic):
        super().__init__(stream)
        self.clock = clock
        self.total = 0
        self.started = 0.0
        self.drawn = False

    def begin(self, title: str, total: int) -> None:
        super().begin(title, total)
        self.total, self.started = max(1, total), self.clock()
        self.advance(0)

    def advance(self, done: int, detail: str = "") -> None:
        filled = int(self.width * done / self.total)
        elapsed = self.clock() - self.started
        eta = f"ETA {_clock(elapsed / done * (self.total - done))}" if done else "ETA --:--"
        line = f"[{'#' * filled}{'.' * (self.width - filled)}] {done}/{self.total} {self.title}  {detail}  {eta}"
        self.stream.write("\r\x1b[K" + line)
        self.stream.flush()
        self.drawn = True

    def _clear(self) -> None:
        if self.drawn:
            self.stream.write("\r\x1b[K")
            self.drawn = False

    def end(self, result: str) -> None:
        self._clear()
        super().end(result)

    def note(self, text: str) -> None:
        self._clear()
        super().note(text)

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False


def make_progress(quiet: bool = False, stream: TextIO | None = None) -> Progress:
    """The display that suits ``stream`` (default stderr)."""
    stream = stream or sys.stderr
    if quiet:
        return Progress()
    isatty = getattr(stream, "isatty", None)
    return BarProgress(stream) if isatty is not None and isatty() else LineProgress(stream)


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60:d}:{seconds % 60:02d}" if seconds < 3600 else f"{seconds // 3600:d}h{seconds % 3600 // 60:02d}"
