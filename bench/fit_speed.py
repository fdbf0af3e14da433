"""Wall time of ``mavcal fit`` as a user runs it (whole process, cold start included): a 4096-point
ODrive map and a 1e6-sample sweep recording, optionally side by side with an earlier mavcal.

    python bench/fit_speed.py [--runs 3] [--baseline-mavcal PATH] [--cache DIR]

The sweep recording is made once with ``mavcal collect`` (the baseline's, if given) on the simulator
(joint24n22p, two revolutions each way at 0.2 rad/s: about 1.15e6 samples; a converging sweep may stop
after one, 0.65e6). Prints min / median / max over the runs and, with a baseline, the ratio of medians
(this / baseline) measured in the same run, alternating.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def timed(cmd: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline-mavcal")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "mavcal-fit-speed")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    sweep = args.cache / "joint24n22p-sweep-0.2-2rev.mcap"
    if not sweep.exists():  # by the baseline when given: newer mavcal reads older recordings, not the reverse
        subprocess.run([args.baseline_mavcal or "mavcal", "collect", "--device", "sim://joint24n22p?seed=1", "--method", "sweep", "--speed", "0.2",
                        "--revolutions", "2", "-o", str(sweep), "--quiet"], check=True)
    from mavcal.recording import read_recording

    samples = len(read_recording(sweep).samples)
    cases = [
        ("cm.npy, 4096-point map", ["fit", str(REPO / "fixtures/real/siteks-odrive/cm.npy"), "--cpr", "32768",
                                    "--slots", "12", "--poles", "14"]),
        (f"sweep recording, {samples} samples", ["fit", str(sweep)]),
    ]
    print("| input | mavcal wall s (min / median / max) | " + ("baseline wall s | this / baseline |" if args.baseline_mavcal else ""))
    print("|---|---|" + ("---|---|" if args.baseline_mavcal else ""))
    for name, argv in cases:
        ours, theirs = [], []
        for i in range(args.runs):
            out = args.cache / f"m{i}.json"
            ours.append(timed(["mavcal", *argv, "-o", str(out), "--quiet"]))
            if args.baseline_mavcal:
                theirs.append(timed([args.baseline_mavcal, *argv, "-o", str(out), "--quiet"]))
        row = f"| {name} | {min(ours):.2f} / {statistics.median(ours):.2f} / {max(ours):.2f} |"
        if theirs:
            row += f" {min(theirs):.2f} / {statistics.median(theirs):.2f} / {max(theirs):.2f} | " \
                   f"{statistics.median(ours) / statistics.median(theirs):.2f} |"
        print(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
