"""The speed probe: ripple that grows with speed is told from cogging and left out of the model.

Synthetic sweeps of a 24-slot 22-pole motor (11 pole pairs: the driver's dead-time ripple at
6 x 11 = 66) whose effort holds, besides cogging, a ripple at order 66 in proportion to the
speed, alike in both directions (as the simulator's dead time); and the simulator end to end:
`mavcal collect` records the probe (a revolution each way the sweep ran), `mavcal fit` uses it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mavcal.analysis import analyze
from mavcal.device.sim import SimDevice
from mavcal.profiles import load_profile
from mavcal.recording import read_recording
from mavcal.sim import SimMotor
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


def sweep(speed: float, probe_speed: float | None, seed: int = 0, probe_directions=(1,)) -> Waveform:
    rng = np.random.default_rng(seed)
    parts, start = [], 0.0
    plan = [(speed, 1), (speed, -1)] + ([(probe_speed, d) for d in probe_directions] if probe_speed else [])
    for v, d in plan:
        parts.append(traverse(v, d, start, rng))
        start = parts[-1][0][-1] + 1.0
    time, angle, direction, effort, commanded = (np.concatenate(c) for c in zip(*parts))
    return Waveform(angle, direction, effort, "A", "sweep", "synthetic", time_s=time, sweep_speed_rad_s=commanded)


def at_order(effort_of_angle, order: int) -> complex:
    """The complex coefficient (amplitude * exp(i phase)) of ``order`` in ``effort_of_angle`` over a revolution."""
    theta = np.arange(4096) * 2 * math.pi / 4096
    return complex(2 * np.mean(effort_of_angle(theta) * np.exp(-1j * order * theta)))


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
    assert set(rows) == {66, 132}  # 6 and 12 x pole pairs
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
    """By default, one revolution each way at twice the speed: joint24n22p's 66 and 132."""
    path = tmp_path / "r.mcap"
    result = run_cli("collect", "--device", "sim://joint24n22p?seed=3", "-o", path, "--method", "sweep",
                     "--speed", "1", "--max-order", "132")
    assert result.exit_code == 0, result.output
    rec = read_recording(path)
    assert sorted(rec.traverses["speed_rad_s"]) == [1.0, 1.0, 2.0, 2.0]
    main, probe = rec.sweep_samples(), rec.sweep_samples(probe=True)
    assert set(main["direction"]) == {1, -1} and set(probe["direction"]) == {1, -1}
    assert len(rec.sweep_samples(probe=None)) == len(main) + len(probe)
    assert len(probe) == pytest.approx(len(main) / 2, rel=0.05)  # a revolution each way at twice the speed
    shown = run_cli("inspect", path)
    assert "passes       1 of 1 finished" in shown.output and "fwd          1 traverses" in shown.output
    assert f"speed probe  one revolution each way at 2 rad/s: {len(probe)} samples" in shown.output
    # the count the progress line gave (the revolution), beside the run-up context the fit's filters use
    in_revolution = int(rec.traverses["n_samples"][rec.traverses["speed_rad_s"] == 2.0].sum())
    assert f"({in_revolution} in the revolutions, the rest run-up context)" in shown.output
    model_path = tmp_path / "m.json"
    result = run_cli("fit", path, "-o", model_path, "--max-order", "300")
    assert result.exit_code == 0, result.output
    assert "speed probe at 2 rad/s" in result.output
    quality = json.loads(model_path.read_text())["quality"]
    assert [o["order"] for o in quality["speed_probe"]["orders"]] == [66, 132]


def test_a_sweep_one_way_is_probed_that_way(run_cli, tmp_path):
    """A backward sweep's probe runs backward too: the change is taken over the directions both ran."""
    path = tmp_path / "r.mcap"
    result = run_cli("collect", "--device", "sim://joint24n22p?seed=3", "-o", path, "--method", "sweep",
                     "--speed", "1", "--max-order", "132", "--directions", "bwd")
    assert result.exit_code == 0, result.output
    rec = read_recording(path)
    assert set(rec.sweep_samples()["direction"]) == set(rec.sweep_samples(probe=True)["direction"]) == {-1}
    assert "speed probe  one revolution backward at 2 rad/s" in run_cli("inspect", path).output
    model_path = tmp_path / "m.json"
    assert run_cli("fit", path, "-o", model_path, "--quiet").exit_code == 0
    assert [o["order"] for o in json.loads(model_path.read_text())["quality"]["speed_probe"]["orders"]] == [66, 132]


def test_the_dead_time_ripple_at_the_cogging_fundamental_is_probed_both_ways_and_taken_out(run_cli, tmp_path):
    """drone1306 (9N12P): the dead time's order 6 x 6 pole pairs = 36 is LCM(9, 12), the cogging's
    fundamental. Asked for at 0.5 rad/s (collect adds none by default there: see the next test), the
    probe each way tells the ripple's growth from the cogging (its noise counts the inertial
    correction's error, 4 x as large at twice the speed); the model's order 36 is then nearer the
    truth than a fit of the same sweep without its probe."""
    path = tmp_path / "r.mcap"
    result = run_cli("collect", "--device", "sim://drone1306?seed=2&unit=1", "-o", path, "--method", "sweep",
                     "--speed", "0.5", "--until-converged", "--max-order", "72", "--probe-speed", "1", "--quiet")
    assert result.exit_code == 0, result.output
    rec = read_recording(path)
    assert set(rec.sweep_samples(probe=True)["direction"]) == {1, -1}
    truth = SimDevice(SimMotor(load_profile("drone1306"), unit=1, seed=2)).motor.truth
    true = at_order(truth.cogging_effort_in_encoder_frame, 36)
    probed = analyze([rec.waveform(probe=None)]).model
    alone = analyze([rec.waveform(probe=False)]).model
    rows = {o["order"]: o for o in probed.quality["speed_probe"]["orders"]}
    assert set(rows) == {36, 72} and "speed_probe" not in alone.quality
    assert rows[36]["weight"] > 0.3 and rows[72]["weight"] < 0.5  # the simulator's dead time is at 6 x only
    error, error_alone = (abs(at_order(m.evaluate, 36) - true) for m in (probed, alone))
    assert error < 0.7 * error_alone


def test_a_one_way_probe_does_not_test_the_cogging_fundamental():
    """Forward only, the change at an LCM multiple holds the current loop's lag and the inertial
    effort out of phase with the cogging, in proportion to it: 9N12P's 36 and 72 are left untested,
    and the fit says why; a probe each way tests them."""
    one_way = analyze([sweep(0.5, 1.0)], slots=9, poles=12)
    assert "speed_probe" not in one_way.model.quality
    assert any("speed probe is not used: it ran forward only" in w and "LCM(9, 12)" in w
               for w in one_way.model.warnings)
    both = analyze([sweep(0.5, 1.0, probe_directions=(1, -1))], slots=9, poles=12)
    assert [o["order"] for o in both.model.quality["speed_probe"]["orders"]] == [36, 72]


def test_a_change_the_inertial_correction_could_make_is_left_alone():
    """The sweep correction's shared 1-sigma error (its inertial term grows with speed squared)
    is part of the change's noise: a change of that size is not taken for ripple."""
    from mavcal.analysis.speed import speed_ripple

    n = 4096
    theta = np.arange(n) * 2 * math.pi / n
    rng = np.random.default_rng(0)
    cogging = 0.05 * np.cos(36 * theta + 0.4)
    main = cogging + 1e-5 * rng.standard_normal(n)
    shift = 0.002 * np.cos(36 * theta + 0.4)  # what a 4 % error in the inertial factor would change at 2 x speed
    probe = cogging + shift + 1e-5 * rng.standard_normal(n)
    ones = np.ones(n)
    bare = speed_ripple(theta, ones, main, theta, ones, probe, (36,), (), 0.5, 1.0)
    assert bare.weight[0] > 0.9  # the nearby orders' noise alone: the change is ripple
    counted = speed_ripple(theta, ones, main, theta, ones, probe, (36,), (), 0.5, 1.0,
                           np.zeros(n), shift)
    assert counted.weight[0] == 0.0 and counted.noise_rms[0] == pytest.approx(0.002, rel=0.01)


def test_lcm_multiples_are_not_tested_where_the_untested_ones_show_the_correction_erring():
    """Faster, the sweep correction errs at the cogging's large orders beyond its stated error. An
    LCM multiple the probe does not test (72, beside the tested 36 of a 36-periodic motor) shows
    it: where its change stands out of its noise, the tested multiples are left untested too (the
    change there would be the correction's, not ripple); orders no LCM multiple are still tested."""
    from mavcal.analysis.speed import speed_ripple

    n = 4096
    theta = np.arange(n) * 2 * math.pi / n
    rng = np.random.default_rng(1)
    cogging = 0.05 * np.cos(36 * theta + 0.4) + 0.02 * np.cos(72 * theta - 1.0)
    growth = 0.002 * np.cos(36 * theta + 2.0) + 0.001 * np.cos(66 * theta)  # dead time at 36 and at 66
    main = cogging + 1e-5 * rng.standard_normal(n)
    ones = np.ones(n)
    for error_at_72, tested in ((0.0, (36, 66)), (0.001, (66,))):
        probe = cogging + growth + error_at_72 * np.cos(72 * theta - 1.0) + 1e-5 * rng.standard_normal(n)
        ripple = speed_ripple(theta, ones, main, theta, ones, probe, (36, 66), (), 0.5, 1.0, fundamental=36)
        assert ripple.orders == tested and ripple.untested == tuple(k for k in (36,) if k not in tested)
        assert ripple.weight[ripple.orders.index(66)] > 0.9


@pytest.mark.parametrize("device, options", [
    ("sim://drone1306", ()),  # 36 and 72 = 6 and 12 x its 6 pole pairs are LCM(9, 12) multiples: none by default
    ("sim://joint24n22p", ("--probe-speed", "0")),  # asked for none
])
def test_collect_records_no_probe_where_only_lcm_multiples_are_to_test_or_none_is_asked(run_cli, tmp_path, device,
                                                                                         options):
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


def test_a_link_limited_probe_is_compared_without_the_change_its_sampling_makes(run_cli, tmp_path):
    """At 88 samples/s (a 125 kbit/s link) each sample is the mean of its control cycles, and at
    twice the speed that mean spans twice the angle: the sampling alone changes order 42 between
    the speeds. The model replayed through both speeds' motion and boxcar says by how much; with it
    taken off, the probe's correction brings order 42 (6 x 7 pole pairs, the dead time's) near the
    truth, without it the correction points away."""
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", "sim://gbm2804?seed=5&unit=1", "--sample-rate", "88", "--no-verify",
                     "--no-report", "--quiet", "-o", out)
    assert result.exit_code == 0, result.output
    rec = read_recording(out / "recording.mcap")
    truth = SimDevice(SimMotor(load_profile("gbm2804"), unit=1, seed=5)).motor.truth
    true = at_order(truth.cogging_effort_in_encoder_frame, 42)
    errors = {}
    for replay in (True, False):
        model = analyze([rec.waveform(probe=None)], replay=replay).model
        row = model.quality["speed_probe"]["orders"][0]
        assert row["order"] == 42 and row["weight"] > 0.5
        fitted = at_order(model.evaluate, 42)
        before = fitted + row["removed"] * np.exp(1j * row["removed_phase_rad"])  # the model before the correction
        errors[replay] = (abs(before - true), abs(fitted - true))
    before, after = errors[True]
    assert after < 0.5 * before
    assert errors[False][1] > errors[False][0]
