"""`mavcal collect` end to end against the simulator served in a separate process: over a
pseudo-terminal (serial protocol) and over an slcan adapter on a pseudo-terminal (CAN
protocol). In lockstep the recordings equal the in-process run byte for byte; a server that
dies mid-run leaves a valid recording marked incomplete and exit code 3.
"""

from __future__ import annotations

import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mavcal.errors import ExitCode
from mavcal.recording import read_recording

SEED = 1


class ServedSimulator:
    """``mavcal sim serve ...`` in its own process; ``url`` is the first line it prints."""

    def __init__(self, *args: str):
        self.process = subprocess.Popen([sys.executable, "-m", "mavcal.cli", "sim", "serve", *args],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.process.stdout], [], [], 60.0)
        if not ready:
            self.stop()
            pytest.fail("mavcal sim serve printed no URL within 60 s")
        self.url = self.process.stdout.readline().strip()

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        try:
            return self.process.wait(timeout=10)
        finally:
            self.process.stdout.close()
            self.process.stderr.close()

    def kill(self) -> None:
        self.process.kill()
        self.process.wait(timeout=30)  # gone before the host's next request


def _collect(run_cli, url: str, out: Path, *options: str):
    return run_cli("collect", "--device", url, "--profile", "gbm2804", "-o", out, "--quiet", *options)


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    """The reference: the same collections against sim:// in this process."""
    from click.testing import CliRunner

    from mavcal.cli import cli

    out = {}
    for name, options in {"serial": ("--points", "16"), "slcan": ("--points", "16", "--sample-rate", "250")}.items():
        path = tmp_path_factory.mktemp("ref") / f"{name}.mcap"
        result = CliRunner().invoke(cli, ["collect", "--device", f"sim://gbm2804?seed={SEED}", "--profile", "gbm2804",
                                          "-o", str(path), "--quiet", *options])
        assert result.exit_code == 0, result.output
        out[name] = path
    return out


def test_collect_over_serial_in_another_process_equals_in_process(run_cli, tmp_path, in_process):
    server = ServedSimulator("--serial", "--seed", str(SEED))
    try:
        assert server.url.startswith("serial:///dev/pts/")
        result = _collect(run_cli, server.url, tmp_path / "serial.mcap", "--points", "16")
    finally:
        assert server.stop() == ExitCode.TERMINATED  # SIGTERM: the server disarms and exits 143
    assert result.exit_code == 0, result.output
    assert (tmp_path / "serial.mcap").read_bytes() == in_process["serial"].read_bytes()


def test_collect_over_slcan_in_another_process_equals_in_process(run_cli, tmp_path, in_process):
    server = ServedSimulator("--can", "slcan", "--seed", str(SEED))
    try:
        assert server.url.startswith("can://slcan//dev/pts/")
        result = _collect(run_cli, server.url, tmp_path / "slcan.mcap", "--points", "16", "--sample-rate", "250")
    finally:
        server.stop()
    assert result.exit_code == 0, result.output
    assert (tmp_path / "slcan.mcap").read_bytes() == in_process["slcan"].read_bytes()


def test_a_server_killed_mid_collection_leaves_a_valid_incomplete_recording(run_cli, tmp_path, monkeypatch):
    from mavcal.device.serial import SerialDevice

    server = ServedSimulator("--serial", "--seed", str(SEED))
    out = tmp_path / "cut.mcap"
    real_stream = SerialDevice.stream
    streams = []

    def stream_then_unplug(self, duration_s, rate_hz=None):
        """The device vanishes (USB unplugged) once samples are being recorded: after the 20th
        stream, whatever the machine's speed, and before the collection can finish."""
        samples = real_stream(self, duration_s, rate_hz)
        streams.append(len(samples))
        if len(streams) == 20:
            server.kill()
        return samples

    monkeypatch.setattr(SerialDevice, "stream", stream_then_unplug)
    try:
        result = _collect(run_cli, server.url + "?timeout=0.1&retries=2", out, "--points", "128")
    finally:
        server.stop()
    assert result.exit_code == ExitCode.DEVICE, result.output
    recording = read_recording(out)
    summary = recording.summary()
    assert not recording.complete and summary["samples"] > 0
    assert summary["status"] != "done"
    assert "mavcal: error: serial://" in result.output  # one line naming the link, no traceback
