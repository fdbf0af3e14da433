"""export-table --format c-series: the harmonic series compiled with gcc against the model.

The header must compile warning-free as C99 with -Wall -Wextra -Werror -pedantic -Wconversion,
header-only and as one definition (the .c); its float path must stay within the stated max
error of the model at many angles and raw counts, and do exactly what mavcal's float32
emulation does; its integer path must equal the emulation bit for bit.
"""

from __future__ import annotations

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
GCC = shutil.which("gcc") or "gcc"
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
    # the C code is what the emulation (and so the stated error) says, operation by operation
    assert np.allclose(by_angle, c_series.evaluate_float(series, c_series.phase_rad(angles)), rtol=0, atol=1e-7)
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
