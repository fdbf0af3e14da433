"""Where a simulated unit's model error sits, order by order, and how much of it the profile's
torque constant leaves: each recording is fitted as ``mavcal fit`` does, then again with the
unit's own Kt in the profile (what no user has; the simulator knows it).

    python bench/order_errors.py [--profile joint24n22p] [--method sweep] [--units 0,1,2]
                                 [--cache DIR] [--top 4]

Recordings are collected into ``--cache`` as ``bench/fit_sim.py`` does (same file names: one
cache serves both). Errors are RMS of (model - truth) / RMS(truth) [%]; an order's error is
its share of that (the RMS of its term). ``truth / model`` is the amplitude ratio at that
order (0: the model holds nothing there; inf: the truth holds nothing there).
"""

from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from fit_sim import SEED, collect, fit, truth_effort

from mavcal.model import CoggingModel
from mavcal.profiles import load_profile, shipped_profiles
from mavcal.sim.unit import draw_unit

GRID = 1 << 14  # evaluation points per revolution


def with_unit_kt(profile: str, unit: int, out: Path) -> Path:
    """A copy of the shipped profile file whose Kt is the unit's own [Nm/A]."""
    kt = draw_unit(load_profile(profile), unit).kt_nm_per_a
    text = shipped_profiles()[profile].read_text(encoding="utf-8")
    out.write_text(re.sub(r'(?m)^kt = ".*"$', f'kt = "{kt:.6g} Nm/A"', text))
    return out


def order_errors(model: CoggingModel, true: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(total error, per-order error, model and truth complex coefficients), errors as fractions
    of the truth's RMS."""
    theta = np.linspace(0, 2 * math.pi, GRID, endpoint=False)
    values = model.evaluate(theta)
    m = np.fft.rfft(values - values.mean()) / GRID * 2
    t = np.fft.rfft(true) / GRID * 2
    rms = float(np.sqrt(np.mean(true**2)))
    per_order = np.abs(m - t) / math.sqrt(2) / rms
    return float(np.sqrt(np.sum(per_order[1:] ** 2))), per_order, m, t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="joint24n22p")
    ap.add_argument("--method", default="sweep", choices=("sweep", "hold"))
    ap.add_argument("--units", default="0,1,2")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/mavcal-fit-sim"))
    ap.add_argument("--top", type=int, default=4, help="largest order errors listed per fit")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    theta = np.linspace(0, 2 * math.pi, GRID, endpoint=False)
    prof = load_profile(args.profile)
    print("| unit | Kt: unit / profile | model error | predicted | largest order errors (truth / model amplitude) "
          "| with the unit's Kt | its largest order errors |")
    print("|---:|---:|---:|---:|---|---:|---|")
    for unit in (int(u) for u in args.units.split(",")):
        rec = collect(args.profile, unit, args.method, args.cache)
        true = truth_effort(args.profile, unit, theta)
        rms = float(np.sqrt(np.mean(true**2)))
        cells = []
        for label, extra in (("profile", []), ("unit", ["--profile", str(with_unit_kt(
                args.profile, unit, args.cache / f"{args.profile}-u{unit}-kt.toml"))])):
            out = args.cache / f"{args.profile}-u{unit}-{args.method}{'' if label == 'profile' else '-kt'}.json"
            if extra:
                subprocess.run(["mavcal", "fit", str(rec), *extra, "-o", str(out), "-q"], check=True)
                model = CoggingModel.load(out)
            else:
                model, _ = fit(rec, out)
            total, per_order, m, t = order_errors(model, true)
            largest = np.argsort(-per_order[1:])[: args.top] + 1
            listed = ", ".join(f"{k}: {100 * per_order[k]:.2f} % ({_ratio(t[k], m[k])})" for k in largest)
            predicted = model.quality.get("remaining_ripple_rms_predicted")
            cells.append((total, None if predicted is None else predicted / rms, listed))
        kt = draw_unit(prof, unit).kt_nm_per_a / prof.motor.kt_nm_per_a
        (e0, p0, l0), (e1, _, l1) = cells
        print(f"| {unit} | {kt:.3f} | {100 * e0:.2f} % | {'' if p0 is None else f'{100 * p0:.2f} %'} | {l0} | "
              f"{100 * e1:.2f} % | {l1} |")
    print(f"\n{args.profile} {args.method}, sim seed {SEED}; Kt tolerance of the profile "
          f"{100 * prof.motor.kt_tolerance:.3g} %")
    return 0


def _ratio(truth: complex, model: complex) -> str:
    if abs(model) < 1e-12:
        return "model 0"
    if abs(truth) < 1e-3 * abs(model):
        return "truth 0"
    return f"{abs(truth) / abs(model):.3f}"


if __name__ == "__main__":
    sys.exit(main())
