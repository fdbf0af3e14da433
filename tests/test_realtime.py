"""Collections against the simulator running in real time (``mavcal sim serve --pace 1``) with
the line modelled (921600 baud on a pty; slcan at 1 Mbit/s), compared with the same collection
against the lock-stepped simulator on the same transport: the device runs the moves on its own
clock, the host asks only for what the line carries, and nothing is lost.

Short runs (one sweep pass at 2 rad/s, a 16-point hold: a few seconds of device time each) and
loose bounds, so a loaded machine cannot make them flaky; bench/transport.py measures the full
defaults.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from mavcal.errors import ExitCode
from mavcal.model import CoggingModel
from mavcal.recording import read_recording

from .test_transport_e2e import ServedSimulator

SEED = 1
SWEEP = ("--method", "sweep", "--speed", "2", "--probe-speed", "4")  # and the speed probe
HOLD = ("--points", "16", "--approach-speed", "2", "--move-speed", "2")
# 16 holds a direction resolve orders below 8, and gbm2804's cogging (84, 168, 252) aliases to 4, 8
# and 12 with opposite signs on the two directions' interleaved grids, which a fit up to order 15
# takes for friction: fit only what the holds resolve
HOLD_FIT = ("--max-order", "3")


def _collect_and_fit(run_cli, url, out, options, fit_options=()):
    result = run_cli("collect", "--device", url, "--profile", "gbm2804", "-o", out / "rec.mcap", "--quiet", *options)
    assert result.exit_code == 0, result.output
    assert run_cli("fit", out / "rec.mcap", "-o", out / "model.json", *fit_options).exit_code == 0
    return read_recording(out / "rec.mcap"), json.loads((out / "model.json").read_text())


def _served(*args):
    server = ServedSimulator(*args, "--seed", str(SEED))
    return server


@pytest.mark.parametrize("transport", [("--serial",), ("--can", "slcan")], ids=["serial-921600", "slcan-1Mbit"])
def test_a_real_time_sweep_loses_nothing_and_matches_lockstep(run_cli, tmp_path, transport):
    fits = {}
    for pacing in ("lockstep", "real time"):
        server = _served(*transport, *(("--pace", "1") if pacing == "real time" else ()))
        try:
            (tmp_path / pacing).mkdir()
            fits[pacing] = _collect_and_fit(run_cli, server.url, tmp_path / pacing, SWEEP)
        finally:
            server.stop()
    (rec, model), (_, ref_model) = fits["real time"], fits["lockstep"]
    assert rec.complete and sorted(rec.traverses["speed_rad_s"]) == [2.0, 2.0, 4.0, 4.0]  # the probe came through too
    stream = rec.metadata["stream"]
    assert stream["boxcar"] and stream["loop_rate_hz"] / stream["cycles_per_sample"] <= {
        "--serial": 921600 / 10 / 86, "--can": 1e6 / 1350}[transport[0]]  # what the line carries
    measured = rec.samples[rec.samples["measure"].astype(bool)]
    for p, d in zip(rec.traverses["pass"], rec.traverses["direction"]):  # one stream per traverse: no gaps inside it
        td = measured["time_s"][(measured["pass"] == p) & (measured["direction"] == d)]
        assert np.max(np.diff(td)) < 1.5 * np.median(np.diff(td))
    x = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    a, b = CoggingModel.from_dict(model), CoggingModel.from_dict(ref_model)
    assert np.sqrt(np.mean((a.evaluate(x) - b.evaluate(x)) ** 2)) < 0.06 * b.rms()
    assert model["friction"]["scalar"] == pytest.approx(ref_model["friction"]["scalar"], rel=0.2)


def test_a_real_time_hold_recovers_the_lockstep_friction(run_cli, tmp_path):
    fits = {}
    for pacing in ("lockstep", "real time"):
        server = _served("--serial", *(("--pace", "1") if pacing == "real time" else ()))
        try:
            (tmp_path / pacing).mkdir()
            fits[pacing] = _collect_and_fit(run_cli, server.url, tmp_path / pacing, HOLD, HOLD_FIT)
        finally:
            server.stop()
    (rec, model), (_, ref_model) = fits["real time"], fits["lockstep"]
    assert rec.complete and rec.holds["ok"].all()
    assert model["friction"]["scalar"] == pytest.approx(ref_model["friction"]["scalar"], rel=0.2)


def test_a_host_asking_for_more_than_the_line_carries_sees_the_loss(run_cli, tmp_path):
    """The line model drops what does not fit, as hardware does: a host told the line is ten
    times faster asks for every cycle, and the loss is reported (exit 3), never hidden."""
    server = _served("--serial", "--pace", "1")
    try:
        result = run_cli("collect", "--device", server.url + "?baud=9216000", "--profile", "gbm2804",
                         "-o", tmp_path / "x.mcap", "--quiet", *SWEEP)
    finally:
        server.stop()
    assert result.exit_code == ExitCode.DEVICE
    assert "lost in sequence" in result.output


@pytest.mark.parametrize("baud", [9600, 4800])
def test_a_slow_line_streams_every_sample_at_the_rate_it_carries(baud):
    """At 9600 baud the line carries 11 samples/s, so each averages 755 control cycles, more than the
    400 the pacer let pile up between polls: no sample was ever due and the stream stalled with none.
    At 4800 baud a 0.1 s TX queue (48 bytes) held no 86-byte sample frame: all were dropped."""
    from mavcal.device import open_device
    from mavcal.sim.servers import open_server

    server = open_server("gbm2804", serial=True, speed=1.0, baud=baud, seed=SEED).start()
    try:
        with open_device(server.url) as device:
            rate = device.decimation(None).rate_hz
            samples = device.stream(0.6, None)
    finally:
        server.stop()
    assert rate < 12.0 and len(samples) == round(0.6 * rate)


def test_a_sweep_the_line_cannot_resolve_is_refused_before_anything_moves(run_cli, tmp_path):
    """94 samples a revolution at 0.71 rad/s over a 9600-baud line, each the mean of 755 control cycles
    (1/94 of a revolution: order 94 would average to nothing), where order 252 needs 1008. Refused
    (exit 2) before the motor moves, naming the speed that would do."""
    server = _served("--serial")
    try:
        result = run_cli("collect", "--device", server.url + "?baud=9600", "--profile", "gbm2804", "-o",
                         tmp_path / "x.mcap", "--method", "sweep", "--speed", "0.71", "--until-converged")
    finally:
        server.stop()
    assert result.exit_code == ExitCode.INPUT, result.output
    assert "gets 94 per revolution, each the mean of 755 control cycles, where order 252 needs 1008" in result.output
    assert "sweep at 0.066 rad/s or slower" in result.output and not (tmp_path / "x.mcap").exists()


def test_calibrate_sweeps_as_fast_as_the_link_resolves_and_no_faster(run_cli, tmp_path):
    """At 115200 baud the line carries 127 samples/s, each the mean of 63 cycles: cm12n14p's own
    calibration speed (0.88 rad/s) would give 907 a revolution where order 252 needs 1008, so
    calibrate sweeps at 0.79 rad/s and says why; at 9600 baud even its 0.5 rad/s floor is too fast,
    and it stops before the motor moves."""
    server = _served("--serial", "--profile", "cm12n14p")
    try:
        slow = run_cli("calibrate", "--device", server.url + "?baud=9600", "--profile", "cm12n14p",
                       "-o", tmp_path / "slow", "--no-report")
        result = run_cli("calibrate", "--device", server.url + "?baud=115200", "--profile", "cm12n14p",
                         "-o", tmp_path / "cal", "--no-report")
        given = run_cli("calibrate", "--device", server.url + "?baud=115200", "--profile", "cm12n14p",
                        "-o", tmp_path / "given", "--no-report", "--no-verify", "--speed", "0.6")
    finally:
        server.stop()
    assert slow.exit_code == ExitCode.INPUT and "a sweep at 0.5 rad/s gets 133 per revolution" in slow.output
    assert result.exit_code == 0, result.output
    assert "collect: sweep at 0.79 rad/s (" in result.output and "the link's 127 samples/s)" in result.output
    assert read_recording(tmp_path / "cal" / "recording.mcap").metadata["method"]["speed_rad_s"] == 0.79
    # a speed the user gave is theirs, not the link's
    assert given.exit_code == 0 and "collect: sweep at 0.6 rad/s (" in given.output and "the link's" not in given.output
