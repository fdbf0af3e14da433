"""The speed probe: ripple that grows with speed is told from cogging and left out of the model.

Synthetic sweeps of a 24-slot 22-pole motor (11 pole pairs: the driver's dead-time ripple at
6 x 11 = 66) whose effort holds, besides cogging, a ripple at order 66 in proportion to the
speed, alike in both directions (as the simulator's dead time); and the simulator end to end:
`mavcal collect --probe-speed` records the probe, `mavcal fit` uses it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mavcal.analysis import analyze
from mavcal.recording import read_recording
from mavcal.waveform import Waveform

RATE_HZ = 2000.0
CPR = 16384
COGGING = {24: (0.010, 0.8), 22: (0.006, -1.6), 66: (0.002, 0.3), 132: (0.001, 2.0)}  # order: (A, rad)
GROWTH_A_PER_RAD_S = 0.008  # order-66 ripple per rad/s of speed
GROWTH_PHASE = 1.1
FRICTION_A = 0.02


def traverse(speed: float, direction: int, start_s: float, rng, noise_a: float = 0.004):
    """One revolution (and a little context) in ``direction`` at ``speed`` [rad/s]."""
    t = np.arange(int((2 * math.pi + 0.1) / speed * RATE_HZ)) / RATE_HZ
    theta = np.mod(-0.05 + speed * t if direction > 0 else 2 * math.pi + 0.05 - speed * t, 2 * math.pi)
    effort = direction * FRICTION_A + sum(a * np.cos(k * theta + p) for k, (a, p) in COGGING.items())
    effort += GROWTH_A_PER_RAD_S * speed * np.cos(66 * theta + GROWTH_PHASE)
    effort += noise_a * rng.standard_normal(t.size)
    counts = np.floor(theta / (2 * math.pi) * CPR + 0.5)
    return (start_s + t, counts * 2 * math.pi / CPR, np.full(t.size, direction), effort, np.full(t.size, speed))


def sweep(speed: float, probe_speed: float | None, seed: int = 0) -> Waveform:
    rng = np.random.default_rng(seed)
    parts, start = [], 0.0
    plan = [(speed, 1), (speed, -1)] + ([(probe_speed, 1)] if probe_speed else [])
    for v, d in plan:
        parts.append(traverse(v, d, start, rng))
        start = parts[-1][0][-1] + 1.0
    time, angle, direction, effort, commanded = (np.concatenate(c) for c in zip(*parts))
    return Waveform(angle, direction, effort, "A", "sweep", "synthetic", time_s=time, sweep_speed_rad_s=commanded)


def coefficient(model, order: int) -> complex:
    h = next((h for h in model.harmonics if h.order == order), None)
    return 0j if h is None else h.amplitude * np.exp(1j * h.phase_rad)


def test_the_probe_takes_the_ripple_that_grows_with_speed_out_of_the_model():
    truth = COGGING[66][0] * np.exp(1j * COGGING[66][1])
    growth = GROWTH_A_PER_RAD_S * 0.5 * np.exp(1j * GROWTH_PHASE)  # at the sweep speed: 0.004 A
    without = analyze([sweep(0.5, None)], slots=24, poles=22)
    assert abs(coefficient(without.model, 66) - truth - growth) < 0.1 * abs(growth)  # one speed: it is in the model
    probed = analyze([sweep(0.5, 1.0)], slots=24, poles=22)
    assert abs(coefficient(probed.model, 66) - truth) < 0.15 * abs(growth)
    probe = probed.model.quality["speed_probe"]
    assert (probe["speed_rad_s"], probe["probe_speed_rad_s"]) == (0.5, 1.0)
    rows = {o["order"]: o for o in probe["orders"]}
    assert set(rows) == {66, 132}  # 6 and 12 x pole pairs; 264 = LCM(24, 22) is not tested
    assert rows[66]["weight"] > 0.9 and rows[66]["removed"] == pytest.approx(abs(growth), rel=0.15)
    # order 132 does not change with speed: what the probe shows there is noise, left alone
    assert rows[132]["weight"] < 0.5
    assert abs(coefficient(probed.model, 132) - coefficient(without.model, 132)) < 0.2 * COGGING[132][0]


def test_a_probe_is_only_used_where_physics_says_where_to_look():
    """Without slots and poles there are no orders to test: the probe is left out, with a note."""
    result = analyze([sweep(0.5, 1.0)])
    assert "speed_probe" not in result.model.quality
    assert any("speed probe is not used" in w for w in result.model.warnings)


def test_collect_records_the_probe_and_fit_uses_it(run_cli, tmp_path):
    """By default: joint24n22p's 66 and 132 are no multiples of LCM(24, 22) = 264."""
    path = tmp_path / "r.mcap"
    result = run_cli("collect", "--device", "sim://joint24n22p?seed=3", "-o", path, "--method", "sweep",
                     "--speed", "1", "--max-order", "132")
    assert result.exit_code == 0, result.output
    rec = read_recording(path)
    assert sorted(rec.traverses["speed_rad_s"]) == [1.0, 1.0, 2.0]
    main, probe = rec.sweep_samples(), rec.sweep_samples(probe=True)
    assert set(main["direction"]) == {1, -1} and set(probe["direction"]) == {1}
    assert len(rec.sweep_samples(probe=None)) == len(main) + len(probe)
    assert len(probe) == pytest.approx(len(main) / 4, rel=0.05)  # one revolution at twice the speed
    shown = run_cli("inspect", path)
    assert "passes       1 of 1 finished" in shown.output and "fwd          1 traverses" in shown.output
    assert f"speed probe  one revolution forward at 2 rad/s: {len(probe)} samples" in shown.output
    # the count the progress line gave (the revolution), beside the run-up context the fit's filters use
    in_revolution = int(rec.traverses["n_samples"][rec.traverses["speed_rad_s"] == 2.0].sum())
    assert f"({in_revolution} in the revolution, the rest run-up context)" in shown.output
    model_path = tmp_path / "m.json"
    result = run_cli("fit", path, "-o", model_path, "--max-order", "300")
    assert result.exit_code == 0, result.output
    assert "speed probe at 2 rad/s" in result.output
    quality = json.loads(model_path.read_text())["quality"]
    assert [o["order"] for o in quality["speed_probe"]["orders"]] == [66, 132]


@pytest.mark.parametrize("device, options", [
    ("sim://drone1306", ()),  # 6 x and 12 x its 7 pole pairs are multiples of LCM(12, 14) = 84: nothing to test
    ("sim://joint24n22p", ("--probe-speed", "0")),  # asked for none
])
def test_collect_records_no_probe_where_there_is_nothing_to_test_or_none_is_asked(run_cli, tmp_path, device, options):
    path = tmp_path / "r.mcap"
    result = run_cli("collect", "--device", device, "-o", path, "--method", "sweep", "--speed", "2",
                     "--max-order", "84", *options)
    assert result.exit_code == 0, result.output
    rec = read_recording(path)
    assert sorted(rec.traverses["speed_rad_s"]) == [2.0, 2.0]
    assert len(rec.sweep_samples(probe=True)) == 0


def test_a_probe_too_close_to_the_sweep_speed_is_refused(run_cli, tmp_path):
    result = run_cli("collect", "--device", "sim://joint24n22p", "-o", tmp_path / "r.mcap", "--method", "sweep",
                     "--speed", "1", "--probe-speed", "1.2")
    assert result.exit_code == 2 and "--probe-speed: must be at least 1.5 x" in result.output
    assert not (tmp_path / "r.mcap").exists()


@pytest.mark.parametrize("growth_a", [0.002, 0.004])
def test_the_correction_says_its_own_error_where_the_probe_shows_a_change_near_the_noise(growth_a):
    """A change a few times its noise is only partly removed (the shrinkage); what stays is error
    the model must own up to. Over many synthetic pairs of sweeps (200 seeds, each a revolution
    at 0.5 and one at 1 rad/s with a ripple at order 66 growing in proportion to speed) the
    stated error of the correction matches its RMS error against the true ripple within 35 %;
    its noise alone (the weight times the noise) reads it 2-4 x low."""
    from mavcal.analysis.speed import speed_ripple

    n = 4096
    theta = np.arange(n) * 2 * math.pi / n
    truth = growth_a * 0.5 * np.exp(1j * 1.1)  # the ripple at the sweep speed, what the correction should remove
    errors, stated = [], []
    for seed in range(200):
        rng = np.random.default_rng(seed)
        main, probe = (growth_a * v * np.cos(66 * theta + 1.1) + 0.05 * rng.standard_normal(n) for v in (0.5, 1.0))
        ripple = speed_ripple(theta, np.ones(n), main, theta, np.ones(n), probe, (66,), (), 0.5, 1.0)
        errors.append(abs(ripple.correction[0] - truth) ** 2)
        stated.append(ripple.correction_stderr[0] ** 2)
    assert math.sqrt(np.mean(stated)) == pytest.approx(math.sqrt(np.mean(errors)), rel=0.35)
