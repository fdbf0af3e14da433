"""Angle frames of runs from different sessions: find the shift between two maps, and line up
the inputs of one fit.

An incremental encoder re-indexed after a reboot, or a motor remounted, sees the same cogging
shifted in angle, and a direction-dependent lag shifts forward and backward runs differently.
Averaging two such runs silently smears every high order. So before inputs are combined,
each input's map (per direction) is compared with the first input's: the peak of their
circular cross-correlation gives the shift; a significant shift is corrected (and said), and
runs that do not line up at all are refused, and so are runs that line up only mirrored (an encoder
or the phase order reversed: the angle counts the other way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from ..waveform import Waveform
from .spectrum import harmonic_coefficients, noise_floor, sampling

SAME_MOTOR = 0.25  # relative RMS difference after alignment below which two maps agree
SAME_SHAPE = 0.97  # correlation at the best shift from which two maps differ in scale, not in shape
SCALE = 1.1  # inputs whose RMS differ by more than this factor either way are combined with a warning
MIRRORED = 0.5  # b is a's mirror image where mirrored it leaves less than this share of the best difference
ALIGN_MODES = ("auto", "off")
_ALIGN_ORDERS = 512  # highest order used to find the shift between two inputs


@dataclass(frozen=True)
class FrameShift:
    """``b(angle) ~ a(angle + shift_rad)`` at the best shift."""

    shift_rad: float
    stderr_rad: float  # from the coefficients' standard errors (nan if unknown)
    correlation: float  # normalized correlation at the shift
    ambiguous: bool  # another local maximum aligns the maps almost as well
    difference: float  # RMS of b - a(+shift) / RMS of a
    mirrored_difference: float = math.nan  # the same for b against a(-angle + s) at its best s
    scale: float = math.nan  # RMS of b / RMS of a

    @property
    def mirrored(self) -> bool:
        """``b`` lines up with ``a``'s mirror image far better than with ``a``: its angle counts the
        other way (a map whose every order has one phase mirrors onto itself and never reads so)."""
        return self.mirrored_difference < MIRRORED * self.difference


def frame_shift(orders: np.ndarray, ca: np.ndarray, cb: np.ndarray, se: np.ndarray | None = None) -> FrameShift:
    """The shift ``s`` [rad] maximizing the correlation of ``b(θ)`` with ``a(θ + s)``, for maps
    given by their complex harmonic coefficients ``ca``, ``cb`` at ``orders``
    (``map = sum Re(c_k exp(i k θ))``), with the standard error of ``s`` from the coefficients'
    standard errors ``se``; ambiguous when another local maximum (e.g. one period of a dominant
    order away) leaves less than twice the best difference, within SAME_MOTOR. The mirror image
    ``a(-θ)`` (coefficients conj(ca)) is tried the same way: ``mirrored_difference``."""
    orders = np.asarray(orders, dtype=np.int64)
    ca, cb = np.asarray(ca, dtype=complex), np.asarray(cb, dtype=complex)
    na, nb = math.sqrt(float(np.sum(np.abs(ca) ** 2))), math.sqrt(float(np.sum(np.abs(cb) ** 2)))
    if not orders.size or na == 0 or nb == 0:
        return FrameShift(0.0, float("nan"), float("nan"), False, float("nan"))
    cross = ca * np.conj(cb)
    s, peak, values, best = _peak(orders, cross, na * nb)
    mirror_peak = _peak(orders, np.conj(ca) * np.conj(cb), na * nb)[1]
    k = orders.astype(float)

    def difference(c: float) -> float:
        return math.sqrt(max(0.0, na**2 + nb**2 - 2 * na * nb * c)) / na

    is_max = (values > np.roll(values, 1)) & (values >= np.roll(values, -1))
    is_max[best] = False
    ambiguous = False
    if is_max.any():
        alt = difference(float(values[is_max].max()))
        ambiguous = alt <= SAME_MOTOR and alt < 2.0 * difference(peak)
    stderr = float("nan")
    if se is not None:
        # phase of order k differs by k*s; its variance is se^2 / |c|^2
        se = np.asarray(se, dtype=float)
        magnitude = np.sqrt(np.abs(ca) * np.abs(cb))
        usable = np.isfinite(se) & (se > 0) & (magnitude > 0)
        info = float(np.sum((k[usable] * magnitude[usable] / se[usable]) ** 2))
        stderr = 1.0 / math.sqrt(info) if info > 0 else float("nan")
    return FrameShift(s, stderr, peak, ambiguous, difference(peak), difference(mirror_peak), nb / na)


def _peak(orders: np.ndarray, cross: np.ndarray, norm: float) -> tuple[float, float, np.ndarray, int]:
    """The shift s maximizing Re sum_k cross_k exp(i k s) (<a(θ+s), b(θ)> for cross = ca conj(cb)):
    on a grid of 32 points per period of the highest order by one inverse FFT, then Newton steps.
    Returns s [rad], the peak / ``norm``, the grid's values / ``norm`` and the grid index of its maximum."""
    size = 1 << math.ceil(math.log2(32 * int(orders.max()) + 1))
    spectrum = np.zeros(size, dtype=complex)
    np.add.at(spectrum, orders, cross)
    values = np.real(np.fft.ifft(spectrum)) * size / norm
    best = int(np.argmax(values))
    s = 2 * math.pi * best / size
    k = orders.astype(float)
    for _ in range(4):  # Newton on d corr / ds = 0
        e = np.exp(1j * k * s)
        d1 = -np.sum(np.imag(e * cross) * k)
        d2 = -np.sum(np.real(e * cross) * k**2)
        if d2 >= 0:
            break
        s -= d1 / d2
    s = float(np.angle(np.exp(1j * s)))
    return s, float(np.real(np.sum(cross * np.exp(1j * k * s))) / norm), values, best


@dataclass(frozen=True)
class InputAlignment:
    """How one input (one direction of it) was lined up with the first input."""

    source: str
    direction: int  # +1 forward, -1 backward
    reference: str
    shift: FrameShift
    corrected: bool

    def notes(self, cpr: int | None) -> list[str]:
        """What the fit says of this input: the shift it corrected, and a scale off by more than SCALE."""
        s = self.shift.shift_rad
        counts = f" ({s * cpr / (2 * math.pi):+.1f} counts)" if cpr else ""
        label = "forward" if self.direction > 0 else "backward"
        out = [f"{self.source} ({label}) is in a frame shifted by {math.degrees(s):+.4f} deg{counts} from "
               f"{self.reference}: aligned before combining (correlation {self.shift.correlation:.3f})"] \
            if self.corrected else []
        if abs(math.log(self.shift.scale)) > math.log(SCALE):
            out.append(f"{self.source} ({label}): its cogging RMS is {self.shift.scale:.2f}x {self.reference}'s, "
                       "more than one motor's drift (effort unit, scale or temperature?); averaged as they are")
        return out

    def as_dict(self) -> dict:
        return {"input": self.source, "direction": self.direction, "reference": self.reference,
                "shift_rad": self.shift.shift_rad, "shift_stderr_rad": self.shift.stderr_rad,
                "correlation": self.shift.correlation, "scale": self.shift.scale, "corrected": self.corrected}


def align_inputs(waveforms: list[Waveform], mode: str = "auto") -> tuple[list[Waveform], list[InputAlignment]]:
    """Line up every input with the first one, direction by direction (``mode`` "auto"), or
    take them as they are ("off"). A shift smaller than half an encoder count and three standard
    errors is no shift. Raises :class:`InputError` when a shared direction of two inputs does
    not line up with any shift (different motors, or data that are not one frame)."""
    if mode not in ALIGN_MODES:
        raise InputError(f"--align must be one of {', '.join(ALIGN_MODES)} (got {mode!r})")
    if mode == "off" or len(waveforms) < 2:
        return waveforms, []
    reference = waveforms[0]
    out, found = [reference], []
    for w in waveforms[1:]:
        angle = np.asarray(w.angle_rad, dtype=float).copy()
        for d in (1, -1):
            a_mask, b_mask = reference.direction == d, w.direction == d
            if not a_mask.any() or not b_mask.any():
                continue
            shift = _input_shift(reference, a_mask, w, b_mask)
            if shift is None:
                continue
            if shift.mirrored:
                raise InputError(f"{w.source} runs the other way round from {reference.source}: mirrored it lines up "
                                 f"leaving {100 * shift.mirrored_difference:.0f}% of the cogging RMS, as recorded "
                                 f"{100 * shift.difference:.0f}% (an encoder or the phase order reversed): fit them "
                                 "separately, or reverse its angles")
            if shift.ambiguous or shift.difference > 2 * SAME_MOTOR:
                if shift.correlation >= SAME_SHAPE and not shift.ambiguous:
                    raise InputError(f"{w.source} and {reference.source} line up in angle (correlation "
                                     f"{shift.correlation:.3f}) but the cogging RMS of the first is {shift.scale:.2f}x "
                                     "the second's: not one effort unit or scale? Fit them separately")
                raise InputError(f"{w.source} and {reference.source} do not line up in angle (best shift "
                                 f"{math.degrees(shift.shift_rad):+.3f} deg leaves {100 * shift.difference:.0f}% of the "
                                 f"cogging RMS{', and is ambiguous' if shift.ambiguous else ''}): fit them separately "
                                 "and use --compare, or --align off if they are one frame")
            cpr = w.frame.cpr or reference.frame.cpr
            half_count = math.pi / cpr if cpr else 0.0
            limit = max(half_count, 3.0 * shift.stderr_rad if np.isfinite(shift.stderr_rad) else 0.0)
            corrected = abs(shift.shift_rad) > limit
            if corrected:
                angle[b_mask] = angle[b_mask] + shift.shift_rad  # b(θ) ~ a(θ + s): b's θ is a's θ + s
            found.append(InputAlignment(w.source, d, reference.source, shift, corrected))
        out.append(replace(w, angle_rad=angle) if any(f.corrected and f.source == w.source for f in found) else w)
    return out, found


def _input_shift(a: Waveform, a_mask: np.ndarray, b: Waveform, b_mask: np.ndarray) -> FrameShift | None:
    """The shift between one direction of two inputs, from their harmonic coefficients up to
    what both samplings resolve; None when either resolves too little to tell."""
    top = min(_ALIGN_ORDERS, sampling(a.angle_rad[a_mask]).resolvable_order, sampling(b.angle_rad[b_mask]).resolvable_order)
    if top < 4:
        return None
    ca = harmonic_coefficients(a.angle_rad[a_mask], a.effort[a_mask], top)
    cb = harmonic_coefficients(b.angle_rad[b_mask], b.effort[b_mask], top)
    se = np.hypot(noise_floor(np.abs(ca)), noise_floor(np.abs(cb)))
    orders = np.arange(1, top + 1)
    return frame_shift(orders, ca[1:], cb[1:], se[1:])
