"""Parallel calibration and the fleet commands, end to end through the CLI on simulated units.

The six-unit run (--jobs 3 into SQLite) is done once per module and read by several tests;
collections are the normal calibrate chain, only verification is lighter (31 points) and
no HTML report is rendered per unit.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from mavcal.analysis.fleet import fit_through_origin, fleet_yield, residual_outliers
from mavcal.report.fleet import fleet_document
from mavcal.store import RunRecord, Store

from .db_backends import postgres_database, sqlite_url
from .test_store import run

FAST = ("--no-report", "--verify-points", "31", "--format", "json", "--quiet")
PRICES = [9.5, 11.0, 12.5, 14.0, 15.5, 17.0]


PROFILE = "drone1306"  # the lightest shipped profile to calibrate (fewest harmonics to fit)


def unit_url(k: int) -> str:
    return f"sim://{PROFILE}?unit={k}&seed={100 + k}"


def serial(k: int) -> str:
    return f"SIM-{PROFILE.upper()}-{k:05d}"


@pytest.fixture(scope="module")
def six_units(tmp_path_factory):
    """Six units listed in a --devices file (each with its price), calibrated three at a time."""
    from click.testing import CliRunner

    from mavcal.cli import cli

    base = tmp_path_factory.mktemp("fleet")
    devices = base / "devices.txt"
    devices.write_text("# bench 2, six motors of one batch\n"
                       + "".join(f"{unit_url(k)}  price={p}\n" for k, p in enumerate(PRICES, 1)) + "\n")
    db = sqlite_url(base)
    result = CliRunner().invoke(cli, ["calibrate", "--devices", str(devices), "--jobs", "3", "-o", str(base / "out"),
                                      "--db", db, "--tag", "batch=T1", *FAST], catch_exceptions=False)
    return base, db, result


def test_six_units_in_parallel_all_pass_into_their_own_directories(six_units):
    base, db, result = six_units
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[-1] == "6 of 6 units passed"
    serials = [serial(k) for k in range(1, 7)]
    for k, name in enumerate(serials, 1):
        row = next(line for line in lines if line.startswith(f"#{k} "))
        assert unit_url(k) in row and name in row and " PASS " in row
        summary = json.loads((base / "out" / name / "summary.json").read_text())
        assert summary["verify"]["pass"] is True
        assert (base / "out" / name / "table.json").is_file()
    with Store(db) as store:
        runs = store.runs()
    assert sorted(r.serial for r in runs) == serials
    assert {r.serial: r.tags for r in runs} == {s: {"batch": "T1", "price": str(p)} for s, p in zip(serials, PRICES)}
    assert all(r.outcome == "pass" and r.model_json and r.table_crc32 and r.device_time_s > 0 for r in runs)


def test_fleet_report_shows_six_serials_trr_down_and_the_fit(six_units, run_cli, tmp_path):
    base, db, _ = six_units
    html, fleet_json = tmp_path / "fleet.html", tmp_path / "fleet.json"
    result = run_cli("fleet", "report", "--db", db, "-o", html, "--json", fleet_json, "--x", "price")
    assert result.exit_code == 0, result.output
    doc = json.loads(fleet_json.read_text())
    units = doc["units"]
    assert [u["serial"] for u in units] == [serial(k) for k in range(1, 7)]
    assert all(0 < u["trr_after"] < u["trr_before"] for u in units)
    assert 0 < doc["fit"]["slope"] < 1 and doc["fit"]["r2"] is not None and doc["fit"]["points"] == 6
    expected = fit_through_origin(np.array([u["trr_before"] for u in units]), np.array([u["trr_after"] for u in units]))
    assert doc["fit"]["slope"] == pytest.approx(expected.slope) and doc["fit"]["r2"] == pytest.approx(expected.r2)
    assert doc["yield"] == {"passed": 6, "units": 6, "percent": 100.0}
    assert sorted(doc["x"]["values"].values()) == PRICES and doc["x"]["missing"] == []
    page = html.read_text()
    assert "Table 5.1" in page and "Fig 5.13" in page and "Fig 5.8" in page and page.count("data:image/png") == 2
    assert all(serial(k) in result.output for k in range(1, 7))
    assert "TRR after = " in result.output and "yield 6/6" in result.output


def test_fleet_list_show_and_export(six_units, run_cli, tmp_path):
    base, db, _ = six_units
    listed = run_cli("fleet", "list", "--db", db, "--tag", "price=12.5", "--json")
    assert listed.exit_code == 0, listed.output
    assert [r["serial"] for r in json.loads(listed.output)] == [serial(3)]
    assert run_cli("fleet", "list", "--db", db, "--profile", "arm5208").output.strip() == "no runs recorded match"
    shown = run_cli("fleet", "show", serial(2), "--db", db)
    assert shown.exit_code == 0 and "calibrate" in shown.output and "CRC-32 0x" in shown.output
    assert run_cli("fleet", "show", "NOPE", "--db", db).exit_code == 2
    for name in ("runs.csv", "runs.parquet"):
        result = run_cli("fleet", "export", "--db", db, "-o", tmp_path / name)
        assert result.exit_code == 0, result.output
        frame = pd.read_csv(tmp_path / name) if name.endswith("csv") else pd.read_parquet(tmp_path / name)
        assert len(frame) == 6 and sorted(frame["tag_price"].astype(float)) == PRICES
        assert (frame["trr_after"] < frame["trr_before"]).all()


def test_verify_records_its_run_beside_the_calibrations(six_units, run_cli):
    base, db, _ = six_units
    table = base / "out" / serial(4) / "table.json"
    result = run_cli("verify", "--device", unit_url(4), table, "--points", "13", "--no-sweep", "--quiet",
                     "--db", db, "--tag", "station=S9")
    assert result.exit_code == 0, result.output
    with Store(db) as store:
        (row,) = store.runs(kind="verify")
    assert row.serial == serial(4) and row.tags == {"station": "S9"} and row.outcome == "pass"
    assert 0 < row.trr_after < row.trr_before and row.table_path == str(table.resolve())


def test_one_unit_failing_does_not_stop_the_others(run_cli, tmp_path):
    db = sqlite_url(tmp_path)
    # one at a time, the failing unit first: the second runs only if the first's failure stops nothing
    result = run_cli("calibrate", "--device", f"{unit_url(8)}&inject=disconnect@cmd3", "--device", unit_url(7),
                     "--jobs", "1", "-o", tmp_path / "out", "--db", db, *FAST)
    assert result.exit_code == 3, result.output  # the failing unit's code: device unreachable
    lines = result.output.splitlines()
    assert " ERROR 3 " in next(line for line in lines if line.startswith("#1 "))
    assert " PASS " in next(line for line in lines if line.startswith("#2 "))
    assert "1 of 2 units passed" in result.output and "Traceback" not in result.output
    with Store(db) as store:
        outcomes = {r.serial: (r.outcome, r.exit_code) for r in store.runs()}
    assert outcomes == {serial(7): ("pass", 0), serial(8): ("error", 3)}


def test_two_units_into_postgresql(run_cli, tmp_path):
    for db in postgres_database():
        result = run_cli("calibrate", "--device", unit_url(9), "--device", unit_url(10), "--jobs", "2",
                         "-o", tmp_path / "out", "--db", db, *FAST)
        assert result.exit_code == 0, result.output
        report = run_cli("fleet", "report", "--db", db, "--json", "-")
        assert report.exit_code == 0, report.output
        doc = json.loads(report.output)
        assert [u["serial"] for u in doc["units"]] == [serial(9), serial(10)]
        assert all(0 < u["trr_after"] < u["trr_before"] for u in doc["units"])
        assert 0 < doc["fit"]["slope"] < 1 and doc["fit"]["r2"] is not None


@pytest.mark.parametrize("lines,message", [
    (["sim://gbm2804?unit=1", "sim://gbm2804?unit=1"], "device listed more than once"),
    (["sim://gbm2804?unit=1 price"], "devices.txt:1: tag 'price': expected key=value"),
    (["# nothing here", ""], "no devices listed"),
    (["sim://nosuchmotor?unit=1", "sim://gbm2804?unit=2"], "nosuchmotor"),
])
def test_a_bad_device_list_moves_no_motor(run_cli, tmp_path, lines, message):
    devices = tmp_path / "devices.txt"
    devices.write_text("\n".join(lines) + "\n")
    result = run_cli("calibrate", "--devices", devices, "-o", tmp_path / "out", "--quiet")
    assert result.exit_code == 2 and message in result.output, result.output
    assert not (tmp_path / "out").exists()


def test_sigterm_stops_every_unit_disarmed(tmp_path):
    """The parent, terminated mid-run, passes SIGTERM on; every unit unwinds and the run exits 143."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    parent = subprocess.Popen([sys.executable, "-m", "mavcal.cli", "calibrate", "--device", unit_url(11),
                               "--device", unit_url(12), "--jobs", "2", "-o", str(tmp_path / "out"),
                               "--no-report"], stderr=subprocess.PIPE, text=True, env=env)
    try:
        started = set()
        for line in parent.stderr:  # wait for both units to be collecting: event-driven, no sleep
            if "sweep fwd pass 1" in line:
                started.add(line.split(":")[0])
            if len(started) == 2:
                break
        parent.send_signal(signal.SIGTERM)
        rest = parent.stderr.read()
        assert parent.wait(60) == 143
    finally:
        if parent.poll() is None:
            parent.kill()
        parent.stderr.close()
    assert "terminated (device disarmed)" in rest
    # each unit says so itself, after its device was closed (disarmed) on the way out
    assert rest.count("ERROR (exit 143): terminated (disarmed)") == 2, rest


def test_fit_through_origin_outliers_and_yield():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    exact = fit_through_origin(x, 0.3139 * x)
    assert exact.slope == pytest.approx(0.3139) and exact.r2 == pytest.approx(1.0)
    y = np.array([0.4, 0.5, 1.1, 1.2])
    fit = fit_through_origin(x, y)
    assert fit.slope == pytest.approx(np.dot(x, y) / np.dot(x, x))
    assert fit.r2 == pytest.approx(1 - np.sum((y - fit.slope * x) ** 2) / np.sum((y - y.mean()) ** 2))
    xs = np.linspace(1, 10, 10)
    ys = 0.3 * xs + np.array([0.01, -0.02, 0.015, -0.01, 0.02, -0.015, 0.01, 2.0, -0.01, 0.005])
    assert residual_outliers(xs, ys, 0.3).tolist() == [i == 7 for i in range(10)]
    assert not residual_outliers(xs, 0.3 * xs, 0.3).any()
    assert fleet_yield(np.array([True, False, True])).percent == pytest.approx(200 / 3)
    with pytest.raises(ValueError):
        fit_through_origin(np.array([0.0, 0.0]), np.array([1.0, 2.0]))


def test_the_report_takes_each_units_latest_calibration():
    runs: list[RunRecord] = [
        run("A", 0, trr_before=0.05, trr_after=0.010, tags={"price": "10"}),
        run("A", 60, trr_before=0.05, trr_after=0.015, tags={"price": "10"}),  # recalibrated: this one counts
        run("A", 90, kind="verify", trr_before=0.05, trr_after=0.5),  # a later verify is not a calibration
        run("B", 0, trr_before=0.10, trr_after=0.030, tags={"price": "n/a"}),
        run("C", 0, outcome="error", exit_code=4, error="device fault"),
    ]
    doc = fleet_document(runs, x_tag="price")
    assert [(u["serial"], u["trr_after"]) for u in doc["units"]] == [("A", 0.015), ("B", 0.030), ("C", None)]
    assert doc["fit"]["points"] == 2
    assert doc["fit"]["slope"] == pytest.approx((0.05 * 0.015 + 0.10 * 0.030) / (0.05**2 + 0.10**2))
    assert doc["yield"] == {"passed": 2, "units": 3, "percent": pytest.approx(200 / 3)}
    assert doc["x"] == {"tag": "price", "values": {"A": 10.0}, "missing": ["B", "C"]}


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_combined_display_one_line_per_unit_on_a_terminal_prefixed_lines_elsewhere():
    from mavcal.fleet import UnitResult, make_fleet_display

    done = UnitResult(1, "sim://a", 0, "pass", serial="S-1", reduction_rms_percent=97.0)
    events = [(1, "start"), (2, "start"), (1, "serial", "S-1"), (1, "begin", "sweep fwd pass 1/4", 10),
              (2, "begin", "sweep fwd pass 1/4", 10), (1, "advance", 4, "effort +0.01 A"),
              (2, "end", "100 samples"), (1, "result", done)]
    terminal = _Terminal()
    display = make_fleet_display({1: "sim://a", 2: "sim://b"}, stream=terminal)
    for event in events:
        display.event(*event)
    frames = terminal.getvalue().split("\x1b[F\x1b[F")  # each redraw moves up over the two unit lines
    assert len(frames) == len(events)
    last = frames[-1].replace("\r\x1b[K", "").splitlines()
    assert last == ["#1 S-1      PASS, 97.0 % of the RMS ripple removed", "#2 sim://b  100 samples"]
    assert "#1 S-1      sweep fwd pass 1/4 4/10 effort +0.01 A" in frames[-3]

    log = io.StringIO()
    display = make_fleet_display({1: "sim://a", 2: "sim://b"}, stream=log)
    for event in events:
        display.event(*event)
    assert log.getvalue().splitlines() == ["#2 sim://b: sweep fwd pass 1/4: 100 samples",
                                           "#1 S-1: PASS, 97.0 % of the RMS ripple removed"]
    quiet = make_fleet_display({1: "sim://a"}, quiet=True, stream=log)
    quiet.event(1, "note", "x")
    assert log.getvalue().count("\n") == 2
