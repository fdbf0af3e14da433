"""Waveforms -> cogging model: the analysis ``mavcal fit`` and ``mavcal calibrate`` run.

Steps: combine the inputs (sweeps corrected for inertia and drag), look at how the angles
sample a revolution, select harmonic orders from physics and evidence, measure and correct a
forward/backward angle offset, separate friction, and write down the quality figures,
warnings and provenance. Deterministic: the same inputs give the same model, byte for byte.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..errors import InputError
from ..harmonics import electrical_orders, speed_orders
from ..model import CoggingModel, ModelHarmonic
from ..profiles import Profile, ProfileError, from_document
from ..waveform import Waveform
from . import quality
from .align import align_inputs
from .broadband import Broadband
from .broadband_stage import broadband_stage
from .document import json_ready
from .friction import AngleOffset, FrictionCurve, direction_offset, friction_curve
from .points import Points, build_points
from .replay import less_bias, linear_gain, probe_sampling_change, replay_constants, replayed, sampling_bias
from .selection import Selection, candidate_orders, select_orders, strong_candidates
from .sidebands import ECCENTRICITY, FrictionRipple, Sidebands, fit_sidebands
from .spectrum import Sampling, sampling
from .speed import SpeedRipple, shared_directions, speed_ripple, testable_orders
from .sweep import MotorConstants

OFFSET_MODES = ("auto", "on", "off")
MAX_DATA_DRIVEN_ORDER = 2048  # highest order searched by default without slots and poles
MIN_PHYSICS_ORDER = 512  # with slots and poles: default search cap when 4 x LCM is lower


@dataclass
class FitResult:
    """The model and what it was made from (for reports and comparisons)."""

    model: CoggingModel
    points: Points  # after the angle-offset correction, if any
    sampling: Sampling
    selection: Selection
    friction: FrictionCurve | None
    offset: AngleOffset | None
    broadband: Broadband | None  # the many small orders kept after selection (None: data on no uniform grid)


def profile_of(waveforms: list[Waveform]) -> Profile | None:
    """The motor profile recorded in the first input that has one (mavcal recordings do). Inputs
    recorded with profiles of different names are refused: one profile's inertia, Kt and orders
    would correct and fit the other motor's data."""
    names = {}
    for w in waveforms:
        head = (w.metadata.get("profile") or {}).get("profile")
        if isinstance(head, dict) and head.get("name"):
            names.setdefault(head["name"], w.source)
    if len(names) > 1:
        raise InputError(f"{' and '.join(names.values())} were recorded with different profiles "
                         f"({', '.join(names)}): fit them separately, or give --profile to fit them as one motor")
    for w in waveforms:
        doc = w.metadata.get("profile")
        if doc:
            try:
                return from_document(doc, source=w.source)
            except ProfileError as exc:
                raise InputError(f"{w.source}: recorded profile is invalid ({exc})") from None
    return None


def analyze(waveforms: list[Waveform], *, slots: int | None = None, poles: int | None = None,
            max_order: int | None = None, profile: Profile | None = None,
            offset_correction: str = "auto", align: str = "auto", replay: bool = True) -> FitResult:
    """Fit a cogging model to ``waveforms``. ``slots``/``poles`` override the profile's (given,
    or recorded in the inputs); without either, order selection is purely data-driven.
    ``align``: line several inputs up in angle before combining them (:mod:`.align`).
    ``replay``: take the sampling's bias off a model of boxcar-averaged sweeps (:mod:`.replay`)."""
    if (slots is None) != (poles is None):
        raise InputError("give both --slots and --poles, or neither")
    if slots is not None and (slots < 1 or poles < 2 or poles % 2):
        raise InputError(f"slots must be >= 1 and poles an even number >= 2 (got {slots} slots, {poles} poles)")
    if max_order is not None and max_order < 1:
        raise InputError(f"--max-order must be >= 1 (got {max_order})")
    profile = profile or profile_of(waveforms)
    if slots is None and profile is not None:
        slots, poles = profile.motor.slots, profile.motor.poles
    motor = MotorConstants.from_profile(profile)
    waveforms, alignments = align_inputs(waveforms, align)
    physics = slots is not None
    sweep_order = max_order or (2 * math.lcm(slots, poles) if physics else 256)
    probed = speed_orders(poles, sweep_order) if physics else ()
    points = build_points(waveforms, motor, sweep_order, probe_order=2 * max(probed) if probed else None)
    points.notes.extend(note for a in alignments for note in a.notes(points.frame.cpr))
    serials = dict.fromkeys(s for w in waveforms if (s := (w.metadata.get("device") or {}).get("serial_number")))
    if len(serials) > 1:
        points.notes.append(f"the inputs come from {len(serials)} devices ({', '.join(serials)}): one model of "
                            "several motors fits none of them exactly; fit each on its own (--compare compares two)")
    samp = sampling(points.angle_rad)
    if max_order is None:
        max_order = default_max_order(samp, slots, poles)
    if samp.resolvable_order < 1:
        raise InputError(f"{_names(waveforms)}: the angles do not resolve even order 1")
    candidates = candidate_orders(slots, poles, max_order) if physics else {}
    strong = strong_candidates(slots, poles, candidates) if physics else frozenset()
    selection = select_orders(points, samp, max_order, candidates, strong=strong)
    offset = direction_offset(points, selection.orders)
    corrected = offset is not None and _correct_offset(offset, offset_correction, waveforms)
    if corrected:
        points = points.shifted(offset.offset_rad)
        samp = sampling(points.angle_rad)
        selection = select_orders(points, samp, max_order, candidates, start=selection.orders, strong=strong)
    sidebands = sideband_stage(selection, electrical_orders(poles), probed) if physics else None
    fitted = points if sidebands is None else dataclasses.replace(
        points, effort=points.effort - sidebands.evaluate(points.angle_rad))
    selection, broadband = broadband_stage(fitted, samp, selection, tuple(candidates))
    ripple = None
    if points.probe is not None:
        ripple = _speed_probe(points, waveforms, profile, probed, (slots, poles), sweep_order,
                              offset.offset_rad if corrected else 0.0, selection.orders,
                              _cogging(selection.fit, broadband, sidebands) if replay else None)
        if ripple is not None:
            selection, broadband = take_out(selection, broadband, ripple)
    if sidebands is not None and not points.both_directions:
        held = {int(k) for k in (*selection.fit.orders, *(broadband.orders if broadband is not None else ()))}
        on_friction = sidebands.on_friction(selection.fit.offset, held)
        if on_friction.orders:
            selection, broadband = take_out(selection, broadband, on_friction)
            points.notes.append(on_friction.note(points.effort_unit))
    fit = selection.fit
    curve = friction_curve(points, points.effort - fit.offset - _cogging(fit, broadband, sidebands)(points.angle_rad))
    model = CoggingModel(
        harmonics=model_harmonics(fit, *(part for part in (broadband, sidebands) if part is not None)),
        effort_unit=points.effort_unit,
        frame=points.frame,
        slots=slots,
        poles=poles,
        kt_nm_per_a=profile.motor.kt_nm_per_a if profile else None,
        mean_effort=fit.offset,
        directions=points.direction_label,
    )
    replay_rms = (_replay_bias(model, waveforms, sweep_order, selection.orders, profile, offset_correction)
                  if replay else None)
    model.friction = json_ready(_friction_section(points, selection, curve, offset, corrected))
    if not physics and max_order > samp.resolvable_order:
        points.notes.append(f"orders above {samp.resolvable_order} cannot be resolved with "
                            f"{samp.n_distinct} distinct angles: searched up to {samp.resolvable_order}")
    reference = quality.rated_effort(profile, points.effort_unit)
    model.quality = json_ready(quality.figures(points, samp, selection, model, curve, reference, broadband,
                                               ripple, sidebands))
    model.quality["max_order"] = max_order
    if sidebands is not None:
        model.quality["sidebands"] = json_ready(sidebands.as_dict())
    if replay_rms is not None:
        model.quality["boxcar_replay"] = {
            "correction_rms": replay_rms,
            "method": "the model played through the recording's motion and boxcar and prepared as the recording "
                      "was; what that holds at the model's orders beyond the model taken off them"}
    if ripple is not None:
        model.quality["speed_probe"] = json_ready(ripple.as_dict())
    model.warnings = quality.warnings_for(points, samp, selection, model.quality,
                                          profile.motor.magnet_temp_coeff_per_k if profile else None)
    model.provenance = json_ready(_provenance(waveforms, profile, slots, poles, max_order))
    if alignments:
        model.provenance["alignment"] = [a.as_dict() for a in alignments]
    return FitResult(model, points, samp, selection, curve, offset, broadband)


def _cogging(fit, *parts):
    """The model so far as a function of angle [rad, any shape]: ``fit``'s harmonics and those of
    each further part (broadband, sidebands; None: none)."""
    def evaluate(angle):
        flat = np.ravel(angle)
        total = fit.evaluate(flat) + sum((p.evaluate(flat) for p in parts if p is not None), np.zeros(flat.size))
        return total.reshape(np.shape(angle))
    return evaluate


def _speed_probe(points: Points, waveforms: list[Waveform], profile: Profile | None, probed: tuple[int, ...],
                 motor: tuple[int, int], sweep_order: int, shift_rad: float, selected,
                 model_so_far) -> SpeedRipple | None:
    """The speed probe's comparison (:mod:`.speed`) at the dead-time orders ``probed`` the probe can
    test (``motor``: slots, poles), its change taken after the one the sampling alone makes where the
    inputs are boxcar streams (``model_so_far`` replayed through them, :func:`.replay.probe_sampling_change`;
    None: not replayed); None, with a note, where it can test none."""
    fundamental = math.lcm(*motor)
    ways = shared_directions(points.direction, points.probe.direction)
    tested = testable_orders(probed, ways, fundamental)
    if not ways:
        points.notes.append(f"the speed probe is not used: it ran {points.probe.direction_label} only, the sweep "
                            f"{points.direction_label}")
        return None
    if not tested:
        points.notes.append(f"the speed probe is not used: it ran {points.probe.direction_label} only, and the "
                            f"orders to test ({', '.join(map(str, probed))}) are multiples of LCM{motor}, where one "
                            "direction cannot tell the ripple from the cogging's dynamics; collect both directions")
        return None
    sampled = None if model_so_far is None else probe_sampling_change(
        model_so_far, waveforms, profile, sweep_order, 2 * max(probed), shift_rad, 2 * max(tested))
    return speed_ripple(points.angle_rad, points.direction, points.effort, points.probe.angle_rad,
                        points.probe.direction, points.probe.effort, tested, selected, *points.probe_speeds_rad_s,
                        points.correction_stderr, points.probe.correction_stderr, fundamental, sampled)


def _replay_bias(model: CoggingModel, waveforms: list[Waveform], sweep_order: int, selected: tuple[int, ...],
                 profile: Profile | None, offset_correction: str) -> float | None:
    """Where every input is a boxcar-averaged sweep: the model's harmonics with the sampling's
    bias taken off (:func:`.replay.sampling_bias`: the model replayed through each input's motion
    and boxcar, its points prepared as the inputs' were at ``sweep_order`` and lined up by the
    ``selected`` orders, without the inertial term the replay does not hold), and the RMS of the
    correction [effort unit]; else None and the model as it was."""
    plays = [replayed(w, model.evaluate) if w.kind == "sweep" else None for w in waveforms]
    if not plays or any(p is None for p in plays) or not model.harmonics:
        return None
    points = build_points(plays, replay_constants(profile), sweep_order)
    offset = direction_offset(points, selected)
    if offset is not None and _correct_offset(offset, offset_correction, plays):
        points = points.shifted(offset.offset_rad)
    orders = np.array([h.order for h in model.harmonics])
    weights = np.array([len(p) for p in plays], dtype=float)
    gain = sum(wt * linear_gain(w, orders) for wt, w in zip(weights / weights.sum(), waveforms))
    model.harmonics, rms = less_bias(model.harmonics, sampling_bias(points, model.harmonics, gain))
    return rms


def _correct_offset(offset: AngleOffset, mode: str, waveforms: list[Waveform]) -> bool:
    """Whether to shift the directions onto each other. ``auto``: when the offset is
    significant and every input is a sweep (a moving rotor: encoder and estimator lag).
    An offset in hold data (rotor at rest, no lag) is friction hysteresis in the effort,
    which the direction average already cancels: reported, not corrected. ``on`` corrects
    any significant offset (backlash between rotor and encoder), ``off`` never."""
    if mode not in OFFSET_MODES:
        raise InputError(f"offset correction must be one of {', '.join(OFFSET_MODES)} (got {mode!r})")
    if mode == "off" or not offset.significant:
        return False
    return mode == "on" or all(w.kind == "sweep" for w in waveforms)


def default_max_order(samp: Sampling, slots: int | None, poles: int | None) -> int:
    """The highest order searched when none is given: what the sampling resolves, capped
    (at 4 x LCM(slots, poles) or 512, whichever is higher, with physics; at 2048 without);
    with physics never below 3 x LCM, the order collect's default grid is sized for, so that a
    sampling too coarse for it is warned about (a 512-point hold of gbm2804 resolves orders to
    229, and its 3 x LCM, 252, holds 4.8 % of the cogging RMS: 6.7 % left in the model)."""
    if slots is None:
        return min(MAX_DATA_DRIVEN_ORDER, samp.resolvable_order)
    fundamental = math.lcm(slots, poles)
    return max(3 * fundamental, min(samp.resolvable_order, max(4 * fundamental, MIN_PHYSICS_ORDER)))


def sideband_stage(selection: Selection, shifts: tuple[int, ...], probed) -> Sidebands:
    """The sidebands of the selected orders (:mod:`.sidebands`): the torque-per-amp ripple's at
    ``shifts``, then the encoder eccentricity's at k +- 1 to what those leave, each fitted to
    the direction average of their residual (selection's own coefficients of it) at the orders
    selection left out (not at the orders the speed probe tests), against the residual spectrum's
    floor: for one ratio, the other small orders a dense map holds there are noise too."""
    fit = selection.fit
    carriers = {int(k): complex(a * np.exp(1j * p)) for k, a, p in zip(fit.orders, fit.amplitudes, fit.phases_rad)}
    exclude = {*fit.orders, *probed}
    ripple = fit_sidebands(selection.residual_coefficients, selection.floor, carriers, shifts, exclude)
    left = selection.residual_coefficients.copy()
    left[ripple.orders] -= ripple.coefficients
    eccentric = fit_sidebands(left, selection.floor, carriers, (ECCENTRICITY,), exclude, angle_error=(True,))
    return ripple.joined(eccentric)


def model_harmonics(fit, *parts) -> list[ModelHarmonic]:
    """The model's harmonics: the selected orders', and those of each further part (broadband,
    sidebands: ``orders``, complex ``coefficients``, ``coefficient_stderr``) summed order by
    order, their standard errors in quadrature."""
    harmonics = [ModelHarmonic(int(k), float(a), float(p), float(se), float(pse)) for k, a, p, se, pse in
                 zip(fit.orders, fit.amplitudes, fit.phases_rad, fit.amplitude_stderr, fit.phase_stderr_rad)]
    added: dict[int, tuple[complex, float]] = {}
    for part in parts:
        for k, c, se in zip(part.orders, part.coefficients, part.coefficient_stderr):
            total, variance = added.get(int(k), (0j, 0.0))
            added[int(k)] = (total + c, variance + float(se) ** 2)
    for k, (c, variance) in added.items():
        se = math.sqrt(variance)
        harmonics.append(ModelHarmonic(k, float(abs(c)), float(np.angle(c)), se,
                                       se / abs(c) if abs(c) > 0 else float("nan")))
    return sorted(harmonics, key=lambda h: h.order)


def take_out(selection: Selection, broadband: Broadband | None,
             ripple: SpeedRipple | FrictionRipple) -> tuple[Selection, Broadband | None]:
    """The model with a correction taken out at each order it applies to, its error per
    component added in quadrature: the speed probe's (:mod:`.speed`, what the ripple at the
    sweep's speed adds) or the friction current's torque-per-amp ripple (:mod:`.sidebands`, on
    one direction). An order neither the selection nor the broadband stage holds stays out."""
    fit = selection.fit
    coefficients = fit.amplitudes * np.exp(1j * fit.phases_rad)
    stderr, phase_stderr = fit.amplitude_stderr.copy(), fit.phase_stderr_rad.copy()
    bb = None if broadband is None else (broadband.coefficients.copy(), broadband.coefficient_stderr.copy())
    for k, correction, se in zip(ripple.orders, ripple.correction, ripple.component_stderr):
        # with no correction, se is the ripple it leaves in the order
        if k in fit.orders:
            i = int(np.flatnonzero(fit.orders == k)[0])
            coefficients[i] -= correction
            stderr[i] = math.hypot(stderr[i], se)
            phase_stderr[i] = stderr[i] / abs(coefficients[i]) if abs(coefficients[i]) > 0 else math.inf
        elif bb is not None and k in broadband.orders:
            i = int(np.flatnonzero(broadband.orders == k)[0])
            bb[0][i] -= correction
            bb[1][i] = math.hypot(bb[1][i], se)
    fit = dataclasses.replace(fit, amplitudes=np.abs(coefficients), phases_rad=np.angle(coefficients),
                              amplitude_stderr=stderr, phase_stderr_rad=phase_stderr)
    selection = dataclasses.replace(selection, fit=fit)
    if bb is not None:
        broadband = dataclasses.replace(broadband, coefficients=bb[0], coefficient_stderr=bb[1])
    return selection, broadband


def fit_waveforms(waveforms: list[Waveform], **options) -> CoggingModel:
    """:func:`analyze` and keep only the model (what ``calibrate`` needs)."""
    return analyze(waveforms, **options).model


def _names(waveforms: list[Waveform]) -> str:
    return ", ".join(w.source for w in waveforms)


def _friction_section(points: Points, selection: Selection, curve: FrictionCurve | None,
                      offset: AngleOffset | None, corrected: bool) -> dict:
    fit = selection.fit
    section: dict = {"effort_unit": points.effort_unit}
    if curve is None:
        section.update(separated=False, note=f"{points.direction_label} data only: the map includes the friction "
                                             "bias (its mean was removed)")
    else:
        finite = np.isfinite(curve.friction)
        section.update(
            separated=True,
            scalar=fit.regressors["direction"],
            scalar_stderr=fit.regressor_stderr["direction"],
            spread=float(np.std(curve.friction[finite])) if finite.sum() > 1 else None,
            definition="half of forward minus backward effort (positive opposes motion)",
            per_angle={"angle_rad": curve.angle_rad.tolist(), "friction": curve.friction.tolist()},
        )
    if offset is not None:
        section["angle_offset"] = offset.as_dict(corrected=corrected)
    if points.sweep:
        section["sweep_correction"] = points.sweep
    if points.hold:
        section["hold_drift"] = points.hold
    return section


def _provenance(waveforms: list[Waveform], profile: Profile | None, slots, poles, max_order) -> dict:
    inputs = []
    serials = []
    temperatures = [w.temperature_c[np.isfinite(w.temperature_c)] for w in waveforms if w.temperature_c is not None]
    temperatures = np.concatenate(temperatures) if temperatures else np.zeros(0)
    started = [(w.metadata.get("start_time") or {}).get("utc") for w in waveforms]
    for w in waveforms:
        digest = w.metadata.get("sha256") or _content_hash(w)
        inputs.append({"name": w.source.replace("\\", "/").rsplit("/", 1)[-1], "sha256": digest, "kind": w.kind,
                       "points": len(w), "method": w.metadata.get("method")})
        serial = (w.metadata.get("device") or {}).get("serial_number")
        if serial and serial not in serials:
            serials.append(serial)
    return {
        "mavcal_version": __version__,
        "inputs": inputs,
        "profile": profile.name if profile else None,
        "device_serial_number": serials[0] if len(serials) == 1 else (serials or None),
        # traceability: when the (first) recording started, UTC (null for the simulator), and the
        # mean winding temperature over every input [degC]
        "calibrated_utc": next((t for t in started if t), None),
        "temperature_c": round(float(temperatures.mean()), 1) if temperatures.size else None,
        "options": {"slots": slots, "poles": poles, "max_order": max_order},
    }


def _content_hash(w: Waveform) -> str:
    """SHA-256 of a waveform's arrays, for inputs that did not come from a file."""
    h = hashlib.sha256()
    for a in (w.angle_rad, w.direction, w.effort):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()
