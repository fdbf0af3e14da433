"""Two calibrations of one motor: do the models' standard errors say how far they differ?

For each shipped profile and collection method, two recordings of one simulated unit that differ
only in their noise (seeds 1 and 2, the collect settings of ``bench/fit_sim.py``) are fitted by
``mavcal fit`` and compared by ``mavcal fit --compare``. At the orders both models select (the
same estimator on both sides), |difference| / combined standard error is Rayleigh distributed
when the standard errors are right: median 1.18, mean square / 2 = 1, above 3 one order in 90.
``--baseline-mavcal`` runs another mavcal on the same recordings, side by side; ``--directions fwd``
collects forward only (nothing then measures the noise under the selected orders).

    python bench/compare_repeat.py [--units 2] [--directions both|fwd] [--baseline-mavcal PATH] [--cache DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from fit_sim import COLLECT, PROFILES

SEEDS = (1, 2)
RAYLEIGH = {"median": 1.18, "mean_square_half": 1.0, "above_3": 0.011}


def collect(profile: str, unit: int, seed: int, method: str, cache: Path, directions: str) -> Path:
    path = cache / f"{profile}-u{unit}-{method}-s{seed}{'' if directions == 'both' else '-' + directions}.mcap"
    if not path.exists():
        subprocess.run(["mavcal", "collect", "--device", f"sim://{profile}?seed={seed}&unit={unit}", "-o", str(path),
                        "--quiet", *COLLECT[method], "--directions", directions], check=True)
    return path


def differences(mavcal: str, recordings: list[Path], out: Path) -> np.ndarray:
    """|difference| / combined standard error at the orders both fits select."""
    models = []
    for recording in recordings:
        model = out / (recording.stem + ".json")
        subprocess.run([mavcal, "fit", str(recording), "-o", str(model), "--quiet"], check=True,
                       stderr=subprocess.DEVNULL)  # the fits' warnings (one direction only, ...) are known
        models.append(model)
    comparison = out / "compare.json"
    subprocess.run([mavcal, "fit", "--compare", *map(str, models), "-o", str(comparison), "--quiet"], check=True)
    doc = json.loads(comparison.read_text())
    kept = [{e["order"] for e in json.loads(m.read_text())["quality"]["orders"] if e["kept"]} for m in models]
    both = kept[0] & kept[1]
    return np.array([row["difference_sigma"] for row in doc["orders"]
                     if row["order"] in both and row["difference_sigma"] is not None], dtype=float)


def stats(z: np.ndarray) -> str:
    if not z.size:
        return " | | "
    return f"{np.median(z):.2f} | {np.mean(z**2) / 2:.2f} | {np.mean(z > 3):.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--units", type=int, default=2, help="units 0..N-1 of each profile")
    ap.add_argument("--directions", choices=["both", "fwd"], default="both")
    ap.add_argument("--cache", type=Path, default=Path("bench-cache/compare_repeat"))
    ap.add_argument("--baseline-mavcal", help="another mavcal executable, run on the same recordings")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    versions = {"mavcal": "mavcal"} | ({"baseline": args.baseline_mavcal} if args.baseline_mavcal else {})
    header = "| profile | method | orders in both |" + "".join(
        f" {name}: median | {name}: mean square / 2 | {name}: share above 3 |" for name in versions)
    print(header)
    print("|---|---|---:|" + "---:|---:|---:|" * len(versions))
    pooled: dict[str, list[np.ndarray]] = {name: [] for name in versions}
    for profile in args.profiles.split(","):
        for method in COLLECT:
            found = {name: [] for name in versions}
            for unit in range(args.units):
                recordings = [collect(profile, unit, seed, method, args.cache, args.directions) for seed in SEEDS]
                for name, exe in versions.items():
                    work = args.cache / name / f"{profile}-u{unit}-{method}-{args.directions}"
                    work.mkdir(parents=True, exist_ok=True)
                    found[name].append(differences(exe, recordings, work))
            row = f"| {profile} | {method} | {sum(z.size for z in found['mavcal'])} |"
            for name in versions:
                z = np.concatenate(found[name])
                pooled[name].append(z)
                row += f" {stats(z)} |"
            print(row, flush=True)
    total = sum(z.size for z in pooled["mavcal"])
    print(f"| all | | {total} |" + "".join(f" {stats(np.concatenate(pooled[name]))} |" for name in versions))
    print()
    print(f"Units 0-{args.units - 1}, seeds {SEEDS[0]} and {SEEDS[1]} (the noise differs, the motor does not), "
          f"directions: {args.directions}. "
          f"Right standard errors: median {RAYLEIGH['median']}, mean square / 2 {RAYLEIGH['mean_square_half']}, "
          f"share above 3 {RAYLEIGH['above_3']}.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
