"""The fleet report (dissertation ch. 5): Table 5.1, Fig 5.13 and Fig 5.8 over the results database.

One row per unit: its latest ``calibrate`` run. Fig 5.13 plots TRR after against TRR before
with the least-squares line through the origin (slope, R²); Fig 5.8 plots both against a
numeric tag (``--x price``). Outliers are units far from the fleet's line; the yield is the
share of units whose latest calibration passed. The same figures go to ``fleet.json``.
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..analysis.fleet import fit_through_origin, fleet_yield, residual_outliers
from ..fileio import atomic_write
from ..store import RunRecord
from .figures import Figure, plt, png
from .page import figures_html, page

SCHEMA = "mavcal.fleet-report"
VERSION = 1


def latest_calibrations(runs: Sequence[RunRecord]) -> list[RunRecord]:
    """Each serial's most recent ``calibrate`` run, ordered by serial."""
    latest: dict[str, RunRecord] = {}
    for run in runs:
        if run.kind == "calibrate" and (run.serial not in latest or run.started_at >= latest[run.serial].started_at):
            latest[run.serial] = run
    return [latest[s] for s in sorted(latest)]


def _number(text: str | None) -> float | None:
    try:
        value = float(text) if text is not None else None
    except ValueError:
        return None
    return value if value is not None and math.isfinite(value) else None


def fleet_document(runs: Sequence[RunRecord], x_tag: str | None = None) -> dict[str, Any]:
    """Everything the report shows, as a JSON-ready dict (the ``fleet.json`` document)."""
    latest = latest_calibrations(runs)
    units = [{
        "serial": r.serial, "profile": r.profile, "started_at": r.started_at.isoformat(), "outcome": r.outcome,
        "pass": r.passed, "effort_unit": r.effort_unit, "cogging_rms": r.cogging_rms, "cogging_p2p": r.cogging_p2p,
        "trr_before": r.trr_before, "trr_after": r.trr_after, "reduction_rms_percent": r.reduction_rms_percent,
        "reduction_p2p_percent": r.reduction_p2p_percent, "orders": list(r.orders or ()),
        "device_time_s": r.device_time_s, "table_crc32": r.table_crc32, "tags": dict(r.tags), "outlier": False,
        "error": r.error, "outdir": r.outdir,
    } for r in latest]
    measured = [i for i, u in enumerate(units) if u["trr_before"] is not None and u["trr_after"] is not None]
    before = np.array([units[i]["trr_before"] for i in measured])
    after = np.array([units[i]["trr_after"] for i in measured])
    fit = None
    if len(measured) >= 2:
        line = fit_through_origin(before, after)
        fit = {"slope": line.slope, "r2": None if math.isnan(line.r2) else line.r2, "points": line.points,
               "model": "trr_after = slope * trr_before (least squares through the origin)"}
        for i, flagged in zip(measured, residual_outliers(before, after, line.slope)):
            units[i]["outlier"] = bool(flagged)
    good = fleet_yield(np.array([u["pass"] for u in units], bool))
    doc: dict[str, Any] = {
        "schema": SCHEMA, "version": VERSION, "units": units, "fit": fit,
        "yield": {"passed": good.passed, "units": good.units,
                  "percent": None if math.isnan(good.percent) else good.percent},
        "outliers": [u["serial"] for u in units if u["outlier"]],
        "trr": "peak-to-peak of the direction-averaged holding effort over the rated effort (docs/fleet.md)",
    }
    if x_tag is not None:
        values = {u["serial"]: _number(u["tags"].get(x_tag)) for u in units}
        doc["x"] = {"tag": x_tag, "values": {s: v for s, v in values.items() if v is not None},
                    "missing": sorted(s for s, v in values.items() if v is None)}
    return doc


def _scatter_figure(doc: dict) -> Figure | None:
    units = [u for u in doc["units"] if u["trr_before"] is not None and u["trr_after"] is not None]
    if not units or doc["fit"] is None:
        return None
    x = 100 * np.array([u["trr_before"] for u in units])
    y = 100 * np.array([u["trr_after"] for u in units])
    outlier = np.array([u["outlier"] for u in units])
    fit = doc["fit"]
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.scatter(x[~outlier], y[~outlier], color="#1f77b4", label="unit")
    if outlier.any():
        ax.scatter(x[outlier], y[outlier], color="#d62728", marker="x", s=70, label="outlier")
    for xi, yi, u in zip(x, y, units):
        ax.annotate(u["serial"], (xi, yi), fontsize=7, xytext=(3, 3), textcoords="offset points")
    line_x = np.array([0.0, x.max() * 1.05])
    r2 = "n/a" if fit["r2"] is None else f"{fit['r2']:.4f}"
    ax.plot(line_x, fit["slope"] * line_x, color="#111111", label=f"y = {fit['slope']:.4f} x, R² = {r2}")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("TRR before compensation [%]")
    ax.set_ylabel("TRR after compensation [%]")
    ax.legend()
    ax.grid(alpha=0.3)
    return Figure("trr-scatter", "TRR after vs before compensation (Fig 5.13)",
                  f"{fit['points']} units; least-squares line through the origin: slope {fit['slope']:.4f}, R² {r2}.",
                  png(fig))


def _tag_figure(doc: dict) -> Figure | None:
    x_doc = doc.get("x")
    if not x_doc or not x_doc["values"]:
        return None
    units = [u for u in doc["units"] if u["serial"] in x_doc["values"]]
    x = np.array([x_doc["values"][u["serial"]] for u in units])
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for key, label, color in (("trr_before", "nominal (before)", "#d62728"), ("trr_after", "compensated (after)", "#2ca02c")):
        pts = [(xi, 100 * u[key]) for xi, u in zip(x, units) if u[key] is not None]
        if pts:
            ax.scatter(*zip(*pts), color=color, label=label)
    ax.set_xlabel(x_doc["tag"])
    ax.set_ylabel("TRR [%]")
    ax.set_ylim(bottom=0)
    ax.legend()
    ax.grid(alpha=0.3)
    missing = f"; without a numeric {x_doc['tag']}: {', '.join(x_doc['missing'])}" if x_doc["missing"] else ""
    return Figure("trr-vs-tag", f"TRR against {x_doc['tag']} (Fig 5.8)",
                  f"{len(units)} units{missing}.", png(fig))


def fleet_figures(doc: dict) -> list[Figure]:
    return [f for f in (_scatter_figure(doc), _tag_figure(doc)) if f is not None]


def _pct(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{100 * x:.{digits}g} %"


def _g(x: float | None, unit: str | None = "") -> str:
    return "-" if x is None else f"{x:.4g} {unit or ''}".strip()


TABLE_HEAD = ("serial", "profile", "cogging RMS", "cogging p2p", "TRR before", "TRR after", "reduction (RMS)",
              "orders", "device time", "result")


def table_rows(doc: dict) -> list[tuple[str, ...]]:
    """Table 5.1, one row per unit, as text cells."""
    rows = []
    for u in doc["units"]:
        orders = u["orders"]
        shown = ", ".join(map(str, orders[:6])) + (f" (+{len(orders) - 6})" if len(orders) > 6 else "")
        result = {"pass": "PASS", "fail": "FAIL", "unverified": "unverified", "error": "ERROR"}[u["outcome"]]
        rows.append((u["serial"], u["profile"] or "-", _g(u["cogging_rms"], u["effort_unit"]),
                     _g(u["cogging_p2p"], u["effort_unit"]), _pct(u["trr_before"]), _pct(u["trr_after"]),
                     "-" if u["reduction_rms_percent"] is None else f"{u['reduction_rms_percent']:.1f} %",
                     shown or "-", "-" if u["device_time_s"] is None else f"{u['device_time_s']:.1f} s",
                     result + (" (outlier)" if u["outlier"] else "")))
    return rows


def render_fleet_report(doc: dict, out_path: str | Path) -> list[Path]:
    """Write the HTML report (PNGs embedded, and written beside it); returns the paths written."""
    out_path = Path(out_path)
    figures = fleet_figures(doc)
    written = [out_path]
    for figure in figures:
        png = out_path.with_name(f"{out_path.stem}-{figure.name}.png")
        atomic_write(png, figure.png)
        written.append(png)
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in TABLE_HEAD)
    body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in table_rows(doc))
    y = doc["yield"]
    fit = doc["fit"]
    facts = [f"{y['units']} units, {y['passed']} passed: yield "
             + ("n/a" if y["percent"] is None else f"{y['percent']:.1f} %"),
             "fit: n/a (fewer than two units with measured TRR)" if fit is None else
             f"TRR after = {fit['slope']:.4f} x TRR before, R² = {'n/a' if fit['r2'] is None else format(fit['r2'], '.4f')}"
             f" ({fit['points']} units)",
             "outliers: " + (", ".join(doc["outliers"]) or "none"),
             f"TRR: {doc['trr']}"]
    figs = figures_html(figures)
    text = page("mavcal fleet report", f"""<h1>Fleet report</h1>
<ul>{"".join(f"<li>{e(f)}</li>" for f in facts)}</ul>
<h2>Anticogging results per unit (Table 5.1)</h2>
<table class="units"><tr>{head}</tr>{body}</table>
{figs}""")
    atomic_write(out_path, text)
    return written
