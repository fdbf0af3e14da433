"""The characterize report: Fig 5.14 (ripple components and measured vs model total against
PWM frequency), friction against speed, and their tables, as one self-contained HTML page.

Drawn from the ``characterize.json`` document alone, so it can be re-rendered offline.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np
from matplotlib.ticker import FuncFormatter

from ..analysis.ripple import COMPONENTS
from ..fileio import atomic_write
from .figures import Figure, plt, png
from .page import figures_html, page

_plain = FuncFormatter(lambda x, _: f"{x:g}")
_COLORS = {"cogging": "#1f77b4", "friction": "#8c564b", "dead_time": "#d62728", "current_ripple": "#2ca02c",
           "residual": "#7f7f7f"}


def ripple_figure(doc: dict) -> Figure:
    """Each component's RMS and the measured and model totals against PWM frequency (Fig 5.14)."""
    sweep, unit = doc["pwm_sweep"], doc["unit"]
    f = np.array([row["pwm_hz"] for row in sweep]) / 1e3
    fig, ax = plt.subplots(figsize=(9, 5.5))
    for name in COMPONENTS:
        values = np.array([row["components"][name] for row in sweep]) * 1e3
        errors = np.array([row["uncertainties"][name] or 0.0 for row in sweep]) * 1e3
        ax.errorbar(f, values, yerr=errors, marker="o", ms=4, capsize=2, color=_COLORS[name], label=name.replace("_", " "))
    ax.plot(f, np.array([row["ripple_rms"] for row in sweep]) * 1e3, "ks", ms=7, mfc="none", label="measured total")
    grid = np.geomspace(f.min(), f.max(), 200)
    p = doc["model"]["params"]
    model = np.sqrt(p["constant_rms_nm"] ** 2 + (p["dead_time_nm_per_hz"] * grid * 1e3) ** 2
                    + (p["current_ripple_nm_hz"] / (grid * 1e3)) ** 2) * 1e3
    ax.plot(grid, model, "k-", lw=1.5, label=f"model total (R² {doc['model']['r2']:.3f})")
    ax.axvline(doc["recommended_pwm_hz"] / 1e3, color="#ff7f0e", ls="--", lw=1,
               label=f"recommended {doc['recommended_pwm_hz'] / 1e3:.3g} kHz")
    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(_plain)
    ax.xaxis.set_minor_formatter(_plain)
    ax.set_xlabel("PWM frequency [kHz]")
    ax.set_ylabel(f"RMS torque ripple [m{unit}]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    return Figure("ripple", "Torque ripple against PWM frequency",
                  "RMS of each cause (1-sigma error bars), the measured total and the model "
                  "total^2 = constant^2 + (a f)^2 + (b / f)^2 fitted to the components.", png(fig))


def friction_figure(doc: dict) -> Figure | None:
    fr = doc.get("friction_vs_speed")
    if not fr:
        return None
    v, y = np.array(fr["speeds_rad_s"]), np.array(fr["friction_nm"]) * 1e3
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.errorbar(v, y, yerr=np.array(fr["friction_stderr_nm"]) * 1e3, fmt="o", capsize=2, label="measured")
    grid = np.geomspace(v.min(), v.max(), 200)
    law = fr["coulomb_nm"]["value"] + fr["viscous_nm_s_per_rad"]["value"] * grid
    if fr.get("stribeck_excess_nm"):
        law = law + fr["stribeck_excess_nm"]["value"] * np.exp(-(grid / fr["stribeck_velocity_rad_s"]["value"]) ** 2)
    ax.plot(grid, law * 1e3, "k-", label="Coulomb + viscous" + (" + Stribeck" if fr.get("stribeck_excess_nm") else ""))
    ax.set_xscale("log")
    ax.set_xlabel("speed [rad/s]")
    ax.set_ylabel(f"friction [m{doc['unit']}]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return Figure("friction", "Friction against speed", fr.get("note", "Half the forward - backward effort."), png(fig))


def _g(x, digits: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{digits}g}"


def _pm(estimate: dict | None, scale: float = 1.0, unit: str = "") -> str:
    if not estimate:
        return "not resolved"
    return f"{estimate['value'] * scale:.4g} ± {estimate['stderr'] * scale:.2g} {unit}".strip()


def summary_rows(doc: dict) -> list[tuple[str, str]]:
    m, u = doc["model"], doc["unit"]
    p, e = m["params"], m["uncertainties"]
    kt = doc["kt_nm_per_a"]
    rows = [
        ("Recommended PWM frequency", f"{doc['recommended_pwm_hz'] / 1e3:.4g} kHz (measured minimum at "
                                      f"{doc['measured_minimum_pwm_hz'] / 1e3:g} kHz; allowed "
                                      f"{doc['allowed_range_hz'][0] / 1e3:g}-{doc['allowed_range_hz'][1] / 1e3:g} kHz, "
                                      f"switching weight {doc['switching_weight']:g})"),
        ("Model R²", _g(m["r2"])),
        ("Effective dead time", f"{p['deadtime_effective_s'] * 1e9:.4g} ± {e['deadtime_effective_s'] * 1e9:.2g} ns"),
        ("Effective phase inductance", f"{p['inductance_effective_h'] * 1e3:.4g} ± {e['inductance_effective_h'] * 1e3:.2g} mH"),
        ("Ripple independent of PWM", f"{p['constant_rms_nm'] * 1e3:.4g} ± {e['constant_rms_nm'] * 1e3:.2g} m{u} RMS"),
        ("Kt", f"{kt['value']:.4g} ± {kt['stderr']:.2g} Nm/A ({kt['source']})"),
        ("Encoder eccentricity", _pm(doc["encoder_eccentricity_rad"], 1e3, "mrad")
         + f" (sidebands of order {doc['encoder_eccentricity_rad']['order']})"),
    ]
    fr = doc.get("friction_vs_speed")
    if fr:
        rows += [("Coulomb friction", _pm(fr["coulomb_nm"], 1e3, f"m{u}")),
                 ("Viscous friction", _pm(fr["viscous_nm_s_per_rad"], 1e6, f"µ{u} s/rad")),
                 ("Stribeck", _pm(fr["stribeck_excess_nm"], 1e3, f"m{u}") + " at "
                  + _pm(fr["stribeck_velocity_rad_s"], 1.0, "rad/s") if fr.get("stribeck_excess_nm") else fr.get("note", ""))]
    s = doc["speeds_rad_s"]
    rows.append(("Runs", f"slow {s['slow']:g} rad/s, fast {s['fast']:g} rad/s; device time {doc['device_time_s']:.1f} s"))
    return rows


def sweep_table(doc: dict) -> tuple[list[str], list[list[str]]]:
    head = ["PWM [kHz]", f"total [m{doc['unit']}]"] + [n.replace("_", " ") for n in COMPONENTS] + ["model", "device time [s]"]
    rows = []
    for row, model in zip(doc["pwm_sweep"], doc["model"]["total_nm"]):
        rows.append([f"{row['pwm_hz'] / 1e3:g}", f"{row['ripple_rms'] * 1e3:.4g}"]
                    + [f"{row['components'][n] * 1e3:.3g} ± {(row['uncertainties'][n] or 0) * 1e3:.1g}" for n in COMPONENTS]
                    + [f"{model * 1e3:.4g}", f"{row['device_time_s']:.1f}"])
    return head, rows


def render_characterize(doc: dict, out_path: str | Path) -> Path:
    """Write the HTML report (figures embedded as PNG data URIs)."""
    e = html.escape
    figures = [f for f in (ripple_figure(doc), friction_figure(doc)) if f is not None]
    summary = "".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in summary_rows(doc))
    head, rows = sweep_table(doc)
    table = "<tr>" + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr>" + "".join(
        "<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in rows)
    figs = figures_html(figures)
    prov = doc["provenance"]
    text = page("mavcal characterize report", f"""<h1>Torque ripple against PWM frequency</h1>
<table class="summary">{summary}</table>
{figs}
<h2>Ripple at each PWM frequency (RMS, m{e(doc['unit'])})</h2>
<table class="sweep">{table}</table>
<h2>Provenance</h2><ul><li>{e(prov['device']['model'])}, serial {e(prov['device']['serial_number'])}; profile
{e(prov['profile'])}; original PWM {prov['original_pwm_hz'] / 1e3:g} kHz (restored); mavcal {e(prov['mavcal'])}</li></ul>""")
    return atomic_write(out_path, text)
