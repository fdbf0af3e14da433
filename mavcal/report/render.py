"""Assemble the report: a self-contained HTML page (PNGs embedded) or Markdown, plus the PNGs.

The PNGs are written beside the report as ``<stem>-<figure>.png``; the HTML embeds the same
bytes as data URIs so the page can be mailed on its own, the Markdown links to the files.
"""

from __future__ import annotations

import html
from pathlib import Path

from ..analysis.diagnostics import diagnose
from ..analysis.fit import FitResult
from ..analysis.quality import hold_drift_lines, sideband_lines
from ..analysis.sweep import MotorConstants
from ..errors import InputError
from ..export.trace import describe, model_trace
from ..fileio import atomic_write
from ..model import CoggingModel
from ..table import LookupTable
from ..waveform import Waveform
from . import figures as fg
from .page import figures_html, page

FORMATS = ("html", "md")


def build_figures(model: CoggingModel, recordings: list[Waveform], verify: dict | None,
                  motor: MotorConstants | None = None, fit: FitResult | None = None,
                  table: LookupTable | None = None) -> list[fg.Figure]:
    """Every figure the inputs allow, in report order. ``fit``: the fit that made ``model``
    from ``recordings`` (``calibrate`` has it), so their data are not prepared again; ``table``:
    the exported table, for the table-error figure."""
    diag = diagnose(model, recordings, motor, fit=fit) if recordings else None
    candidates = [fg.waveform_figure(model, diag), fg.friction_figure(model, diag), fg.spectrum_figure(model, diag),
                  fg.residual_figure(model, diag), fg.table_error_figure(model, table),
                  fg.verify_figure(verify, model.kt_nm_per_a)]
    return [f for f in candidates if f is not None]


def render_report(model: CoggingModel, recordings: list[Waveform], verify: dict | None, out_path: str | Path,
                  fmt: str = "html", motor: MotorConstants | None = None, fit: FitResult | None = None,
                  table: LookupTable | None = None) -> list[Path]:
    """Write the report and its PNGs; returns the paths written (report first). ``fit``,
    ``table``: as for :func:`build_figures`."""
    if fmt not in FORMATS:
        raise InputError(f"report format must be one of {', '.join(FORMATS)} (got {fmt!r})")
    out_path = Path(out_path)
    figures = build_figures(model, recordings, verify, motor, fit, table)
    written = [out_path]
    png_names = {}
    for figure in figures:
        png = out_path.with_name(f"{out_path.stem}-{figure.name}.png")
        atomic_write(png, figure.png)
        written.append(png)
        png_names[figure.name] = png.name
    text = _html(model, recordings, verify, figures) if fmt == "html" else _markdown(model, recordings, verify, figures, png_names)
    atomic_write(out_path, text)
    return written


def _summary_rows(model: CoggingModel, verify: dict | None) -> list[tuple[str, str]]:
    q, f, u = model.quality, model.friction, model.effort_unit

    def num(x, unit=u, digits=4):
        if x is None:
            return "n/a"
        nm = f" ({x * model.kt_nm_per_a * 1e3:.{digits}g} mNm)" if unit == "A" and model.kt_nm_per_a else ""
        return f"{x:.{digits}g} {unit}".strip() + nm

    rows = [
        ("Points fitted", f"{q.get('points')} ({q.get('distinct_angles')} distinct angles, "
                          f"{100 * (q.get('coverage_fraction') or 0):.0f}% of a revolution; a sweep's samples are "
                          "binned by angle first)"),
        ("Directions", model.directions),
        ("Motor", f"{model.slots} slots / {model.poles} poles" if model.slots else "slots/poles not given (data-driven)"),
        ("Cogging RMS", num(q.get("cogging_rms"))),
        ("Cogging peak-to-peak", num(q.get("cogging_p2p"))),
        ("Friction", num(f.get("scalar")) + (f" +/- {f['scalar_stderr']:.2g}" if f.get("scalar_stderr") else "")
         if f.get("separated") else "not separated (one direction only)"),
        ("Residual RMS", num(q.get("residual_rms")) + (f" ({100 * q['residual_fraction']:.1f}% of cogging RMS)"
                                                        if q.get("residual_fraction") is not None else "")),
        ("Predicted ripple after compensation", num(q.get("remaining_ripple_rms_predicted")) + " RMS"
         + (f" ({q['ripple_reduction_predicted_percent']:.1f}% reduction)" if q.get("ripple_reduction_predicted_percent") is not None else "")
         + (f"; 95 % interval {num(q['remaining_ripple_rms_interval'][0])} to {num(q['remaining_ripple_rms_interval'][1])}"
            if q.get("remaining_ripple_rms_interval") else "")),
    ]
    if (q.get("residual_fraction") or 0) > 0.1 and q.get("ripple_reduction_predicted_percent") is not None:
        rows.append(("Residual vs predicted reduction",
                     "the residual is the per-sample scatter around the model (measurement noise, friction that "
                     "varies with angle, orders too weak to keep): noise averages out of a held effort and a table "
                     "cannot remove the rest, so the predicted reduction counts the cogging the model found; the "
                     "measured reduction (Verification) is the figure that confirms it"))
    rows += [("Hold drift", line) for line in hold_drift_lines(f, model.effort_unit)]
    probe = q.get("speed_probe")
    if probe:
        taken = [f"order {o['order']}: {o['removed']:.3g} {model.effort_unit} taken out" if o["weight"] > 0 else
                 f"order {o['order']}: within the noise" for o in probe["orders"]]
        rows.append(("Speed probe", f"{probe['probe_speed_rad_s']:g} rad/s against the sweep's "
                                    f"{probe['speed_rad_s']:g}: ripple that grows with speed (dead time, 6/12 x pole "
                                    "pairs), standstill values kept; " + "; ".join(taken)))
    rows += sideband_lines(q)
    ratio = q.get("torque_ripple_ratio")
    if ratio:
        rows.append(("Torque ripple ratio", f"{100 * ratio['before']:.3g}% before, {100 * ratio['after_predicted']:.3g}% "
                                            f"predicted after (p2p / {ratio['reference']})"))
    if verify is not None:
        hold = verify.get("ripple") or {}
        rows.append(("Verification", f"{'PASS' if verify.get('pass') else 'FAIL'}: RMS {hold.get('rms_off', float('nan')):.4g} -> "
                                     f"{hold.get('rms_on', float('nan')):.4g} {verify.get('effort_unit', '')} "
                                     f"({hold.get('reduction_rms_percent', float('nan')):.1f}% reduction)"))
    return rows


def _harmonic_rows(model: CoggingModel) -> list[list[str]]:
    why = {o["order"]: o for o in model.quality.get("orders", [])}
    rows = []
    for h in sorted(model.harmonics, key=lambda h: h.order):
        e = why.get(h.order, {})
        se = "n/a" if h.amplitude_stderr != h.amplitude_stderr else f"{h.amplitude_stderr:.2g}"
        snr = e.get("snr")
        rows.append([str(h.order), f"{h.amplitude:.4g}", se, f"{h.phase_rad:.3f}",
                     "n/a" if snr is None else f"{snr:.1f}", e.get("why", "")])
    return rows


_HARMONIC_HEAD = ["order", "amplitude", "stderr", "phase [rad]", "SNR", "why"]


def _sources(model: CoggingModel, recordings: list[Waveform]) -> list[str]:
    p = model.provenance
    lines = [f"{i['name']} ({i['kind']}, {i['points']} samples, sha256 {i['sha256'][:12]}...)"
             for i in p.get("inputs", [])]
    lines.append(f"profile {p.get('profile') or 'none'}, device {p.get('device_serial_number') or 'unknown'}, "
                 f"mavcal {p.get('mavcal_version')}")
    if recordings:
        lines.append("figures drawn from: " + ", ".join(Path(w.source).name for w in recordings))
    return lines


def _html(model, recordings, verify, figures) -> str:
    e = html.escape
    rows = "".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in _summary_rows(model, verify))
    warnings = "".join(f"<li>{e(w)}</li>" for w in model.warnings) or "<li>none</li>"
    head = "".join(f"<th>{e(h)}</th>" for h in _HARMONIC_HEAD[:-1]) + "<th>why</th>"
    harmonics = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in _harmonic_rows(model))
    figs = figures_html(figures)
    sources = "".join(f"<li>{e(s)}</li>" for s in _sources(model, recordings))
    return page("mavcal cogging report", f"""<h1>Cogging calibration report</h1>
<p class="trace">{e(describe(model_trace(model)))}</p>
<table class="summary">{rows}</table>
<h2>Warnings</h2><ul class="warnings">{warnings}</ul>
{figs}
<h2>Harmonics (effort unit {e(model.effort_unit)})</h2>
<table class="harmonics"><tr>{head}</tr>{harmonics}</table>
<h2>Provenance</h2><ul>{sources}</ul>""", extra_style=".warnings li { color: #a04000; }")


def _markdown(model, recordings, verify, figures, png_names) -> str:
    lines = ["# Cogging calibration report", "", describe(model_trace(model)), "", "| | |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in _summary_rows(model, verify)]
    lines += ["", "## Warnings", ""] + ([f"- {w}" for w in model.warnings] or ["- none"])
    for f in figures:
        lines += ["", f"## {f.title}", "", f"![{f.title}]({png_names[f.name]})", "", f.caption]
    lines += ["", f"## Harmonics (effort unit {model.effort_unit})", "",
              "| " + " | ".join(_HARMONIC_HEAD) + " |", "|" + "---|" * len(_HARMONIC_HEAD)]
    lines += ["| " + " | ".join(row) + " |" for row in _harmonic_rows(model)]
    lines += ["", "## Provenance", ""] + [f"- {s}" for s in _sources(model, recordings)]
    return "\n".join(lines) + "\n"
