"""``mavcal calibrate`` against the simulator in real time over a CAN bus: the model's error.

Each target runs ``mavcal sim serve --can slcan --pace 1`` (gbm2804, the bus modelled at its
bitrate; ``--odrive``: ODrive's CAN Simple) and ``mavcal calibrate --no-verify`` against it:

* ``odrive-1M``, ``odrive-125k``: ODrive at 1 Mbit/s and 125 kbit/s, calibrate's defaults. CAN Simple
  has no sample stream: the host polls (RTR) the encoder estimates and Iq and timestamps each sample
  itself, so the samples are not evenly spaced.
* ``odrive-1M-200``: the same with ``--sample-rate 200``, the poll rate the ODrive backend used on
  any bus before.
* ``can-125k``: mavcal's own CAN protocol at 125 kbit/s (each sample the mean of its control cycles;
  calibrate lowers the sweep speed to what the link resolves).

It prints the samples per second the sweep got, the traverses and device time, the model error
against the simulator's truth (RMS of model - truth over RMS of truth, means removed) and the
model's own prediction of it. ``--baseline-mavcal PATH`` fits each recording with that (earlier)
``mavcal`` too, side by side.

    python bench/realtime_calibrate.py [--units 3] [--targets odrive-1M,odrive-1M-200,odrive-125k,can-125k]
                                       [--baseline-mavcal PATH]
"""

from __future__ import annotations

import argparse
import json
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mavcal.importers import read_recording_waveform

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_sim import baseline_cells, model_errors  # noqa: E402

PROFILE = "gbm2804"
TARGETS = {  # name: (serve options, calibrate options)
    "odrive-1M": (("--odrive", "--bitrate", "1000000"), ()),
    "odrive-1M-200": (("--odrive", "--bitrate", "1000000"), ("--sample-rate", "200")),
    "odrive-125k": (("--odrive", "--bitrate", "125000"), ()),
    "can-125k": (("--bitrate", "125000"), ()),
}


def serve(options: tuple[str, ...], unit: int) -> tuple[subprocess.Popen, str]:
    process = subprocess.Popen([sys.executable, "-m", "mavcal.cli", "sim", "serve", "--profile", PROFILE, "--unit",
                                str(unit), "--can", "slcan", "--pace", "1", *options],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    if not select.select([process.stdout], [], [], 60.0)[0]:
        process.terminate()
        raise RuntimeError("mavcal sim serve printed no URL")
    return process, process.stdout.readline().strip()


def sample_rate(recording: Path) -> float:
    """Samples per second of the sweep's traverses at its slowest speed (gaps between traverses left out)."""
    wave = read_recording_waveform(recording)
    slow = wave.sweep_speed_rad_s <= wave.sweep_speed_rad_s.min() * 1.01
    dt = np.diff(wave.time_s)[slow[1:] & slow[:-1]]
    return float(np.sum(slow)) / float(np.sum(dt[dt < 0.1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--units", type=int, default=3)
    ap.add_argument("--targets", default=",".join(TARGETS))
    ap.add_argument("--baseline-mavcal", help="an earlier mavcal executable: fits each recording too")
    args = ap.parse_args()
    baseline = " | baseline fit: error | baseline predicted | new / baseline" if args.baseline_mavcal else ""
    print("| target | unit | samples/s | traverses | device time [s] | model error vs truth | predicted | "
          f"predicted / measured{baseline} | wall [s] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|" + ("---:|---:|---:|" if baseline else "") + "---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for target in args.targets.split(","):
            serve_options, options = TARGETS[target]
            for unit in range(args.units):
                out = Path(tmp) / f"{target}-{unit}"
                server, url = serve(serve_options, unit)
                started = time.perf_counter()
                try:
                    result = subprocess.run(["mavcal", "calibrate", "--device", url, "--profile", PROFILE,
                                             "--no-verify", "--quiet", "-o", str(out), *options],
                                            capture_output=True, text=True)
                finally:
                    server.terminate()
                    server.wait(timeout=10)
                wall = time.perf_counter() - started
                if result.returncode != 0:
                    print(f"| {target} | {unit} | FAILED: {result.stderr.strip()[-120:]} |")
                    continue
                collect = json.loads((out / "summary.json").read_text())["collect"]
                error, predicted = model_errors(out / "model.json", PROFILE, unit)
                row = (f"| {target} | {unit} | {sample_rate(out / 'recording.mcap'):.0f} | {collect['finished']} | "
                       f"{collect['device_time_s']:.1f} | {100 * error:.2f} % | {100 * predicted:.2f} % | "
                       f"{predicted / error:.2f}")
                if args.baseline_mavcal:
                    row += baseline_cells(args.baseline_mavcal, out, PROFILE, unit, error)
                print(row + f" | {wall:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
