"""mavcal fit: friction separation, order selection, aliasing guard, quality figures, warnings.

Synthetic waveforms with known harmonics and seeded noise go through the library API
(``analyze`` / ``fit_waveforms``) and the CLI; every expectation follows from the truth
that built them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np
import pytest

from mavcal.analysis import analyze, fit_waveforms
from mavcal.errors import InputError
from mavcal.profiles import load_profile
from mavcal.waveform import Waveform

from .conftest import FIXTURES

# a 12N14P motor: LCM 84, slot and pole orders, eccentricity
TRUTH = {84: (0.020, 0.4), 12: (0.004, -0.7), 14: (0.003, 2.6), 1: (0.002, 0.2)}


def cogging(theta, truth=TRUTH):
    theta = np.asarray(theta, float)
    return sum(a * np.cos(k * theta + p) for k, (a, p) in truth.items())


def hold_waveform(n=512, friction=0.004, noise=0.0005, seed=0, directions=(1, -1), truth=TRUTH, uniform=False,
                  span=2 * math.pi, temperature=None, source="synthetic"):
    """Hold points at ``n`` angles per direction (jittered unless ``uniform``), effort = cogging
    + direction*friction + offset + noise."""
    rng = np.random.default_rng(seed)
    angle, direction, effort = [], [], []
    for d in directions:
        a = (np.arange(n) + 0.5) * span / n
        if not uniform:
            a = a + rng.normal(0, 0.1 * span / n, n)
        angle.append(a)
        direction.append(np.full(n, d))
        effort.append(cogging(a, truth) + d * friction + 0.01 + rng.normal(0, noise, n))
    extra = {}
    if temperature is not None:
        extra["temperature_c"] = np.linspace(*temperature, n * len(directions))
    return Waveform(angle_rad=np.concatenate(angle), direction=np.concatenate(direction),
                    effort=np.concatenate(effort), effort_unit="A", kind="hold", source=source, **extra)


def relative_error(model, truth=TRUTH):
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    true = cogging(theta, truth)
    return float(np.sqrt(np.mean((model.evaluate(theta) - true) ** 2)) / np.sqrt(np.mean(true**2)))


def test_physics_selection_recovers_the_orders_amplitudes_and_friction():
    result = analyze([hold_waveform(n=1024)], slots=12, poles=14)  # collect's default grid for LCM 84
    model = result.model
    assert sorted(result.selection.orders) == sorted(TRUTH)
    # white noise and no small orders: cross-validation adds (almost) nothing beyond the selection
    assert model.quality["broadband"]["rms"] < 0.01 * model.quality["cogging_rms"]
    for h in model.harmonics:
        if h.order not in TRUTH:
            continue
        amplitude, phase = TRUTH[h.order]
        assert abs(h.amplitude - amplitude) < 5 * h.amplitude_stderr
        assert abs(np.angle(np.exp(1j * (h.phase_rad - phase)))) < 5 * h.phase_stderr_rad
    assert relative_error(model) < 0.01
    assert model.friction["separated"] is True
    assert model.friction["scalar"] == pytest.approx(0.004, abs=5 * model.friction["scalar_stderr"])
    assert model.mean_effort == pytest.approx(0.01, abs=1e-4)
    assert model.directions == "both" and model.warnings == []
    why = {o["order"]: o["why"] for o in model.quality["orders"] if o["kept"]}
    assert why[84] == "1x LCM(12,14)" and why[12] == "1x slots"


def test_data_driven_selection_without_slots_and_poles_finds_the_same_orders():
    model = fit_waveforms([hold_waveform(seed=3)])
    assert model.slots is None
    assert sorted(h.order for h in model.harmonics) == sorted(TRUTH)
    assert all(o["why"].startswith("evidence only") for o in model.quality["orders"])


def test_an_order_below_the_noise_floor_is_not_kept():
    weak = {**TRUTH, 24: (0.00002, 1.0)}  # 2 % of the per-point noise: invisible in 1024 points
    model = fit_waveforms([hold_waveform(truth=weak, noise=0.001, seed=5)], slots=12, poles=14)
    tested = {o["order"]: o for o in model.quality["orders"]}
    assert 24 in tested and not tested[24]["kept"]
    assert 24 not in {h.order for h in model.harmonics}


def test_noise_floor_matches_the_noise_put_in():
    noise = 0.0008
    model = fit_waveforms([hold_waveform(noise=noise, seed=7)], slots=12, poles=14)
    sigma = model.quality["noise"]["per_point_sigma"]["residual_spectrum"]
    assert sigma == pytest.approx(noise, rel=0.15)
    assert model.quality["residual_rms"] == pytest.approx(noise, rel=0.15)


def test_a_jittered_hold_grid_too_coarse_for_3x_lcm_is_warned_about():
    """512 jittered holds resolve orders to about 210: 3 x LCM (252) is out of reach, and a motor
    can hold several % of its cogging there, which the model and its prediction then leave out."""
    model = fit_waveforms([hold_waveform()], slots=12, poles=14)
    assert model.quality["resolvable_order"] < 252 and 252 in model.quality["unresolvable_orders"]
    message = next(w for w in model.warnings if "cannot be resolved" in w)
    assert "order 252 (3x LCM(12,14))" in message and "leaves them out" in message
    # collect's default grid for this motor resolves it
    assert not any("cannot be resolved" in w for w in fit_waveforms([hold_waveform(n=1024)], slots=12, poles=14).warnings)


def test_order_the_sampling_cannot_resolve_is_never_kept_and_warned_with_points_needed():
    wave = hold_waveform(n=128, uniform=True)  # order 84 >= 128/2
    model = fit_waveforms([wave], slots=12, poles=14)
    orders = {h.order for h in model.harmonics}
    assert 84 not in orders and max(orders) < 64
    assert model.quality["resolvable_order"] == 63 and 84 in model.quality["unresolvable_orders"]
    message = next(w for w in model.warnings if "cannot be resolved" in w)
    assert "order 84" in message and "more than 168 uniform points" in message
    # 84 folds to 128 - 84 = 44 on a 128-point grid: kept as evidence, flagged as a possible alias
    assert 44 in orders
    assert any("order 44 may be the alias of unresolved order 84" in w for w in model.warnings)


def test_one_direction_only_is_said_in_the_model_and_the_mean_is_removed():
    model = fit_waveforms([hold_waveform(directions=(1,))], slots=12, poles=14)
    assert model.directions == "forward"
    assert model.friction["separated"] is False
    assert any("forward data only" in w for w in model.warnings)
    assert model.mean_effort == pytest.approx(0.014, abs=2e-4)  # offset + friction bias
    assert relative_error(model) < 0.02


def test_forward_and_backward_files_combine_and_unbalanced_directions_weigh_equally():
    fwd = hold_waveform(n=600, directions=(1,), seed=1, source="fwd.csv")
    bwd = hold_waveform(n=200, directions=(-1,), seed=2, source="bwd.csv")
    model = fit_waveforms([fwd, bwd], slots=12, poles=14)
    assert model.friction["scalar"] == pytest.approx(0.004, abs=2e-4)
    assert model.mean_effort == pytest.approx(0.01, abs=2e-4)
    assert [i["name"] for i in model.provenance["inputs"]] == ["fwd.csv", "bwd.csv"]


def test_friction_that_varies_with_angle_is_measured_per_angle():
    wave = hold_waveform(friction=0.0)
    wave.effort = wave.effort + wave.direction * (0.004 + 0.002 * np.cos(wave.angle_rad))
    model = fit_waveforms([wave], slots=12, poles=14)
    per = model.friction["per_angle"]
    expected = 0.004 + 0.002 * np.cos(np.asarray(per["angle_rad"]))
    assert np.max(np.abs(np.asarray(per["friction"]) - expected)) < 0.0005
    assert model.friction["spread"] == pytest.approx(0.002 / math.sqrt(2), rel=0.2)
    assert relative_error(model) < 0.01


def _sweep(lag_rad, friction=0.004, seed=0):
    """A constant-speed sweep whose measured angle lags the rotor by ``lag_rad`` (encoder lag)."""
    rng = np.random.default_rng(seed)
    parts = []
    for d in (1, -1):
        t = np.arange(40000) / 8000.0
        true = 0.3 + d * 1.2 * t  # 1.2 rad/s, 5 s, about one revolution
        measured = true - d * lag_rad
        effort = cogging(true) + d * friction + rng.normal(0, 0.0005, t.size)
        parts.append((measured, np.full(t.size, d), effort, t + (0 if d > 0 else 10.0)))
    a, d, e, t = (np.concatenate(x) for x in zip(*parts))
    return Waveform(angle_rad=a, direction=d, effort=e, effort_unit="A", kind="sweep", source="sweep", time_s=t)


def test_direction_angle_offset_is_detected_and_corrected_for_sweeps():
    lag = 0.004  # rad: 84 * 0.004 = 0.34 rad of phase at the cogging order
    wave = _sweep(lag)
    corrected = analyze([wave], slots=12, poles=14).model
    offset = corrected.friction["angle_offset"]
    assert offset["offset_rad"] == pytest.approx(2 * lag, rel=0.02)
    assert offset["significant"] and offset["corrected"]
    assert relative_error(corrected) < 0.02
    uncorrected = analyze([wave], slots=12, poles=14, offset_correction="off").model
    h84 = next(h for h in uncorrected.harmonics if h.order == 84)
    assert h84.amplitude == pytest.approx(0.020 * math.cos(84 * lag), rel=0.01)  # the average attenuates
    assert relative_error(uncorrected) > 3 * relative_error(corrected)


def test_hold_offset_is_reported_not_corrected_by_default():
    wave = hold_waveform(n=1024)
    wave.angle_rad = wave.angle_rad - wave.direction * 0.002
    model = fit_waveforms([wave], slots=12, poles=14)
    assert model.friction["angle_offset"]["significant"] and not model.friction["angle_offset"]["corrected"]
    forced = fit_waveforms([wave], slots=12, poles=14, offset_correction="on")
    assert forced.friction["angle_offset"]["corrected"]
    assert relative_error(forced) < relative_error(model)


def test_sweep_inertia_and_drag_are_removed_with_the_profile():
    profile = load_profile("gbm2804")
    kt, inertia, viscous = profile.motor.kt_nm_per_a, profile.motor.inertia_kg_m2, profile.motor.viscous_nm_s_per_rad
    parts = []
    for d in (1, -1):
        t = np.arange(8000) / 1000.0  # 8 s at 1 kHz: a little more than one revolution
        omega0, ripple, k = 0.9, 0.15, 84  # speed ripple at the cogging order
        theta = 0.1 + d * (omega0 * t + ripple / (k * omega0) * np.sin(k * omega0 * t))
        omega = d * (omega0 + ripple * np.cos(k * omega0 * t))
        alpha = d * (-ripple * k * omega0 * np.sin(k * omega0 * t))
        # 30x the profile inertia makes the inertial term (0.021 A) as large as the cogging itself
        effort = cogging(theta) + d * 0.004 + (30 * inertia * alpha + viscous * omega) / kt
        parts.append((theta, np.full(t.size, d), effort, t + (0 if d > 0 else 10.0), omega))
    a, d, e, t, w = (np.concatenate(x) for x in zip(*parts))
    wave = Waveform(angle_rad=a, direction=d, effort=e, effort_unit="A", kind="sweep", source="sweep", time_s=t,
                    velocity_rad_s=w)
    heavy = dataclasses.replace(profile, motor=dataclasses.replace(profile.motor, inertia_kg_m2=30 * inertia))
    with_profile = fit_waveforms([wave], profile=heavy)
    without = fit_waveforms([wave], slots=12, poles=14)
    assert relative_error(with_profile) < 0.03
    assert relative_error(without) > 0.3
    assert any("inertial and drag terms not corrected" in w for w in without.warnings)
    assert with_profile.friction["sweep_correction"]["sweep"]["inertial_rms_removed"] > 0.01


def test_temperature_drift_and_partial_coverage_are_warned():
    model = fit_waveforms([hold_waveform(temperature=(25.0, 37.0), span=math.pi)], slots=12, poles=14)
    assert any("temperature drifted 12.0 degC" in w for w in model.warnings)
    assert any("cover 50% of a revolution" in w for w in model.warnings)


@pytest.mark.parametrize("passes", [8, 12])
def test_clustered_angles_are_read_as_their_clusters_not_as_holes(passes):
    """Passes that each sample 200 angles a revolution, each 2 % of the spacing after the last (a
    slow link's sweep): clusters of angles, 3/4 of the gaps inside one. They resolve what 200 angles
    resolve; read as a revolution 86 % in holes, they fit orders up to 484 and missed the cogging by
    6.8x its RMS."""
    rng = np.random.default_rng(0)
    base = np.arange(200) * 2 * math.pi / 200
    angle = np.concatenate([base + 0.02 * p * 2 * math.pi / 200 for p in range(passes)])
    wave = Waveform(angle, np.ones(angle.size), cogging(angle) + 0.01 + rng.normal(0, 0.0005, angle.size), "A",
                    "map", "clustered")
    result = analyze([wave], slots=12, poles=14)
    assert result.sampling.resolvable_order == 99 and result.sampling.coverage == 1.0
    assert relative_error(result.model) < 0.01
    assert not any("cover" in w for w in result.model.warnings)


def test_clustered_angles_whose_orders_the_selection_fills_leave_the_cells_nothing_to_fit():
    """94 clusters of 8 angles resolve orders to 46; a motor with content at every order (and its
    aliases) has 45 of them selected, every one the 64 cells the clusters fill resolve: the cells'
    held-out errors were all infinite and the fit ended in an internal error."""
    rng = np.random.default_rng(1)
    base = np.arange(94) * 2 * math.pi / 94
    angle = np.concatenate([base + 0.02 * p * 2 * math.pi / 94 for p in range(8)])
    k = np.arange(1, 400)
    phase = rng.uniform(0, 2 * math.pi, k.size)[:, None]
    effort = (0.01 / np.sqrt(k)[:, None] * np.cos(k[:, None] * angle + phase)).sum(0)
    result = analyze([Waveform(angle, np.ones(angle.size), effort + rng.normal(0, 1e-5, angle.size), "A", "map",
                               "clustered")], slots=12, poles=14)
    assert result.broadband is None and len(result.model.harmonics) >= 40
    assert max(h.amplitude for h in result.model.harmonics) < 0.02


def test_more_angles_never_resolve_less():
    """A real-time sweep over a 125 kbit/s bus (fixtures/angles): each pass's samples fall near the
    last's, in clusters. Near-duplicates were merged into their neighbour, so a chain of close angles
    ran into its first, and both directions together resolved order 112 where each alone resolved
    197 and 225 (and the fit left 2 x and 3 x LCM out: 24 % model error)."""
    from mavcal.analysis.spectrum import sampling

    data = np.load(FIXTURES / "angles" / "can125k-sweep.npz")
    angle, direction = data["angle_rad"].astype(float), data["direction"]
    each = [sampling(angle[direction == d]).resolvable_order for d in (1, -1)]
    assert sampling(angle).resolvable_order >= max(each) >= 197


def test_a_few_stretches_without_data_are_holes():
    wave = hold_waveform(n=1024, directions=(1,), uniform=True)
    keep = ~np.isin(np.arange(1024) // 32, [3, 11, 20])  # three holes of 32 angles (11 deg each)
    wave = Waveform(wave.angle_rad[keep], wave.direction[keep], wave.effort[keep], "A", "hold", "holes")
    result = analyze([wave], slots=12, poles=14)
    # each hole is a gap of 33 grid steps
    assert len(result.sampling.holes_rad) == 3 and result.sampling.coverage == pytest.approx(1 - 3 * 33 / 1024)
    assert relative_error(result.model) < 0.01


def test_too_few_points_is_an_input_error():
    with pytest.raises(InputError, match="only 5 distinct angles"):
        fit_waveforms([hold_waveform(n=5, directions=(1,), uniform=True)])


def test_quality_figures_are_consistent():
    model = fit_waveforms([hold_waveform()], slots=12, poles=14)
    q = model.quality
    true_rms = math.sqrt(sum(a * a for a, _ in TRUTH.values()) / 2)
    assert q["cogging_rms"] == pytest.approx(true_rms, rel=0.01)
    assert q["cogging_p2p"] > 2 * q["cogging_rms"]
    assert q["residual_fraction"] == pytest.approx(q["residual_rms"] / q["cogging_rms"])
    assert 0 < q["remaining_ripple_rms_predicted"] < 0.05 * q["cogging_rms"]
    assert q["ripple_reduction_predicted_percent"] > 95
    assert q["torque_ripple_ratio"] is None  # no profile: no rated effort to compare with


def test_fit_is_deterministic_and_the_model_round_trips(tmp_path, run_cli):
    csv = FIXTURES / "csv" / "hold_both.csv"
    outputs = []
    for name in ("a.json", "b.json"):
        result = run_cli("fit", csv, "--slots", "12", "--poles", "14", "-o", tmp_path / name)
        assert result.exit_code == 0, result.output
        outputs.append((tmp_path / name).read_bytes())
    assert outputs[0] == outputs[1]
    doc = json.loads(outputs[0])
    assert doc["schema"] == "mavcal.cogging-model" and doc["version"] == 1
    assert doc["provenance"]["inputs"][0]["sha256"] == hashlib.sha256(csv.read_bytes()).hexdigest()
    assert "timestamp" not in json.dumps(doc)
    assert "cogging: RMS" in result.output and "friction:" in result.output and "predicted after" in result.output
    low, high = doc["quality"]["remaining_ripple_rms_interval"]
    line = next(line for line in result.output.splitlines() if line.startswith("predicted after"))
    assert f"95 % interval {low:.3g}-{high:.3g} A" in line


def test_cli_json_output_and_profile(tmp_path, run_cli):
    result = run_cli("fit", FIXTURES / "csv" / "hold_both.csv", "--profile", "gbm2804", "--json", "-o", tmp_path / "m.json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)  # warnings go to stderr
    assert doc["motor"] == {"slots": 12, "poles": 14, "kt_nm_per_a": 0.095}
    assert doc["quality"]["torque_ripple_ratio"]["reference"] == "profile current limit"


@pytest.mark.parametrize("args, message", [
    ((), "give -o MODEL.json"),
    (("--slots", "12"), "give both --slots and --poles"),
    (("--slots", "12", "--poles", "13"), "poles an even number"),
    (("--profile", "nosuch"), "no profile named 'nosuch'"),
])
def test_cli_bad_options_exit_2_with_one_line(run_cli, tmp_path, args, message):
    out = () if args == () else ("-o", tmp_path / "m.json")
    result = run_cli("fit", FIXTURES / "csv" / "hold_both.csv", *args, *out)
    assert result.exit_code == 2
    assert message in result.output and "Traceback" not in result.output
    assert len([line for line in result.output.splitlines() if line.startswith("mavcal: error")]) == 1


def test_repeated_measurements_give_the_noise_floor_and_keep_dense_small_orders():
    """Many small real orders fool a floor read from the residual spectrum; a second
    measurement of the same angles tells signal (repeats) from noise (does not). From one
    measurement alone the cross-validated broadband stage still keeps most of them, and both
    models predict their own error against the truth within 35 %."""
    rng = np.random.default_rng(9)
    dense = {**TRUTH, **{k: (0.0002, float(rng.uniform(-3, 3))) for k in range(30, 80) if k not in TRUTH}}
    first = hold_waveform(truth=dense, uniform=True, seed=21, noise=0.001)
    second = hold_waveform(truth=dense, uniform=True, seed=22, noise=0.001)
    single = analyze([first], slots=12, poles=14)
    repeated = fit_waveforms([first, second], slots=12, poles=14)
    assert single.model.quality["noise"]["source"] == "residual spectrum"
    assert repeated.quality["noise"]["source"] == "repeat points"
    assert repeated.quality["noise"]["per_point_sigma"]["repeat_points"] == pytest.approx(0.001, rel=0.1)
    assert len(repeated.harmonics) > len(single.selection.orders) + 10
    assert relative_error(repeated, dense) < relative_error(single.model, dense)
    # the selection alone misses the small orders; the broadband stage recovers most of them
    selection_only = dataclasses.replace(single.model, harmonics=[h for h in single.model.harmonics
                                                                  if h.order in single.selection.orders])
    assert relative_error(single.model, dense) < 0.6 * relative_error(selection_only, dense)
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    for model in (single.model, repeated):
        actual = np.sqrt(np.mean((model.evaluate(theta) - cogging(theta, dense)) ** 2))
        assert model.quality["remaining_ripple_rms_predicted"] == pytest.approx(actual, rel=0.35)
        low, high = model.quality["remaining_ripple_rms_interval"]
        assert low <= model.quality["remaining_ripple_rms_predicted"] <= high


def test_fit_warns_when_the_spectrum_does_not_fit_the_profile(tmp_path):
    """A 12N14P recording fitted with a 9N12P profile: its strongest order (84) is not one 9N12P predicts."""
    from click.testing import CliRunner

    from mavcal.cli import cli

    from .conftest import FIXTURES

    csv = FIXTURES / "csv" / "hold_both.csv"
    runs = {name: CliRunner().invoke(cli, ["fit", str(csv), "--profile", name, "-o", str(tmp_path / f"{name}.json"),
                                           "-q"]) for name in ("drone1306", "gbm2804")}
    assert runs["drone1306"].exit_code == 0 and "the measured cogging peaks at order 84" in runs["drone1306"].output
    assert runs["gbm2804"].exit_code == 0 and "peaks at order" not in runs["gbm2804"].output


def test_angles_that_round_to_a_full_turn_are_one_angle_and_the_grid_keeps_no_empty_cell():
    """A map whose last angle rounds to 2*pi (the same angle as 0) and that misses one grid point:
    the sampling sees the gap, and the fit neither fails nor invents a value there."""
    n = 512
    angle = np.arange(n) * 2 * math.pi / n
    angle = np.delete(angle, 300)
    angle = np.append(angle, 2 * math.pi - 1e-13)  # 0 again, after rounding
    rng = np.random.default_rng(5)
    effort = cogging(angle) + rng.normal(0, 0.0005, angle.size)
    w = Waveform(angle_rad=angle, direction=np.ones(angle.size, dtype=np.int8), effort=effort, effort_unit="A",
                 kind="hold", source="gap")
    result = analyze([w], slots=12, poles=14)
    assert result.sampling.n_distinct == n - 1 and result.sampling.uniform_points is None
    assert relative_error(result.model) < 0.05


def test_millions_of_points_are_binned_and_fit_as_well():
    """A torque-sensor log with far more points than angles matter: binned per direction, said so,
    and the model as good as from fewer points."""
    many = hold_waveform(n=70000, noise=0.002, seed=8)
    result = analyze([many], slots=12, poles=14)
    assert len(result.points) <= 2 * 16384
    assert any("points averaged into" in note for note in result.model.warnings)
    assert relative_error(result.model) < 0.01


def test_a_flat_map_gives_an_empty_model():
    """Equal values everywhere: rounding is not signal (it used to keep 2000 orders of it, slowly)."""
    n = 4096
    w = Waveform(angle_rad=np.arange(n) * 2 * math.pi / n, direction=np.ones(n, dtype=np.int8), effort=np.full(n, 0.5),
                 effort_unit="A", kind="hold", source="flat")
    model = analyze([w]).model
    assert model.harmonics == [] and "the model is empty" in " ".join(model.warnings)


def test_high_slot_and_pole_multiples_need_family_evidence():
    """Pure noise around a 9N12P cogging: the few hundred higher slot and pole multiples up to
    order 511 are tested as a family, so none of them turns up (tested one by one at 1e-3, about
    one fit in four would keep one), while the firmly predicted orders are still found."""
    truth = {36: (0.02, 0.3), 72: (0.006, -1.0), 9: (0.002, 0.5)}
    high = set()
    for seed in range(12):
        w = hold_waveform(n=1024, truth=truth, uniform=True, seed=seed, noise=0.002)
        orders = set(analyze([w], slots=9, poles=12, max_order=511).selection.orders)
        assert {36, 72, 9} <= orders
        high |= {k for k in orders if k > 36 and k % 36 and (k % 9 == 0 or k % 12 == 0)}
    assert not high


@pytest.mark.parametrize(("points", "warned"), [(256, True), (65536, False)])
def test_a_large_residual_is_warned_about_when_it_leaves_the_model_uncertain(points, warned):
    """Per-point noise of 80 % of the cogging RMS: with 256 points the model is uncertain and
    the warning says why; with 65536 (a sweep's fine bins) it averages out and nothing is said."""
    rng = np.random.default_rng(4)
    theta = 2 * np.pi * np.arange(points) / points
    cogging = 0.05 * np.cos(12 * theta + 0.4) + 0.02 * np.cos(24 * theta)
    effort = cogging + 0.8 * np.std(cogging) * rng.standard_normal(points)
    model = analyze([Waveform(theta, np.ones(points, np.int8), effort, "A", "map", "noisy")], max_order=64).model
    assert any(w.startswith("residual RMS is") for w in model.warnings) == warned


@pytest.mark.parametrize("carrier", [0.0, 0.004])
def test_an_eccentricity_sideband_needs_its_carrier(carrier):
    """Order 503 (sideband of 504 = 6 x LCM(12, 14)) at 4.2 times its noise floor: enough for a
    firm prediction tested alone (p < 1e-3), not for the family test of sidebands without a
    carrier. An encoder eccentricity makes it from 504's cogging, so beside a strong 504 it is
    kept, and alone it is noise (a sweep of arm5208 unit 0 kept such an order at 4.1 floors:
    three quarters of its model error)."""
    n, noise = 2048, 0.0005
    truth = dict(TRUTH)
    truth[503] = (3.9 * noise * math.sqrt(2 / (2 * n)), 1.0)  # 3.9 x the Rayleigh scale of its noise
    if carrier:
        truth[504] = (carrier, 0.3)
    result = analyze([hold_waveform(n=n, noise=noise, uniform=True, truth=truth, seed=0)], slots=12, poles=14,
                     max_order=512)
    assert (503 in result.selection.orders) == bool(carrier)
    assert (504 in result.selection.orders) == bool(carrier)


@pytest.mark.parametrize("seed", [0, 1])
def test_holds_with_one_bad_point_keep_the_small_orders_their_grid_resolves(seed):
    """Holds at 1024 angles per direction of a motor with small orders up to 300, one hold marked
    bad: each direction resolves a few orders less than the two together (500 of 502), and the
    cells that averaged both fell to 512 (a bin count of 2047 // 2), which resolve only to 255:
    2.5x least squares on the true orders. Each direction's own coefficients keep the model
    within 1.2x of it."""
    rng = np.random.default_rng(4)
    dense = {**TRUTH, **{k: (float(0.002 * (k / 30.0) ** -1.0 * rng.rayleigh(1.0)), float(rng.uniform(-3, 3)))
                         for k in range(2, 301) if k not in TRUTH}}
    n = 1024
    noise = np.random.default_rng(seed)
    angle, direction, effort = [], [], []
    for d in (1, -1):
        a = (np.arange(n) + 0.5) * 2 * math.pi / n + noise.normal(0, 0.01 * 2 * math.pi / n, n)
        angle.append(a)
        direction.append(np.full(n, d, dtype=np.int8))
        effort.append(cogging(a, dense) + d * 0.004 + noise.normal(0, 0.002, n))
    keep = np.arange(2 * n) != 300  # one hold marked bad
    angle, direction, effort = (np.concatenate(x)[keep] for x in (angle, direction, effort))
    w = Waveform(angle, direction, effort, "A", "hold", "one bad hold")
    model = analyze([w], slots=12, poles=14).model
    assert model.quality["broadband"]["cells"] == 0  # each direction's coefficients
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    true = cogging(theta, dense)
    orders = sorted(dense)
    columns = [np.ones_like(angle), direction.astype(float)]
    for k in orders:
        columns += [np.cos(k * angle), np.sin(k * angle)]
    coef, *_ = np.linalg.lstsq(np.stack(columns, 1), effort, rcond=None)
    oracle = sum(coef[2 + 2 * i] * np.cos(k * theta) + coef[3 + 2 * i] * np.sin(k * theta) for i, k in enumerate(orders))
    error = np.sqrt(np.mean((model.evaluate(theta) - true) ** 2))
    assert error < 1.2 * np.sqrt(np.mean((oracle - true) ** 2))


def test_inputs_of_other_profiles_are_refused_and_of_other_devices_said(run_cli, tmp_path):
    """Two recordings of different profiles would be corrected and fitted with the first one's inertia,
    Kt and orders: refused, unless --profile says to take them as one motor. Two units of one profile
    are two motors: fitted together, with a warning naming both serials."""
    paths = {}
    for name, url in (("gbm0", "sim://gbm2804?unit=0"), ("gbm1", "sim://gbm2804?unit=1"),
                      ("drone", "sim://drone1306?unit=0")):
        paths[name] = tmp_path / f"{name}.mcap"
        result = run_cli("collect", "--device", url, "--points", "64", "-o", paths[name], "--quiet")
        assert result.exit_code == 0, result.output
    result = run_cli("fit", paths["gbm0"], paths["drone"], "-o", tmp_path / "m.json")
    assert result.exit_code == 2 and "were recorded with different profiles (gbm2804, drone1306)" in result.output
    assert not (tmp_path / "m.json").exists()
    result = run_cli("fit", paths["gbm0"], paths["gbm1"], "-o", tmp_path / "m.json")
    assert result.exit_code == 0, result.output
    assert "the inputs come from 2 devices (SIM-GBM2804-00000, SIM-GBM2804-00001)" in result.output
    result = run_cli("fit", paths["gbm0"], paths["gbm0"], "-o", tmp_path / "same.json")
    assert result.exit_code == 0 and "devices" not in result.output
