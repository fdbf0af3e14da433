"""Benchmark: mavcal fit on real measured cogging data from other people's motors.

Reads fixtures/real/ (see its README: source, license, attribution). First, the figure that
matters: fit one ODrive map, predict its REPEAT (``cm.npy`` and ``cm1.npy`` are two
measurements of one motor), as RMS of (repeat - prediction) / RMS of the repeat, means
removed, next to the raw map used as the table, a plain least-squares Fourier series of
orders 1..200 and the same with per-order shrinkage (amplitude x max(0, 1 - 2 var/|c|^2)),
and, with ``--baseline-mavcal PATH``, an earlier mavcal's ``fit`` + ``export-table`` (4096
entries, as a user would). Beside them: the model's predicted remaining ripple and what the
repeat shows (RMS difference to the repeat with the repeat's own noise taken out: half the
variance of the difference of the two runs), both as a fraction of the cogging RMS. Two columns
bound what choosing better could reach, each chosen against the repeat itself: the best taper (the
shape mavcal's broadband stage uses) and the best smooth per-order weights. Repeat errors print to
four decimals: the issue's bars (<= 0.095) sit within a few ten-thousandths of them.

Then a Markdown table per data set: the orders found, the residual, and a split-half check -- fit on
half the points, predict the other half -- next to what a raw lookup map built from the same
half predicts (periodic linear interpolation of the direction-averaged, binned training data).
The ratio model/raw is measured side by side in one run.

Halves: an ODrive map (one revolution) is split into even and odd entries; the servo sweep
(about ten revolutions each way) into the first and the second half of each direction's
samples, so the halves are independent in time. ``cm.npy -> cm1.npy`` predicts a repeat
measurement of the same motor; ``cm.npy + cm1.npy`` fits both (each angle measured twice, so
the noise floor comes from the repeats) and is split into even and odd entries.

Run: python bench/fit_real.py [--baseline-mavcal /path/to/old/venv/bin/mavcal]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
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


def fourier_prediction(train: np.ndarray, n: int, top: int, shrink: bool) -> np.ndarray:
    """Least-squares Fourier series of orders 1..top of a uniform map (its FFT), optionally each
    coefficient shrunk by max(0, 1 - 2 var/|c|^2) with var from the orders above ``top``; at n points."""
    c = np.fft.rfft(train - train.mean()) * 2 / train.size
    if shrink:
        var = float(np.mean(np.abs(c[top + 1 :]) ** 2)) / 2 if c.size > top + 1 else 0.0
        c = c * np.maximum(0.0, 1 - 2 * var / np.maximum(np.abs(c) ** 2, 1e-300))
    c[top + 1 :] = 0
    c[0] = 0
    full = np.zeros(n // 2 + 1, dtype=complex)
    full[: min(c.size, full.size)] = c[: full.size]
    return np.fft.irfft(full * n / 2, n)


def repeat_error(prediction: np.ndarray, repeat: np.ndarray) -> float:
    r = repeat - prediction
    return float(np.std(r) / np.std(repeat))


def baseline_prediction(mavcal: str, path: Path, every: int, n: int) -> np.ndarray:
    """An earlier mavcal's fit + export-table (JSON, 4096 entries), evaluated as a table."""
    with tempfile.TemporaryDirectory() as tmp:
        src = path
        if every > 1:
            src = Path(tmp) / path.name.replace(".npy", f"-every{every}.csv")
            values = np.load(path)[::every]
            with src.open("w") as handle:
                handle.write("angle_counts,direction,effort\n")
                for i, v in enumerate(values):
                    handle.write(f"{i * every * 8},1,{float(v)!r}\n")
        subprocess.run([mavcal, "fit", str(src), "--cpr", "32768", "--slots", "12", "--poles", "14", "-o",
                        f"{tmp}/m.json"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        subprocess.run([mavcal, "export-table", f"{tmp}/m.json", "--format", "json", "--size", "4096", "-o",
                        f"{tmp}/t.json"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        t = json.loads(Path(f"{tmp}/t.json").read_text())
    values = np.asarray(t["values"], float) * (float(t.get("scale", 1)) if str(t.get("dtype", "")).startswith("int") else 1)
    theta = np.arange(n) * 2 * math.pi / n
    return np.interp(theta, np.arange(values.size) * 2 * math.pi / values.size, values, period=2 * math.pi)


def hindsight_error(train: np.ndarray, repeat: np.ndarray, half: int = 32) -> float:
    """The repeat error of the best smooth per-order weights, chosen against the repeat itself:
    weight_k = (cross-power / train power), each summed over orders k-half..k+half, clipped to
    0..1. No method that sees only ``train`` can be expected to do better."""
    a, b = np.fft.rfft(train - train.mean()), np.fft.rfft(repeat - repeat.mean())
    box = np.ones(2 * half + 1)
    weight = np.clip(np.convolve(np.real(b * np.conj(a)), box, "same") / np.convolve(np.abs(a) ** 2, box, "same"), 0, 1)
    return repeat_error(np.fft.irfft(a * weight, train.size), repeat)


def hindsight_taper_error(train: np.ndarray, repeat: np.ndarray) -> float:
    """The repeat error of the best taper in hindsight (weight 1 to order k1, falling linearly to
    0 at k2, the shape mavcal's broadband stage uses), k1 and k2 chosen against the repeat itself
    on a grid of 5 and 10 orders: what choosing the taper better could reach at most."""
    a = np.fft.rfft(train - train.mean())
    k = np.arange(a.size)
    return min(repeat_error(np.fft.irfft(a * np.clip((k2 - k) / (k2 - k1), 0, 1), train.size), repeat)
               for k1 in range(40, 300, 5) for k2 in range(k1 + 10, 700, 10))


def repeat_table(baseline: str | None) -> list[str]:
    """Fit one map (or every 8th or 16th point of it: 512 or 256 points, the latter too few to
    resolve 2 x LCM), predict the repeat: cm/cm1 (a repeat pair), and
    cm0_raw_v2/cm2_raw (two later, noisier maps: a harder pair, and no repeat by ``mavcal fit
    --compare``'s verdict, "different: maps differ by 31% of the cogging RMS even after the best
    shift", half of that power at orders 1-100, against "same motor, same frame", 6.8 %, for cm/cm1;
    their "repeat shows" holds that change)."""
    odrive = REAL / "siteks-odrive"
    maps = {s: np.load(odrive / f"{s}.npy") for s in ("cm", "cm1", "cm0_raw_v2", "cm2_raw")}
    head = ["fit on -> predict", "points", "mavcal: repeat error", "raw map", "LS 1..200", "LS 1..200 shrunk",
            *(["previous mavcal"] if baseline else []), "best taper in hindsight", "best smooth weights in hindsight",
            "mavcal / raw map",
            "orders kept", "predicted remaining (95 %)", "repeat shows", "predicted / shown", "shown inside", "fit s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    pairs = [(a, b, every) for a, b in (("cm", "cm1"), ("cm1", "cm"), ("cm0_raw_v2", "cm2_raw"), ("cm2_raw", "cm0_raw_v2"))
             for every in (1, 8, 16)]
    for src, dst, every in sorted(pairs, key=lambda p: (p[0].startswith("cm0") or p[0].startswith("cm2"), p[2])):
        train_full, repeat = maps[src], maps[dst]
        n = repeat.size
        w = read_input(odrive / f"{src}.npy", cpr=32768)
        if every > 1:
            w = subset(w, np.arange(len(w)) % every == 0, f"every {every}")
        t0 = time.perf_counter()
        model = analyze([w], slots=12, poles=14).model
        seconds = time.perf_counter() - t0
        theta = np.arange(n) * 2 * math.pi / n
        ours = repeat_error(model.evaluate(theta), repeat)
        train = train_full[::every]
        raw = repeat_error(np.interp(theta, np.arange(train.size) * 2 * math.pi / train.size, train, period=2 * math.pi),
                           repeat)
        top = min(200, train.size // 2 - 1)
        plain = repeat_error(fourier_prediction(train, n, top, False), repeat)
        shrunk = repeat_error(fourier_prediction(train, n, top, True), repeat)
        old = [f"{repeat_error(baseline_prediction(baseline, odrive / f'{src}.npy', every, n), repeat):.4f}"] if baseline else []
        floor = [f"{hindsight_taper_error(train_full, repeat):.4f}", f"{hindsight_error(train_full, repeat):.4f}"] \
            if every == 1 else ["", ""]
        cog = model.quality["cogging_rms"]
        mse = float(np.var(repeat - model.evaluate(theta)))
        shown = math.sqrt(max(mse - np.var(train_full - repeat) / 2.0, 0.0)) / cog
        predicted = model.quality["remaining_ripple_rms_predicted"] / cog
        lo, hi = (x / cog for x in model.quality["remaining_ripple_rms_interval"])
        name = f"{src}.npy{'' if every == 1 else f' every {every}th point'} -> {dst}.npy"
        lines.append("| " + " | ".join([
            name, str(len(w)), f"**{ours:.4f}**", f"{raw:.4f}", f"{plain:.4f}", f"{shrunk:.4f}", *old, *floor,
            f"{ours / raw:.2f}", str(len(model.harmonics)), f"{predicted:.3f} ({lo:.3f}-{hi:.3f})", f"{shown:.3f}",
            f"{predicted / shown:.2f}", "yes" if lo <= shown <= hi else "no", f"{seconds:.2f}"]) + " |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description="mavcal fit on measured cogging maps")
    ap.add_argument("--baseline-mavcal", help="an earlier mavcal executable, for its column")
    args = ap.parse_args()
    if not REAL.is_dir():
        print(f"no real data at {REAL} (see the project README)", file=sys.stderr)
        return 1
    print("\n".join(repeat_table(args.baseline_mavcal)))
    print()
    print("Repeat error: RMS(repeat - prediction) / RMS(repeat), means removed (lower is better; the repeat's own")
    print("noise is in every column). Predicted remaining / repeat shows: model error against the motor's true map,")
    print("as a fraction of the cogging RMS (the repeat's noise, half the variance of the runs' difference, taken out).")
    print()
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
