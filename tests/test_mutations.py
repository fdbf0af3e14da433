"""Tests that kill mutations the rest of the suite let survive (bench/mutations.py re-runs them).

Each test pins one boundary or sign with a case whose right answer is known exactly, so the
named mutation of the code makes it fail: COBS at a full 254-byte block, friction bin
centres, the friction curve's noise estimate, the verify noise floor, the sweep's viscous
drag sign and the Gauss-Newton step of the direction offset.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from mavcal.analysis.friction import direction_offset, friction_curve
from mavcal.analysis.points import Points
from mavcal.analysis.sweep import MotorConstants, correct_sweep
from mavcal.angles import AngleFrame
from mavcal.protocol.framing import FrameReader, cobs_decode, cobs_encode, encode_frame
from mavcal.verify_metrics import hold_ripple
from mavcal.waveform import Waveform

TWO_PI = 2 * math.pi


def _points(angle, direction, effort) -> Points:
    n = len(angle)
    return Points(np.asarray(angle, float), np.asarray(direction, np.int8), np.asarray(effort, float), "A",
                  AngleFrame(cpr=16384), np.full(n, np.nan), np.full(n, np.nan))


# --- COBS: a full 254-byte block followed by a zero (mutation: >= 254 -> > 254) -------------
@pytest.mark.parametrize("tail", [b"\x00", b"\x00\x07", b"\x00\x00", b"\x00" + b"\x09" * 254 + b"\x00"])
def test_cobs_keeps_the_zero_after_a_full_254_byte_run(tail):
    data = bytes(range(1, 255)) + tail  # 254 non-zero bytes, then a zero
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data
    assert encoded[0] == 255 and encoded[255] == 1  # a full block, then the block the zero ends


def test_a_frame_with_a_254_byte_run_arrives_whole():
    payload = b"\x11" * 254 + b"\x00" + b"\x22"
    reader = FrameReader()
    assert reader.feed(encode_frame(payload)) == [payload]
    assert reader.stats.bad_crc == 0 and reader.stats.malformed == 0


# --- friction curve: bin centres and noise_sigma ---------------------------------------------
def test_friction_curve_bin_centres_sit_in_the_middle_of_their_bins():
    """Friction varying as cos(8 angle): a half-bin shift of the centres is a 0.39 rad phase error."""
    n = 64 * 64
    angle = (np.arange(n) + 0.5) * TWO_PI / n
    friction = 0.01 * np.cos(8 * angle)
    residual = np.concatenate([friction, -friction])
    points = _points(np.concatenate([angle, angle]), np.repeat([1, -1], n), residual)
    curve = friction_curve(points, residual)
    assert curve.angle_rad.size == 64
    assert curve.angle_rad[0] == pytest.approx(0.5 * TWO_PI / 64)
    # bin averaging of cos(8x) over 1/64 turn attenuates by sinc: 2.5 %; a half-bin shift errs by 38 %
    assert np.max(np.abs(curve.friction - 0.01 * np.cos(8 * curve.angle_rad))) < 0.03 * 0.01


def test_friction_curve_noise_sigma_is_the_per_point_noise():
    rng = np.random.default_rng(7)
    sigma, n = 0.004, 64 * 200
    angle = rng.uniform(0, TWO_PI, 2 * n)
    direction = np.repeat([1, -1], n)
    residual = 0.002 * direction + rng.normal(0, sigma, 2 * n)  # constant friction, white noise
    curve = friction_curve(_points(angle, direction, residual), residual)
    assert curve.noise_sigma == pytest.approx(sigma, rel=0.2)


# --- verify: the noise floor of the direction average ----------------------------------------
def test_verify_noise_floor_is_the_spread_of_one_direction_average():
    rng = np.random.default_rng(3)
    sigma, n = 0.01, 20000
    angle = np.linspace(0, TWO_PI, n, endpoint=False)
    fwd = 0.05 + rng.normal(0, sigma, n)  # no cogging: the average is friction-free noise
    bwd = -0.05 + rng.normal(0, sigma, n)
    pairs = pd.DataFrame({"angle_rad": angle, "effort_fwd": fwd, "effort_bwd": bwd, "effort_mean": (fwd + bwd) / 2,
                          "friction": (fwd - bwd) / 2})
    ripple = hold_ripple(pairs)
    assert ripple.noise_floor == pytest.approx(sigma / math.sqrt(2), rel=0.05)
    assert ripple.noise_floor == pytest.approx(ripple.rms, rel=0.05)  # with no cogging, the RMS is the floor


# --- sweep: viscous drag is subtracted with the velocity's sign -------------------------------
def test_sweep_correction_removes_viscous_drag_in_both_directions():
    b, speed, rate = 2e-3, 3.0, 1000.0  # Nm per rad/s, rad/s, Hz
    t = np.arange(int(2 * TWO_PI / speed * rate)) / rate
    cog = lambda a: 0.01 * np.cos(14 * a)  # noqa: E731
    angles = np.concatenate([speed * t, speed * t[::-1]])
    velocity = np.concatenate([np.full(t.size, speed), np.full(t.size, -speed)])
    effort = cog(angles) + b * velocity
    wave = Waveform(angles, np.sign(velocity), effort, "Nm", "sweep", "synthetic",
                    time_s=np.concatenate([t, t + t[-1] + 1.0]), velocity_rad_s=velocity)
    out = correct_sweep(wave, MotorConstants(kt_nm_per_a=0.1, inertia_kg_m2=None, viscous_nm_s_per_rad=b), 64)
    assert out.viscous_per_rad_s == pytest.approx(b)
    for d in (1, -1):
        mask = out.direction == d
        assert abs(np.mean(out.effort[mask])) < 0.05 * b * speed  # the drag b*speed is gone from each side


# --- direction offset: the Gauss-Newton refinement --------------------------------------------
def test_direction_offset_refines_to_the_true_shift():
    orders = np.array([14, 84])
    spacing = 2 * (math.pi / 84) / 2000  # the coarse search grid's step
    delta = 0.37 * spacing + 5 * spacing  # between two grid points
    angle = (np.arange(4096) + 0.5) * TWO_PI / 4096
    backward = lambda a: 0.02 * np.cos(84 * a + 0.3) + 0.01 * np.cos(14 * a + 1.1)  # noqa: E731
    rng = np.random.default_rng(5)
    fwd = backward(angle + delta) + rng.normal(0, 1e-7, angle.size)
    bwd = backward(angle) + rng.normal(0, 1e-7, angle.size)
    points = _points(np.concatenate([angle, angle]), np.repeat([1, -1], angle.size), np.concatenate([fwd, bwd]))
    offset = direction_offset(points, orders)
    assert offset is not None and offset.significant
    assert abs(offset.offset_rad - delta) < 0.05 * spacing  # the grid alone is off by up to half a step
