"""Recording format 2: binary sample blocks with a declared schema, a decimated plot channel
Foxglove opens as is, format 1 files still read, and the in-memory copy equal to the file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from mavcal.collect import HoldSettings, SweepSettings, collect
from mavcal.device import open_device
from mavcal.errors import InputError
from mavcal.profiles import load_profile
from mavcal.recording import FORMAT_VERSION, RECORD_DTYPE, RecordingWriter, read_recording

V1 = Path(__file__).parent.parent / "fixtures" / "recordings" / "v1-sweep.mcap"


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "s.mcap"
    profile = load_profile("gbm2804")
    with open_device("sim://gbm2804?seed=3") as device:
        summary = collect(device, profile, SweepSettings.for_profile(profile, speed_rad_s=2.0), path)
    return path, summary


def _channels(path):
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        return ({c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()},
                list(reader.iter_messages()))


def test_samples_are_binary_columns_with_a_declared_schema(sweep):
    path, summary = sweep
    channels, messages = _channels(path)
    channel, schema = channels["/mavcal/samples"]
    assert channel.message_encoding == "mavcal.columns" and schema.encoding == "mavcal.columns"
    declared = json.loads(schema.data)
    assert [c["name"] for c in declared["columns"]] == list(RECORD_DTYPE.names)
    assert all(c["unit"] for c in declared["columns"])
    rec = read_recording(path)
    assert rec.metadata["mavcal"]["recording_format"] == FORMAT_VERSION == 2
    # decode one block by the schema alone, as another tool would
    block = next(m for _, ch, m in messages if ch.topic == "/mavcal/samples")
    count = int(np.frombuffer(block.data, "<u4", 1)[0])
    offset, columns = 4, {}
    for column in declared["columns"]:
        dtype = np.dtype(column["dtype"])
        columns[column["name"]] = np.frombuffer(block.data, dtype, count, offset)
        offset += count * dtype.itemsize
    assert offset == len(block.data)
    assert np.array_equal(columns["effort"], rec.samples["effort"][:count])
    # and the in-memory recording is what the file reads back as
    kept = summary.recording
    assert np.array_equal(kept.samples, rec.samples) and kept.metadata == rec.metadata
    assert kept.traverses.equals(rec.traverses) and kept.events == rec.events
    assert (kept.first_log_ns, kept.last_log_ns) == (rec.first_log_ns, rec.last_log_ns)


def test_plot_channel_is_json_with_a_schema_at_a_few_hundred_hz(sweep):
    path, _ = sweep
    channels, messages = _channels(path)
    channel, schema = channels["/mavcal/plot"]
    assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
    fields = json.loads(schema.data)["properties"]
    assert {"angle_rad", "velocity_rad_s", "effort"} <= set(fields)
    points = [json.loads(m.data) for _, ch, m in messages if ch.topic == "/mavcal/plot"]
    assert all(set(p) <= set(fields) for p in points)
    times = np.array([p["time_s"] for p in points])
    rate = 1.0 / np.median(np.diff(times))
    assert 200 < rate < 300
    rec = read_recording(path)
    # each point is the mean of its raw samples: the plotted effort follows the recording
    span = rec.samples["time_s"][-1] - rec.samples["time_s"][0]
    assert len(points) == pytest.approx(span * 250, rel=0.05)
    assert np.mean([p["effort"] for p in points]) == pytest.approx(np.mean(rec.samples["effort"]), abs=2e-4)


def test_format_1_files_still_read():
    rec = read_recording(V1)
    assert rec.metadata["mavcal"]["recording_format"] == 1 and rec.complete
    assert len(rec.samples) == 2068 and len(rec.traverses) == 2
    assert np.isfinite(rec.samples["effort"]).all() and set(np.unique(rec.samples["direction"])) == {-1, 1}
    assert len(rec.waveform()) > 1500


def test_nan_survives_the_binary_block(tmp_path):
    old = read_recording(V1)
    writer = RecordingWriter(tmp_path / "copy.mcap", {k: v for k, v in old.metadata.items() if k != "plan"})
    samples = old.samples.copy()
    samples["temperature_c"][::3] = np.nan  # a device that does not measure it
    writer.write_samples(samples)
    writer.close({"complete": True})
    again = read_recording(tmp_path / "copy.mcap").samples
    for name in RECORD_DTYPE.names:
        assert np.array_equal(again[name], samples[name], equal_nan=samples[name].dtype.kind == "f"), name


def test_a_block_that_does_not_match_its_schema_is_one_line(tmp_path, monkeypatch):
    import mavcal.recording.writer as writer_module

    real = writer_module.encode_columns
    monkeypatch.setattr(writer_module, "encode_columns", lambda records: real(records)[:-3])
    profile = load_profile("gbm2804")
    bad = tmp_path / "bad.mcap"
    with open_device("sim://gbm2804?seed=3") as device:
        collect(device, profile, HoldSettings.for_profile(profile, points=8), bad)
    with pytest.raises(InputError, match="malformed sample block"):
        read_recording(bad)


def test_a_signal_that_arrives_during_a_write_waits_until_the_record_is_whole(tmp_path, monkeypatch):
    """SIGTERM (or Ctrl-C) as a block is being written: the block lands whole, the exception
    follows it, and the recording the abort then finishes reads back (a signal raised inside the
    MCAP writer used to leave a block with the abort's log line spliced into it)."""
    import os
    import signal

    from mcap.writer import Writer

    from mavcal import interrupts
    from mavcal.errors import Terminated

    old = read_recording(V1)
    writer = RecordingWriter(tmp_path / "cut.mcap", {k: v for k, v in old.metadata.items() if k != "plan"})
    real = Writer.add_message

    def signalled(self, *args, **kwargs):  # the signal arrives as the record's write begins
        os.kill(os.getpid(), signal.SIGTERM)
        return real(self, *args, **kwargs)

    previous = interrupts.install()
    try:
        monkeypatch.setattr(Writer, "add_message", signalled)
        with pytest.raises(Terminated):
            writer.write_samples(old.samples[:500])
        monkeypatch.setattr(Writer, "add_message", real)
        writer.log("error", "collection stopped: terminated (SIGTERM); motor disarmed", 1.0)
        writer.close({"complete": False, "reason": "terminated (SIGTERM)"})
    finally:
        interrupts.restore(previous)
    cut = read_recording(tmp_path / "cut.mcap")
    assert not cut.complete and len(cut.samples) == 500
    assert np.array_equal(cut.samples["effort"], old.samples["effort"][:500])
    # and a signal outside any write is raised at once, as before (from Ctrl-C's default disposition: a
    # process started in the background by a shell without job control inherits SIGINT ignored, and
    # interrupts.install keeps it so)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    previous = interrupts.install()
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the handler runs at the next bytecode boundary
                pass
    finally:
        interrupts.restore(previous)
        signal.signal(signal.SIGINT, inherited)
