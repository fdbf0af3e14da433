"""The fleet's one combined progress display and its summary table.

Units report the same events a single ``calibrate`` shows (phase begin/advance/end, notes)
plus their serial and result. On a terminal one line per unit is redrawn in place; in logs
and pipes every finished phase and note is one line prefixed with the unit.
"""

from __future__ import annotations

import sys
from typing import TextIO

from ..errors import ExitCode, MavcalError


class FleetDisplayBase:
    """The silent display: ``event(index, kind, *args)`` per message from unit ``index``."""

    def __init__(self, urls: dict[int, str]):
        self.labels = {i: f"#{i} {url}" for i, url in urls.items()}

    def label(self, index: int) -> str:
        return self.labels[index]

    def event(self, index: int, kind: str, *args) -> None:
        if kind == "serial":
            self.labels[index] = f"#{index} {args[0]}"

    def close(self) -> None:
        """No more output."""


class FleetLines(FleetDisplayBase):
    """One line per finished phase, note and result, prefixed ``#N SERIAL``."""

    def __init__(self, urls: dict[int, str], stream: TextIO):
        super().__init__(urls)
        self.stream = stream
        self.titles: dict[int, str] = {}

    def _print(self, index: int, text: str) -> None:
        print(f"{self.label(index)}: {text}", file=self.stream, flush=True)

    def event(self, index: int, kind: str, *args) -> None:
        super().event(index, kind, *args)
        if kind == "begin":
            self.titles[index] = args[0]
        elif kind == "end":
            self._print(index, f"{self.titles.get(index, '')}: {args[0]}")
        elif kind == "note":
            self._print(index, args[0])
        elif kind == "result":
            self._print(index, verdict(args[0]))


class FleetBlock(FleetDisplayBase):
    """One status line per unit, the block redrawn in place on every event (a terminal)."""

    def __init__(self, urls: dict[int, str], stream: TextIO):
        super().__init__(urls)
        self.stream = stream
        self.status = {i: "waiting" for i in urls}
        self.phase: dict[int, tuple[str, int]] = {}
        self.drawn = 0

    def event(self, index: int, kind: str, *args) -> None:
        super().event(index, kind, *args)
        if kind == "start":
            self.status[index] = "starting"
        elif kind == "begin":
            self.phase[index] = (args[0], max(1, args[1]))
            self.status[index] = f"{args[0]} 0/{args[1]}"
        elif kind == "advance" and index in self.phase:
            title, total = self.phase[index]
            self.status[index] = f"{title} {args[0]}/{total} {args[1]}"
        elif kind in ("end", "note"):
            self.status[index] = args[0]
        elif kind == "result":
            self.status[index] = verdict(args[0])
        self._draw()

    def _draw(self) -> None:
        width = max(len(label) for label in self.labels.values())
        out = "\x1b[F" * self.drawn if self.drawn else ""
        for index in sorted(self.status):
            out += f"\r\x1b[K{self.label(index):<{width}}  {self.status[index]}"[:200] + "\n"
        self.stream.write(out)
        self.stream.flush()
        self.drawn = len(self.status)


def make_fleet_display(urls: dict[int, str], quiet: bool = False, stream: TextIO | None = None) -> FleetDisplayBase:
    """The display that suits ``stream`` (default stderr), like :func:`mavcal.progress.make_progress`."""
    stream = stream or sys.stderr
    if quiet:
        return FleetDisplayBase(urls)
    isatty = getattr(stream, "isatty", None)
    return FleetBlock(urls, stream) if isatty is not None and isatty() else FleetLines(urls, stream)


def verdict(result) -> str:
    """A unit's result in a few words."""
    if result.outcome == "error":
        return f"ERROR (exit {result.exit_code}): {result.error}"
    text = {"pass": "PASS", "fail": "FAIL", "unverified": "not verified"}[result.outcome]
    if result.reduction_rms_percent is not None:
        text += f", {result.reduction_rms_percent:.1f} % of the RMS ripple removed"
    return text


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.3g} %"


def summary_table(results) -> list[str]:
    """The units side by side: result, reduction, TRR before -> after, device time, directory."""
    head = ("unit", "device", "serial", "result", "reduction", "TRR before", "TRR after", "device time", "files")
    rows = [head]
    for r in results:
        result = "ERROR" if r.outcome == "error" else {"pass": "PASS", "fail": "FAIL", "unverified": "unverified"}[r.outcome]
        rows.append((f"#{r.index}", r.device_url, r.serial or "-", result if r.outcome != "error" else f"{result} {r.exit_code}",
                     "-" if r.reduction_rms_percent is None else f"{r.reduction_rms_percent:.1f} %",
                     _pct(r.trr_before), _pct(r.trr_after),
                     "-" if r.device_time_s is None else f"{r.device_time_s:.1f} s", r.outdir or "-"))
    widths = [max(len(row[c]) for row in rows) for c in range(len(head))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines += [f"#{r.index}: {r.error}" for r in results if r.error]
    passed = sum(r.outcome == "pass" for r in results)
    lines.append(f"{passed} of {len(results)} units passed")
    return lines


class FleetFailed(MavcalError):
    """A unit failed; the exit code is the first failing unit's (in device-list order)."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


def check_all_passed(results) -> None:
    """Raise :class:`FleetFailed` unless every unit ended as ``calibrate`` alone would exit 0
    (passed, or finished unverified under --no-verify)."""
    failed = [r for r in results if r.exit_code != ExitCode.OK]
    if failed:
        first = failed[0]
        raise FleetFailed(f"{len(failed)} of {len(results)} units failed (first: #{first.index} "
                          f"{first.serial or first.device_url}, exit {first.exit_code})", first.exit_code)
