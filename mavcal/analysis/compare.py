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
from .align import SAME_MOTOR, FrameShift, frame_shift
from .document import json_ready

SCHEMA = "mavcal.model-comparison"
VERSION = 1


def _coefficients(model: CoggingModel, orders: np.ndarray) -> np.ndarray:
    """Complex coefficient ``amplitude * exp(i*phase)`` per order (0 where the model has none)."""
    by_order = {h.order: h.amplitude * np.exp(1j * h.phase_rad) for h in model.harmonics}
    return np.array([by_order.get(int(k), 0.0) for k in orders], dtype=complex)


def _stderr(model: CoggingModel, orders: np.ndarray) -> np.ndarray:
    by_order = {h.order: h.amplitude_stderr for h in model.harmonics}
    return np.array([by_order.get(int(k), np.nan) for k in orders])


def best_shift(a: CoggingModel, b: CoggingModel) -> FrameShift:
    """The shift that best aligns model ``b`` with ``a`` (:func:`~.align.frame_shift` on their
    harmonics, with their standard errors)."""
    orders = np.array(sorted({h.order for h in a.harmonics} | {h.order for h in b.harmonics}), dtype=int)
    se = np.hypot(_stderr(a, orders), _stderr(b, orders))
    return frame_shift(orders, _coefficients(a, orders), _coefficients(b, orders), se)


def compare_models(a: CoggingModel, b: CoggingModel, label_a: str = "A", label_b: str = "B") -> dict:
    """The comparison document (JSON-ready): shift, differences, per-order table, verdict."""
    if a.effort_unit != b.effort_unit:
        raise InputError(f"cannot compare {label_a} ({a.effort_unit}) with {label_b} ({b.effort_unit}): effort units differ")
    found = best_shift(a, b)
    shift, shift_se, correlation, ambiguous = found.shift_rad, found.stderr_rad, found.correlation, found.ambiguous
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
    elif found.mirrored:
        verdict = (f"mirrored: {label_b} lines up with {label_a}'s mirror image, leaving "
                   f"{100 * found.mirrored_difference:.0f}% of the cogging RMS (an encoder or the phase order "
                   "reversed)")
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
        "relative_rms_difference_mirrored": found.mirrored_difference,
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
