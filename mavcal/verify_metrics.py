"""Ripple figures for verification: what remains of cogging with the table on vs off.

Pure functions on measured data, so the benchmark, ``verify`` and the report compute them
one way. Efforts are in the device's effort unit; angles in mechanical rad.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class Ripple:
    """Effort ripple over a set of angles (hold points or sweep bins), mean removed."""

    angle_rad: np.ndarray
    effort: np.ndarray  # average (hold: of both directions) minus its mean, per point or bin
    rms: float
    p2p: float
    noise_floor: float  # RMS the direction average would show with no cogging at all

    def summary(self) -> dict:
        return {"rms": self.rms, "p2p": self.p2p, "noise_floor": self.noise_floor, "points": int(self.angle_rad.size)}


def hold_ripple(pairs: pd.DataFrame) -> Ripple:
    """Ripple of the direction-averaged holding effort (friction cancels), from the pairs of
    :meth:`mavcal.recording.Recording.forward_backward`.

    The noise floor comes from the data: forward minus backward is friction (constant) plus
    the two measurements' errors, so its spread about its mean, halved, is the standard
    deviation of one direction average (errors independent, equal in both directions).
    """
    if len(pairs) < 2:
        raise ValueError("need at least two points held in both directions")
    average = pairs["effort_mean"].to_numpy()
    difference = (pairs["effort_fwd"] - pairs["effort_bwd"]).to_numpy()
    centred = average - average.mean()
    floor = float(np.std(difference, ddof=1) / 2.0)
    return Ripple(pairs["angle_rad"].to_numpy(), centred, float(np.sqrt(np.mean(centred**2))),
                      float(np.ptp(centred)), floor)


def sweep_ripple(samples: np.ndarray, bins: int) -> Ripple:
    """Ripple of a one-direction constant-velocity run's feedback effort, averaged into
    ``bins`` angle bins over a revolution (friction is constant at constant speed: it goes
    with the mean). ``samples``: ``SAMPLE_DTYPE`` records with ``angle_rad`` and ``effort``.

    The noise floor is what the binned average would show with no ripple at all: the
    average's Fourier power per order is noise at most orders (ripple sits at a few), so its
    median (over ln 2, the median of an exponential distribution) times the number of
    orders, halved, is the noise variance of the binned curve. Bins no sample fell into are
    left out.
    """
    angle = np.mod(samples["angle_rad"], 2 * np.pi)
    index = np.minimum((angle / (2 * np.pi) * bins).astype(np.int64), bins - 1)
    counts = np.bincount(index, minlength=bins)
    full = counts > 0
    if full.sum() < 2:
        raise ValueError("need samples in at least two angle bins")
    average = np.bincount(index, samples["effort"], minlength=bins)[full] / counts[full]
    centred = average - average.mean()
    filled = np.zeros(bins)
    filled[full] = centred
    power = np.abs(np.fft.rfft(filled) * 2 / bins)[1:] ** 2
    floor = float(np.sqrt(power.size * np.median(power) / np.log(2) / 2))
    angles = np.bincount(index, angle, minlength=bins)[full] / counts[full]
    return Ripple(angles, centred, float(np.sqrt(np.mean(centred**2))), float(np.ptp(centred)), floor)


@dataclass(frozen=True)
class TrackingRipple:
    """A slow constant-velocity run: how smooth the motion is."""

    velocity_ripple_rms: float  # rad/s, std of measured velocity about the commanded one
    tracking_error_rms: float  # rad, RMS of setpoint minus measured angle, mean (lag) removed
    tracking_error_p2p: float  # rad
    effort_ripple_rms: float  # effort unit, std of the feedback effort (friction is constant)

    def summary(self) -> dict:
        return asdict(self)


def tracking_ripple(samples: np.ndarray) -> TrackingRipple:
    """Figures of one constant-velocity run (``SAMPLE_DTYPE`` records at constant speed)."""
    error = samples["setpoint_rad"] - samples["angle_rad"]
    error = error - error.mean()
    velocity = samples["velocity_rad_s"]
    return TrackingRipple(
        velocity_ripple_rms=float(np.std(velocity)),
        tracking_error_rms=float(np.sqrt(np.mean(error**2))),
        tracking_error_p2p=float(np.ptp(error)),
        effort_ripple_rms=float(np.std(samples["effort"])),
    )


def reduction_percent(before: float, after: float) -> float:
    """100 * (1 - after/before): the share of ripple the table removed."""
    return float(100.0 * (1.0 - after / before)) if before > 0 else float("nan")
