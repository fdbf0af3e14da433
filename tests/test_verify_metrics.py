"""The ripple figures of verification on synthetic data: the sweep noise floor is honest."""

from __future__ import annotations

import numpy as np
import pytest

from mavcal.device.values import SAMPLE_DTYPE
from mavcal.verify_metrics import sweep_ripple


def _run(effort_of_angle, noise, n=200_000, seed=3):
    rng = np.random.default_rng(seed)
    samples = np.zeros(n, SAMPLE_DTYPE)
    samples["angle_rad"] = np.linspace(0, 2 * np.pi, n, endpoint=False)
    samples["effort"] = effort_of_angle(samples["angle_rad"]) + noise * rng.standard_normal(n)
    return samples


def test_noise_floor_of_pure_noise_is_its_rms():
    ripple = sweep_ripple(_run(lambda a: 0 * a, noise=0.01), bins=1024)
    # binned means of white noise: 0.01 / sqrt(samples per bin); the floor says the same
    assert ripple.noise_floor == pytest.approx(ripple.rms, rel=0.15)
    assert ripple.rms == pytest.approx(0.01 / np.sqrt(200_000 / 1024), rel=0.15)


def test_noise_floor_ignores_the_ripple_itself():
    def cogging(a):
        return 0.02 * np.cos(84 * a) + 0.01 * np.cos(168 * a + 1)

    ripple = sweep_ripple(_run(cogging, noise=0.01), bins=1024)
    assert ripple.rms == pytest.approx(np.sqrt((0.02**2 + 0.01**2) / 2), rel=0.02)
    assert ripple.noise_floor == pytest.approx(0.01 / np.sqrt(200_000 / 1024), rel=0.2)
    assert ripple.p2p == pytest.approx(np.ptp(cogging(np.linspace(0, 2 * np.pi, 100_000))), rel=0.05)
