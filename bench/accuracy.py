"""Where calibrate's model error comes from: the error against the simulator's truth with one
cause at a time switched off in the simulated driver, and the orders that carry the error.

For every shipped profile and unit, ``calibrate``'s collection (one sweep pass each way at its
calibration speed) is fitted as ``calibrate`` fits it, on the same unit and seed, with the
simulator as shipped and with: no encoder noise; no current-side noise (sensor noise, PWM
dither and ripple); no dead-time ripple; none of these. The rows say how much of the error
each cause carries (the difference in quadrature to "as shipped") and the three orders with
the largest error as shipped (the share of the error's mean square each carries, and the
error there over the truth's amplitude at that order: -1.00 is an order the model lacks).

    python bench/accuracy.py [--profiles a,b] [--units 3]

Switching physics off reaches into the simulator's parameter vector: a diagnostic only the
benchmark does; calibration code never sees the simulator's internals.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from mavcal.analysis.fit import analyze
from mavcal.calibrate import CalibrateSettings, collect_settings
from mavcal.collect import collect
from mavcal.collect.settings import known_gains
from mavcal.device import open_device
from mavcal.profiles import load_profile, shipped_profiles
from mavcal.sim import kernel

GRID = 2 * math.pi * np.arange(8192) / 8192
CAUSES = {  # kernel parameters set to zero
    "encoder noise": (kernel.P_ENC_NOISE,),
    "current noise": (kernel.P_CURRENT_NOISE, kernel.P_PWM_DITHER_A, kernel.P_PWM_RIPPLE_A),
    "dead time": (kernel.P_DEADTIME_A,),
}
VARIANTS = {"as shipped": (), "no encoder noise": ("encoder noise",), "no current noise": ("current noise",),
            "no dead time": ("dead time",), "none of these": tuple(CAUSES)}


def fit_one(name: str, unit: int, off: tuple[str, ...]):
    """calibrate's one-pass collection and fit; (model error [%], error spectrum, truth spectrum, RMS truth)."""
    profile = load_profile(name)
    with open_device(f"sim://{name}?unit={unit}&seed={100 + unit}") as device:
        for cause in off:
            for index in CAUSES[cause]:
                device.motor._params[index] = 0.0
        settings, _ = collect_settings(profile, CalibrateSettings(until_converged=False,
                                                                  collect_overrides={"revolutions": 1}),
                                       known_gains(device))
        with tempfile.TemporaryDirectory() as workdir:
            recording = collect(device, profile, settings, Path(workdir) / "r.mcap").recording
            waveform = recording.waveform()
        truth = device.motor.truth.holding_effort_in_encoder_frame(GRID)
    model = analyze([waveform], profile=profile).model.evaluate(GRID)
    truth = truth - truth.mean()
    error = model - model.mean() - truth
    rms = float(np.std(truth))
    return 100 * float(np.std(error)) / rms, np.fft.rfft(error) / GRID.size * 2, np.fft.rfft(truth) / GRID.size * 2, rms


def top_orders(error_spectrum: np.ndarray, truth_spectrum: np.ndarray, count: int = 3) -> str:
    power = np.abs(error_spectrum) ** 2
    share = power / power[1:].sum()
    parts = []
    present = np.abs(truth_spectrum) > 1e-3 * np.abs(truth_spectrum).max()  # else: (almost) absent from truth
    for k in np.argsort(power)[::-1][:count]:
        relative = error_spectrum[k] / truth_spectrum[k] if present[k] else None
        there = "not in truth" if relative is None else f"{relative.real:+.2f}{relative.imag:+.2f}j of truth"
        parts.append(f"{k} ({100 * share[k]:.0f} %, {there})")
    return "; ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", default=",".join(shipped_profiles()))
    parser.add_argument("--units", type=int, default=3)
    args = parser.parse_args()
    started = time.monotonic()
    print("| profile | unit | " + " | ".join(VARIANTS) + " | largest errors as shipped: order (share of error^2, error there) |")
    print("|---|---:|" + "---:|" * len(VARIANTS) + "---|")
    for name in args.profiles.split(","):
        for unit in range(args.units):
            results = {v: fit_one(name, unit, off) for v, off in VARIANTS.items()}
            cells = [f"{results[v][0]:.2f} %" for v in VARIANTS]
            shipped = results["as shipped"]
            print(f"| {name} | {unit} | " + " | ".join(cells) + f" | {top_orders(shipped[1], shipped[2])} |", flush=True)
    print(f"\nmodel error vs truth (RMS of model - truth over RMS truth, means removed), one sweep pass each way at "
          f"calibrate's speed, seed 100 + unit; wall time {time.monotonic() - started:.0f} s")


if __name__ == "__main__":
    main()
