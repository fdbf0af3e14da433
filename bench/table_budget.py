"""What a compensated motor is left with: the exported table, not the model, against the truth.

    python bench/table_budget.py [--profiles a,b] [--units 2] [--cache DIR] [--baseline-mavcal PATH]

A user compensates with the table ``mavcal export-table`` writes by default (``--size auto
--dtype auto``, as ``calibrate`` picks it), so the ripple left is the table's error against the
truth, not the model's. For each simulator recording (collected once into ``--cache`` as
``bench/fit_sim.py`` does) the ``mavcal`` on PATH fits the model once; this mavcal's and, with
``--baseline-mavcal``, an earlier mavcal's ``export-table`` each sample that same model, side
by side. Columns: RMS of (model - truth) and of (table - truth), % of the truth's RMS, the
table's size, dtype and bytes, and table error / model error (1.00: the table costs nothing).
Then the measured maps: fit ``cm.npy``, export, predict the repeat ``cm1.npy`` (and back), as
the before-stop hook does but at the auto size.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from fit_sim import PROFILES, collect, fit, truth_effort

REAL = Path(__file__).resolve().parent.parent / "fixtures" / "real" / "siteks-odrive"
GRID = 16384  # truth grid, points per revolution


def export(mavcal: str, model: Path, out: Path, *options: str) -> tuple[np.ndarray, str]:
    """``export-table`` to JSON with ``mavcal``: (physical entries, "size x dtype, bytes")."""
    subprocess.run([mavcal, "export-table", str(model), "--format", "json", "-o", str(out), *options], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    doc = json.loads(out.read_text())
    values = np.asarray(doc["values"], float) * float(doc["scale"])
    itemsize = {"float32": 4, "int16": 2, "int8": 1}[doc["dtype"]]
    return values, f"{values.size} x {doc['dtype']}, {values.size * itemsize} B"


def evaluate(values: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The table as firmware reads it: linear interpolation, wrapping at one revolution."""
    angles = np.arange(values.size) * 2 * math.pi / values.size
    return np.interp(theta, angles, values, period=2 * math.pi)


def error(prediction: np.ndarray, truth: np.ndarray) -> float:
    r = prediction - prediction.mean() - truth
    return float(np.sqrt(np.mean(r**2)) / np.sqrt(np.mean(truth**2)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--units", type=int, default=2)
    ap.add_argument("--methods", default="sweep,hold")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/mavcal-fit-sim"))
    ap.add_argument("--baseline-mavcal", help="another mavcal executable whose export-table runs beside this one")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    here = "mavcal"
    theta = np.arange(GRID) * 2 * math.pi / GRID
    head = "| profile | method | unit | model error | this: table | this: error | this / model |"
    rule = "|---|---|---:|---:|---|---:|---:|"
    if args.baseline_mavcal:
        head += " baseline: table | baseline: error | baseline / model | this / baseline |"
        rule += "---|---:|---:|---:|"
    print(head)
    print(rule)
    ratios: dict[str, list[float]] = {"this": [], "base": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for profile in args.profiles.split(","):
            for method in args.methods.split(","):
                for unit in range(args.units):
                    recording = collect(profile, unit, method, args.cache)
                    model, _ = fit(recording, tmp / "model.json")
                    truth = truth_effort(profile, unit, theta)
                    model_error = error(model.evaluate(theta), truth)
                    values, shape = export(here, tmp / "model.json", tmp / "t.json")
                    this = error(evaluate(values, theta), truth)
                    ratios["this"].append(this / model_error)
                    cells = [profile, method, str(unit), f"{100 * model_error:.3f} %", shape, f"{100 * this:.3f} %",
                             f"{this / model_error:.2f}"]
                    if args.baseline_mavcal:
                        values, shape = export(args.baseline_mavcal, tmp / "model.json", tmp / "b.json")
                        base = error(evaluate(values, theta), truth)
                        ratios["base"].append(base / model_error)
                        cells += [shape, f"{100 * base:.3f} %", f"{base / model_error:.2f}", f"{this / base:.2f}"]
                    print("| " + " | ".join(cells) + " |", flush=True)
        for key, values in ratios.items():
            if values:
                print(f"\n{'this mavcal' if key == 'this' else 'baseline'}: table error / model error, median "
                      f"{np.median(values):.2f}, max {np.max(values):.2f}, over {len(values)} models")
        print("\n| fit on -> predict | this: table | this: repeat error | baseline: table | baseline: repeat error |")
        print("|---|---|---:|---|---:|")
        for train, repeat in (("cm", "cm1"), ("cm1", "cm")):
            subprocess.run([here, "fit", str(REAL / f"{train}.npy"), "--cpr", "32768", "--slots", "12", "--poles", "14",
                            "-o", str(tmp / "real.json")],
                           check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            target = np.load(REAL / f"{repeat}.npy")
            target = target - target.mean()
            grid = np.arange(target.size) * 2 * math.pi / target.size
            cells = [f"{train}.npy -> {repeat}.npy"]
            for mavcal in (here, args.baseline_mavcal):
                if mavcal is None:
                    cells += ["", ""]
                    continue
                values, shape = export(mavcal, tmp / "real.json", tmp / "r.json")
                cells += [shape, f"{error(evaluate(values, grid), target):.4f}"]
            print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
