"""Calibration quality and device time: mavcal against ODrive-style and moteus-style
calibration, side by side on the same simulated motors, measured one way.

For every shipped profile and several units of each, every method calibrates a fresh
simulated unit through the Device interface; then each resulting table is verified on a
fresh instance of the same unit (same seed, so the uncompensated run is identical for all
methods) with mavcal's verification procedure: RMS and peak-to-peak of the direction-averaged
holding effort with compensation on, divided by off.

    python bench/calibration.py [--quick] [--out bench/results/DIR]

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
from baselines import moteus_style, odrive_style  # noqa: E402

from mavcal.calibrate import CalibrateSettings, calibrate  # noqa: E402
from mavcal.collect import HoldSettings, collect  # noqa: E402
from mavcal.device import CompensationTable, open_device  # noqa: E402
from mavcal.profiles import load_profile, shipped_profiles  # noqa: E402
from mavcal.recording import read_recording  # noqa: E402
from mavcal.table import load_table  # noqa: E402
from mavcal.verify import VerifySettings, verify_table  # noqa: E402

METHODS = ("mavcal", "odrive-0.5-style", "moteus-style", "raw-hold-both")


def _device_time(device) -> float:
    return float(device.read_state()["time_s"])


def run_mavcal(url, profile, workdir):
    with open_device(url) as device:
        summary = calibrate(device, profile, workdir, CalibrateSettings(verify=False, report=False))
    table = load_table(Path(workdir) / "table.json")
    return table.to_compensation_table("A"), summary.collect["device_time_s"], int(table.stored.nbytes)


def run_odrive(url, profile, workdir):
    with open_device(url) as device:
        result = odrive_style(device)
    return result.table, result.device_time_s, result.table_bytes


def run_moteus(url, profile, workdir):
    with open_device(url) as device:
        result = moteus_style(device, profile.motor.poles)
    return result.table, result.device_time_s, result.table_bytes


def run_raw_hold(url, profile, workdir):
    """The paper's waveform without the analysis: direction-averaged holds as the table."""
    settings = HoldSettings.for_profile(profile)
    path = Path(workdir) / "raw-hold.mcap"
    with open_device(url) as device:
        summary = collect(device, profile, settings, path)
    pairs = read_recording(path).forward_backward()
    angle = np.mod(pairs["angle_rad"].to_numpy(), 2 * math.pi)
    effort = pairs["effort_mean"].to_numpy() - pairs["effort_mean"].mean()
    order = np.argsort(angle)
    grid = 2 * math.pi * np.arange(settings.points) / settings.points
    values = np.interp(grid, angle[order], effort[order], period=2 * math.pi)
    return CompensationTable(values, "A"), summary.device_time_s, settings.points * 4


RUNNERS = {"mavcal": run_mavcal, "odrive-0.5-style": run_odrive, "moteus-style": run_moteus,
           "raw-hold-both": run_raw_hold}


def measure(url, profile, table, points, workdir):
    """mavcal's verification procedure on a fresh instance of the same unit."""
    with open_device(url) as device:
        result = verify_table(device, profile, table, VerifySettings(points=points, sweep=False), workdir)
    h = result.hold
    return h["rms_on"] / h["rms_off"], h["p2p_on"] / h["p2p_off"], h["noise_floor"] / h["rms_off"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one unit per profile, fewer verification points")
    parser.add_argument("--units", type=int, default=None, help="units per profile (default 3, quick 1)")
    parser.add_argument("--out", type=Path, default=None, help="write results.csv / results.json here")
    args = parser.parse_args()
    units = args.units or (1 if args.quick else 3)
    points = 61 if args.quick else 127
    rows = []
    started = time.monotonic()
    print("| profile | unit | method | device s | table bytes | residual RMS ratio | residual p2p ratio | noise floor / RMS off |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for name in shipped_profiles():
        profile = load_profile(name)
        for unit in range(units):
            url = f"sim://{name}?unit={unit}&seed={100 + unit}"
            for method in METHODS:
                with tempfile.TemporaryDirectory() as workdir:
                    table, device_s, nbytes = RUNNERS[method](url, profile, workdir)
                    rms, p2p, floor = measure(url, profile, table, points, workdir)
                row = {"profile": name, "unit": unit, "method": method, "device_s": device_s,
                       "table_bytes": nbytes, "rms_ratio": rms, "p2p_ratio": p2p, "floor_ratio": floor}
                rows.append(row)
                print(f"| {name} | {unit} | {method} | {device_s:.1f} | {nbytes} | {rms:.3f} | {p2p:.3f} | {floor:.3f} |",
                      flush=True)
    print("\nMedian over units, per profile and method:\n")
    print("| profile | method | device s | table bytes | residual RMS ratio | residual p2p ratio |")
    print("|---|---|---:|---:|---:|---:|")
    summary = []
    for name in shipped_profiles():
        for method in METHODS:
            sel = [r for r in rows if r["profile"] == name and r["method"] == method]
            med = {k: statistics.median(r[k] for r in sel) for k in ("device_s", "table_bytes", "rms_ratio", "p2p_ratio")}
            summary.append({"profile": name, "method": method, **med})
            print(f"| {name} | {method} | {med['device_s']:.1f} | {med['table_bytes']:.0f} | {med['rms_ratio']:.3f} | "
                  f"{med['p2p_ratio']:.3f} |")
    print("\nSummary per method (median over every unit of every profile):\n")
    for method in METHODS:
        sel = [r for r in rows if r["method"] == method]
        print(f"- {method}: residual RMS ratio {statistics.median(r['rms_ratio'] for r in sel):.3f}, "
              f"p2p ratio {statistics.median(r['p2p_ratio'] for r in sel):.3f}, "
              f"device time {statistics.median(r['device_s'] for r in sel):.1f} s, "
              f"table {statistics.median(r['table_bytes'] for r in sel):.0f} bytes")
    print(f"\nwall time {time.monotonic() - started:.0f} s; {units} unit(s) per profile; verification {points} points x 2 directions")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "results.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        (args.out / "results.json").write_text(json.dumps(
            {"date": datetime.date.today().isoformat(), "units": units, "verify_points": points,
             "rows": rows, "medians": summary}, indent=2) + "\n")
    print("\nMeasured data from other people's motors (fit only; bench/fit_real.py):\n")
    fit_real.main()


if __name__ == "__main__":
    main()
