"""Benchmark: a map measured twice, fitted alone and together, against a known truth.

ODrive-like maps whose noise is the measured one: the truth is the mean of ``cm.npy`` and
``cm1.npy`` (fixtures/real/siteks-odrive) with their noise taken out band by band (a Wiener
weight per 17 orders, the noise power per order from their difference), and each synthetic run
adds noise with the pair's measured difference spectrum (one run's share of it, smoothed over 17
orders, random phases): noise that neighbouring points share and that rises toward low orders,
as the measured pair's does. For each seed, two independent runs: the model of the first alone
and of both together, each as RMS(model - truth) / RMS(truth) and its predicted remaining ripple
over the error it shows.

Run: python bench/fit_repeat.py [--seeds N]   (PYTHONPATH=<other checkout> runs another version)
"""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

import numpy as np

from mavcal.analysis import analyze
from mavcal.waveform import Waveform

REAL = Path(__file__).resolve().parent.parent / "fixtures" / "real" / "siteks-odrive"
POINTS = 4096
SMOOTH = 17  # orders


def measured_truth_and_noise() -> tuple[np.ndarray, np.ndarray]:
    """The truth [A] at the map's angles, and one run's noise power per order (rfft of the map / POINTS)."""
    a, b = (np.fft.rfft(np.load(REAL / name).astype(float)) / POINTS for name in ("cm.npy", "cm1.npy"))
    box = np.ones(SMOOTH) / SMOOTH
    noise = np.convolve(np.abs(a - b) ** 2 / 2.0, box, mode="same")  # one run's: |a - b|^2 = 2 x that
    noise[0] = 0.0
    mean = (a + b) / 2.0
    signal = np.maximum(np.convolve(np.abs(mean) ** 2, box, mode="same") - noise / 2.0, 0.0)
    truth = np.fft.irfft(mean * signal / (signal + noise / 2.0 + 1e-30) * POINTS, POINTS)
    return truth, noise


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    args = parser.parse_args()
    truth, noise = measured_truth_and_noise()
    angle = np.arange(POINTS) * 2 * np.pi / POINTS
    true = truth - truth.mean()
    scale = float(np.sqrt(np.mean(true**2)))
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                         cwd=Path(analyze.__code__.co_filename).parent).stdout.strip()
    print(f"mavcal at {rev}; truth RMS {scale:.4g} A, one run's noise RMS {np.sqrt(2 * noise.sum()):.4g} A\n")
    print("| seed | one map: error | predicted / shown | two runs: error | predicted / shown | "
          "two runs: how the noise was found |")
    print("|---|---|---|---|---|---|")
    rows = []
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        runs = []
        for run in range(2):
            phase = rng.standard_normal(noise.size) + 1j * rng.standard_normal(noise.size)
            effort = truth + np.fft.irfft(phase * np.sqrt(noise / 2.0) * POINTS, POINTS)
            runs.append(Waveform(angle, np.ones(POINTS, np.int8), effort, "A", "map", f"seed{seed}run{run}"))
        row = []
        for inputs in (runs[:1], runs):
            model = analyze(inputs, slots=12, poles=14).model
            fitted = model.evaluate(angle)
            error = float(np.sqrt(np.mean((fitted - fitted.mean() - true) ** 2))) / scale
            row += [error, model.quality["remaining_ripple_rms_predicted"] / scale / error]
        method = model.quality["broadband"]["method"]
        how = "their difference" if "two measurements" in method else "cells (no repeat used)"
        rows.append(row)
        print(f"| {seed} | {row[0]:.4f} | {row[1]:.2f} | {row[2]:.4f} | {row[3]:.2f} | {how} |")
    r = np.array(rows)
    print(f"| mean | {r[:, 0].mean():.4f} | {r[:, 1].min():.2f}-{r[:, 1].max():.2f} | {r[:, 2].mean():.4f} | "
          f"{r[:, 3].min():.2f}-{r[:, 3].max():.2f} | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
