"""Fleet calibration wall time: N simulated units with --jobs J against --jobs 1, side by side.

Runs ``mavcal calibrate --device URL1 ... --jobs J -o DIR --db sqlite:///...`` as a user would
(a fresh process each time, the full default calibration of each unit), alternating the job
counts so both see the same machine load, and prints a markdown table with the speed-up as
a ratio measured in the same run. Also reports the host's load average, since the two cores
may be shared.

    python bench/fleet.py [--units 6] [--jobs 3] [--profile gbm2804] [--repeats 1]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(units: int, jobs: int, profile: str, workdir: Path) -> tuple[float, dict]:
    """Wall seconds of one fleet calibration, and its fleet.json document plus each unit's
    own wall time (``unit_wall_s``, from the database rows)."""
    db = f"sqlite:///{workdir / 'results.sqlite'}"
    devices = [a for k in range(1, units + 1) for a in ("--device", f"sim://{profile}?unit={k}&seed={k}")]
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mavcal.cli", "calibrate", *devices, "--jobs", str(jobs),
                    "-o", str(workdir / "out"), "--db", db, "--quiet"], check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    report = subprocess.run([sys.executable, "-m", "mavcal.cli", "fleet", "report", "--db", db, "--json", "-"],
                            check=True, capture_output=True, text=True)
    runs = subprocess.run([sys.executable, "-m", "mavcal.cli", "fleet", "list", "--db", db, "--json"],
                          check=True, capture_output=True, text=True)
    return wall, json.loads(report.stdout) | {"unit_wall_s": [r["wall_s"] for r in json.loads(runs.stdout)]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=int, default=6)
    parser.add_argument("--jobs", type=int, default=3)
    parser.add_argument("--profile", default="gbm2804")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    walls: dict[int, list[float]] = {args.jobs: [], 1: []}
    unit_walls: dict[int, list[float]] = {args.jobs: [], 1: []}
    doc = None
    loads = [os.getloadavg()[0]]
    for repeat in range(args.repeats):
        for jobs in ((args.jobs, 1) if repeat % 2 == 0 else (1, args.jobs)):  # alternate who goes first
            with tempfile.TemporaryDirectory(prefix="mavcal-bench-fleet-") as tmp:
                wall, doc = run(args.units, jobs, args.profile, Path(tmp))
            walls[jobs].append(wall)
            unit_walls[jobs] += doc["unit_wall_s"]
            loads.append(os.getloadavg()[0])
    best = {jobs: min(w) for jobs, w in walls.items()}
    print(f"{args.units} x sim://{args.profile} (full default calibration each: collect, fit, export, verify, report), "
          f"{os.cpu_count()} cores, load average (1 min) {min(loads):.1f}-{max(loads):.1f} during the run\n")
    print("| jobs | wall [s] (best of runs) | wall per unit [s] | one unit's own wall, median [s] | runs [s] |")
    print("|---:|---:|---:|---:|---|")
    for jobs in (1, args.jobs):
        print(f"| {jobs} | {best[jobs]:.1f} | {best[jobs] / args.units:.1f} | {statistics.median(unit_walls[jobs]):.1f} | "
              f"{', '.join(f'{w:.1f}' for w in walls[jobs])} |")
    print(f"\nspeed-up --jobs {args.jobs} vs --jobs 1: {best[1] / best[args.jobs]:.2f}x")
    fit, y = doc["fit"], doc["yield"]
    print(f"last run's fleet report: {len(doc['units'])} units, yield {y['passed']}/{y['units']}, "
          f"TRR after = {fit['slope']:.4f} x TRR before, R² {fit['r2']:.4f}")


if __name__ == "__main__":
    main()
