"""The sidebands of the cogging current (mavcal.analysis.sidebands), the drive's torque-per-amp
ripple's and an eccentric encoder's: the design's algebra, that one ratio per ripple multiple is
found where it is and left out where it is not, that its stated error is the error it makes, and
the fit that uses it."""

from __future__ import annotations

import json
import math

import numpy as np

from mavcal.analysis.sidebands import fit_sidebands, sideband_design

N = 4096  # points of the synthetic maps
THETA = np.arange(N) * 2 * math.pi / N
# a 24N22P motor: LCM 264, 11 pole pairs
CARRIERS = {264: 0.8 * np.exp(0.4j), 528: 0.25 * np.exp(-1.1j), 24: 0.12 * np.exp(2.0j), 22: 0.1 * np.exp(-0.3j)}
SHIFTS = (66, 132)  # 6 and 12 x 11 pole pairs
TOP = 800


def _waveform(coefficients: dict[int, complex]) -> np.ndarray:
    return sum(np.real(c * np.exp(1j * k * THETA)) for k, c in coefficients.items())


def _coefficients(values: np.ndarray, top: int) -> np.ndarray:
    return (2.0 * np.fft.rfft(values) / values.size)[: top + 1]


def _rippled(r6: float, phi6: float, r12: float, phi12: float) -> np.ndarray:
    """The current that holds the carriers' torque when Kt ripples by r6, r12 at 6 and 12 x pole pairs."""
    kt = 1.0 + r6 * np.cos(66 * THETA + phi6) + r12 * np.cos(132 * THETA + phi12)
    return _waveform(CARRIERS) / kt


def test_design_maps_a_ratio_to_every_sideband_both_sides_of_low_carriers():
    """q at shift s turns carrier c at k into q c at k + s, conj(q) c at k - s and q conj(c) at s - k:
    the spectrum of the carrier waveform times 2 Re(q e^{is angle}), order by order."""
    q = (0.013 - 0.007j, -0.004 + 0.002j)
    modulated = _waveform(CARRIERS) * (2 * np.real(q[0] * np.exp(1j * 66 * THETA)) + 2 * np.real(q[1] * np.exp(1j * 132 * THETA)))
    orders, design = sideband_design(CARRIERS, SHIFTS, TOP, exclude=set(CARRIERS))
    predicted = design @ np.array([q[0].real, q[0].imag, q[1].real, q[1].imag])
    actual = _coefficients(modulated, TOP)
    # 66 - 24 and 66 - 22 are low-side (k < s); 264 - 132 = 132 is the shift itself, not a sideband
    assert {198, 330, 396, 462, 594, 660, 42, 44, 90, 88, 108, 110, 156, 154} <= set(orders.tolist())
    assert not {66, 132} & set(orders.tolist()) and not set(CARRIERS) & set(orders.tolist())
    np.testing.assert_allclose(predicted, actual[orders], atol=1e-12)
    others = np.setdiff1d(np.arange(1, TOP + 1), np.r_[orders, list(CARRIERS), 66, 132])
    assert np.max(np.abs(actual[others])) < 1e-12  # the design names every order the product reaches


def test_an_angle_errors_design_is_the_carriers_slope_times_the_error():
    """Flagged as an angle error, q at shift 1 is the error ``2 Im(q e^{i angle})`` [rad] in the
    angle: to first order the carriers' slope times it, ``k q c`` at k + 1 and ``-k conj(q) c``
    at k - 1; and a map read through an encoder eccentric by e holds q = -(e / 2) e^{i phi}."""
    q = 0.004 - 0.009j
    error = 2 * np.imag(q * np.exp(1j * THETA))
    slope = sum(np.real(1j * k * c * np.exp(1j * k * THETA)) for k, c in CARRIERS.items())
    orders, design = sideband_design(CARRIERS, (1,), TOP, exclude=set(CARRIERS), angle_error=(True,))
    actual = _coefficients(error * slope, TOP)
    np.testing.assert_allclose(design @ np.array([q.real, q.imag]), actual[orders], atol=1e-12)
    assert set(orders.tolist()) == {k + d for k in CARRIERS for d in (-1, 1)}
    e, phi = 2e-5, 0.7  # small: the second order, (k e)^2, is below the tolerance
    read = _waveform(CARRIERS)  # the map at the encoder's reading holds the cogging at the true angle
    true_angle = THETA - e * np.sin(THETA + phi)
    mapped = sum(np.real(c * np.exp(1j * k * true_angle)) for k, c in CARRIERS.items())
    q = -(e / 2) * np.exp(1j * phi)
    np.testing.assert_allclose(design @ np.array([q.real, q.imag]), _coefficients(mapped - read, TOP)[orders],
                               atol=2e-5 * np.max(np.abs(design @ np.array([q.real, q.imag]))))


def _trials(r6: float, r12: float, count: int = 40, seed: int = 3):
    """``count`` noisy residuals of a drive whose torque per amp ripples by r6 and r12 (random
    phases), each fitted: (fit, truth coefficients) per trial."""
    rng = np.random.default_rng(seed)
    sigma = 0.002  # Rayleigh scale of the coefficients' noise
    floor = np.full(TOP + 1, sigma)
    for _ in range(count):
        phi6, phi12 = rng.uniform(-math.pi, math.pi, 2)
        truth = _coefficients(_rippled(r6, phi6, r12, phi12), TOP)
        residual = truth + sigma * (rng.standard_normal(TOP + 1) + 1j * rng.standard_normal(TOP + 1))
        residual[list(CARRIERS)] = 0.0  # what the selected orders leave: their carriers fitted
        yield fit_sidebands(residual, floor, {k: truth[k] for k in CARRIERS}, SHIFTS, exclude=set(CARRIERS)), truth


def test_ripple_below_every_sidebands_threshold_is_found_jointly():
    """At 3 % ripple the largest sidebands are 6 sigma, most far less: one ratio per multiple is
    found within its stated noise, the sidebands' error falls to a tenth of what leaving them
    out costs, and it is what the error part states."""
    found, left_out, made, stated = [], [], [], []
    for s, truth in _trials(0.03, 0.03):
        assert np.all(s.weight > 0.7)
        found += list(np.abs(s.kt_ripple_fraction - 0.03) < 3 * 2 * s.ratio_noise_rms)
        left_out.append(np.sum(np.abs(truth[s.orders]) ** 2) / 2)
        made.append(np.sum(np.abs(truth[s.orders] - s.coefficients) ** 2) / 2)
        stated.append(s.error_part.mean_square)
    assert np.mean(found) >= 0.95
    assert np.mean(made) < 0.1 * np.mean(left_out)
    assert 0.7 < np.mean(made) / np.mean(stated) < 1.4


def test_weak_ripple_costs_no_more_than_leaving_it_out():
    """At 1 % (2 sigma at the largest sideband) a ratio is kept only where its evidence passes;
    on average the sidebands' error is then below what leaving them out costs."""
    left_out, made = [], []
    for s, truth in _trials(0.01, 0.005):
        left_out.append(np.sum(np.abs(truth[s.orders]) ** 2) / 2)
        made.append(np.sum(np.abs(truth[s.orders] - s.coefficients) ** 2) / 2)
    assert np.mean(made) < 0.9 * np.mean(left_out)


def test_no_ripple_is_mostly_left_alone_and_its_error_stated():
    """Without torque ripple or encoder eccentricity a ratio is kept about as often as noise alone
    passes selection's false-alarm rate (1e-3), and its error part is then 0: nothing is added."""
    rng = np.random.default_rng(11)
    sigma = 0.004
    floor = np.full(TOP + 1, sigma)
    truth = _coefficients(_waveform(CARRIERS), TOP)
    kept = 0
    for _ in range(400):
        residual = sigma * (rng.standard_normal(TOP + 1) + 1j * rng.standard_normal(TOP + 1))
        residual[0] = 0.0
        residual[list(CARRIERS)] = 0.0
        s = fit_sidebands(residual, floor, {k: truth[k] for k in CARRIERS}, (*SHIFTS, 1), exclude=set(CARRIERS),
                          angle_error=(False, False, True))
        if np.any(s.weight > 0):
            kept += 1
        else:
            assert not np.any(s.coefficients) and s.error_part.mean_square == 0
    assert kept <= 4  # 400 x 3 ratios x 1e-3 = 1.2


def _fitted_maps(run_cli, tmp_path, truth: np.ndarray, carriers: dict[int, complex], noise: float, slots: int,
                 poles: int, seeds: int = 3):
    """``truth`` plus ``noise`` (seeded), fitted by ``mavcal fit`` once per seed: per fit the CLI's
    result, the sideband stage's ratios (``quality.sidebands.shifts``) and the share of the
    sideband content (truth minus the bare ``carriers``) the model leaves, in power."""
    from mavcal.model import CoggingModel

    content = _coefficients(truth - truth.mean(), TOP) - _coefficients(_waveform(carriers), TOP)
    sidebands = np.flatnonzero(np.abs(content) > 1e-6)
    sidebands = sidebands[~np.isin(sidebands, list(carriers))]
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        np.save(tmp_path / "map.npy", truth + noise * rng.standard_normal(N))
        result = run_cli("fit", tmp_path / "map.npy", "--cpr", N, "--slots", slots, "--poles", poles,
                         "-o", tmp_path / "m.json")
        assert result.exit_code == 0, result.output
        shifts = json.loads((tmp_path / "m.json").read_text())["quality"]["sidebands"]["shifts"]
        fitted = CoggingModel.load(tmp_path / "m.json").evaluate(THETA)
        error = _coefficients(fitted - fitted.mean(), TOP) - _coefficients(truth - truth.mean(), TOP)
        yield result, shifts, np.sum(np.abs(error[sidebands]) ** 2) / np.sum(np.abs(content[sidebands]) ** 2)


def test_fit_models_the_sidebands_of_a_rippled_map_and_reports_the_ripple(run_cli, tmp_path):
    """Through ``mavcal fit``: 24N22P maps whose drive's torque per amp ripples 2.5 % at 6 x
    electrical, noisy enough that the main order's sidebands are 3-4 sigma (selection keeps one
    now and then) and the rest less. The fit says so within its error, and its model is far
    closer to the truth at the sidebands than their own size."""
    left = []
    rippled = _rippled(0.025, 0.7, 0.0, 0.0)
    for result, shifts, share in _fitted_maps(run_cli, tmp_path, rippled, CARRIERS, 0.08, 24, 22):
        six = shifts[0]
        assert six["order_shift"] == 66 and six["weight"] > 0.5
        assert abs(six["kt_ripple_fraction"] - 0.025) < 3 * six["kt_ripple_stderr"]
        assert "torque per amp ripples" in result.output and "at order 66" in result.output
        left.append(share)
    assert np.mean(left) < 0.35
    report = run_cli("report", tmp_path / "m.json", "-o", tmp_path / "report.md")
    assert report.exit_code == 0, report.output
    row = next(line for line in (tmp_path / "report.md").read_text().splitlines() if "Drive torque-per-amp ripple" in line)
    assert f"{100 * six['kt_ripple_fraction']:.3g}% +/- {100 * six['kt_ripple_stderr']:.3g}%" in row and "at order 66" in row


def _order(values: np.ndarray, k: int) -> complex:
    return complex(_coefficients(values - values.mean(), k)[k])


def test_one_direction_maps_leave_the_ripple_on_the_friction_current_out(run_cli, tmp_path):
    """A one-direction map's effort holds friction too: ``(cogging + friction) / Kt(angle)``, and
    the friction current times the 3 % ripple at 6 x electrical is content at order 66 that is
    not cogging (0.6 A x 3 % = 18 mA, twenty times its noise). The fitted ratio takes it out of
    the model, which then holds what the cogging current has at 66 (almost nothing) within the
    error it states for the order, and says so; both directions average it away without that
    step, and their note does not claim it."""
    from mavcal.model import CoggingModel

    phi, friction = 0.7, 0.6  # [A] at Kt = 1 Nm/A
    kt = 1.0 + 0.03 * np.cos(66 * THETA + phi)
    truth = _waveform(CARRIERS) / kt
    leaked = abs(_order((_waveform(CARRIERS) + friction) / kt, 66) - _order(truth, 66))
    assert leaked > 0.017
    made, stated = [], []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        forward = (_waveform(CARRIERS) + friction) / kt + 0.04 * rng.standard_normal(N)
        np.save(tmp_path / "map.npy", forward)
        result = run_cli("fit", tmp_path / "map.npy", "--cpr", N, "--slots", 24, "--poles", 22,
                         "-o", tmp_path / "m.json")
        assert result.exit_code == 0, result.output
        assert "friction current" in result.output and "at order 66" in result.output
        model = CoggingModel.load(tmp_path / "m.json")
        made.append(abs(_order(model.evaluate(THETA), 66) - _order(truth, 66)))
        assert made[-1] < 0.6 * leaked
        stderr = next(h.amplitude_stderr for h in model.harmonics if h.order == 66)
        stated.append(2 * stderr**2)  # E|error|^2 of the complex coefficient

        if seed < 2:
            backward = (_waveform(CARRIERS) - friction) / kt + 0.04 * rng.standard_normal(N)
            rows = ["angle_rad,direction,effort"] + [f"{a:.17g},{d},{e:.17g}"
                                                     for d, values in ((1, forward), (-1, backward))
                                                     for a, e in zip(THETA, values)]
            (tmp_path / "both.csv").write_text("\n".join(rows) + "\n")
            result = run_cli("fit", tmp_path / "both.csv", "--slots", 24, "--poles", 22, "-o", tmp_path / "b.json")
            assert result.exit_code == 0, result.output
            assert "friction current" not in result.output
            fitted = CoggingModel.load(tmp_path / "b.json").evaluate(THETA)
            assert abs(_order(fitted, 66) - _order(truth, 66)) < 0.25 * leaked
    assert np.mean(made) < 0.4 * leaked
    assert 0.4 < np.mean(np.square(made)) / np.mean(stated) < 2.5


# a 9N12P motor (LCM 36) whose stronger carriers' eccentricity sidebands selection keeps on their
# own and whose weaker ones (108 to 180: 2.4-2.9 sigma each at 3 mrad) it does not
ECCENTRIC = {36: 1.0 * np.exp(0.3j), 72: 0.35 * np.exp(-1.0j), 108: 0.12 * np.exp(2.2j), 144: 0.08 * np.exp(-0.4j),
             180: 0.06 * np.exp(1.1j), 9: 0.3 * np.exp(0.9j), 12: 0.2 * np.exp(-2.5j), 18: 0.12 * np.exp(1.4j)}


def test_fit_models_an_eccentric_encoders_sidebands_and_reports_it(run_cli, tmp_path):
    """Through ``mavcal fit``: maps read through an encoder eccentric by 3 mrad, noisy enough that
    only the strongest carriers' sidebands pass selection alone. The fit reads the eccentricity
    within its error and models the sidebands left out: of their content it leaves a tenth or less
    (about a fifth without the eccentricity's ratio: what selection keeps alone)."""
    e, phi = 0.003, 0.7
    true_angle = THETA - e * np.sin(THETA + phi)
    truth = sum(np.real(c * np.exp(1j * k * true_angle)) for k, c in ECCENTRIC.items())
    left = []
    for result, shifts, share in _fitted_maps(run_cli, tmp_path, truth, ECCENTRIC, 0.3, 9, 12):
        found = next(s for s in shifts if s["order_shift"] == 1)
        assert found["cause"] == "encoder eccentricity" and found["weight"] > 0.5
        assert abs(found["angle_error_rad"] - e) < 3 * found["angle_error_stderr_rad"]
        assert "an eccentric encoder puts at orders +- 1 modelled" in result.output
        left.append(share)
    assert np.mean(left) < 0.12
    report = run_cli("report", tmp_path / "m.json", "-o", tmp_path / "report.md")
    assert report.exit_code == 0, report.output
    assert any("Encoder eccentricity" in line and "first-order angle error" in line
               for line in (tmp_path / "report.md").read_text().splitlines())
