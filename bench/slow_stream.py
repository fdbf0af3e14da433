"""``mavcal calibrate`` over a link that carries few samples a second: the model's error.

A serial or CAN link carries fewer samples than the control loop runs (115200 baud: about 127
samples/s; CAN at 125 kbit/s: 88), so a protocol v2 device sends each sample as the mean of its
control cycles (a boxcar) and ``calibrate`` sweeps no faster than the link resolves (4 samples a
period of the highest order in each revolution). This bench asks the in-process simulator for
that stream (``--sample-rate``: the same boxcar, lock-stepped, so every row is repeatable) for
each shipped profile and unit, and prints the model error against the simulator's truth (RMS of
model - truth over RMS of truth, means removed), the model's prediction of it, and with
``--baseline-mavcal PATH`` an earlier ``mavcal fit`` of the same recording side by side.
``bench/realtime_calibrate.py`` runs the same over a CAN bus in real time.

    python bench/slow_stream.py [--profiles arm5208,cm12n14p,drone1306,gbm2804] [--units 3] [--rates 88,127]
                                [--baseline-mavcal PATH]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from mavcal.profiles import shipped_profiles

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_sim import baseline_cells, model_errors  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    # joint24n22p's order 792 needs 3168 samples a revolution: calibrate refuses it at these rates
    ap.add_argument("--profiles", default=",".join(p for p in shipped_profiles() if p != "joint24n22p"))
    ap.add_argument("--units", type=int, default=3)
    ap.add_argument("--rates", default="88,127", help="samples per second the link carries")
    ap.add_argument("--baseline-mavcal", help="an earlier mavcal executable: fits each recording too")
    args = ap.parse_args()
    baseline = " | baseline fit: error | baseline predicted | new / baseline" if args.baseline_mavcal else ""
    print("| profile | samples/s | unit | sweep speed [rad/s] | model error vs truth | predicted | "
          f"predicted / measured{baseline} |")
    print("|---|---:|---:|---:|---:|---:|---:|" + ("---:|---:|---:|" if baseline else ""))
    with tempfile.TemporaryDirectory() as tmp:
        for profile in args.profiles.split(","):
            for rate in args.rates.split(","):
                for unit in range(args.units):
                    out = Path(tmp) / f"{profile}-{rate}-{unit}"
                    result = subprocess.run(["mavcal", "calibrate", "--device", f"sim://{profile}?unit={unit}",
                                             "--sample-rate", rate, "--no-verify", "--quiet", "-o", str(out)],
                                            capture_output=True, text=True)
                    if result.returncode != 0:
                        print(f"| {profile} | {rate} | {unit} | FAILED: {result.stderr.strip()[-120:]} |", flush=True)
                        continue
                    speed = json.loads((out / "summary.json").read_text())["collect"]["sweep_speed_rad_s"]
                    error, predicted = model_errors(out / "model.json", profile, unit)
                    row = (f"| {profile} | {rate} | {unit} | {speed:.2f} | {100 * error:.2f} % | "
                           f"{100 * predicted:.2f} % | {predicted / error:.2f}")
                    if args.baseline_mavcal:
                        row += baseline_cells(args.baseline_mavcal, out, profile, unit, error)
                    print(row + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
