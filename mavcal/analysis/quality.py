"""How far to trust a cogging model: quality figures and warnings, from the data themselves.

Every figure is in the model's effort unit. The noise floor comes from repeated
measurements when the data hold them, else from the residual spectrum (it sees everything the
model does not explain); the spread inside each hold and the forward/backward disagreement
are reported beside it as cross-checks.
The ripple predicted to remain after compensation is the structure the model leaves out
(residual spectrum power above the noise floor) plus the model's own uncertainty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import CoggingModel
from ..profiles import Profile
from .broadband import Broadband
from .friction import FrictionCurve
from .interval import ErrorPart, rms_interval
from .points import REPEAT_TOLERANCE, Points
from .selection import Selection, residual
from .sidebands import Sidebands
from .spectrum import Sampling, amplitude_spectrum, harmonic_coefficients, noise_floor
from .speed import SpeedRipple

BIG_RESIDUAL = 0.5  # residual RMS / cogging RMS above which the model may not explain the data ...
# ... said when the model's predicted error is also above this share of the cogging RMS: a sweep's
# per-sample noise is large in its fine angle bins and averages out over the revolution
UNCERTAIN_MODEL = 0.05
STRUCTURE_LEFT = 0.10  # unmodelled RMS / cogging RMS above which orders are missing
MIN_COVERAGE = 0.95  # fraction of a revolution below which the map is partial
TEMPERATURE_DRIFT_C = 5.0  # temperature range during a run that changes cogging noticeably
POINTS_PER_PERIOD = 4  # distinct angles per period of the highest kept order, recommended
MIN_DISTINCT = 32  # distinct angles below which any model is a rough one


@dataclass(frozen=True)
class Reference:
    """The effort the torque ripple ratio is relative to (the profile's rated current)."""

    effort: float | None
    what: str


def rated_effort(profile: Profile | None, effort_unit: str) -> Reference:
    """The torque ripple ratio's reference: the profile's current limit, in ``effort_unit``
    (A as it is, Nm through Kt); unknown without a profile or for other units (duty)."""
    if profile is None:
        return Reference(None, "no profile: rated effort unknown")
    if effort_unit == "A":
        return Reference(profile.limits.current_a, "profile current limit")
    if effort_unit == "Nm" and profile.motor.kt_nm_per_a:  # Kt is optional in a real motor's profile
        return Reference(profile.limits.current_a * profile.motor.kt_nm_per_a, "profile current limit x Kt")
    return Reference(None, f"rated effort in {effort_unit} unknown")


def _rms(x: np.ndarray, w: np.ndarray | None = None) -> float:
    w = np.ones_like(x) if w is None else w
    return float(np.sqrt(np.sum(w * x**2) / np.sum(w)))


def _order_mean_squares(model: CoggingModel, orders: set[int]) -> list[float]:
    """Each of ``orders``' expected squared error / 2 [effort unit^2], from its standard errors."""
    return [(h.amplitude_stderr**2 + (h.amplitude * h.phase_stderr_rad) ** 2) / 2.0 for h in model.harmonics
            if h.order in orders and np.isfinite(h.amplitude_stderr) and np.isfinite(h.phase_stderr_rad)]


def _selected_part(per_order: list[float], rms: float) -> ErrorPart:
    """The selected orders' error, ``rms`` in all, as independent orders shared out as their
    standard errors' ``per_order`` mean squares are (``rms`` also holds the speed probe's errors
    at the orders not selected)."""
    part = ErrorPart.orders(per_order)
    scale = rms**2 / part.mean_square if part.mean_square > 0 else 0.0
    return ErrorPart(rms**2, part.variance * scale**2)


def _structure_left(spectrum: np.ndarray, selection: Selection) -> float:
    """RMS [effort unit] of a residual amplitude ``spectrum``'s power above the floor at the orders
    selection left out (E[A^2] = 2 s^2 for a no-signal order): the structure the model leaves out."""
    free = np.array([k for k in range(1, selection.searched_order + 1) if k not in selection.orders], dtype=int)
    excess = float(np.sum(spectrum[free] ** 2 - 2.0 * selection.floor[free] ** 2) / 2.0) if free.size else 0.0
    return math.sqrt(max(0.0, excess))


def noise_estimates(points: Points, sampling: Sampling, selection: Selection, friction: FrictionCurve | None) -> dict:
    """Per-point noise sigma [effort unit] from each source the data offer."""
    w = points.weights()
    n_eff = float(w.sum() ** 2 / np.sum(w**2))
    free = [k for k in range(1, selection.searched_order + 1) if k not in selection.orders]
    floor_median = float(np.median(selection.floor[free])) if free else float("nan")
    residual_floor = noise_floor(selection.residual_spectrum, exclude=set(selection.orders))
    out = {"residual_spectrum": float(np.median(residual_floor[free])) * math.sqrt(n_eff / 2.0) if free else None}
    if np.isfinite(points.hold_sem).any():
        out["within_hold"] = float(np.sqrt(np.nanmean(points.hold_sem**2)))
    i, j = points.repeat_pairs(REPEAT_TOLERANCE * sampling.spacing_rad)
    if i.size >= 2:
        out["repeat_points"] = float(np.std(points.effort[i] - points.effort[j]) / math.sqrt(2.0))
    if friction is not None and np.isfinite(friction.noise_sigma):
        out["forward_backward"] = friction.noise_sigma
    return {"per_point_sigma": out, "harmonic_floor_median": floor_median if free else None,
            "source": selection.noise_source}


def correction_uncertainty(points: Points, orders) -> float:
    """RMS [effort unit] of the error the corrections made to the points may leave in the
    selected ``orders``: ``points.correction_stderr`` (a sweep's inertial and drag effort times
    its constants' 1-sigma tolerances; a hold's drift-law change times the law's uncertainty)
    in the direction average at those orders. One such error is shared by every point, so it
    does not average out, and the direction average keeps what is common to both directions.
    gbm2804 sweeps: the inertial term is 6-10 % of the cogging at order 84, and a unit whose Kt
    is 5 % off the profile's reads that order 0.34 % low."""
    stderr = points.correction_stderr
    if stderr is None or not np.any(stderr) or not len(orders):
        return 0.0
    sides = [points.direction == d for d in (1, -1) if (points.direction == d).any()]
    mean = sum(harmonic_coefficients(points.angle_rad[s], stderr[s], int(max(orders))) for s in sides) / len(sides)
    return math.sqrt(float(np.sum(np.abs(mean[np.asarray(orders, dtype=np.int64)]) ** 2)) / 2.0)


def delay_uncertainty(points: Points, model: CoggingModel) -> float:
    """RMS [effort unit] of the error the current loop's delay may leave in ``model``: a sweep's
    effort at angle θ is the torque at θ + lag (``points.lag_rad``), an error of lag times the
    cogging's slope. The direction average holds the directions' mean lag, which cancels with
    both at one speed (the forward/backward offset then measures and corrects what is left,
    :func:`.friction.direction_offset`); with one direction it does not, and nothing in the data
    tells that shift from the cogging. Not corrected: on the simulator's forward sweeps it is the
    main error of gbm2804 (50-80 urad at order 84), but joint24n22p's error holds a shift of the
    opposite sign, and correcting makes it 1-10 % worse (units 0-5)."""
    if points.lag_rad is None or not np.any(points.lag_rad):
        return 0.0
    lag = np.mean([points.lag_rad[points.direction == d].mean() for d in (1, -1) if (points.direction == d).any()])
    slope_rms = math.sqrt(sum((h.order * h.amplitude) ** 2 for h in model.harmonics) / 2.0)
    return abs(float(lag)) * slope_rms


def figures(points: Points, sampling: Sampling, selection: Selection, model: CoggingModel,
            friction: FrictionCurve | None, reference: Reference, broadband: Broadband | None = None,
            ripple: SpeedRipple | None = None, sidebands: Sidebands | None = None) -> dict:
    """The quality section of the model file. With a broadband stage the predicted remaining
    ripple is its cross-validated error (held-out error minus held-out noise) combined with the
    selected orders' own uncertainty; without, the structure the residual spectrum shows above
    its floor plus that uncertainty. ``ripple``: the speed probe's corrections (:mod:`.speed`),
    whose errors are part of that uncertainty (at the selected orders their standard errors
    hold them already), as is the error the corrections made to the points may leave
    (:func:`correction_uncertainty`, :func:`delay_uncertainty`); ``sidebands``: the sideband stage
    (:mod:`.sidebands`), whose error is part of it where no broadband stage measures it."""
    fit = selection.fit
    correction_rms = math.hypot(correction_uncertainty(points, selection.orders), delay_uncertainty(points, model))
    w = points.weights()
    grid = np.linspace(0.0, 2 * math.pi, max(4096, 16 * (selection.searched_order + 1)), endpoint=False)
    cogging = model.evaluate(grid)
    cogging_rms = model.rms()
    cogging_p2p = float(cogging.max() - cogging.min()) if model.harmonics else 0.0
    resid = residual(points, fit)
    for part in (broadband, sidebands):
        if part is not None:
            resid = resid - part.evaluate(points.angle_rad)
    residual_rms = _rms(resid, w)
    selected = {int(k) for k in selection.orders}
    # each probed order's mean square error
    probe = {} if ripple is None else {int(k): float(se) ** 2 for k, se in zip(ripple.orders, ripple.component_stderr)}
    # the selected orders' noise, order by order as their standard errors hold it
    # (:func:`.broadband_stage.noise_stderr`)
    per_order = _order_mean_squares(model, selected)
    model_unc = math.sqrt(sum(per_order))
    model_unc = math.hypot(model_unc, math.sqrt(sum(v for k, v in probe.items() if k not in selected)))
    selected_part = _selected_part(per_order, model_unc)
    # the sideband stage's error, where no broadband stage measures it: the broadband stage's held-out
    # error is that of the residual the sidebands leave at their orders (refitted there where its taper
    # reaches, content left out where not), and counting the ratios' noise as well counted it twice
    # (cm12n14p's sweeps, an eccentricity read at 2 mrad: 0.34 % predicted against 0.12 %)
    sideband_part = sidebands.error_part if sidebands is not None and broadband is None else ErrorPart(0.0, 0.0)
    model_unc = math.sqrt(model_unc**2 + correction_rms**2 + sideband_part.mean_square)
    if broadband is not None:
        unmodelled_rms = broadband.predicted_error_rms
        parts = [*broadband.error_parts, selected_part, ErrorPart.shared(correction_rms)]
        interval = list(rms_interval(parts))
        method = ("cross-validated: held-out error of the broadband stage minus the held-out noise, combined with "
                  "the selected orders' standard errors")
    else:
        # with sidebands modelled, the spectrum of the residual they leave (not counted twice)
        modelled = sidebands is not None and sidebands.orders.size > 0
        spectrum = amplitude_spectrum(points.angle_rad, resid, selection.searched_order, w) if modelled \
            else selection.residual_spectrum
        unmodelled_rms = _structure_left(spectrum, selection)
        interval = None
        method = "structure the residual spectrum shows above its noise floor, combined with the model's standard errors"
    remaining = math.hypot(unmodelled_rms, model_unc)
    sine_p2p = 2.0 * math.sqrt(2.0)
    ratio = None
    if reference.effort:
        ratio = {"reference_effort": reference.effort, "reference": reference.what,
                 "before": cogging_p2p / reference.effort,
                 "after_predicted": remaining * sine_p2p / reference.effort}
    per_direction = {"forward": int((points.direction > 0).sum()), "backward": int((points.direction < 0).sum())}
    temps = points.temperature_c[np.isfinite(points.temperature_c)]
    return {
        "points": len(points),
        "points_per_direction": per_direction,
        "distinct_angles": sampling.n_distinct,
        "uniform_grid_points": sampling.uniform_points,
        "coverage_fraction": sampling.coverage,
        "resolvable_order": sampling.resolvable_order,
        "searched_order": selection.searched_order,
        "cogging_rms": cogging_rms,
        "cogging_p2p": cogging_p2p,
        "residual_rms": residual_rms,
        "residual_fraction": residual_rms / cogging_rms if cogging_rms > 0 else None,
        "noise": noise_estimates(points, sampling, selection, friction),
        "unmodelled_rms": unmodelled_rms,
        "model_uncertainty_rms": model_unc,
        "correction_uncertainty_rms": correction_rms,
        "remaining_ripple_rms_predicted": remaining,
        "remaining_ripple_p2p_predicted": remaining * sine_p2p,
        "remaining_ripple_rms_interval": interval,
        "remaining_ripple_method": method,
        "remaining_ripple_note": "expected RMS of model minus the true waveform; p2p is sine-equivalent "
                                 "(2*sqrt(2)*RMS); table interpolation error not included",
        "ripple_reduction_predicted_percent": 100.0 * (1.0 - remaining / cogging_rms) if cogging_rms > 0 else None,
        "ripple_reduction_predicted_interval_percent": (None if interval is None or cogging_rms <= 0 else
                                                        [100.0 * (1.0 - interval[1] / cogging_rms),
                                                         100.0 * (1.0 - interval[0] / cogging_rms)]),
        "broadband": broadband.as_dict() if broadband is not None else None,
        "torque_ripple_ratio": ratio,
        "orders": [e.as_dict() for e in selection.evidence],
        "unresolvable_orders": sorted(selection.unresolvable),
        "temperature_range_c": float(temps.max() - temps.min()) if temps.size else None,
    }


def warnings_for(points: Points, sampling: Sampling, selection: Selection, quality: dict,
                 magnet_temp_coeff_per_k: float | None) -> list[str]:
    """Plain-language reasons not to trust the model (empty when there are none)."""
    out: list[str] = list(dict.fromkeys(points.notes))
    if not selection.orders:
        out.append("no harmonic stands above the noise floor: the model is empty")
    if not points.both_directions:
        out.append(f"{points.direction_label} data only: friction cannot be separated, the map includes "
                   "the friction bias (its mean was removed) and any lag or approach offset, which two directions "
                   "cancel and the predicted remaining ripple does not count beyond the current loop's delay; "
                   "collect both directions")
    if sampling.n_distinct < MIN_DISTINCT:
        out.append(f"only {sampling.n_distinct} distinct angles: too few points for a trustworthy model")
    elif selection.orders and sampling.n_distinct < POINTS_PER_PERIOD * max(selection.orders):
        top = max(selection.orders)
        out.append(f"{sampling.n_distinct} distinct angles for order {top}: {POINTS_PER_PERIOD * top} or more recommended")
    if sampling.coverage < MIN_COVERAGE:
        holes = ", ".join(f"{math.degrees(a):.0f}-{math.degrees(b):.0f} deg" for a, b in sampling.holes_rad)
        out.append(f"data cover {100 * sampling.coverage:.0f}% of a revolution (no data at {holes}): "
                   "the model is not valid there")
    primary = {k: why for k, why in selection.unresolvable.items() if "sideband" not in why}
    if primary:
        listed = ", ".join(map(str, list(primary)[:8])) + (" ..." if len(primary) > 8 else "")
        key = next((k for k, why in primary.items() if "LCM" in why), next(iter(primary)))
        out.append(f"predicted orders {listed} (and their sidebands) cannot be resolved with "
                   f"{_points_phrase(sampling)}: resolving order {key} ({primary[key]}) needs more than "
                   f"{2 * key} uniform points per revolution (collect --points {_power_of_two(4 * key)} recommended); "
                   "the predicted remaining ripple leaves them out")
    for low, high in sorted(selection.aliases.items()):
        out.append(f"order {low} may be the alias of unresolved order {high}")
    frac = quality.get("residual_fraction")
    cog = quality["cogging_rms"]
    remaining = quality.get("remaining_ripple_rms_predicted")
    if frac is not None and frac > BIG_RESIDUAL and (remaining is None or remaining > UNCERTAIN_MODEL * cog):
        out.append(f"residual RMS is {100 * frac:.0f}% of the cogging RMS: noisy data or friction that varies")
    if cog > 0 and quality["unmodelled_rms"] > STRUCTURE_LEFT * cog:
        out.append(f"structure left in the residual ({100 * quality['unmodelled_rms'] / cog:.0f}% of the cogging RMS): "
                   "orders the model does not include")
    drift = quality.get("temperature_range_c")
    if drift is not None and drift > TEMPERATURE_DRIFT_C:
        effect = ""
        if magnet_temp_coeff_per_k:
            effect = f" (cogging changes by about {abs(200 * magnet_temp_coeff_per_k * drift):.1f}% over it)"
        out.append(f"temperature drifted {drift:.1f} degC during the run{effect}")
    return out


def _points_phrase(sampling: Sampling) -> str:
    if sampling.uniform_points:
        return f"{sampling.uniform_points} points per revolution"
    return f"point spacing {math.degrees(sampling.spacing_rad):.3g} deg"


def _power_of_two(n: int) -> int:
    return 1 << max(0, math.ceil(math.log2(max(1, n))))


def describe(model: CoggingModel) -> list[str]:
    """The model's quality figures as lines for a terminal."""
    q, f, u = model.quality, model.friction, model.effort_unit
    lines = [f"points: {q.get('points')} ({q.get('distinct_angles')} distinct angles, "
             f"{100 * q.get('coverage_fraction', 0):.0f}% coverage), directions: {model.directions}"]
    lines.append(f"cogging: RMS {_g(q.get('cogging_rms'))} {u}, peak-to-peak {_g(q.get('cogging_p2p'))} {u}")
    if f.get("separated"):
        lines.append(f"friction: {_g(f.get('scalar'))} {u} +/- {_g(f.get('scalar_stderr'))} (spread over angle "
                     f"{_g(f.get('spread'))} {u})")
        offset = f.get("angle_offset") or {}
        if offset:
            state = ("corrected" if offset.get("corrected") else
                     "significant, not corrected" if offset.get("significant") else "not significant")
            lines.append(f"forward/backward angle offset: {_g(offset.get('offset_rad'))} rad "
                         f"+/- {_g(offset.get('stderr_rad'))} ({state})")
    else:
        lines.append(f"friction: not separated ({f.get('note', 'one direction only')})")
    lines += [f"hold drift: {line}" for line in hold_drift_lines(f, u)]
    lines.append(f"harmonics kept ({len(model.harmonics)}), searched up to order {q.get('searched_order')}:")
    lines.append(f"  {'order':>5}  {'amplitude':>11}  {'+/- stderr':>10}  {'phase rad':>9}  {'SNR':>7}  why")
    why = {o["order"]: o for o in q.get("orders", [])}
    for h in sorted(model.harmonics, key=lambda h: h.order):
        e = why.get(h.order, {})
        lines.append(f"  {h.order:>5}  {h.amplitude:>11.4g}  {_g(h.amplitude_stderr):>10}  {h.phase_rad:>9.3f}  "
                     f"{_g(e.get('snr'), 4):>7}  {e.get('why', '')}")
    probe = q.get("speed_probe")
    if probe:
        lines.append(f"speed probe at {_g(probe['probe_speed_rad_s'])} rad/s (sweep {_g(probe['speed_rad_s'])} rad/s), "
                     "ripple that grows with speed at 6 and 12 x pole pairs:")
        for o in probe["orders"]:
            done = (f"{_g(o['removed'])} {u} taken out (standstill value kept)" if o["weight"] > 0 else
                    "within the noise, left alone")
            lines.append(f"  order {o['order']}: {_g(o['change'])} {u} change (noise {_g(o['noise_rms'])}): {done}")
        if probe.get("untested_orders"):
            listed = ", ".join(map(str, probe["untested_orders"]))
            lines.append(f"  order(s) {listed} not tested: cogging multiples, where the sweep correction's change "
                         "between the speeds exceeds its noise (sweep slower to test them)")
    lines.append(f"residual: RMS {_g(q.get('residual_rms'))} {u} ({_pct(q.get('residual_fraction'))} of cogging RMS); "
                 f"noise floor {_g((q.get('noise') or {}).get('harmonic_floor_median'))} {u} per harmonic")
    interval = q.get("remaining_ripple_rms_interval")
    within = f", 95 % interval {_g(interval[0])}-{_g(interval[1])} {u}" if interval else ""
    lines.append(f"predicted after compensation: ripple RMS {_g(q.get('remaining_ripple_rms_predicted'))} {u} "
                 f"({_g(q.get('ripple_reduction_predicted_percent'), 3)}% reduction{within})")
    lines += [line for _, line in sideband_lines(q)]
    ratio = q.get("torque_ripple_ratio")
    if ratio:
        lines.append(f"torque ripple ratio (p2p / {ratio['reference']}): {_pct(ratio['before'])} before, "
                     f"{_pct(ratio['after_predicted'])} predicted after")
    return lines


def sideband_lines(quality: dict) -> list[tuple[str, str]]:
    """What the fit's sideband stage kept (:mod:`.sidebands`), one (cause, line) per ratio: the
    drive's torque-per-amp ripple per multiple, the encoder's eccentricity."""
    lines = []
    for s in (quality.get("sidebands") or {}).get("shifts", []):
        if s["weight"] <= 0:
            continue
        if "angle_error_rad" in s:
            # a ratio, not a measurement of the encoder: it models the sidebands selection left out and
            # reads low beside those it kept (gbm2804 unit 1: 0.86 of its 3.47 mrad); characterize measures it
            size = f"{_g(s['angle_error_rad'])} +/- {_g(s['angle_error_stderr_rad'], 2)} rad"
            lines.append(("Encoder eccentricity", f"the sidebands an eccentric encoder puts at orders +- 1 modelled "
                                                  f"where selection left them out (first-order angle error {size})"))
        else:
            size = f"{_pct(s['kt_ripple_fraction'])} +/- {_pct(s['kt_ripple_stderr'])} at order {s['order_shift']}"
            lines.append(("Drive torque-per-amp ripple",
                          f"torque per amp ripples {size}: its sidebands of the cogging modelled"))
    return lines


def hold_drift_lines(friction: dict, unit: str) -> list[str]:
    """What the holds' integrator drift law (:mod:`.hold`) found and did, one line per input."""
    lines = []
    for d in (friction.get("hold_drift") or {}).values():
        law = (f"{_g(d['gain_per_s_per_rad'])} +/- {_g(d['gain_stderr'], 2)} {unit}/s per rad of position error "
               f"({d['holds']} holds)")
        lines.append(f"{law}: each hold taken back to the end of its approach (RMS change {_g(d['correction_rms'])} "
                     f"{unit})" if d["applied"] else f"{law}: does not stand out of its error, holds as measured")
    return lines


def _g(x, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{digits}g}"


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.3g}%"
