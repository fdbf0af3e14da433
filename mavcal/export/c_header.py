"""C header: the table as ``static const`` data plus inline lookup functions.

The generated header compiles warning-free as C99 and C11 with ``-Wall -Wextra -Werror
-pedantic -Wconversion``; it is byte-stable (no timestamps, fixed number formatting).
Functions (``PREFIX`` from ``--name``):

- ``float PREFIX_lookup_rad(float angle_rad)``: physical effort at a mechanical angle in the
  table's frame (float path).
- ``int32_t PREFIX_lookup_counts(int32_t raw_counts)`` (integer tables): the interpolated
  entry in LSB from raw encoder counts, integer arithmetic only (physical = result *
  PREFIX_SCALE); exact shifts and masks when the size divides the cpr or the cpr divides the
  size. float32 tables return ``float`` (integer index, float interpolation). Emitted only
  when the frame's cpr is known.
- ``uint32_t PREFIX_crc32(void)``: CRC-32 of the table as stored, to compare with
  ``PREFIX_CRC32`` before use.
"""

from __future__ import annotations

import math
import re

import numpy as np

from .. import __version__
from ..errors import InputError
from ..table import VERSION, LookupTable
from .trace import describe, table_trace

DEFAULT_NAME = "mavcal_cogging"
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_VALUES_PER_LINE = 8


def check_name(name: str) -> str:
    """``--name`` becomes C identifiers: it must be one (and not reserved)."""
    if not _IDENT.match(name) or name.startswith("__") or re.match(r"^_[A-Z]", name):
        raise InputError(f"--name {name!r} is not a valid C identifier prefix")
    return name


def c_float(x: float) -> str:
    """A float32 value as a C float literal that reads back to the same float32."""
    text = format(float(np.float32(x)), ".9g")
    if not any(ch in text for ch in ".en"):
        text += ".0"
    return text + "f"


def _pow2_log(n: int) -> int | None:
    return n.bit_length() - 1 if n > 0 and n & (n - 1) == 0 else None


def _entries(table: LookupTable) -> str:
    if table.storage.int_max is None:
        items = [c_float(v) for v in table.stored]
    else:
        items = [str(int(v)) for v in table.stored]
    lines = [", ".join(items[i:i + _VALUES_PER_LINE]) for i in range(0, len(items), _VALUES_PER_LINE)]
    return ",\n".join("    " + line for line in lines)


def _frame_counts_code(table: LookupTable, p: str) -> list[str]:
    """C statements leaving ``c`` = counts in the table's frame, in [0, cpr)."""
    if _pow2_log(table.cpr) is not None:
        lines = [f"    uint32_t c = ((uint32_t)raw_counts - {p}_ZERO_COUNTS) & ({p}_CPR - 1u);"]
        if table.frame.direction < 0:
            lines.append(f"    c = (0u - c) & ({p}_CPR - 1u);")
        return lines
    lines = [
        f"    int64_t d = ((int64_t)raw_counts - (int64_t){p}_ZERO_COUNTS) % (int64_t){p}_CPR;",
        f"    uint32_t c = (uint32_t)(d < 0 ? d + (int64_t){p}_CPR : d);",
    ]
    if table.frame.direction < 0:
        lines.append(f"    c = (c == 0u) ? 0u : {p}_CPR - c;")
    return lines


def _index_code(table: LookupTable, p: str) -> list[str]:
    """C statements leaving ``i0``, ``i1`` and ``rem`` (fraction = rem / PREFIX_COUNT_DIV)."""
    mul, div = table.count_index()
    mul_log, div_log = _pow2_log(mul), _pow2_log(div)
    if mul == 1 and div_log is not None:
        lines = [f"    uint32_t i0 = c >> {div_log}u;", f"    uint32_t rem = c & ({p}_COUNT_DIV - 1u);"]
    elif div == 1 and mul_log is not None:
        lines = [f"    uint32_t i0 = c << {mul_log}u;", "    uint32_t rem = 0u;"]
    else:
        wide = "uint64_t" if table.cpr * mul > 2**32 - 1 else "uint32_t"
        lines = [
            f"    {wide} pos = ({wide})c * {p}_COUNT_MUL;",
            f"    uint32_t i0 = (uint32_t)(pos / {p}_COUNT_DIV);",
            f"    uint32_t rem = (uint32_t)(pos % {p}_COUNT_DIV);",
        ]
    return lines + [f"    uint32_t i1 = (i0 + 1u) & ({p}_SIZE - 1u);"]


def _counts_function(table: LookupTable, name: str, p: str) -> list[str]:
    if not table.frame.cpr:
        return ["/* No raw-count lookup: the model's angle frame does not record the encoder cpr. */", ""]
    _, div = table.count_index()
    body = _frame_counts_code(table, p) + _index_code(table, p)
    if table.storage.int_max is None:
        doc = f"/* Effort [{table.units}] from raw encoder counts: integer index, float interpolation. */"
        ret = "float"
        body += [
            f"    float v0 = {name}_table[i0];",
            f"    return v0 + ((float)rem * {p}_INV_COUNT_DIV) * ({name}_table[i1] - v0);",
        ]
    else:
        # |entry step| <= 2*int_max and rem < div: the product fits 32 bits when this holds.
        wide = "int32_t" if 2 * table.storage.int_max * div < 2**31 else "int64_t"
        unsigned = "uint32_t" if wide == "int32_t" else "uint64_t"
        div_log = _pow2_log(div)
        rounded = (f"(mag + {p}_COUNT_DIV / 2u) >> {div_log}u" if div_log is not None
                   else f"(mag + {p}_COUNT_DIV / 2u) / {p}_COUNT_DIV")
        doc = ("/* Interpolated entry [LSB] from raw encoder counts, rounded half away from zero;\n"
               f"   integer arithmetic only. Physical effort = result * {p}_SCALE. */")
        ret = "int32_t"
        body += [
            f"    int32_t v0 = (int32_t){name}_table[i0];",
            f"    {wide} n = ({wide})((int32_t){name}_table[i1] - v0) * ({wide})rem;",
            f"    {unsigned} mag = n < 0 ? ({unsigned})(-n) : ({unsigned})n;",
            f"    int32_t q = (int32_t)({rounded});",
            "    return n < 0 ? v0 - q : v0 + q;",
        ]
    return [doc, f"static inline {ret} {name}_lookup_counts(int32_t raw_counts)", "{", *body, "}", ""]


def _rad_function(table: LookupTable, name: str, p: str) -> list[str]:
    scaled = " * " + f"{p}_SCALE" if table.storage.int_max is not None else ""
    return [
        f"/* Effort [{table.units}] at a mechanical angle [rad] in the table's frame, linear interpolation.",
        "   Accurate to the stated float32 bound for |angle_rad| <= 2*pi; wrap larger angles first",
        "   (a float angle far from zero has lost its resolution anyway). */",
        f"static inline float {name}_lookup_rad(float angle_rad)",
        "{",
        f"    float turns = angle_rad * {c_float(1.0 / (2.0 * math.pi))};",
        "    turns -= (float)(int32_t)turns;",
        "    if (turns < 0.0f) {",
        "        turns += 1.0f;",
        "    }",
        f"    float x = turns * (float){p}_SIZE;",
        "    uint32_t i0 = (uint32_t)x;",
        f"    if (i0 >= {p}_SIZE) {{",
        f"        i0 = {p}_SIZE - 1u;",
        "    }",
        "    float frac = x - (float)i0;",
        f"    uint32_t i1 = (i0 + 1u) & ({p}_SIZE - 1u);",
        f"    float v0 = (float){name}_table[i0];",
        f"    return (v0 + frac * ((float){name}_table[i1] - v0)){scaled};",
        "}",
        "",
    ]


def _crc_function(table: LookupTable, name: str, p: str) -> list[str]:
    nbytes = table.storage.itemsize
    if table.storage.int_max is None:
        word = [
            "        union { float f; uint32_t u; } bits;",
            f"        bits.f = {name}_table[i];",
            "        uint32_t word = bits.u;",
        ]
    else:
        word = [f"        uint32_t word = (uint32_t)(uint{8 * nbytes}_t){name}_table[i];"]
    return [
        f"/* CRC-32 (IEEE 802.3) of the entries as little-endian {table.dtype}: compare with {p}_CRC32. */",
        f"static inline uint32_t {name}_crc32(void)",
        "{",
        "    uint32_t crc = 0xFFFFFFFFu;",
        f"    for (uint32_t i = 0u; i < {p}_SIZE; ++i) {{",
        *word,
        f"        for (uint32_t b = 0u; b < {nbytes}u; ++b) {{",
        "            crc ^= (word >> (8u * b)) & 0xFFu;",
        "            for (uint32_t k = 0u; k < 8u; ++k) {",
        "                crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));",
        "            }",
        "        }",
        "    }",
        "    return ~crc;",
        "}",
        "",
    ]


def render(table: LookupTable, name: str = DEFAULT_NAME, split: bool = False) -> bytes:
    """The header text for ``table`` with identifiers prefixed ``name``. ``split``: the table is
    declared ``extern`` here and defined once in the source :func:`render_source` writes, so
    every file including the header shares one copy (``static const`` would give each its own)."""
    name = check_name(name)
    p = name.upper()
    frame = table.frame
    b = table.budget
    storage = table.storage
    lines = [
        f"/* {name}.h - cogging feedforward table generated by mavcal {__version__}. Do not edit.",
        " *",
        f" * {name}_table[i] * {p}_SCALE is the effort [{table.units}] to ADD to the controller output at",
        f" * measured mechanical angle 2*pi*i/{p}_SIZE rad; interpolate linearly, wrapping at one revolution.",
        f" * Angle frame: rad = direction * 2*pi*(counts - zero_counts)/cpr with cpr {frame.cpr},",
        f" * zero_counts {frame.zero_counts}, direction {frame.direction}.",
        f" * Error vs the model (max): interpolation {b.interpolation_max:.3g}, storage {b.quantization_max:.3g},",
        f" * float path {b.float_evaluation_max:.3g}, integer path rounding {b.count_rounding_max:.3g} [{table.units}];",
        f" * cogging RMS {b.cogging_rms:.4g} {table.units}.",
        *_trace_comment(table),
        " */",
        f"#ifndef {p}_H",
        f"#define {p}_H",
        "",
        "#include <stdint.h>",
        "",
        f"#define {p}_FORMAT_VERSION {VERSION}u",
        f"#define {p}_SIZE {table.size}u",
        f'#define {p}_DTYPE "{table.dtype}"',
        f"#define {p}_SCALE {c_float(table.scale)} /* {table.units} per table unit */",
        f'#define {p}_UNITS "{table.units}"',
        f"#define {p}_CRC32 0x{table.crc32:08X}u",
        *_trace_defines(table, p),
    ]
    if frame.cpr:
        mul, div = table.count_index()
        lines += [
            f"#define {p}_CPR {frame.cpr}u",
            f"#define {p}_ZERO_COUNTS {frame.zero_counts % frame.cpr}u /* mod cpr */",
            f"#define {p}_DIRECTION {frame.direction}",
            f"#define {p}_COUNT_MUL {mul}u /* index = frame counts * COUNT_MUL / COUNT_DIV */",
            f"#define {p}_COUNT_DIV {div}u",
        ]
        if storage.int_max is None:
            lines.append(f"#define {p}_INV_COUNT_DIV {c_float(1.0 / div)}")
    lines += [
        "",
        "#if defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L",
        f"#define {p}_STATIC_ASSERT(cond, what) _Static_assert(cond, #what)",
        "#else",
        f"#define {p}_STATIC_ASSERT(cond, what) typedef char {name}_assert_##what[(cond) ? 1 : -1]",
        "#endif",
        "",
        *([f"extern const {storage.c_type} {name}_table[{p}_SIZE]; /* defined once, in the .c file written with this header */"] if split else
          [f"static const {storage.c_type} {name}_table[{p}_SIZE] = {{", _entries(table), "};"]),
        "",
        f"{p}_STATIC_ASSERT(sizeof({name}_table) / sizeof({name}_table[0]) == {p}_SIZE, table_has_size_entries);",
        f"{p}_STATIC_ASSERT(({p}_SIZE & ({p}_SIZE - 1u)) == 0u, size_is_a_power_of_two);",
        f"{p}_STATIC_ASSERT(sizeof({name}_table[0]) == {storage.itemsize}u, entry_is_{storage.itemsize}_bytes);",
    ]
    if storage.int_max is None:
        lines.append(f"{p}_STATIC_ASSERT(sizeof(float) == 4u, float_is_ieee_single);")
    if frame.cpr:
        lines.append(f"{p}_STATIC_ASSERT((uint64_t){p}_COUNT_MUL * {p}_CPR == (uint64_t){p}_COUNT_DIV * {p}_SIZE, count_index_ratio);")
    lines.append("")
    lines += _rad_function(table, name, p)
    lines += _counts_function(table, name, p)
    lines += _crc_function(table, name, p)
    lines += [f"#endif /* {p}_H */", ""]
    return "\n".join(lines).encode("ascii")


def render_source(table: LookupTable, name: str, header_file: str) -> bytes:
    """The one definition of the table, for a header rendered with ``split=True``."""
    name = check_name(name)
    lines = [f"/* The single definition of {name}_table (declared in {header_file}), generated by mavcal {__version__}.",
             " * Compile and link it once; include the header wherever the table is used. Do not edit. */",
             f'#include "{header_file}"',
             "",
             f"const {table.storage.c_type} {name}_table[{name.upper()}_SIZE] = {{",
             _entries(table),
             "};",
             ""]
    return "\n".join(lines).encode("ascii")


def _trace_comment(table: LookupTable) -> list[str]:
    text = describe(table_trace(table))
    return [f" * Motor {text[:text.index(', mavcal')]},", f" * {text[text.index('mavcal'):]}."]


def _trace_defines(table: LookupTable, p: str) -> list[str]:
    """Traceability as macros firmware can log or report (strings; "" where unknown)."""
    t = table_trace(table)
    temperature = "" if t["temperature_c"] is None else f"{t['temperature_c']:.1f}"
    return [f'#define {p}_SERIAL "{_c_text(t["serial_number"])}"',
            f'#define {p}_CALIBRATED_UTC "{_c_text(t["calibrated_utc"])}"',
            f'#define {p}_TEMPERATURE_C "{temperature}" /* degC at calibration */',
            f'#define {p}_MAVCAL_VERSION "{_c_text(t["mavcal_version"])}"',
            f'#define {p}_MODEL_SHA256 "{_c_text(t["model_sha256"])}"']


def _c_text(value) -> str:
    """Printable ASCII for a C string literal (quotes, backslashes and others dropped)."""
    return "".join(ch for ch in str(value or "") if 32 <= ord(ch) < 127 and ch not in '"\\?')
