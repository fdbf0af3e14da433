"""``mavcal export-table`` and the table library: semantics, sizing, budget, formats, bad input."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import zlib

import numpy as np
import pytest
from click.testing import CliRunner

from mavcal.angles import AngleFrame
from mavcal.cli import cli
from mavcal.device import CompensationTable
from mavcal.errors import InputError
from mavcal.export import moteus, odrive, render_table, write_table
from mavcal.model import CoggingModel, ModelHarmonic
from mavcal.sim.kernel import table_lookup
from mavcal.table import MAX_SIZE, build_table, load_table

KT = 0.095
FRAME = AngleFrame(cpr=16384, zero_counts=1234)


def model(frame: AngleFrame = FRAME, kt: float | None = KT, unit: str = "A") -> CoggingModel:
    return CoggingModel(
        harmonics=[ModelHarmonic(84, 0.0189, 0.4), ModelHarmonic(168, 0.0047, 1.9), ModelHarmonic(12, 0.0037, -0.7),
                   ModelHarmonic(252, 0.0013, -2.3)],
        effort_unit=unit, frame=frame, kt_nm_per_a=kt, quality={"cogging_rms": 0.0139},
        provenance={"inputs": ["run1.mcap"]},
    )


@pytest.fixture
def model_file(tmp_path):
    path = tmp_path / "model.json"
    model().save(path)
    return path


def export(*args):
    return CliRunner().invoke(cli, ["export-table", *map(str, args)])


# --- semantics and sizing ------------------------------------------------------------------
def test_entries_interpolate_closest_to_the_model_and_like_the_simulator_firmware():
    """The entries are the least-squares fit of the interpolated table to the model (not its
    samples): a brute-force solve over the hat functions on the budget's grid gives the same."""
    m = model()
    size = 64  # order 84 and up alias: the solve must hold them too
    table = build_table(m, size=size)
    grid = 2 * np.pi * np.arange(table.budget.grid_points) / table.budget.grid_points
    hats = np.stack([CompensationTable(np.eye(size)[i]).evaluate(grid) for i in range(size)], axis=1)
    best, *_ = np.linalg.lstsq(hats, m.evaluate(grid), rcond=None)
    assert np.allclose(table.values, best, atol=1e-12)
    samples = m.evaluate(2 * np.pi * np.arange(size) / size)
    assert table.budget.total_rms < 0.9 * np.sqrt(np.mean((hats @ samples - m.evaluate(grid)) ** 2))
    probe = np.random.default_rng(1).uniform(-10, 10, 200)
    sim = np.array([table_lookup(table.values, a) for a in probe])  # the simulator's firmware lookup
    assert np.allclose(table.evaluate(probe), sim, atol=1e-15)


def test_auto_size_is_the_smallest_power_of_two_meeting_the_target():
    m = model()
    for fraction in (0.01, 0.05):
        table = build_table(m, max_interp_error=fraction)
        target = fraction * m.rms()
        assert table.budget.target == pytest.approx(target)
        assert table.budget.interpolation_max <= target
        assert build_table(m, size=table.size // 2).budget.interpolation_max > target
    assert build_table(m, max_interp_error=0.05).size < build_table(m, max_interp_error=0.01).size


def test_budget_totals_are_measured_against_the_model():
    m = model()
    for dtype in ("float32", "int16", "int8"):
        table = build_table(m, size=2048, dtype=dtype)
        b = table.budget
        angle = np.random.default_rng(2).uniform(0, 2 * np.pi, 20000)
        err = np.abs(table.evaluate(angle) - m.evaluate(angle))
        assert err.max() <= 1.02 * (b.interpolation_max + b.quantization_max)
        assert b.total_max <= b.interpolation_max + b.quantization_max + 1e-15
        if dtype != "float32":
            assert b.quantization_max <= 0.5 * table.scale * (1 + 1e-6)
            assert np.max(np.abs(table.stored)) == table.storage.int_max  # the finest scale holding the range


def test_units_conversion_and_compensation_table():
    m = model()
    amps = build_table(m, size=512)
    nm = build_table(m, size=512, units="Nm")
    assert np.allclose(nm.values, amps.values * KT, rtol=1e-6)
    comp = nm.to_compensation_table("A")
    assert isinstance(comp, CompensationTable) and comp.units == "A"
    assert np.allclose(comp.values, amps.values, rtol=1e-6)
    duty = build_table(m, size=512, units="duty", bus_voltage_v=12.0, phase_resistance_ohm=10.0)
    assert np.allclose(duty.values, amps.values * 10.0 / 12.0, rtol=1e-6)
    with pytest.raises(InputError, match="torque constant"):
        build_table(model(kt=None), size=512, units="Nm")
    with pytest.raises(InputError, match="bus voltage"):
        build_table(m, size=512, units="duty")


# --- formats -------------------------------------------------------------------------------
def test_json_round_trip_and_crc_check(tmp_path):
    table = build_table(model(), dtype="int16")
    path = write_table(table, tmp_path / "t.json", "json")
    doc = json.loads(path.read_text())
    for key in ("size", "dtype", "scale", "units", "values", "angle_frame", "quality", "provenance", "crc32"):
        assert key in doc
    assert doc["provenance"]["model"] == {"inputs": ["run1.mcap"]} and doc["quality"] == {"cogging_rms": 0.0139}
    back = load_table(path)
    assert back.crc32 == table.crc32 == doc["crc32"]
    assert np.array_equal(back.values, table.values) and back.frame == table.frame
    assert np.allclose(back.to_compensation_table("Nm").values, table.values * KT)
    doc["values"][7] += 1
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="crc32 mismatch"):
        load_table(path)


def test_float32_json_reads_back_bit_exact(tmp_path):
    table = build_table(model(), size=256)
    back = load_table(write_table(table, tmp_path / "t.json", "json"))
    assert back.payload == table.payload


def test_binary_layout_as_documented(tmp_path):
    table = build_table(model(frame=AngleFrame(cpr=16384, zero_counts=-5, direction=-1)), size=128, dtype="int8",
                        units="Nm")
    data = write_table(table, tmp_path / "t.bin", "bin").read_bytes()
    (magic, version, header_len, size, dtype, units, direction, _, scale, cpr, zero, length, crc) = struct.unpack_from(
        "<4sHHIBBbBfIiII", data)
    assert (magic, version, header_len, size, dtype, units, direction) == (b"MVCT", 1, 48, 128, 3, 2, -1)
    assert (cpr, zero, length) == (16384, -5, 128)
    assert scale == np.float32(table.scale)
    assert struct.unpack_from("<I", data, 44)[0] == zlib.crc32(data[:44])
    payload = data[48:48 + length]
    assert len(data) == 48 + length + 128  # the trace trailer follows the payload
    assert len(payload) == length and zlib.crc32(payload) == crc == table.crc32
    assert np.array_equal(np.frombuffer(payload, "i1"), table.stored)


def test_csv_rows(tmp_path):
    table = build_table(model(), size=64, dtype="int16")
    lines = write_table(table, tmp_path / "t.csv", "csv").read_text().splitlines()
    assert lines[0] == "index,angle_rad,stored,effort_A" and len(lines) == 65
    rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert np.array_equal(rows[:, 0], np.arange(64))
    assert np.allclose(rows[:, 1], 2 * np.pi * np.arange(64) / 64)
    assert np.array_equal(rows[:, 2] * table.scale, rows[:, 3])


def test_moteus_conf_lines_follow_moteus_semantics():
    m = model()
    table = build_table(m)
    lines = render_table(table, "moteus").decode().splitlines()
    assert lines[0].startswith("conf set motor.cogging_dq_scale ") and lines[-1] == "conf write"
    scale = float(lines[0].split()[-1])
    comp = np.array([int(line.split()[-1]) for line in lines[1:-1]])
    assert [line.split()[2] for line in lines[1:-1]] == [f"motor.cogging_dq_comp.{i}" for i in range(1024)]
    assert np.max(np.abs(comp)) == 127
    # entry i is at raw encoder position i/1024 turn (mavcal angle 2*pi*(i/1024 - zero/cpr)): the int8
    # rounding of the least-squares fit of moteus's interpolation to the model, anchored there
    from mavcal.table import least_squares_entries

    dense = 2 * np.pi * (np.arange(1024 * 16) / (1024 * 16) - FRAME.zero_counts / FRAME.cpr)
    best = least_squares_entries(m.evaluate(dense), 16)
    assert np.max(np.abs(comp * scale - best)) <= 0.5 * scale + 3 * table.budget.total_max
    # moteus's own lookup of that map (linear between left and right bins), against the model
    vendor = moteus.sample(table)
    angle = np.random.default_rng(3).uniform(0, 2 * np.pi, 5000)
    x = np.mod(angle / (2 * np.pi) + FRAME.zero_counts / FRAME.cpr, 1.0) * 1024
    left = np.floor(x).astype(int)
    by_hand = (comp[left] + (x - left) * (comp[(left + 1) % 1024] - comp[left])) * scale
    assert np.allclose(vendor.evaluate(angle), by_hand, atol=1e-12)
    # closer to the model than moteus interpolating the model's own samples at those positions
    samples = CompensationTable(m.evaluate(dense[::16]))
    sampled = samples.evaluate(angle + 2 * np.pi * FRAME.zero_counts / FRAME.cpr) - m.evaluate(angle)
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(by_hand - m.evaluate(angle)) < 0.8 * rms(sampled)


def test_moteus_needs_amps_and_odrive_needs_newton_metres():
    table = build_table(model(kt=None), size=1024, units="A")
    render_table(table, "moteus")
    with pytest.raises(InputError, match="torque constant"):
        render_table(table, "odrive")


def test_odrive_list_is_3600_torques_at_bin_centres():
    m = model()
    table = build_table(m)
    values = np.array(json.loads(render_table(table, "odrive")))
    assert values.shape == (3600,)
    centres = (np.arange(3600) + 0.5) / 3600
    expected = KT * m.evaluate(2 * np.pi * (centres - FRAME.zero_counts / FRAME.cpr))
    assert np.max(np.abs(values - expected)) <= KT * table.budget.total_max + 1e-9
    angle = np.random.default_rng(4).uniform(0, 2 * np.pi, 5000)
    step = 2 * np.pi * KT * sum(h.order * h.amplitude for h in m.harmonics) / 3600 / 2  # slope bound x half a bin
    assert np.max(np.abs(odrive.sample(table).evaluate(angle) - KT * m.evaluate(angle))) <= step + KT * table.budget.total_max


def test_exports_are_byte_stable(model_file, tmp_path):
    for fmt, suffix in (("c", "h"), ("json", "json"), ("csv", "csv"), ("bin", "bin"), ("moteus", "cfg"), ("odrive", "json")):
        first, second = tmp_path / f"a.{suffix}", tmp_path / f"b.{suffix}"
        for out in (first, second):
            assert export(model_file, "-o", out, "--format", fmt, *(["--allow-lossy"] if fmt in ("moteus", "odrive") else [])).exit_code == 0
        assert first.read_bytes() == second.read_bytes(), fmt


# --- the command ---------------------------------------------------------------------------
def test_cli_reports_chosen_size_and_budget(model_file, tmp_path):
    out = tmp_path / "table.h"
    result = export(model_file, "-o", out, "--dtype", "int16")
    assert result.exit_code == 0, result.output
    size = build_table(model(), dtype="int16").size
    assert f"size: auto -> {size}" in result.output
    for row in ("interpolation", "quantization (storage)", "total, measured"):
        assert row in result.output
    assert f"#define MAVCAL_COGGING_SIZE {size}u" in out.read_text()


def test_cli_fixed_size_and_format_from_suffix(model_file, tmp_path):
    out = tmp_path / "t.json"
    result = export(model_file, "-o", out, "--size", "256", "--units", "Nm", "--max-interp-error", "5%")
    assert result.exit_code == 0, result.output
    table = load_table(out)
    assert (table.size, table.units, table.dtype) == (256, "Nm", "float32")


def test_cli_vendor_format_prints_what_it_loses(model_file, tmp_path):
    result = export(model_file, "-o", tmp_path / "m.cfg", "--format", "moteus", "--allow-lossy")
    assert result.exit_code == 0, result.output
    assert "moteus map: error of the moteus firmware's lookup vs the model" in result.output


def test_a_vendor_map_says_what_compensating_through_it_leaves(tmp_path):
    m = _predicting(0.005)
    path = tmp_path / "m.json"
    m.save(path)
    for fmt, units in (("moteus", "A"), ("odrive", "Nm")):
        doc = json.loads(export(path, "-o", tmp_path / f"{fmt}.out", "--format", fmt, "--allow-lossy", "--json").output)
        vendor = doc["vendor_map"]
        factor = 1.0 if units == "A" else KT
        assert vendor["model_remaining_rms"] == pytest.approx(0.005 * m.rms() * factor, rel=1e-9)
        assert 0 < vendor["rms_error"] <= vendor["max_error"]
        assert vendor["remaining_with_map_rms"] == pytest.approx(math.hypot(vendor["model_remaining_rms"],
                                                                            vendor["rms_error"]))


def _bad_model(tmp_path, **changes):
    doc = model().as_dict()
    doc.update(changes)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("case", [
    "schema", "version", "size-not-power-of-two", "size-too-large", "size-text", "dtype-cannot-hold", "dtype-unknown",
    "scale-text", "scale-on-float", "units-need-kt", "duty-needs-bus", "vendor-size", "bad-name", "no-such-model", "not-json", "no-format",
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, model_file, case):
    out = tmp_path / "out.h"
    out.write_bytes(b"previous table\n")  # an earlier export must survive a failed one
    m = model_file
    args = {
        "schema": lambda: [_bad_model(tmp_path, schema="someone.else")],
        "version": lambda: [_bad_model(tmp_path, version=2)],
        "size-not-power-of-two": lambda: [m, "--size", "1000"],
        "size-too-large": lambda: [m, "--size", str(2 * MAX_SIZE)],
        "size-text": lambda: [m, "--size", "big"],
        "dtype-cannot-hold": lambda: [m, "--dtype", "int8", "--scale", "1e-5"],
        "dtype-unknown": lambda: [m, "--dtype", "int32"],
        "scale-text": lambda: [m, "--dtype", "int16", "--scale", "tiny"],
        "scale-on-float": lambda: [m, "--scale", "1e-6"],
        "units-need-kt": lambda: [_bad_model(tmp_path, motor={"slots": 12, "poles": 14, "kt_nm_per_a": None}), "--units", "Nm"],
        "duty-needs-bus": lambda: [m, "--units", "duty"],
        "vendor-size": lambda: [m, "--format", "moteus", "--size", "64"],
        "bad-name": lambda: [m, "--name", "9lives"],
        "no-such-model": lambda: [tmp_path / "missing.json"],
        "not-json": lambda: [out],
        "no-format": lambda: [m, "-o", tmp_path / "t.weird"],
    }[case]()
    target = [] if "-o" in args else ["-o", out]
    result = export(*args, *target)
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavcal: error: "), result.output
    assert "Traceback" not in result.output
    assert out.read_bytes() == b"previous table\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        {"model.json", "out.h", *(["bad.json"] if case in ("schema", "version", "units-need-kt") else [])})


def test_duty_export_with_bus_voltage_and_resistance(model_file, tmp_path):
    out = tmp_path / "t.json"
    result = export(model_file, "-o", out, "--units", "duty", "--bus-voltage", "12", "--phase-resistance", "10")
    assert result.exit_code == 0, result.output
    table = load_table(out)
    assert table.units == "duty" and table.motor.bus_voltage_v == 12.0
    assert math.isclose(table.to_compensation_table("A").values[3], load_table(out).values[3] * 12.0 / 10.0)


def test_nm_tables_of_a_model_without_kt_take_it_from_the_command_line(tmp_path):
    """An ODrive map fitted without a profile records no kt: its Nm table (and ODrive's own map,
    which is in Nm) needs --kt; given, the entries are the A entries times kt; a kt other than the
    one a model records is refused, the recorded one is accepted."""
    plain = tmp_path / "plain.json"
    model(kt=None).save(plain)
    result = export(plain, "-o", tmp_path / "nm.json", "--units", "Nm")
    assert result.exit_code == 2 and "give --kt" in result.output and not (tmp_path / "nm.json").exists()
    assert export(plain, "-o", tmp_path / "a.json", "--size", "1024").exit_code == 0
    result = export(plain, "-o", tmp_path / "nm.json", "--units", "Nm", "--kt", "0.05", "--size", "1024")
    assert result.exit_code == 0, result.output
    amps, newton_metres = load_table(tmp_path / "a.json"), load_table(tmp_path / "nm.json")
    assert newton_metres.units == "Nm" and newton_metres.motor.kt_nm_per_a == 0.05
    assert np.allclose(newton_metres.values, amps.values * 0.05, rtol=1e-6, atol=1e-9)
    result = export(plain, "-o", tmp_path / "od.json", "--format", "odrive", "--kt", "0.05", "--allow-lossy")
    assert result.exit_code == 0, result.output
    recorded = tmp_path / "recorded.json"
    model().save(recorded)
    result = export(recorded, "-o", tmp_path / "x.json", "--units", "Nm", "--kt", "0.05")
    assert result.exit_code == 2 and f"differs from the model's kt, {KT:g} Nm/A" in result.output
    assert export(recorded, "-o", tmp_path / "x.json", "--units", "Nm", "--kt", str(KT)).exit_code == 0


def test_smallest_table_is_the_narrowest_dtype_within_the_error_target():
    from mavcal.table import build_smallest_table

    model = CoggingModel([ModelHarmonic(84, 0.02, 0.4), ModelHarmonic(168, 0.005, 1.0), ModelHarmonic(12, 0.004, -0.3)],
                         "A", AngleFrame(cpr=16384))
    loose = build_smallest_table(model, max_total_error=0.02)
    assert loose.dtype == "int8" and loose.budget.total_max <= 0.02 * loose.budget.cogging_rms
    # just below what int8 reaches at that size: the next wider dtype, at the same size
    int8 = build_table(model, size=loose.size, dtype="int8").budget
    tight = build_smallest_table(model, max_total_error=0.99 * int8.total_max / int8.cogging_rms)
    assert tight.dtype == "int16" and tight.size == loose.size
    assert tight.stored.nbytes == 2 * loose.stored.nbytes
    assert build_smallest_table(model, max_total_error=1e-9).dtype == "float32"


def _predicting(remaining_fraction: float) -> CoggingModel:
    """The test model, saying it leaves ``remaining_fraction`` of its cogging RMS (as fit's do)."""
    m = model()
    return dataclasses.replace(m, quality={"remaining_ripple_rms_predicted": remaining_fraction * m.rms()})


@pytest.mark.parametrize("remaining", [0.002, 0.006, 0.03])
def test_auto_table_is_the_fewest_bytes_adding_at_most_a_third_of_what_the_model_leaves(remaining):
    from mavcal.table import ADDED_RIPPLE_SHARE, DTYPES, build_smallest_table

    m = _predicting(remaining)
    table = build_smallest_table(m)
    b = table.budget
    assert b.model_remaining_rms == pytest.approx(remaining * m.rms())
    assert b.allowance == pytest.approx(ADDED_RIPPLE_SHARE * remaining * m.rms())
    assert b.total_rms <= b.allowance and b.total_max <= 0.02 * b.cogging_rms
    assert b.remaining_with_table_rms <= 1.06 * b.model_remaining_rms
    # nothing smaller meets it: every dtype at every size of fewer bytes misses the allowance
    for dtype, storage in DTYPES.items():
        size = table.size
        while size >= 2:
            if size * storage.itemsize < table.stored.nbytes:
                smaller = build_table(m, size=size, dtype=dtype).budget
                assert smaller.total_rms > smaller.allowance or smaller.total_max > 0.02 * smaller.cogging_rms
            size //= 2


def test_auto_table_stays_within_what_the_device_holds_and_says_what_it_costs(tmp_path):
    from mavcal.table import build_smallest_table

    m = _predicting(0.002)
    full = build_smallest_table(m)
    capped = build_smallest_table(m, max_size=full.size - 1)  # e.g. a device holding 3000 entries of 4096
    assert capped.size == full.size // 2 and capped.budget.total_rms > capped.budget.allowance
    # a model that predicts nothing keeps the interpolation target alone, as before
    plain = build_smallest_table(model())
    assert plain.budget.allowance is None and plain.dtype == "int8" and plain.size < full.size
    path = tmp_path / "m.json"
    m.save(path)
    forced = export(path, "-o", tmp_path / "t.json", "--size", str(full.size // 2), "--dtype", "int8")
    assert forced.exit_code == 0, forced.output
    assert "model leaves (predicted RMS)" in forced.output and "with this table (RMS)" in forced.output
    assert "more than its allowance" in forced.output
    auto = export(path, "-o", tmp_path / "t.json")
    assert auto.exit_code == 0 and "more than its allowance" not in auto.output
    loaded = load_table(tmp_path / "t.json")
    assert (loaded.size, loaded.dtype) == (full.size, full.dtype)
    assert loaded.budget.model_remaining_rms == pytest.approx(full.budget.model_remaining_rms, rel=1e-9)


# --- traceability and honest vendor maps (issue 13) ------------------------------------------
TRACED = {"device_serial_number": "M-0042", "calibrated_utc": "2026-12-15T00:35:07.5+00:00", "temperature_c": 31.4,
          "mavcal_version": "0.1.0"}


def test_every_format_says_which_motor_the_table_is_for(tmp_path):
    m = model()
    m.provenance = dict(TRACED)
    table = build_table(m, size=128, dtype="int8")
    header = write_table(table, tmp_path / "t.h", "c").read_text()
    for line in ('#define MAVCAL_COGGING_SERIAL "M-0042"', '#define MAVCAL_COGGING_CALIBRATED_UTC "2026-12-15T00:35:07Z"',
                 '#define MAVCAL_COGGING_TEMPERATURE_C "31.4"', f'#define MAVCAL_COGGING_MODEL_SHA256 '
                 f'"{table.provenance["model_sha256"]}"'):
        assert line in header, line
    trace = json.loads(write_table(table, tmp_path / "t.json", "json").read_text())["trace"]
    assert trace == {"serial_number": "M-0042", "calibrated_utc": "2026-12-15T00:35:07Z", "temperature_c": 31.4,
                     "mavcal_version": table.provenance["mavcal_version"],
                     "model_sha256": table.provenance["model_sha256"]}
    data = write_table(table, tmp_path / "t.bin", "bin").read_bytes()
    trailer = data[48 + 128:]  # after the header and 128 int8 entries
    magic, length, _, serial, utc, temperature, version, digest = struct.unpack_from("<4sHH32s24sf16s32s", trailer)
    assert (magic, length, len(trailer)) == (b"MVTR", 128, 128)
    assert serial.rstrip(b"\0") == b"M-0042" and utc.rstrip(b"\0") == b"2026-12-15T00:35:07Z"
    assert temperature == pytest.approx(31.4) and version.rstrip(b"\0") == table.provenance["mavcal_version"].encode()
    assert digest.hex() == table.provenance["model_sha256"]
    assert struct.unpack_from("<I", trailer, 124)[0] == zlib.crc32(trailer[:124])


def test_a_vendor_map_over_the_budget_exits_5_and_writes_nothing(model_file, tmp_path):
    out = tmp_path / "m.cfg"
    result = export(model_file, "-o", out, "--format", "moteus")
    assert result.exit_code == 5 and not out.exists()
    assert "% of the cogging RMS (budget 1 %)" in result.output and "--allow-lossy" in result.output
    # the budget printed is the vendor map's own error, not the intermediate table's
    assert "interpolation target" not in result.output


def test_a_smooth_model_fits_the_vendor_maps_within_budget(tmp_path):
    smooth = CoggingModel(harmonics=[ModelHarmonic(12, 0.02, 0.3), ModelHarmonic(2, 0.01, 1.0)], effort_unit="A",
                          frame=FRAME, kt_nm_per_a=KT)
    path = tmp_path / "smooth.json"
    smooth.save(path)
    for fmt in ("moteus", "odrive"):
        result = export(path, "-o", tmp_path / f"{fmt}.out", "--format", fmt, "--max-interp-error", "5%", "--json")
        assert result.exit_code == 0, result.output
        doc = json.loads(result.output)
        assert doc["vendor_map"]["within_budget"] and doc["vendor_map"]["fraction_of_cogging_rms"] <= 0.05
