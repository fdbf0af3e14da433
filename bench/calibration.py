"""Calibration quality and device time: mavcal against ODrive-style and moteus-style
calibration, side by side on the same simulated motors, measured one way.

For every shipped profile and several units of each, every method calibrates a fresh
simulated unit through the Device interface; then each resulting table is verified on a
fresh instance of the same unit (same seed, so the uncompensated run is identical for all
methods) with mavcal's thorough verification procedure: RMS and peak-to-peak of the
direction-averaged holding effort with compensation on, divided by off. Device time is the
method's collection plus the verification it runs itself (mavcal: ``calibrate``'s default,
the short one; the others verify nothing). "error vs truth": RMS of what the method would
play back (mavcal: its model; others: their table) minus the unit's true holding effort,
over the truth's RMS, means removed.

    python bench/calibration.py [--quick] [--methods mavcal,...] [--no-real] [--out bench/results/DIR]

Then a fit-only run on the measured data in fixtures/real/ (bench/fit_real.py): orders
found, residual, and split-half prediction error of mavcal's model vs the raw map.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fit_real  # noqa: E402
from baselines import ODRIVE_BENCH_THRESHOLDS, ODRIVE_DEFAULT_THRESHOLDS, moteus_style, odrive_style  # noqa: E402

from mavcal.calibrate import CalibrateSettings, calibrate  # noqa: E402
from mavcal.collect import HoldSettings, collect  # noqa: E402
from mavcal.device import CompensationTable, open_device  # noqa: E402
from mavcal.model import CoggingModel  # noqa: E402
from mavcal.profiles import load_profile, shipped_profiles  # noqa: E402
from mavcal.recording import read_recording  # noqa: E402
from mavcal.table import load_table  # noqa: E402
from mavcal.verify import VerifySettings, verify_table  # noqa: E402

METHODS = ("mavcal", "odrive-0.5-style 5/5", "odrive-0.5-style 1/1 (defaults)", "moteus-style", "raw-hold-both")
GRID = 2 * math.pi * np.arange(8192) / 8192


def _relative_error(values: np.ndarray, truth: np.ndarray) -> float:
    """RMS(values - truth) / RMS(truth), each mean-removed."""
    truth = truth - truth.mean()
    return float(np.std(values - values.mean() - truth) / np.std(truth))


def run_mavcal(url, profile, workdir):
    with open_device(url) as device:
        summary = calibrate(device, profile, workdir, CalibrateSettings(report=False))
        truth = device.motor.truth.holding_effort_in_encoder_frame(GRID)
    table = load_table(Path(workdir) / "table.json")
    model = CoggingModel.load(Path(workdir) / "model.json")
    return {"table": table.to_compensation_table("A"), "collect_s": summary.device_time["collect_s"],
            "verify_s": summary.device_time["verify_s"], "bytes": int(table.stored.nbytes),
            "error": _relative_error(model.evaluate(GRID), truth),
            "own_reduction": summary.verify.reduction_rms_percent}


def _baseline(result, device):
    truth = device.motor.truth.holding_effort_in_encoder_frame(GRID)
    return {"table": result.table, "collect_s": result.device_time_s, "verify_s": 0.0, "bytes": result.table_bytes,
            "error": _relative_error(result.table.evaluate(GRID), truth), "own_reduction": None}


def run_odrive(thresholds):
    def run(url, profile, workdir):
        with open_device(url) as device:
            return _baseline(odrive_style(device, *thresholds), device)
    return run


def run_moteus(url, profile, workdir):
    with open_device(url) as device:
        return _baseline(moteus_style(device, profile.motor.poles), device)


def run_raw_hold(url, profile, workdir):
    """The paper's waveform without the analysis: direction-averaged holds as the table."""
    settings = HoldSettings.for_profile(profile)
    path = Path(workdir) / "raw-hold.mcap"
    with open_device(url) as device:
        summary = collect(device, profile, settings, path)
        truth = device.motor.truth.holding_effort_in_encoder_frame(GRID)
    pairs = read_recording(path).forward_backward()
    angle = np.mod(pairs["angle_rad"].to_numpy(), 2 * math.pi)
    effort = pairs["effort_mean"].to_numpy() - pairs["effort_mean"].mean()
    order = np.argsort(angle)
    grid = 2 * math.pi * np.arange(settings.points) / settings.points
    table = CompensationTable(np.interp(grid, angle[order], effort[order], period=2 * math.pi), "A")
    return {"table": table, "collect_s": summary.device_time_s, "verify_s": 0.0, "bytes": settings.points * 4,
            "error": _relative_error(table.evaluate(GRID), truth), "own_reduction": None}


RUNNERS = {"mavcal": run_mavcal, "odrive-0.5-style 5/5": run_odrive(ODRIVE_BENCH_THRESHOLDS),
           "odrive-0.5-style 1/1 (defaults)": run_odrive(ODRIVE_DEFAULT_THRESHOLDS), "moteus-style": run_moteus,
           "raw-hold-both": run_raw_hold}


def measure(url, profile, table, points, workdir):
    """mavcal's thorough verification procedure on a fresh instance of the same unit."""
    settings = VerifySettings(thorough=True, points=points, sweep=False)
    with open_device(url) as device:
        result = verify_table(device, profile, table, settings, workdir)
    h = result.ripple
    return h["rms_on"] / h["rms_off"], h["p2p_on"] / h["p2p_off"], h["noise_floor"] / h["rms_off"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one unit per profile, fewer verification points")
    parser.add_argument("--units", type=int, default=None, help="units per profile (default 3, quick 1)")
    parser.add_argument("--out", type=Path, default=None, help="write results.csv / results.json here")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help=f"comma-separated subset of: {', '.join(METHODS)} (default: all)")
    parser.add_argument("--no-real", action="store_true", help="skip the fit-only run on fixtures/real/")
    args = parser.parse_args()
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        parser.error(f"--methods: unknown {', '.join(unknown)}")
    units = args.units or (1 if args.quick else 3)
    points = 61 if args.quick else 127
    rows = []
    started = time.monotonic()
    print("| profile | unit | method | collect s | verify s | total device s | table bytes | verified RMS reduction "
          "| residual p2p ratio | error vs truth | own verify reduction | noise floor / RMS off |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in shipped_profiles():
        profile = load_profile(name)
        for unit in range(units):
            url = f"sim://{name}?unit={unit}&seed={100 + unit}"
            for method in methods:
                with tempfile.TemporaryDirectory() as workdir:
                    run = RUNNERS[method](url, profile, workdir)
                    rms, p2p, floor = measure(url, profile, run.pop("table"), points, workdir)
                row = {"profile": name, "unit": unit, "method": method, **run,
                       "device_s": run["collect_s"] + run["verify_s"], "reduction": 100 * (1 - rms),
                       "rms_ratio": rms, "p2p_ratio": p2p, "floor_ratio": floor}
                rows.append(row)
                own = "" if row["own_reduction"] is None else f"{row['own_reduction']:.1f} %"
                print(f"| {name} | {unit} | {method} | {row['collect_s']:.1f} | {row['verify_s']:.1f} | "
                      f"{row['device_s']:.1f} | {row['bytes']} | {row['reduction']:.1f} % | {p2p:.3f} | "
                      f"{100 * row['error']:.2f} % | {own} | {floor:.3f} |", flush=True)
    print("\nMedian over units, per profile and method (worst unit in brackets):\n")
    print("| profile | method | total device s | table bytes | verified RMS reduction | error vs truth |")
    print("|---|---|---:|---:|---:|---:|")
    summary = []
    for name in shipped_profiles():
        for method in methods:
            sel = [r for r in rows if r["profile"] == name and r["method"] == method]
            med = {k: statistics.median(r[k] for r in sel) for k in ("device_s", "bytes", "reduction", "error",
                                                                     "rms_ratio", "p2p_ratio")}
            worst = {"device_s": max(r["device_s"] for r in sel), "reduction": min(r["reduction"] for r in sel),
                     "error": max(r["error"] for r in sel)}
            summary.append({"profile": name, "method": method, **med, "worst": worst})
            print(f"| {name} | {method} | {med['device_s']:.1f} ({worst['device_s']:.1f}) | {med['bytes']:.0f} | "
                  f"{med['reduction']:.1f} % ({worst['reduction']:.1f} %) | {100 * med['error']:.2f} % "
                  f"({100 * worst['error']:.2f} %) |")
    print("\nSummary per method (median over every unit of every profile):\n")
    for method in methods:
        sel = [r for r in rows if r["method"] == method]
        print(f"- {method}: verified RMS reduction {statistics.median(r['reduction'] for r in sel):.1f} %, "
              f"p2p ratio {statistics.median(r['p2p_ratio'] for r in sel):.3f}, "
              f"device time {statistics.median(r['device_s'] for r in sel):.1f} s (collect + own verification), "
              f"error vs truth {100 * statistics.median(r['error'] for r in sel):.2f} %, "
              f"table {statistics.median(r['bytes'] for r in sel):.0f} bytes")
    print(f"\nwall time {time.monotonic() - started:.0f} s; {units} unit(s) per profile; judged by the thorough "
          f"verification, {points} points x 2 directions")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "results.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        (args.out / "results.json").write_text(json.dumps(
            {"date": datetime.date.today().isoformat(), "units": units, "verify_points": points,
             "rows": rows, "medians": summary}, indent=2) + "\n")
    if args.no_real:
        return
    print("\nMeasured data from other people's motors (fit only; bench/fit_real.py):\n")
    sys.argv = sys.argv[:1]  # fit_real parses its own (optional) arguments
    fit_real.main()


if __name__ == "__main__":
    main()
