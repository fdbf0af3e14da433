"""How two calibrations of one motor differ, allowing for a shifted angle frame.

An incremental encoder re-indexed after a reboot, or a motor remounted, sees the same cogging
shifted in angle. So the comparison first finds the shift that best aligns the two models
(the peak of their circular cross-correlation, computed from the harmonics), then compares
what is left: the RMS difference, and order by order amplitude ratio and phase difference
against the combined standard errors.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..model import CoggingModel
from .document import json_ready

SAME_MOTOR = 0.25  # relative RMS difference after alignment below which two maps agree
SCHEMA = "mavcal.model-comparison"
VERSION = 1


def _coefficients(model: CoggingModel, orders: np.ndarray) -> np.ndarray:
    """Complex coefficient ``amplitude * exp(i*phase)`` per order (0 where the model has none)."""
    by_order = {h.order: h.amplitude * np.exp(1j * h.phase_rad) for h in model.harmonics}
    return np.array([by_order.get(int(k), 0.0) for k in orders], dtype=complex)


def _stderr(model: CoggingModel, orders: np.ndarray) -> np.ndarray:
    by_order = {h.order: h.amplitude_stderr for h in model.harmonics}
    return np.array([by_order.get(int(k), np.nan) for k in orders])


def best_shift(a: CoggingModel, b: CoggingModel) -> tuple[float, float, float, bool]:
    """Shift ``s`` [rad] maximizing the correlation of ``b(θ)`` with ``a(θ + s)``; its standard
    error [rad] (from the harmonics' standard errors); the correlation coefficient there; and
    whether another local maximum (e.g. one period of a dominant order away) aligns the maps
    almost as well (less than twice the best difference, and within SAME_MOTOR), so that the
    shift is ambiguous."""
    orders = np.array(sorted({h.order for h in a.harmonics} | {h.order for h in b.harmonics}), dtype=float)
    ca, cb = _coefficients(a, orders), _coefficients(b, orders)
    norm = math.sqrt(np.sum(np.abs(ca) ** 2) * np.sum(np.abs(cb) ** 2))
    if not orders.size or norm == 0:
        return 0.0, float("nan"), float("nan"), False
    # <a(θ+s), b(θ)> ∝ Re sum_k ca_k conj(cb_k) exp(i k s)
    cross = ca * np.conj(cb)

    def corr(s: np.ndarray) -> np.ndarray:
        return np.real(np.exp(1j * np.outer(s, orders)) @ cross) / norm

    grid = np.linspace(-math.pi, math.pi, int(32 * orders.max()) + 1)[:-1]
    values = corr(grid)
    best = int(np.argmax(values))
    s = float(grid[best])
    for _ in range(4):  # Newton on d corr / ds = 0
        e = np.exp(1j * orders * s)
        d1 = -np.sum(np.imag(e * cross) * orders)
        d2 = -np.sum(np.real(e * cross) * orders**2)
        if d2 >= 0:
            break
        s -= d1 / d2
    s = float(np.angle(np.exp(1j * s)))
    peak = float(corr(np.array([s]))[0])
    is_max = (values > np.roll(values, 1)) & (values >= np.roll(values, -1))
    is_max[best] = False
    alternative = float(grid[is_max][np.argmax(values[is_max])]) if is_max.any() else None
    # relative RMS difference |b - a_s| / |a| follows from the correlation and the norms
    na, nb = math.sqrt(np.sum(np.abs(ca) ** 2)), math.sqrt(np.sum(np.abs(cb) ** 2))

    def difference(c: float) -> float:
        return math.sqrt(max(0.0, na**2 + nb**2 - 2 * na * nb * c)) / na

    ambiguous = False
    if alternative is not None:
        alt = difference(float(values[is_max].max()))
        ambiguous = alt <= SAME_MOTOR and alt < 2.0 * difference(peak)
    # phase of order k differs by k*s; its variance is (se_a^2 + se_b^2) / |c|^2
    se = np.hypot(_stderr(a, orders), _stderr(b, orders))
    magnitude = np.sqrt(np.abs(ca) * np.abs(cb))
    usable = np.isfinite(se) & (se > 0) & (magnitude > 0)
    info = np.sum((orders[usable] * magnitude[usable] / se[usable]) ** 2)
    stderr = float(1.0 / math.sqrt(info)) if info > 0 else float("nan")
    return s, stderr, peak, ambiguous


def compare_models(a: CoggingModel, b: CoggingModel, label_a: str = "A", label_b: str = "B") -> dict:
    """The comparison document (JSON-ready): shift, differences, per-order table, verdict."""
    if a.effort_unit != b.effort_unit:
        raise InputError(f"cannot compare {label_a} ({a.effort_unit}) with {label_b} ({b.effort_unit}): effort units differ")
    shift, shift_se, correlation, ambiguous = best_shift(a, b)
    top = max([h.order for h in a.harmonics + b.harmonics] or [1])
    theta = np.linspace(0, 2 * math.pi, max(4096, 16 * top), endpoint=False)
    ya, yb = a.evaluate(theta), b.evaluate(theta)
    rms_a = a.rms()
    before = float(np.sqrt(np.mean((yb - ya) ** 2)) / rms_a) if rms_a > 0 else float("nan")
    after = float(np.sqrt(np.mean((yb - a.evaluate(theta + shift)) ** 2)) / rms_a) if rms_a > 0 else float("nan")
    orders = np.array(sorted({h.order for h in a.harmonics} | {h.order for h in b.harmonics}), dtype=int)
    ca = _coefficients(a, orders) * np.exp(1j * orders * shift)  # a(θ + s)
    cb = _coefficients(b, orders)
    se = np.hypot(_stderr(a, orders), _stderr(b, orders))
    table = []
    for k, x, y, s in zip(orders, ca, cb, se):
        both = abs(x) > 0 and abs(y) > 0
        table.append({
            "order": int(k), f"amplitude_{label_a}": float(abs(x)), f"amplitude_{label_b}": float(abs(y)),
            "amplitude_ratio": float(abs(y) / abs(x)) if abs(x) > 0 else None,
            "phase_difference_rad": float(np.angle(y / x)) if both else None,
            "difference_sigma": float(abs(y - x) / s) if np.isfinite(s) and s > 0 else None,
        })
    if not np.isfinite(after):
        verdict = "nothing to compare: a model is empty"
    elif after <= SAME_MOTOR:
        # an encoder zero moves by whole counts: a shift below half a count (or, without a
        # cpr, an eighth of the highest order's period) or below 3 standard errors is no shift
        resolution = math.pi / a.frame.cpr if a.frame.cpr else 2 * math.pi / (8 * top)
        same_frame = abs(shift) < max(resolution, 3.0 * shift_se if np.isfinite(shift_se) else 0.0)
        frame = "same frame" if same_frame else \
            f"frame shifted by {math.degrees(shift):.3f} deg (re-indexed encoder or remounted motor)"
        verdict = f"same motor, {frame}; maps differ by {100 * after:.1f}% of the cogging RMS after alignment"
    else:
        verdict = f"different: maps differ by {100 * after:.0f}% of the cogging RMS even after the best shift"
    friction = {label: m.friction.get("scalar") for label, m in ((label_a, a), (label_b, b))}
    return json_ready({
        "schema": SCHEMA, "version": VERSION, "effort_unit": a.effort_unit,
        "models": [label_a, label_b],
        "convention": f"{label_b}(angle) ~ {label_a}(angle + shift_rad)",
        "shift_rad": shift, "shift_stderr_rad": shift_se, "shift_deg": math.degrees(shift),
        "shift_counts": shift * a.frame.cpr / (2 * math.pi) if a.frame.cpr else None,
        "shift_ambiguous": ambiguous,
        "correlation": correlation,
        "cogging_rms": {label_a: rms_a, label_b: b.rms()},
        "relative_rms_difference_before_shift": before,
        "relative_rms_difference_after_shift": after,
        "friction": friction,
        "orders": table,
        "verdict": verdict,
    })


def describe_comparison(doc: dict) -> list[str]:
    """The comparison as lines for a terminal."""
    a, b = doc["models"]
    u = doc["effort_unit"]
    lines = [f"compare {a} -> {b}: {doc['verdict']}",
             f"shift: {doc['shift_rad']:.6f} rad +/- {doc['shift_stderr_rad'] or float('nan'):.2g} ({doc['shift_deg']:.3f} deg"
             + (f", {doc['shift_counts']:.1f} counts" if doc.get("shift_counts") is not None else "") + ")"
             + (" -- ambiguous: another shift aligns the maps almost as well" if doc["shift_ambiguous"] else ""),
             f"cogging RMS: {a} {doc['cogging_rms'][a]:.4g} {u}, {b} {doc['cogging_rms'][b]:.4g} {u}",
             f"RMS difference / cogging RMS: {100 * doc['relative_rms_difference_before_shift']:.1f}% as recorded, "
             f"{100 * doc['relative_rms_difference_after_shift']:.1f}% after the shift"]
    lines.append(f"  {'order':>5}  {'amp ' + a:>12}  {'amp ' + b:>12}  {'ratio':>6}  {'dphase rad':>10}  {'diff/sigma':>10}")
    for row in doc["orders"]:
        ratio, dphi, sig = row["amplitude_ratio"], row["phase_difference_rad"], row["difference_sigma"]
        lines.append(f"  {row['order']:>5}  {row[f'amplitude_{a}']:>12.4g}  {row[f'amplitude_{b}']:>12.4g}  "
                     f"{'-' if ratio is None else f'{ratio:.3f}':>6}  {'-' if dphi is None else f'{dphi:+.3f}':>10}  "
                     f"{'-' if sig is None else f'{sig:.1f}':>10}")
    return lines
