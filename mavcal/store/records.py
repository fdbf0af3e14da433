"""What one run puts into the results database, built from what the run produced.

A :class:`RunRecord` is the row of ``runs`` plus its tags. The builders read a
:class:`~mavcal.calibrate.CalibrationSummary` or a :class:`~mavcal.verify.VerifyResult`;
the torque ripple ratio (TRR) of a run is the peak-to-peak of the direction-averaged holding
effort (mean removed), compensation off (before) and on (after), over the reference effort
the fit uses for the model's own TRR: the profile's current limit (x Kt when the effort unit
is Nm). Dimensionless; see docs/fleet.md.
"""

from __future__ import annotations

import dataclasses
import json
import re
import socket
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import TYPE_CHECKING, Any, Mapping

from .. import __version__
from ..errors import ExitCode, InputError

if TYPE_CHECKING:  # the store sits above the stages it records; it only reads their results
    from ..calibrate import CalibrationSummary
    from ..device import DeviceInfo
    from ..verify import VerifyResult

OUTCOMES = ("pass", "fail", "unverified", "error")
_TAG_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]{0,63}")


@dataclass(frozen=True)
class RunRecord:
    """One run: identity, outcome, figures (effort unit / dimensionless / s), file paths, tags."""

    kind: str
    serial: str
    started_at: datetime
    finished_at: datetime
    outcome: str
    passed: bool
    exit_code: int = 0
    tags: Mapping[str, str] = field(default_factory=dict)
    device_model: str | None = None
    profile: str | None = None
    station: str | None = None
    mavcal_version: str = __version__
    error: str | None = None
    effort_unit: str | None = None
    cogging_rms: float | None = None
    cogging_p2p: float | None = None
    orders: tuple[int, ...] | None = None
    trr_reference: float | None = None
    trr_before: float | None = None
    trr_after: float | None = None
    rms_before: float | None = None
    rms_after: float | None = None
    p2p_before: float | None = None
    p2p_after: float | None = None
    reduction_rms_percent: float | None = None
    reduction_p2p_percent: float | None = None
    noise_floor: float | None = None
    require_reduction_percent: float | None = None
    table_size: int | None = None
    table_dtype: str | None = None
    table_crc32: str | None = None
    device_time_s: float | None = None
    wall_s: float | None = None
    outdir: str | None = None
    model_path: str | None = None
    table_path: str | None = None
    report_path: str | None = None
    model_json: str | None = None
    run_id: str = field(default_factory=lambda: uuid.uuid4().hex)

    def __post_init__(self):
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, not {self.outcome!r}")
        if not self.serial:
            raise ValueError("a run needs the device's serial number")

    def row(self) -> dict[str, Any]:
        """The ``runs`` columns."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "tags"}
        out["orders"] = None if self.orders is None else json.dumps(list(self.orders))
        for name in ("started_at", "finished_at"):
            out[name] = out[name].astimezone(timezone.utc)
        return out

    @classmethod
    def from_row(cls, row: Mapping[str, Any], tags: Mapping[str, str]) -> RunRecord:
        values = {f.name: row[f.name] for f in dataclasses.fields(cls) if f.name != "tags"}
        values["orders"] = None if row["orders"] is None else tuple(json.loads(row["orders"]))
        for name in ("started_at", "finished_at"):  # SQLite hands back naive datetimes: they are UTC
            if values[name].tzinfo is None:
                values[name] = values[name].replace(tzinfo=timezone.utc)
        return cls(tags=dict(tags), **values)

    def as_dict(self) -> dict[str, Any]:
        out = self.row() | {"tags": dict(self.tags), "orders": None if self.orders is None else list(self.orders)}
        out.pop("model_json")
        out["started_at"], out["finished_at"] = self.started_at.isoformat(), self.finished_at.isoformat()
        return out


def parse_tags(pairs: tuple[str, ...] | list[str], what: str = "--tag") -> dict[str, str]:
    """``key=value`` strings into a dict; a malformed or repeated key is a one-line InputError."""
    tags: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not _TAG_KEY.fullmatch(key):
            raise InputError(f"{what} {pair!r}: expected key=value with a key of letters, digits, _ . - "
                             "(starting with a letter or _, at most 64 characters)")
        if key in tags:
            raise InputError(f"{what} {key!r} given twice")
        tags[key] = value.strip()
    return tags


@dataclass
class RunContext:
    """Who and what a run is about, known once the device is open."""

    kind: str
    info: DeviceInfo
    profile: str | None
    tags: Mapping[str, str]
    started_at: datetime = field(default_factory=lambda: datetime.now(timezone.utc))

    def record(self, outcome: str, passed: bool, exit_code: int = 0, **figures: Any) -> RunRecord:
        return RunRecord(kind=self.kind, serial=self.info.serial_number, started_at=self.started_at,
                         finished_at=datetime.now(timezone.utc), outcome=outcome, passed=passed,
                         exit_code=exit_code, tags=dict(self.tags), device_model=self.info.model,
                         profile=self.profile, station=socket.gethostname(), **figures)

    def error(self, exc: BaseException, exit_code: int) -> RunRecord:
        return self.record("error", False, exit_code, error=str(exc) or type(exc).__name__)


def _ratio(p2p: float | None, reference: float | None) -> float | None:
    return None if p2p is None or not reference else float(p2p) / reference


def _verify_figures(result: VerifyResult, reference: float | None) -> dict[str, Any]:
    h = result.ripple
    return {
        "effort_unit": result.effort_unit, "trr_reference": reference,
        "trr_before": _ratio(h["p2p_off"], reference), "trr_after": _ratio(h["p2p_on"], reference),
        "rms_before": h["rms_off"], "rms_after": h["rms_on"], "p2p_before": h["p2p_off"], "p2p_after": h["p2p_on"],
        "reduction_rms_percent": h["reduction_rms_percent"], "reduction_p2p_percent": h["reduction_p2p_percent"],
        "noise_floor": h["noise_floor"], "require_reduction_percent": result.require_reduction_percent,
    }


def _outcome(verified: VerifyResult | None) -> tuple[str, bool]:
    if verified is None:
        return "unverified", False
    return ("pass", True) if verified.passed else ("fail", False)


def calibration_record(context: RunContext, summary: CalibrationSummary) -> RunRecord:
    """The row of a finished ``calibrate`` (verified or not)."""
    q, model, verified = summary.model.quality, summary.model, summary.verify
    ratio = q.get("torque_ripple_ratio") or {}
    reference = ratio.get("reference_effort")
    files = summary.files
    figures: dict[str, Any] = {
        "effort_unit": model.effort_unit, "cogging_rms": q.get("cogging_rms"), "cogging_p2p": q.get("cogging_p2p"),
        "orders": tuple(h.order for h in model.harmonics), "trr_reference": reference,
        "trr_before": ratio.get("before"),
        "table_size": summary.table["size"], "table_dtype": summary.table["dtype"],
        "table_crc32": summary.table["crc32"], "wall_s": summary.wall_s,
        "device_time_s": summary.collect["device_time_s"] + (verified.device_time_s if verified else 0.0),
        "outdir": str(summary.outdir.resolve()),
        "model_path": _path(summary, files.get("model")),
        "table_path": _path(summary, files.get("table_json") or next((v for k, v in files.items() if k.startswith("table_")), None)),
        "report_path": _path(summary, files.get("report")),
        "model_json": model.to_json(),
    }
    if verified is not None and verified.effort_unit == model.effort_unit:
        figures |= _verify_figures(verified, reference)
    outcome, passed = _outcome(verified)
    return context.record(outcome, passed, ExitCode.VERIFY_FAILED if outcome == "fail" else ExitCode.OK, **figures)


def verify_record(context: RunContext, result: VerifyResult, reference: float | None,
                  table_path: str | None = None) -> RunRecord:
    """The row of a finished ``verify``; ``reference`` is the TRR reference effort (effort unit)."""
    figures = _verify_figures(result, reference) | {"device_time_s": result.device_time_s,
                                                    "table_path": table_path,
                                                    "table_size": result.table.get("size")}
    return context.record("pass" if result.passed else "fail", result.passed,
                          ExitCode.OK if result.passed else ExitCode.VERIFY_FAILED, **figures)


def _path(summary: CalibrationSummary, name: str | None) -> str | None:
    return None if name is None else str((summary.outdir / name).resolve())
