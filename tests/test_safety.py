"""Safety and bad input: pre-flight before the motor moves, validated files, write errors, damage.

Every bad input here must give one line and exit 2 (never a traceback, never exit 70), and
nothing may reach the motor before the table is checked.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import stat
import subprocess
import sys
import zlib

import numpy as np
import pytest

import mavcal.commands.verify as verify_command
from mavcal.angles import AngleFrame
from mavcal.device import open_device
from mavcal.errors import InputError
from mavcal.model import CoggingModel, ModelHarmonic
from mavcal.preflight import preflight
from mavcal.recording import RecordingWriter, read_recording
from mavcal.table import build_table

from .conftest import REPO

URL = "sim://gbm2804"
SERIAL = "SIM-GBM2804-00000"  # unit 0 of the gbm2804 simulator
FAST_HOLD = ["--method", "hold", "--points", "16", "--approach-speed", "1.0", "--creep", "0.05"]


def _error_line(result) -> str:
    lines = [line for line in result.output.splitlines() if line.startswith("mavcal: error")]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    return lines[0]


def _model(frame=AngleFrame(cpr=16384), serial=SERIAL, amplitude=0.02) -> CoggingModel:
    model = CoggingModel([ModelHarmonic(84, amplitude, 0.3), ModelHarmonic(14, amplitude / 4, 1.0)], "A", frame,
                         12, 14, 0.095)
    model.provenance = {"device_serial_number": serial}
    return model


def _table_doc(**model_options) -> dict:
    return json.loads(json.dumps(build_table(_model(**model_options), size=1024, dtype="int16").as_dict()))


def _write(tmp_path, doc: dict, name="table.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def device_calls(monkeypatch):
    """Every upload, arm and command that reaches the simulated motor through the verify CLI."""
    calls = []

    def spy(url):
        device = open_device(url)
        for name in ("upload_table", "arm", "set_compensation", "command_position"):
            original = getattr(device, name)

            def record(*args, _name=name, _original=original, **kwargs):
                calls.append(_name)
                return _original(*args, **kwargs)

            setattr(device, name, record)
        return device

    monkeypatch.setattr(verify_command, "open_device", spy)
    return calls


# --- pre-flight: nothing moves before the table is checked -------------------------------
@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(scale=5.0 / 32767), "beyond the device's effort limit of 1 A"),  # 5 A on a 1 A motor
    (lambda d: d.update(scale=1e30 / 32767), "beyond the device's effort limit"),
    (lambda d: d["angle_frame"].update(cpr=4096), "4096-count encoder, the device has 16384"),
    (lambda d: d["angle_frame"].update(direction=-1), "direction -1) is not the device's"),
    (lambda d: d["angle_frame"].update(zero_counts=100), "zero_counts 100"),
])
def test_preflight_refuses_before_anything_reaches_the_motor(tmp_path, run_cli, device_calls, edit, message):
    doc = _table_doc()
    edit(doc)
    result = run_cli("verify", "--device", URL, _write(tmp_path, doc), "--points", "8", "--no-sweep", "--quiet")
    assert result.exit_code == 2
    assert message in _error_line(result)
    assert device_calls == []


def test_table_just_inside_the_limit_passes_and_just_beyond_is_refused():
    with open_device(URL) as device:
        info = device.info()
    peak = float(np.max(np.abs(build_table(_model(amplitude=0.1), size=1024, dtype="float32").values)))
    inside = build_table(_model(amplitude=0.1 * 0.99 * info.effort_limit / peak), size=1024, dtype="float32")
    assert preflight(inside, info).warnings == ()
    beyond = build_table(_model(amplitude=0.1 * 1.01 * info.effort_limit / peak), size=1024, dtype="float32")
    with pytest.raises(InputError, match="beyond the device's effort limit of 1 A"):
        preflight(beyond, info)


def test_a_table_larger_than_the_device_holds_is_refused_before_upload():
    with open_device(URL) as device:
        info = dataclasses.replace(device.info(), max_table_size=512)
    assert preflight(build_table(_model(amplitude=0.1), size=512, dtype="float32"), info).warnings == ()
    with pytest.raises(InputError, match="1024 entries, the device holds at most 512: export it with --size 512"):
        preflight(build_table(_model(amplitude=0.1), size=1024, dtype="float32"), info)


def test_serial_mismatch_warns_and_strict_refuses(tmp_path, run_cli, device_calls):
    path = _write(tmp_path, _table_doc(serial="SIM-OTHER-00007"))
    strict = run_cli("verify", "--device", URL, path, "--points", "8", "--no-sweep", "--quiet", "--strict")
    assert strict.exit_code == 2 and "SIM-OTHER-00007" in _error_line(strict) and "--strict" in strict.output
    assert device_calls == []
    loose = run_cli("verify", "--device", URL, path, "--points", "8", "--no-sweep", "--quiet",
                    "--require-reduction", "0")
    assert loose.exit_code == 0, loose.output
    assert f"warning: {path}: the table was fitted on device SIM-OTHER-00007, this is {SERIAL}" in loose.output
    assert device_calls[0] == "upload_table"


def test_matching_table_runs_without_warnings(tmp_path, run_cli, device_calls):
    result = run_cli("verify", "--device", URL, _write(tmp_path, _table_doc()), "--points", "8", "--no-sweep",
                     "--quiet", "--strict", "--require-reduction", "0")
    assert result.exit_code == 0, result.output
    assert "warning" not in result.output and "upload_table" in device_calls


# --- validated model and table files ------------------------------------------------------
def _model_doc() -> dict:
    return json.loads(_model().to_json())


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["angle_frame"].update(cpr=-16384), "angle_frame.cpr"),
    (lambda d: d["angle_frame"].update(cpr="16384"), "angle_frame.cpr"),
    (lambda d: d["angle_frame"].update(direction=0), "angle_frame.direction"),
    (lambda d: d["angle_frame"].update(direction=5), "angle_frame.direction"),
    (lambda d: d["harmonics"][0].update(order=1.5), "harmonics[0].order"),
    (lambda d: d["harmonics"][0].update(order=10**9), "harmonics[0].order"),
    (lambda d: d["harmonics"][0].update(order=True), "harmonics[0].order"),
    (lambda d: d["harmonics"][1].update(amplitude=1e308), "harmonics[1].amplitude"),
    (lambda d: d.update(mean_effort=float("nan")), "mean_effort"),
    (lambda d: d.update(effort_unit="furlong"), "effort_unit"),
    (lambda d: d["motor"].update(poles=-14), "motor.poles"),
    (lambda d: d.pop("harmonics"), "missing field 'harmonics'"),
])
def test_bad_model_fields_exit_2_naming_the_field(tmp_path, run_cli, edit, field):
    doc = _model_doc()
    edit(doc)
    path = tmp_path / "model.json"
    path.write_text(json.dumps(doc))  # json writes NaN as NaN, as a hostile file would
    for fmt in ("c", "bin"):
        result = run_cli("export-table", path, "-o", tmp_path / f"t.{fmt}", "--format", fmt)
        assert result.exit_code == 2
        assert field in _error_line(result)
    assert not (tmp_path / "t.c").exists() and not (tmp_path / "t.bin").exists()


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(dtype="float32", scale=1.0, values=[float("nan")] + d["values"][1:]), "values[0] is nan"),
    (lambda d: d.update(dtype="float32", scale=1.0, values=[1e39] + d["values"][1:]), "values[0]"),
    (lambda d: d.update(scale=float("inf")), "scale"),
    (lambda d: d.update(values=["1"] + d["values"][1:]), "list of numbers"),
    (lambda d: d["motor"].update(kt_nm_per_a=-1.0), "motor.kt_nm_per_a"),
    (lambda d: d["angle_frame"].update(cpr=-5), "angle_frame.cpr"),
])
def test_bad_table_fields_exit_2_with_a_valid_crc(tmp_path, run_cli, device_calls, edit, message):
    doc = _table_doc()
    edit(doc)
    if doc["dtype"] == "float32":  # a CRC that matches the bad values: only the checks can catch them
        with np.errstate(over="ignore"):
            doc["crc32"] = zlib.crc32(np.asarray(doc["values"], dtype=float).astype("<f4").tobytes())
    result = run_cli("verify", "--device", URL, _write(tmp_path, doc), "--quiet")
    assert result.exit_code == 2
    assert message in _error_line(result)
    assert device_calls == []


# --- CSV, .npy and JSON inputs ------------------------------------------------------------
@pytest.mark.parametrize("text, message", [
    ("angle_rad,direction,Effort,effort\n0,1,0.1,0.1\n1,-1,0.2,0.2\n", "column 'effort' appears twice"),
    ("angle_rad,direction,effort,effort\n0,1,0.1,0.1\n1,-1,0.2,0.2\n", "column 'effort' appears twice"),
    ("angle_rad,direction,effort\n0,1,0.1\n1,-1,1e308\n2,1,0.3\n", "data row 2: effort 1e+308 is beyond"),
    ("angle_rad,direction,effort\n0,1,0.1\n1,-1,-1e308\n2,1,0.3\n", "data row 2: effort -1e+308 is beyond"),
    ("angle_rad,direction,effort,time_s\n0,1,0.1,0\n1,-1,0.2,1e300\n", "data row 2: time_s"),
    ("angle_rad,direction,effort\n0,1,0.1\n1,-1,abc\n", "data row 2: effort 'abc' is not a number"),
    ("angle_rad,direction,effort\n0,1,0.1\n1,-1,inf\n", "data row 2: effort is infinite"),
    ("angle_rad,direction,effort\n0,1,0.1\n1,-1,0.2,7,8\n", "Expected 3 fields in line 3, saw 5"),
    ("angle_rad,direction,effort\n0,1,0.1,9\n1,-1,0.2\n", "not a readable CSV table"),
])
def test_bad_csv_values_exit_2_naming_the_row(tmp_path, run_cli, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    result = run_cli("fit", path, "-o", tmp_path / "m.json")
    assert result.exit_code == 2
    assert message in _error_line(result)
    assert not (tmp_path / "m.json").exists()


def test_npy_header_claiming_more_than_the_file_holds_is_refused_before_allocating(tmp_path, run_cli):
    buffer = io.BytesIO()
    np.save(buffer, np.zeros(10))
    raw = buffer.getvalue().replace(b"(10,)", b"(1099511627776,)")  # 2**40 entries, 8 TiB
    path = tmp_path / "huge.npy"
    path.write_bytes(raw[:200])
    result = run_cli("fit", path, "-o", tmp_path / "m.json")
    assert result.exit_code == 2 and "header claims shape (1099511627776,)" in _error_line(result)


def test_npy_with_extreme_entries_is_refused(tmp_path, run_cli):
    path = tmp_path / "map.npy"
    np.save(path, np.array([0.1, 1e308, -0.1, 0.0]))
    result = run_cli("fit", path, "-o", tmp_path / "m.json")
    assert result.exit_code == 2 and "entry 1 is 1e+308, beyond" in _error_line(result)


def test_deeply_nested_json_is_an_input_error(tmp_path, run_cli):
    path = tmp_path / "model.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    result = run_cli("export-table", path, "-o", tmp_path / "t.h")
    assert result.exit_code == 2 and "nested deeper than 64 levels" in _error_line(result)
    doc = _model_doc()
    doc["provenance"]["deep"] = json.loads("[" * 70 + "]" * 70)  # shallow enough to parse, too deep to take
    path.write_text(json.dumps(doc))
    result = run_cli("export-table", path, "-o", tmp_path / "t.h")
    assert result.exit_code == 2 and "nested deeper than 64 levels" in _error_line(result)


# --- recordings: null values, formats, damage ----------------------------------------------
@pytest.fixture(scope="module")
def hold_recording(tmp_path_factory):
    from click.testing import CliRunner

    from mavcal.cli import cli

    path = tmp_path_factory.mktemp("rec") / "hold.mcap"
    result = CliRunner().invoke(cli, ["collect", "--device", URL, "-o", str(path), *FAST_HOLD, "-q"])
    assert result.exit_code == 0, result.output
    return path


def _rewrite(source, target, *, metadata=None, holds=None):
    """A copy of a recording with its metadata or hold records edited (what a hostile file holds)."""
    rec = read_recording(source)
    if holds is not None:
        rec.holds = holds(rec.holds.copy())
    writer = RecordingWriter(target, metadata(json.loads(json.dumps(rec.metadata))) if metadata else rec.metadata)
    writer.copy_from(rec)
    writer.close(rec.status)
    return target


def test_null_effort_mean_in_a_hold_is_skipped_and_counted(tmp_path, run_cli, hold_recording):
    def blank(holds):
        holds.loc[holds.index[3], "effort_mean"] = np.nan  # written as null, as docs/recording.md says
        return holds

    path = _rewrite(hold_recording, tmp_path / "null.mcap", holds=blank)
    fitted = run_cli("fit", path, "-o", tmp_path / "m.json")
    assert fitted.exit_code == 0, fitted.output
    model = json.loads((tmp_path / "m.json").read_text())
    assert np.isfinite(model["mean_effort"])
    inspected = run_cli("inspect", path)
    assert inspected.exit_code == 0 and "1 without a measured effort or angle" in inspected.output
    good = json.loads(run_cli("inspect", path, "--json").output)["points"]
    assert good["good"] == json.loads(run_cli("inspect", hold_recording, "--json").output)["points"]["good"] - 1


def test_unknown_recording_format_is_refused(tmp_path, run_cli, hold_recording):
    def version_99(meta):
        meta["mavcal"]["recording_format"] = 99
        return meta

    path = _rewrite(hold_recording, tmp_path / "v99.mcap", metadata=version_99)
    for args in (("fit", path, "-o", tmp_path / "m.json"), ("inspect", path)):
        result = run_cli(*args)
        assert result.exit_code == 2 and "recording format 99 is not supported" in _error_line(result)


def test_inspect_tells_a_flipped_byte_from_a_cut_file(tmp_path, run_cli, hold_recording):
    raw = bytearray(hold_recording.read_bytes())
    flipped = tmp_path / "flipped.mcap"
    damaged = bytearray(raw)
    damaged[len(raw) // 2] ^= 0xFF  # inside a compressed chunk
    flipped.write_bytes(damaged)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) * 2 // 3])

    info = json.loads(run_cli("inspect", flipped, "--json").output)
    assert info["complete"] is False and info["damage"]["chunks_skipped"] == 1
    skipped = info["damage"]["messages_skipped"]
    assert skipped.get("/mavcal/hold", 0) + skipped.get("/mavcal/samples", 0) > 0
    whole = json.loads(run_cli("inspect", hold_recording, "--json").output)
    # what was read plus what was skipped is everything: nothing silently dropped
    assert info["points"]["recorded"] + skipped.get("/mavcal/hold", 0) == whole["points"]["recorded"]
    text = run_cli("inspect", flipped).output
    assert "CORRUPT" in text and "TRUNCATED" not in text and "damaged chunk(s) skipped" in text
    assert "TRUNCATED" in run_cli("inspect", cut).output

    fitted = run_cli("fit", flipped, "-o", tmp_path / "m.json")
    assert fitted.exit_code == 2 and "corrupt recording" in _error_line(fitted)


# --- writing: --force, write errors, temp files --------------------------------------------
def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_force_keeps_the_old_recording_when_the_new_one_fails(tmp_path, run_cli, hold_recording):
    target = tmp_path / "rec.mcap"
    target.write_bytes(hold_recording.read_bytes())
    before = _digest(target)
    result = run_cli("collect", "--device", f"{URL}?inject=disconnect@cmd5", "-o", target, *FAST_HOLD, "-q", "--force")
    assert result.exit_code == 3
    assert _digest(target) == before  # the finished recording is untouched
    incomplete = tmp_path / "rec.incomplete.mcap"
    assert f"{incomplete} kept, incomplete" in result.output and f"{target} is unchanged" in result.output
    assert read_recording(incomplete, recover=True).complete is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.incomplete.mcap", "rec.mcap"]
    # resuming it with --force replaces the old file only now that the new one is complete
    resumed = run_cli("collect", "--device", URL, "--resume", incomplete, "-o", target, "--force", "-q")
    assert resumed.exit_code == 0, resumed.output
    assert _digest(target) != before and read_recording(target).complete


def test_force_replaces_the_old_recording_once_the_new_one_is_complete(tmp_path, run_cli, hold_recording):
    target = tmp_path / "rec.mcap"
    target.write_bytes(b"old")
    result = run_cli("collect", "--device", URL, "-o", target, *FAST_HOLD, "-q", "--force")
    assert result.exit_code == 0 and read_recording(target).complete
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.mcap"]


_LIMITED = """
import resource, sys
from mavcal.cli import main
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))
sys.argv = ["mavcal", *sys.argv[2:]]
main()
"""


def _mavcal_with_file_limit(limit_bytes: int, *args, cwd):
    """``mavcal ARGS`` in a process whose files cannot grow past ``limit_bytes`` (EFBIG)."""
    return subprocess.run([sys.executable, "-c", _LIMITED, str(limit_bytes), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE / EFBIG semantics are Linux's")
def test_file_too_large_during_collect_and_resume_is_exit_2_and_leaves_nothing(tmp_path, hold_recording):
    fresh = _mavcal_with_file_limit(20_000, "collect", "--device", URL, "-o", "new.mcap", *FAST_HOLD, "-q",
                                    cwd=tmp_path)
    assert fresh.returncode == 2, fresh.stderr
    assert fresh.stderr.strip().splitlines() == [
        "mavcal: error: new.mcap: cannot write the recording (File too large); motor disarmed, "
        "nothing was written to new.mcap"]
    assert list(tmp_path.iterdir()) == []

    cut = tmp_path / "cut.mcap"
    raw = hold_recording.read_bytes()
    cut.write_bytes(raw[: len(raw) // 2])
    before = _digest(cut)
    resumed = _mavcal_with_file_limit(len(raw) // 4, "collect", "--device", URL, "--resume", "cut.mcap", "-q",
                                      cwd=tmp_path)
    assert resumed.returncode == 2 and "cut.mcap: cannot write the recording (File too large)" in resumed.stderr
    assert "cut.mcap is unchanged" in resumed.stderr and "Traceback" not in resumed.stderr
    assert _digest(cut) == before
    assert [p.name for p in tmp_path.iterdir()] == ["cut.mcap"]  # no .resume.tmp or other temp file


def test_unwritable_output_directory_is_exit_2(tmp_path, run_cli):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    result = run_cli("calibrate", "--device", URL, "-o", blocker / "out", "--quiet")
    assert result.exit_code == 2 and f"{blocker / 'out'}: cannot write" in _error_line(result)


def test_inject_at_command_zero_is_refused(run_cli, tmp_path):
    result = run_cli("collect", "--device", f"{URL}?inject=disconnect@cmd0", "-o", tmp_path / "r.mcap", "-q")
    assert result.exit_code == 2 and "N >= 1" in _error_line(result)


def test_calibrate_checks_the_table_before_verification(tmp_path):
    """A device whose effort limit is below the fitted table's peak: exit 2 before any upload."""
    import dataclasses

    from mavcal.calibrate import CalibrateSettings, calibrate
    from mavcal.profiles import load_profile
    from mavcal.verify import VerifySettings

    profile = load_profile("gbm2804")
    settings = CalibrateSettings(method="hold", until_converged=False, report=False, formats=("json",),
                                 collect_overrides={"points": 64, "approach_speed_rad_s": 1.0, "creep_s": 0.05},
                                 verify_settings=VerifySettings(points=8, sweep=False))
    with open_device(URL) as device:
        real = device.info()
        device.info = lambda: dataclasses.replace(real, effort_limit=1e-4)
        uploads = []
        device.upload_table = uploads.append
        with pytest.raises(InputError, match="calibration table: entries reach .* beyond the device's effort limit"):
            calibrate(device, profile, tmp_path, settings)
    assert uploads == [] and (tmp_path / "table.json").exists() and not (tmp_path / "verify.json").exists()


def test_a_device_with_an_unusable_encoder_is_refused_before_it_moves(tmp_path, run_cli):
    """cpr 2**40 does not fit any export's int32 frame field: refused before arming (exit 2)."""
    source = (REPO / "profiles" / "gbm2804.toml").read_text()
    profile = tmp_path / "huge_cpr.toml"
    profile.write_text(source.replace("cpr = 16384", "cpr = 1099511627776").replace('name = "gbm2804"', 'name = "x"'))
    result = run_cli("collect", "--device", f"sim://{profile}", "-o", tmp_path / "r.mcap", *FAST_HOLD, "-q")
    assert result.exit_code == 2
    assert "cpr" in _error_line(result)
    assert not (tmp_path / "r.mcap").exists()


@pytest.mark.parametrize("command", [["fit", "{npy}", "--cpr", "32768"], ["collect", "--device", "sim://gbm2804", "--force"]])
def test_an_output_that_is_not_a_regular_file_is_refused_not_replaced(run_cli, tmp_path, command):
    """mavcal replaces outputs whole (a finished temporary file renamed over the old one); over a
    FIFO or a device node (``-o /dev/null`` as root) that would destroy it. So it is exit 2, and the
    special file is still there, untouched."""
    fifo = tmp_path / "out.pipe"
    os.mkfifo(fifo)
    npy = tmp_path / "map.npy"
    np.save(npy, np.cos(84 * np.arange(512) * 2 * np.pi / 512))
    args = [a.format(npy=npy) for a in command]
    result = run_cli(*args, "-o", fifo)
    assert result.exit_code == 2 and "not a regular file" in result.output
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_calibrate_refuses_a_table_size_the_device_cannot_hold_before_the_motor_moves(tmp_path, run_cli, monkeypatch):
    import mavcal.fleet.unit as unit_module

    calls = []

    def spy(url):
        device = open_device(url)
        original = device.arm
        device.arm = lambda *a, **k: (calls.append("arm"), original(*a, **k))[1]
        return device

    monkeypatch.setattr(unit_module, "open_device", spy)
    result = run_cli("calibrate", "--device", URL, "-o", tmp_path / "cal", "--size", "32768", "-q")
    assert result.exit_code == 2 and "--size 32768: the device holds at most 16384 table entries" in result.output
    assert calls == [] and not (tmp_path / "cal" / "recording.mcap").exists()
