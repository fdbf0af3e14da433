"""Importers: CSV (the public format), .npy maps, MCAP recordings; bad input is one line, exit 2.

Also the real measured data in fixtures/real/ (see its README): imported and fitted
with the commands docs/fit.md documents.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavcal.errors import InputError
from mavcal.importers import read_csv, read_input, read_npy

from .conftest import FIXTURES, REPO

CSV = FIXTURES / "csv"
REAL = REPO / "fixtures" / "real"


def _one_error_line(result) -> str:
    lines = [line for line in result.output.splitlines() if line.startswith("mavcal: error")]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    return lines[0]


def test_csv_hold_file_reads_every_row():
    w = read_input(CSV / "hold_both.csv")
    assert len(w) == 1024 and w.kind == "hold" and w.effort_unit == "A"
    assert w.directions == {1, -1}
    assert w.metadata["notes"] == [] and len(w.metadata["sha256"]) == 64


def test_csv_degrees_tab_separated():
    w = read_input(CSV / "forward_deg.tsv")
    assert len(w) == 128 and w.angle_rad[1] == pytest.approx(2 * math.pi / 128)


@pytest.mark.parametrize("column, unit, cpr, scale", [
    ("angle_rev", None, None, 2 * math.pi),
    ("angle_counts", None, 4096, 2 * math.pi / 4096),
    ("angle", "deg", None, math.pi / 180),
    ("angle", None, None, 1.0),
])
def test_csv_angle_units(tmp_path, column, unit, cpr, scale):
    path = tmp_path / "a.csv"
    path.write_text(f"{column},direction,effort\n0,1,0.1\n3,1,0.2\n7,-1,0.3\n")
    w = read_csv(path, angle_unit=unit, cpr=cpr)
    assert w.angle_rad == pytest.approx(np.array([0, 3, 7]) * scale)


def test_csv_with_time_is_a_sweep_and_optional_columns_are_read(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("time_s,angle_rad,direction,effort,velocity_rad_s,temperature_c\n"
                    "0.0,0.0,1,0.1,0.5,25\n0.1,0.05,1,0.2,0.5,25.1\n")
    w = read_csv(path)
    assert w.kind == "sweep" and w.velocity_rad_s.tolist() == [0.5, 0.5] and w.temperature_c[1] == 25.1


@pytest.mark.parametrize("kwargs, message", [
    (dict(angle_unit="rad"), "column angle_deg is in deg, but --angle-unit says rad"),
    (dict(effort_unit="volts"), "effort unit must be one of A, Nm, duty"),
])
def test_csv_conflicting_units(kwargs, message):
    with pytest.raises(InputError, match=message):
        read_csv(CSV / "bad_angle_range.csv", **kwargs)


def test_counts_need_cpr(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("angle_counts,direction,effort\n0,1,0.1\n")
    with pytest.raises(InputError, match="needs --cpr"):
        read_csv(path)


@pytest.mark.parametrize("name, message", [
    ("bad_empty.csv", "empty file"),
    ("bad_header_only.csv", "header only, no data rows"),
    ("bad_missing_column.csv", "missing column 'direction'"),
    ("bad_no_header.csv", "no header row"),
    ("bad_one_point.csv", "only 1 distinct angle"),
    ("bad_inf.csv", "data row 2: effort is infinite"),
    ("bad_text_value.csv", "data row 2: effort 'abc' is not a number"),
    ("bad_direction.csv", "data row 2: direction must be +1 or -1"),
    ("bad_angle_range.csv", "data row 3: angle_deg 1e+09 is outside any sensible range"),
    ("bad_mostly_nan.csv", "3 of 4 rows have missing or NaN values"),
])
def test_bad_csv_is_one_line_naming_the_file_exit_2(run_cli, tmp_path, name, message):
    result = run_cli("fit", CSV / name, "-o", tmp_path / "m.json")
    assert result.exit_code == 2
    line = _one_error_line(result)
    assert name in line and message in line
    assert not (tmp_path / "m.json").exists()


@pytest.mark.parametrize("rows, message", [
    ("0;fwd;0,1\n", "data row 1: direction 'fwd' is not a number (+1 forward or -1 backward)"),
    ("0;1;0,1\n", "data row 1: effort '0,1' is not a number (a decimal comma? write 0.5, not 0,5)"),
])
def test_words_and_decimal_commas_are_named_as_such(run_cli, tmp_path, rows, message):
    path = tmp_path / "sheet.csv"
    path.write_text("angle_deg;direction;effort\n" + rows)
    result = run_cli("fit", path, "-o", tmp_path / "m.json")
    assert result.exit_code == 2 and message in _one_error_line(result)


def test_nan_rows_in_a_good_csv_are_reported_and_skipped(run_cli, tmp_path):
    result = run_cli("fit", CSV / "nan_rows.csv", "--slots", "12", "--poles", "14", "-o", tmp_path / "m.json")
    assert result.exit_code == 0, result.output
    assert "warning: nan_rows.csv: skipped 3 rows with missing or NaN values (11, 201, 701)" in result.output
    from mavcal.model import CoggingModel

    model = CoggingModel.load(tmp_path / "m.json")
    assert model.quality["points"] == 1021
    assert any("skipped 3 rows" in w for w in model.warnings)


def test_missing_file_and_directory(run_cli, tmp_path):
    for path, message in ((tmp_path / "nope.csv", "no such file"), (tmp_path, "is a directory")):
        result = run_cli("fit", path, "-o", tmp_path / "m.json")
        assert result.exit_code == 2 and message in _one_error_line(result)


# --- .npy maps ------------------------------------------------------------------------
def test_npy_map_is_one_forward_value_per_position(tmp_path):
    values = 0.1 * np.cos(12 * 2 * np.pi * np.arange(512) / 512)
    np.save(tmp_path / "m.npy", values)
    w = read_npy(tmp_path / "m.npy", cpr=4096)
    assert w.kind == "map" and w.directions == {1} and w.frame.cpr == 4096
    assert w.angle_rad[3] == pytest.approx(2 * np.pi * 3 / 512) and w.effort == pytest.approx(values)


def test_npy_nan_entries_are_skipped_and_reported(tmp_path):
    values = np.ones(64)
    values[[5, 9]] = np.nan
    np.save(tmp_path / "m.npy", values)
    w = read_input(tmp_path / "m.npy")
    assert len(w) == 62 and "skipped 2 entries" in w.metadata["notes"][0]


@pytest.mark.parametrize("make, message", [
    (lambda p: np.save(p, np.zeros((4, 8))), "a 1-D array"),
    (lambda p: np.save(p, np.array([{"a": 1}], dtype=object)), "holds Python objects"),
    (lambda p: p.write_bytes(b"\x93NUMPY garbage"), "not a readable .npy file"),
    (lambda p: np.save(p, np.r_[1.0, np.inf, np.zeros(62)]), "entry 1 is infinite"),
    (lambda p: np.save(p, np.ones(100)), "--cpr 4096 is not a multiple of the 100 map entries (entries that are "
                                         "not whole counts apart, as ODrive 0.5's 3600 bins: leave --cpr out"),
])
def test_bad_npy_exit_2(run_cli, tmp_path, make, message):
    path = tmp_path / "bad.npy"
    make(path)
    result = run_cli("fit", path, "--cpr", "4096", "-o", tmp_path / "m.json")
    assert result.exit_code == 2
    line = _one_error_line(result)
    assert "bad.npy" in line and message in line


# --- MCAP -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_recording(tmp_path_factory):
    from click.testing import CliRunner

    from mavcal.cli import cli

    path = tmp_path_factory.mktemp("rec") / "small.mcap"
    result = CliRunner().invoke(cli, ["collect", "--device", "sim://gbm2804?seed=3", "--points", "64", "-o", str(path)])
    assert result.exit_code == 0, result.output
    return path


def test_mcap_recording_imports_with_its_metadata(small_recording):
    w = read_input(small_recording)
    assert w.kind == "hold" and len(w) == 128 and w.directions == {1, -1}
    assert w.metadata["profile"]["profile"]["name"] == "gbm2804"
    assert w.frame.cpr == 16384 and w.metadata["notes"] == []


@pytest.mark.parametrize("damage, message", [
    (lambda raw: raw[: len(raw) // 2], "truncated"),
    (lambda raw: raw[:40] + bytes(200) + raw[240:], "recording"),
    (lambda raw: b"not an mcap file at all", "not a readable MCAP recording"),
])
def test_damaged_mcap_exit_2(run_cli, tmp_path, small_recording, damage, message):
    path = tmp_path / "damaged.mcap"
    path.write_bytes(damage(small_recording.read_bytes()))
    result = run_cli("fit", path, "-o", tmp_path / "m.json")
    assert result.exit_code == 2
    line = _one_error_line(result)
    assert "damaged.mcap" in line and message in line


def test_mcap_that_is_not_a_mavcal_recording_exit_2(run_cli, tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/x", "json", schema)
        writer.add_message(channel, 0, b"{}", 0)
        writer.finish()
    result = run_cli("fit", path, "-o", tmp_path / "m.json")
    assert result.exit_code == 2
    assert "other.mcap: not a mavcal recording" in _one_error_line(result)


# --- real measured data -------------------------------------------------------------------
def _real(*parts):
    path = REAL.joinpath(*parts)
    assert path.exists(), f"{path} is missing: the real data set fixtures/real/ is part of the repository"
    return path


def test_real_odrive_map_imports_and_fits_12_slot_14_pole_orders(run_cli, tmp_path):
    from mavcal.model import CoggingModel

    result = run_cli("fit", _real("siteks-odrive", "cm.npy"), "--cpr", "32768", "--slots", "12", "--poles", "14",
                     "-o", tmp_path / "cm.json")
    assert result.exit_code == 0, result.output
    model = CoggingModel.load(tmp_path / "cm.json")
    orders = {h.order: h.amplitude for h in model.harmonics}
    assert {12, 14, 36, 48, 84} <= set(orders)
    assert max(orders, key=orders.get) == 12
    assert model.directions == "forward" and any("forward data only" in w for w in model.warnings)


def test_real_servo_sweep_converts_to_csv_and_fits_order_6(run_cli, tmp_path):
    """The conversion docs/fit.md gives (an awk one-liner), done here in Python."""
    raw = np.loadtxt(_real("adamb314-servoproject", "motorCoggingTorque.txt"))
    csv = tmp_path / "servo.csv"
    direction = np.where(np.arange(len(raw)) < 3220, 1, -1)
    with csv.open("w") as handle:
        handle.write("time_s,effort,angle_counts,direction\n")
        for (t, _, u, counts), d in zip(raw, direction):
            handle.write(f"{float(t)!r},{float(u)!r},{float(counts)!r},{d}\n")
    result = run_cli("fit", csv, "--cpr", "2048", "--effort-unit", "duty", "-o", tmp_path / "servo.json")
    assert result.exit_code == 0, result.output
    from mavcal.model import CoggingModel

    model = CoggingModel.load(tmp_path / "servo.json")
    orders = {h.order: h.amplitude for h in model.harmonics}
    assert max(orders, key=orders.get) == 6 and 3 in orders
    assert 60 < model.friction["scalar"] < 80  # README: about +/-70 units between directions
