"""``mavcal calibrate`` wall time on the simulator: this checkout against another one, side by side.

Each run is a fresh process (``python -m mavcal.cli calibrate --device sim://PROFILE -o DIR
--quiet``, imports included), alternating between the two checkouts so that both see the
same machine load; prints a Markdown table of the median process wall time, the in-process
``wall time`` the summary reports, the device time, and the ratio.

    python bench/wall_time.py --baseline /path/to/other/checkout [--profile gbm2804] [--runs 3]

The baseline is any mavcal source tree (e.g. ``git archive 4d07ead | tar -x -C DIR``); it is
run with this interpreter and its installed dependencies.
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

HERE = Path(__file__).resolve().parent.parent


def run_once(tree: Path, profile: str, outdir: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "mavcal.cli", "calibrate", "--device", f"sim://{profile}",
                             "-o", str(outdir), "--quiet"], env=env, capture_output=True, text=True, cwd=tree)
    elapsed = time.perf_counter() - started
    if result.returncode != 0:
        raise SystemExit(f"{tree}: calibrate failed ({result.returncode}): {result.stderr or result.stdout}")
    summary = json.loads((outdir / "summary.json").read_text())
    collect_s = summary["collect"]["device_time_s"]
    verify_s = (summary.get("verify") or {}).get("device_time_s") or 0.0
    return {"process_s": elapsed, "summary_s": summary["wall_s"], "device_s": collect_s + verify_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, required=True, help="the other mavcal source tree")
    parser.add_argument("--label", default="baseline", help="its name in the table")
    parser.add_argument("--profile", default="gbm2804")
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    trees = {args.label: args.baseline.resolve(), "this checkout": HERE}
    runs = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            for name, tree in trees.items():
                runs[name].append(run_once(tree, args.profile, Path(tmp) / f"{i}-{len(runs[name])}-{name[:4]}"))
                print(f"  {name} run {i + 1}: {runs[name][-1]['process_s']:.2f} s", file=sys.stderr, flush=True)
    print(f"`mavcal calibrate --device sim://{args.profile}`, {args.runs} alternating runs each, medians; "
          f"load average at the end {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| checkout | process wall s | summary wall s | device s (collect + verify) | wall vs baseline |")
    print("|---|---:|---:|---:|---:|")
    base = statistics.median(r["process_s"] for r in runs[args.label])
    for name in trees:
        med = {k: statistics.median(r[k] for r in runs[name]) for k in ("process_s", "summary_s", "device_s")}
        print(f"| {name} | {med['process_s']:.2f} | {med['summary_s']:.2f} | {med['device_s']:.1f} | "
              f"{med['process_s'] / base:.2f}x |")


if __name__ == "__main__":
    main()
