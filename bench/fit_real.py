"""Benchmark: mavcal fit on real measured cogging data from other people's motors.

Reads fixtures/real/ (see its README: source, license, attribution) and prints a
Markdown table per data set: the orders found, the residual, and a split-half check -- fit on
half the points, predict the other half -- next to what a raw lookup map built from the same
half predicts (periodic linear interpolation of the direction-averaged, binned training data).
The ratio model/raw is measured side by side in one run.

Halves: an ODrive map (one revolution) is split into even and odd entries; the servo sweep
(about ten revolutions each way) into the first and the second half of each direction's
samples, so the halves are independent in time. ``cm.npy -> cm1.npy`` predicts a repeat
measurement of the same motor; ``cm.npy + cm1.npy`` fits both (each angle measured twice, so
the noise floor comes from the repeats) and is split into even and odd entries.

Run: python bench/fit_real.py
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mavcal.analysis import analyze
from mavcal.angles import wrap_angle
from mavcal.importers import read_input
from mavcal.waveform import Waveform

REAL = Path(__file__).resolve().parent.parent / "fixtures" / "real"


def subset(w: Waveform, mask: np.ndarray, tag: str) -> Waveform:
    """The waveform restricted to ``mask`` (every per-sample array sliced)."""
    fields = {}
    for f in dataclasses.fields(w):
        value = getattr(w, f.name)
        if isinstance(value, np.ndarray) and value.shape == (len(w),):
            value = value[mask]
        fields[f.name] = value
    fields["source"] = f"{w.source}[{tag}]"
    return Waveform(**fields)


def concatenate(a: Waveform, b: Waveform) -> Waveform:
    """One waveform holding both maps (as if given as two inputs), for the bench's halves."""
    return Waveform(angle_rad=np.concatenate([a.angle_rad, b.angle_rad]), direction=np.concatenate([a.direction, b.direction]),
                    effort=np.concatenate([a.effort, b.effort]), effort_unit=a.effort_unit, kind=a.kind,
                    source=f"{a.source}+{b.source}", frame=a.frame)


def target(w: Waveform) -> tuple[np.ndarray, np.ndarray]:
    """Wrapped angles and effort with each direction's own mean removed (friction and offset out)."""
    e = w.effort.astype(float).copy()
    for d in (1, -1):
        m = w.direction == d
        if m.any():
            e[m] -= e[m].mean()
    return wrap_angle(w.angle_rad), e


def raw_map_prediction(train: Waveform, angle: np.ndarray, bins: int) -> np.ndarray:
    """What a raw lookup table from ``train`` predicts at ``angle``: the training data binned
    into ``bins`` angle bins (directions averaged), linearly interpolated around the circle."""
    a, e = target(train)
    index = np.minimum((a / (2 * math.pi) * bins).astype(np.int64), bins - 1)
    count = np.bincount(index, minlength=bins)
    full = count > 0
    centre = (np.arange(bins)[full] + 0.5) * 2 * math.pi / bins
    value = np.bincount(index, weights=e, minlength=bins)[full] / count[full]
    return np.interp(angle, centre, value, period=2 * math.pi)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def row(name: str, options: dict, train: Waveform, test: Waveform, full: Waveform, bins: int) -> list[str]:
    t0 = time.perf_counter()
    model_full = analyze([full], **options).model
    seconds = time.perf_counter() - t0
    model_half = analyze([train], **options).model
    a, e = target(test)
    cog = model_full.rms()
    model_error = rms(e - model_half.evaluate(a))
    raw_error = rms(e - raw_map_prediction(train, a, bins))
    q = model_full.quality
    strongest = sorted(model_full.harmonics, key=lambda h: -h.amplitude)[:6]
    physics = f"{options['slots']}N{options['poles']}P" if options.get("slots") else "data-driven"
    return [
        name, physics, str(len(full)), str(len(model_full.harmonics)),
        " ".join(str(h.order) for h in strongest),
        f"{cog:.4g}", f"{q['residual_rms']:.4g} ({100 * q['residual_fraction']:.0f}%)",
        f"{100 * model_error / cog:.1f}%", f"{100 * raw_error / cog:.1f}%", f"{model_error / raw_error:.2f}",
        f"{3 * len(model_full.harmonics)} / {bins}", f"{seconds:.2f}",
    ]


def main() -> int:
    if not REAL.is_dir():
        print(f"no real data at {REAL} (see the project README)", file=sys.stderr)
        return 1
    rows = []
    odrive = REAL / "siteks-odrive"
    for stem in ("cm", "cm1", "cm0_raw_v2", "cm2_raw"):
        w = read_input(odrive / f"{stem}.npy", cpr=32768)
        even = np.arange(len(w)) % 2 == 0
        for options in ({"slots": 12, "poles": 14}, {}):
            rows.append(row(f"{stem}.npy (even -> odd)", options, subset(w, even, "even"), subset(w, ~even, "odd"),
                            w, len(w) // 2))
    cm, cm1 = (read_input(odrive / f"{s}.npy", cpr=32768) for s in ("cm", "cm1"))
    rows.append(row("cm.npy -> cm1.npy (repeat)", {"slots": 12, "poles": 14}, cm, cm1, cm, len(cm)))
    both = concatenate(cm, cm1)  # two measurements of each angle: the noise floor comes from repeats
    even = np.arange(len(both)) % 2 == 0
    rows.append(row("cm.npy + cm1.npy (even -> odd)", {"slots": 12, "poles": 14}, subset(both, even, "even"),
                    subset(both, ~even, "odd"), both, len(cm) // 2))
    raw = np.loadtxt(REAL / "adamb314-servoproject" / "motorCoggingTorque.txt")
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "servo.csv"  # the conversion docs/fit.md documents (there as awk)
        with csv.open("w") as handle:
            handle.write("time_s,effort,angle_counts,direction\n")
            for i, (t, _, u, counts) in enumerate(raw):
                handle.write(f"{float(t)!r},{float(u)!r},{float(counts)!r},{1 if i < 3220 else -1}\n")
        servo = read_input(csv, cpr=2048, effort_unit="duty")
    first = np.zeros(len(servo), bool)
    for d in (1, -1):
        index = np.flatnonzero(servo.direction == d)
        first[index[: index.size // 2]] = True
    rows.append(row("servo sweep (1st -> 2nd half)", {}, subset(servo, first, "first"), subset(servo, ~first, "second"),
                    servo, 512))
    head = ["data set", "orders from", "points", "orders kept", "strongest orders", "cogging RMS",
            "residual RMS (of cogging)", "split-half error: model", "split-half error: raw map", "model / raw",
            "floats: model / raw map", "fit s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()
    print("Units: A for the ODrive maps, raw PWM duty units for the servo. Split-half errors are RMS over the held-out")
    print("points of (held-out effort, per-direction mean removed) minus the prediction, as a % of the cogging RMS;")
    print("they include the held-out points' own noise, the same for both predictions.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
