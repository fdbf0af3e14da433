"""export-table --format c-series: the harmonic series compiled with gcc against the model.

The header must compile warning-free as C99 with -Wall -Wextra -Werror -pedantic -Wconversion,
header-only and as one definition (the .c); its float path must stay within the stated max
error of the model at many angles and raw counts, and both paths must equal mavcal's
emulation bit for bit. For the gbm2804
calibration model the .c with both paths, as a user compiles it (gcc -std=c99 -Os -c), must
stay within 1 KiB (issue 16); PREFIX_NO_FLOAT / PREFIX_NO_Q must leave their path out.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mavcal.angles import AngleFrame
from mavcal.export import c_series
from mavcal.model import CoggingModel, ModelHarmonic

CONSUMER = Path(__file__).parent / "c" / "series_consumer.c"
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-O1"]
GCC = shutil.which("gcc") or shutil.which("cc")
SIZE, NM = shutil.which("size"), shutil.which("nm")
needs_cc = pytest.mark.skipif(GCC is None, reason="no C compiler")
needs_binutils = pytest.mark.skipif(GCC is None or SIZE is None or NM is None,
                                    reason="no C compiler with binutils (size, nm)")
# a gbm2804-like model: strong 84 and its multiples, slot/pole orders, eccentricity sidebands
HARMONICS = [(84, 0.0189, 0.4), (168, 0.0047, 1.9), (12, 0.0037, -0.7), (252, 0.0013, -2.3), (1, 0.0008, 0.2),
             (85, 0.0009, 1.1), (83, 0.0008, -1.0), (14, 0.0006, 0.5), (24, 0.0004, 2.0), (336, 0.00008, 0.1),
             (28, 0.00005, -2.2), (2, 0.00003, 0.9)]


def model(frame: AngleFrame) -> CoggingModel:
    return CoggingModel([ModelHarmonic(k, a, p) for k, a, p in HARMONICS], "A", frame, 12, 14, 0.095)


def build(tmp_path: Path, series, name: str, single_definition: bool) -> Path:
    header = tmp_path / f"{name}.h"
    header.write_bytes(c_series.render(series, name))
    sources = [str(CONSUMER)]
    defines = [f'-DSERIES_HEADER="{header}"', f"-DPREFIX={name}"]
    if single_definition:
        (tmp_path / f"{name}.c").write_bytes(c_series.render_source(name, header.name))
        sources.append(str(tmp_path / f"{name}.c"))
        defines.append(f"-D{name.upper()}_EXTERN")
    exe = tmp_path / f"consumer_{name}_{int(single_definition)}"
    result = subprocess.run([GCC, *FLAGS, *defines, *sources, "-o", str(exe)], capture_output=True, text=True)
    assert result.returncode == 0 and result.stderr == "", result.stderr
    return exe


def run(exe: Path, lines: list[str]) -> list[str]:
    return subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                          check=True).stdout.splitlines()


FRAMES = [AngleFrame(cpr=16384, zero_counts=1234, direction=-1), AngleFrame(cpr=4000, zero_counts=-77, direction=1)]


@needs_cc
@pytest.mark.parametrize("frame", FRAMES, ids=["pow2-reversed", "cpr4000"])
@pytest.mark.parametrize("single_definition", [False, True], ids=["header-only", "with-.c"])
def test_series_matches_the_model(tmp_path, frame, single_definition):
    m = model(frame)
    series = c_series.build_series(m, max_error=0.01)
    exe = build(tmp_path, series, "cog", single_definition)
    rng = np.random.default_rng(5)
    angles = np.concatenate([rng.uniform(-2 * np.pi, 2 * np.pi, 3000), [0.0, np.pi / 2, np.pi, 6.2831850]])
    angles = angles.astype(np.float32)
    counts = rng.integers(-3 * frame.cpr, 3 * frame.cpr, 2000)
    phases = rng.integers(0, 1 << 32, 2000, dtype=np.uint64)
    out = run(exe, [f"r {float(a).hex()}" for a in angles] + [f"c {c}" for c in counts]
              + [f"q {c}" for c in counts] + [f"p {p}" for p in phases])
    n_a, n_c = len(angles), len(counts)
    by_angle = np.array([float.fromhex(v) for v in out[:n_a]])
    by_counts = np.array([float.fromhex(v) for v in out[n_a:n_a + n_c]])
    q_counts = np.array([int(v) for v in out[n_a + n_c:n_a + 2 * n_c]])
    q_phase = np.array([int(v) for v in out[n_a + 2 * n_c:]])

    exact_angle = m.evaluate(angles.astype(np.float64))
    counts_angle = frame.counts_to_rad(counts)
    exact_counts = m.evaluate(counts_angle)
    bound = max(series.max_error_float, series.max_error_q)
    assert bound <= 0.01 * series.cogging_rms
    slack = 1e-6 * series.cogging_rms  # float32 angle rounding between grid points
    assert np.max(np.abs(by_angle - exact_angle)) <= bound + slack
    assert np.max(np.abs(by_counts - exact_counts)) <= bound + slack
    assert np.max(np.abs(q_counts * series.q_lsb - exact_counts)) <= bound + slack
    # the C code is what the emulation (and so the stated error) says, bit for bit
    assert np.array_equal(by_angle, c_series.evaluate_float(series, c_series.phase_rad(angles)))
    assert np.array_equal(by_counts, c_series.evaluate_float(series, series.phase_counts(counts)))
    assert np.array_equal(q_counts, c_series.evaluate_q(series, series.phase_counts(counts)))
    assert np.array_equal(q_phase, c_series.evaluate_q(series, phases))


def test_fewest_orders_that_meet_the_budget():
    m = model(AngleFrame(cpr=16384))
    angle = np.linspace(0, 2 * np.pi, 1 << 16, endpoint=False)
    by_amplitude = [k for k, _, _ in sorted(HARMONICS, key=lambda h: -h[1])]
    counts = []
    for budget in (0.1, 0.02, 0.005):
        series = c_series.build_series(m, max_error=budget)
        counts.append(len(series.orders))
        assert list(series.orders) == by_amplitude[:len(series.orders)]  # largest first
        assert max(series.max_error_float, series.max_error_q) <= budget * series.cogging_rms
        # one order fewer: dropping the rest already misses the budget (beyond the C arithmetic's ~1e-4)
        fewer = sum(a * np.cos(k * angle + p) for k, a, p in HARMONICS if k in series.orders[:-1])
        assert np.max(np.abs(m.evaluate(angle) - fewer)) > (budget - 2e-4) * series.cogging_rms
    assert counts[0] < counts[1] < counts[2] < len(HARMONICS)


def test_a_model_that_predicts_little_left_keeps_the_orders_its_accuracy_needs():
    """The max budget alone (1 % of the cogging RMS) would drop orders that are worth more than
    what the model leaves; the series also keeps its RMS error within a third of that."""
    import dataclasses

    plain = model(AngleFrame(cpr=16384))
    m = dataclasses.replace(plain, quality={"remaining_ripple_rms_predicted": 0.003 * plain.rms()})
    angle = np.linspace(0, 2 * np.pi, 1 << 16, endpoint=False)
    loose, series = c_series.build_series(plain), c_series.build_series(m)
    assert loose.allowance is None and len(loose.orders) < len(series.orders)
    assert series.allowance == pytest.approx(0.003 * plain.rms() / 3)
    assert series.rms_error <= series.allowance
    fewer = sum(a * np.cos(k * angle + p) for k, a, p in HARMONICS if k in series.orders[:-1])
    assert np.sqrt(np.mean((m.evaluate(angle) - fewer) ** 2)) > series.allowance


def test_the_sine_is_within_its_interpolation_error():
    """The shared Q15 sine (the C code's, bit for bit by the tests above) against sin over a turn."""
    phase = np.arange(1 << 20, dtype=np.uint64) << np.uint64(12)
    exact = 32767 * np.sin(2 * np.pi * phase.astype(np.float64) / 2**32)
    error = np.abs(c_series.sine_q15(phase) - exact)
    # linear interpolation over pi/128 steps: (pi/128)^2/8 = 7.5e-5 of 1, plus rounding of the entries
    assert np.max(error) <= 32767 * 7.6e-5 + 1.5
    assert np.array_equal(c_series.sine_q15(phase + np.uint64(1 << 31)), -c_series.sine_q15(phase))


def object_bytes(source: Path, *defines: str) -> int:
    """size(1) text + data + bss of ``source`` compiled as a user would: gcc -std=c99 -Os -c."""
    obj = source.parent / f"{source.stem}{'_'.join(defines)}.o"
    subprocess.run([GCC, "-std=c99", "-Os", "-c", *defines, str(source), "-o", str(obj)], check=True)
    text, data, bss = subprocess.run([SIZE, str(obj)], capture_output=True, text=True,
                                     check=True).stdout.splitlines()[1].split()[:3]
    return int(text) + int(data) + int(bss)


def defined_functions(source: Path, *defines: str) -> set[str]:
    obj = source.parent / "symbols.o"
    subprocess.run([GCC, *FLAGS, "-c", *defines, str(source), "-o", str(obj)], check=True)
    listing = subprocess.run([NM, str(obj)], capture_output=True, text=True, check=True).stdout
    return {line.split()[2] for line in listing.splitlines() if line.split()[1:2] == ["T"]}


@needs_binutils
@pytest.mark.parametrize("unit", [0, 1, 2])
def test_gbm2804_calibration_series_fits_in_1_kib(tmp_path, run_cli, unit):
    """Issue 16: the series of the model `calibrate --device sim://gbm2804` writes, both paths in
    one object, code + data <= 1024 B (with .eh_frame), max error <= 1 % of the cogging RMS."""
    out = tmp_path / "cal"
    done = run_cli("calibrate", "--device", f"sim://gbm2804?unit={unit}", "-o", out, "--no-verify", "--no-report",
                   "-q")
    assert done.exit_code == 0, done.output
    result = run_cli("export-table", out / "model.json", "-o", tmp_path / "cogging.h", "--format", "c-series",
                     "--c-source", "--name", "cogging")
    assert result.exit_code == 0, result.output
    stated = next(line for line in result.output.splitlines() if line.startswith("max error vs the model:"))
    errors = [float(e) for e in re.findall(r"\(([0-9.]+) %\)", stated)]
    assert len(errors) == 2 and max(errors) <= 1.0, result.output
    source = tmp_path / "cogging.c"
    assert object_bytes(source) <= 1024
    assert defined_functions(source) == {"cogging_effort", "cogging_effort_counts", "cogging_effort_q",
                                         "cogging_effort_q_phase"}


@needs_binutils
def test_a_macro_leaves_the_unused_path_out(tmp_path):
    series = c_series.build_series(model(AngleFrame(cpr=16384)))
    (tmp_path / "cog.h").write_bytes(c_series.render(series, "cog"))
    source = tmp_path / "cog.c"
    source.write_bytes(c_series.render_source("cog", "cog.h"))
    assert defined_functions(source, "-DCOG_NO_Q") == {"cog_effort", "cog_effort_counts"}
    assert defined_functions(source, "-DCOG_NO_FLOAT") == {"cog_effort_q", "cog_effort_q_phase"}
    both = object_bytes(source)
    assert object_bytes(source, "-DCOG_NO_Q") < both and object_bytes(source, "-DCOG_NO_FLOAT") < both
    neither = subprocess.run([GCC, *FLAGS, "-c", "-DCOG_NO_Q", "-DCOG_NO_FLOAT", str(source), "-o",
                              str(tmp_path / "x.o")], capture_output=True, text=True)
    assert neither.returncode != 0 and "leave nothing" in neither.stderr


def test_cli_writes_header_and_source(tmp_path, run_cli):
    path = tmp_path / "model.json"
    model(AngleFrame(cpr=16384)).save(path)
    result = run_cli("export-table", path, "-o", tmp_path / "cog.h", "--format", "c-series", "--c-source",
                     "--name", "cog")
    assert result.exit_code == 0, result.output
    assert "max error vs the model" in result.output and "cycles on a Cortex-M4F" in result.output
    header = (tmp_path / "cog.h").read_text()
    assert "float cog_effort(float angle_rad)" in header and "#include <math.h>" not in header
    assert (tmp_path / "cog.c").exists()
    bad = run_cli("export-table", path, "-o", tmp_path / "x.h", "--format", "c-series", "--size", "256")
    assert bad.exit_code == 2 and "c-series is not a table" in bad.output
