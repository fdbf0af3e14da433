"""mavcal collect: accuracy against the simulator's truth, faults, resume, interrupts, flags."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import mavcal.commands.collect as collect_command
from mavcal.cli import cli
from mavcal.collect import HoldSettings, SweepSettings, collect
from mavcal.device import open_device
from mavcal.device.values import CompensationTable
from mavcal.profiles import load_profile, shipped_profiles
from mavcal.progress import LineProgress, make_progress
from mavcal.recording import read_recording

# Small, quick settings (the defaults are exercised by bench/collect.py).
FAST_HOLD = ["--points", "32", "--approach-speed", "1.0", "--creep", "0.05"]
FAST_SWEEP = ["--method", "sweep", "--speed", "2.0"]


@pytest.fixture
def devices(monkeypatch):
    """Every device the CLI opens, so a test can check it was left disarmed."""
    opened = []

    def spy(url):
        device = open_device(url)
        opened.append(device)
        return device

    monkeypatch.setattr(collect_command, "open_device", spy)
    return opened


def run(*args):
    return CliRunner().invoke(cli, ["collect", *args])


# --- accuracy ----------------------------------------------------------------------------
def _pair_error(path, truth) -> float:
    """RMS of the forward/backward average's error against the true cogging, over the truth's RMS."""
    pairs = read_recording(path).forward_backward()
    true = truth.cogging_effort_in_encoder_frame(pairs["angle_rad"].to_numpy())
    error = pairs["effort_mean"] - pairs["effort_mean"].mean() - (true - true.mean())
    return float(np.std(error) / np.std(true))


def test_interleaved_passes_hold_as_well_as_one_pass(tmp_path):
    """Each point of an interleaved pass ends its approach as on a one-pass grid (the extra grid
    step crept too): ramped over two steps the rotor still moved faster than the creep when it
    arrived, and the holds read 2.7 % off the true cogging against 1.7 % in one pass."""
    profile = load_profile("gbm2804")
    errors = {}
    for passes in (1, 2):
        with open_device("sim://gbm2804?seed=1") as device:
            path = tmp_path / f"p{passes}.mcap"
            summary = collect(device, profile, HoldSettings.for_profile(profile, passes=passes), path)
            errors[passes] = _pair_error(path, device.motor.truth)
        assert summary.complete and summary.bad_points == []
    assert errors[2] < 1.2 * errors[1], errors


def test_hold_average_matches_true_cogging_and_difference_recovers_friction(tmp_path):
    profile = load_profile("gbm2804")
    path = tmp_path / "hold.mcap"
    with open_device("sim://gbm2804?seed=1") as device:
        summary = collect(device, profile, HoldSettings.for_profile(profile, points=128), path)
        truth = device.motor.truth
    assert summary.complete and summary.bad_points == []
    pairs = read_recording(path).forward_backward()
    assert len(pairs) == 128
    true = truth.cogging_effort_in_encoder_frame(pairs["angle_rad"].to_numpy())
    error = pairs["effort_mean"] - pairs["effort_mean"].mean() - (true - true.mean())
    # Stated tolerance: the raw forward/backward average is within 6% RMS of the true cogging.
    assert np.std(error) < 0.06 * np.std(true)
    # Forward minus backward is twice the friction the rotor rests against: between Coulomb
    # (kinetic) and stiction (static), in effort units (A).
    coulomb_a = truth.coulomb_nm / truth.kt_nm_per_a
    stiction_a = truth.stiction_nm / truth.kt_nm_per_a
    assert 0.6 * coulomb_a < pairs["friction"].mean() < stiction_a


def test_sweep_average_matches_true_cogging_and_difference_recovers_friction(tmp_path):
    profile = load_profile("gbm2804")
    path = tmp_path / "sweep.mcap"
    with open_device("sim://gbm2804?seed=1") as device:
        settings = SweepSettings.for_profile(profile, gains=device.gains(), speed_rad_s=0.5)
        collect(device, profile, settings, path)
        truth = device.motor.truth
    pairs = read_recording(path).forward_backward(bins=1024)
    true = truth.cogging_effort_in_encoder_frame(pairs["angle_rad"].to_numpy())
    error = pairs["effort_mean"] - pairs["effort_mean"].mean() - (true - true.mean())
    assert np.std(error) < 0.10 * np.std(true)  # at 0.5 rad/s (the inertial share, see the bench)
    coulomb_a = truth.coulomb_nm / truth.kt_nm_per_a
    viscous_a = truth.viscous_nm_s_per_rad * 0.5 / truth.kt_nm_per_a
    assert pairs["friction"].mean() == pytest.approx(coulomb_a + viscous_a, rel=0.15)


# --- the CLI on every shipped profile ------------------------------------------------------
@pytest.mark.parametrize("profile", sorted(shipped_profiles()))
@pytest.mark.parametrize("method", ["hold", "sweep"])
def test_collect_works_on_every_profile_and_method(tmp_path, devices, profile, method):
    out = tmp_path / "x.mcap"
    flags = FAST_HOLD if method == "hold" else FAST_SWEEP
    result = run("--device", f"sim://{profile}?seed=1", "-o", str(out), *flags, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["complete"] and summary["method"] == method and summary["device_time_s"] > 0
    rec = read_recording(out)
    assert rec.complete and rec.metadata["profile"]["profile"]["name"] == profile
    wave = rec.waveform()
    assert wave.directions == {-1, 1}
    assert not devices[0].motor.armed


# --- faults, interrupts, resume ------------------------------------------------------------
@pytest.mark.parametrize("kind, code", [("overcurrent", 4), ("disconnect", 3)])
def test_injected_fault_leaves_a_valid_incomplete_recording_and_a_disarmed_motor(tmp_path, devices, kind, code):
    out = tmp_path / "fault.mcap"
    result = run("--device", f"sim://gbm2804?seed=2&inject={kind}@cmd40", "-o", str(out), *FAST_HOLD, "-q")
    assert result.exit_code == code
    assert result.stderr.count("\n") == 1 and "kept, incomplete" in result.stderr and "Traceback" not in result.output
    rec = read_recording(out)  # a valid, finished MCAP file
    assert not rec.complete and 0 < len(rec.holds) < 64
    assert any(e["level"] == 4 for e in rec.events)
    assert not devices[0].motor.armed


def test_resume_completes_an_aborted_run_equal_to_an_uninterrupted_one(tmp_path):
    whole, broken = tmp_path / "whole.mcap", tmp_path / "broken.mcap"
    assert run("--device", "sim://gbm2804?seed=2", "-o", str(whole), *FAST_HOLD, "-q").exit_code == 0
    assert run("--device", "sim://gbm2804?seed=2&inject=overcurrent@cmd40", "-o", str(broken), *FAST_HOLD,
               "-q").exit_code == 4
    done_before = len(read_recording(broken).holds)
    resumed = run("--device", "sim://gbm2804?seed=2", "--resume", str(broken), "-q", "--json")
    assert resumed.exit_code == 0, resumed.output
    assert json.loads(resumed.stdout)["sessions"] == 2
    a = read_recording(whole).holds.set_index(["pass", "direction", "point"]).sort_index()
    b = read_recording(broken).holds.set_index(["pass", "direction", "point"]).sort_index()
    assert read_recording(broken).complete
    assert list(a.index) == list(b.index)  # every point once, none redone, none missing
    assert np.array_equal(a["commanded_rad"], b["commanded_rad"])
    # points held before the fault are the same measurement; later ones agree within the
    # friction band the rotor can rest anywhere in (stiction 4.4 mA on this unit)
    first = read_recording(broken).holds.iloc[:done_before].set_index(["pass", "direction", "point"])
    assert np.array_equal(first["effort_mean"], a.loc[first.index, "effort_mean"])
    assert np.max(np.abs(a["effort_mean"] - b["effort_mean"])) < 0.0045
    assert np.max(np.abs(a["angle_rad"] - b["angle_rad"])) < 0.002


def test_resume_of_a_complete_recording_does_nothing(tmp_path, devices):
    out = tmp_path / "done.mcap"
    assert run("--device", "sim://gbm2804?seed=2", "-o", str(out), *FAST_HOLD, "-q").exit_code == 0
    before = out.read_bytes()
    result = run("--device", "sim://gbm2804?seed=2", "--resume", str(out), "--json")
    assert result.exit_code == 0 and json.loads(result.stdout)["reason"] == "already complete"
    assert out.read_bytes() == before


def test_resume_refuses_another_motor(tmp_path):
    out = tmp_path / "a.mcap"
    assert run("--device", "sim://gbm2804?seed=2&inject=overcurrent@cmd40", "-o", str(out), *FAST_HOLD,
               "-q").exit_code == 4
    result = run("--device", "sim://gbm2804?unit=3", "--resume", str(out), "-q")
    assert result.exit_code == 2 and "SIM-GBM2804-00003" in result.stderr


def test_keyboard_interrupt_midway_disarms_and_keeps_the_recording(tmp_path, devices, monkeypatch):
    calls = {"n": 0}

    def interrupt(self, done, detail=""):
        calls["n"] += 1
        if calls["n"] == 10:
            raise KeyboardInterrupt

    monkeypatch.setattr(LineProgress, "advance", interrupt)
    out = tmp_path / "ctrl-c.mcap"
    result = run("--device", "sim://gbm2804?seed=1", "-o", str(out), *FAST_HOLD)
    assert result.exit_code == 130 and "interrupted" in result.stderr
    rec = read_recording(out)
    assert not rec.complete and rec.status["reason"].startswith("interrupted") and len(rec.holds) == 10
    assert not devices[0].motor.armed


def test_sigterm_disarms_and_finishes_the_recording(tmp_path):
    out = tmp_path / "term.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "mavcal.cli", "collect", "--device", "sim://gbm2804?seed=1",
                             "-o", str(out), "--points", "2048"], stderr=subprocess.PIPE, text=True, env=env)
    try:
        # the first finished phase: collection is under way, with minutes of holds still ahead, so
        # the signal lands mid-run however the machine schedules the two processes
        proc.stderr.readline()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    rec = read_recording(out)
    assert not rec.complete and rec.status["reason"].startswith("terminated")


def test_a_run_started_ignoring_ctrl_c_keeps_ignoring_it(tmp_path):
    """nohup or a background job starts mavcal with SIGINT ignored: it stays ignored (SIGTERM still stops)."""
    out = tmp_path / "bg.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "mavcal.cli", "collect", "--device", "sim://gbm2804?seed=1",
                             "-o", str(out), "--points", "2048"], stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        proc.stderr.readline()  # collecting
        proc.send_signal(signal.SIGINT)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert read_recording(out).status["reason"].startswith("terminated")


def test_safety_limit_aborts_with_exit_4(tmp_path, devices):
    out = tmp_path / "limit.mcap"
    result = run("--device", "sim://arm5208?seed=1", "-o", str(out), *FAST_HOLD, "--effort-limit", "0.05", "-q")
    assert result.exit_code == 4 and "above the limit" in result.stderr
    assert not read_recording(out).complete
    assert not devices[0].motor.armed


# --- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize("flags, message", [
    (["--points", "0"], "--points"),
    (["--points", "-4"], "--points"),
    (["--method", "spin"], "--method"),
    (["--directions", "up"], "--directions"),
    (["--speed", "1"], "--speed"),  # a sweep flag given to a hold
    (["--method", "sweep", "--speed", "-1"], "--speed"),
    (["--passes", "3"], "--passes"),
    (["--points", "1000000000"], "2<=x<=65536"),  # bounds on what sizes the run (issue 13)
    (["--method", "sweep", "--revolutions", "100000"], "1<=x<=100"),
    (["--max-order", "99999999"], "1<=x<=12288"),
])
def test_bad_flags_exit_2_with_one_line(tmp_path, devices, flags, message):
    result = run("--device", "sim://gbm2804", "-o", str(tmp_path / "x.mcap"), *flags)
    assert result.exit_code == 2
    assert result.stderr.startswith("mavcal: error:") and message in result.stderr
    assert result.stderr.count("\n") == 1
    assert all(not d.motor.armed for d in devices)
    assert not (tmp_path / "x.mcap").exists()


def test_unwritable_output_exits_2_before_energizing(tmp_path, devices):
    result = run("--device", "sim://gbm2804", "-o", str(tmp_path / "no" / "such" / "dir.mcap"), *FAST_HOLD)
    assert result.exit_code == 2 and "cannot write" in result.stderr
    assert devices and devices[0].motor.time_s < 0.01  # the motor was never run


def test_existing_output_is_not_overwritten_without_force(tmp_path):
    out = tmp_path / "x.mcap"
    out.write_bytes(b"precious")
    result = run("--device", "sim://gbm2804", "-o", str(out), *FAST_HOLD)
    assert result.exit_code == 2 and "--force" in result.stderr
    assert out.read_bytes() == b"precious"


# --- the library API the other commands use ---------------------------------------------
def test_collect_leaves_compensation_alone_and_accepts_few_points(tmp_path):
    profile = load_profile("gbm2804")
    table = CompensationTable(np.full(64, 0.01))
    with open_device("sim://gbm2804?seed=1") as device:
        device.upload_table(table)
        device.set_compensation(True)
        summary = collect(device, profile, HoldSettings.for_profile(profile, points=8, creep_s=0.05), tmp_path / "v.mcap")
        assert device.compensation() == (table, True)
    assert summary.complete and summary.finished == 16
    samples = read_recording(tmp_path / "v.mcap").samples
    assert np.allclose(samples["feedforward"][samples["measure"] == 1], 0.01)


def test_until_converged_stops_early_and_reports_device_time(tmp_path):
    profile = load_profile("drone1306")
    with open_device("sim://drone1306?seed=1") as device:
        # a noise budget no pass meets: the change between passes stops it
        settings = SweepSettings.for_profile(profile, gains=device.gains(), speed_rad_s=1.0, until_converged=True,
                                             noise_budget=1e-4)
        summary = collect(device, profile, settings, tmp_path / "c.mcap")
    assert summary.converged is True and summary.complete
    assert summary.finished == 4 < 2 * settings.revolutions  # two passes of the four allowed
    assert summary.convergence[0] is None and summary.convergence[1] < settings.tolerance
    assert 2 * 2 * (2 * np.pi / 1.0) < summary.device_time_s < 2 * 2 * (2 * np.pi / 1.0 + 1.0)


def test_hold_until_converged_refines_in_interleaved_passes(tmp_path):
    profile = load_profile("drone1306")
    with open_device("sim://drone1306?seed=1") as device:
        settings = HoldSettings.for_profile(profile, points=256, until_converged=True, tolerance=0.1, max_order=36,
                                            approach_speed_rad_s=1.0, creep_s=0.05)
        summary = collect(device, profile, settings, tmp_path / "h.mcap")
    holds = read_recording(tmp_path / "h.mcap").holds
    assert summary.converged is True and summary.finished < 512
    # a few points sit where this soft controller cannot hold the rotor (it hunts): reported as bad
    assert len(summary.bad_points) < 0.1 * summary.finished
    assert set(holds["pass"]) == set(range(len(summary.convergence)))
    # each pass held every 4th grid point, interleaved: pass 0 on k = 0 mod 4, pass 1 on 2 mod 4
    offsets = holds.groupby("pass")["point"].apply(lambda p: set(p % 4))
    assert offsets[0] == {0} and offsets[1] == {2}


def test_progress_is_one_line_per_phase_without_a_terminal(tmp_path):
    result = run("--device", "sim://gbm2804?seed=1", "-o", str(tmp_path / "p.mcap"), *FAST_HOLD)
    assert result.exit_code == 0
    lines = result.stderr.splitlines()
    assert lines[0].startswith("hold fwd pass 1/1: 32 points, 0 bad")
    assert lines[1].startswith("hold bwd pass 1/1: 32 points, 0 bad")
    assert "64/64 points" in lines[2]
    quiet = run("--device", "sim://gbm2804?seed=1", "-o", str(tmp_path / "q.mcap"), *FAST_HOLD, "-q")
    assert quiet.exit_code == 0 and quiet.stderr == "" and quiet.stdout == ""


def test_inspect_summarizes_complete_and_incomplete_recordings(tmp_path):
    ok, broken = tmp_path / "ok.mcap", tmp_path / "broken.mcap"
    run("--device", "sim://gbm2804?seed=2", "-o", str(ok), *FAST_HOLD, "-q")
    run("--device", "sim://gbm2804?seed=2&inject=overcurrent@cmd40", "-o", str(broken), *FAST_HOLD, "-q")
    text = CliRunner().invoke(cli, ["inspect", str(ok)])
    assert text.exit_code == 0
    assert "hold recording, complete" in text.output and "64 of 64 planned" in text.output
    assert "coverage 100.0%" in text.output and "bad points   0" in text.output
    info = json.loads(CliRunner().invoke(cli, ["inspect", str(broken), "--json"]).output)
    assert info["complete"] is False and info["points"]["recorded"] < 64
    assert info["device_time_s"] > 0 and info["directions"]["fwd"]["coverage"] < 1
    missing = CliRunner().invoke(cli, ["inspect", str(tmp_path / "none.mcap")])
    assert missing.exit_code == 2 and "no such recording" in missing.stderr


def test_progress_bar_on_a_terminal_shows_points_eta_and_effort():
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    screen = Terminal()
    progress = make_progress(stream=screen)
    ticks = iter(range(100))
    progress.clock = lambda: float(next(ticks))  # one second per call
    progress.begin("hold fwd pass 1/1", 4)
    progress.advance(1, "effort +0.0123 A")
    progress.note("point 7 (fwd) did not settle twice: marked bad")
    progress.advance(2, "effort -0.0040 A")
    progress.end("4 points, 1 bad")
    progress.close()
    text = screen.getvalue()
    # 2 s for the first of 4 points: 6 s to go
    assert "\r" in text and "1/4 hold fwd pass 1/1  effort +0.0123 A  ETA 0:06" in text
    assert "  point 7 (fwd) did not settle twice: marked bad\n" in text
    assert text.endswith("hold fwd pass 1/1: 4 points, 1 bad\n")
    assert make_progress(quiet=True, stream=screen).__class__.__name__ == "Progress"


# --- profile and serial against the device (issue 13) ----------------------------------------
def test_a_profile_for_another_encoder_is_a_warning_and_with_strict_an_error(tmp_path, devices):
    warned = run("--device", "sim://gbm2804", "--profile", "drone1306", "-o", str(tmp_path / "a.mcap"),
                 "--points", "8", "--creep", "0.05", "-q")
    assert warned.exit_code == 0 and "warning: profile 'drone1306' says 4096 encoder counts" in warned.stderr
    refused = run("--device", "sim://gbm2804", "--profile", "drone1306", "-o", str(tmp_path / "b.mcap"),
                  "--points", "8", "--strict")
    assert refused.exit_code == 2 and "refused with --strict" in refused.stderr
    assert not (tmp_path / "b.mcap").exists() and all(not d.motor.armed for d in devices)


def test_resuming_on_another_unit_names_both_serials(tmp_path, devices):
    broken = tmp_path / "broken.mcap"
    run("--device", "sim://gbm2804?seed=2&inject=overcurrent@cmd40", "-o", str(broken), *FAST_HOLD, "-q")
    other = run("--device", "sim://gbm2804?unit=7", "--resume", str(broken), "-o", str(tmp_path / "x.mcap"),
                "--strict")
    assert other.exit_code == 2, other.output
    assert "was made on device serial SIM-GBM2804-00000, this device is SIM-GBM2804-00007" in other.stderr
    assert not (tmp_path / "x.mcap").exists()
