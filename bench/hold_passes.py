"""Benchmark: position holds in interleaved passes against one pass, side by side with an earlier mavcal.

`collect --method hold --passes P` visits every P-th grid point per pass (what `--until-converged`
does, with 4 passes). Each recording is collected twice on the same simulated unit (seed 1): by
this mavcal and by ``--baseline-mavcal`` (an earlier one, same simulator and seed), and both are
fitted by this mavcal's `fit`, so the columns differ by the collection alone. Errors are against the
simulator's truth (`fit_sim.truth_effort`), as % of its RMS: "holds" is the raw forward/backward
average of the points, "model" the fitted model at 8192 angles; "device s" the simulated time the
collection took.

Run: python bench/hold_passes.py --baseline-mavcal /path/to/old/mavcal [--profiles ...] [--units 3]
"""

from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from fit_sim import SEED, truth_effort

from mavcal.analysis import analyze
from mavcal.importers import read_input
from mavcal.recording import read_recording


def collect(mavcal: str, profile: str, unit: int, passes: int, path: Path) -> float:
    """Collect (once: kept in the cache) and return the device time [s] the collection took."""
    log = path.with_suffix(".log")
    if not path.exists():
        done = subprocess.run([mavcal, "collect", "--device", f"sim://{profile}?seed={SEED}&unit={unit}", "--method",
                               "hold", "--passes", str(passes), "-o", str(path)], check=True, capture_output=True, text=True)
        log.write_text(done.stderr)
    return float(re.findall(r"device time ([0-9.]+) s", log.read_text())[-1])


def errors(profile: str, unit: int, path: Path) -> tuple[float, float, float]:
    """(holds' error, model's error, predicted / measured), errors as fractions of the truth's RMS."""
    pairs = read_recording(path).forward_backward()
    angle = pairs["angle_rad"].to_numpy()
    true = truth_effort(profile, unit, angle)
    held = pairs["effort_mean"].to_numpy()
    holds = float(np.std(held - held.mean() - true) / np.std(true))
    model = analyze([read_input(path)]).model
    theta = np.arange(8192) * 2 * math.pi / 8192
    true = truth_effort(profile, unit, theta)
    fitted = model.evaluate(theta)
    error = float(np.sqrt(np.mean((fitted - fitted.mean() - true) ** 2)) / np.sqrt(np.mean(true**2)))
    predicted = model.quality["remaining_ripple_rms_predicted"] / model.quality["cogging_rms"]
    return holds, error, predicted / error


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-mavcal", required=True, help="an earlier mavcal executable")
    ap.add_argument("--profiles", default="gbm2804,drone1306,arm5208")
    ap.add_argument("--units", type=int, default=3)
    ap.add_argument("--passes", default="1,2,4")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/mavcal-hold-passes"))
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    print("| profile | unit | passes | holds: this / baseline | model error: this / baseline | this / baseline "
          "| predicted / measured: this / baseline | device s: this / baseline |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    ratios: dict[int, list[float]] = {}
    for profile in args.profiles.split(","):
        for unit in range(args.units):
            for passes in map(int, args.passes.split(",")):
                row = []
                for who, exe in (("this", "mavcal"), ("base", args.baseline_mavcal)):
                    path = args.cache / f"{profile}-u{unit}-p{passes}-{who}.mcap"
                    row.append((collect(exe, profile, unit, passes, path), *errors(profile, unit, path)))
                (t, h, e, r), (tb, hb, eb, rb) = row
                ratios.setdefault(passes, []).append(e / eb)
                print(f"| {profile} | {unit} | {passes} | {100 * h:.2f} / {100 * hb:.2f} % | {100 * e:.3f} / "
                      f"{100 * eb:.3f} % | {e / eb:.2f} | {r:.2f} / {rb:.2f} | {t:.0f} / {tb:.0f} |")
                sys.stdout.flush()
    print()
    for passes, r in ratios.items():
        print(f"passes {passes}: model error this / baseline, median {np.median(r):.2f} (range {min(r):.2f}-{max(r):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
