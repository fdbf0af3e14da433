"""Benchmark: a map measured twice, fitted alone and together, against a known truth.

ODrive-like maps whose noise is the measured one: the truth is the mean of ``cm.npy`` and
``cm1.npy`` (fixtures/real/siteks-odrive) with their noise taken out band by band (a Wiener
weight per 17 orders, the noise power per order from their difference), and each synthetic run
adds noise with the pair's measured difference spectrum (one run's share of it, smoothed over 17
orders, random phases): noise that neighbouring points share and that rises toward low orders,
as the measured pair's does. For each seed, two independent runs: the model of the first alone
and of both together, each as RMS(model - truth) / RMS(truth) and its predicted remaining ripple
over the error it shows; and of both again with the second run re-indexed (its frame shifted by 1000.4
entries, a fraction of a revolution plus 3.2 counts of 32768, as an encoder index re-found after a reboot
moves it), which `fit` lines up before it combines them; and of three independent runs.

Run: python bench/fit_repeat.py [--seeds N]   (PYTHONPATH=<other checkout> runs another version)
"""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

import numpy as np

from mavcal.analysis import analyze
from mavcal.angles import AngleFrame
from mavcal.waveform import Waveform

REAL = Path(__file__).resolve().parent.parent / "fixtures" / "real" / "siteks-odrive"
POINTS = 4096
SMOOTH = 17  # orders
SHIFT = 1000.4  # entries of the map: the re-indexed run's frame
FRAME = AngleFrame(cpr=32768)  # the ODrive maps' encoder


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
          "two runs: how the noise was found | re-indexed: error | predicted / shown | three runs: error | "
          "predicted / shown |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    orders = np.arange(noise.size)
    rows = []
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        noises = [np.fft.irfft((rng.standard_normal(noise.size) + 1j * rng.standard_normal(noise.size))
                               * np.sqrt(noise / 2.0) * POINTS, POINTS) for _ in range(3)]
        runs = [Waveform(angle, np.ones(POINTS, np.int8), truth + n, "A", "map", f"seed{seed}run{i}", FRAME)
                for i, n in enumerate(noises)]
        # the same second run in a frame SHIFT entries on: its entry j holds the motor at entry j + SHIFT
        moved = np.fft.irfft(np.fft.rfft(truth) * np.exp(2j * np.pi * orders * SHIFT / POINTS), POINTS) + noises[1]
        reindexed = Waveform(angle, np.ones(POINTS, np.int8), moved, "A", "map", f"seed{seed}moved", FRAME)
        row = []
        for inputs in (runs[:1], runs[:2], [runs[0], reindexed], runs):
            model = analyze(inputs, slots=12, poles=14).model
            fitted = model.evaluate(angle)
            error = float(np.sqrt(np.mean((fitted - fitted.mean() - true) ** 2))) / scale
            row += [error, model.quality["remaining_ripple_rms_predicted"] / scale / error]
            if len(inputs) == 2 and inputs[1] is runs[1]:
                how = ("their difference" if "difference of the inputs" in model.quality["broadband"]["method"]
                       else "cells (no repeat used)")
        rows.append(row)
        print(f"| {seed} | {row[0]:.4f} | {row[1]:.2f} | {row[2]:.4f} | {row[3]:.2f} | {how} | {row[4]:.4f} | "
              f"{row[5]:.2f} | {row[6]:.4f} | {row[7]:.2f} |")
    r = np.array(rows)
    print(f"| mean | {r[:, 0].mean():.4f} | {r[:, 1].min():.2f}-{r[:, 1].max():.2f} | {r[:, 2].mean():.4f} | "
          f"{r[:, 3].min():.2f}-{r[:, 3].max():.2f} | | {r[:, 4].mean():.4f} | "
          f"{r[:, 5].min():.2f}-{r[:, 5].max():.2f} | {r[:, 6].mean():.4f} | {r[:, 7].min():.2f}-{r[:, 7].max():.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
