"""The report's plots, rendered off-screen (matplotlib Agg) to PNG bytes.

Each function returns a :class:`Figure` or None when its data are missing; with recordings
the plots show the data against the model, without them only what the model file holds.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")  # no display: reports render on servers and in CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..analysis.diagnostics import Diagnostics  # noqa: E402
from ..harmonics import predicted_orders  # noqa: E402
from ..model import CoggingModel  # noqa: E402

_MAX_SCATTER = 20000  # raw points drawn per figure (evenly thinned beyond that)
LEGEND_OFFSET = 0.09  # the legend starts this share of the axes width right of them (past the Nm axis)
LEGEND_CHAR_IN = 0.062  # width of an 8-point legend character [in], about

_FORWARD, _BACKWARD, _MODEL, _AVERAGE = "#1f77b4", "#d62728", "#111111", "#2ca02c"


@dataclass(frozen=True)
class Figure:
    name: str  # file-name part: report-<name>.png
    title: str
    caption: str
    png: bytes


def png(fig) -> bytes:
    """The figure as PNG bytes (no timestamp: byte-stable), closed afterwards."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()


def _arrange(fig) -> None:
    """Fixed margins [inches] that hold the tick labels, the axis labels, the Nm axis and the
    legend on the right (its width estimated from its longest label) and the titles:
    matplotlib's tight_layout measures every text first and took a third of the report's time
    (0.3-0.5 s of a calibration)."""
    width, height = fig.get_size_inches()
    labels = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    legend = 0.55 + LEGEND_CHAR_IN * max(map(len, labels)) if labels else 0.0
    left = 1.0  # tick labels such as -0.0010 and the axis label
    # without a legend the Nm axis needs 0.85 in; a legend starts past it, LEGEND_OFFSET of the axes on
    axes_width = (width - left - legend - 0.1) / (1.0 + LEGEND_OFFSET) if labels else width - left - 0.85
    rows = len({ax.get_subplotspec().rowspan.start for ax in fig.axes if ax.get_subplotspec() is not None}) or 1
    fig.subplots_adjust(left=left / width, right=(left + axes_width) / width, bottom=0.6 / height,
                        top=1 - 0.45 / height, hspace=1.05 * rows / max(height - 1.05, 1.0))


def _thin(n: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / _MAX_SCATTER)))


def _deg(rad):
    return np.degrees(rad)


def _nm_axis(ax, unit: str, kt_nm_per_a: float | None) -> None:
    """A right-hand axis in mNm when the effort is in A and Kt is known."""
    if unit == "A" and kt_nm_per_a:
        ax.secondary_yaxis("right", functions=(lambda a: a * kt_nm_per_a * 1e3, lambda m: m / (kt_nm_per_a * 1e3))
                           ).set_ylabel("torque [mNm] (x Kt)")


def _angle_axes(ax, ylabel: str, unit: str, kt_nm_per_a: float | None) -> None:
    """A full turn in mechanical degrees along x, ``ylabel`` (and mNm beside it), a light grid."""
    ax.set_xlim(0, 360)
    ax.set_xlabel("mechanical angle [deg]")
    ax.set_ylabel(ylabel)
    _nm_axis(ax, unit, kt_nm_per_a)
    ax.grid(alpha=0.3)


def _legend(ax) -> None:
    """The legend beside the plot, never over the data."""
    ax.legend(fontsize=8, markerscale=3, loc="upper left", bbox_to_anchor=(1.0 + LEGEND_OFFSET, 1.0), borderaxespad=0.0)


def waveform_figure(model: CoggingModel, diag: Diagnostics | None) -> Figure:
    """Raw forward and backward data, their direction average and the model (full turn + zoom)."""
    unit = model.effort_unit
    grid = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    curve = model.evaluate(grid)
    fig, axes = plt.subplots(2, 1, figsize=(10, 7.5))
    dominant = max(model.harmonics, key=lambda h: h.amplitude, default=None)
    centre = float(grid[np.argmax(np.abs(curve))]) if model.harmonics else math.pi
    span = 2 * 2 * math.pi / max(dominant.order if dominant else 1, 1)
    zoom = (centre - span, centre + span) if dominant and dominant.order > 2 else (0, 2 * math.pi)
    for ax, (lo, hi) in zip(axes, [(0, 2 * math.pi), zoom]):
        if diag is not None:
            p = diag.points
            friction = float(model.friction.get("scalar") or 0.0)
            for d, colour, label in ((1, _FORWARD, "forward"), (-1, _BACKWARD, "backward")):
                mask = p.direction == d
                if mask.any():
                    a = p.angle_rad[mask][_thin(mask.sum())]
                    e = (diag.cogging_data + friction * p.direction)[mask][_thin(mask.sum())]
                    ax.scatter(_deg(_unwrap_into(a, lo)), e, s=3, alpha=0.35, color=colour, label=f"{label} data", lw=0)
            if 1 in diag.bin_average and -1 in diag.bin_average:
                average = (diag.bin_average[1] + diag.bin_average[-1]) / 2
                x = _unwrap_into(diag.bin_angle_rad, lo)
                order = np.argsort(x)
                ax.plot(_deg(x[order]), average[order], color=_AVERAGE, lw=1.2, label="direction average")
        x = _unwrap_into(grid, lo)
        order = np.argsort(x)
        ax.plot(_deg(x[order]), curve[order], color=_MODEL, lw=1.0, label="model")
        ax.set_xlim(_deg(lo), _deg(hi))
        ax.set_xlabel("mechanical angle [deg] (encoder frame)")
        ax.set_ylabel(f"effort [{unit}]")
        _nm_axis(ax, unit, model.kt_nm_per_a)
        ax.grid(alpha=0.3)
    axes[0].set_title("Cogging: data and model, one revolution")
    axes[1].set_title(f"Zoom: two periods of order {dominant.order}" if dominant and dominant.order > 2 else "Model")
    _legend(axes[0])
    _arrange(fig)
    caption = ("Forward and backward holding effort (mean removed, friction included), their direction average "
               "and the harmonic model." if diag is not None else
               "The harmonic model (pass the recordings to `mavcal report` to see the data).")
    return Figure("waveform", "Waveforms and model", caption, png(fig))


def _unwrap_into(angle: np.ndarray, lo: float) -> np.ndarray:
    """Angles moved by whole turns into [lo, lo + 2*pi)."""
    return lo + np.mod(np.asarray(angle) - lo, 2 * math.pi)


def friction_figure(model: CoggingModel, diag: Diagnostics | None) -> Figure | None:
    """Half the forward/backward difference vs angle, with the scalar friction."""
    f = model.friction
    if not f.get("separated"):
        return None
    if diag is not None and diag.friction is not None:
        angle, value = diag.friction.angle_rad, diag.friction.friction
    else:
        per = f.get("per_angle") or {}
        angle = np.asarray(per.get("angle_rad", []), float)
        value = np.asarray([np.nan if v is None else v for v in per.get("friction", [])], float)
    fig, ax = plt.subplots(figsize=(10, 3.8))
    ax.plot(_deg(angle), value, "o-", ms=3, color=_FORWARD, label="half (forward - backward), per angle bin")
    scalar, spread = f.get("scalar"), f.get("spread")
    if scalar is not None:
        ax.axhline(scalar, color=_MODEL, lw=1, label=f"friction {scalar:.4g} {model.effort_unit}")
        if spread:
            ax.axhspan(scalar - spread, scalar + spread, color=_MODEL, alpha=0.08, label=f"spread +/- {spread:.3g}")
    _angle_axes(ax, f"friction [{model.effort_unit}]", model.effort_unit, model.kt_nm_per_a)
    _legend(ax)
    ax.set_title("Friction estimate")
    _arrange(fig)
    return Figure("friction", "Friction", "Friction is half the difference between forward and backward effort "
                  "(cogging removed); positive opposes motion.", png(fig))


def spectrum_figure(model: CoggingModel, diag: Diagnostics | None) -> Figure:
    """Amplitude per order with the noise floor, the kept orders and the predicted orders."""
    unit = model.effort_unit
    kept = {h.order: h for h in model.harmonics}
    fig, ax = plt.subplots(figsize=(10, 4.5))
    if diag is not None and diag.spectrum.size > 1:
        k = np.arange(1, diag.spectrum.size)
        ax.semilogy(k, np.maximum(diag.spectrum[1:], 1e-300), color="#888888", lw=0.7, label="data (direction average)")
        ax.semilogy(k, diag.floor[1:], color=_AVERAGE, lw=1.0, label="noise floor (Rayleigh scale)")
        top = diag.spectrum.size - 1
    else:
        orders = model.quality.get("orders") or []
        floors = [(o["order"], o["noise_floor"]) for o in orders if o.get("noise_floor")]
        if floors:
            ax.semilogy(*zip(*sorted(floors)), "_", color=_AVERAGE, ms=10, label="noise floor at tested orders")
        top = int(model.quality.get("searched_order") or max(kept or [1]))
    if kept:
        orders = np.array(sorted(kept))
        amps = np.array([kept[o].amplitude for o in orders])
        err = np.array([kept[o].amplitude_stderr for o in orders], float)
        ax.errorbar(orders, amps, yerr=np.where(np.isfinite(err), err, 0), fmt="o", color=_BACKWARD, ms=4,
                    capsize=2, label="kept orders (model, +/- stderr)")
    ax.set_yscale("log")
    if model.slots and model.poles:
        predicted = predicted_orders(model.slots, model.poles, top)
        # one collection for the few hundred lines (an artist each took a second to draw)
        ax.vlines(list(predicted), 0, 1, transform=ax.get_xaxis_transform(), color=_FORWARD, lw=0.6, ls=":", alpha=0.7)
        labelled: list[int] = []  # the strongest predicted orders, spaced so labels do not collide
        for order in sorted(predicted, key=lambda o: -(kept[o].amplitude if o in kept else 0)):
            if len(labelled) < 8 and all(abs(order - o) > 0.05 * top for o in labelled):
                labelled.append(order)
        for order in labelled:  # above the plot, where no data is
            ax.annotate(str(order), (order, 1.0), xycoords=("data", "axes fraction"), xytext=(0, 2),
                        textcoords="offset points", ha="center", va="bottom", fontsize=7, color=_FORWARD)
    ax.set_xlim(0, top + 1)
    ax.set_xlabel("harmonic order [cycles per mechanical revolution]")
    ax.set_ylabel(f"amplitude [{unit}]")
    _nm_axis(ax, unit, model.kt_nm_per_a)
    ax.grid(alpha=0.3, which="both")
    _legend(ax)
    ax.set_title("Harmonic spectrum" + (f" (dotted: orders predicted for {model.slots} slots / {model.poles} poles)"
                                        if model.slots and model.poles else " (data-driven selection)"), pad=14)
    _arrange(fig)
    why = (f" Dotted lines: orders {model.slots} slots / {model.poles} poles predict (multiples of "
           f"LCM({model.slots}, {model.poles}) = {math.lcm(model.slots, model.poles)}, of the slot and pole counts, "
           "and orders 1-2); the strongest are numbered above the plot." if model.slots and model.poles else "")
    return Figure("spectrum", "Harmonic spectrum", "Amplitude of each order; an order is kept only if it stands "
                  "significantly above the noise floor measured from the residual." + why, png(fig))


def residual_figure(model: CoggingModel, diag: Diagnostics | None) -> Figure | None:
    """Data minus model vs angle, per direction."""
    if diag is None:
        return None
    p = diag.points
    fig, ax = plt.subplots(figsize=(10, 3.8))
    for d, colour, label in ((1, _FORWARD, "forward"), (-1, _BACKWARD, "backward")):
        mask = p.direction == d
        if mask.any():
            cut = _thin(mask.sum())
            ax.scatter(_deg(p.angle_rad[mask][cut]), diag.residual[mask][cut], s=3, alpha=0.35, lw=0,
                       color=colour, label=label)
    rms = model.quality.get("residual_rms") or diag.residual_rms  # the fit's figure: one number in every section
    ax.axhline(rms, color=_MODEL, lw=0.8, ls="--", label=f"+/- residual RMS of the fit {rms:.4g} {model.effort_unit}")
    ax.axhline(-rms, color=_MODEL, lw=0.8, ls="--")
    _angle_axes(ax, f"data - model [{model.effort_unit}]", model.effort_unit, model.kt_nm_per_a)
    _legend(ax)
    ax.set_title("Residual (includes friction that varies with angle)")
    _arrange(fig)
    return Figure("residual", "Residual", "What the model does not explain: noise, friction that varies with "
                  "angle, and any orders left out.", png(fig))


def verify_figure(verify: dict | None, kt_nm_per_a: float | None = None) -> Figure | None:
    """Before/after compensation from a verify result: effort ripple (holds or a sweep, drawn as
    points: a prime number of holds samples a high-order wave sparsely, and lines through them
    would draw an alias) and the slow sweep's velocity."""
    if verify is None:
        return None
    parts = [name for name in ("ripple", "sweep") if verify.get(name)]
    fig, axes = plt.subplots(len(parts), 1, figsize=(10, 3.6 * len(parts)), squeeze=False)
    unit = verify.get("effort_unit", "")
    for ax, name in zip(axes[:, 0], parts):
        part = verify[name]
        if name == "ripple":
            order = np.argsort(part["angle_rad"])
            x = _deg(part["angle_rad"][order])
            ax.plot(x, part["effort_off"][order], "o", ms=3, color=_BACKWARD,
                    label=f"compensation off (RMS {part.get('rms_off', float('nan')):.4g})")
            ax.plot(x, part["effort_on"][order], "o", ms=3, color=_AVERAGE,
                    label=f"compensation on (RMS {part.get('rms_on', float('nan')):.4g})")
            ax.set_xlabel("mechanical angle [deg]")
            ax.set_ylabel(f"effort [{unit}]")
            _nm_axis(ax, unit, kt_nm_per_a)
            ax.set_title(f"{part.get('measurement', 'holds')}: ripple reduced by "
                         f"{part.get('reduction_rms_percent', float('nan')):.1f}%")
        else:
            ax.plot(part["time_s"], part["velocity_off"], color=_BACKWARD, lw=0.8,
                    label=f"off (ripple {part.get('velocity_ripple_off', float('nan')):.3g})")
            ax.plot(part["time_s"], part["velocity_on"], color=_AVERAGE, lw=0.8,
                    label=f"on (ripple {part.get('velocity_ripple_on', float('nan')):.3g})")
            ax.set_xlabel("time [s]")
            ax.set_ylabel("velocity [rad/s]")
            ax.set_title("Slow sweep: velocity ripple")
        ax.grid(alpha=0.3)
        _legend(ax)
    _arrange(fig)
    verdict = "passed" if verify.get("pass") else "failed"
    return Figure("verify", "Before / after compensation",
                  f"Verification on the device {verdict} (required reduction "
                  f"{verify.get('require_reduction_percent', 'n/a')}%).", png(fig))


def table_error_figure(model: CoggingModel, table) -> Figure | None:
    """The exported table's own error against the model over one revolution, with its budget."""
    if table is None:
        return None
    from ..table import model_effort

    b = table.budget
    angle = 2 * math.pi * np.arange(b.grid_points) / b.grid_points
    error = table.evaluate(angle) - model_effort(model, table.units, table.motor)(angle)
    fig, ax = plt.subplots(figsize=(10, 3.8))
    cut = _thin(error.size)
    ax.plot(_deg(angle[cut]), error[cut], color=_FORWARD, lw=0.6, label=f"table - model ({table.size} x {table.dtype})")
    for sign in (1, -1):
        ax.axhline(sign * b.target, color=_BACKWARD, lw=0.8, ls="--",
                   label="interpolation target" if sign > 0 else None)
    if b.allowance is not None:
        for sign in (1, -1):
            ax.axhline(sign * b.allowance, color=_BACKWARD, lw=0.8, ls=":",
                       label="RMS allowance (a third of what the model leaves)" if sign > 0 else None)
    _angle_axes(ax, f"table error [{table.units}]", table.units, model.kt_nm_per_a)
    _legend(ax)
    left = "" if b.remaining_with_table_rms is None else \
        (f"\nRMS {b.total_rms:.3g} {table.units} (allowance {b.allowance:.3g}); predicted left with the table "
         f"{b.remaining_with_table_rms:.3g} {table.units}")
    ax.set_title(f"Table error: max {b.total_max:.3g} {table.units} = {100 * b.total_max / b.cogging_rms:.2f} % of the "
                 f"cogging RMS{left}", fontsize=10)
    _arrange(fig)
    return Figure("table", "Table error", "What the exported table adds minus what the model says, at every angle: "
                  "linear interpolation between entries plus the entry type's rounding. Its RMS allowance is a "
                  "third of the ripple the model predicts to leave.", png(fig))
