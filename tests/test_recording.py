"""The recording format: what read_recording gives back, byte stability, damaged files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.writer import Writer

from mavcal.collect import HoldSettings, SweepSettings, collect
from mavcal.device import DeviceURL, open_device
from mavcal.device.sim import SimDevice
from mavcal.device.values import SAMPLE_DTYPE
from mavcal.errors import InputError
from mavcal.profiles import from_document, load_profile
from mavcal.recording import read_recording

HOLD_COLUMNS = {"point", "direction", "pass", "commanded_rad", "angle_rad", "effort_mean", "effort_std",
                "n_samples", "settle_s", "ok", "temperature_c", "time_s"}


def _collect(path, settings_cls=HoldSettings, url="sim://gbm2804?seed=3", **overrides):
    profile = load_profile("gbm2804")
    with open_device(url) as device:
        kwargs = {"gains": device.gains()} if settings_cls is SweepSettings else {}
        settings = settings_cls.for_profile(profile, **kwargs, **overrides)
        collect(device, profile, settings, path)
    return path


@pytest.fixture(scope="module")
def hold_path(tmp_path_factory):
    return _collect(tmp_path_factory.mktemp("rec") / "hold.mcap", points=16)


@pytest.fixture(scope="module")
def sweep_path(tmp_path_factory):
    return _collect(tmp_path_factory.mktemp("rec") / "sweep.mcap", SweepSettings, speed_rad_s=2.0)


def test_hold_recording_holds_the_contract(hold_path):
    rec = read_recording(hold_path)
    meta = rec.metadata
    assert meta["mavcal"]["version"]
    assert from_document(meta["profile"]).name == "gbm2804"
    assert meta["device"]["serial_number"] == "SIM-GBM2804-00000" and meta["device"]["cpr"] == 16384
    assert meta["method"]["name"] == "hold" and meta["method"]["points"] == 16
    assert meta["angle_frame"]["cpr"] == 16384
    assert meta["start_time"]["utc"] is None  # simulator: no wall clock
    assert rec.complete and rec.method == "hold"
    assert set(SAMPLE_DTYPE.names) | {"direction"} <= set(rec.samples.dtype.names)
    assert set(np.unique(rec.samples["direction"])) == {-1, 1}
    assert HOLD_COLUMNS <= set(rec.holds.columns)
    assert len(rec.holds) == 32 and rec.holds["ok"].all()
    # the measured angle is recorded, not the commanded one (they differ by the tracking error)
    assert not np.array_equal(rec.holds["angle_rad"], rec.holds["commanded_rad"])
    assert np.allclose(rec.holds["angle_rad"], rec.holds["commanded_rad"], atol=0.01)
    assert any("started" in e["message"] for e in rec.events)
    assert all(e["level"] in (1, 2, 3, 4, 5) for e in rec.events)


def test_hold_waveform_has_one_entry_per_good_point(hold_path):
    rec = read_recording(hold_path)
    wave = rec.waveform()
    assert wave.kind == "hold" and len(wave) == 32 and wave.effort_unit == "A"
    assert np.array_equal(wave.effort, rec.holds["effort_mean"].to_numpy())
    assert wave.n_samples.min() >= 25  # the 30 ms window at 1 kHz
    assert wave.frame.cpr == 16384 and wave.metadata is rec.metadata


def test_sweep_waveform_is_every_traverse_sample(sweep_path):
    rec = read_recording(sweep_path)
    assert rec.method == "sweep" and rec.holds is None and len(rec.traverses) == 2
    wave = rec.waveform()
    assert wave.kind == "sweep" and wave.velocity_rad_s is not None and wave.time_s is not None
    fwd = wave.velocity_rad_s[wave.direction == 1]
    assert 2.5 > fwd.mean() > 1.5 and wave.velocity_rad_s[wave.direction == -1].mean() < -1.5
    # every control cycle at 8 kHz over one revolution at 2 rad/s, each way, and the last third of
    # the 0.3 s run-up at both ends (context for the analysis's filters)
    assert abs(len(wave) - 2 * 8000 * (2 * np.pi / 2.0 + 2 * 0.3 / 3)) < 200
    covered = np.unique((np.mod(wave.angle_rad, 2 * np.pi) / (2 * np.pi) * 360).astype(int))
    assert len(covered) == 360


def test_recordings_are_byte_stable_per_seed(tmp_path, hold_path):
    again = _collect(tmp_path / "again.mcap", points=16)
    assert again.read_bytes() == hold_path.read_bytes()


def test_missing_file_is_a_one_line_input_error(tmp_path):
    with pytest.raises(InputError, match="nope.mcap: no such recording"):
        read_recording(tmp_path / "nope.mcap")


def test_not_mcap_is_an_input_error(tmp_path):
    path = tmp_path / "text.mcap"
    path.write_text("hello, not a recording\n")
    with pytest.raises(InputError, match="text.mcap: not a readable MCAP"):
        read_recording(path)


def test_foreign_mcap_is_not_a_mavcal_recording(tmp_path):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as handle:
        writer = Writer(handle)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", json.dumps({"type": "object"}).encode())
        channel = writer.register_channel("/x", "json", schema)
        writer.add_message(channel, log_time=0, publish_time=0, data=b"{}")
        writer.finish()
    with pytest.raises(InputError, match="foreign.mcap: not a mavcal recording"):
        read_recording(path)


def test_truncated_file_is_refused_unless_recovered(tmp_path, hold_path):
    data = hold_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(InputError, match="cut.mcap: truncated"):
        read_recording(cut)
    rec = read_recording(cut, recover=True)
    assert rec.truncated and not rec.complete
    assert rec.metadata["method"]["name"] == "hold"


def test_corrupt_bytes_are_an_input_error(tmp_path, hold_path):
    data = bytearray(hold_path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputError, match="bad.mcap"):
        read_recording(bad)


def test_unmeasured_values_round_trip_as_nan(tmp_path):
    """A device that cannot measure a value (no thermistor) reports NaN; the recording keeps it."""
    class NoThermistor(SimDevice):
        def stream(self, duration_s, rate_hz=None):
            samples = super().stream(duration_s, rate_hz)
            samples["temperature_c"] = np.nan
            return samples

    profile = load_profile("gbm2804")
    device = NoThermistor.from_url(DeviceURL.parse("sim://gbm2804"))
    with device:
        collect(device, profile, HoldSettings.for_profile(profile, points=8), tmp_path / "t.mcap")
    rec = read_recording(tmp_path / "t.mcap")
    assert rec.complete
    assert np.isnan(rec.samples["temperature_c"]).all()
    assert np.isfinite(rec.samples["effort"]).all() and len(rec.waveform()) == 16
