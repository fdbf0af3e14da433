"""Collection cost and raw accuracy per shipped profile and method.

For each profile: the default hold, the default sweep (speed from the profile), faster
sweeps, and the adaptive sweep (``--until-converged``). Reports device (simulated)
seconds, wall seconds, points or samples, and the accuracy of the *raw* forward/backward
average against the simulator's truth: RMS(average - truth) / RMS(truth) over the points
(holds) or 8x-max-order angle bins (sweeps), means removed. The truth is the unit's
holding effort in the encoder frame: cogging, plus gravity for arm5208. "friction" is
half the forward-backward difference over the unit's Coulomb friction.

    python bench/collect.py [--profiles gbm2804,drone1306] [--quick]

``--quick`` skips the slow default holds. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mavcal.collect import HoldSettings, SweepSettings, collect  # noqa: E402
from mavcal.device import open_device  # noqa: E402
from mavcal.profiles import load_profile, shipped_profiles  # noqa: E402
from mavcal.recording import read_recording  # noqa: E402

SEED = 1


def cases(profile, gains, quick: bool):
    """(label, settings) for one profile."""
    default_sweep = SweepSettings.for_profile(profile, gains=gains)
    out = []
    if not quick:
        out.append(("hold (default)", HoldSettings.for_profile(profile)))
    out.append(("hold N=256", HoldSettings.for_profile(profile, points=256)))
    out.append((f"sweep {default_sweep.speed_rad_s:g} rad/s (default)", default_sweep))
    for speed in (0.5, 1.0):
        out.append((f"sweep {speed:g} rad/s", SweepSettings.for_profile(profile, gains=gains, speed_rad_s=speed)))
    out.append((f"sweep {default_sweep.speed_rad_s:g} rad/s until-converged",
                SweepSettings.for_profile(profile, gains=gains, until_converged=True)))
    out.append(("sweep 0.5 rad/s until-converged",
                SweepSettings.for_profile(profile, gains=gains, speed_rad_s=0.5, until_converged=True)))
    return out


def measure(name: str, label: str, settings, workdir: Path) -> dict:
    profile = load_profile(name)
    path = workdir / f"{name}-{abs(hash(label))}.mcap"
    with open_device(f"sim://{name}?seed={SEED}") as device:
        started = time.perf_counter()
        summary = collect(device, profile, settings, path)
        wall = time.perf_counter() - started
        truth = device.motor.truth
    rec = read_recording(path)
    pairs = rec.forward_backward()
    true = truth.holding_effort_in_encoder_frame(pairs["angle_rad"].to_numpy())
    error = pairs["effort_mean"] - pairs["effort_mean"].mean() - (true - true.mean())
    coulomb_a = truth.coulomb_nm / truth.kt_nm_per_a
    count = f"{len(rec.holds)} points" if rec.method == "hold" else f"{len(rec.sweep_samples())} samples"
    if rec.method == "hold" and summary.bad_points:
        count += f" ({len(summary.bad_points)} bad)"
    return {
        "profile": name,
        "method": label,
        "device_s": summary.device_time_s,
        "wall_s": wall,
        "count": count,
        "error": float(np.std(error) / np.std(true)),
        "friction": float(pairs["friction"].mean() / coulomb_a),
        "converged": summary.converged,
        "bytes": path.stat().st_size,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", default=",".join(shipped_profiles()))
    parser.add_argument("--quick", action="store_true", help="skip the default (slow) holds")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.profiles.split(","):
            profile = load_profile(name)
            with open_device(f"sim://{name}?seed={SEED}") as device:
                gains = device.gains()
            for label, settings in cases(profile, gains, args.quick):
                rows.append(measure(name, label, settings, Path(tmp)))
                print(f"  {name} {label}: done", file=sys.stderr, flush=True)
    print(f"Seed {SEED}, unit 0 of each profile. Error: raw forward/backward average vs the unit's true holding "
          "effort (RMS error / RMS truth). Friction: (fwd - bwd)/2 over the unit's Coulomb friction.\n")
    print("| profile | method | device s | wall s | collected | RMS error / RMS truth | friction / Coulomb "
          "| converged | file MB | device s vs default sweep |")
    print("|---|---|---:|---:|---|---:|---:|---|---:|---:|")
    for row in rows:
        reference = next(r for r in rows if r["profile"] == row["profile"] and r["method"].endswith("(default)")
                         and r["method"].startswith("sweep"))
        converged = "" if row["converged"] is None else ("yes" if row["converged"] else "no")
        print(f"| {row['profile']} | {row['method']} | {row['device_s']:.1f} | {row['wall_s']:.1f} | {row['count']} "
              f"| {100 * row['error']:.1f}% | {row['friction']:.2f} | {converged} | {row['bytes'] / 1e6:.1f} "
              f"| {row['device_s'] / reference['device_s']:.2f}x |")


if __name__ == "__main__":
    main()
