"""C harmonic series: the cogging model evaluated in firmware instead of a lookup table.

A table must be large to follow high orders under linear interpolation (4096 entries for a
12N14P motor); the model itself is a few dozen harmonics, and evaluating them is exact at
every angle. This writes a C99 header whose functions sum the fewest of the model's orders
(largest first) that keep the max error against the whole model within the budget, and its
RMS within a third of the ripple the model predicts to leave (the tables' allowance):

- ``float PREFIX_effort(float angle_rad)``: effort [units] at a mechanical angle in the
  model's frame (the lookup table's frame: the same meaning as ``PREFIX_lookup_rad``).
- ``float PREFIX_effort_counts(int32_t raw_counts)``: the same from raw encoder counts.
- ``int32_t PREFIX_effort_q(int32_t raw_counts)``: integer arithmetic only, effort =
  result * ``PREFIX_Q_LSB``.

No libm: an angle becomes a 32-bit phase (a turn is 2^32, so k * phase wraps exactly in
unsigned arithmetic for any order k), and sin/cos of each k * phase come from one quarter-wave
table of Q15 sines with 16-bit linear interpolation. Both paths share one int32 sum over one table of int16
coefficients (6 bytes per order): the integer path rounds it, the float path scales it once.
Functions are ``static inline`` by default; compile the optional ``.c`` and define
``PREFIX_EXTERN`` where the header is included for a single definition.

The Python functions :func:`evaluate_float` and :func:`evaluate_q` do the C arithmetic step by
step (int32 exactly, then float32), so the stated errors are those of the C code.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import __version__
from ..angles import AngleFrame
from ..errors import InputError
from ..model import CoggingModel
from ..table import UNITS, EffortConversion, ripple_allowance
from ..table.build import model_sha256
from .c_header import _frame_counts_code, _pow2_log, c_float, check_name

QUARTER = 64  # quarter-wave entries (+1 for pi/2, +1 pad read only with a zero fraction)
Q15 = 32767
TURN = 1 << 32
QUARTER_TURN = 1 << 30
ACC_LIMIT = 64000  # sum |coefficient| [LSB]: sum |coef * Q15 sine| + rounding stays below 2^31 (checked)
GRID_POINTS = 1 << 17  # phases the error is measured at: every 2^15 of a turn
# Per-call cost, counted from the generated code: per order, three term loads, the phase multiply
# and offset, two table sines (mask, mirror, index, fraction, two loads, interpolate, sign: ~12
# each), two multiply-adds and the loop; plus the entry's range reduction and scaling or rounding.
OPS_PER_ORDER = 36
OPS_FIXED = {"float": 16, "q": 10}
CYCLES_PER_OP_M4F = 1.15  # single-cycle ALU/FPU, 2-cycle loads (about 1 in 7 ops)


def quarter_sine() -> np.ndarray:
    """The sine table: round(32767 sin(pi/2 i/64)), i = 0..64, and a pad (= entry 63)."""
    table = np.round(Q15 * np.sin(np.pi / 2 * np.arange(QUARTER + 1) / QUARTER)).astype(np.int64)
    return np.append(table, table[QUARTER - 1])


_TABLE = quarter_sine()


def sine_q15(phase: np.ndarray) -> np.ndarray:
    """sin(2 pi phase / 2^32) in Q15 exactly as the C ``PREFIX_sine_q15`` computes it."""
    phase = np.asarray(phase, dtype=np.uint64) & np.uint64(TURN - 1)
    r = (phase & np.uint64(QUARTER_TURN - 1)).astype(np.int64)
    mirrored = (phase & np.uint64(QUARTER_TURN)) != 0
    r = np.where(mirrored, QUARTER_TURN - r, r)
    i = r >> 24
    f = (r >> 8) & 0xFFFF
    v0 = _TABLE[i]
    v = v0 + (((_TABLE[i + 1] - v0) * f) >> 16)
    return np.where((phase & np.uint64(1 << 31)) != 0, -v, v)


@dataclass(frozen=True)
class HarmonicSeries:
    """The kept orders and their coefficients: effort = sum c_k cos(k a) + s_k sin(k a) [units].

    Both C paths share one table of int16 coefficients in LSB of ``q_lsb``: the integer path
    rounds the int32 sum, the float path scales it by ``q_lsb / 2^15`` once.
    """

    orders: np.ndarray  # int, largest amplitude first
    cos_coef: np.ndarray  # [units], exact
    sin_coef: np.ndarray  # [units], exact
    units: str
    frame: AngleFrame
    cogging_rms: float  # of the whole model [units]
    model_orders: int  # how many the model has
    max_error_float: float  # max |series - model| over angle [units], float path as compiled
    max_error_q: float  # the same for the integer path
    budget: float  # allowed max error [units]
    rms_error: float  # RMS |series - model| over angle [units], the worse of the two paths
    allowance: float | None  # allowed RMS error [units] (table.ripple_allowance; None: the model predicts none)
    q_lsb: float  # units per LSB of the integer path's result (float32)
    q_cos: np.ndarray = field(repr=False)  # int16 coefficients [q_lsb]
    q_sin: np.ndarray = field(repr=False)
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def cpr(self) -> int:
        if not self.frame.cpr:
            raise InputError("the model's angle frame has no cpr: the raw-count entry points need it")
        return int(self.frame.cpr)

    @property
    def float_scale(self) -> np.float32:
        """Units per unit of the int32 sum, as the float path multiplies it (exact: a power-of-two step)."""
        return np.float32(self.q_lsb) / np.float32(1 << 15)

    def cost(self, variant: str) -> tuple[int, int]:
        """(operations, estimated Cortex-M4F cycles) per call of the ``float`` or ``q`` path."""
        ops = OPS_PER_ORDER * len(self.orders) + OPS_FIXED[variant]
        return ops, int(round(ops * CYCLES_PER_OP_M4F))

    def phase_counts(self, raw_counts: np.ndarray | int) -> np.ndarray:
        """Raw encoder counts -> 32-bit phase, as ``PREFIX_phase_counts`` (frame applied)."""
        c = np.mod(np.asarray(raw_counts, dtype=np.int64) - self.frame.zero_counts, self.cpr)
        c = np.mod(-c, self.cpr) if self.frame.direction < 0 else c
        shift = _pow2_log(self.cpr)
        if shift is not None:
            return (c.astype(np.uint64) << np.uint64(32 - shift)) & np.uint64(TURN - 1)
        return ((c.astype(object) << 32) // self.cpr).astype(np.uint64)


def phase_rad(angle_rad: np.ndarray | float) -> np.ndarray:
    """Mechanical angle [rad] -> 32-bit phase in float32 steps, as ``PREFIX_phase_rad``."""
    turns = np.asarray(angle_rad, dtype=np.float32) * np.float32(1.0 / (2.0 * np.pi))
    turns = (turns - np.trunc(turns).astype(np.float32)).astype(np.float32)
    turns = np.where(turns < 0, (turns + np.float32(1.0)).astype(np.float32), turns)
    scaled = (turns * np.float32(TURN)).astype(np.float32)
    return np.where(scaled >= np.float32(TURN), 0, scaled).astype(np.float64).astype(np.uint64)


def series_sum(series: HarmonicSeries, phase: np.ndarray) -> np.ndarray:
    """The int32 sum both C paths share (``PREFIX_sum``), at 32-bit phases [q_lsb / 2^15]."""
    phase = np.asarray(phase, dtype=np.uint64)
    p = (phase[:, None] * series.orders[None, :].astype(np.uint64)) & np.uint64(TURN - 1)
    cos_q, sin_q = sine_q15(p + np.uint64(QUARTER_TURN)), sine_q15(p)
    return (cos_q * series.q_cos[None, :] + sin_q * series.q_sin[None, :]).sum(axis=1)


def evaluate_float(series: HarmonicSeries, phase: np.ndarray) -> np.ndarray:
    """The float path at 32-bit phases: the sum to float32 (round to nearest), times the scale."""
    return (series_sum(series, phase).astype(np.float32) * series.float_scale).astype(np.float64)


def evaluate_q(series: HarmonicSeries, phase: np.ndarray) -> np.ndarray:
    """The integer path at 32-bit phases: int32 result [q_lsb], rounded half away from zero."""
    acc = series_sum(series, phase)
    return np.where(acc >= 0, (acc + 16384) >> 15, -((16384 - acc) >> 15))


def build_series(model: CoggingModel, units: str | None = None, motor: EffortConversion | None = None,
                 max_error: float = 0.01) -> HarmonicSeries:
    """The fewest of ``model``'s orders (largest amplitude first) whose float and integer
    paths both stay within ``max_error`` x the cogging RMS of the whole model (max over angle)
    and, RMS, within the allowance a table gets (a third of the model's predicted remaining ripple)."""
    units = units or model.effort_unit
    if units not in UNITS:
        raise InputError(f"units {units!r} is not one of {', '.join(UNITS)}")
    if not model.harmonics or model.rms() == 0.0:
        raise InputError("the model has no cogging harmonics: there is nothing to put in a series")
    if not (np.isfinite(max_error) and 0.0 < max_error < 1.0):
        raise InputError(f"the series error budget must be a fraction in (0, 1), got {max_error!r}")
    motor = motor or EffortConversion(model.kt_nm_per_a)
    factor = motor.factor(model.effort_unit, units)
    ranked = sorted(model.harmonics, key=lambda h: -h.amplitude)
    orders = np.array([h.order for h in ranked], dtype=np.int64)
    if orders.max() >= 1 << 16:
        raise InputError(f"order {orders.max()} does not fit the series' 16-bit order table")
    amps = np.array([h.amplitude for h in ranked]) * factor
    phases = np.array([h.phase_rad for h in ranked])
    cos_coef, sin_coef = amps * np.cos(phases), -amps * np.sin(phases)  # a cos(kx + p) = c cos kx + s sin kx
    phase = np.arange(GRID_POINTS, dtype=np.uint64) << np.uint64(32 - 17)
    angle = 2 * np.pi * np.arange(GRID_POINTS) / GRID_POINTS
    exact = model.evaluate(angle) * factor
    cogging_rms = model.rms() * factor
    budget = max_error * cogging_rms
    remaining = model.remaining_rms_predicted()
    allowance = None if remaining is None else ripple_allowance(remaining * factor, cogging_rms)
    # truncation error per count of kept orders (exact arithmetic) picks where to start checking
    terms = amps[None, :] * np.cos(orders[None, :] * angle[:, None] + phases[None, :])
    left = exact[:, None] - np.cumsum(terms, axis=1)
    enough = np.max(np.abs(left), axis=0) <= budget
    if allowance is not None:
        enough &= np.sqrt(np.mean(left**2, axis=0)) <= allowance
    start = int(np.argmax(enough)) if np.any(enough) else len(orders) - 1
    for n in range(start + 1, len(orders) + 1):
        series = _series(model, orders[:n], cos_coef[:n], sin_coef[:n], units, cogging_rms, budget, allowance,
                         phase, exact)
        if max(series.max_error_float, series.max_error_q) <= budget and (allowance is None
                                                                           or series.rms_error <= allowance):
            return series
    raise InputError(f"even all {len(orders)} orders miss the {100 * max_error:g} % budget "
                     f"(error {max(series.max_error_float, series.max_error_q):.3g} {units}, RMS {series.rms_error:.3g}"
                     + ("" if allowance is None else f" against an allowance of {allowance:.3g}") + "): raise it")


def _series(model, orders, cos_coef, sin_coef, units, cogging_rms, budget, allowance, phase,
            exact) -> HarmonicSeries:
    lsb = max(np.sum(np.abs(cos_coef) + np.abs(sin_coef)) / ACC_LIMIT,
              np.max(np.abs(np.concatenate([cos_coef, sin_coef]))) / Q15)
    lsb = float(np.float32(lsb))
    q_cos, q_sin = np.round(cos_coef / lsb).astype(np.int64), np.round(sin_coef / lsb).astype(np.int64)
    if (np.sum(np.abs(q_cos)) + np.sum(np.abs(q_sin))) * Q15 + (1 << 14) >= 1 << 31:
        raise InputError(f"{len(orders)} orders overflow the series' int32 sum: raise the budget")
    series = HarmonicSeries(
        orders=orders, cos_coef=cos_coef, sin_coef=sin_coef, units=units, frame=model.frame,
        cogging_rms=cogging_rms, model_orders=len(model.harmonics), max_error_float=0.0, max_error_q=0.0,
        budget=budget, rms_error=0.0, allowance=allowance, q_lsb=lsb, q_cos=q_cos, q_sin=q_sin,
        provenance={"model_sha256": model_sha256(model), "mavcal_version": __version__})
    off_float = evaluate_float(series, phase) - exact
    off_q = evaluate_q(series, phase) * lsb - exact
    rms = max(float(np.sqrt(np.mean(off_float**2))), float(np.sqrt(np.mean(off_q**2))))
    return HarmonicSeries(**{**series.__dict__, "max_error_float": float(np.max(np.abs(off_float))),
                             "max_error_q": float(np.max(np.abs(off_q))), "rms_error": rms})


def summary_lines(series: HarmonicSeries) -> list[str]:
    """What export-table prints (and the header's comment says)."""
    u, rms = series.units, series.cogging_rms
    ops_f, cyc_f = series.cost("float")
    ops_q, cyc_q = series.cost("q")
    return [
        f"series: {len(series.orders)} of the model's {series.model_orders} orders, the fewest within "
        f"{100 * series.budget / rms:g} % of the cogging RMS ({rms:.4g} {u}): {', '.join(map(str, series.orders))}",
        f"max error vs the model: float {series.max_error_float:.3g} {u} ({100 * series.max_error_float / rms:.2f} %), "
        f"int32 Q {series.max_error_q:.3g} {u} ({100 * series.max_error_q / rms:.2f} %); RMS {series.rms_error:.3g} {u}"
        + ("" if series.allowance is None else
           f" (allowance {series.allowance:.3g}: at most a third of the ripple the model predicts to leave)"),
        f"cost per call: float ~{ops_f} operations (~{cyc_f} cycles on a Cortex-M4F, estimate), "
        f"int32 Q ~{ops_q} operations (~{cyc_q} cycles)",
    ]


def _array(c_type: str, ident: str, values) -> list[str]:
    items = [str(int(v)) for v in values]
    rows = [", ".join(items[i:i + 12]) for i in range(0, len(items), 12)]
    return [f"static const {c_type} {ident}[{len(items)}] = {{", ",\n".join("    " + r for r in rows), "};"]


def render(series: HarmonicSeries, name: str) -> bytes:
    """The header text (identifiers prefixed ``name``)."""
    name = check_name(name)
    p = name.upper()
    f = series.frame
    lines = [f"/* {name}.h - cogging feedforward as a harmonic series, generated by mavcal {__version__}. Do not edit.",
             " *",
             f" * {name}_effort(angle_rad) is the effort [{series.units}] to ADD to the controller output at measured",
             " * mechanical angle angle_rad in the model's frame, the lookup table's frame:",
             f" * rad = direction * 2*pi*(counts - zero_counts)/cpr with cpr {f.cpr}, zero_counts {f.zero_counts},",
             f" * direction {f.direction}. Model sha256 {series.provenance['model_sha256']}.",
             " *", *(f" * {line}" for line in summary_lines(series)),
             " *",
             f" * float {name}_effort(float angle_rad)        float path; wrap |angle_rad| > 2*pi first",
             f" * float {name}_effort_counts(int32_t raw)     float path from raw encoder counts" if f.cpr else
             " * (no raw-count entry points: the model's frame has no cpr)",
             *([f" * int32_t {name}_effort_q(int32_t raw)     integer only: effort = result * {p}_Q_LSB"] if f.cpr else []),
             f" * int32_t {name}_effort_q_phase(uint32_t ph)  integer path at a phase (2^32 per turn)",
             f" * Static inline by default; for one definition compile {name}.c and define {p}_EXTERN",
             f" * wherever this header is included. {p}_NO_FLOAT or {p}_NO_Q leaves a path out.",
             " */",
             f"#ifndef {p}_SERIES_H",
             f"#define {p}_SERIES_H",
             "",
             "#include <stdint.h>",
             "",
             f"#if defined({p}_NO_FLOAT) && defined({p}_NO_Q)",
             f"#error \"{p}_NO_FLOAT and {p}_NO_Q leave nothing\"",
             "#endif",
             f"#define {p}_SERIES_ORDERS {len(series.orders)}u",
             f'#define {p}_UNITS "{series.units}"',
             f"#define {p}_Q_LSB {c_float(series.q_lsb)} /* {series.units} per LSB of {name}_effort_q */",
             f"#define {p}_MAX_ERROR {c_float(max(series.max_error_float, series.max_error_q))} /* {series.units} */"]
    if f.cpr:
        lines += [f"#define {p}_CPR {f.cpr}u", f"#define {p}_ZERO_COUNTS {f.zero_counts % f.cpr}u /* mod cpr */",
                  f"#define {p}_DIRECTION {f.direction}"]
    protos = [(f"#ifndef {p}_NO_FLOAT", [f"float {name}_effort(float angle_rad)"]
               + ([f"float {name}_effort_counts(int32_t raw_counts)"] if f.cpr else [])),
              (f"#ifndef {p}_NO_Q", [f"int32_t {name}_effort_q_phase(uint32_t phase)"]
               + ([f"int32_t {name}_effort_q(int32_t raw_counts)"] if f.cpr else []))]
    lines += ["", f"#if defined({p}_EXTERN) && !defined({p}_IMPLEMENTATION)"]
    for guard, decls in protos:
        lines += [guard, *(f"{d};" for d in decls), "#endif"]
    lines += ["#else", f"#ifdef {p}_EXTERN", f"#define {p}_FN", "#else", f"#define {p}_FN static inline", "#endif", ""]
    terms = [f"{{{int(k)}u, {int(c)}, {int(s)}}}" for k, c, s in zip(series.orders, series.q_cos, series.q_sin)]
    lines += [
        f"/* One term per kept order k: sum += cos_q * cos(k a) + sin_q * sin(k a), in {p}_Q_LSB / 2^15. */",
        f"static const struct {name}_term {{",
        "    uint16_t order;",
        "    int16_t cos_q;",
        "    int16_t sin_q;",
        f"}} {name}_terms[{len(terms)}] = {{",
        ",\n".join("    " + ", ".join(terms[i:i + 6]) for i in range(0, len(terms), 6)),
        "};",
        "",
        "/* round(32767 sin(pi/2 i/64)), i = 0..64, and a pad read only with a zero fraction. */",
        *_array("int16_t", f"{name}_quarter_sine", _TABLE),
        "",
        "/* sin(2*pi*phase/2^32) in Q15: quarter-wave table, mirrored and signed, 16-bit interpolation. */",
        f"static inline int32_t {name}_sine_q15(uint32_t phase)",
        "{",
        "    uint32_t r = phase & 0x3FFFFFFFu;",
        "    if ((phase & 0x40000000u) != 0u) {",
        "        r = 0x40000000u - r;",
        "    }",
        "    uint32_t i = r >> 24;",
        "    int32_t frac = (int32_t)((r >> 8) & 0xFFFFu);",
        f"    int32_t v0 = {name}_quarter_sine[i];",
        f"    int32_t v = v0 + ((({name}_quarter_sine[i + 1u] - v0) * frac) >> 16); /* step >= 0 */",
        "    return (phase & 0x80000000u) != 0u ? -v : v;",
        "}",
        "",
        f"/* The series at a phase (2^32 per turn), in {p}_Q_LSB / 2^15: integer only, shared by both paths. */",
        f"static inline int32_t {name}_sum(uint32_t phase)",
        "{",
        "    int32_t acc = 0; /* sum |q coefficient| * 32767 < 2^31 - 2^14 by construction */",
        f"    for (uint32_t k = 0u; k < {p}_SERIES_ORDERS; ++k) {{",
        f"        uint32_t ph = phase * (uint32_t){name}_terms[k].order;",
        f"        acc += {name}_terms[k].cos_q * {name}_sine_q15(ph + 0x40000000u)"
        f" + {name}_terms[k].sin_q * {name}_sine_q15(ph);",
        "    }",
        "    return acc;",
        "}",
        "",
    ]
    if f.cpr:
        shift = _pow2_log(f.cpr)
        to_phase = (f"    return c << {32 - shift}u;" if shift is not None and shift < 32 else
                    f"    return (uint32_t)(((uint64_t)c << 32) / (uint64_t){p}_CPR);")
        lines += [
            "/* Raw encoder counts -> phase in the model's frame. */",
            f"static inline uint32_t {name}_phase_counts(int32_t raw_counts)",
            "{",
            *_frame_counts_code(series, p),
            to_phase,
            "}",
            "",
        ]
    lines += [
        f"#ifndef {p}_NO_FLOAT",
        "/* Mechanical angle [rad] -> phase (2^32 per turn). */",
        f"static inline uint32_t {name}_phase_rad(float angle_rad)",
        "{",
        f"    float turns = angle_rad * {c_float(1.0 / (2.0 * np.pi))};",
        "    turns -= (float)(int32_t)turns;",
        "    if (turns < 0.0f) {",
        "        turns += 1.0f;",
        "    }",
        "    float scaled = turns * 4294967296.0f;",
        "    return scaled >= 4294967296.0f ? 0u : (uint32_t)scaled;",
        "}",
        "",
        f"/* Effort [{series.units}] at a mechanical angle: the shared sum, scaled once. */",
        f"{p}_FN float {name}_effort(float angle_rad)",
        "{",
        f"    return (float){name}_sum({name}_phase_rad(angle_rad)) * ({p}_Q_LSB / 32768.0f);",
        "}",
    ]
    if f.cpr:
        lines += [
            "",
            f"{p}_FN float {name}_effort_counts(int32_t raw_counts)",
            "{",
            f"    return (float){name}_sum({name}_phase_counts(raw_counts)) * ({p}_Q_LSB / 32768.0f);",
            "}",
        ]
    lines += [
        "#endif",
        "",
        f"#ifndef {p}_NO_Q",
        f"/* Effort at a phase, integer only, in LSB of {p}_Q_LSB (rounded half away from zero). */",
        f"{p}_FN int32_t {name}_effort_q_phase(uint32_t phase)",
        "{",
        f"    int32_t acc = {name}_sum(phase);",
        "    return acc >= 0 ? (acc + 16384) >> 15 : -((16384 - acc) >> 15);",
        "}",
    ]
    if f.cpr:
        lines += [
            "",
            f"{p}_FN int32_t {name}_effort_q(int32_t raw_counts)",
            "{",
            f"    return {name}_effort_q_phase({name}_phase_counts(raw_counts));",
            "}",
        ]
    lines += ["#endif", "", f"#endif /* {p}_EXTERN && !{p}_IMPLEMENTATION */", f"#endif /* {p}_SERIES_H */", ""]
    return "\n".join(lines).encode("ascii")


def render_source(name: str, header_name: str) -> bytes:
    """The optional ``.c``: the one definition of every function (external linkage)."""
    p = check_name(name).upper()
    return (f"/* {name}: the single definition of the series functions; generated by mavcal {__version__}. */\n"
            f"#ifndef {p}_EXTERN\n#define {p}_EXTERN\n#endif\n#define {p}_IMPLEMENTATION\n"
            f"#include \"{header_name}\"\n").encode("ascii")
