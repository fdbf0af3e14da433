"""The C consumer: compile exported headers with gcc and check them against mavcal's Python.

For float32, int16 and int8 tables of several sizes and angle frames (power-of-two cpr with
an offset and reversed direction, a cpr the size does not divide, a size larger than the cpr,
a 31-bit cpr needing 64-bit arithmetic, no cpr at all), the header must compile warning-free
as C99 and C11 with -Wall -Wextra -Werror -pedantic -Wconversion; its float and integer
lookups must agree with ``LookupTable.evaluate`` / ``lookup_counts`` within the stated
tolerance, and the CRC it computes must equal its #define and mavcal's.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mavcal.angles import AngleFrame
from mavcal.cli import cli
from mavcal.export import write_table
from mavcal.model import CoggingModel, ModelHarmonic
from mavcal.table import build_table

CONSUMER = Path(__file__).parent / "c" / "consumer.c"
FLAGS = ["-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-O1"]
GCC = shutil.which("gcc") or "gcc"  # required: the C consumer test runs the system's gcc


def model(frame: AngleFrame) -> CoggingModel:
    return CoggingModel(
        harmonics=[ModelHarmonic(84, 0.0189, 0.4), ModelHarmonic(168, 0.0047, 1.9), ModelHarmonic(12, 0.0037, -0.7),
                   ModelHarmonic(252, 0.0013, -2.3), ModelHarmonic(1, 0.0008, 0.2)],
        effort_unit="A", frame=frame, kt_nm_per_a=0.095, quality={"cogging_rms": 0.0141},
    )


def compile_consumer(header: Path, prefix: str, workdir: Path, no_counts: bool = False) -> Path:
    """Build the consumer against ``header`` as C99 and C11 (warnings are errors); return the C11 one."""
    for std in ("c99", "c11"):
        exe = workdir / f"consumer_{std}"
        cmd = [GCC, f"-std={std}", *FLAGS, f'-DTABLE_HEADER="{header}"', f"-DPREFIX={prefix}",
               f"-DUPREFIX={prefix.upper()}", *(["-DNO_COUNTS"] if no_counts else []), str(CONSUMER), "-o", str(exe)]
        result = subprocess.run(cmd, capture_output=True, text=True)
        assert result.returncode == 0, f"{std}: {result.stderr}"
        assert result.stderr == ""
    return exe


def run_consumer(exe: Path, angles: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
    lines = [f"r {float(a).hex()}" for a in angles] + [f"c {int(c)}" for c in counts]
    out = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, check=True).stdout
    rows = out.splitlines()
    values = np.array([float.fromhex(r) for r in rows[:-1]])
    return values[: len(angles)], values[len(angles):], rows[-1].split()


def probe_angles(size: int, rng: np.random.Generator) -> np.ndarray:
    """Random angles within one turn either side of zero, the entries themselves, and the wrap."""
    nodes = 2.0 * np.pi * np.arange(min(size, 1000)) / size
    edges = [0.0, 2.0 * np.pi, -2.0 * np.pi, np.pi, -np.pi, 1e-7, -1e-7]
    return np.concatenate([rng.uniform(-2 * np.pi, 2 * np.pi, 3000), nodes, edges]).astype(np.float32)


def probe_counts(frame: AngleFrame, size: int, rng: np.random.Generator) -> np.ndarray:
    cpr = frame.cpr
    lo, hi = max(-3 * cpr, -(2**31)), min(3 * cpr, 2**31 - 1)
    nodes = frame.zero_counts + np.arange(min(size, 500)) * cpr // size
    edges = [0, 1, -1, cpr - 1, cpr, frame.zero_counts, frame.zero_counts + 1, frame.zero_counts - 1,
             -(2**31), 2**31 - 1]
    return np.clip(np.concatenate([rng.integers(lo, hi, 3000), nodes, edges]), -(2**31), 2**31 - 1).astype(np.int64)


CASES = [
    # dtype, size, frame
    ("float32", "auto", AngleFrame(cpr=16384, zero_counts=1234)),
    ("float32", 64, AngleFrame(cpr=4000, zero_counts=-77, direction=-1)),
    ("int16", 256, AngleFrame(cpr=16384, direction=-1)),
    ("int16", 512, AngleFrame(cpr=4000, zero_counts=17, direction=-1)),
    ("int16", 8192, AngleFrame(cpr=4096, zero_counts=5)),
    ("int8", 1024, AngleFrame(cpr=16384)),
    ("int8", 16, AngleFrame(cpr=2**31 - 1, zero_counts=123456789)),
    ("int16", 2048, AngleFrame(cpr=None)),
]


@pytest.mark.parametrize("dtype,size,frame", CASES, ids=[f"{d}-{s}-cpr{f.cpr}" for d, s, f in CASES])
def test_c_lookup_matches_python(tmp_path, dtype, size, frame):
    m = model(frame)
    table = build_table(m, size=size, dtype=dtype)
    header = write_table(table, tmp_path / "table.h", "c")
    exe = compile_consumer(header, "mavcal_cogging", tmp_path, no_counts=frame.cpr is None)
    rng = np.random.default_rng(table.size)
    angles = probe_angles(table.size, rng)
    counts = probe_counts(frame, table.size, rng) if frame.cpr else np.empty(0, np.int64)
    c_rad, c_counts, crc = run_consumer(exe, angles, counts)
    b = table.budget

    # float path: the same float32 angles through Python's one evaluation
    py_rad = table.evaluate(angles.astype(np.float64))
    assert np.max(np.abs(c_rad - py_rad)) <= b.c_float_tolerance
    # ... and against the model itself, within the error budget (2% slack: the budget's
    # interpolation maximum is measured on a grid, these angles fall between its points)
    exact = m.evaluate(angles.astype(np.float64))
    assert np.max(np.abs(c_rad - exact)) <= 1.02 * (b.interpolation_max + b.quantization_max) + b.c_float_tolerance

    if frame.cpr:
        py_counts = table.lookup_counts(counts)
        if table.storage.int_max is None:
            assert np.max(np.abs(c_counts - py_counts)) <= b.c_float_tolerance
        else:  # the integer path is integer arithmetic: bit-exact
            assert np.array_equal(c_counts.astype(np.int64), py_counts)
        physical = c_counts * table.scale
        at_angle = table.evaluate(frame.counts_to_rad(counts))
        assert np.max(np.abs(physical - at_angle)) <= b.c_counts_tolerance * (1 + 1e-9)

    assert crc[0] == "crc"
    assert int(crc[1], 16) == int(crc[2], 16) == table.crc32


def test_cli_header_with_custom_name_compiles_and_checks_its_crc(tmp_path):
    path = tmp_path / "model.json"
    model(AngleFrame(cpr=16384, zero_counts=99, direction=-1)).save(path)
    out = tmp_path / "motor_a.h"
    result = CliRunner().invoke(cli, ["export-table", str(path), "-o", str(out), "--dtype", "int8", "--name", "motor_a"])
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert "motor_a_lookup_counts" in text and "MOTOR_A_CRC32" in text
    exe = compile_consumer(out, "motor_a", tmp_path)
    _, counts_out, crc = run_consumer(exe, np.zeros(1, np.float32), np.arange(-5000, 5000, 7))
    assert counts_out.size == len(range(-5000, 5000, 7))
    assert int(crc[1], 16) == int(crc[2], 16)


def test_split_header_defines_the_table_once_for_every_file_that_includes_it(tmp_path):
    """--c-source: table.c holds the one definition; two files including table.h share it (static const
    would give each translation unit its own copy of the table in flash)."""
    model(AngleFrame(cpr=16384)).save(tmp_path / "model.json")
    result = CliRunner().invoke(cli, ["export-table", str(tmp_path / "model.json"), "-o", str(tmp_path / "table.h"),
                                      "--c-source", "--dtype", "int16", "--size", "1024"])
    assert result.exit_code == 0, result.output
    users = []
    for n in (1, 2):
        user = tmp_path / f"user{n}.c"
        user.write_text(f'#include "table.h"\nfloat use{n}(float a) {{ return mavcal_cogging_lookup_rad(a); }}\n')
        users.append(user)
    main = tmp_path / "main.c"
    main.write_text('float use1(float a);\nfloat use2(float a);\n'
                    'int main(void) { return use1(0.5f) == use2(0.5f) ? 0 : 1; }\n')
    exe = tmp_path / "linked"
    cmd = [GCC, "-std=c99", *FLAGS, f"-I{tmp_path}", str(tmp_path / "table.c"), *map(str, users), str(main),
           "-o", str(exe)]
    built = subprocess.run(cmd, capture_output=True, text=True)
    assert built.returncode == 0 and built.stderr == "", built.stderr
    assert subprocess.run([str(exe)]).returncode == 0
    symbols = subprocess.run(["nm", str(exe)], capture_output=True, text=True, check=True).stdout.split("\n")
    tables = [line for line in symbols if line.endswith(" mavcal_cogging_table")]
    assert len(tables) == 1 and " R " in tables[0], tables  # one global read-only definition
